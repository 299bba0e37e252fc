"""partition.png: the merged grid with each robot's area S^k in its own colour, the frontiers
left, the robots' goals and the paths they drove (after the paper's Fig. 15); and a scene's
floor plan with its victims, starts and access point (`draw_scene`, `mustaksheef scene`)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from allocation import AllocationError, RobotState, allocate
from digitize.atomic import atomic_open
from digitize.grid import FREE, OCCUPIED, OccupancyGrid
from sim.config import RobotConfig
from sim.scene import rasterize_boxes, truth_grid, victim_boxes

# BGR, one per robot (cycled): blue, orange, green, red, purple, brown, pink, olive, cyan.
COLOURS = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148),
           (75, 86, 140), (194, 119, 227), (34, 189, 188), (207, 190, 23)]
_SCALE = 4  # pixels per cell
MARGIN_M = 1.0  # shown round a grid's known part, here and in the viewer
_FRONTIER, _VICTIM = (0, 200, 255), (0, 0, 255)   # BGR: yellow, red


def shown_part(grid: OccupancyGrid) -> OccupancyGrid:
    """The part of `grid` a picture of it shows: its known cells and `MARGIN_M` round them."""
    return grid.cropped(margin=round(MARGIN_M / grid.resolution))


def partition_image(grid: OccupancyGrid, positions: dict[int, tuple[float, float]]
                    ) -> np.ndarray:
    """(H, W, 3) BGR, row = y as in the grid: free light, walls dark, unknown grey, each
    robot's area S^k (allocated from `positions`, robot id -> (x, y)) tinted in its colour,
    frontiers yellow."""
    image = np.full((*grid.shape, 3), 160, np.uint8)        # unknown: grey
    image[grid.data == FREE] = 250
    image[grid.data == OCCUPIED] = 20
    states = [RobotState(k, tuple(xy)) for k, xy in positions.items()
              if grid.contains(np.array([xy]))[0]]
    if not states:
        return image
    try:
        alloc = allocate(grid.data, states, resolution=grid.resolution, origin=grid.origin,
                         min_size=8)
    except AllocationError:
        return image
    for k, area in alloc.areas.items():
        tint = np.array(COLOURS[k % len(COLOURS)], float)
        image[area] = (0.55 * image[area] + 0.45 * tint).astype(np.uint8)
    for f in alloc.frontiers:
        image[f.cells[:, 0], f.cells[:, 1]] = _FRONTIER
    return image


def draw_partition(path: str | Path, grid: OccupancyGrid, robots, *, scene) -> None:
    """robots: the mission's robots (agent, truth history, plan). The picture shows the grid's
    known part (`shown_part`), under a key. Written atomically."""
    grid = shown_part(grid)
    h, w = grid.shape
    image = partition_image(grid, {r.index: tuple(r.agent.pose(r.truth.times[-1])[:2])
                                   for r in robots})
    image = cv2.resize(image, (w * _SCALE, h * _SCALE), interpolation=cv2.INTER_NEAREST)

    def px(xy):
        c = (np.asarray(xy, float) - grid.origin) / grid.resolution * _SCALE
        return np.stack([c[..., 0], c[..., 1]], axis=-1).astype(np.int32)

    for r in robots:
        colour = COLOURS[r.index % len(COLOURS)]
        est = r.agent.perception.mapper.trajectory()
        if len(est):
            cv2.polylines(image, [px(est.poses[:, :2, 3]).reshape(-1, 1, 2)], False, colour, 2)
        if r.agent.plan is not None:
            cv2.drawMarker(image, tuple(int(v) for v in px(r.agent.plan.goal)), colour,
                           cv2.MARKER_TILTED_CROSS, 14, 2)
        p = px(r.agent.pose(r.truth.times[-1])[:2])
        cv2.circle(image, (int(p[0]), int(p[1])), 6, colour, -1)
        for v in r.agent.victims:
            q = px(v.position)
            cv2.drawMarker(image, (int(q[0]), int(q[1])), _VICTIM, cv2.MARKER_DIAMOND, 16, 2)
    image = np.ascontiguousarray(np.flipud(image))  # image rows run down, y runs up
    rows = [(f"robot_{r.index}: area, path, position, goal", COLOURS[r.index % len(COLOURS)],
             "robot") for r in robots]
    rows += [("frontier", _FRONTIER, "patch"),
             ("victim, where each robot that knows of it placed it", _VICTIM, "victim")]
    _write_png(path, _legend(image, rows))


def draw_scene(path: str | Path, scene) -> None:
    """A scene's floor plan as the simulator builds it (its truth grid): walls and furniture
    dark, victims red, each robot's start in its colour with its heading and number, the
    access point black. For the author of a scene to check where things are. Written
    atomically."""
    grid = truth_grid(scene, include_victims=False)
    h, w = grid.shape
    image = np.full((h, w, 3), 160, np.uint8)
    image[grid.data == FREE] = 250
    image[grid.data == OCCUPIED] = 20
    for v in scene.victims:
        image[rasterize_boxes(victim_boxes(v), grid.shape, grid.resolution, grid.origin)] = \
            _VICTIM
    scale = max(1, min(_SCALE, 2400 // max(h, w)))   # a large building stays a few MB
    image = cv2.resize(image, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
    image = np.ascontiguousarray(np.flipud(image))   # image rows run down, y runs up

    def px(xy):
        c = (np.asarray(xy, float) - grid.origin) / grid.resolution * scale
        return int(c[0]), image.shape[0] - 1 - int(c[1])

    radius = RobotConfig().radius
    size = max(3, int(radius / grid.resolution * scale))
    for k, (x, y, yaw) in enumerate(scene.robots):
        colour, (cx, cy) = COLOURS[k % len(COLOURS)], px((x, y))
        cv2.circle(image, (cx, cy), size, colour, -1)
        ahead = (x + 2.5 * radius * np.cos(yaw), y + 2.5 * radius * np.sin(yaw))
        cv2.line(image, (cx, cy), px(ahead), colour, 2)
        cv2.putText(image, str(k), (cx - 4, cy + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (255, 255, 255), 1, cv2.LINE_AA)
    cv2.drawMarker(image, px(scene.access_point), (0, 0, 0), cv2.MARKER_TRIANGLE_UP, 16, 2)
    rows = [(f"robot_{k}: start, facing", COLOURS[k % len(COLOURS)], "robot")
            for k in range(len(scene.robots))]
    rows += [("victim", _VICTIM, "patch"), ("radio access point", (0, 0, 0), "access")]
    _write_png(path, _legend(image, rows))


def _write_png(path: str | Path, image: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", image)
    with atomic_open(path, "wb") as f:
        f.write(data.tobytes())


def _legend(image: np.ndarray, rows: list[tuple[str, tuple, str]]) -> np.ndarray:
    """The image with a key above it, on white: one row per (text, colour, mark), the mark
    one of robot (a disc), patch (a filled bar), victim (a diamond) or access (a triangle)."""
    font, scale, line = cv2.FONT_HERSHEY_SIMPLEX, 0.55, 24
    width = 50 + max(cv2.getTextSize(text, font, scale, 1)[0][0] for text, _, _ in rows)
    key = np.full((12 + line * len(rows), max(width, image.shape[1]), 3), 255, np.uint8)
    for i, (text, colour, mark) in enumerate(rows):
        y = 22 + line * i
        if mark == "robot":
            cv2.circle(key, (20, y - 5), 7, colour, -1)
        elif mark == "patch":
            cv2.rectangle(key, (10, y - 8), (30, y - 3), colour, -1)
        elif mark == "access":
            cv2.drawMarker(key, (20, y - 5), colour, cv2.MARKER_TRIANGLE_UP, 14, 2)
        else:
            cv2.drawMarker(key, (20, y - 5), colour, cv2.MARKER_DIAMOND, 14, 2)
        cv2.putText(key, text, (40, y), font, scale, (20, 20, 20), 1, cv2.LINE_AA)
    if key.shape[1] > image.shape[1]:   # a grid narrower than the key: pad it with unknown
        pad = np.full((image.shape[0], key.shape[1] - image.shape[1], 3), 160, np.uint8)
        image = np.concatenate([image, pad], axis=1)
    return np.concatenate([key, image], axis=0)
