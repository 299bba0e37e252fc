import math

import numpy as np
import pytest

from digitize.trajectory import PoseHistory
from sim.config import Lidar2DConfig, Lidar3DConfig, RobotConfig
from sim.lidar import DualLidar, SpinningLidar
from sim.raycast import BATCH, HIT_MATERIALS, ROBOT_MATERIAL, make_caster
from sim.scene import Furniture
from sim.world import World
from tests.helpers import box_room

ROOM = dict(width=4.0, depth=3.0)


def _still(pose, until=10.0):
    h = PoseHistory()
    h.append(0.0, pose)
    h.append(until, pose)
    return h


def _world(client, *robots):
    world = World(client, box_room(**ROOM, robots=[(2, 1.5, 0)]))
    for pose in robots:
        world.add_robot(pose, RobotConfig())
    return world


def _analytic_range(x, y, azimuth):
    """Distance from (x, y) along `azimuth` to the box room's inner faces."""
    c, s = np.cos(azimuth), np.sin(azimuth)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (ROOM["width"] - 0.05 - x) / c, (0.05 - x) / c)
        ty = np.where(s > 0, (ROOM["depth"] - 0.05 - y) / s, (0.05 - y) / s)
    return np.minimum(np.abs(tx), np.abs(ty))


@pytest.mark.parametrize("backend", ["embree", "pybullet"])
def test_2d_ranges_match_the_box_room_within_the_noise(client, backend):
    world = _world(client, (2.0, 1.2, 0.3))
    lidar = SpinningLidar.rplidar(Lidar2DConfig())
    frame = lidar.sweep(0.0, _still((2.0, 1.2, 0.3)), make_caster(world, backend), robot=0,
                        rng=np.random.default_rng(0))
    assert len(frame) == 1450
    r = np.linalg.norm(frame.points, axis=1)
    azimuth = np.arctan2(frame.points[:, 1], frame.points[:, 0]) + 0.3
    x, y = 2.0 + 0.0, 1.2  # the 2D LiDAR sits on the robot's centre
    expected = _analytic_range(x, y, azimuth)
    z = (r - expected) / np.maximum(0.0005, 0.01 * expected)
    assert abs(z.mean()) < 0.1 and 0.9 < z.std() < 1.1
    assert np.abs(z).max() < 5


def test_3d_ranges_match_walls_and_floor(client):
    world = _world(client, (2.0, 1.5, 0.0))
    cfg = Lidar3DConfig(sigma=0.0)
    lidar = SpinningLidar.multibeam(cfg)
    frame = lidar.sweep(0.0, _still((2.0, 1.5, 0.0)), make_caster(world, "embree"), robot=0,
                        rng=np.random.default_rng(0))
    T = frame.T_robot_sensor
    p = frame.points @ T[:3, :3].T + T[:3, 3] + [2.0, 1.5, 0.0]
    on_floor = np.abs(p[:, 2]) < 1e-4
    on_wall = (np.abs(p[:, 0] - 0.05) < 1e-4) | (np.abs(p[:, 0] - 3.95) < 1e-4) | \
        (np.abs(p[:, 1] - 0.05) < 1e-4) | (np.abs(p[:, 1] - 2.95) < 1e-4)
    assert (on_floor | on_wall).all()
    assert on_floor.sum() > 1000 and on_wall.sum() > 1000
    assert set(np.unique(frame.beam)) == set(range(cfg.beams))


def test_timestamps_rise_across_the_sweep_and_a_moving_robot_skews_it(client):
    world = _world(client, (1.0, 1.5, 0.0))
    history = PoseHistory()
    history.append(0.0, (1.0, 1.5, 0.0))
    history.append(1.0, (2.0, 1.5, 0.0))  # 1 m/s along x
    lidar = SpinningLidar.multibeam(Lidar3DConfig(sigma=0.0))
    frame = lidar.sweep(0.5, history, make_caster(world, "embree"), robot=0,
                        rng=np.random.default_rng(0))
    assert np.all(np.diff(frame.times) >= 0)
    assert frame.times[0] == pytest.approx(0.5)
    assert frame.times[-1] == pytest.approx(0.5 + 0.1 * (899 / 900))
    # Each point is seen from where the robot was at its own instant: placing all of them at
    # the sweep's start pose smears the east wall (x = 3.95) over the distance driven.
    T = frame.T_robot_sensor
    p = frame.points @ T[:3, :3].T + T[:3, 3]
    east = (np.abs(p[:, 1]) < 0.3) & (p[:, 0] > 0) & (p[:, 2] > 0.2)
    x_naive = p[east, 0] + 1.5
    x_true = p[east, 0] + 1.0 + (frame.times[east] - 0.0)
    assert np.abs(x_true - 3.95).max() < 1e-3
    assert np.ptp(x_naive) > 0.05


def test_backends_agree_ray_for_ray_including_other_robots(client):
    world = _world(client, (1.0, 1.5, 0.0), (2.5, 1.3, 0.7))  # robot 1 stands in robot 0's view
    lidar = SpinningLidar.multibeam(Lidar3DConfig())
    history = _still((1.0, 1.5, 0.0))
    a, b = (lidar.sweep(0.0, history, make_caster(world, backend), robot=0,
                        rng=np.random.default_rng(7)) for backend in ("embree", "pybullet"))
    assert len(a) == len(b) and len(a) > 10_000
    assert np.array_equal(a.beam, b.beam)
    error = np.linalg.norm(a.points - b.points, axis=1)
    # The house is the same triangles in both: equal to float precision. The other robot is a
    # primitive box in PyBullet, whose collision margin rounds its edges by about a centimetre.
    assert np.mean(error < 1e-4) > 0.995
    assert error.max() < 0.02
    # Some rays hit the other robot (its material has its own reflectivity).
    robot_hits = make_caster(world, "embree").cast(
        np.array([[1.0, 1.5, 0.08]]), np.array([[math.cos(-0.13), math.sin(-0.13), 0.0]]),
        max_range=10, robot=0)
    assert HIT_MATERIALS[robot_hits.material[0]] == "robot"


def test_a_robot_never_sees_itself(client):
    world = _world(client, (2.0, 1.5, 0.0))
    origins = np.tile([2.0, 1.5, 0.08], (8, 1))  # inside the robot's own body
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    dirs = np.stack([np.cos(angles), np.sin(angles), np.zeros(8)], axis=1)
    for backend in ("embree", "pybullet"):
        hits = make_caster(world, backend).cast(origins, dirs, max_range=10, robot=0)
        assert (hits.distance > 1.0).all(), backend


def test_pybullet_backend_handles_more_rays_than_one_batch(client):
    world = _world(client, (2.0, 1.5, 0.0))
    n = 2 * BATCH + 5
    angles = np.linspace(0, 2 * np.pi, n)
    dirs = np.stack([np.cos(angles), np.sin(angles), np.zeros(n)], axis=1)
    origins = np.tile([2.0, 1.5, 0.3], (n, 1))
    hits = make_caster(world, "pybullet").cast(origins, dirs, max_range=10, robot=0)
    assert np.isfinite(hits.distance).all()


def test_furniture_is_seen(client):
    world = World(client, box_room(robots=[(1.0, 1.5, 0)],
                                   furniture=[Furniture(center=(3.0, 1.5), size=(0.4, 0.4, 0.8))]))
    world.add_robot((1.0, 1.5, 0.0), RobotConfig())
    hits = make_caster(world, "embree").cast(np.array([[1.0, 1.5, 0.15]]),
                                             np.array([[1.0, 0.0, 0.0]]), max_range=12, robot=0)
    assert hits.distance[0] == pytest.approx(1.8, abs=1e-4)
    assert HIT_MATERIALS[hits.material[0]] == "furniture"


def test_dual_lidar_delivers_both_sensors_at_their_rates(client):
    world = _world(client, (2.0, 1.5, 0.0))
    dual = DualLidar(Lidar2DConfig(), Lidar3DConfig())
    caster = make_caster(world, "embree")
    history = _still((2.0, 1.5, 0.0))
    frames = dual.poll(1.0, history, caster, robot=0, rng=np.random.default_rng(0))
    by_sensor = {s: [f for f in frames if f.sensor == s] for s in ("lidar_2d", "lidar_3d")}
    assert len(by_sensor["lidar_3d"]) == 10 and len(by_sensor["lidar_2d"]) == 5
    assert [f.stamp for f in frames] == sorted(f.stamp for f in frames)


def test_same_seed_same_frames(client):
    world = _world(client, (2.0, 1.5, 0.0))
    lidar = SpinningLidar.multibeam(Lidar3DConfig())
    history = _still((2.0, 1.5, 0.0))
    caster = make_caster(world, "embree")
    a, b, c = (lidar.sweep(0.0, history, caster, robot=0, rng=np.random.default_rng(s))
               for s in (4, 4, 5))
    assert np.array_equal(a.points, b.points) and np.array_equal(a.intensity, b.intensity)
    assert not np.array_equal(a.points, c.points)


def test_robot_box_test_culls_rays_without_changing_a_hit(client):
    """The culled slab test against every ray's plain slab test, from near and far."""
    from sim.raycast import _ray_boxes

    world = _world(client, (2.0, 1.5, 0.4))
    other = world.robots[0]
    rng = np.random.default_rng(3)
    origins = rng.uniform((0.2, 0.2, 0.0), (3.8, 2.8, 0.3), (20_000, 3))
    origins[:2000] = (2.0, 1.5, 0.1) + rng.normal(0, 0.15, (2000, 3))   # some at the box
    directions = rng.normal(size=(20_000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    [(index, got, got_cos)] = _ray_boxes(world, [other], origins, directions)

    position, quat = world.client.getBasePositionAndOrientation(other.body)
    yaw = 2 * math.atan2(quat[2], quat[3])
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                  [0, 0, 1]])
    half = np.array([other.config.length, other.config.width, other.config.height]) / 2
    o, d = (origins - position) @ R, directions @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - o) / d, (half - o) / d
    near = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf).max(axis=1)
    far = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(axis=1)
    hit = (near <= far) & (near > 0)
    assert 200 < hit.sum() < len(hit)
    assert np.array_equal(index, np.flatnonzero(hit))
    assert np.allclose(got, near[hit])
    assert (got_cos > 0).all()


@pytest.mark.parametrize("other", [(2.6, 1.5, 0.3), (1.75, 1.15, 1.2), (3.4, 2.3, -0.5)])
def test_culling_a_sweep_by_its_columns_changes_no_hit(client, other):
    """A 3D sweep's columns culled as fans (one origin, one plane) against the same rays one by
    one, with a teammate beside the robot, behind it at an angle, and across the room."""
    world = _world(client, (2.0, 1.5, 0.2), other)
    lidar = SpinningLidar.multibeam(Lidar3DConfig())
    origins, dirs, _ = lidar.rays(0.0, _still((2.0, 1.5, 0.2)))
    caster = make_caster(world, "embree")
    fans = caster.cast(origins, dirs, max_range=12, robot=0, fan=lidar.directions.shape[1])
    rays = caster.cast(origins, dirs, max_range=12, robot=0)
    assert (fans.material == ROBOT_MATERIAL).sum() > 50
    for a, b in ((fans.distance, rays.distance), (fans.material, rays.material),
                 (fans.cos_incidence, rays.cos_incidence)):
        assert np.array_equal(a, b)
