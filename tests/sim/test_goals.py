"""A robot's plan and its goals besides a victim and an allocated frontier, on plain grids."""

import math

import numpy as np
import pytest

from allocation.planning import GridGraph
from digitize.grid import OccupancyGrid
from sim.goals import Plan, away_plan, cells_ahead, rerouted, runs_too_near


def _room(size=40):
    """A free `size` x `size` grid of 5 cm cells from the origin (2 m across by default)."""
    return OccupancyGrid(np.zeros((size, size), np.int8), 0.05, (0.0, 0.0))


def test_the_cells_ahead_start_at_the_waypoint_nearest_the_robot_and_stay_on_the_grid():
    grid = _room()
    path = np.array([[-0.5, 1.0], [0.3, 1.0], [1.0, 1.0], [1.7, 1.0], [2.5, 1.0]])
    rows, cols = cells_ahead(grid, path, np.array([0.95, 1.02]))
    assert rows.tolist() == [20, 20] and cols.tolist() == [20, 34]   # (1.0, 1.0), (1.7, 1.0)


@pytest.mark.parametrize("cells_off, too_near", [(4, True), (5, False)])
def test_a_path_runs_too_near_an_obstacle_mapped_a_cell_inside_its_clearance(cells_off, too_near):
    """Planned 0.22 m clear (5 cells, rounded up): an obstacle mapped since 4 cells from the
    path is too near; one 5 cells off is what the plan kept clear of, and passes."""
    grid = _room()
    path = np.stack([np.linspace(0.325, 1.675, 28), np.full(28, 1.025)], axis=1)   # row 20
    grid.data[20 + cells_off, 20] = 100
    ahead = cells_ahead(grid, path, path[0])
    assert runs_too_near(grid, Plan("frontier", (1.7, 1.025), path, inflate=0.22),
                         ahead) is too_near
    assert not runs_too_near(grid, Plan("frontier", (1.7, 1.025), path, inflate=0.0), ahead)


def test_a_robot_makes_way_to_the_nearest_cell_clear_of_every_teammate():
    grid = _room()
    tree = GridGraph(grid.data, resolution=0.05, origin=grid.origin, inflate=0.22).tree((0.5, 1.0))
    xy = np.array([0.5, 1.0])
    assert away_plan(tree, xy, [], 0.0, make_way=1.0) is None
    assert away_plan(tree, xy, [(1.6, 1.0)], 0.0, make_way=1.0) is None     # 1.1 m off already
    plan = away_plan(tree, xy, [(0.9, 1.0)], 2.0, make_way=1.0)
    assert plan.kind == "away" and plan.since == 2.0 and plan.inflate == 0.22
    assert 1.2 <= math.dist(plan.goal, (0.9, 1.0)) < 1.3
    assert math.dist(plan.path[-1], plan.goal) < 0.05
    small = _room(20)                                              # 1 m across: no cell
    tree = GridGraph(small.data, resolution=0.05, origin=small.origin).tree((0.3, 0.5))
    assert away_plan(tree, np.array([0.3, 0.5]), [(0.5, 0.5)], 2.0, make_way=1.0) is None


def test_a_goal_out_of_the_trees_reach_cannot_be_rerouted():
    grid = _room()
    grid.data[:, 20:22] = 100                                       # a wall across the room
    tree = GridGraph(grid.data, resolution=0.05, origin=grid.origin, inflate=0.22).tree((0.5, 1.0))
    near = Plan("look", (0.8, 0.5), np.array([[0.5, 1.0], [0.8, 0.5]]), since=1.0)
    again = rerouted(near, tree)
    assert again.goal == near.goal and again.since == 1.0 and again.inflate == 0.22
    assert math.dist(again.path[-1], near.goal) < 0.5
    beyond = Plan("look", (1.6, 1.0), np.array([[0.5, 1.0], [1.6, 1.0]]))
    assert rerouted(beyond, tree) is None
