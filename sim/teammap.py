"""The grid a robot decides on: its own map merged with its teammates', and the cells it plans
on, with the teammates' bodies in them. Plain grids and points in, grids out."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from allocation.frontiers import FREE, OCCUPIED, dilate
from digitize.grid import OccupancyGrid
from digitize.merge import merge_grids


def team_grid(own: OccupancyGrid, mates: Sequence[OccupancyGrid], *,
              speck_cells: int) -> OccupancyGrid:
    """`own` (the robot's grid) merged with its teammates' grids (all in the world frame),
    cropped to what is known, with unknown specks of up to `speck_cells` filled
    (`fill_specks`)."""
    if not mates:
        return fill_specks(own, speck_cells)
    team = merge_grids([(g, np.eye(4)) for g in (own, *mates)])
    # What this robot has seen itself wins: where maps disagree (a wall's edge cell, a
    # teammate seen as an obstacle) their votes would cancel into unknown, and unknown
    # cells in explored space are frontiers that never go away.
    r0, c0 = np.round((np.asarray(own.origin) - team.origin) / team.resolution
                      ).astype(int)[::-1]
    h, w = own.shape
    view = team.data[r0:r0 + h, c0:c0 + w]
    known = own.data != -1
    view[known] = own.data[known]
    return fill_specks(team.cropped(margin=3), speck_cells)


def fill_specks(grid: OccupancyGrid, max_cells: int) -> OccupancyGrid:
    """Unknown specks in open space (gaps between the diverging rays of a far scan) are free:
    otherwise every gap between two rays is a frontier, and a wall to the planner. A speck
    that touches an obstacle may be part of it and stays unknown."""
    unknown = grid.data == -1
    labels, count = ndimage.label(unknown)
    if count == 0:
        return grid
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    sizes[0] = max_cells + 1
    speck = (sizes <= max_cells)[labels]
    near_obstacle = dilate(grid.data == OCCUPIED, np.ones((3, 3)))
    speck &= ~np.isin(labels, np.unique(labels[near_obstacle & speck]))
    if not speck.any():
        return grid
    data = grid.data.copy()
    data[speck] = FREE
    return OccupancyGrid(data, grid.resolution, grid.origin)


def with_bodies(grid: OccupancyGrid, positions: Sequence[tuple[float, float]], *,
                radius: float) -> np.ndarray:
    """A copy of `grid`'s cells with those whose centres lie within `radius` of a position
    (a teammate's body, where it last said it was) made obstacles."""
    data = grid.data.copy()
    for xy in positions:
        window, distance = grid.around(xy, radius + grid.resolution)
        data[window][distance < radius] = OCCUPIED
    return data
