"""Bring a robot's two LiDARs into one frame in its base frame, one frame per 3D sweep.

Any object with the attributes of `Sweep` can be fed in: the simulator's LidarFrame, or a sweep
read from a ROS bag. Points that are NaN or inf, or whose timestamps are not finite, are dropped
with a warning; empty sweeps are fine.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

log = logging.getLogger(__name__)

SENSOR_2D, SENSOR_3D = 0, 1


class Sweep(Protocol):
    sensor: str            # "lidar_2d" or "lidar_3d"
    stamp: float           # time of the sweep's first point
    period: float          # duration of the sweep
    points: np.ndarray     # (N, 3) in the sensor frame, each at its own instant
    times: np.ndarray      # (N,) seconds
    intensity: np.ndarray  # (N,)
    T_robot_sensor: np.ndarray  # (4, 4)


@dataclass
class BaseFrame:
    """Points of both sensors over [stamp, stamp + period), in the robot's base frame at each
    point's own instant (not yet deskewed). origin: (N, 3) the sensor origin of each point."""

    stamp: float
    period: float
    points: np.ndarray
    times: np.ndarray
    intensity: np.ndarray
    sensor: np.ndarray
    origin: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def clean(sweep: Sweep) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Finite points with finite times: (points (N, 3) float64, times, intensity)."""
    points = np.asarray(sweep.points, dtype=np.float64).reshape(-1, 3)
    times = np.asarray(sweep.times, dtype=np.float64).reshape(-1)
    intensity = np.asarray(sweep.intensity, dtype=np.float32).reshape(-1)
    if not (len(times) == len(points) == len(intensity)):
        log.warning("%s sweep at %.3f s: %d points, %d times, %d intensities; skipped",
                    sweep.sensor, sweep.stamp, len(points), len(times), len(intensity))
        return np.empty((0, 3)), np.empty(0), np.empty(0, np.float32)
    if np.isfinite(points).all() and np.isfinite(times).all():
        return points, times, intensity   # the usual case, without copying (nor a test by row)
    good = np.isfinite(points).all(axis=1) & np.isfinite(times)
    log.warning("%s sweep at %.3f s: dropped %d points that are NaN/inf or have no valid "
                "time", sweep.sensor, sweep.stamp, int((~good).sum()))
    return points[good], times[good], intensity[good]


def _in_base(sweep: Sweep) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A sweep's finite points in the base frame, their times and intensity, and the sensor's
    origin (3,) there."""
    points, times, intensity = clean(sweep)
    T = np.asarray(sweep.T_robot_sensor, dtype=np.float64)
    return points @ T[:3, :3].T + T[:3, 3], times, intensity, T[:3, 3]


def frame_2d(sweep: Sweep) -> BaseFrame:
    """A 2D sweep alone as a frame in the base frame (a robot without the 3D LiDAR)."""
    points, times, intensity, origin = _in_base(sweep)
    n = len(points)
    return BaseFrame(stamp=sweep.stamp, period=sweep.period, points=points, times=times,
                     intensity=intensity, sensor=np.full(n, SENSOR_2D, np.uint8),
                     origin=np.tile(origin, (n, 1)))


class FrameAssembler:
    """Pairs each 3D sweep with the 2D points measured during it; emits frames in time order.

    A 3D sweep is released once the 2D sensor has covered its whole time window (or at flush);
    with `with_2d=False` (a robot without the 2D LiDAR) at once. With `with_3d=False` (a robot
    with the 2D LiDAR alone) each 2D sweep is a frame of its own.
    """

    def __init__(self, *, with_2d: bool = True, with_3d: bool = True):
        if not (with_2d or with_3d):
            raise ValueError("a frame needs one of the two LiDARs")
        self._with_2d, self._with_3d = with_2d, with_3d
        self._pending: deque[Sweep] = deque()
        self._flat: deque[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = deque()
        self._covered = -np.inf

    def add(self, sweep: Sweep) -> list[BaseFrame]:
        if not self._with_3d:
            return [frame_2d(sweep)] if sweep.sensor == "lidar_2d" else []
        if sweep.sensor == "lidar_2d":
            self._flat.append(_in_base(sweep))
            self._covered = max(self._covered, sweep.stamp + sweep.period)
        else:
            self._pending.append(sweep)
        return self._release(final=False)

    def flush(self) -> list[BaseFrame]:
        return self._release(final=True)

    def _release(self, *, final: bool) -> list[BaseFrame]:
        out = []
        while self._pending and (final or not self._with_2d or
                                 self._pending[0].stamp + self._pending[0].period <= self._covered):
            out.append(self._combine(self._pending.popleft()))
        return out

    def _combine(self, sweep: Sweep) -> BaseFrame:
        start, end = sweep.stamp, sweep.stamp + sweep.period
        points, times, intensity, origin = _in_base(sweep)
        parts = [(points, times, intensity, np.full(len(times), SENSOR_3D, np.uint8),
                  np.tile(origin, (len(times), 1)))]
        for p2, t2, i2, o2 in self._flat:
            inside = (t2 >= start) & (t2 < end)
            if inside.any():
                parts.append((np.compress(inside, p2, axis=0), t2[inside], i2[inside],
                              np.full(int(inside.sum()), SENSOR_2D, np.uint8),
                              np.tile(o2, (int(inside.sum()), 1))))
        # 2D sweeps that ended before this window are no longer needed.
        while self._flat and (len(self._flat[0][1]) == 0 or self._flat[0][1].max() < start):
            self._flat.popleft()
        p, t, i, s, o = (np.concatenate(col) for col in zip(*parts, strict=True))
        order = np.argsort(t, kind="stable")
        # np.take and np.compress: rows of 3 gathered two to three times as fast as by p[order].
        return BaseFrame(stamp=start, period=sweep.period, points=np.take(p, order, axis=0),
                         times=t[order], intensity=i[order], sensor=s[order],
                         origin=np.take(o, order, axis=0))
