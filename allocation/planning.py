"""Shortest paths on an occupancy grid (8-connected free cells), with scipy's Dijkstra.

Used for the path-length distance option of the allocator (d of eq. 9 as the robot would drive
it) and for paths to goals. Unknown and occupied cells are not traversed; `inflate` (m) keeps
paths that far from obstacles.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from allocation.errors import AllocationError
from allocation.frontiers import FREE, OCCUPIED

_STEPS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


class GridGraph:
    """The free cells of a grid as a graph; distances in metres."""

    def __init__(self, grid: np.ndarray, *, resolution: float, origin, inflate: float = 0.0):
        self.resolution, self.origin = resolution, (float(origin[0]), float(origin[1]))
        free = np.asarray(grid) == FREE
        if inflate > 0:
            blocked = np.asarray(grid) == OCCUPIED
            r = int(math.ceil(inflate / resolution))
            disk = np.hypot(*np.mgrid[-r:r + 1, -r:r + 1]) <= r
            free &= ~ndimage.binary_dilation(blocked, structure=disk)
        self.free = free
        h, w = free.shape
        index = np.full(free.shape, -1, dtype=np.int64)
        index[free] = np.arange(free.sum())
        self.index = index
        src, dst, weight = [], [], []
        for dr, dc in _STEPS:
            a = index[max(dr, 0):h + min(dr, 0), max(dc, 0):w + min(dc, 0)]
            b = index[max(-dr, 0):h + min(-dr, 0), max(-dc, 0):w + min(-dc, 0)]
            ok = (a >= 0) & (b >= 0)
            src.append(b[ok])
            dst.append(a[ok])
            weight.append(np.full(int(ok.sum()), math.hypot(dr, dc) * resolution))
        n = int(free.sum())
        self.graph = csr_matrix((np.concatenate(weight), (np.concatenate(src),
                                                          np.concatenate(dst))), shape=(n, n))

    def node(self, xy) -> int:
        """The graph node of the free cell at (or, if that is blocked, nearest to) `xy`."""
        col = int(math.floor((xy[0] - self.origin[0]) / self.resolution))
        row = int(math.floor((xy[1] - self.origin[1]) / self.resolution))
        h, w = self.free.shape
        if 0 <= row < h and 0 <= col < w and self.index[row, col] >= 0:
            return int(self.index[row, col])
        rows, cols = np.nonzero(self.free)
        if len(rows) == 0:
            raise AllocationError("the grid has no free cell to plan on")
        k = int(np.argmin((rows - row) ** 2 + (cols - col) ** 2))
        return int(self.index[rows[k], cols[k]])

    def distances(self, sources: list) -> np.ndarray:
        """(S, H, W) path lengths from each source (x, y) to every cell; inf where unreachable."""
        nodes = [self.node(s) for s in sources]
        dist = dijkstra(self.graph, directed=False, indices=nodes)
        out = np.full((len(nodes), *self.free.shape), np.inf)
        out[:, self.free] = dist
        return out

    def path(self, start, goal) -> tuple[np.ndarray, float]:
        """World waypoints (K, 2) of a shortest path from start to goal, and its length."""
        a, b = self.node(start), self.node(goal)
        dist, pred = dijkstra(self.graph, directed=False, indices=a, return_predecessors=True)
        if not np.isfinite(dist[b]):
            return np.empty((0, 2)), math.inf
        chain = [b]
        while chain[-1] != a:
            chain.append(pred[chain[-1]])
        rows, cols = np.nonzero(self.free)
        cells = np.stack([rows, cols], axis=1)[chain[::-1]]
        xy = np.stack([self.origin[0] + (cells[:, 1] + 0.5) * self.resolution,
                       self.origin[1] + (cells[:, 0] + 0.5) * self.resolution], axis=1)
        return xy, float(dist[b])
