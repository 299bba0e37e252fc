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
        self._keys = np.empty(0, dtype=np.int64)
        self._sums = np.empty((0, 4))    # x, y, z, intensity
        self._counts = np.empty(0, dtype=np.int64)
        self._first = np.empty(0)        # time each voxel was first seen
        self._pending: list[np.ndarray] = []
        self._pending_n = 0

    def add(self, points: np.ndarray, intensity: np.ndarray, stamp: float = 0.0) -> None:
        """Add world points (N, 3) with their intensity (N,), seen at `stamp`."""
        if len(points) == 0:
            return
        self._pending.append(np.column_stack([points, intensity,
                                              np.full(len(points), stamp)]).astype(np.float64))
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
        # Only the batch is sorted: the voxels so far are kept sorted, so the new ones are
        # merged in (a stable sort of two sorted runs is one linear merge).
        batch, inverse = np.unique(keys, return_inverse=True)
        old = self._keys
        at = np.searchsorted(old, batch)
        seen = at < len(old)
        seen[seen] = old[at[seen]] == batch[seen]
        fresh = batch[~seen]
        merged = np.concatenate([old, fresh])
        order = np.argsort(merged, kind="stable")
        rank = np.empty(len(merged), dtype=np.int64)
        rank[order] = np.arange(len(merged))
        slot = np.empty(len(batch), dtype=np.int64)   # each batch voxel's place in `uniq`
        slot[seen] = rank[at[seen]]
        slot[~seen] = rank[len(old):]
        inverse = slot[inverse.reshape(-1)]
        uniq = merged[order]
        sums = np.zeros((len(uniq), 4))
        counts = np.zeros(len(uniq), dtype=np.int64)
        first = np.full(len(uniq), np.inf)
        kept = rank[:len(old)]
        sums[kept] = self._sums
        counts[kept] = self._counts
        first[kept] = self._first
        for j in range(4):
            sums[:, j] += np.bincount(inverse, weights=new[:, j], minlength=len(uniq))
        counts += np.bincount(inverse, minlength=len(uniq))
        np.minimum.at(first, inverse, new[:, 4])
        self._keys, self._sums, self._counts, self._first = uniq, sums, counts, first

    def __len__(self) -> int:
        self._fold()
        return len(self._keys)

    def cloud(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(M, 3) float32 voxel means and the fields {'intensity', 'robot', 'first_seen'} for
        PCD export."""
        self._fold()
        means = self._sums / np.maximum(self._counts, 1)[:, None]
        fields = {"intensity": means[:, 3].astype(np.float32),
                  "robot": np.full(len(means), self.robot, dtype=np.uint16),
                  "first_seen": self._first.astype(np.float32)}
        return means[:, :3].astype(np.float32), fields

    def to_open3d(self):
        """The map as an Open3D tensor PointCloud with `intensity` and `robot` attributes."""
        import open3d as o3d

        points, fields = self.cloud()
        cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(points))
        cloud.point["intensity"] = o3d.core.Tensor(fields["intensity"][:, None])
        cloud.point["robot"] = o3d.core.Tensor(fields["robot"].astype(np.int32)[:, None])
        return cloud
