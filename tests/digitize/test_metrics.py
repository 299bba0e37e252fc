import math

import numpy as np
import pytest
import trimesh

from digitize import metrics as m
from digitize.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from digitize.trajectory import Trajectory, poses_from_planar, read_tum, write_tum


def _square(n=400, side=5.0):
    """A square loop, travelled at constant speed: (x, y, yaw) arrays."""
    s = np.linspace(0, 4 * side, n, endpoint=False)
    leg = (s // side).astype(int)
    u = s - leg * side
    corners = np.array([[0, 0], [side, 0], [side, side], [0, side]], float)
    dirs = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], float)
    xy = corners[leg] + u[:, None] * dirs[leg]
    yaw = leg * math.pi / 2
    return xy[:, 0], xy[:, 1], yaw


def _traj(x, y, yaw):
    return Trajectory(np.arange(len(x)) * 0.1, poses_from_planar(x, y, yaw))


def test_identical_trajectories_score_zero():
    gt = _traj(*_square())
    assert m.ate_rmse(gt, gt) == pytest.approx(0, abs=1e-9)
    assert m.rpe_percent(gt, gt) == pytest.approx(0, abs=1e-9)
    assert m.drift_percent(gt, gt) == pytest.approx(0, abs=1e-9)
    assert m.yaw_drift_deg_per_10m(gt, gt) == pytest.approx(0, abs=1e-9)


def test_ate_ignores_a_rigid_offset_but_not_noise():
    x, y, yaw = _square()
    gt = _traj(x, y, yaw)
    c, s = math.cos(0.7), math.sin(0.7)
    moved = _traj(c * x - s * y + 3, s * x + c * y - 2, yaw + 0.7)
    assert m.ate_rmse(moved, gt) == pytest.approx(0, abs=1e-9)
    rng = np.random.default_rng(0)
    noisy = _traj(x + rng.normal(0, 0.02, len(x)), y + rng.normal(0, 0.02, len(x)), yaw)
    assert m.ate_rmse(noisy, gt) == pytest.approx(0.02 * math.sqrt(2), rel=0.15)


def test_a_one_percent_scale_error_is_one_percent_rpe_and_drift():
    x, y, yaw = _square()
    gt, est = _traj(x, y, yaw), _traj(1.01 * x, 1.01 * y, yaw)
    # Segments across a corner travel 1 m but move less (the chord): a little under 1 %.
    assert 0.95 < m.rpe_percent(est, gt) <= 1.0
    # The loop closes, so the final error is 1 % of the last position's distance from start.
    final = 0.01 * math.hypot(x[-1], y[-1])
    assert m.drift_percent(est, gt) == pytest.approx(final / 20 * 100, rel=0.05)


def test_yaw_drift_of_a_constant_heading_error_rate():
    n = 1000  # 50 m straight; the estimate turns by 0.1 degree per metre
    x = np.linspace(0, 50, n)
    gt = _traj(x, np.zeros(n), np.zeros(n))
    yaw_err = np.radians(0.1) * x
    est_xy = np.cumsum(np.stack([np.cos(yaw_err), np.sin(yaw_err)], 1) * (50 / (n - 1)), 0)
    est_xy = np.vstack([[0, 0], est_xy[:-1]])
    est = _traj(est_xy[:, 0], est_xy[:, 1], yaw_err)
    assert m.yaw_drift_deg_per_10m(est, gt) == pytest.approx(1.0, rel=0.03)


def test_stamps_must_match():
    gt = _traj(*_square())
    shifted = Trajectory(gt.stamps + 0.05, gt.poses)
    with pytest.raises(ValueError):
        m.ate_rmse(shifted, gt)


def test_tum_round_trip(tmp_path):
    x, y, yaw = _square(50)
    traj = _traj(x, y, yaw)
    write_tum(tmp_path / "t.tum", traj)
    back = read_tum(tmp_path / "t.tum")
    assert np.allclose(back.stamps, traj.stamps) and np.allclose(back.poses, traj.poses, atol=1e-8)
    first = (tmp_path / "t.tum").read_text().splitlines()[0].split()
    assert len(first) == 8 and float(first[-1]) == pytest.approx(1.0)  # qw of the identity


@pytest.mark.parametrize("lines, message", [
    (["0 1 2 3 0 0 0 1", "1 nan 2 3 0 0 0 1"], "line 2: NaN or infinite value"),
    (["0 1 2 3 0 0 0 0"], "line 1: quaternion of zero length"),   # scipy's ValueError before
    (["1 0 0 0 0 0 0 1", "# a comment", "0.5 0 0 0 0 0 0 1"],
     "line 3: time 0.5 s is before the line before's 1 s"),
    (["0 1 2"], "line 1: expected 8 values, got 3"),
])
def test_a_tum_file_that_cannot_be_a_trajectory_is_refused_naming_the_line(tmp_path, lines,
                                                                            message):
    # Each of the first three was read, and an ATE against it came out wrong or raised.
    from digitize.trajectory import TrajectoryError

    (tmp_path / "t.tum").write_text("\n".join(lines) + "\n")
    with pytest.raises(TrajectoryError, match=f"t.tum: {message}"):
        read_tum(tmp_path / "t.tum")


def test_map_scores_on_a_box():
    mesh = trimesh.creation.box(extents=(2, 2, 2))
    on_surface, _ = trimesh.sample.sample_surface(mesh, 20000, seed=1)
    truth, _ = trimesh.sample.sample_surface(mesh, 5000, seed=2)
    good = m.map_scores(on_surface.astype(np.float32), mesh, truth)
    assert good["map_accuracy_m"] < 1e-4 and good["map_completeness_5cm"] > 0.99
    # The same map pushed 10 cm off the surface: accurate to 10 cm, complete only at 20 cm.
    off = on_surface * (1.1 / 1.0)
    bad = m.map_scores(off.astype(np.float32), mesh, truth)
    assert 0.08 < bad["map_accuracy_m"] < 0.12
    assert bad["map_completeness_5cm"] < 0.05 and bad["map_completeness_20cm"] > 0.95
    # Half the box missing: half complete.
    half = m.map_scores(on_surface[on_surface[:, 0] > 0].astype(np.float32), mesh, truth)
    assert 0.4 < half["map_completeness_5cm"] < 0.75


def test_observable_samples_exclude_hidden_faces():
    room = trimesh.creation.box(extents=(6, 6, 3))
    room.invert()  # seen from inside
    sensor = np.eye(4)
    sensor[:3, 3] = (0, 0, 0)
    samples = m.observable_samples(room, sensor[None], count=20000, vertical_fov_deg=30,
                                   max_range=8)
    elevation = np.degrees(np.arctan2(samples[:, 2], np.hypot(samples[:, 0], samples[:, 1])))
    assert len(samples) > 1000 and np.abs(elevation).max() < 16.5


def test_occupancy_iou_on_hand_made_grids():
    truth = OccupancyGrid(np.array([[FREE, FREE, OCCUPIED, UNKNOWN]] * 2, np.int8), 1.0, (0, 0))
    same = m.occupancy_iou(truth, truth)
    assert same == {"occupancy_iou_free": 1.0, "occupancy_iou_occupied": 1.0}
    est = OccupancyGrid(np.array([[FREE, UNKNOWN, OCCUPIED, OCCUPIED]] * 2, np.int8), 1.0,
                        (0, 0))
    got = m.occupancy_iou(est, truth)
    assert got["occupancy_iou_free"] == pytest.approx(0.5)
    assert got["occupancy_iou_occupied"] == pytest.approx(0.5)
