"""The grid a robot decides on: its own map and its teammates', and the cells it plans on."""

import numpy as np

from allocation.frontiers import FREE, OCCUPIED, UNKNOWN
from digitize.grid import OccupancyGrid
from sim.teammap import fill_specks, team_grid, with_bodies


def _grid(data, origin=(0.0, 0.0)):
    return OccupancyGrid(np.asarray(data, np.int8), 0.1, origin)


def test_where_maps_disagree_the_robots_own_wins_and_a_teammate_fills_what_it_has_not_seen():
    own = np.full((20, 20), FREE, np.int8)
    own[:, 10:] = UNKNOWN                      # the right half it has not seen
    mate = np.full((20, 20), FREE, np.int8)
    mate[5, 5] = OCCUPIED                      # seen otherwise by the teammate (its body, say)
    mate[15, 15] = OCCUPIED                    # where the robot has not looked
    team = team_grid(_grid(own), [_grid(mate)], speck_cells=0)
    assert team.at(np.array([[0.55, 0.55]]))[0] == FREE     # cancelled into unknown, merged
    assert team.at(np.array([[1.55, 1.55]]))[0] == OCCUPIED
    assert team.at(np.array([[1.55, 0.35]]))[0] == FREE
    alone = team_grid(_grid(own), [], speck_cells=0)
    assert alone.at(np.array([[1.55, 0.35]]))[0] == UNKNOWN


def test_an_unknown_speck_in_open_space_is_free_and_one_touching_a_wall_is_not():
    data = np.full((30, 30), FREE, np.int8)
    data[5:7, 5:7] = UNKNOWN                   # 4 cells in open space
    data[20:22, 20:22] = UNKNOWN               # 4 cells beside an obstacle
    data[22, 20] = OCCUPIED
    data[10:20, 0:10] = UNKNOWN                # a room not seen yet: 100 cells
    out = fill_specks(_grid(data), 12).data
    assert (out[5:7, 5:7] == FREE).all()
    assert (out[20:22, 20:22] == UNKNOWN).all()
    assert (out[10:20, 0:10] == UNKNOWN).all()
    assert (fill_specks(_grid(data), 3).data[5:7, 5:7] == UNKNOWN).all()   # larger than 3


def test_teammates_bodies_are_obstacles_to_plan_around_and_the_grid_is_left_as_it_was():
    grid = _grid(np.full((40, 40), FREE, np.int8), origin=(-2.0, -2.0))
    cells = with_bodies(grid, [(0.0, 0.0), (1.0, -1.0)], radius=0.12)
    xs, ys = grid.centers()
    gx, gy = np.meshgrid(xs, ys)
    near = (np.hypot(gx, gy) < 0.12) | (np.hypot(gx - 1.0, gy + 1.0) < 0.12)
    assert near.sum() == 8                     # 4 cells round each
    assert ((cells == OCCUPIED) == near).all()
    assert (grid.data == FREE).all()
