import numpy as np
import pytest

from allocation import (
    STRATEGIES,
    AllocationError,
    CostWeights,
    RobotState,
    allocate,
    find_frontiers,
    trinary,
)
from allocation.frontiers import FREE, OCCUPIED, UNKNOWN

RES = 0.1


def corridor_world():
    """A 10 m x 1 m known corridor (walls above and below), unknown rooms off both ends and a
    door in the middle of the top wall."""
    g = np.full((40, 140), UNKNOWN, np.int8)
    g[10:20, 20:120] = FREE
    g[9, 20:120] = OCCUPIED
    g[20, 20:120] = OCCUPIED
    g[20, 68:72] = FREE  # a doorway: frontier at (7, 2.05)
    return g


def test_frontiers_in_a_hand_made_grid():
    fronts = find_frontiers(corridor_world(), resolution=RES, origin=(0, 0), min_size=3)
    goals = sorted(f.goal for f in fronts)
    assert len(fronts) == 3
    assert goals[0][0] == pytest.approx(2.05) and goals[-1][0] == pytest.approx(11.95)
    door = [f for f in fronts if abs(f.goal[0] - 7.0) < 0.3][0]
    assert door.goal[1] == pytest.approx(2.05)
    for f in fronts:
        r, c = f.cells.T
        assert (corridor_world()[r, c] == FREE).all()
        assert f.value > 0
    assert [f.id for f in fronts] == list(range(3))
    assert fronts[0].value >= fronts[-1].value


def test_a_frontier_prints_short_and_compares_by_identity():
    fronts = find_frontiers(corridor_world(), resolution=RES, origin=(0, 0), min_size=3)
    text = repr(fronts[0])
    assert text.startswith(f"Frontier(id=0, size={fronts[0].size}, ") and len(text) < 120
    # Two frontiers holding (K, 2) cells compare without numpy's "truth value is ambiguous".
    assert fronts[0] != fronts[1] and fronts[0] == fronts[0]
    assert fronts[1] in fronts and len(set(fronts)) == len(fronts)


def test_no_frontier_when_everything_is_known():
    g = np.full((20, 20), OCCUPIED, np.int8)
    g[1:-1, 1:-1] = FREE
    assert find_frontiers(g, resolution=RES, origin=(0, 0)) == []


def _robots(*positions, **kw):
    return [RobotState(i, p, **kw) for i, p in enumerate(positions)]


@pytest.mark.parametrize("strategy", ["greedy", "utility", "hungarian"])
def test_no_task_is_held_twice(strategy):
    rng = np.random.default_rng(0)
    g = np.full((100, 100), UNKNOWN, np.int8)
    g[rng.uniform(size=g.shape) < 0.6] = FREE
    robots = _robots(*[tuple(rng.uniform(1, 9, 2)) for _ in range(8)])
    a = allocate(g, robots, strategy=strategy, resolution=RES, origin=(0, 0), min_size=1)
    held = [f.id for f in a.assignments.values() if f is not None]
    assert len(held) == len(set(held)) == min(8, len(a.frontiers))


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_the_order_robots_are_listed_in_does_not_matter(strategy):
    rng = np.random.default_rng(3)
    g = np.full((80, 80), UNKNOWN, np.int8)
    g[rng.uniform(size=g.shape) < 0.55] = FREE
    robots = _robots(*[tuple(rng.uniform(1, 7, 2)) for _ in range(6)])
    ref = allocate(g, robots, strategy=strategy, resolution=RES, origin=(0, 0), min_size=1)
    for perm in ([5, 4, 3, 2, 1, 0], [2, 0, 5, 1, 4, 3]):
        other = allocate(g, [robots[i] for i in perm], strategy=strategy, resolution=RES,
                         origin=(0, 0), min_size=1)
        assert {k: v and v.id for k, v in other.assignments.items()} == \
            {k: v and v.id for k, v in ref.assignments.items()}


def test_an_encircled_robot_bids_in_the_others_areas():
    g = corridor_world()
    # Robot 0's area is a patch of corridor with no frontier in it; robot 1 has the rest.
    areas = {0: np.zeros_like(g, bool), 1: g == FREE}
    areas[0][12:18, 40:60] = True
    areas[1][12:18, 40:60] = False
    robots = _robots((5.0, 1.5), (9.0, 1.5))
    a = allocate(g, robots, resolution=RES, origin=(0, 0), areas=areas, min_size=3)
    assert a.assignments[0] is not None and a.assignments[1] is not None
    assert a.assignments[0].id != a.assignments[1].id
    assert not a.areas[0][tuple(np.floor(np.array(a.assignments[0].goal)[::-1] / RES)
                                .astype(int))]


def test_dead_battery_lost_link_or_missing_lidar_get_nothing():
    g = corridor_world()
    robots = [RobotState(0, (5.0, 1.5), battery=0.0), RobotState(1, (6.0, 1.5), link=0.0),
              RobotState(2, (7.0, 1.5), resources={"lidar": False, "camera": True}),
              RobotState(3, (8.0, 1.5))]
    for strategy in STRATEGIES:
        a = allocate(g, robots, strategy=strategy, resolution=RES, origin=(0, 0), min_size=3)
        assert [a.assignments[i] is None for i in range(4)] == [True, True, True, False]
    # Too little energy to reach a far frontier and come back is a hard constraint too.
    tired = [RobotState(0, (2.5, 1.5), battery=0.05, energy_per_m=0.01)]
    a = allocate(g, tired, resolution=RES, origin=(0, 0), min_size=3, access_point=(2.5, 1.5))
    assert a.assignments[0] is not None and a.assignments[0].goal[0] < 3


def test_a_busy_robot_keeps_its_area_but_is_given_nothing():
    """Robot 0 owns no frontier (2 owns the left end, 1 the door and the right end): it bids
    on the others'. Bidding, robot 1 wins the door, and 0 is sent 6 m down the corridor past
    it. Busy with a goal it keeps, robot 1 bids on nothing, and 0 takes the door."""
    g = corridor_world()
    positions = ((6.0, 1.5), (7.6, 1.5), (2.5, 1.5))
    bidding = allocate(g, _robots(*positions), resolution=RES, origin=(0, 0), min_size=3)
    assert bidding.assignments[1].goal[0] == pytest.approx(7.0, abs=0.3)
    assert bidding.assignments[0].goal[0] > 11
    robots = _robots(*positions)
    robots[1] = RobotState(1, positions[1], busy=True)
    for strategy in STRATEGIES:
        a = allocate(g, robots, strategy=strategy, resolution=RES, origin=(0, 0), min_size=3)
        assert a.assignments[1] is None
    a = allocate(g, robots, resolution=RES, origin=(0, 0), min_size=3)
    assert a.assignments[0].goal[0] == pytest.approx(7.0, abs=0.3)
    assert a.assignments[2].goal[0] < 3
    assert all(np.array_equal(a.areas[k], bidding.areas[k]) for k in range(3))


def test_greedy_prefers_high_value_per_distance_and_reports_eq11():
    g = corridor_world()
    robots = _robots((2.5, 1.5), (11.5, 1.5))
    a = allocate(g, robots, resolution=RES, origin=(0, 0), min_size=3)
    assert a.assignments[0].goal[0] < 3 and a.assignments[1].goal[0] > 11
    assert a.objective == pytest.approx(a.scores[0] * a.scores[1])
    assert a.log_objective == pytest.approx(np.log(a.scores[0]) + np.log(a.scores[1]))


def test_areas_partition_the_free_space_without_overlap():
    g = corridor_world()
    robots = _robots((3.0, 1.5), (10.0, 1.5), (6.5, 1.5))
    a = allocate(g, robots, resolution=RES, origin=(0, 0), min_size=3)
    stack = np.stack(list(a.areas.values()))
    assert (stack.sum(axis=0) <= 1).all()
    assert np.array_equal(stack.any(axis=0), g == FREE)


def test_bad_input_raises_clear_errors():
    g = corridor_world()
    ok = _robots((5.0, 1.5))
    with pytest.raises(AllocationError, match="sum to 1"):
        CostWeights(0.5, 0.5, 0.5, 0.5)
    with pytest.raises(AllocationError, match="battery"):
        RobotState(0, (1, 1), battery=-0.1)
    for bad in (None, "robot_0", 1.0, True):
        with pytest.raises(AllocationError, match="robot id must be an integer"):
            RobotState(bad, (1, 1))
    with pytest.raises(AllocationError, match="busy must be True or False"):
        RobotState(0, (1, 1), busy="yes")
    with pytest.raises(AllocationError, match="no free cell"):
        allocate(np.full((100, 100), UNKNOWN, np.int8), ok, resolution=RES, origin=(0, 0))
    with pytest.raises(AllocationError, match="non-empty"):
        allocate(np.zeros((0, 0), np.int8), ok, resolution=RES, origin=(0, 0))
    with pytest.raises(AllocationError, match="outside the grid"):
        allocate(g, _robots((50.0, 1.5)), resolution=RES, origin=(0, 0))
    with pytest.raises(AllocationError, match="strategy"):
        allocate(g, ok, resolution=RES, origin=(0, 0), strategy="random")
    with pytest.raises(AllocationError, match="values"):
        allocate(np.full((10, 10), 7, np.int8), ok, resolution=RES, origin=(0, 0))
    with pytest.raises(AllocationError, match="unique"):
        allocate(g, [RobotState(0, (5, 1.5)), RobotState(0, (6, 1.5))], resolution=RES,
                 origin=(0, 0))
    # Options are checked too: a misspelt distance used to fall back to the Euclidean one.
    with pytest.raises(AllocationError, match="distance 'manhattan'"):
        allocate(g, ok, resolution=RES, origin=(0, 0), distance="manhattan")
    for bad in ({"sensor_range": -1.0}, {"sensor_range": float("nan")}, {"min_size": 0},
                {"min_size": 2.5}, {"link_ref": 0.0}):
        with pytest.raises(AllocationError, match=next(iter(bad))):
            allocate(g, ok, resolution=RES, origin=(0, 0), **bad)
    with pytest.raises(AllocationError, match="sensor_range"):
        find_frontiers(g, resolution=RES, origin=(0, 0), sensor_range=0)
    # A robot's answers and the access point are checked where they are given: "no" for a
    # resource used to read as OK, a string for a battery or a 3D access point to raise numpy's
    # own error, a NaN access point to leave every robot without a task.
    with pytest.raises(AllocationError, match="resources must map names to True or False"):
        RobotState(0, (1, 1), resources={"lidar": "no", "camera": True})
    with pytest.raises(AllocationError, match="battery must be a number"):
        RobotState(0, (1, 1), battery="full")
    for point in ((float("nan"), 1.0), (1, 1, 1), "home"):
        with pytest.raises(AllocationError, match="access_point must be None or a finite"):
            allocate(g, ok, resolution=RES, origin=(0, 0), access_point=point)
    with pytest.raises(AllocationError, match="origin must be a finite"):
        allocate(g, ok, resolution=RES, origin="00")
    # Arguments of the wrong kind: a robot as a tuple, weights as four numbers, used to end in
    # an AttributeError ('tuple' object has no attribute 'id', 'k1').
    with pytest.raises(AllocationError, match=r"robots\[1\] must be a RobotState"):
        allocate(g, [*ok, (1, (6.0, 1.5))], resolution=RES, origin=(0, 0))
    with pytest.raises(AllocationError, match="weights must be a CostWeights"):
        allocate(g, ok, resolution=RES, origin=(0, 0), weights=(0.25, 0.25, 0.25, 0.25))


def test_a_probability_grid_goes_through_trinary():
    """A SLAM node's map (percent, -1 unknown) is refused as it is, with a pointer to
    `trinary`, whose thresholds are nav2's: free <= 25, occupied >= 65, unknown between."""
    g = corridor_world()
    slam = np.where(g == FREE, 12, np.where(g == OCCUPIED, 90, -1)).astype(np.int8)
    slam[15, 30:35] = 40            # an uncertain patch in the corridor
    slam[15, 40], slam[15, 41] = 25, 65   # the thresholds themselves
    with pytest.raises(AllocationError, match="allocation.trinary"):
        allocate(slam, _robots((5.0, 1.5)), resolution=RES, origin=(0, 0))
    grid = trinary(slam)
    assert grid.dtype == np.int8
    assert (grid[15, 30:35] == UNKNOWN).all() and grid[15, 40] == FREE
    assert grid[15, 41] == OCCUPIED
    expect = g.copy()
    expect[15, 30:35], expect[15, 41] = UNKNOWN, OCCUPIED
    assert np.array_equal(grid, expect)
    assert allocate(grid, _robots((5.0, 1.5)), resolution=RES, origin=(0, 0)).assignments[0]
    assert np.array_equal(trinary(slam, free_thresh=0.5), np.where(slam == 40, FREE, expect))
    with pytest.raises(AllocationError, match="row 3, column 4"):
        trinary(np.where(np.arange(50).reshape(5, 10) == 34, 101, 0))
    with pytest.raises(AllocationError, match="thresholds"):
        trinary(slam, free_thresh=0.7)
    with pytest.raises(AllocationError, match="2D"):
        trinary(np.zeros(5))
