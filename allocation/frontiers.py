"""Frontiers: free cells next to unknown ones, clustered, with a goal and an information gain.

Grids follow ROS values (-1 unknown, 0 free, 100 occupied); row index = y, column index = x;
`origin` is the world (x, y) of the corner of cell (0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from allocation.errors import AllocationError, finite_point

UNKNOWN, FREE, OCCUPIED = -1, 0, 100
_EIGHT = np.ones((3, 3), dtype=bool)
_RAYS = 48  # rays cast from a goal to count the unknown cells it would reveal


@dataclass(repr=False, eq=False)
class Frontier:
    """id: index in the list; cells: (K, 2) int (row, col); centroid and goal: world (x, y);
    goal lies on a frontier cell (free, so reachable from the known free space next to it);
    value: V, the unknown area (m^2) within sensor range visible from the goal."""

    id: int
    cells: np.ndarray
    centroid: tuple[float, float]
    goal: tuple[float, float]
    value: float

    @property
    def size(self) -> int:
        return len(self.cells)

    def __repr__(self) -> str:
        # The cells are summed up by their number: a frontier can hold thousands.
        point = "({:.3f}, {:.3f})".format
        return (f"Frontier(id={self.id}, size={self.size}, centroid={point(*self.centroid)}, "
                f"goal={point(*self.goal)}, value={self.value:.3f})")


def dilate(mask: np.ndarray, structure: np.ndarray) -> np.ndarray:
    """Binary dilation of `mask` by the centred `structure`, nothing beyond the border: as
    scipy.ndimage.binary_dilation, with OpenCV's (some 30x faster on planning grids)."""
    return cv2.dilate(np.asarray(mask, np.uint8), np.asarray(structure, np.uint8)) > 0


def check_grid(grid: np.ndarray, resolution: float, origin) -> np.ndarray:
    grid = np.asarray(grid)
    if grid.ndim != 2 or grid.size == 0:
        raise AllocationError(f"grid must be a non-empty 2D array, got shape {grid.shape}")
    if not ((grid == UNKNOWN) | (grid == FREE) | (grid == OCCUPIED)).all():
        raise AllocationError("grid values must be -1 (unknown), 0 (free) or 100 (occupied); "
                              "a grid of occupancy probabilities (0-100, as in "
                              "nav_msgs/OccupancyGrid) goes through allocation.trinary first")
    if not resolution > 0:
        raise AllocationError(f"resolution must be positive, got {resolution}")
    if finite_point(origin) is None:
        raise AllocationError(f"origin must be a finite (x, y), got {origin}")
    return grid


def trinary(values: np.ndarray, *, occupied_thresh: float = 0.65,
            free_thresh: float = 0.25) -> np.ndarray:
    """A grid of occupancy probabilities in percent (0-100, -1 unknown: the data of a ROS
    nav_msgs/OccupancyGrid, such as a SLAM node publishes) as the -1/0/100 grid the rest of
    this package takes, by nav2's trinary thresholds: free at or below `free_thresh`,
    occupied at or above `occupied_thresh`, unknown in between."""
    values = np.asarray(values)
    if values.ndim != 2 or values.size == 0 or not np.issubdtype(values.dtype, np.number):
        raise AllocationError(f"trinary: values must be a non-empty 2D array of numbers, got "
                              f"shape {values.shape} of {values.dtype}")
    if not 0 <= free_thresh < occupied_thresh <= 1:   # False for NaN too
        raise AllocationError(f"trinary: thresholds must satisfy 0 <= free_thresh < "
                              f"occupied_thresh <= 1, got {free_thresh} and {occupied_thresh}")
    bad = ~(((values >= 0) & (values <= 100)) | (values == UNKNOWN))
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise AllocationError(f"trinary: values must be -1 (unknown) or 0-100 (percent), got "
                              f"{values[row, col]} at row {row}, column {col}")
    out = np.full(values.shape, UNKNOWN, np.int8)
    out[(values >= 0) & (values <= 100 * free_thresh)] = FREE
    out[values >= 100 * occupied_thresh] = OCCUPIED
    return out


def check_options(min_size: int, sensor_range: float) -> None:
    if isinstance(min_size, bool) or not isinstance(min_size, (int, np.integer)) or min_size < 1:
        raise AllocationError(f"min_size must be a whole number of cells >= 1, got {min_size!r}")
    if not (isinstance(sensor_range, (int, float, np.number)) and 0 < sensor_range < np.inf):
        raise AllocationError(f"sensor_range must be a positive finite distance (m), got "
                              f"{sensor_range!r}")


def find_frontiers(grid: np.ndarray, *, resolution: float, origin: tuple[float, float],
                   min_size: int = 5, sensor_range: float = 4.0) -> list[Frontier]:
    """Frontier clusters (8-connected) of at least `min_size` cells, largest value first."""
    grid = check_grid(grid, resolution, origin)
    check_options(min_size, sensor_range)
    free = grid == FREE
    if not free.any():
        raise AllocationError("grid has no free cell: nothing is known yet")
    near_unknown = dilate(grid == UNKNOWN, _EIGHT)
    frontier = free & near_unknown
    labels, count = ndimage.label(frontier, structure=_EIGHT)
    if count == 0:
        return []
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    keep = np.nonzero(sizes[1:] >= min_size)[0] + 1
    rows, cols = np.nonzero(labels)
    order = np.argsort(labels[rows, cols], kind="stable")
    rows, cols = rows[order], cols[order]
    bounds = np.searchsorted(labels[rows, cols], np.arange(count + 2))
    out = []
    for label in keep:
        cells = np.stack([rows[bounds[label]:bounds[label + 1]],
                          cols[bounds[label]:bounds[label + 1]]], axis=1)
        out.append(frontier_of(grid, cells, resolution=resolution, origin=origin,
                               sensor_range=sensor_range))
    out.sort(key=lambda f: (-f.value, f.goal))
    for i, f in enumerate(out):
        f.id = i
    return out


def frontier_of(grid: np.ndarray, cells: np.ndarray, *, resolution: float,
                origin: tuple[float, float], sensor_range: float = 4.0) -> Frontier:
    """The frontier of `cells` ((K, 2) row, col, free cells next to unknown ones; K >= 1) of
    `grid`: its goal the cell nearest the cells' centroid (a centroid may lie in a wall), its
    value V counted from there."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    centre = cells.mean(axis=0)
    g = cells[np.argmin(((cells - centre) ** 2).sum(axis=1))]
    def to_world(rc):
        return (float(origin[0] + (rc[1] + 0.5) * resolution),
                float(origin[1] + (rc[0] + 0.5) * resolution))
    return Frontier(id=0, cells=cells, centroid=to_world(centre), goal=to_world(g),
                    value=_visible_unknown(grid, g, sensor_range / resolution) * resolution ** 2)


def _visible_unknown(grid: np.ndarray, cell: np.ndarray, reach: float) -> int:
    """Distinct unknown cells that rays from `cell` reach before an occupied cell."""
    h, w = grid.shape
    angles = np.linspace(0, 2 * np.pi, _RAYS, endpoint=False)
    steps = np.arange(1, int(reach) + 1, dtype=np.float64) * 0.7
    steps = steps[steps <= reach]
    r = cell[0] + 0.5 + np.outer(np.sin(angles), steps)
    c = cell[1] + 0.5 + np.outer(np.cos(angles), steps)
    ri, ci = r.astype(np.int64), c.astype(np.int64)
    inside = (ri >= 0) & (ri < h) & (ci >= 0) & (ci < w)
    values = np.full(ri.shape, OCCUPIED, dtype=grid.dtype)
    values[inside] = grid[ri[inside], ci[inside]]
    # A ray stops at its first occupied cell (or the grid's edge).
    blocked = np.cumsum(values == OCCUPIED, axis=1) > 0
    seen = (values == UNKNOWN) & ~blocked
    return int(np.unique(ri[seen] * w + ci[seen]).size)
