import math

import numpy as np
import pytest
from scipy import ndimage

from allocation import AllocationError, GridGraph, RobotState, allocate
from allocation.frontiers import FREE, OCCUPIED, UNKNOWN, dilate

RES = 0.1


def two_rooms():
    """Two 3 m x 3 m rooms side by side; the wall between them has a door at its top end."""
    g = np.full((32, 64), OCCUPIED, np.int8)
    g[1:31, 1:63] = FREE
    g[1:31, 31:33] = OCCUPIED
    g[26:30, 31:33] = FREE  # the door, y 2.6-3.0
    return g


def test_paths_stay_on_free_cells_and_detour_around_walls():
    graph = GridGraph(two_rooms(), resolution=RES, origin=(0, 0))
    start, goal = (2.0, 0.5), (4.3, 0.5)  # either side of the wall, low down
    path, length = graph.path(start, goal)
    door = (3.2, 2.8)
    via_door = math.dist(start, door) + math.dist(door, goal)  # 4.9 m, against 2.3 straight
    assert 0.95 * via_door < length < 1.1 * via_door
    cells = np.floor(path / RES).astype(int)
    assert (two_rooms()[cells[:, 1], cells[:, 0]] == FREE).all()
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() <= RES * math.sqrt(2) + 1e-9
    assert steps.sum() == pytest.approx(length)
    field = graph.distances([start])[0]
    assert field[cells[-1, 1], cells[-1, 0]] == pytest.approx(length)
    # A search to a limit is exact within it (the limit itself included) and inf beyond.
    near = graph.distances([start], limit=length)[0]
    assert np.array_equal(near, np.where(field <= length, field, np.inf))
    assert np.isfinite(near).sum() < np.isfinite(field).sum()
    # Within one room the path is the straight line (8-connected: within ~8 %).
    _, same_room = graph.path((0.5, 0.5), (2.5, 2.5))
    assert math.dist((0.5, 0.5), (2.5, 2.5)) <= same_room < 1.09 * math.dist((0.5, 0.5),
                                                                              (2.5, 2.5))


def test_inflation_closes_gaps_narrower_than_the_robot():
    g = two_rooms()
    narrow = GridGraph(g, resolution=RES, origin=(0, 0), inflate=0.25)  # the door is 0.4 m
    _, length = narrow.path((2.0, 0.5), (4.3, 0.5))
    assert math.isinf(length)
    # Unknown cells are not driven through: a goal in them snaps to the nearest free cell.
    unknown_beyond = g.copy()
    unknown_beyond[:, 40:] = UNKNOWN
    path, length = GridGraph(unknown_beyond, resolution=RES, origin=(0, 0)).path((2.0, 0.5),
                                                                                (5.0, 0.5))
    assert math.isfinite(length) and 3.8 < path[-1][0] < 4.0
    cells = np.floor(path / RES).astype(int)
    assert (unknown_beyond[cells[:, 1], cells[:, 0]] == FREE).all()


def test_path_distance_changes_which_frontier_is_nearest():
    # Frontier A is 2.3 m away through the wall but ~7 m by path; frontier B is 2.9 m away in
    # the same room. Euclidean d prefers A; path length prefers B.
    g = two_rooms()
    g[2:6, 62] = UNKNOWN    # frontier A: right room, bottom right
    g[28:31, 1] = UNKNOWN   # frontier B: left room, top left
    robot = [RobotState(0, (2.8, 0.5))]
    eu = allocate(g, robot, strategy="nearest", resolution=RES, origin=(0, 0), min_size=2)
    path = allocate(g, robot, strategy="nearest", resolution=RES, origin=(0, 0), min_size=2,
                    distance="path")
    assert eu.assignments[0].goal[0] > 3.2
    assert path.assignments[0].goal[0] < 3.0


def test_distances_at_cells_agree_with_the_distance_fields():
    graph = GridGraph(two_rooms(), resolution=RES, origin=(0, 0))
    sources = [(0.5, 0.5), (4.3, 0.5)]
    cells = np.array([[5, 5], [5, 45], [0, 0], [16, 31], [-1, 3], [10, 99]])  # wall, off grid
    at = graph.distances_at(sources, cells)
    fields = graph.distances(sources)
    assert at.shape == (2, 6)
    assert np.array_equal(at[:, :4], fields[:, cells[:4, 0], cells[:4, 1]])
    assert np.isinf(at[:, 2:]).all() and np.isfinite(at[:, :2]).all()


@pytest.mark.parametrize("radius", [1, 2, 5])
def test_dilate_is_scipys_binary_dilation(radius):
    rng = np.random.default_rng(radius)
    mask = rng.random((40, 57)) < 0.03
    mask[0, 3] = mask[-1, -1] = True   # at the border too
    disk = np.hypot(*np.mgrid[-radius:radius + 1, -radius:radius + 1]) <= radius
    assert np.array_equal(dilate(mask, disk), ndimage.binary_dilation(mask, structure=disk))


def test_the_graph_holds_every_edge_both_ways_once():
    rng = np.random.default_rng(0)
    grid = np.where(rng.random((30, 40)) < 0.2, OCCUPIED, FREE).astype(np.int8)
    graph = GridGraph(grid, resolution=RES, origin=(0, 0)).graph
    assert (graph != graph.T).nnz == 0 and graph.has_sorted_indices
    free = int((grid == FREE).sum())
    assert graph.shape == (free, free)
    # Every free cell links to each of its free 8-neighbours inside the grid.
    padded = np.pad(grid == FREE, 1)
    neighbours = sum(np.roll(np.roll(padded, dr, 0), dc, 1)
                     for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc)[1:-1, 1:-1]
    assert graph.nnz == int(neighbours[grid == FREE].sum())


def test_bad_graphs_and_queries_raise_clear_errors():
    g = two_rooms()
    for kw, needle in (({"resolution": 0}, "resolution"), ({"inflate": -0.1}, "inflate"),
                       ({"inflate": math.nan}, "inflate"), ({"origin": (math.inf, 0)}, "origin")):
        with pytest.raises(AllocationError, match=needle):
            GridGraph(g, **{"resolution": RES, "origin": (0, 0), **kw})
    with pytest.raises(AllocationError, match="trinary"):
        GridGraph(np.where(g == FREE, 20, g), resolution=RES, origin=(0, 0))
    graph = GridGraph(g, resolution=RES, origin=(0, 0))
    with pytest.raises(AllocationError, match=r"position \(nan, 0.5\)"):
        graph.path((math.nan, 0.5), (4.3, 0.5))
    tree = graph.tree((2.0, 0.5))
    # A negative row had read the grid from its far end: a path to another cell.
    for cell in ((-1, 5), (5, 64), (32, 5)):
        with pytest.raises(AllocationError, match="outside the 32 x 64 grid"):
            tree.path(cell)
