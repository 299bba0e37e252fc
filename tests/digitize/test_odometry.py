"""Odometry and frame assembly on short simulated runs and on hand-made frames."""

import logging
import math
from dataclasses import dataclass

import numpy as np
import pytest

from digitize import metrics
from digitize.frames import SENSOR_2D, SENSOR_3D, BaseFrame, FrameAssembler
from digitize.odometry import LidarOdometry, OdometryConfig, deskew
from digitize.trajectory import PoseHistory, Trajectory, poses_from_planar
from sim.config import SimConfig, WheelConfig
from sim.run import ScriptDriver, simulate
from sim.scene import Furniture
from tests.helpers import box_room


def _room():
    return box_room(6, 5, robots=[(1.0, 1.0, 0.0)], furniture=[
        Furniture(center=(3.0, 3.6), size=(1.0, 0.6, 0.8)),
        Furniture(center=(4.8, 1.2), size=(0.5, 0.9, 1.0), yaw=0.4),
        Furniture(center=(1.2, 4.2), size=(0.8, 0.5, 0.6))])


def _record(segments, *, wheels=None, start=(1.0, 1.0, 0.0)):
    config = SimConfig(wheels=wheels or WheelConfig())
    frames, assembler = [], FrameAssembler()
    run = simulate(scene=_room(), config=config, seed=1, start=start,
                   driver=ScriptDriver(segments),
                   on_frame=lambda f, wheel, truth: frames.extend(assembler.add(f)),
                   max_time=1e6)
    frames.extend(assembler.flush())
    return frames, run


def _truth(frames, run, start):
    stamps = np.array([f.stamp for f in frames])
    rel = run.truth.relative(0.0, stamps)
    return Trajectory(stamps, poses_from_planar(*rel.T))


@pytest.mark.slow
def test_lidar_odometry_beats_wheel_odometry_on_a_short_drive():
    # Poorly calibrated wheels (3 % radius, 4 % base error) drift; the LiDAR corrects them.
    wheels = WheelConfig(radius_error=0.03, base_error=0.04)
    segments = [(6, 0.25, 0.0), (2, 0.0, 0.8), (6, 0.25, 0.1), (2, 0.0, -0.8), (4, 0.25, 0.0)]
    frames, run = _record(segments, wheels=wheels)
    truth = _truth(frames, run, (1.0, 1.0, 0.0))
    odometry = LidarOdometry()
    lidar = Trajectory(truth.stamps, np.array([odometry.register(f, run.wheel).pose
                                               for f in frames]))
    wheel_rel = run.wheel.relative(0.0, truth.stamps)
    wheel = Trajectory(truth.stamps, poses_from_planar(*wheel_rel.T))
    ate_lidar, ate_wheel = metrics.ate_rmse(lidar, truth), metrics.ate_rmse(wheel, truth)
    assert ate_lidar < 0.03
    assert ate_lidar < ate_wheel / 3, (ate_lidar, ate_wheel)
    assert odometry.fallbacks == 0


@dataclass
class _Sweep:
    sensor: str
    stamp: float
    period: float
    points: np.ndarray
    times: np.ndarray
    intensity: np.ndarray
    T_robot_sensor: np.ndarray


def _sweep(sensor, stamp, n, period, rng, z=0.3):
    a = rng.uniform(0, 2 * np.pi, n)
    points = np.stack([3 * np.cos(a), 3 * np.sin(a), np.full(n, z)], axis=1)
    return _Sweep(sensor, stamp, period, points, stamp + np.sort(rng.uniform(0, period, n)),
                  np.ones(n, np.float32), np.eye(4))


def test_assembler_pairs_each_3d_sweep_with_the_2d_points_of_its_window():
    rng = np.random.default_rng(0)
    assembler = FrameAssembler()
    out = []
    out += assembler.add(_sweep("lidar_3d", 0.0, 100, 0.1, rng))
    assert out == []  # the 2D sensor has not covered [0, 0.1) yet
    out += assembler.add(_sweep("lidar_2d", 0.0, 180, 0.18, rng))
    out += assembler.add(_sweep("lidar_3d", 0.1, 100, 0.1, rng))
    out += assembler.add(_sweep("lidar_2d", 0.18, 180, 0.18, rng))
    assert [f.stamp for f in out] == [0.0, 0.1]
    for f in out:
        assert np.all(np.diff(f.times) >= 0)
        assert ((f.times >= f.stamp) & (f.times < f.stamp + 0.1)).all()
        assert (f.sensor == SENSOR_3D).sum() == 100 and (f.sensor == SENSOR_2D).sum() > 60


def test_bad_frames_are_cleaned_or_skipped_not_fatal(caplog):
    rng = np.random.default_rng(0)
    bad = _sweep("lidar_3d", 0.0, 200, 0.1, rng)
    bad.points[:10] = np.nan
    bad.points[10:15] = np.inf
    bad.times[15:20] = np.nan
    empty = _Sweep("lidar_3d", 0.1, 0.1, np.empty((0, 3)), np.empty(0), np.empty(0), np.eye(4))
    equal = _sweep("lidar_3d", 0.2, 200, 0.1, rng)
    equal.times[:] = 0.2
    mismatched = _Sweep("lidar_3d", 0.3, 0.1, np.zeros((5, 3)), np.zeros(4), np.zeros(5),
                        np.eye(4))
    assembler = FrameAssembler(with_2d=False)
    wheel = PoseHistory()
    wheel.append(0.0, (0, 0, 0))
    wheel.append(1.0, (2.0, 0, 0))  # 20 cm per frame: every frame is a keyframe
    odometry = LidarOdometry()
    with caplog.at_level(logging.WARNING):
        frames = [f for s in (bad, empty, equal, mismatched) for f in assembler.add(s)]
        steps = [odometry.register(f, wheel) for f in frames]
    assert [len(f) for f in frames] == [180, 0, 200, 0]
    assert all(np.isfinite(s.pose).all() for s in steps)
    assert "NaN/inf" in caplog.text and "skipped" in caplog.text
    assert odometry.fallbacks >= 1  # the empty frame fell back to the wheels


@pytest.mark.parametrize("times", [[0.02, 0.09, 0.17],
                                   # columns of beams measured at one instant, in any order
                                   [0.17, 0.02, 0.02, 0.09, 0.17, 0.17]])
def test_deskew_undoes_the_motion_during_a_sweep(times):
    # The robot drives 1 m/s along x and turns 1 rad/s; a wall point seen at time t was at
    # the body pose of time t. Deskewed, all of them land where the body at t=0 sees them.
    motion = PoseHistory()
    for t in np.linspace(0, 0.2, 21):
        yaw = 1.0 * t
        x = math.sin(yaw) if yaw else 0.0
        y = 1 - math.cos(yaw)
        motion.append(float(t), (x, y, yaw))
    times = np.array(times)
    world = np.array([[3.0, 0.5, 0.3], [2.0, -1.0, 0.3], [-1.0, 2.0, 0.3], [1.5, 1.5, 0.1],
                      [0.5, -2.0, 0.6], [-2.0, -0.5, 0.3]])[:len(times)]
    body = motion.at(times)
    local = []
    for p, (x, y, yaw) in zip(world, body, strict=True):
        c, s = math.cos(yaw), math.sin(yaw)
        d = p[:2] - (x, y)
        local.append([c * d[0] + s * d[1], -s * d[0] + c * d[1], p[2]])
    frame = BaseFrame(stamp=0.0, period=0.2, points=np.array(local), times=times,
                      intensity=np.ones(len(times), np.float32),
                      sensor=np.ones(len(times), np.uint8), origin=np.zeros((len(times), 3)))
    assert np.allclose(deskew(frame, motion), world, atol=1e-3)


def test_standstill_does_not_drift():
    frames, run = _record([(8, 0.0, 0.0)])
    odometry = LidarOdometry(OdometryConfig())
    poses = [odometry.register(f, run.wheel).pose for f in frames]
    # Only the encoders' one-tick jitter moves it (a tick is 0.2 mm of wheel travel).
    assert np.abs(np.array(poses)[:, :2, 3]).max() < 1e-3


def test_a_pose_history_answers_one_time_as_it_answers_many():
    # The one-time path (Python floats, asked every step) and the many-time one (numpy's interp)
    # agree: before the first pose, on and between poses, after the last, across the yaw wrap.
    rng = np.random.default_rng(3)
    history = PoseHistory()
    t = np.cumsum(rng.uniform(0.01, 0.1, 40))
    for k, stamp in enumerate(t):
        history.append(float(stamp), (math.sin(k), 0.1 * k, math.remainder(0.4 * k, 2 * math.pi)))
    asked = np.concatenate([[t[0] - 1, t[-1] + 1], t[::7], rng.uniform(t[0], t[-1], 20)])
    for t_ref in (t[0] - 0.5, t[3], (t[10] + t[11]) / 2, t[-1] + 0.5):
        many = history.relative(t_ref, asked)
        one = np.array([history.relative_one(t_ref, a) for a in asked])
        np.testing.assert_allclose(one, many, atol=1e-12)
        np.testing.assert_array_equal(history.relative(t_ref, asked[:1])[0], one[0])
    np.testing.assert_allclose(np.array([history.at(np.array([a]))[0] for a in asked]),
                               history.at(asked), atol=1e-12)
    with pytest.raises(ValueError):
        PoseHistory().relative_one(0.0, 1.0)


def test_icp_stops_where_the_config_says():
    # The convergence threshold reaches KISS-ICP: a coarse one ends ICP sooner, elsewhere (by
    # about 1 cm here), and both stay on the true path.
    frames, run = _record([(3, 0.25, 0.0), (1, 0.0, 0.8)])
    truth = _truth(frames, run, (1.0, 1.0, 0.0))
    estimates = {}
    for convergence in (1e-4, 3e-2):
        odometry = LidarOdometry(OdometryConfig(convergence=convergence))
        estimates[convergence] = np.array([odometry.register(f, run.wheel).pose
                                           for f in frames])
        ate = metrics.ate_rmse(Trajectory(truth.stamps, estimates[convergence]), truth)
        assert ate < 0.03, (convergence, ate)
        assert odometry.fallbacks == 0
    gap = np.abs(estimates[1e-4][:, :2, 3] - estimates[3e-2][:, :2, 3]).max()
    assert gap > 1e-4, gap
