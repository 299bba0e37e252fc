"""Trajectories: timestamps and 4x4 poses, in the TUM format (`t x y z qx qy qz qw`) evo reads."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from digitize.atomic import write_text
from digitize.errors import MustaksheefError


class TrajectoryError(MustaksheefError):
    """A trajectory file that cannot be read."""


@dataclass
class Trajectory:
    """stamps: (N,) seconds; poses: (N, 4, 4) float64, T_world_robot."""

    stamps: np.ndarray
    poses: np.ndarray

    def __len__(self) -> int:
        return len(self.stamps)

    def path_length(self) -> float:
        steps = np.diff(self.poses[:, :3, 3], axis=0)
        return float(np.linalg.norm(steps, axis=1).sum())


def poses_from_planar(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, z: float = 0.0) -> np.ndarray:
    """(N,) x, y, yaw to (N, 4, 4) poses on the plane z = `z`."""
    n = len(x)
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.zeros((n, 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = x, y, z
    return T


def planar_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """The (4, 4) pose at (x, y) on the floor plane, heading `yaw`."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def to_planar(T: np.ndarray) -> np.ndarray:
    """The nearest pose on the floor plane: keep x, y and yaw; z, roll and pitch to zero."""
    return planar_matrix(T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0]))


def write_tum(path: str | os.PathLike, trajectory: Trajectory) -> None:
    q = Rotation.from_matrix(trajectory.poses[:, :3, :3]).as_quat()  # x y z w
    t = trajectory.poses[:, :3, 3]
    rows = np.column_stack([trajectory.stamps, t, q])
    lines = [" ".join(f"{v:.9f}" if i == 0 else f"{v:.9g}" for i, v in enumerate(r)) for r in rows]
    write_text(path, "".join(line + "\n" for line in lines))


def read_tum(path: str | os.PathLike) -> Trajectory:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise TrajectoryError(f"{path}: cannot read: {exc.strerror}") from exc
    rows = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 8:
            raise TrajectoryError(f"{path}: line {number}: expected 8 values, got {len(parts)}")
        try:
            row = [float(p) for p in parts]
        except ValueError:
            raise TrajectoryError(f"{path}: line {number}: not a number") from None
        # Poses are looked up by time (metrics associate stamps by binary search), so a
        # stamp going back, like a NaN or a quaternion of zero length, is refused here.
        if not all(math.isfinite(v) for v in row):
            raise TrajectoryError(f"{path}: line {number}: NaN or infinite value")
        if math.hypot(*row[4:8]) < 1e-9:
            raise TrajectoryError(f"{path}: line {number}: quaternion of zero length")
        if rows and row[0] < rows[-1][0]:
            raise TrajectoryError(f"{path}: line {number}: time {row[0]:g} s is before the "
                                  f"line before's {rows[-1][0]:g} s")
        rows.append(row)
    table = np.array(rows, dtype=np.float64).reshape(-1, 8)
    poses = np.tile(np.eye(4), (len(table), 1, 1))
    if len(table):
        poses[:, :3, :3] = Rotation.from_quat(table[:, 4:8]).as_matrix()
        poses[:, :3, 3] = table[:, 1:4]
    return Trajectory(stamps=table[:, 0], poses=poses)


class PoseHistory:
    """Planar poses (x, y, yaw) over increasing time, interpolated linearly (yaw unwrapped)."""

    def __init__(self):
        self._data = np.empty((256, 4))  # t, x, y, unwrapped yaw; grows by doubling
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, t: float, pose: tuple[float, float, float]) -> None:
        yaw = pose[2]
        if self._n:  # unwrap against the previous sample
            last = self._data[self._n - 1, 3]
            yaw = last + math.remainder(yaw - last, 2 * math.pi)
        if self._n == len(self._data):
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
        self._data[self._n] = (t, pose[0], pose[1], yaw)
        self._n += 1

    @property
    def times(self) -> np.ndarray:
        return self._data[:self._n, 0]

    def at(self, times: np.ndarray) -> np.ndarray:
        """(N, 3) x, y, yaw at `times` (held constant outside the recorded span)."""
        times = np.asarray(times, dtype=np.float64)
        d = self._data[:self._n]
        if self._n and times.size == 1:
            return np.array([self._at_one(float(times.reshape(-1)[0]))])
        if self._n and times.size:
            # Interpolate on the span the queries need: lookups near the end stay O(log N).
            lo = max(int(np.searchsorted(d[:, 0], times.min(), side="right")) - 1, 0)
            hi = int(np.searchsorted(d[:, 0], times.max(), side="left")) + 1
            d = d[lo:hi]
        return np.stack([np.interp(times, d[:, 0], d[:, k]) for k in (1, 2, 3)], axis=1)

    def _at_one(self, t: float) -> list[float]:
        """`at` for one time in Python floats, without numpy's per-call overhead (the mission
        asks every step, mostly for the newest pose)."""
        d, n = self._data, self._n
        k = n if t >= d[n - 1, 0] else int(np.searchsorted(d[:n, 0], t, side="right"))
        if k == 0 or k == n:
            return d[min(k, n - 1), 1:].tolist()
        (ta, xa, ya, yawa), (tb, xb, yb, yawb) = d[k - 1].tolist(), d[k].tolist()
        f = (t - ta) / (tb - ta) if tb > ta else 0.0
        return [xa + f * (xb - xa), ya + f * (yb - ya), yawa + f * (yawb - yawa)]

    def relative_one(self, t_ref: float, t: float) -> tuple[float, float, float]:
        """`relative` for one time, in Python floats."""
        if not self._n:
            raise ValueError("no poses yet")
        (rx, ry, ryaw), (x, y, yaw) = self._at_one(float(t_ref)), self._at_one(float(t))
        c, s = math.cos(ryaw), math.sin(ryaw)
        dx, dy = x - rx, y - ry
        return c * dx + s * dy, -s * dx + c * dy, yaw - ryaw

    def relative(self, t_ref: float, times: np.ndarray) -> np.ndarray:
        """(N, 3) planar motion from the pose at `t_ref` to the poses at `times`, in the frame
        of the pose at `t_ref` (how the body moved since then)."""
        times = np.asarray(times, dtype=np.float64)
        if self._n and times.size == 1:
            return np.array([self.relative_one(t_ref, float(times.flat[0]))])
        ref = self._at_one(float(t_ref)) if self._n else self.at(np.array([t_ref]))[0]
        c, s = math.cos(ref[2]), math.sin(ref[2])
        now = self.at(times)
        dx, dy = now[:, 0] - ref[0], now[:, 1] - ref[1]
        return np.stack([c * dx + s * dy, -s * dx + c * dy, now[:, 2] - ref[2]], axis=1)

