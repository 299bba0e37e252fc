"""The simulation loop of one robot: drive, read the wheel encoders, collect LiDAR sweeps.

Shared by `scan` and the benchmarks. What the robot's own software may use (LiDAR frames, wheel
odometry) and what only evaluation may use (the true pose history) are handed out separately.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from digitize.trajectory import PoseHistory
from sim.config import SimConfig
from sim.errors import RouteError, check_seed
from sim.lidar import DualLidar, LidarFrame
from sim.raycast import make_caster
from sim.robot import DiffDriveRobot, WheelOdometry
from sim.scene import Scene
from sim.world import World, connect

_STUCK_SECONDS = 1.0   # blocked this long without a break: the drive cannot go on


class Driver(Protocol):
    done: bool

    def command(self, t: float, pose: tuple[float, float, float]) -> tuple[float, float]:
        """(v, w) at time t for the robot at `pose`."""


@dataclass
class ScriptDriver:
    """Open-loop commands: [(duration s, v m/s, w rad/s), ...], for scripted test drives."""

    segments: list[tuple[float, float, float]]
    done: bool = False

    def command(self, t, pose):
        end = 0.0
        for duration, v, w in self.segments:
            end += duration
            if t < end:
                return v, w
        self.done = True
        return 0.0, 0.0


@dataclass
class RunLog:
    sim_time_s: float
    frames_2d: int
    frames_3d: int
    truth: PoseHistory     # evaluation only
    wheel: PoseHistory     # wheel odometry, in the odometry frame (starts at the origin)


def simulate(*, scene: Scene, config: SimConfig, seed: int, start: tuple[float, float, float],
             driver: Driver, on_frame: Callable[[LidarFrame, PoseHistory, PoseHistory], None],
             max_time: float, progress: Callable[[float], None] | None = None,
             world: World | None = None) -> RunLog:
    """Drive until `driver.done` (or RouteError when stuck or past `max_time`).

    on_frame(frame, wheel, truth) gets every sweep as it finishes: the wheel-odometry history
    (what the robot knows) and the true history (for evaluation only).
    """
    seed = check_seed(seed)
    world = world if world is not None else World(connect(), scene)
    robot = DiffDriveRobot(world, start, config=config.robot, wheels=config.wheels,
                           rng=np.random.default_rng([seed, 0, 0]))
    caster = make_caster(world, config.raycast, threads=config.threads)
    lidar = DualLidar(config.lidar_2d, config.lidar_3d)
    lidar_rng = np.random.default_rng([seed, 0, 1])
    odometry = WheelOdometry(config.wheels)
    odometry.update(robot.encoder_ticks())
    truth, wheel = PoseHistory(), PoseHistory()
    truth.append(0.0, robot.pose)
    wheel.append(0.0, odometry.pose)
    counts = {"lidar_2d": 0, "lidar_3d": 0}
    t, blocked_for, step = 0.0, 0.0, 0
    while not driver.done:
        # 1. Drive one step; read the encoders; record where the robot truly went.
        v, w = driver.command(t, robot.pose)
        moved = robot.step(v, w, config.dt)
        step += 1
        t = step * config.dt
        odometry.update(robot.encoder_ticks())
        truth.append(t, robot.pose)
        wheel.append(t, odometry.pose)
        blocked_for = blocked_for + config.dt if moved.blocked else 0.0
        if blocked_for >= _STUCK_SECONDS or t > max_time:
            x, y, _ = robot.pose
            why = "is stuck" if blocked_for >= _STUCK_SECONDS else "ran out of time"
            raise RouteError(f"route: the robot {why} at ({x:.2f}, {y:.2f}) after {t:.1f} s")
        # 2. Hand out every sweep that has finished.
        for frame in lidar.poll(t, truth, caster, robot=robot.index, rng=lidar_rng):
            counts[frame.sensor] += 1
            on_frame(frame, wheel, truth)
        if progress is not None and step % 10 == 0:
            progress(t)
    return RunLog(sim_time_s=t, frames_2d=counts["lidar_2d"], frames_3d=counts["lidar_3d"],
                  truth=truth, wheel=wheel)
