"""What the viewer draws, as viser scene nodes, from plain data (no simulator objects).

Nodes are named as the run's files are: `/robot_<k>/cloud` (robot_<k>.pcd), `/robot_<k>/body`,
`/robot_<k>/trajectory`, `/robot_<k>/path`, `/robot_<k>/goal`, `/merged` (merged.pcd), `/grid`
(the team's occupancy grid with each robot's area and the frontiers, as partition.png), and
`/victims/victim_<i>`; `/house` (a scene's walls, ground truth) and `/surface` (a mesh made of
the clouds). Clouds are sent as float32: viser's float16 default is ~8 mm coarse
beyond 8 m.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from digitize.grid import OccupancyGrid
from sim.picture import COLOURS, partition_image, shown_part

ColourBy = Literal["robot", "height", "intensity"]
_BODY = (0.24, 0.18, 0.2)   # the robot's box, m
_UNSET = object()


def robot_rgb(k: int) -> tuple[int, int, int]:
    b, g, r = COLOURS[k % len(COLOURS)]
    return r, g, b


@dataclass
class Cloud:
    """A robot's map: (N, 3) float32 world points, intensity and the time each was first seen
    (the replay shows the points seen by its time)."""

    points: np.ndarray
    intensity: np.ndarray
    first_seen: np.ndarray | None = None


@dataclass
class RobotState:
    id: int
    pose: tuple[float, float, float]                 # x, y, yaw (the robot's own estimate)
    alive: bool = True
    goal: tuple[float, float] | None = None
    path: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    trajectory: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    battery: float = 1.0


@dataclass
class Status:
    t: float
    coverage: float
    victims_reached: int
    victims: int
    messages_lost: int
    messages_sent: int


class MissionScene:
    """The scene and the status panel of one mission; `update_*` may be called from any
    thread (viser handles are thread-safe; the lock keeps updates whole)."""

    def __init__(self, server, robots: int, *, title: str = "mission", bodies: bool = True):
        self.server = server
        self.robots = robots
        self._lock = threading.Lock()
        self._clouds: dict[int, Cloud] = {}
        self._cloud_nodes: dict[int, object] = {}
        self._victim_nodes: list = []
        self._nodes: dict[str, object] = {}     # nodes that come and go, by name
        self._shown: dict[str, object] = {}     # what each node last showed
        self._merged = None
        self.colour_by: ColourBy = "robot"
        self.point_size = 0.02
        self._framed = False
        self.show_merged = False
        gui = server.gui
        self.title = title
        self._status = gui.add_markdown(f"**{title}**")
        with gui.add_folder("Point clouds"):
            self._colour = gui.add_dropdown("Colour by", ("robot", "height", "intensity"),
                                            initial_value="robot")
            self._size = gui.add_slider("Point size", min=0.005, max=0.1, step=0.005,
                                        initial_value=self.point_size)
            self._merged_box = gui.add_checkbox("merged", initial_value=False)
            self._toggles = [gui.add_checkbox(f"robot_{k}", initial_value=True)
                             for k in range(robots)]
        self._colour.on_update(lambda _: self._restyle())
        self._size.on_update(lambda _: self._restyle())
        self._merged_box.on_update(lambda _: self._restyle())
        for k, box in enumerate(self._toggles):
            box.on_update(lambda _, k=k: self._set_visible(k))
        scene = server.scene
        self._bodies = []
        for k in range(robots if bodies else 0):   # a cloud alone says nothing of where they are
            frame = scene.add_frame(f"/robot_{k}/body", axes_length=0.3, axes_radius=0.012)
            scene.add_box(f"/robot_{k}/body/box", color=robot_rgb(k), dimensions=_BODY,
                          position=(0.0, 0.0, _BODY[2] / 2))
            self._bodies.append(frame)

    def show_house(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        """The scene's walls and furniture (triangles in the world frame), faint, under a
        checkbox: to see what the robots' clouds and grid got right. Ground truth, for the
        eye only."""
        self._house = self.server.scene.add_mesh_simple(
            "/house", np.asarray(vertices, np.float32), np.asarray(faces, np.uint32),
            color=(200, 200, 205), opacity=0.35, side="double", cast_shadow=False,
            receive_shadow=False)
        box = self.server.gui.add_checkbox("house (the scene, ground truth)", initial_value=True)
        box.on_update(lambda _: setattr(self._house, "visible", box.value))

    def show_surface(self, vertices: np.ndarray, faces: np.ndarray, *, label: str) -> None:
        """A mesh of the robots' own making (`mustaksheef mesh`, `scan --mesh`: triangles in
        the clouds' frame) as `/surface`, under a checkbox named `label`."""
        self._surface = self.server.scene.add_mesh_simple(
            "/surface", np.asarray(vertices, np.float32), np.asarray(faces, np.uint32),
            color=(176, 190, 204), side="double", cast_shadow=False, receive_shadow=False)
        box = self.server.gui.add_checkbox(label, initial_value=True)
        box.on_update(lambda _: setattr(self._surface, "visible", box.value))

    # --- updates --------------------------------------------------------------------------

    def update_status(self, s: Status) -> None:
        self.update_text(
            f"**sim time** {s.t:.1f} s  \n**coverage** {s.coverage:.1%}  \n"
            f"**victims reached** {s.victims_reached}/{s.victims}  \n"
            f"**messages lost** {s.messages_lost} of {s.messages_sent}")

    def update_text(self, markdown: str) -> None:
        """The status panel's text, under the run's title (which run this page shows)."""
        self._status.content = f"**{self.title}**  \n{markdown}"

    def update_line(self, name: str, xy: np.ndarray, rgb, *, z: float = 0.02,
                    thickness: float = 0.02) -> None:
        """A polyline on the floor under `name` (e.g. a true trajectory beside the robot's)."""
        with self._lock:
            self._polyline(name, xy, rgb, z=z, thickness=thickness)

    def update_robots(self, robots: list[RobotState], *, trajectories: bool = True) -> None:
        """Bodies, goals and planned paths; the driven trajectories too with `trajectories`.
        Only what changed is sent: every message costs viser's thread and the page."""
        scene = self.server.scene
        with self._lock:
            for r in robots:
                x, y, yaw = r.pose
                rgb = robot_rgb(r.id) if r.alive else (90, 90, 90)
                body = self._bodies[r.id]
                if self._changed(f"/robot_{r.id}/body", (round(x, 3), round(y, 3),
                                                         round(yaw, 3))):
                    body.position = (x, y, 0.0)
                    body.wxyz = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
                if trajectories:
                    self._polyline(f"/robot_{r.id}/trajectory", r.trajectory, rgb, z=0.02,
                                   thickness=0.03)
                self._polyline(f"/robot_{r.id}/path", r.path, rgb, z=0.05, thickness=0.015)
                name = f"/robot_{r.id}/goal"
                if not self._changed(name, (r.goal, rgb)):
                    continue
                if r.goal is not None:
                    self._nodes[name] = scene.add_icosphere(
                        name, radius=0.08, color=rgb, position=(r.goal[0], r.goal[1], 0.08))
                else:
                    self._drop(name)

    def _changed(self, name: str, value) -> bool:
        """Whether `value` differs from what was last shown under `name` (and remember it)."""
        if self._shown.get(name, _UNSET) == value:
            return False
        self._shown[name] = value
        return True

    def update_grid(self, grid: OccupancyGrid, positions: dict[int, tuple[float, float]]
                    ) -> None:
        """The team's grid as a textured plane just under the floor, each robot's area in its
        colour and the frontiers (the paper's Fig. 15): its known part, as partition.png."""
        grid = shown_part(grid)
        bgr = partition_image(grid, positions)
        if not self._framed:     # look at the house from above and south, once
            self._framed = True
            known = np.argwhere(grid.data != -1)
            lo, hi = (known.min(axis=0), known.max(axis=0)) if len(known) else \
                (np.zeros(2), np.array(grid.shape))
            cy, cx = (np.array(grid.origin[::-1]) + (lo + hi + 1) / 2 * grid.resolution)
            span = float(max(hi - lo) * grid.resolution) + 2.0
            camera = self.server.initial_camera
            camera.look_at = (cx, cy, 0.0)
            camera.position = (cx, cy - 0.6 * span, 0.9 * span)
            camera.up = (0.0, 0.0, 1.0)
        # Grid order as it is (row 0 the grid's lowest y): viser's image plane puts an array's
        # first row at its own -y edge, so the rows of an image made to be looked at (flipped,
        # as partition.png is) would lay the map mirrored north to south under the clouds.
        rgb = np.ascontiguousarray(bgr[..., ::-1])
        h, w = grid.shape
        res = grid.resolution
        self.server.scene.add_image(
            "/grid", rgb, render_width=w * res, render_height=h * res, format="png",
            position=(grid.origin[0] + w * res / 2, grid.origin[1] + h * res / 2, -0.01),
            cast_shadow=False, receive_shadow=False)

    def update_victims(self, positions: np.ndarray) -> None:
        scene = self.server.scene
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        with self._lock:
            for node in self._victim_nodes[len(positions):]:
                node.remove()
            del self._victim_nodes[len(positions):]
            for i, (x, y) in enumerate(positions):
                if i < len(self._victim_nodes):
                    self._victim_nodes[i].position = (x, y, 0.15)
                else:
                    self._victim_nodes.append(scene.add_icosphere(
                        f"/victims/victim_{i}", radius=0.15, color=(230, 30, 30),
                        position=(x, y, 0.15)))

    def update_clouds(self, clouds: dict[int, Cloud], *, until: float | None = None) -> None:
        """Each robot's cloud (the points first seen by `until`, if given), and the merged
        one."""
        with self._lock:
            for k, cloud in clouds.items():
                if until is not None and cloud.first_seen is not None:
                    keep = cloud.first_seen <= until
                    cloud = Cloud(cloud.points[keep], cloud.intensity[keep])
                self._clouds[k] = cloud
            self._draw_clouds()

    # --- styling ----------------------------------------------------------------------------

    def _draw_clouds(self) -> None:
        scene = self.server.scene
        for k, cloud in self._clouds.items():
            self._cloud_nodes[k] = scene.add_point_cloud(
                f"/robot_{k}/cloud", points=cloud.points.astype(np.float32),
                colors=self._colours(k, cloud), point_size=self.point_size,
                precision="float32", visible=self._toggles[k].value)
        if self.show_merged and self._clouds:
            clouds = list(self._clouds.items())
            points = np.concatenate([c.points for _, c in clouds]).astype(np.float32)
            colours = np.concatenate([self._colours(k, c) for k, c in clouds])
            self._merged = scene.add_point_cloud("/merged", points=points, colors=colours,
                                                 point_size=self.point_size,
                                                 precision="float32")
        elif self._merged is not None:
            self._merged.remove()
            self._merged = None

    def _colours(self, k: int, cloud: Cloud) -> np.ndarray:
        n = len(cloud.points)
        if self.colour_by == "robot" or n == 0:
            return np.tile(np.array(robot_rgb(k), np.uint8), (n, 1))
        if self.colour_by == "height":
            z = cloud.points[:, 2]
            value = (z - z.min()) / max(float(np.ptp(z)), 1e-6)
        else:
            value = np.clip(cloud.intensity, 0, 1)
        return _ramp(value)

    def _restyle(self) -> None:
        with self._lock:
            self.colour_by = self._colour.value
            self.point_size = float(self._size.value)
            self.show_merged = bool(self._merged_box.value)
            self._draw_clouds()

    def _polyline(self, name: str, xy: np.ndarray, rgb, *, z: float, thickness: float) -> None:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if not self._changed(name, (xy.round(2).tobytes(), rgb)):
            return
        if len(xy) < 2:
            self._drop(name)
            return
        pts = np.column_stack([xy, np.full(len(xy), z)]).astype(np.float32)
        self._nodes[name] = self.server.scene.add_line_segments(
            name, points=np.stack([pts[:-1], pts[1:]], axis=1), colors=rgb, thickness=thickness)

    def _drop(self, name: str) -> None:
        node = self._nodes.pop(name, None)
        if node is not None:
            node.remove()

    def _set_visible(self, k: int) -> None:
        node = self._cloud_nodes.get(k)
        if node is not None:
            node.visible = self._toggles[k].value


def _ramp(value: np.ndarray) -> np.ndarray:
    """A perceptual colour ramp (matplotlib's viridis) as (N, 3) uint8."""
    from matplotlib import colormaps

    return (colormaps["viridis"](np.asarray(value))[:, :3] * 255).astype(np.uint8)
