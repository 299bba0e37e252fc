import math

import numpy as np
import pytest

from sim.config import RobotConfig, WheelConfig
from sim.errors import SceneError
from sim.robot import DiffDriveRobot, WheelOdometry
from sim.world import World
from tests.helpers import box_room

EXACT = WheelConfig(radius_error=0, base_error=0, slip=0, tick_noise=0, ticks_per_rev=100_000)


def _robot(client, pose=(2.0, 1.5, 0.0), wheels=EXACT, scene=None, seed=0):
    world = World(client, scene or box_room())
    return world, DiffDriveRobot(world, pose, config=RobotConfig(), wheels=wheels,
                                 rng=np.random.default_rng(seed))


def test_a_wall_stops_the_robot(client):
    _, robot = _robot(client)
    for _ in range(1000):  # 10 s at full speed toward the east wall (inner face x = 3.95)
        result = robot.step(0.3, 0.0, 0.01)
    front = robot.pose[0] + RobotConfig().length / 2
    assert result.blocked
    assert 3.95 - 0.01 <= front <= 3.95


def test_blocked_wheels_keep_counting(client):
    _, robot = _robot(client, pose=(3.95 - 0.16, 1.5, 0.0))
    before = robot.encoder_ticks()
    x = robot.pose[0]
    for _ in range(50):
        robot.step(0.2, 0.0, 0.01)
    assert robot.pose[0] == pytest.approx(x, abs=0.003)
    assert (robot.encoder_ticks() - before).min() > 0


def test_robots_do_not_pass_through_each_other(client):
    world = World(client, box_room(6, 3))
    a = DiffDriveRobot(world, (1.0, 1.5, 0.0), config=RobotConfig(), wheels=EXACT,
                       rng=np.random.default_rng(0))
    b = DiffDriveRobot(world, (2.0, 1.5, math.pi), config=RobotConfig(), wheels=EXACT,
                       rng=np.random.default_rng(1))
    for _ in range(600):
        a.step(0.3, 0, 0.01)
        b.step(0.3, 0, 0.01)
    gap = b.pose[0] - a.pose[0]
    assert RobotConfig().length - 0.01 <= gap <= RobotConfig().length + 0.02


def test_start_in_collision_is_refused(client):
    world = World(client, box_room())
    with pytest.raises(SceneError, match="collides"):
        DiffDriveRobot(world, (0.1, 1.5, 0.0), config=RobotConfig(), wheels=EXACT,
                       rng=np.random.default_rng(0))


def test_speed_limits_hold(client):
    _, robot = _robot(client)
    robot.step(5.0, 0.0, 0.1)
    assert robot.pose[0] - 2.0 == pytest.approx(0.03, abs=1e-6)
    _, robot = _robot(client)
    robot.step(0.0, 9.0, 0.1)
    assert robot.pose[2] == pytest.approx(0.15, abs=1e-6)


def test_exact_wheels_give_exact_odometry(client):
    _, robot = _robot(client)
    odom = WheelOdometry(EXACT, robot.pose)
    odom.update(robot.encoder_ticks())
    for k in range(300):
        robot.step(0.15, 0.4 * math.sin(k / 40), 0.01)
        odom.update(robot.encoder_ticks())
    assert np.allclose(odom.pose, robot.pose, atol=2e-4)


def test_noisy_wheels_drift_and_the_seed_decides_how(client):
    def run(seed):
        _, robot = _robot(client, wheels=WheelConfig(), seed=seed)
        odom = WheelOdometry(WheelConfig(), robot.pose)
        odom.update(robot.encoder_ticks())
        for _ in range(400):
            robot.step(0.2, 0.3, 0.01)
            odom.update(robot.encoder_ticks())
        return np.array(robot.pose), np.array(odom.pose)

    truth, est = run(1)
    assert 1e-4 < np.linalg.norm(truth[:2] - est[:2]) < 0.05
    again_truth, again_est = run(1)
    assert np.array_equal(truth, again_truth) and np.array_equal(est, again_est)
    assert not np.array_equal(run(2)[1], est)
