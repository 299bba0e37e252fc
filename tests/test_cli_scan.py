"""`mustaksheef scan` end to end, in a small room with a short route."""

import json
import math
import shlex
import subprocess
import sys

import numpy as np
import pytest
import yaml

from digitize.pcd import read_pcd
from digitize.trajectory import read_tum
from sim.config import load_config
from tests.helpers import HOUSE, box_room, write_yaml

ROUTE = {"speed": 0.25, "waypoints": [[1.0, 1.5], [3.0, 1.5], [3.0, 2.2]]}


def mustaksheef(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "digitize.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


def assert_replay_hint(stdout: str, out) -> None:
    """The run's last line says how to replay it, and that folder loads in the viewer."""
    from viewer import load_run

    line = stdout.strip().splitlines()[-1]
    assert line == f"replay in the browser: mustaksheef view {shlex.quote(str(out))}", line
    load_run(shlex.split(line.split(": ", 1)[1])[2])


@pytest.fixture
def room(tmp_path):
    scene = box_room(robots=[(1.0, 1.5, 0.0)]).model_dump(mode="json")
    return write_yaml(tmp_path / "room.yaml", scene), write_yaml(tmp_path / "route.yaml", ROUTE)


def test_scan_writes_a_cloud_of_the_room_and_the_true_trajectory(tmp_path, room):
    scene, route = room
    out = tmp_path / "out"
    run = mustaksheef("scan", "--scene", scene, "--route", route, "--out", out, "--frames")
    assert run.returncode == 0, run.stderr
    assert f"PCD: {out / 'scan.pcd'}" in run.stdout
    assert_replay_hint(run.stdout, out)
    assert run.stderr == ""
    cloud = read_pcd(out / "scan.pcd")
    assert set(cloud.fields) == {"intensity", "robot", "first_seen"}
    p = cloud.points
    assert p[:, 0].min() > -0.2 and p[:, 0].max() < 4.2 and p[:, 2].max() < 1.3
    # Built from true poses, the wall is where it is: no bias, spread of the 1.5 cm range noise.
    east = (p[:, 0] > 3.5) & (np.abs(p[:, 1] - 1.5) < 1.0) & (p[:, 2] > 0.3) & (p[:, 2] < 1.1)
    error = p[east, 0] - 3.95
    assert east.sum() > 100
    assert abs(np.median(error)) < 0.004 and np.abs(error).mean() < 0.025
    gt = read_tum(out / "trajectory_gt.tum")
    assert np.allclose(gt.poses[0, :2, 3], [1.0, 1.5], atol=1e-6)
    assert np.allclose(gt.poses[-1, :2, 3], [3.0, 2.2], atol=0.08)
    assert 2.4 < gt.path_length() < 2.9
    frames = sorted((out / "frames").glob("*.pcd"))
    assert len(frames) == len(gt)
    first = read_pcd(frames[0])
    assert {"intensity", "beam", "t"} <= set(first.fields)
    assert np.all(np.diff(first.fields["t"]) >= 0)
    used = yaml.safe_load((out / "config.yaml").read_text())
    assert used["seed"] == 0 and used["scene"] == str(scene)
    # The recorded config is a valid --config: the run can be repeated exactly.
    again = load_config(write_yaml(tmp_path / "again.yaml", used["sim"]))
    assert again.model_dump(mode="json") == used["sim"]
    assert not list(out.glob(".*"))  # no temporary files left
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("ate_rmse_m", "rpe_percent", "drift_percent", "map_accuracy_m",
                "map_completeness_5cm", "map_completeness_20cm", "odometry_hz"):
        assert np.isfinite(metrics[key]), key
    assert metrics["pose_source"] == "lidar" and metrics["ate_rmse_m"] < 0.05
    est = read_tum(out / "trajectory_est.tum")
    assert np.array_equal(est.stamps, gt.stamps)
    assert (out / "map.pgm").read_bytes().startswith(b"P5")
    assert yaml.safe_load((out / "map.yaml").read_text())["image"] == "map.pgm"


def test_pose_source_is_what_builds_the_map(tmp_path, room):
    scene, route = room
    ate = {}
    for pose in ("truth", "wheel", "lidar"):
        run = mustaksheef("scan", "--scene", scene, "--route", route, "--out", tmp_path / pose,
                          "--pose", pose)
        assert run.returncode == 0, run.stderr
        metrics = json.loads((tmp_path / pose / "metrics.json").read_text())
        assert metrics["pose_source"] == pose
        ate[pose] = metrics["ate_rmse_m"]
    assert ate["truth"] < 1e-9
    est = read_tum(tmp_path / "truth" / "trajectory_est.tum")
    gt = read_tum(tmp_path / "truth" / "trajectory_gt.tum")
    assert np.allclose(est.poses, gt.poses, atol=1e-9)
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", route, "--out",
                               tmp_path / "x", "--pose", "gps"), "--pose")


def test_same_seed_same_cloud(tmp_path, room):
    scene, route = room
    outs = []
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        run = mustaksheef("scan", "--scene", scene, "--route", route, "--out", tmp_path / name,
                          "--seed", seed)
        assert run.returncode == 0, run.stderr
        outs.append((tmp_path / name / "scan.pcd").read_bytes())
    assert outs[0] == outs[1]
    assert outs[0] != outs[2]


def _fails_cleanly(run, *needles):
    assert run.returncode == 2, (run.stdout, run.stderr)
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_bad_input_is_one_line_exit_2_and_no_files(tmp_path, room):
    scene, route = room
    out = tmp_path / "out"
    _fails_cleanly(mustaksheef("scan", "--scene", tmp_path / "none.yaml", "--route", route,
                               "--out", out), "none.yaml", "cannot read")
    bad_scene = write_yaml(tmp_path / "bad.yaml", {"name": "x", "walls": "no"})
    _fails_cleanly(mustaksheef("scan", "--scene", bad_scene, "--route", route, "--out", out),
                   "bad.yaml", "wall_height")
    inside = write_yaml(tmp_path / "inside.yaml", {"waypoints": [[1.0, 1.5], [0.0, 1.5]]})
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", inside, "--out", out),
                   "inside.yaml: waypoints[1]", "inside an obstacle")
    fast = write_yaml(tmp_path / "fast.yaml", {"speed": 2.0, "waypoints": ROUTE["waypoints"]})
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", fast, "--out", out),
                   "speed")
    endless = write_yaml(tmp_path / "endless.yaml", {"waypoints": [[1.0, 1.5], [math.inf, 1.5]]})
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", endless, "--out", out),
                   "endless.yaml", "waypoints[1][0]", "finite number")
    blind = write_yaml(tmp_path / "blind.yaml", {"lidar_2d": {"mount": [0, 0, math.nan]}})
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", route, "--out", out,
                               "--config", blind), "blind.yaml", "lidar_2d.mount[2]", "finite")
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", route, "--out", out,
                               "--raycast", "magic"), "--raycast")
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", route, "--out", out,
                               "--cloud", "all"), "--cloud: 'all' is not one of static, "
                   "every-return")
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", route, "--nope", 1), "--nope")
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", route, "--out", out,
                               "--seed", -1), "--seed")
    assert not out.exists()
    # A route over before one 3D sweep is complete had crashed in the metrics, after
    # writing an empty cloud.
    short = write_yaml(tmp_path / "short.yaml", {"waypoints": [[1.0, 1.5], [1.01, 1.5]]})
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", short, "--out",
                               tmp_path / "short"), "short.yaml", "nothing to map")
    assert not (tmp_path / "short").exists()   # it had been left, empty
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    _fails_cleanly(mustaksheef("scan", "--scene", scene, "--route", route, "--out",
                               blocker / "out"), "cannot create output folder")


def test_a_route_through_furniture_is_refused(tmp_path):
    scene = box_room(6, 3, robots=[(1.0, 1.5, 0.0)],
                     furniture=[{"center": (3.0, 1.5), "size": (0.6, 2.6, 0.8)}])
    path = write_yaml(tmp_path / "s.yaml", scene.model_dump(mode="json"))
    route = write_yaml(tmp_path / "r.yaml", {"waypoints": [[1.0, 1.5], [5.0, 1.5]]})
    _fails_cleanly(mustaksheef("scan", "--scene", path, "--route", route, "--out",
                               tmp_path / "o"), "waypoints[0] -> waypoints[1]", "does not fit")


def test_a_scans_config_yaml_runs_it_again_and_the_options_given_win(tmp_path, room):
    scene, route = room
    first, again, other = tmp_path / "first", tmp_path / "again", tmp_path / "other"
    run = mustaksheef("scan", "--scene", scene, "--route", route, "--out", first,
                      "--seed", 2, "--pose", "wheel")
    assert run.returncode == 0, run.stderr
    used = first / "config.yaml"
    run = mustaksheef("scan", "--config", used, "--out", again)   # scene and route from it
    assert run.returncode == 0, run.stderr
    assert (again / "config.yaml").read_text() == used.read_text()
    for name in ("scan.pcd", "trajectory_est.tum", "map.pgm"):
        assert (again / name).read_bytes() == (first / name).read_bytes(), name
    run = mustaksheef("scan", "--config", used, "--seed", 3, "--cloud", "every-return",
                      "--out", other)
    assert run.returncode == 0, run.stderr
    assert f"PCD (every return): {other / 'scan.pcd'}" in run.stdout
    taken = yaml.safe_load((other / "config.yaml").read_text())
    assert (taken["seed"], taken["cloud"]) == (3, "every-return")
    assert (other / "scan.pcd").read_bytes() != (first / "scan.pcd").read_bytes()
    for change, message in (({"odometry": {"max_range": -1}}, "bad.yaml: odometry.max_range: "),
                            ({"seed": -1}, "bad.yaml: seed: expected a whole number >= 0"),
                            ({"pose": "magic"}, "bad.yaml: pose: 'magic' is not one of"),
                            ({"cloud": "all"}, "bad.yaml: cloud: 'all' is not one of"),
                            ({"sim": 3}, "bad.yaml: sim: Input should be"),
                            # A mission's config.yaml: it had read as simulation fields.
                            ({"mission": {"robots": 2}}, "bad.yaml: mission: not a field of "
                             "this command's config file, which holds seed, pose")):
        bad = write_yaml(tmp_path / "bad.yaml", {**yaml.safe_load(used.read_text()), **change})
        run = mustaksheef("scan", "--config", bad, "--out", tmp_path / "o")
        _fails_cleanly(run, message)
        assert not (tmp_path / "o").exists()


def test_default_house_and_loop_are_consistent():
    from sim.config import RobotConfig
    from sim.route import check_route, load_route
    from sim.scene import load_scene

    route = load_route(HOUSE.parent.parent / "routes" / "house_loop.yaml")
    scene = load_scene(HOUSE)
    check_route(route, scene, RobotConfig())
    assert route.length() >= 40
    assert route.waypoints[0] == tuple(scene.robots[0][:2])


@pytest.mark.parametrize("argv0, command", [
    (".venv/bin/mustaksheef", ".venv/bin/mustaksheef"),        # as `make demo` calls it
    ("/usr/lib/python3/digitize/cli.py", "mustaksheef"),     # python -m digitize.cli
    ("/opt/my tools/mustaksheef", "'/opt/my tools/mustaksheef'")])
def test_the_replay_hint_can_be_pasted(monkeypatch, capsys, tmp_path, argv0, command):
    from digitize.cli import _print_replay

    monkeypatch.setattr(sys, "argv", [argv0, "mission"])
    _print_replay(tmp_path / "out dir")
    assert capsys.readouterr().out == \
        f"replay in the browser: {command} view '{tmp_path / 'out dir'}'\n"
