"""A robot's plan, and the goals it takes besides a victim and its allocated frontier.

Plain grids, planning trees (`allocation.planning`) and points in, plans out; what the robot
knows (its teammates, the goals it gave up) comes in as arguments, so each is tested alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from allocation.frontiers import FREE, OCCUPIED, Frontier, frontier_of
from allocation.planning import near_obstacles
from digitize.grid import OccupancyGrid


@dataclass
class Plan:
    kind: Literal["frontier", "victim", "look", "home", "away"]   # away: making way
    goal: tuple[float, float]
    path: np.ndarray
    victim: int | None = None
    since: float = 0.0
    inflate: float = 0.0   # planned this far from obstacles (`runs_too_near` holds it to that)
    _rest: dict[int, float] = field(default_factory=dict, repr=False, compare=False)

    def remaining(self, xy) -> float:
        """Path length left from the waypoint nearest to `xy` to the end (the length on from
        each waypoint is worked out once: the mission asks every step)."""
        path = self.path
        if len(path) == 0:
            return 0.0
        k = int(np.argmin(np.hypot(*(path - xy).T)))
        rest = self._rest.get(k)
        if rest is None:
            rest = self._rest[k] = np.hypot(*np.diff(path[k:], axis=0).T).sum()
        return float(np.linalg.norm(path[k] - xy) + rest)


def cells_ahead(grid: OccupancyGrid, path: np.ndarray, xy) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the grid cells of `path`, on from its waypoint nearest to `xy`."""
    if len(path):
        path = path[int(np.argmin(np.hypot(*(path - xy).T))):]
    on_path = grid.cell_of(path)
    h, w = grid.shape
    inside = (on_path[:, 0] >= 0) & (on_path[:, 0] < h) & (on_path[:, 1] >= 0) & \
        (on_path[:, 1] < w)
    return on_path[inside, 0], on_path[inside, 1]


def runs_too_near(grid: OccupancyGrid, plan: Plan, ahead) -> bool:
    """Does the plan's path ahead (the cells `ahead`, from `cells_ahead`) pass a cell nearer
    the map's obstacles than it was planned to keep from them (`inflate`)? A face seen from
    afar only at a grazing angle is mapped late, as the robot comes near: a path planned
    beside it may then run too close for the body to turn. (A robot that followed one drove
    into the gap between a victim's torso and legs, and could neither turn nor drive out of
    it.) One cell nearer is let pass: the cells a wall's edge gains as the robot comes near it
    would re-route one check in ten, with no wedge to come of it."""
    rows, cols = ahead
    if not len(rows) or plan.inflate <= 0:
        return False
    # Only the window around the path can hold obstacles that near it.
    r = int(math.ceil(plan.inflate / grid.resolution))
    r0, c0 = max(int(rows.min()) - r, 0), max(int(cols.min()) - r, 0)
    window = grid.data[r0:int(rows.max()) + r + 1, c0:int(cols.max()) + r + 1] == OCCUPIED
    near = near_obstacles(window, plan.inflate - grid.resolution, grid.resolution)
    return bool(near[rows - r0, cols - c0].any())


def rerouted(plan: Plan, tree) -> Plan | None:
    """`plan`'s goal by a path of `tree`, or None if it is out of its reach."""
    cell = tree.nearest(plan.path[-1], within=0.5)
    if cell is None:
        return None
    path, _ = tree.path(cell)
    return Plan(plan.kind, plan.goal, path, victim=plan.victim, since=plan.since,
                inflate=tree.graph.inflate)


def reachable_part(grid: OccupancyGrid, f: Frontier, tree, *, min_cells: int,
                   sensor_range: float) -> Frontier | None:
    """The frontier of `f`'s cells that `tree` reaches (a path keeps `inflate` clear), with
    its goal and value from them; None if it reaches fewer than `min_cells`."""
    cells = f.cells[np.isfinite(tree.distance[f.cells[:, 0], f.cells[:, 1]])]
    if len(cells) < min_cells:
        return None
    return frontier_of(grid.data, cells, resolution=grid.resolution, origin=grid.origin,
                       sensor_range=sensor_range)


def look_plan(grid: OccupancyGrid, tree, now: float, *,
              viewed: Callable[[np.ndarray], np.ndarray], avoid: Iterable[tuple[float, float]],
              avoid_radius: float, teammate_goals: Iterable[tuple[float, float]],
              look_range: float, min_area: float) -> Plan | None:
    """The nearest reachable free cell that no camera has looked at (`viewed`: (N, 2) world
    points -> (N,) bool), in a patch of at least `min_area` (m^2), at least `avoid_radius`
    from the goals to `avoid` (given up, visited) and `look_range` from teammates' goals
    (they look there)."""
    free = grid.data == FREE
    rows, cols = np.nonzero(free)
    xs, ys = grid.centers()
    centres = np.stack([xs[cols], ys[rows]], axis=1)
    unviewed = np.zeros(grid.shape, bool)
    unviewed[rows, cols] = ~viewed(centres)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(
        unviewed.astype(np.uint8), connectivity=8)
    big = stats[:, cv2.CC_STAT_AREA] * grid.resolution ** 2 >= min_area
    big[0] = False
    target = big[labels] & np.isfinite(tree.distance)
    rows, cols = np.nonzero(target)
    if not len(rows):
        return None
    at = np.stack([xs[cols], ys[rows]], axis=1)
    keep = np.ones(len(at), bool)
    for b in avoid:
        keep &= np.hypot(*(at - b).T) >= avoid_radius
    for g in teammate_goals:
        keep &= np.hypot(*(at - g).T) >= look_range
    if not keep.any():
        return None
    k = np.flatnonzero(keep)[np.argmin(tree.distance[rows[keep], cols[keep]])]
    path, _ = tree.path((int(rows[k]), int(cols[k])))
    return Plan("look", tuple(at[k]), path, since=now, inflate=tree.graph.inflate)


def away_plan(tree, xy, teammates: Sequence[tuple[float, float]], now: float, *,
              make_way: float) -> Plan | None:
    """With a teammate (a position) within `make_way` of `xy`: the nearest reachable cell at
    least `make_way` + 0.2 m from every teammate. An idle robot that stays put may block the
    one doorway a teammate needs."""
    if not len(teammates):
        return None
    mates = np.array(teammates)
    if np.hypot(*(mates - xy).T).min() >= make_way:
        return None
    rows, cols = np.nonzero(np.isfinite(tree.distance))
    g = tree.graph
    at = np.stack([g.origin[0] + (cols + 0.5) * g.resolution,
                   g.origin[1] + (rows + 0.5) * g.resolution], axis=1)
    gap = np.hypot(at[:, None, 0] - mates[None, :, 0], at[:, None, 1] - mates[None, :, 1])
    clear = np.flatnonzero(gap.min(axis=1) >= make_way + 0.2)
    if not len(clear):
        return None
    k = clear[np.argmin(tree.distance[rows[clear], cols[clear]])]
    path, _ = tree.path((int(rows[k]), int(cols[k])))
    return Plan("away", tuple(at[k]), path, since=now, inflate=tree.graph.inflate)
