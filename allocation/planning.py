"""Shortest paths on an occupancy grid (8-connected free cells), with scipy's Dijkstra.

Used for the path-length distance option of the allocator (d of eq. 9 as the robot would drive
it) and for paths to goals. Unknown and occupied cells are not traversed; `inflate` (m) keeps
paths that far from obstacles. The graph holds each edge both ways, so the searches run it as a
directed one: scipy's undirected search would scan every edge twice for the same answer.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from allocation.errors import AllocationError
from allocation.frontiers import FREE, OCCUPIED, check_grid, dilate

_STEPS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


class GridGraph:
    """The free cells of a grid as a graph; distances in metres."""

    def __init__(self, grid: np.ndarray, *, resolution: float, origin, inflate: float = 0.0):
        grid = check_grid(grid, resolution, origin)
        if not 0 <= inflate < math.inf:   # False for NaN too
            raise AllocationError(f"inflate must be a distance >= 0 (m), got {inflate!r}")
        self.resolution, self.origin = resolution, (float(origin[0]), float(origin[1]))
        self.inflate = inflate
        free = grid == FREE
        if inflate > 0:
            free &= ~near_obstacles(grid == OCCUPIED, inflate, resolution)
        self.free = free
        h, w = free.shape
        n = int(free.sum())
        # 32-bit node numbers, as scipy's graph searches keep them: built in 64 bits, the
        # graph would be converted (twice the cost of building it).
        index = np.full((h + 2, w + 2), -1, dtype=np.int32)   # a border of -1 around the grid
        index[1:-1, 1:-1][free] = np.arange(n, dtype=np.int32)
        self.index = index[1:-1, 1:-1]
        self.cells = np.argwhere(free)  # (row, col) of each node, in node order
        # The graph straight in CSR form: each node's neighbours in _STEPS order, which is
        # ascending node order (nodes are numbered row by row), so the indices come sorted.
        # One gather in the flat bordered index: each node's 8 neighbours at fixed offsets.
        at = (self.cells[:, 0] + 1) * (w + 2) + self.cells[:, 1] + 1
        offsets = np.array([dr * (w + 2) + dc for dr, dc in _STEPS])
        neighbour = index.reshape(-1)[at[:, None] + offsets]
        edge = neighbour >= 0
        weight = np.array([math.hypot(dr, dc) * resolution for dr, dc in _STEPS])
        indptr = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(edge.view(np.uint8) @ np.ones(len(_STEPS), np.uint8), out=indptr[1:])
        self.graph = csr_matrix((np.broadcast_to(weight, edge.shape)[edge], neighbour[edge],
                                 indptr), shape=(n, n))

    def node(self, xy) -> int:
        """The graph node of the free cell at (or, if that is blocked, nearest to) `xy`."""
        if not (math.isfinite(xy[0]) and math.isfinite(xy[1])):
            raise AllocationError(f"position {tuple(xy)} is not a finite (x, y)")
        col = int(math.floor((xy[0] - self.origin[0]) / self.resolution))
        row = int(math.floor((xy[1] - self.origin[1]) / self.resolution))
        h, w = self.free.shape
        if 0 <= row < h and 0 <= col < w and self.index[row, col] >= 0:
            return int(self.index[row, col])
        if len(self.cells) == 0:
            raise AllocationError("the grid has no free cell to plan on")
        return int(np.argmin(((self.cells - (row, col)) ** 2).sum(axis=1)))

    def distances(self, sources: list, *, limit: float = math.inf) -> np.ndarray:
        """(S, H, W) path lengths from each source (x, y) to every cell; inf where unreachable
        or farther than `limit` (the search stops there: exact within it, and cheaper)."""
        nodes = [self.node(s) for s in sources]
        dist = dijkstra(self.graph, directed=True, indices=nodes, limit=limit)
        out = np.full((len(nodes), *self.free.shape), np.inf)
        out[:, self.free] = dist
        return out

    def distances_at(self, sources: list, cells: np.ndarray) -> np.ndarray:
        """(S, K) path lengths from each source (x, y) to each (row, col) of `cells`; inf where
        a cell is unreachable, blocked or off the grid. One search for all sources."""
        nodes = [self.node(s) for s in sources]
        dist = dijkstra(self.graph, directed=True, indices=nodes)
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        h, w = self.free.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
        node = np.full(len(cells), -1, dtype=np.int64)
        node[inside] = self.index[cells[inside, 0], cells[inside, 1]]
        out = np.full((len(nodes), len(cells)), np.inf)
        out[:, node >= 0] = dist[:, node[node >= 0]]
        return out

    def tree(self, start) -> PathTree:
        """Shortest paths from `start` to every free cell, to read many goals off one search."""
        a = self.node(start)
        dist, pred = dijkstra(self.graph, directed=True, indices=a, return_predecessors=True)
        return PathTree(self, a, dist, pred)

    def path(self, start, goal) -> tuple[np.ndarray, float]:
        """World waypoints (K, 2) of a shortest path from start to goal, and its length."""
        return self.tree(start).path(tuple(self.cells[self.node(goal)]))


def near_obstacles(blocked: np.ndarray, inflate: float, resolution: float) -> np.ndarray:
    """The cells whose centres lie within `inflate` (m, rounded up to whole cells) of a
    `blocked` cell's: where a path that keeps `inflate` from obstacles may not go."""
    r = int(math.ceil(inflate / resolution))
    disk = np.hypot(*np.mgrid[-r:r + 1, -r:r + 1]) <= r
    return dilate(blocked, disk)


class PathTree:
    """The result of `GridGraph.tree`: distances (metres) and paths from one start."""

    def __init__(self, graph: GridGraph, start: int, dist: np.ndarray, pred: np.ndarray):
        self.graph, self.start, self._dist, self._pred = graph, start, dist, pred
        self.distance = np.full(graph.free.shape, np.inf)
        self.distance[graph.free] = dist

    def nearest(self, xy, *, within: float, beyond: float = 0.0, by: str = "path"
                ) -> tuple[int, int] | None:
        """The reachable free cell (row, col) closest by path (`by="path"`) or to `xy` itself
        (`by="gap"`) among those whose centres lie between `beyond` and `within` metres of
        `xy`; None when there is none."""
        g = self.graph
        r = int(math.ceil(within / g.resolution)) + 1
        col = int(math.floor((xy[0] - g.origin[0]) / g.resolution))
        row = int(math.floor((xy[1] - g.origin[1]) / g.resolution))
        h, w = g.free.shape
        r0, r1, c0, c1 = max(row - r, 0), min(row + r + 1, h), max(col - r, 0), min(col + r + 1, w)
        if r0 >= r1 or c0 >= c1:
            return None
        rows, cols = np.mgrid[r0:r1, c0:c1]
        cx = g.origin[0] + (cols + 0.5) * g.resolution
        cy = g.origin[1] + (rows + 0.5) * g.resolution
        gap = np.hypot(cx - xy[0], cy - xy[1])
        cost = self.distance[r0:r1, c0:c1]
        if by == "gap":
            cost = np.where(np.isfinite(cost), gap, np.inf)
        d = np.where((gap <= within) & (gap >= beyond), cost, np.inf)
        k = int(np.argmin(d))
        if not np.isfinite(d.flat[k]):
            return None
        return int(rows.flat[k]), int(cols.flat[k])

    def path(self, cell: tuple[int, int]) -> tuple[np.ndarray, float]:
        """World waypoints (K, 2) from the start to free `cell`, and the length; empty and inf
        when unreachable."""
        g = self.graph
        h, w = g.free.shape
        if not (0 <= cell[0] < h and 0 <= cell[1] < w):
            raise AllocationError(f"cell {tuple(cell)} is outside the {h} x {w} grid")
        b = int(g.index[cell])
        if b < 0 or not np.isfinite(self._dist[b]):
            return np.empty((0, 2)), math.inf
        chain = [b]
        while chain[-1] != self.start:
            chain.append(self._pred[chain[-1]])
        cells = g.cells[chain[::-1]]
        xy = np.stack([g.origin[0] + (cells[:, 1] + 0.5) * g.resolution,
                       g.origin[1] + (cells[:, 0] + 0.5) * g.resolution], axis=1)
        return xy, float(self._dist[b])
