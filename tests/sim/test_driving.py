"""Path following under the driving guard: how a robot steers past what its guard forbids,
and gives way."""

import math

import numpy as np
import pytest

from digitize.trajectory import PoseHistory
from sim.config import NavConfig, SimConfig
from sim.driving import Driver
from sim.guard import DrivingGuard
from tests.helpers import wall


def _driver(scan, *, moved=0.0, robot=0):
    """Robot `robot`'s driver at the origin facing +x whose guard's last scan (taken at t = 0)
    is `scan`; by t = 1 it has driven `moved` metres ahead."""
    motion = PoseHistory()
    motion.append(0.0, (0.0, 0.0, 0.0))
    motion.append(1.0, (moved, 0.0, 0.0))
    nav, sim = NavConfig(), SimConfig()
    guard = DrivingGuard(nav=nav, robot=sim.robot, lidar=sim.lidar_2d, motion=motion,
                         where=lambda t: (0.0, 0.0, 0.0), collab=False)
    guard.take_scan(np.asarray(scan, float).reshape(-1, 2), 0.0)
    return Driver(robot, nav=nav, robot=sim.robot, guard=guard)


@pytest.mark.parametrize("robot, gives_way_after", [(0, 1.0), (2, 3.0)])
def test_a_robot_held_back_gives_way_after_its_turn(robot, gives_way_after):
    """Robot k, blocked (another robot in the way), backs off after (k + 1) yield_s: of two
    robots in each other's way, one moves first."""
    driver = _driver(wall(0.2), robot=robot)
    path = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])
    pose, t0 = (0.0, 0.0, 0.0), 1.0
    assert driver.command(t0, pose, path) == (0.0, 0.0)
    assert driver.command(t0 + gives_way_after - 0.05, pose, path) == (0.0, 0.0)
    assert driver.command(t0 + gives_way_after + 0.05, pose, path) == (-0.1, 0.0)
    assert driver.command(t0 + gives_way_after + 0.5, pose, path) == (-0.1, 0.0)   # a second


def test_a_robot_along_a_wall_creeps_out_on_an_arc_to_turn():
    """A wall along its left side, 2.6 cm from the rear corner, which turning on the spot
    would swing into, and its path turns back to the right behind it; backing off only gets
    it closer. Once it has given goals up there (a robot was wedged so for 340 s of a
    mission), it creeps out ahead."""
    driver = _driver([(x, 0.131 + (x + 0.1575) / 12) for x in np.linspace(-0.6, 0.6, 121)])
    path = np.array([[0.0, 0.0], [-0.1, -0.3], [-0.4, -0.4], [-1.0, -0.5]])
    pose = (0.0, 0.0, 0.0)
    assert driver.command(1.0, pose, path) == (0.0, 0.0)        # blocked
    assert not driver.guard.safe(1.0, -0.1, 0.0)
    assert driver.command(2.05, pose, path) == (0.0, 0.0)       # it cannot back off
    driver.wedged = True   # it has given a goal up twice where it stands
    v, w = driver.command(3.1, pose, path)                      # after yield_s
    assert v > 0 and w <= 0 and driver.guard.safe(3.1, v, w)
    assert driver.command(3.5, pose, path) == (v, w)            # for a second
    # Had the path bent back gently, ahead of it, it would have driven on at once.
    driver = _driver([(x, 0.131 + (x + 0.1575) / 12) for x in np.linspace(-0.6, 0.6, 121)])
    path = np.array([[0.0, 0.0], [0.4, -0.2], [-0.2, -0.4], [-1.0, -0.5]])
    v, w = driver.command(1.0, (0.0, 0.0, 0.0), path)
    assert v > 0 and w == 0


def test_a_robot_beside_a_door_jamb_drives_on_past_it_before_turning():
    """A door jamb 3.5 cm beside the body's front-left corner and the path bending gently
    left: any turn now swings the corner into the jamb, but straight ahead is clear and brings
    the path nearer. (Two robots stood so in doorways, backing off and coming back, until
    they gave their goals up.)"""
    driver = _driver([(0.145, 0.14)])
    path = np.array([[0.0, 0.0], [0.3, 0.08], [1.0, 0.3]])
    assert not driver.guard.safe(1.0, 0.0, 0.5) and not driver.guard.safe(1.0, 0.15, 0.5)
    v, w = driver.command(1.0, (0.0, 0.0, 0.0), path)
    assert v > 0 and w == 0
    # Getting on, it is not held back: no backing off to give way after yield_s (it backed
    # off for a second, came back for one, and so made no progress).
    assert driver.command(2.2, (0.0, 0.0, 0.0), path) == (v, w)


def test_held_back_by_a_jamb_the_path_bends_round_it_follows_the_path_closely():
    """In a doorway, heading for where the path goes after its bend round the jamb: pure
    pursuit points straight at it and the body's front corner is 4.5 cm from it. The path
    itself first goes on to the right: followed closely, that is a turn on the spot to the
    right, away from the jamb. (A robot stood so for 20 s, trying ahead and backing off, and
    gave up four goals.)"""
    first = np.linspace(0, 0.2, 5)[:, None] * [math.cos(-0.75), math.sin(-0.75)]
    bend = first[-1] + np.linspace(0.05, 1.0, 20)[:, None] * [0.832, 0.555]
    driver = _driver([(0.201, 0.127), (0.183, 0.143), (0.166, 0.162), (0.152, 0.168)])
    path = np.concatenate([first, bend])
    # Pure pursuit's point 0.35 m on is dead ahead, and straight on is into the jamb.
    ahead = next(p for p in path if math.hypot(*p) >= driver.nav.lookahead)
    assert abs(math.atan2(ahead[1], ahead[0])) < 0.1 and not driver.guard.safe(1.0, 0.15, 0.0)
    v, w = driver.command(1.0, (0.0, 0.0, 0.0), path)
    assert v == 0 and w < -1.0 and driver.guard.safe(1.0, v, w)


def test_a_robot_wedged_by_a_jamb_with_its_path_behind_it_backs_round():
    """In the default house's kitchen door, facing 45 degrees off the way it must go, the
    jamb by the front-left corner: every turn on the spot swings a corner into it, straight
    on is not the way (the path lies behind), and backing straight off makes no room.
    Backing while turning towards the path does. (A robot stood so for 17 s, and its team
    took 49 s to reach both victims; 35 s backing round.)"""
    # The end of the wall x 5.45-5.55, y >= 1.95 (it runs 5 cm past its end point), seen
    # from (5.65, 1.86) facing 45 degrees, in the body's frame.
    c, s = math.cos(-math.pi / 4), math.sin(-math.pi / 4)

    def body(points):
        return np.array([(c * (x - 5.65) - s * (y - 1.86), s * (x - 5.65) + c * (y - 1.86))
                         for x, y in points])

    # The jamb's nearest points lie inside the LiDAR's minimum range there: they were seen
    # from 8 cm back, and the scan is moved on by the robot's motion since.
    jamb = body([(x, 1.95) for x in np.linspace(5.45, 5.55, 6)]
                + [(5.55, y) for y in np.linspace(1.95, 2.6, 27)])
    driver = _driver(jamb + (0.08, 0.0), moved=0.08)
    path = body([(5.65, 1.86), (5.63, 1.62), (5.3, 1.5), (4.5, 1.6)])
    assert not driver.guard.safe(1.0, 0.0, -1.5) and not driver.guard.safe(1.0, 0.0, 1.5)
    v, w = driver.command(1.0, (0.0, 0.0, 0.0), path)
    assert v < 0 and w < 0            # backing, and turning right, towards the path
    assert driver.guard.safe(1.0, v, w)
