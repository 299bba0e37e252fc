"""One robot's software: what it maps and tells, the goals it chooses, and its hand-over to
its driver (how it steers past what its guard forbids: test_driving.py)."""

import math

import numpy as np
import pytest

from allocation import CostWeights
from digitize.trajectory import PoseHistory
from sim.agent import Agent, Teammate
from sim.config import NavConfig, SimConfig


def _agent(scan, *, collab=False):
    """Robot 0's agent standing at the origin facing +x, whose last scan (taken at t = 0) is
    `scan`."""
    motion = PoseHistory()
    motion.append(0.0, (0.0, 0.0, 0.0))
    motion.append(1.0, (0.0, 0.0, 0.0))
    agent = Agent(0, start=(0.0, 0.0, 0.0), sim=SimConfig(), nav=NavConfig(), fidelity="fast",
                  collab=collab, strategy="greedy", weights=CostWeights(), access_point=(0, 0),
                  energy_per_m=0.002, motion=motion)
    agent.guard.take_scan(np.asarray(scan, float).reshape(-1, 2), 0.0)
    return agent


def _sweep_of_wall(start: float, rate: float, x: float = 0.5):
    """The 2D LiDAR's turn from `start` on a robot at the origin turning at `rate` (rad/s,
    from yaw 0 at t = 0), facing a wall along x = `x`: each reading from its own instant."""
    from types import SimpleNamespace

    from sim.lidar import mount_transform

    cfg = SimConfig().lidar_2d
    period, n = 1.0 / cfg.rate_hz, cfg.samples
    times = start + np.arange(n) * period / n
    azimuth = 2 * math.pi * np.arange(n) / n
    heading = rate * times + azimuth           # each ray's direction in the world
    keep = np.cos(heading) > x / 3.0           # the wall within 3 m
    r = x / np.cos(heading[keep])
    points = np.stack([r * np.cos(azimuth[keep]), r * np.sin(azimuth[keep]), 0 * r], axis=1)
    return SimpleNamespace(sensor="lidar_2d", stamp=start, period=period, points=points,
                           times=times[keep], intensity=np.full(len(r), 0.5, np.float32),
                           T_robot_sensor=mount_transform(cfg.mount, cfg.mount_pitch_deg))


def test_a_robot_turning_before_a_wall_does_not_take_it_for_a_robot():
    # A turn of the LiDAR lasts 0.18 s, in which the body turns 0.27 rad at 1.5 rad/s: taken
    # as measured, the wall's readings at the turn's two ends disagreed by up to 27 cm at 1 m.
    rate = 1.5
    motion = PoseHistory()
    for t in np.arange(0.0, 1.0, 0.01):
        motion.append(t, (0.0, 0.0, rate * t))
    agent = Agent(0, start=(0.0, 0.0, 0.0), sim=SimConfig(), nav=NavConfig(), fidelity="fast",
                  collab=False, strategy="greedy", weights=CostWeights(), access_point=(0, 0),
                  energy_per_m=0.002, motion=motion)
    for start in (0.0, 0.36):
        agent.on_sweep(_sweep_of_wall(start, rate))
    scan = agent.guard._scan_base
    near = np.einsum("ij,ij->i", scan, scan) < agent.guard._moving_reach ** 2
    assert near.sum() > 100                    # the wall is in the moving test's reach
    assert not agent.guard._scan_mobile.any()


def _room_with(unknown):
    """A 3 m x 3 m room, known free inside its walls, with the cells of `unknown` unknown."""
    from digitize.grid import OccupancyGrid

    data = np.zeros((60, 60), np.int8)
    data[:2], data[-2:], data[:, :2], data[:, -2:] = 100, 100, 100, 100
    data[unknown] = -1
    return OccupancyGrid(data, 0.05, (0.0, 0.0))


@pytest.mark.parametrize("unknown, goal", [
    ((slice(2, 3), slice(20, 40)), False),   # a sliver along the wall's face: nothing to see
    ((slice(2, 22), slice(20, 40)), True),   # a 1 m x 1 m patch not yet seen
])
def test_a_frontier_is_a_goal_only_if_it_reveals_enough(unknown, goal):
    from allocation.planning import GridGraph

    grid = _room_with(unknown)
    tree = GridGraph(grid.data, resolution=0.05, origin=grid.origin, inflate=0.22).tree((1.5, 2.0))
    agent = _agent([])
    assert (agent._frontier_plan(grid, np.array([1.5, 2.0]), tree, 0.0) is not None) is goal
    agent.nav = NavConfig(frontier_min_gain=0.0)
    assert agent._frontier_plan(grid, np.array([1.5, 2.0]), tree, 0.0) is not None


def test_a_robot_that_gives_its_goal_up_backs_off_for_a_second_and_a_retired_one_stands():
    """Giving its goal up for want of progress drops the plan, and the robot backs off for a
    second all the same; then, with no plan, it stands. Retired at home, it stands with a
    plan too. (Driving itself: tests/sim/test_driving.py.)"""
    from sim.goals import Plan

    agent = _agent([])
    pose, path = (0.0, 0.0, 0.0), np.array([[0.0, 0.0], [2.0, 0.0]])
    agent.plan = Plan("frontier", (2.0, 0.0), path)
    agent._progress = (1.0, agent.plan.remaining(np.array(pose[:2])))
    given_up = 1.0 + agent.nav.stuck_s + 0.1
    agent.decide(given_up, pose)
    assert agent.plan is None and agent.status.blacklisted == 1
    assert agent.command(given_up + 0.5, pose) == (-0.1, 0.0)
    assert agent.command(given_up + 1.05, pose) == (0.0, 0.0)
    agent.plan = Plan("frontier", (2.0, 0.0), path)
    assert agent.command(given_up + 2.0, pose)[0] > 0
    agent.status.retired = True
    assert agent.command(given_up + 2.05, pose) == (0.0, 0.0)


def test_the_camera_marks_where_it_looked_and_the_floor_under_the_robot():
    from sim.camera import Sight

    agent = _agent([])
    bearing = np.linspace(-0.6, 0.6, 40)
    agent.on_view(0.0, Sight(bearing, np.full(40, 2.0), (0.1, 0.0)))
    grid = np.array([(x, 0.0) for x in (0.0, 1.0, 2.0, 2.3, -0.5)] + [(1.0, 1.0)])
    assert agent._team_viewed(grid).tolist() == [True, True, True, False, False, False]
    blind = _agent([])
    blind.resources["camera"] = False
    blind.on_view(0.0, Sight(bearing, np.full(40, 2.0), (0.1, 0.0)))
    assert not blind._team_viewed(grid).any()


def _look(agent, x0, x1):
    """The agent's camera has looked at the band x0 <= x <= x1 of the room."""
    y = np.linspace(0, 3, 61)
    agent.perception.viewed.update(np.stack([np.full(61, x0), y], axis=1),
                                   np.stack([np.full(61, x1), y], axis=1),
                                   hits=np.zeros(61, bool))


def test_with_nothing_left_to_map_a_robot_searches_what_no_camera_has_seen():
    from allocation.planning import GridGraph
    from sim.agent import Teammate

    grid = _room_with((slice(0, 0), slice(0, 0)))            # all known: no frontier
    xy = np.array([0.5, 1.5])
    tree = GridGraph(grid.data, resolution=0.05, origin=grid.origin, inflate=0.22).tree(xy)
    agent = _agent([])
    assert agent._frontier_plan(grid, xy, tree, 0.0) is None
    _look(agent, 0.0, 1.45)
    plan = agent._look_plan(grid, xy, tree, 0.0)
    assert plan.kind == "look" and 1.35 <= plan.goal[0] <= 1.6   # just beyond the band
    assert math.dist(plan.path[-1], plan.goal) < 0.05
    # A teammate going there will look at all the rest (within 3 m): nothing left for this one.
    agent.teammates[1] = Teammate(1, 0.0, (1.5, 1.5), 1.0, 1.0, {"camera": True}, plan.goal)
    assert agent._look_plan(grid, xy, tree, 0.0) is None
    agent.teammates.clear()
    _look(agent, 1.45, 2.95)
    assert agent._look_plan(grid, xy, tree, 0.0) is None       # every cell looked at
    blind = _agent([])
    blind.resources["camera"] = False
    assert blind._look_plan(grid, xy, tree, 0.0) is None       # it could not see a victim


def test_a_robot_with_nothing_to_do_makes_way_for_a_teammate_near_it():
    """Nothing to map and no camera to search with: idle. With a teammate 0.4 m away (a robot
    idle in a doorway kept two teammates out of a room to the end of a mission), it moves off
    to 1.2 m from it, and still counts as idle, holding no goal."""
    grid = _room_with((slice(0, 0), slice(0, 0)))            # all known: no frontier
    agent = _agent([], collab=True)
    agent.resources["camera"] = False
    agent.team_grid = lambda: grid
    agent.decide(1.0, (0.5, 1.5, 0.0))
    assert agent.plan is None and agent.status.idle          # nobody near: it stays put
    agent.teammates[1] = Teammate(1, 0.0, (0.9, 1.5), 1.0, 1.0, {"camera": True}, None)
    agent.decide(3.0, (0.5, 1.5, 0.0))
    plan = agent.plan
    assert plan.kind == "away" and agent.status.idle
    assert 1.2 <= math.dist(plan.goal, (0.9, 1.5)) < 1.3
    assert math.dist(plan.path[0], (0.5, 1.5)) < 0.05 and math.dist(plan.path[-1], plan.goal) < 0.05
    (_, state, _), = agent.outbox(3.0, (0.5, 1.5, 0.0))[:1]
    assert state["goal"] is None


def test_news_of_a_victim_a_teammate_will_reach_leaves_a_robots_frontier_goal_as_it_is():
    """A teammate reports a victim it is the closer to: this robot keeps its frontier goal.
    (Every report made every robot choose its goal afresh, and the allocation, from where it
    stood by then, sent some robots back across the house.) A victim this robot is the
    closest to does replace its goal."""
    grid = _room_with((slice(0, 0), slice(0, 0)))
    grid.data[4:14, 46:56] = -1                               # unknown near (2.55, 0.45)
    grid.data[46:56, 4:14] = -1                               # and near (0.45, 2.55)
    agent = _agent([], collab=True)
    agent.team_grid = lambda: grid
    agent.teammates[1] = Teammate(1, 0.0, (2.6, 2.6), 1.0, 1.0, {"camera": True}, None)
    agent.decide(1.0, (2.0, 1.0, 0.0))
    first = agent.plan
    assert first.kind == "frontier" and first.goal[0] > 2.0   # the nearer one, down right
    report = [((2.7, 2.4), 50.0, 1.0, 1, False, None)]       # by the teammate, beside it
    agent.on_message(1, "victims", report, 2.0)
    agent.decide(3.0, (1.0, 2.0, 0.0))        # by now the other frontier is the nearer
    assert agent.plan is first
    report = [((1.0, 1.6), 50.0, 3.5, 1, False, None)]       # beside this robot
    agent.on_message(1, "victims", report, 4.0)
    agent.decide(5.0, (1.0, 2.0, 0.0))
    assert agent.plan.kind == "victim"


def test_a_victim_is_left_to_the_teammate_nearer_to_it_by_path_not_through_awall():
    """A wall between this robot and a victim 1.1 m away: its way there goes round the wall's
    end, 3 m; a teammate 1.6 m away has a straight way. The teammate goes. (A robot nearer in
    a straight line kept its frontier goal, and the teammates left the victim to it: a victim
    seen at 2 s was reached at 27 s.) Without the teammate, the robot goes itself."""
    from allocation.planning import GridGraph

    grid = _room_with((slice(0, 0), slice(0, 0)))
    grid.data[2:45, 29:31] = 100                         # x = 1.45-1.55, y up to 2.25
    xy = np.array([1.2, 1.0])
    tree = GridGraph(grid.data, resolution=0.05, origin=grid.origin, inflate=0.22).tree(xy)
    agent = _agent([], collab=True)
    agent.victims.heard([((2.3, 1.0), 50.0, 1.0, 1, False, None)])
    agent.teammates[1] = Teammate(1, 0.0, (2.4, 2.6), 1.0, 1.0, {"camera": True}, None)
    assert agent._victim_plan(xy, tree, 1.0) is None
    agent.teammates[1] = Teammate(1, 0.0, (2.4, 2.6), 1.0, 1.0, {"camera": False}, None)
    plan = agent._victim_plan(xy, tree, 1.0)
    assert plan.kind == "victim" and plan.path[:, 1].max() > 2.25   # round the wall's end


def _room_beside(door: bool):
    """The 3 m x 3 m room, unknown in its north-west corner, with a closed room in its
    south-east (x > 1.6, y < 1.5): unknown inside; or, with `door`, free, a door in its west
    wall at y 0.3-1.2."""
    grid = _room_with((slice(46, 56), slice(4, 14)))
    grid.data[2:30, 32:58] = 0 if door else -1
    grid.data[2:32, 30:32] = 100
    grid.data[30:32, 30:58] = 100
    if door:
        grid.data[6:24, 30:32] = 0
    return grid


def test_a_victim_known_but_out_of_reach_is_gone_for_once_the_map_opens_the_way():
    """A victim reported inside a room the map does not know the way into: no way there, so
    the robot keeps its frontier goal. Once the map shows the room's door, at the next check
    (no new report) it goes to the victim. (It kept the frontier goal to its end.)"""
    agent = _agent([], collab=True)
    agent.team_grid = lambda: _room_beside(door=False)
    agent.decide(1.0, (0.8, 1.0, 0.0))
    first = agent.plan
    assert first.kind == "frontier" and first.goal[1] > 2.0
    agent.on_message(1, "victims", [((2.5, 0.6), 50.0, 1.0, 1, False, None)], 2.0)
    agent.decide(3.0, (0.8, 1.0, 0.0))
    assert agent.plan is first                           # no way to the victim yet
    agent.team_grid = lambda: _room_beside(door=True)
    agent.decide(5.0, (0.8, 1.0, 0.0))
    assert agent.plan.kind == "victim"


@pytest.mark.parametrize("gap, planned_again", [(0.12, True), (0.45, False)])
def test_a_path_that_an_obstacle_mapped_since_lies_too_near_is_planned_again(gap, planned_again):
    """A chair leg mapped `gap` from the middle of the path after it was planned (seen late,
    as a face seen from afar only at a grazing angle is): well inside the clearance the path
    was planned with (`inflate`), a path round it is planned, to the same goal; farther, the
    plan stands. (Only a leg on the path itself made it plan again: a robot followed a path
    13 cm from a victim's side into a gap it could neither turn nor drive out of.)"""
    from digitize.grid import OccupancyGrid

    grid = _room_with((slice(46, 56), slice(46, 56)))      # unknown in the north-east corner
    agent = _agent([])
    agent.team_grid = lambda: grid
    agent.decide(1.0, (0.5, 0.5, 0.0))
    first = agent.plan
    k = len(first.path) // 2
    along = first.path[k + 1] - first.path[k - 1]
    normal = np.array([-along[1], along[0]]) / np.hypot(*along)
    later = OccupancyGrid(grid.data.copy(), grid.resolution, grid.origin)
    (r, c), = later.cell_of(np.array([first.path[k] + gap * normal]))
    later.data[r, c] = 100
    xs, ys = later.centers()
    leg = np.array([xs[c], ys[r]])
    agent.team_grid = lambda: later
    agent.decide(3.0, (0.5, 0.5, 0.0))
    assert (agent.plan is not first) == planned_again
    assert agent.plan.goal == first.goal
    keeps = NavConfig().inflate if planned_again else gap - 0.05   # the cell's centre, not gap
    assert np.hypot(*(agent.plan.path - leg).T).min() >= keeps


@pytest.mark.parametrize("blocked", [False, True])
def test_a_doorway_is_a_frontier_while_the_sliver_beyond_it_is_out_of_reach(blocked):
    """A room with a 0.8 m door in its east wall, unknown beyond but for a sliver of free
    space one cell wide that the 2D LiDAR saw through the door, 4 m into the unknown: one
    frontier, the door's cells and the sliver's, whose goal (the cell nearest its centroid)
    lies far out on the sliver. With a speck mapped beside the sliver just past the door, no
    path reaches that goal; with the room looked at by the camera, nothing else is left to
    search, and the door is still a frontier to go to. (A robot alone, placed in the corner
    of a robot-made map, ended its search at 15.5 s with the rest of the house beyond such a
    door.)"""
    from digitize.grid import OccupancyGrid

    data = np.full((100, 120), -1, np.int8)
    data[0:40, 0:40] = 100
    data[2:38, 2:38] = 0                       # the room
    data[12:28, 38:40] = 0                     # its door
    data[20, 40:] = 0                          # the sliver
    if blocked:
        data[22, 44] = 100                     # a speck beside it, past the door
    grid = OccupancyGrid(data, 0.05, (0.0, 0.0))
    agent = _agent([])
    _look(agent, 0.0, 2.0)
    agent.team_grid = lambda: grid
    agent.decide(1.0, (1.0, 1.0, 0.0))
    assert agent.plan is not None and agent.plan.kind == "frontier"
    assert (agent.plan.goal[0] < 2.1) is blocked    # the door; else the sliver, reachable
    assert agent.plan.goal[0] > 1.9


@pytest.mark.parametrize("task, goes_right", [("frontier", False), ("victim", True),
                                              ("home", True)])
def test_a_teammate_on_its_way_to_a_victim_or_home_is_given_no_frontier(task, goes_right):
    """Two unknown patches, the one down right nearer this robot and nearer still a teammate.
    Searching, the teammate owns that one, and this robot goes to the other. On its way to a
    victim, it was still given that one in this robot's allocation, and no robot went there
    (the corridor to the far end of the house went unexplored so)."""
    grid = _room_with((slice(0, 0), slice(0, 0)))
    grid.data[4:14, 46:56] = -1                               # unknown near (2.55, 0.45)
    grid.data[46:56, 4:14] = -1                               # and near (0.45, 2.55)
    agent = _agent([], collab=True)
    agent.nav = NavConfig(held_radius=1.0)      # its goal, far from both, holds neither
    agent.team_grid = lambda: grid
    agent.teammates[1] = Teammate(1, 0.0, (2.6, 0.9), 1.0, 1.0, {"camera": True}, (2.9, 2.9),
                                  task=task)
    agent.decide(1.0, (1.8, 1.2, 0.0))
    assert agent.plan.kind == "frontier"
    assert (agent.plan.goal[0] > 1.5) is goes_right


@pytest.mark.parametrize("together", [False, True])
def test_choosing_alone_a_teammate_keeping_its_goal_bids_on_nothing(together):
    """Two unknown patches along the bottom wall, both nearer a teammate than this robot: one
    between them, one beyond the teammate. Bidding, the teammate wins the near one, and this
    robot is sent past it to the far one; but the teammate keeps its own goal (at the top,
    holding neither). Choosing alone, this robot takes the near one. When the team chooses
    afresh together (on a teammate's first map, or one much grown), every teammate bids."""
    grid = _room_with((slice(2, 12), slice(28, 40)))            # near (1.7, 0.35)
    grid.data[2:10, 50:58] = -1                                 # beyond it, near (2.7, 0.3)
    agent = _agent([], collab=True)
    agent.nav = NavConfig(held_radius=1.0)
    agent.team_grid = lambda: grid
    agent.on_message(1, "state", {"id": 1, "position": (1.8, 1.0), "battery": 1.0, "link": 1.0,
                                  "resources": {"lidar": True, "camera": True}, "goal": (0.5, 2.7),
                                  "task": "frontier", "retired": False}, 0.0)
    if together:
        agent.on_message(1, "map", grid, 0.5)
    agent.decide(1.0, (0.4, 1.0, 0.0))
    assert agent.plan.kind == "frontier"
    assert (agent.plan.goal[0] > 2.2) is together


def _mapped(agent, arc_deg):
    """The agent's own map: rays from the origin, 1.5 m long, over `arc_deg` degrees."""
    a = np.radians(np.linspace(0, arc_deg, 4 * arc_deg))
    ends = 1.5 * np.stack([np.cos(a), np.sin(a)], axis=1)
    for _ in range(2):                      # a cell takes two rays to be called free
        agent.perception.mapper.grid.update(np.zeros_like(ends), ends)


def test_a_map_that_grows_fast_goes_out_sooner_and_has_teammates_choose_again():
    """The first sweeps make few cells known: the first map, sent on the first, told the
    teammates next to nothing for a whole `map_period_s` (2 s), and they chose their first
    goals on their own maps, the teammates' shadows in them."""
    agent = _agent([], collab=True)
    _mapped(agent, 30)

    def maps(now):
        return [p for kind, p, _ in agent.outbox(now, (0.0, 0.0, 0.0)) if kind == "map"]

    first, = maps(0.0)
    _mapped(agent, 90)
    assert maps(0.3) == []                  # not sooner than `state_period_s`
    grown, = maps(0.5)
    assert maps(1.0) == []                  # nothing new
    _mapped(agent, 100)
    assert maps(1.5) == [] and len(maps(2.5)) == 1   # grown by little: at the period
    # A teammate hearing them (as robot 1: both are robot 0): the much-grown map is news, on
    # which it chooses its frontier goal again.
    mate = _agent([], collab=True)
    room = _room_with((slice(4, 14), slice(46, 56)))
    mate.team_grid = lambda: room
    mate.on_message(1, "state", {"id": 1, "position": (0.5, 0.5), "battery": 1.0, "link": 1.0,
                                 "resources": {"camera": True}, "goal": None, "task": None,
                                 "retired": False}, 0.0)
    mate.on_message(1, "map", first, 0.1)
    mate.decide(0.2, (1.0, 1.0, 0.0))
    plan = mate.plan
    assert plan.kind == "frontier"
    mate.decide(0.7, (1.0, 1.0, 0.0))
    assert mate.plan is plan                # kept: no news, and not due
    mate.on_message(1, "map", grown, 0.8)
    mate.decide(0.8, (1.0, 1.0, 0.0))
    assert mate.plan is not plan and mate.plan.kind == "frontier"


def test_a_robot_that_gave_up_for_want_of_progress_holds_no_frontier_until_it_moves_off():
    """Its goal, told to the team, holds the frontiers round it (P). Stalled where it gave a
    goal up (wedged, or held up by a teammate), it tells of none: its next goal is no nearer
    its reach. Once it is `stalled_reach` on, it tells of its goal again."""
    from sim.goals import Plan

    agent = _agent([], collab=True)
    xy = np.array([0.5, 1.5])
    agent.plan = Plan("frontier", (2.5, 1.5), np.array([[0.5, 1.5], [2.5, 1.5]]))
    (_, state, _), = agent.outbox(1.0, (*xy, 0.0))[:1]
    assert state["goal"] == (2.5, 1.5)
    agent._progress = (1.0, agent.plan.remaining(xy))
    assert agent._stuck(xy, 1.0 + agent.nav.stuck_s + 0.1)        # no progress: given up
    agent.plan = Plan("frontier", (2.5, 2.5), np.array([[0.5, 1.5], [2.5, 2.5]]))
    (_, state, _), = agent.outbox(8.0, (0.6, 1.5, 0.0))[:1]       # 0.1 m on: still stalled
    assert state["goal"] is None and state["task"] == "frontier"
    (_, state, _), = agent.outbox(9.0, (0.5, 1.85, 0.0))[:1]      # 0.35 m on: moving again
    assert state["goal"] == (2.5, 2.5)
    (_, state, _), = agent.outbox(10.0, (0.5, 1.5, 0.0))[:1]      # back where it gave up
    assert state["goal"] == (2.5, 2.5)
