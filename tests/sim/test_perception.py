"""One robot's pose estimate and maps from its own sensors (sim/perception.py)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from digitize.grid import FREE, OCCUPIED
from digitize.trajectory import PoseHistory
from sim.config import SimConfig
from sim.lidar import mount_transform
from sim.perception import Perception


def _wall_sweep(x: float = 1.0):
    """One turn of the 2D LiDAR of a robot standing at its start, facing +x, before a wall
    along x = `x` (readings within 3 m)."""
    cfg = SimConfig().lidar_2d
    period, n = 1.0 / cfg.rate_hz, cfg.samples
    azimuth = 2 * math.pi * np.arange(n) / n
    keep = np.cos(azimuth) > x / 3.0
    r = x / np.cos(azimuth[keep])
    points = np.stack([r * np.cos(azimuth[keep]), r * np.sin(azimuth[keep]), 0 * r], axis=1)
    return SimpleNamespace(sensor="lidar_2d", stamp=0.0, period=period, points=points,
                           times=np.arange(n)[keep] * period / n,
                           intensity=np.full(len(r), 0.5, np.float32),
                           T_robot_sensor=mount_transform(cfg.mount, cfg.mount_pitch_deg))


def _perception(start, motion_poses):
    motion = PoseHistory()
    for t, pose in motion_poses:
        motion.append(t, pose)
    return Perception(0, start=start, sim=SimConfig(), fidelity="fast", motion=motion)


def test_the_pose_is_the_last_mapped_one_moved_on_by_dead_reckoning_from_the_start():
    # The start is 2 m east and a quarter turn left in the world; dead reckoning (the odometry
    # frame) says 1 m ahead by t = 1 s.
    p = _perception((2.0, 0.0, math.pi / 2), [(0.0, (0.0, 0.0, 0.0)), (1.0, (1.0, 0.0, 0.0))])
    sweep = _wall_sweep()
    p.map_sweep(sweep, p.scan_2d(sweep))
    assert p.pose(0.0) == pytest.approx((2.0, 0.0, math.pi / 2))
    assert p.pose(1.0) == pytest.approx((2.0, 1.0, math.pi / 2))   # ahead is world +y


def test_returns_from_a_teammates_body_are_not_mapped_as_a_wall():
    mapped = {}
    for mates in ((), [(1.0, 0.0)]):
        p = _perception((0.0, 0.0, 0.0), [(0.0, (0.0, 0.0, 0.0)), (1.0, (0.0, 0.0, 0.0))])
        sweep = _wall_sweep()
        p.map_sweep(sweep, p.scan_2d(sweep), mates=mates)
        grid = p.mapper.grid.to_grid()
        mapped[bool(mates)] = grid.at(np.array([[1.02, 0.0], [1.02, 0.6]]))
    assert mapped[False].tolist() == [OCCUPIED, OCCUPIED]
    # Where the teammate stands the wall is left out; beyond its body the wall is mapped.
    assert mapped[True][0] != OCCUPIED and mapped[True][1] == OCCUPIED


def test_the_cloud_leaves_out_as_far_round_a_teammate_as_it_may_have_driven_since_its_word():
    near_wall = np.array([[1.02, 0.3]])   # 0.3 m from the teammate: past the grid's cut
    kept = {}
    for heard in (0.0, -0.5):   # its word as old as the sweep, then half a second older
        p = _perception((0.0, 0.0, 0.0), [(0.0, (0.0, 0.0, 0.0)), (1.0, (0.0, 0.0, 0.0))])
        sweep = _wall_sweep()
        p.map_sweep(sweep, p.scan_2d(sweep), mates=[(1.0, 0.0)], heard=[heard])
        points, _ = p.mapper.cloud.cloud()
        # How far along the wall from the teammate the cloud's points lie.
        kept[heard] = np.abs(points[:, 1])[np.abs(points[:, 0] - 1.0) < 0.05]
        # The grid is cut as before: the wall there is mapped either way.
        assert p.mapper.grid.to_grid().at(near_wall)[0] == OCCUPIED
    # The cloud's gap in the wall: the body's reach and a margin (10 cm) round where the
    # teammate said it was, and half a second at full speed (0.15 m) wider for a word that old.
    reach = SimConfig().robot.radius + 0.1
    assert kept[0.0].min() == pytest.approx(reach, abs=0.02)
    assert kept[-0.5].min() == pytest.approx(reach + 0.15, abs=0.02)


def test_the_clouds_cut_round_a_teammate_leaves_what_stands_above_its_body():
    p = _perception((0.0, 0.0, 0.0), [(0.0, (0.0, 0.0, 0.0))])
    # Three returns 0.25 m from a teammate at (1, 0): at its body's height, above it (a wall
    # or a table's top over it), and one 1 m off; the frame's base at the world's origin.
    points = np.array([[1.25, 0.0, 0.1], [1.25, 0.0, 0.6], [1.0, 1.0, 0.1]])
    cut = p._bodies([(1.0, 0.0)], [0.0], 0.0, np.eye(4), points, points[:, 0], points[:, 1])
    assert cut.tolist() == [True, False, False]


def test_where_the_camera_looked_is_marked_with_the_floor_under_the_robot():
    from sim.camera import Sight

    p = _perception((0.0, 0.0, 0.0), [(0.0, (0.0, 0.0, 0.0)), (1.0, (0.0, 0.0, 0.0))])
    p.look(0.0, Sight(np.linspace(-0.6, 0.6, 40), np.full(40, 2.0), (0.1, 0.0)))
    viewed = p.viewed.to_grid().at(np.array([(1.0, 0.0), (2.0, 0.0), (-0.05, 0.0), (1.0, 1.5)]))
    assert viewed.tolist()[:3] == [FREE, FREE, FREE] and viewed[3] != FREE
    assert p.viewed_changed
