"""Accumulating clouds into a voxel-thinned map.

Points are binned into cubic voxels and each voxel keeps the mean position and intensity of all
the points that ever fell in it (exact running sums, so the order of batches does not matter),
and when it was first seen (so that a replay can grow the map as the robot saw it).
"""

from __future__ import annotations

import numpy as np

_BATCH = 400_000  # points buffered before they are folded into the voxels


class VoxelMap:
    """A world-frame map, one point per `voxel` (metres), carrying intensity and robot id."""

    def __init__(self, voxel: float, *, robot: int = 0):
        if voxel <= 0:
            raise ValueError("voxel must be positive")
        self.voxel = voxel
        self.robot = robot
        # Each voxel has a fixed row in the sums, in the order voxels were first folded in; the
        # keys are kept sorted beside the rows they name, so a fold only looks the batch up.
        self._keys = np.empty(0, dtype=np.int64)   # sorted
        self._rows = np.empty(0, dtype=np.int64)   # the row of each key
        self._sums = np.empty((0, 4))    # x, y, z, intensity
        self._counts = np.empty(0, dtype=np.int64)
        self._first = np.empty(0)        # time each voxel was first seen (rows grow by doubling)
        self._pending: list[np.ndarray] = []
        self._pending_n = 0

    def add(self, points: np.ndarray, intensity: np.ndarray, stamp: float = 0.0) -> None:
        """Add world points (N, 3) with their intensity (N,), seen at `stamp`."""
        if len(points) == 0:
            return
        self._pending.append(np.column_stack([points, intensity, np.full(len(points), stamp)]
                                             ).astype(np.float64, copy=False))
        self._pending_n += len(points)
        if self._pending_n >= _BATCH:
            self._fold()

    def _fold(self) -> None:
        if not self._pending:
            return
        new = np.concatenate(self._pending)
        self._pending, self._pending_n = [], 0
        cells = np.floor(new[:, :3] / self.voxel).astype(np.int64)
        # 21 bits per axis: +-1 M voxels, i.e. +-30 km at 3 cm.
        keys = ((cells[:, 0] + (1 << 20)) << 42) | ((cells[:, 1] + (1 << 20)) << 21) | \
            (cells[:, 2] + (1 << 20))
        batch, inverse = np.unique(keys, return_inverse=True)
        inverse = inverse.reshape(-1)
        # The batch's voxels already known, and the new ones (given the next rows).
        at = np.searchsorted(self._keys, batch)
        seen = at < len(self._keys)
        seen[seen] = self._keys[at[seen]] == batch[seen]
        fresh = batch[~seen]
        known = len(self._keys)
        fresh_rows = np.arange(known, known + len(fresh))
        rows = np.empty(len(batch), dtype=np.int64)
        rows[seen] = self._rows[at[seen]]
        rows[~seen] = fresh_rows
        self._grow(known + len(fresh))
        # The new keys merged into the sorted ones: a stable sort of two sorted runs is one
        # linear merge.
        merged = np.concatenate([self._keys, fresh])
        order = np.argsort(merged, kind="stable")
        self._keys = merged[order]
        self._rows = np.concatenate([self._rows, fresh_rows])[order]
        # Each voxel's points summed in point order, then added to what it held.
        for j in range(4):
            self._sums[rows, j] += np.bincount(inverse, weights=new[:, j], minlength=len(batch))
        self._counts[rows] += np.bincount(inverse, minlength=len(batch))
        first = np.full(len(batch), np.inf)
        np.minimum.at(first, inverse, new[:, 4])
        self._first[rows] = np.minimum(self._first[rows], first)

    def _grow(self, n: int) -> None:
        """Room for `n` rows: zero sums and counts, first seen never."""
        if n <= len(self._counts):
            return
        size = max(n, 2 * len(self._counts), 1024)
        grow = size - len(self._counts)
        self._sums = np.concatenate([self._sums, np.zeros((grow, 4))])
        self._counts = np.concatenate([self._counts, np.zeros(grow, dtype=np.int64)])
        self._first = np.concatenate([self._first, np.full(grow, np.inf)])

    def __len__(self) -> int:
        self._fold()
        return len(self._keys)

    def cloud(self, *, since: float = 0.0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(M, 3) float32 voxel means, in the order of their keys (x, then y, then z cell),
        and the fields {'intensity', 'robot', 'first_seen'} for PCD export. first_seen is in
        seconds after `since`, as float32: a clock that reads 1.7e9 (a bag's stamps) would
        leave it 128 s coarse."""
        self._fold()
        rows = self._rows
        means = np.take(self._sums, rows, axis=0) / np.maximum(self._counts[rows], 1)[:, None]
        fields = {"intensity": means[:, 3].astype(np.float32),
                  "robot": np.full(len(means), self.robot, dtype=np.uint16),
                  "first_seen": (self._first[rows] - since).astype(np.float32)}
        return means[:, :3].astype(np.float32), fields

    def to_open3d(self):
        """The map as an Open3D tensor PointCloud with `intensity` and `robot` attributes."""
        import open3d as o3d

        points, fields = self.cloud()
        cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(points))
        cloud.point["intensity"] = o3d.core.Tensor(fields["intensity"][:, None])
        cloud.point["robot"] = o3d.core.Tensor(fields["robot"].astype(np.int32)[:, None])
        return cloud
