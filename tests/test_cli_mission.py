"""`mustaksheef mission` end to end (fast fidelity, small room) and its answers to bad input."""

import json

import pytest
import yaml

from sim.config import SimConfig
from sim.scene import Victim
from tests.helpers import HOUSE, box_room, write_yaml
from tests.test_cli_scan import assert_replay_hint, mustaksheef


@pytest.fixture
def room(tmp_path):
    scene = box_room(6, 4, robots=[(1.0, 1.0, 0.0), (1.0, 2.0, 0.0)],
                     victims=[Victim(position=(4.5, 3.0), yaw=0.0)])
    return write_yaml(tmp_path / "room.yaml", scene.model_dump(mode="json"))


def test_mission_reaches_the_victim_and_prints_where_the_outputs_are(tmp_path, room):
    out = tmp_path / "out"
    run = mustaksheef("mission", "--scene", room, "--robots", 3, "--fidelity", "fast",
                      "--out", out, "--seed", 1, "--mcap")
    assert run.returncode == 0, run.stderr
    assert "ended: all_victims_reached" in run.stdout and "looked at by a camera" in run.stdout
    assert f"ROS 2 recording: {out / 'run.mcap'}" in run.stdout and (out / "run.mcap").is_file()
    assert str(out / "merged.pcd") in run.stdout and str(out / "partition.png") in run.stdout
    assert_replay_hint(run.stdout, out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robots"] == 3 and len(summary["starts"]) == 3   # one start made up
    assert summary["victims"][0]["time_s"] is not None
    for k in range(3):
        assert (out / f"robot_{k}.pcd").is_file() and (out / f"trajectory_{k}_gt.tum").is_file()


def test_a_missions_config_yaml_runs_it_again_and_the_options_given_win(tmp_path, room):
    first = tmp_path / "first"
    run = mustaksheef("mission", "--scene", room, "--robots", 2, "--fidelity", "fast",
                      "--max-minutes", 0.3, "--seed", 3, "--out", first)
    assert run.returncode == 0, run.stderr
    used = first / "config.yaml"
    # The simulation config as given: the fast fidelity's changes are the mission's fast_*.
    assert yaml.safe_load(used.read_text())["sim"]["camera"]["width"] == \
        SimConfig().camera.width
    again = tmp_path / "again"
    run = mustaksheef("mission", "--config", used, "--out", again)   # the scene from the file
    assert run.returncode == 0, run.stderr
    a, b = (json.loads((d / "summary.json").read_text()) for d in (first, again))
    timing = {"wall_time_s", "real_time_factor", "wall_time_by_phase_s"}
    assert {k: v for k, v in a.items() if k not in timing} == \
        {k: v for k, v in b.items() if k not in timing}
    assert (again / "config.yaml").read_text() == used.read_text()
    other = tmp_path / "other"
    run = mustaksheef("mission", "--config", used, "--seed", 4, "--cloud", "every-return",
                      "--out", other)
    assert run.returncode == 0, run.stderr
    assert f"PCD (every return): {other / 'merged.pcd'}" in run.stdout
    c = json.loads((other / "summary.json").read_text())
    assert (c["seed"], c["robots"], c["fidelity"], c["cloud"]) == (4, 2, "fast", "every-return")
    assert a["cloud"] == "static"
    mission = yaml.safe_load((other / "config.yaml").read_text())["mission"]
    assert (mission["max_minutes"], mission["cloud"]) == (0.3, "every-return")


@pytest.mark.parametrize("text, message", [
    ("mission:\n  nav:\n    inflate: -1\n", "bad.yaml: mission.nav.inflate: Input should be"),
    ("mission:\n  robts: 2\n", "bad.yaml: mission.robts: Extra inputs"),
    ("mission:\n  failures: [{robot: 5, at_s: 1}]\n", "mission.failures: 5@1 names no robot_5"),
    ("mission: 3\n", "bad.yaml: mission: expected a mapping"),
    ("sim:\n  dt: 1\n", "bad.yaml: sim.dt: Input should be"),
    ("mission:\n  cloud: all\n", "bad.yaml: mission.cloud: 'all' is not one of static, every-"),
    # A scan's config.yaml: it had read as simulation fields ("seed: Extra inputs").
    ("seed: 1\npose: lidar\nsim: {}\n", "bad.yaml: seed: not a field of this command's "
     "config file, which holds mission, sim, scene"),
    ("mission: {robots: 1}\n", "--scene is required (or a --config that names the scene"),
])
def test_a_bad_config_file_gets_one_line_naming_it_and_the_field(tmp_path, text, message):
    bad, out = tmp_path / "bad.yaml", tmp_path / "out"
    bad.write_text(text)
    scene = [] if "robots: 1" in text else ["--scene", HOUSE]
    run = mustaksheef("mission", *scene, "--config", bad, "--out", out)
    assert run.returncode == 2, run.stdout + run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], run.stderr
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("args, message", [
    (["--robots", "0"], "--robots"),
    # A word that is not one of a flag's words reads as the sweeps and the scan word it.
    (["--fidelity", "medium"], "--fidelity: 'medium' is not one of full, fast"),
    (["--cloud", "all"], "--cloud: 'all' is not one of static, every-return"),
    (["--strategy", "random"], "--strategy: 'random' is not one of greedy, nearest, utility"),
    (["--fail", "1"], "--fail"),
    (["--fail", "3@10"], "no robot_3"),
    (["--fail", "0@inf"], "finite"),   # was taken: a failure asked for that never came
    (["--max-minutes", "0"], "--max-minutes"),
    (["--bogus"], "No such option"),
    (["--seed", "-1"], "--seed"),
    # A port or host the viewer cannot serve on: viser would wait for its server forever.
    (["--view", "--port", "70000"], "--port"),
    (["--view", "--host", "192.0.2.1"], "host '192.0.2.1': cannot listen there"),
    (["--port", "9000"], "--port goes with --view"),   # was taken and ignored
])
def test_bad_mission_input_gets_one_line_and_exit_code_2(tmp_path, args, message):
    out = tmp_path / "out"
    run = mustaksheef("mission", "--scene", HOUSE, "--out", out, *args)
    assert run.returncode == 2, run.stdout + run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], run.stderr
    assert not out.exists() or not any(out.iterdir())


def test_a_scene_without_victims_is_an_error_with_a_hint(tmp_path):
    scene = write_yaml(tmp_path / "empty.yaml", box_room(robots=[(1.0, 1.0, 0.0)])
                       .model_dump(mode="json"))
    run = mustaksheef("mission", "--scene", scene, "--out", tmp_path / "out")
    assert run.returncode == 2
    assert run.stderr.startswith(f"mustaksheef: {scene}: ")
    assert "no victims" in run.stderr and "--explore-all" in run.stderr


def test_robots_starting_on_top_of_each_other_are_refused_naming_the_file(tmp_path):
    # Each start pose is free on its own; only the world, with both bodies in it, sees them
    # touch. The answer still names the scene file.
    scene = write_yaml(tmp_path / "twins.yaml", box_room(
        robots=[(1.0, 1.0, 0.0), (1.1, 1.0, 0.0)],
        victims=[Victim(position=(2.5, 2.0), yaw=0.0)]).model_dump(mode="json"))
    out = tmp_path / "out"
    run = mustaksheef("mission", "--scene", scene, "--out", out, "--fidelity", "fast")
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"mustaksheef: {scene}: robots[1]"), lines
    assert not out.exists() or not any(out.iterdir())


def test_a_scene_whose_map_is_missing_is_refused_naming_both_files(tmp_path):
    scene = write_yaml(tmp_path / "lab.yaml", {
        "name": "lab", "map": "lab_map.yaml", "wall_height": 1.2,
        "victims": [{"position": [2.0, 2.0]}], "access_point": [1.0, 1.0],
        "robots": [[1.0, 1.0, 0.0]]})
    out = tmp_path / "out"
    run = mustaksheef("mission", "--scene", scene, "--out", out, "--fidelity", "fast")
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert lines == [f"mustaksheef: {scene}: map: {tmp_path / 'lab_map.yaml'}: cannot read: "
                     "No such file or directory"], lines
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("command", [["cases", "--experiments", "1", "--trials", "1"],
                                     ["tune-weights"]])
def test_a_sweep_over_a_scene_that_cannot_be_read_names_the_file_once(tmp_path, command):
    scene = write_yaml(tmp_path / "lab.yaml", {
        "name": "lab", "map": "lab_map.yaml", "wall_height": 1.2,
        "victims": [{"position": [2.0, 2.0]}], "access_point": [1.0, 1.0],
        "robots": [[1.0, 1.0, 0.0]]})
    run = mustaksheef(*command, "--scene", scene, "--out", tmp_path / "out")
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip() == f"mustaksheef: {scene}: map: {tmp_path / 'lab_map.yaml'}: " \
        "cannot read: No such file or directory"
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", [["cases", "--experiments", "1", "--trials", "1"],
                                     ["tune-weights"]])
def test_a_sweep_over_a_scene_without_victims_says_it_needs_one(tmp_path, command):
    # Each trial places as many victims as the scene has: none would be no search at all
    # (each mission refused, "map it with --explore-all", an option sweeps do not have).
    scene = box_room(6, 4, robots=[(1.0, 1.0, 0.0)], victims=[])
    path = write_yaml(tmp_path / "room.yaml", scene.model_dump(mode="json"))
    run = mustaksheef(*command, "--scene", path, "--out", tmp_path / "out")
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip().splitlines() == [
        f"mustaksheef: {path}: victims: none; each trial places as many as the scene has, at "
        "random, so give it at least one"]
    assert not (tmp_path / "out").exists()
