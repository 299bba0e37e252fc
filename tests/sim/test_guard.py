"""One robot's driving guard: no command may bring its body closer to what its 2D LiDAR sees."""

import math

import numpy as np
import pytest

from digitize.trajectory import PoseHistory
from sim.config import NavConfig, SimConfig
from sim.guard import DrivingGuard
from tests.helpers import wall


def _guard(scan, *, moved=0.0, collab=False):
    """The guard of a robot at the origin facing +x whose last scan (taken at t = 0) is `scan`;
    by t = 1 it has driven `moved` metres ahead."""
    motion = PoseHistory()
    motion.append(0.0, (0.0, 0.0, 0.0))
    motion.append(1.0, (moved, 0.0, 0.0))
    sim = SimConfig()
    guard = DrivingGuard(nav=NavConfig(), robot=sim.robot, lidar=sim.lidar_2d, motion=motion,
                         where=lambda t: tuple(motion.at(np.array([t]))[0]), collab=collab)
    guard.take_scan(np.asarray(scan, float).reshape(-1, 2), 0.0)
    return guard


def test_a_wall_ahead_stops_driving_and_turning_but_not_backing_away():
    guard = _guard(wall(0.2))            # 4 cm beyond the body's front
    assert not guard.safe(1.0, 0.3, 0.0)
    assert not guard.safe(1.0, 0.0, 1.5)  # a corner would swing into it
    assert guard.safe(1.0, -0.1, 0.0)


def test_what_is_out_of_the_way_does_not_stop_the_robot():
    guard = _guard(wall(0.6) + [(-0.25, 0.0), (0.0, 0.4)])
    assert guard.safe(1.0, 0.3, 0.0)
    assert guard.safe(1.0, 0.0, 1.5)
    assert guard.safe(1.0, 0.3, 0.8)
    assert guard.safe(1.0, -0.1, 0.0)
    assert not _guard([(-0.2, 0.0)]).safe(1.0, -0.1, 0.0)  # it may not back into things


def test_a_turn_is_checked_along_its_arc():
    guard = _guard([(0.2, 0.16)])           # ahead and to the left, clear of the straight strip
    assert guard.safe(1.0, 0.3, 0.0)
    assert not guard.safe(1.0, 0.3, 1.5)   # the body would sweep into it turning left
    assert guard.safe(1.0, 0.3, -1.5)


@pytest.mark.parametrize("moved, safe", [(0.0, True), (0.1, False)])
def test_the_scan_is_moved_on_by_the_robots_own_motion(moved, safe):
    # 0.35 m ahead when scanned; after driving 0.1 m it is 0.25 m ahead, too close to go on.
    assert _guard(wall(0.35), moved=moved).safe(1.0, 0.3, 0.0) is safe


@pytest.mark.parametrize("before, collab, mate_at, mobile", [
    (0.35, True, (0.5, 0.0), True),   # a teammate standing still: it may set off at any moment
    (0.45, True, (0.5, 0.0), True),   # a teammate coming on
    (0.45, True, (3.0, 0.0), False),  # no teammate near it: taken as still
    (0.45, True, None, True),         # hearing no teammate (out of range): as a robot alone
    (0.35, False, None, False),       # alone: a face standing still
    (0.45, False, None, True),        # alone, it knows no teammate: whatever comes on may be one
    (0.30, False, None, False),       # alone, behind what was seen there: come into view past
])                                    # an edge (or going away), not coming on
def test_what_may_be_a_robot_is_kept_farther_from(before, collab, mate_at, mobile):
    # A face 0.35 m ahead; 0.36 s before, the scan saw `before` there. Were it a wall, driving
    # on at full speed would be safe (10 cm left after the checked 0.3 s); a robot, coming on or
    # standing still (it may set off), could close that gap too, so then only backing away is.
    guard = _guard(wall(before, -0.1, 0.1), collab=collab)
    mates = [] if mate_at is None else [mate_at]
    guard.take_scan(np.asarray(wall(0.35, -0.1, 0.1)), 0.36, mates=mates)
    assert bool(guard._scan_mobile.all()) is mobile
    assert guard.safe(0.36, 0.3, 0.0) is not mobile
    assert guard.safe(0.36, -0.1, 0.0)


def test_a_robot_alone_keeps_farther_from_what_it_saw_moving_for_a_while_after_it_stops():
    """Robots alone know nothing of each other. Two that faced each other, each standing
    still, took each other for a wall, and both set off at once into each other. What came on
    and then stopped is kept as far from for `moved_memory_s` after it was last seen moving:
    it may set off again."""
    guard = _guard(wall(0.45, -0.1, 0.1))
    face = np.asarray(wall(0.35, -0.1, 0.1))
    guard.take_scan(face, 0.36)                       # came on 0.1 m, then stood still
    memory = guard.nav.moved_memory_s
    # It is seen moving until no scan `moving_s` before has it elsewhere (by 0.66 s).
    for t in np.arange(0.46, 0.36 + memory + 0.8, 0.1):
        guard.motion.append(t, (0.0, 0.0, 0.0))
        guard.take_scan(face, t)
        if t < 0.36 + memory or t > 0.66 + memory:
            assert guard.safe(t, 0.3, 0.0) is bool(t > 0.66 + memory), t
        assert guard.safe(t, -0.1, 0.0)


def test_a_teammate_seen_is_not_let_inside_the_lidars_minimum_range():
    """A teammate's side 5 cm from the body's side is clear of the 2.5 cm gap, but driving on
    would bring it within 0.15 m of the LiDAR, which then no longer sees it, and a turn on
    the spot would swing the body into its corner. (A robot crept past a teammate so, and
    turned into it.) Moving away from it and turning away stay allowed; a wall there (no
    teammate near) is still seen where a turning corner would meet it, and is let closer."""
    side = [(x, 0.155) for x in np.linspace(0.0, 0.2, 9)]
    guard = _guard(side, collab=True)
    guard.take_scan(np.asarray(side), 0.0, mates=[(0.05, 0.26)])   # a teammate's body there
    assert not guard.safe(1.0, 0.1, 0.0)
    assert guard.safe(1.0, -0.1, 0.0) and guard.safe(1.0, 0.0, -1.5)
    assert _guard(side, collab=True).safe(1.0, 0.1, 0.0)


def test_a_robot_alone_still_guards_a_teammate_it_has_come_too_near_to_see():
    """A teammate's corner seen 0.2 m ahead and 0.13 m to the left, standing still; 0.15 m
    on, it is beside the body's side inside the LiDAR's minimum range, and the new scan does
    not have it. A robot alone knows no teammate: without the points it saw before, it would
    turn left on the spot into it (robots alone turned so into a teammate standing still).
    Turning away and backing off stay allowed, and the memory lasts `blind_memory_s`."""
    corner = [(0.2, 0.13)]
    guard = _guard(corner, moved=0.15)
    far = wall(1.5)
    guard.take_scan(np.asarray(far), 1.0)
    assert not guard.safe(1.0, 0.0, 1.5)
    assert guard.safe(1.0, 0.0, -1.5) and guard.safe(1.0, -0.1, 0.0)
    for t, guarded in ((2.9, True), (3.1, False)):     # seen at 0 s
        guard.motion.append(t, (0.15, 0.0, 0.0))
        guard.take_scan(np.asarray(far), t)
        assert guard.safe(t, 0.0, 1.5) is not guarded


def test_readings_under_the_lidars_minimum_range_do_not_hold_a_robot_beside_a_face():
    """A face 15.1 cm to the left of the LiDAR, along the body: its range noise puts some
    readings under the 15 cm minimum range, every scan. Taken for points come too near to
    be seen (and so perhaps a robot), renewed by each scan, they forbade driving on past
    them for good (a robot stood so beside a cabinet for six minutes). Dropped, the robot
    drives on along the face, and the face still guards the turn into it."""
    face = [(x, 0.151) for x in np.linspace(-0.3, 0.3, 49)]
    noisy = [(0.02, 0.147), (0.03, 0.146)]               # 14.8 and 14.9 cm: under the minimum
    guard = _guard(face + noisy)
    for t in np.arange(0.2, 4.01, 0.2):                   # standing still, scan after scan
        guard.motion.append(t, (0.0, 0.0, 0.0))
        guard.take_scan(np.asarray(face + noisy), t)
    assert guard.safe(t, 0.1, 0.0) and guard.safe(t, 0.3, 0.0)
    assert not guard.safe(t, 0.0, 1.5)                    # a corner would swing into it


def _random_near_scan(guard, rng, *, most: int, robot_share: float) -> None:
    """Give `guard` 1 to `most` scan points within reach of its body, a fifth of them a
    teammate on the move and a further `robot_share` some robot."""
    n = int(rng.integers(1, most + 1))
    r, a = rng.uniform(0.1, 0.45, n), rng.uniform(-math.pi, math.pi, n)
    moving = rng.random(n) < 0.2
    guard._scan_close = (np.stack([r * np.cos(a), r * np.sin(a)], axis=1), moving,
                         moving | (rng.random(n) < robot_share))
    guard._near_cache = (None, None, None)


def test_the_guards_quick_test_passes_only_moves_its_full_check_passes():
    # Random points about the body (some a teammate on the move, some a robot), random moves:
    # wherever the quick test says clear, the full check of the body's corners agrees.
    rng = np.random.default_rng(0)
    guard = _guard([(1.0, 0.0)])
    quick = stopped = 0
    for _ in range(3000):
        _random_near_scan(guard, rng, most=5, robot_share=0.2)
        now, v = rng.uniform(0.0, 0.3), rng.uniform(-0.3, 0.3)
        w = 0.0 if rng.random() < 0.2 else rng.uniform(-1.5, 1.5)
        guard._scan_near(now)
        clear = guard._surely_clear(now, v)
        guard._surely_clear = lambda *_: False
        safe = guard.safe(now, v, w)
        del guard._surely_clear
        assert safe or not clear
        quick += clear
        stopped += not safe
    assert quick > 300 and stopped > 300   # both sides of the guard were put to the test


def test_a_blocked_robots_moves_checked_together_as_each_alone():
    # A blocked robot checks up to eight moves at once (`first_safe`): the first it allows
    # is the first that `safe` allows checked one by one, scan and moves random.
    rng = np.random.default_rng(1)
    guard = _guard([(1.0, 0.0)])
    picked = set()
    for _ in range(1500):
        _random_near_scan(guard, rng, most=7, robot_share=0.3)
        now = rng.uniform(0.0, 0.3)
        moves = [(float(rng.choice([0.0, rng.uniform(-0.3, 0.3)])),
                  float(rng.choice([0.0, rng.uniform(-1.5, 1.5)])))
                 for _ in range(int(rng.integers(1, 9)))]
        alone = next((k for k, move in enumerate(moves) if guard.safe(now, *move)), None)
        assert guard.first_safe(now, moves) == alone
        picked.add(alone if alone is None or alone < 2 else 2)
    assert picked == {None, 0, 1, 2}   # none allowed, the first, and one further on
