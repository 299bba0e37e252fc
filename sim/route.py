"""Routes for scan runs: waypoints at a speed, checked against the house, and a route follower.

The follower drives the route the way a person teleoperating the robot would: it watches where
the robot really is (the simulator's pose). That is the experiment's trajectory generator, not
the robot's navigation; nothing the robot itself computes (odometry, maps) reads that pose.
"""

from __future__ import annotations

import math
import os

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from digitize.grid import FREE
from sim.config import RobotConfig
from sim.errors import RouteError
from sim.scene import Scene, clearance, truth_grid
from sim.yamlio import load_model

_ARRIVED = 0.05        # m: a waypoint counts as reached within this distance
_TURN_IN_PLACE = 0.25  # rad: heading errors above this are first turned away on the spot
_GAIN = 2.5            # 1/s: turn rate per radian of heading error
_TRACKING = 0.03       # m: clearance kept on top of the robot's half width along a segment


class Route(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    speed: float = Field(0.25, gt=0, description="m/s")
    waypoints: list[tuple[float, float]] = Field(min_length=2)

    def length(self) -> float:
        w = np.asarray(self.waypoints)
        return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())

    def start_pose(self) -> tuple[float, float, float]:
        (x0, y0), (x1, y1) = self.waypoints[0], self.waypoints[1]
        return (x0, y0, math.atan2(y1 - y0, x1 - x0))


def load_route(path: str | os.PathLike) -> Route:
    return load_model(path, Route, RouteError)


def check_route(route: Route, scene: Scene, robot: RobotConfig, *, name: str = "route") -> None:
    """Can the robot follow this route? Raises RouteError naming the waypoint or segment."""
    if route.speed > robot.max_speed:
        raise RouteError(f"{name}: speed: {route.speed:g} m/s is above the robot's "
                         f"max_speed {robot.max_speed:g} m/s")
    grid = truth_grid(scene)
    room = clearance(grid)
    h, w = grid.shape

    def room_at(xy: np.ndarray) -> np.ndarray:
        cells = grid.cell_of(xy)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
        out = np.zeros(len(xy))
        rc = cells[inside]
        out[inside] = np.where(grid.data[rc[:, 0], rc[:, 1]] == FREE, room[rc[:, 0], rc[:, 1]],
                               -1.0)
        out[~inside] = -1.0
        return out

    wp = np.asarray(route.waypoints, dtype=np.float64)
    at_wp = room_at(wp)
    for i, r in enumerate(at_wp):
        if r < 0:
            raise RouteError(f"{name}: waypoints[{i}]: ({wp[i, 0]:g}, {wp[i, 1]:g}) is inside an "
                             "obstacle or outside the house")
        if r < robot.radius:
            raise RouteError(f"{name}: waypoints[{i}]: ({wp[i, 0]:g}, {wp[i, 1]:g}) has "
                             f"{r:.2f} m of room, the robot needs {robot.radius:.2f} m to turn")
    need = robot.width / 2 + _TRACKING
    for i in range(len(wp) - 1):
        n = max(int(np.linalg.norm(wp[i + 1] - wp[i]) / 0.02), 1) + 1
        samples = wp[i] + np.linspace(0, 1, n)[:, None] * (wp[i + 1] - wp[i])
        tight = room_at(samples) < need
        if tight.any():
            x, y = samples[int(np.argmax(tight))]
            raise RouteError(f"{name}: waypoints[{i}] -> waypoints[{i + 1}]: the robot does not "
                             f"fit past ({x:.2f}, {y:.2f})")


class RouteFollower:
    """Turn toward the next waypoint, then drive to it; `done` once the last one is reached."""

    def __init__(self, route: Route, robot: RobotConfig):
        self.route = route
        self.robot = robot
        self.target = 1
        self.done = False

    def command(self, t: float, pose: tuple[float, float, float]) -> tuple[float, float]:
        """(v, w) for the robot at `pose` (the time does not matter to a route)."""
        if self.done:
            return 0.0, 0.0
        x, y, yaw = pose
        tx, ty = self.route.waypoints[self.target]
        dist = math.hypot(tx - x, ty - y)
        if dist < _ARRIVED:
            self.target += 1
            if self.target == len(self.route.waypoints):
                self.done = True
                return 0.0, 0.0
            return self.command(t, pose)
        error = math.remainder(math.atan2(ty - y, tx - x) - yaw, 2 * math.pi)
        w = float(np.clip(_GAIN * error, -self.robot.max_turn_rate, self.robot.max_turn_rate))
        if abs(error) > _TURN_IN_PLACE:
            return 0.0, w
        return min(self.route.speed, 0.8 * dist + 0.03), w
