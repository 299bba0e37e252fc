"""A JetBot-class differential-drive robot: motion with collisions, wheel encoders, wheel odometry.

The robot moves kinematically in small steps; PyBullet's collision queries decide whether a
step is allowed, so it cannot pass through walls, furniture, victims or other robots. When it is
blocked its wheels still turn: the encoders count travel that did not happen, as real ones do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.config import RobotConfig, WheelConfig
from sim.world import RobotBody, World


@dataclass
class StepResult:
    blocked: bool
    by_robot: int | None = None  # the other robot the step would have run into


class DiffDriveRobot:
    """One robot in a World. `pose` is simulator truth, for evaluation and the route driver."""

    def __init__(self, world: World, pose: tuple[float, float, float], *, config: RobotConfig,
                 wheels: WheelConfig, rng: np.random.Generator):
        self.world = world
        self.config = config
        self.wheels = wheels
        self.rng = rng
        self.body: RobotBody = world.add_robot(pose, config)
        self.pose = tuple(float(v) for v in pose)
        # The true wheels differ a little from the nominal ones the odometry assumes.
        # Python floats, left and right: the mission steps every robot every few milliseconds
        # of simulated time, and numpy's per-call cost on two numbers exceeds the arithmetic.
        self._true_radius = (wheels.radius * (1 + rng.normal(0, wheels.radius_error, 2))).tolist()
        self._true_base = wheels.base * (1 + rng.normal(0, wheels.base_error))
        self._wheel_angle = [0.0, 0.0]   # radians turned
        self._tick_noise = [0.0, 0.0]

    @property
    def index(self) -> int:
        return self.body.index

    def step(self, v: float, w: float, dt: float) -> StepResult:
        """Drive at speed v (m/s) and turn rate w (rad/s), clipped to the robot's limits."""
        cfg, wh = self.config, self.wheels
        v = min(max(float(v), -cfg.max_speed), cfg.max_speed)
        w = min(max(float(w), -cfg.max_turn_rate), cfg.max_turn_rate)
        # The motor controller turns the wheels for the nominal geometry.
        turn_l = (v - w * wh.base / 2) / wh.radius * dt
        turn_r = (v + w * wh.base / 2) / wh.radius * dt
        self._wheel_angle = [self._wheel_angle[0] + turn_l, self._wheel_angle[1] + turn_r]
        self._tick_noise = self.rng.normal(0, wh.tick_noise, 2).tolist()  # this reading's jitter
        slip_l, slip_r = (min(abs(s), 0.5) for s in self.rng.normal(0, wh.slip, 2).tolist())
        left = turn_l * self._true_radius[0] * (1 - slip_l)
        right = turn_r * self._true_radius[1] * (1 - slip_r)
        ds, dyaw = (left + right) / 2, (right - left) / self._true_base
        x, y, yaw = self.pose
        mid = yaw + dyaw / 2
        proposal = (x + ds * math.cos(mid), y + ds * math.sin(mid), _wrap(yaw + dyaw))
        self.world.place(self.body, proposal)
        hit = self.world.touching(self.body)
        if hit is not None:
            self.world.place(self.body, self.pose)
            return StepResult(blocked=True, by_robot=hit if isinstance(hit, int) else None)
        self.pose = proposal
        return StepResult(blocked=False)

    def encoder_ticks(self) -> np.ndarray:
        """(2,) int64 left and right encoder counts since the start."""
        per_rev = self.wheels.ticks_per_rev
        return np.array([math.floor(angle / (2 * math.pi) * per_rev + noise) for angle, noise
                         in zip(self._wheel_angle, self._tick_noise, strict=True)],
                        dtype=np.int64)


class WheelOdometry:
    """Dead reckoning from encoder counts with the nominal wheel geometry."""

    def __init__(self, wheels: WheelConfig, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        self.wheels = wheels
        self.pose = tuple(float(v) for v in pose)
        self._last: list[int] | None = None

    def update(self, ticks: np.ndarray) -> np.ndarray:
        """Integrate new counts; returns the body-frame increment (dx, dy, dyaw) since last call."""
        ticks = np.asarray(ticks, dtype=np.int64).tolist()
        if self._last is None:
            self._last = ticks
            return np.zeros(3)
        per_tick, radius = 2 * math.pi / self.wheels.ticks_per_rev, self.wheels.radius
        left = (ticks[0] - self._last[0]) * per_tick * radius
        right = (ticks[1] - self._last[1]) * per_tick * radius
        self._last = ticks
        ds, dyaw = (left + right) / 2, (right - left) / self.wheels.base
        dx, dy = ds * math.cos(dyaw / 2), ds * math.sin(dyaw / 2)
        x, y, yaw = self.pose
        c, s = math.cos(yaw), math.sin(yaw)
        self.pose = (x + c * dx - s * dy, y + s * dx + c * dy, _wrap(yaw + dyaw))
        return np.array([dx, dy, dyaw])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
