"""Point-in-polygon by the even-odd ray-crossing rule (the paper's eqs. 1-8), vectorized.

A ray from the point towards +x crosses the polygon's boundary an odd number of times exactly
when the point is inside. Each edge (a, b) is taken as half-open in y - it counts when
(a.y > p.y) != (b.y > p.y) - so a ray through a vertex counts that vertex once, and horizontal
edges never count. Points exactly on the boundary: on a left or bottom edge they are inside, on
a right or top edge outside (as pixel centres are rasterized), so polygons that share an edge
never both claim a point on it.
"""

from __future__ import annotations

import numpy as np

from allocation.errors import AllocationError


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(N,) bool: which of `points` (N, 2) lie inside `polygon` (M, 2) vertices, M >= 3.

    The polygon may be concave and need not repeat its first vertex; self-intersecting ones get
    the even-odd answer.
    """
    points = np.asarray(points, dtype=np.float64)
    polygon = np.asarray(polygon, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise AllocationError(f"points must be (N, 2), got {points.shape}")
    if polygon.ndim != 2 or polygon.shape[1] != 2 or len(polygon) < 3:
        raise AllocationError(f"polygon must be (M >= 3, 2) vertices, got {polygon.shape}")
    if not (np.isfinite(points).all() and np.isfinite(polygon).all()):
        raise AllocationError("points and polygon must be finite")
    inside = np.zeros(len(points), dtype=bool)
    y_lo, y_hi = polygon[:, 1].min(), polygon[:, 1].max()
    if len(points) == 0 or y_hi == y_lo:
        return inside
    # Bin the points by y (a linear-time radix sort of 16-bit bin numbers), so that each edge
    # reads one contiguous run of points: those in the bins its y-span touches.
    bins = 1024
    scale = bins / (y_hi - y_lo)
    key = np.clip((points[:, 1] - y_lo) * scale, -1, bins).astype(np.int16) + 1
    order = np.argsort(key, kind="stable")
    starts = np.searchsorted(key[order], np.arange(bins + 3))
    x, y = points[order, 0], points[order, 1]
    crossed = np.zeros(len(points), dtype=bool)
    for (ax, ay), (bx, by) in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        if ay == by:
            continue  # horizontal edges never cross a horizontal ray
        lo, hi = min(ay, by), max(ay, by)
        i0 = starts[int((lo - y_lo) * scale) + 1]
        i1 = starts[min(int((hi - y_lo) * scale) + 2, bins + 2)]
        ys, xs = y[i0:i1], x[i0:i1]
        # (ay > py) != (by > py)  <=>  lo <= py < hi; then: is the crossing right of the point?
        hit = (ys >= lo) & (ys < hi) & (xs < ax + (ys - ay) * ((bx - ax) / (by - ay)))
        crossed[i0:i1] ^= hit
    inside[order] = crossed
    return inside


def polygon_mask(polygon: np.ndarray, *, shape: tuple[int, int], resolution: float,
                 origin: tuple[float, float]) -> np.ndarray:
    """(H, W) bool grid mask of the cells whose centres lie inside `polygon` (world metres)."""
    h, w = shape
    xs = origin[0] + (np.arange(w) + 0.5) * resolution
    ys = origin[1] + (np.arange(h) + 0.5) * resolution
    gx, gy = np.meshgrid(xs, ys)
    inside = points_in_polygon(np.stack([gx.ravel(), gy.ravel()], axis=1), polygon)
    return inside.reshape(h, w)
