"""What one robot makes of its own sensors: its pose estimate, its maps, where its camera has
looked.

A `Perception` gets a robot's LiDAR sweeps and camera sights and its dead reckoning
(`motion`: the wheel odometry; in the fast fidelity, the true motion, which is also its pose
source). The full fidelity registers each frame with KISS-ICP on the wheels' prior; the fast
one takes its 2D scans at the poses of `motion`. Either way the mapped poses, moved on by dead
reckoning, are the pose estimate the robot drives and places victims by. The `Agent`
(sim/agent.py) decides with what it holds; the driving guard takes its 2D scans (`scan_2d`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from digitize.frames import BaseFrame, FrameAssembler, frame_2d
from digitize.grid import LogOddsGrid
from digitize.mapping import RobotMapper
from digitize.odometry import LidarOdometry, deskew
from digitize.trajectory import PoseHistory, planar_matrix
from sim.camera import Sight
from sim.config import SimConfig
from sim.guard import nearest_dist2

# How far past a teammate's body (its circumscribed radius) the cloud's cut reaches, m. At 5 cm,
# as the grid's, a fast mission of two robots in a box room kept 130-239 returns from the
# teammate's body in a robot's cloud; at 10 cm, none.
_CLOUD_MARGIN = 0.1


class Perception:
    """Robot `robot`'s pose estimate and maps. T_world_odom: its known start pose in the
    world."""

    def __init__(self, robot: int, *, start: tuple[float, float, float], sim: SimConfig,
                 fidelity: Literal["full", "fast"], motion: PoseHistory):
        self.sim, self.fidelity, self.motion = sim, fidelity, motion
        self.T_world_odom = planar_matrix(*start)
        self.mapper = RobotMapper(robot=robot, T_world_odom=self.T_world_odom,
                                  voxel=sim.map_voxel, plane=fidelity == "full",
                                  free_below=sim.lidar_2d.mount[2])
        self.assembler = FrameAssembler()
        self.odometry = LidarOdometry() if fidelity == "full" else None
        # The latest pose estimate: T_odom_base at `_pose_stamp`; moved on by the wheels.
        self._pose_odom = np.eye(4)
        self._pose_stamp = 0.0
        self._pose_cache: tuple = (None, None)
        # Where this robot's camera has looked (free cells): one look is enough.
        self.viewed = LogOddsGrid(resolution=0.1, miss=-1.0)
        self.viewed_changed = False   # since it last went out (`Agent.outbox`)

    def scan_2d(self, sweep) -> tuple[BaseFrame, np.ndarray]:
        """A 2D sweep as a frame, and its points deskewed by dead reckoning (base frame at the
        frame's stamp): taken as measured, a sweep's two ends (0.18 s apart) disagreed by 5.5 cm
        at full speed and, at 1 m, by 27 cm turning at 1.5 rad/s, and could pass for something
        on the move."""
        flat = frame_2d(sweep)
        return flat, deskew(flat, self.motion)

    def map_sweep(self, sweep, scan_2d: tuple[BaseFrame, np.ndarray] | None, *,
                  mates: Sequence[tuple[float, float]] = (),
                  heard: Sequence[float] = ()) -> None:
        """Map a finished sweep: the full fidelity registers its frames with KISS-ICP (wheel
        prior); the fast one maps the 2D scan (`scan_2d`'s answer for the sweep) at the pose of
        `motion`. mates: where teammates said they are, whose bodies are not walls; heard: when
        each said so (the cloud leaves out what lies as far from there as it may have driven
        since: see `_bodies`)."""
        if self.fidelity == "full":
            for frame in self.assembler.add(sweep):
                step = self.odometry.register(frame, self.motion)
                self._integrate(frame, step.pose, step.points, mates, heard)
        else:
            flat, scan = scan_2d
            x, y, yaw = self.motion.at(np.array([flat.stamp]))[0]
            self._integrate(flat, planar_matrix(x, y, yaw), scan, mates, heard)

    def _integrate(self, frame: BaseFrame, T_odom_base: np.ndarray, points: np.ndarray,
                   mates: Sequence[tuple[float, float]], heard: Sequence[float]) -> None:
        bodies = None
        if mates and len(points):
            T = self.T_world_odom @ T_odom_base
            x = points[:, 0] * T[0, 0] + points[:, 1] * T[0, 1] + T[0, 3]
            y = points[:, 0] * T[1, 0] + points[:, 1] * T[1, 1] + T[1, 3]
            points, x, y = self._without(mates, frame, points, x, y)
            if len(heard) and len(points):
                bodies = self._bodies(mates, heard, frame.stamp, T, points, x, y)
        self.mapper.integrate(frame, T_odom_base, points, not_in_cloud=bodies)
        if frame.stamp >= self._pose_stamp:
            self._pose_odom, self._pose_stamp = T_odom_base, frame.stamp

    def _without(self, mates, frame, points, x, y):
        """Drop returns from teammates' bodies, where they said they are: they are not walls.
        (x, y): the points in the world."""
        keep = nearest_dist2(x, y, mates) > (self.sim.robot.radius + 0.05) ** 2
        if keep.all():
            return points, x, y
        rows = np.flatnonzero(keep)
        frame.points, frame.times = np.take(frame.points, rows, axis=0), frame.times[rows]
        frame.intensity, frame.sensor = frame.intensity[rows], frame.sensor[rows]
        frame.origin = np.take(frame.origin, rows, axis=0)
        return np.take(points, rows, axis=0), x[rows], y[rows]

    def _bodies(self, mates, heard, stamp: float, T_world_base, points, x, y
                ) -> np.ndarray | None:
        """(N,) bool: the points no higher than a body that lie within a body's reach of where
        a teammate said it was, that reach grown by how far it may have driven between its
        word and the frame (at most 1 s at full speed): the cloud leaves them out. The grid
        keeps its narrower cut (`_without`), where free rays clear what a body left; the cloud
        keeps every return it is given, and a teammate's word is up to half a second old, so
        a body that drove past a LiDAR left a trail of points along its way (in the demo's
        mission, each robot's cloud had walls where the others' had floor there)."""
        robot = self.sim.robot
        top = robot.ground_clearance + robot.height + 0.05
        low = points @ T_world_base[2, :3] + T_world_base[2, 3] <= top
        if not low.any():
            return None
        near = np.zeros(len(points), bool)
        for (px, py), t in zip(mates, heard, strict=True):
            reach = robot.radius + _CLOUD_MARGIN + robot.max_speed * min(abs(stamp - t), 1.0)
            near |= (x - px) ** 2 + (y - py) ** 2 <= reach ** 2
        drop = low & near
        return drop if drop.any() else None

    def pose(self, now: float) -> tuple[float, float, float]:
        """World (x, y, yaw) at `now`: the last mapped pose moved on by dead reckoning."""
        key = (now, self._pose_stamp, len(self.motion))
        if self._pose_cache[0] != key:
            dx, dy, dyaw = self.motion.relative_one(self._pose_stamp, now)
            T = self.T_world_odom @ self._pose_odom @ planar_matrix(dx, dy, dyaw)
            self._pose_cache = (key, to_planar_xyyaw(T))
        return self._pose_cache[1]

    def look(self, stamp: float, sight: Sight) -> None:
        """Mark where the camera has looked clear, with the pose estimate at the image's time,
        and the floor under the robot itself: no victim lies there."""
        x, y, yaw = self.pose(stamp)
        c, s = math.cos(yaw), math.sin(yaw)
        eye = np.array([x + c * sight.origin[0] - s * sight.origin[1],
                        y + s * sight.origin[0] + c * sight.origin[1]])
        # One cell further: a ray's samples stop short of the cell its end lies in.
        reach = sight.range[:, None] + self.viewed.resolution
        ends = eye + reach * np.stack([np.cos(yaw + sight.bearing),
                                       np.sin(yaw + sight.bearing)], axis=1)
        around = np.linspace(0, 2 * math.pi, 8, endpoint=False)
        body = np.array([x, y]) + self.sim.robot.radius * np.stack([np.cos(around),
                                                                    np.sin(around)], axis=1)
        ends = np.concatenate([ends, body])
        origins = np.concatenate([np.broadcast_to(eye, (len(sight.range), 2)),
                                  np.broadcast_to((x, y), (len(body), 2))])
        self.viewed.update(origins, ends, hits=np.zeros(len(ends), bool))
        self.viewed_changed = True


def to_planar_xyyaw(T: np.ndarray) -> tuple[float, float, float]:
    """(x, y, yaw) of `to_planar(T)`, in Python floats (its yaw from its own cos and sin)."""
    yaw = math.atan2(T[1, 0], T[0, 0])
    return float(T[0, 3]), float(T[1, 3]), math.atan2(math.sin(yaw), math.cos(yaw))
