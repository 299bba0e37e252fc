"""Missions end to end, at the fast fidelity on the default house (a few seconds each), and one
short full-fidelity run."""

import json
import math

import cv2
import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from digitize.grid import OccupancyGrid
from digitize.pcd import read_pcd
from digitize.trajectory import read_tum
from sim.config import BatteryConfig, RadioConfig, SimConfig
from sim.errors import ConfigError, SceneError
from sim.evaluation import in_body
from sim.mission import (
    PHASES,
    Failure,
    MissionConfig,
    MissionResult,
    run_mission,
    start_poses,
)
from sim.picture import COLOURS
from sim.scene import Furniture, Scene, Victim, generate_house, load_scene, truth_grid
from tests.helpers import HOUSE, box_room

OUTPUTS = ["summary.json", "robot_0.pcd", "robot_1.pcd", "merged.pcd", "map.pgm", "map.yaml",
           "partition.png", "trajectory_0_est.tum", "trajectory_0_gt.tum", "trajectory_1_est.tum",
           "trajectory_1_gt.tum", "config.yaml", "replay.jsonl"]


@pytest.fixture(scope="module")
def house():
    return load_scene(HOUSE)


@pytest.fixture(scope="module")
def team_run(house, tmp_path_factory):
    out = tmp_path_factory.mktemp("team")
    # sim left out: run_mission's default, SimConfig(), as the README's example relies on.
    return run_mission(scene=house, mission=MissionConfig(robots=2, fidelity="fast", seed=3),
                       out=out, mcap=True)


def _in_teammates_body(run: MissionResult, k: int, mate: int, cloud=None) -> int:
    """How many points of robot k's cloud (its file's, or `cloud`: points and fields) lie
    within robot `mate`'s body as it truly was when they were first seen."""
    if cloud is None:
        written = read_pcd(run.out / f"robot_{k}.pcd")
        cloud = (written.points, written.fields)
    points, fields = cloud
    truth = read_tum(run.out / f"trajectory_{mate}_gt.tum")
    return int(in_body(points, fields["first_seen"], truth, SimConfig().robot).sum())


def test_a_robots_cloud_holds_no_return_from_its_teammates_body(team_run):
    # A teammate's word of where it is is up to half a second old: cut round it alone, each
    # body that drove past a LiDAR left a trail of points in the other's cloud (on this
    # mission, 45 points of robot 0's cloud lay within robot 1's body as it truly was).
    assert _in_teammates_body(team_run, 0, 1) == _in_teammates_body(team_run, 1, 0) == 0


def test_a_bag_scan_of_a_robots_recording_leaves_out_the_teammate_that_drove_past(team_run,
                                                                                  tmp_path):
    # The recording holds what robot 0's LiDAR saw, its teammate too, and nothing in a bag
    # says where that teammate was: scan.pcd leaves it out as robots alone do
    # (`RobotMapper.static_cloud`), and --cloud every-return keeps it. On this mission, 1070
    # points of every return lay within robot 1's body, 50 of the static cloud's.
    from digitize.bag_scan import scan_bag

    found = {}
    for kind in ("static", "every-return"):
        out = tmp_path / kind
        result = scan_bag(bag=team_run.out / "run.mcap", points_topic=None,
                          scan_topic="/robot_0/scan", odom_topic="/robot_0/wheel_odom",
                          out=out, cloud=kind)
        written = read_pcd(out / "scan.pcd")
        since = read_tum(out / "trajectory_est.tum").stamps[0]   # first_seen counts from it
        cloud = (written.points, {"first_seen": written.fields["first_seen"] + since})
        found[kind] = (len(written), result.left_out, _in_teammates_body(team_run, 0, 1, cloud))
        assert yaml.safe_load((out / "config.yaml").read_text())["cloud"] == kind
    (static, left_out, kept), (every, none, all_of_it) = found["static"], found["every-return"]
    assert all_of_it > 300 and kept < all_of_it / 4
    assert static + left_out == every and none == 0


def test_a_robot_alone_leaves_out_of_its_cloud_the_teammates_it_saw_drive_away(alone_run):
    # Not told where its teammate is, a robot maps its body; its 2D LiDAR later sees through
    # where it stood, and the cloud leaves it out (`RobotMapper.static_cloud`). On this
    # mission, 1783 of the points every return held lay within the other's body, 140 of the
    # file's; what is left lies by a wall, or where a body stood long enough to stay an
    # obstacle. The live viewer's snapshot gives the clouds as the files have them, or every
    # return.
    every = sum(_in_teammates_body(alone_run, k, 1 - k, alone_run.clouds["every"][k])
                for k in (0, 1))
    kept = sum(_in_teammates_body(alone_run, k, 1 - k) for k in (0, 1))
    assert every > 500 and kept < every / 4
    for k in (0, 1):
        written = read_pcd(alone_run.out / f"robot_{k}.pcd")
        assert np.array_equal(alone_run.clouds["static"][k][0], written.points)


def test_a_mission_asked_for_every_return_writes_it(alone_run, house, tmp_path):
    # The same mission as alone_run (the cloud a file holds changes nothing the robots do),
    # asked for every return: its files hold what alone_run's snapshot gave as every return,
    # which held hundreds of teammate points the static files left out (the test above), and
    # so does its live snapshot.
    seen = {}

    def watch(t, snapshot):
        if snapshot.done:
            seen.update(snapshot.clouds())

    run = run_mission(scene=house, mission=MissionConfig(robots=2, collab=False, fidelity="fast",
                                                         seed=3, cloud="every-return"),
                      sim=SimConfig(), out=tmp_path, watch=watch)
    assert run.summary["cloud"] == "every-return" and alone_run.summary["cloud"] == "static"
    assert run.summary["max_duration_s"] == alone_run.summary["max_duration_s"]
    for k in (0, 1):
        every = alone_run.clouds["every"][k][0]
        assert np.array_equal(read_pcd(tmp_path / f"robot_{k}.pcd").points, every)
        assert np.array_equal(seen[k][0], every)
    assert len(read_pcd(tmp_path / "merged.pcd")) == sum(len(c[0]) for c in seen.values())
    assert yaml.safe_load((tmp_path / "config.yaml").read_text())["mission"]["cloud"] == \
        "every-return"


def test_two_collaborating_robots_reach_every_victim(team_run, house):
    s = team_run.summary
    assert s["ended_because"] == "all_victims_reached"
    assert len(s["victims"]) == len(house.victims)
    for v, truth in zip(s["victims"], house.victims, strict=True):
        assert v["found"] and v["time_s"] is not None and v["robot"] in (0, 1)
        assert v["found_time_s"] <= v["time_s"]
        # Detected on the body: within half a body length of the victim's centre.
        assert math.dist(v["position"], truth.position) == pytest.approx(v["error_m"], abs=1e-3)
        assert v["error_m"] < 0.9
    assert s["max_duration_s"] == max(v["time_s"] for v in s["victims"])
    assert s["robot_contacts"] == 0
    m = s["messages"]
    assert m["delivered"] > 0 and m["sent"] == m["delivered"] + m["lost"] + m["in_flight"]
    assert 0 < s["coverage"] <= 1 and len(s["path_length_m"]) == 2
    assert s["fidelity"] == "fast" and "truth" in s["pose_source"]


def test_a_mission_writes_every_output(team_run):
    for name in OUTPUTS:
        assert (team_run.out / name).is_file(), name
    merged = read_pcd(team_run.out / "merged.pcd")
    parts = [read_pcd(team_run.out / f"robot_{k}.pcd") for k in (0, 1)]
    assert len(merged) == sum(len(p) for p in parts)
    assert set(np.unique(merged.fields["robot"]).tolist()) == {0, 1}
    lines = (team_run.out / "replay.jsonl").read_text().splitlines()
    header, first = json.loads(lines[0]), json.loads(lines[1])
    assert header["robots"] == 2 and [r["id"] for r in first["robots"]] == [0, 1]
    assert not list(team_run.out.glob("*.tmp*")) and not list(team_run.out.glob(".*"))


def test_the_replay_ends_on_the_summary_s_figures(team_run):
    # Coverage is measured each simulated second; the end is measured too, so the replay's
    # last frame (the viewer's at the slider's end) and the summary say the same.
    lines = (team_run.out / "replay.jsonl").read_text().splitlines()
    last = [frame for frame in map(json.loads, lines[1:]) if "t" in frame][-1]
    s = team_run.summary
    assert last["t"] == s["sim_time_s"]
    assert (last["coverage"], last["victims_reached"]) == \
        (s["coverage"], sum(v["time_s"] is not None for v in s["victims"]))


def test_the_partition_picture_shows_the_known_map_under_a_key(team_run):
    image = cv2.imread(str(team_run.out / "partition.png"))
    grid = OccupancyGrid.load(team_run.out / "map.yaml")
    shown = grid.cropped(margin=20)                    # 1 m of unknown round the known part
    assert shown.shape[0] < grid.shape[0] or shown.shape[1] < grid.shape[1]
    assert image.shape[1] == 4 * shown.shape[1]       # 4 pixels a cell, wider than the key
    key = image.shape[0] - 4 * shown.shape[0]
    assert 24 * 4 <= key <= 24 * 6                    # a line for each robot and two marks
    assert (image[:key, -1] == 255).all() and (image[key:key + 4, -1] == 160).all()
    # Each robot's colour (its area, tinted; its path and position) is in the map part.
    colours = {tuple(c) for c in np.unique(image[key:].reshape(-1, 3), axis=0)}
    assert {COLOURS[0], COLOURS[1]} <= colours


def test_the_recording_holds_every_robot_the_team_map_and_the_victims(team_run, house):
    from rosbags.highlevel import AnyReader

    with AnyReader([team_run.out / "run.mcap"]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        last = {}
        counts = dict.fromkeys(types, 0)
        for c, _, raw in reader.messages():
            counts[c.topic] += 1
            last[c.topic] = reader.deserialize(raw, c.msgtype)
    for k in (0, 1):
        assert types[f"/robot_{k}/scan"] == "sensor_msgs/msg/LaserScan"
        assert types[f"/robot_{k}/odom"] == types[f"/robot_{k}/wheel_odom"] == \
            "nav_msgs/msg/Odometry"
        assert last[f"/robot_{k}/scan"].header.frame_id == f"robot_{k}/lidar_2d"
    assert "/robot_0/points" not in types   # the fast fidelity has no 3D LiDAR
    s = team_run.summary
    # One scan per turn of the 2D LiDAR over the mission, per robot.
    turns = s["sim_time_s"] * MissionConfig().fast_lidar_hz
    assert counts["/robot_0/scan"] == pytest.approx(turns, abs=2)
    # The map ends as the team's map (map.pgm), the victims where the summary says they were
    # detected (the recording has the robots' reports, not the truth).
    final = last["/map"]
    assert final.header.frame_id == "map" and final.info.resolution == pytest.approx(0.05)
    assert len(final.data) == final.info.width * final.info.height
    detected = np.array([[p.position.x, p.position.y] for p in last["/victims"].poses])
    assert len(detected) == len(house.victims)
    for v in s["victims"]:   # one report per victim (teammates' within victim_merge are one)
        assert np.min(np.linalg.norm(detected - v["position"], axis=1)) < \
            MissionConfig().nav.victim_merge
    # /tf places each robot's odometry frame at its start pose.
    edges = {(t.header.frame_id, t.child_frame_id): t.transform.translation
             for t in last["/tf"].transforms}
    assert set(edges) >= {("map", "robot_1/odom"), ("robot_1/odom", "robot_1/base_link")}


def test_the_same_seed_gives_the_same_mission(team_run, tmp_path):
    # This time the scene is given by its path, and recorded as the mission's source.
    again = run_mission(scene=HOUSE, mission=MissionConfig(robots=2, fidelity="fast", seed=3),
                        sim=SimConfig(), out=tmp_path)
    assert again.summary["sources"] == {"scene": str(HOUSE)}
    def keep(s):
        return {k: v for k, v in s.items() if k not in
                ("wall_time_s", "real_time_factor", "wall_time_by_phase_s", "sources")}
    assert keep(again.summary) == keep(team_run.summary)


def test_the_wall_time_is_told_by_phase(team_run):
    s = team_run.summary
    phases = s["wall_time_by_phase_s"]
    assert list(phases) == list(PHASES)
    # Every phase of a mission with sensors, maps, radio and outputs took some time, and the
    # phases account for the whole run (less the summary's own writing, and rounding).
    assert all(v > 0 for v in phases.values()), phases
    assert sum(phases.values()) == pytest.approx(s["wall_time_s"], abs=0.05)


@pytest.mark.parametrize("seed, collab", [(59, True), (78, True), (17, False)])
def test_robots_setting_off_side_by_side_do_not_touch(seed, collab, tmp_path):
    # Generated houses where, in their first seconds, one robot drove into a teammate that had
    # moved on since its last scan (1, 5 and 2 contact steps), before the guard kept farther
    # from what moved between scans: near where teammates said they were, and, for robots
    # alone (17: two swapping places at 3.8 s), anywhere.
    s = run_mission(scene=generate_house(seed), sim=SimConfig(), out=tmp_path,
                    mission=MissionConfig(robots=3, collab=collab, fidelity="fast", seed=seed,
                                          max_minutes=10 / 60)).summary
    assert s["robot_contacts"] == 0


@pytest.fixture(scope="module")
def alone_run(house, tmp_path_factory):
    """Two robots alone; `.clouds` the last snapshot's clouds, static and every return."""
    clouds = {}

    def watch(t, snapshot):
        if snapshot.done:
            clouds.update(static=snapshot.clouds(), every=snapshot.clouds("every-return"))

    run = run_mission(scene=house, mission=MissionConfig(robots=2, collab=False,
                                                         fidelity="fast", seed=3),
                      sim=SimConfig(), out=tmp_path_factory.mktemp("alone"), watch=watch)
    run.clouds = clouds
    return run


def test_robots_alone_share_nothing(alone_run):
    s = alone_run.summary
    assert s["messages"]["sent"] == 0
    assert s["collab"] is False and s["ended_because"] == "all_victims_reached"
    assert s["robot_contacts"] == 0


def test_a_collaborating_team_that_hears_nothing_drives_as_robots_alone(house, tmp_path):
    """Out of radio range, collaboration falls back to what each robot knows: with a radio
    too weak for any message, the team drives step for step as three robots alone. (Their
    driving guard, hearing of no teammate, took no point for one that might come on: on the
    benchmark's 40 such a team took 67.5 s at the median against three alone's 57.8 s, and
    touched a teammate twice.)"""
    deaf = SimConfig(radio=RadioConfig(tx_power_dbm=-60.0))
    runs = []
    for collab, sim in ((True, deaf), (False, SimConfig())):
        out = tmp_path / str(collab)
        s = run_mission(scene=house, sim=sim, out=out,
                        mission=MissionConfig(robots=3, collab=collab, fidelity="fast", seed=0,
                                              max_minutes=15 / 60)).summary
        runs.append((s, [(out / f"trajectory_{k}_gt.tum").read_text() for k in range(3)]))
    (team, team_paths), (alone, alone_paths) = runs
    assert team["messages"]["sent"] > 0 and team["messages"]["delivered"] == 0
    assert team_paths == alone_paths
    assert [v["time_s"] for v in team["victims"]] == [v["time_s"] for v in alone["victims"]]


def test_robots_set_off_as_soon_as_they_have_sensed_something(house, tmp_path):
    # They stood still for the first replanning period (2 s) before: the first decision, made
    # before any scan, set the clock for the next one.
    s = run_mission(scene=house, mission=MissionConfig(robots=2, fidelity="fast", seed=3,
                                                       max_minutes=1.5 / 60),
                    sim=SimConfig(), out=tmp_path).summary
    assert s["ended_because"] == "time_limit"
    assert min(s["path_length_m"]) > 0.1


def test_robots_are_on_the_network_from_the_first_step(house, tmp_path):
    # Before, the radio learnt where the robots were at 0.25 s: what they sent until then
    # (their first state and their first maps) went to no one.
    s = run_mission(scene=house, mission=MissionConfig(robots=2, fidelity="fast", seed=3,
                                                       max_minutes=0.3 / 60),
                    sim=SimConfig(), out=tmp_path).summary
    assert s["messages"]["sent"] >= 4 and s["messages"]["delivered"] >= 4


def test_a_mission_ended_before_the_first_sweep_still_writes_every_output(house, tmp_path):
    # It had no map to write, and failed.
    s = run_mission(scene=house, mission=MissionConfig(robots=2, fidelity="fast", seed=3,
                                                       max_minutes=0.1 / 60),
                    sim=SimConfig(), out=tmp_path).summary
    assert s["ended_because"] == "time_limit"
    assert all((tmp_path / name).exists() for name in OUTPUTS)


def test_a_robot_that_dies_has_its_work_taken_over(house, tmp_path):
    mission = MissionConfig(robots=2, fidelity="fast", seed=3,
                            failures=[Failure(robot=1, at_s=5.0)])
    s = run_mission(scene=house, mission=mission, sim=SimConfig(), out=tmp_path).summary
    assert s["failed"] == [1]
    assert s["ended_because"] == "all_victims_reached"
    assert all(v["robot"] == 0 for v in s["victims"])
    assert s["path_length_m"][1] < 1.6      # at 0.3 m/s it stopped within 5 s


@pytest.mark.slow
def test_with_two_cameras_failed_the_third_searches_until_it_has_seen_every_victim(house,
                                                                                   tmp_path):
    # On seed 6 the one camera left sees the first victim at 3.2 s, starts looking where the
    # frontiers did not take it at 25.0 s and sees the second at 73.2 s. (Robots stopping with
    # the frontiers left a victim never seen in 7 of the benchmark's 40 such missions, before
    # the cameras searched. Which seeds need the search changes with how robots drive and
    # choose: seed 5 did until the guard's moving test asked whether the scan before saw free
    # space; now on seed 5 the frontiers take robot 2 in sight of both victims.)
    blind = [Failure(robot=k, at_s=3.0, what="camera") for k in (0, 1)]
    mission = MissionConfig(robots=3, fidelity="fast", seed=6, failures=blind)
    s = run_mission(scene=house, mission=mission, sim=SimConfig(), out=tmp_path).summary
    assert s["ended_because"] == "all_victims_reached"
    assert all(v["found_time_s"] > 3.0 for v in s["victims"])   # seen by robot 2's camera
    tasks = set()
    for line in (tmp_path / "replay.jsonl").read_text().splitlines()[1:]:
        tasks.update((r["id"], r["task"]) for r in json.loads(line).get("robots", []))
    assert (2, "look") in tasks
    assert not {(0, "look"), (1, "look")} & tasks   # a robot without a camera cannot look


def test_a_team_that_fails_at_the_start_ends_the_mission_and_covered_nothing_twice(tmp_path):
    scene = box_room(robots=[(1.0, 1.0, 0.0), (1.0, 2.0, 0.0)],
                     victims=[Victim(position=(4.0, 2.0), yaw=0.0)])
    dead = [Failure(robot=k, at_s=0.0) for k in (0, 1)]
    mission = MissionConfig(robots=2, fidelity="fast", seed=0, failures=dead)
    s = run_mission(scene=scene, mission=mission, sim=SimConfig(), out=tmp_path).summary
    assert s["ended_because"] == "no_robots_left" and s["failed"] == [0, 1]
    assert s["max_duration_s"] is None and s["coverage"] == 0.0
    assert s["overlap_rate"] == 0.0            # was -1: nothing covered read as less than none


def test_a_low_battery_sends_the_robot_home(house, tmp_path):
    # 300 J: about 25 s of the 11 W a robot draws while driving.
    sim = SimConfig(battery=BatteryConfig(capacity_wh=300 / 3600))
    mission = MissionConfig(robots=1, fidelity="fast", seed=3, max_minutes=2)
    s = run_mission(scene=house, mission=mission, sim=sim, out=tmp_path).summary
    assert s["retired"] == [0]
    assert s["ended_because"] == "no_robots_left"
    replay = (tmp_path / "replay.jsonl").read_text()
    assert "going home" in replay and "home, retired" in replay
    start = np.array(house.robots[0][:2])
    # It ends near where it started, with energy left over.
    trajectory = np.loadtxt(tmp_path / "trajectory_0_gt.tum")
    assert np.linalg.norm(trajectory[-1, 1:3] - start) < 0.6
    assert s["battery_left"][0] > 0


def test_an_unreachable_victim_ends_the_mission_and_says_why(tmp_path):
    # A closed room in the corner: the victim inside is over 1 m from anywhere outside it.
    scene = box_room(6, 4, victims=[Victim(position=(4.5, 3.0), yaw=0.0)],
                     robots=[(1.0, 1.0, 0.0)])
    scene = scene.model_copy(update={"walls": [*scene.walls, (2.5, 4, 2.5, 1.6),
                                               (2.5, 1.6, 6, 1.6)]})
    mission = MissionConfig(robots=1, fidelity="fast", max_minutes=3)
    s = run_mission(scene=scene, mission=mission, sim=SimConfig(), out=tmp_path).summary
    assert s["unreachable_victims"] == [0]
    assert s["ended_because"] == "nothing_left_to_search"
    assert s["victims"][0]["time_s"] is None and s["max_duration_s"] is None
    assert s["sim_time_s"] < 170
    # The closed room is not floor the robot could have covered (it had counted: 0.67).
    assert s["coverage"] >= 0.99


def test_a_scene_without_victims_is_refused_unless_asked_to_map_it(tmp_path):
    scene = box_room(4, 3, robots=[(1.0, 1.0, 0.0)])
    with pytest.raises(SceneError, match="no victims"):
        run_mission(scene=scene, mission=MissionConfig(robots=1, fidelity="fast"),
                    sim=SimConfig(), out=tmp_path)
    s = run_mission(scene=scene, mission=MissionConfig(robots=1, fidelity="fast",
                                                       explore_all=True, max_minutes=3),
                    sim=SimConfig(), out=tmp_path).summary
    assert s["ended_because"] == "nothing_left_to_search"
    assert s["coverage"] > 0.97
    assert s["camera_coverage"] > 0.95    # it stopped once its camera had looked everywhere


def test_a_negative_seed_is_refused_before_anything_runs(tmp_path):
    with pytest.raises(ValidationError, match="seed"):   # numpy's ValueError mid-run before
        MissionConfig(seed=-1)


def test_the_lower_level_calls_refuse_a_negative_seed_with_a_typed_error():
    from sim.cases import uneven_team
    from sim.run import simulate

    scene = box_room()
    with pytest.raises(ConfigError, match="seed"):   # numpy's ValueError before
        start_poses(scene, 3, radius=0.2, seed=-1)
    with pytest.raises(ConfigError, match="seed"):
        uneven_team(3, -1)
    with pytest.raises(ConfigError, match="seed"):
        simulate(scene=scene, config=SimConfig(), seed=-1, start=(1.0, 1.0, 0.0), driver=None,
                 on_frame=lambda *a: None, max_time=1.0)


def test_the_run_calls_refuse_arguments_of_the_wrong_kind_with_a_typed_error(tmp_path):
    from sim.errors import RouteError
    from sim.route import Route
    from sim.scan import run_scan

    route = Route(speed=0.2, waypoints=[(1.0, 1.5), (3.0, 1.5)])
    # Each used to end in an AttributeError ('int' object has no attribute 'victims', ...).
    with pytest.raises(SceneError, match="scene must be a Scene or the path of its YAML"):
        run_mission(scene=5, out=tmp_path / "m")
    with pytest.raises(SceneError, match="run_scan: scene must be a Scene, got dict"):
        run_scan(scene={"name": "box"}, route=route, config=SimConfig(), out=tmp_path / "s")
    with pytest.raises(RouteError, match="run_scan: route must be a Route, got list"):
        run_scan(scene=box_room(), route=[(1.0, 1.5)], config=SimConfig(), out=tmp_path / "s")
    with pytest.raises(ConfigError, match="run_scan: config must be a SimConfig, got NoneType"):
        run_scan(scene=box_room(), route=route, config=None, out=tmp_path / "s")
    assert not any(tmp_path.iterdir())   # nothing written


@pytest.mark.slow
def test_a_lone_robot_maps_a_generated_house_to_the_end_without_chasing_flickering_frontiers(
        tmp_path):
    # Faces of furniture and walls whose grid cells flickered between occupied and unknown
    # made frontiers that came and went: on house 13 the robot drove after them for 8 minutes
    # at 99.5 % coverage and was still at it after 10 (it ended at 955 s).
    mission = MissionConfig(robots=1, fidelity="fast", seed=13, explore_all=True,
                            max_minutes=10)
    s = run_mission(scene=generate_house(13), mission=mission, sim=SimConfig(),
                    out=tmp_path).summary
    assert s["ended_because"] == "nothing_left_to_search"
    assert s["coverage"] > 0.99


def test_the_configs_may_be_mappings_and_their_errors_name_the_field(tmp_path):
    # A dict had gone in as far as `mission.start_battery`: an AttributeError.
    s = run_mission(scene=box_room(6, 3, victims=[Victim(position=(4.8, 1.5), yaw=1.57)]),
                    mission={"robots": 1, "fidelity": "fast", "max_minutes": 0.05},
                    sim={"robot": {"max_speed": 0.2}}, out=tmp_path / "ok").summary
    assert s["robots"] == 1 and s["fidelity"] == "fast" and s["sim_time_s"] == 3.0
    for kw, needle in (({"mission": {"nav": {"inflate": -1}}}, "mission.nav.inflate: "),
                       ({"mission": {"robts": 1}}, "mission.robts: Extra"),
                       ({"sim": {"robot": {"max_speed": 0}}}, "sim.robot.max_speed: "),
                       ({"mission": [1]}, "mission must be a MissionConfig or a mapping")):
        with pytest.raises(ConfigError, match=needle):
            run_mission(scene=box_room(), out=tmp_path / "bad", **kw)
    assert not (tmp_path / "bad").exists()


def test_failures_name_robots_that_exist(house, tmp_path):
    with pytest.raises(ValidationError, match="no robot_4"):
        MissionConfig(robots=2, failures=[Failure(robot=4, at_s=1)])
    with pytest.raises(ConfigError, match=r"mission\.failures: 4@1 names no robot_4"):
        run_mission(scene=house, mission={"robots": 2, "failures": [{"robot": 4, "at_s": 1}]},
                    sim=SimConfig(), out=tmp_path)
    with pytest.raises(ConfigError, match=r"mission\.start_battery: 1 values for 2 robots"):
        run_mission(scene=house, mission={"robots": 2, "start_battery": [0.5]}, out=tmp_path)
    assert not any(tmp_path.iterdir())
    assert Failure.parse("1@60") == Failure(robot=1, at_s=60)
    assert Failure.parse("0@2.5:camera").what == "camera"
    for bad in ("1", "x@3", "1@-2", "1@3:wheels"):
        with pytest.raises(ConfigError):
            Failure.parse(bad)


def test_extra_robots_start_in_free_space_near_the_given_starts(house):
    radius = SimConfig().robot.radius
    starts = start_poses(house, 6, radius=radius, seed=0)
    assert starts[:3] == [tuple(p) for p in house.robots]
    grid = truth_grid(house)
    for k, (x, y, _) in enumerate(starts):
        (r, c), = grid.cell_of(np.array([[x, y]]))
        assert grid.data[r, c] == 0
        for other in starts[k + 1:]:
            assert math.dist((x, y), other[:2]) >= 0.5
        assert min(math.dist((x, y), p[:2]) for p in house.robots) < 2.0
    assert start_poses(house, 6, radius=radius, seed=0) == starts


def test_extra_robots_start_where_they_shut_no_robot_in(tmp_path):
    # Placed nearest robot 0, in the corner of the house's map it starts in, robots 1 and 2
    # shut it in: no way out past their bodies, no goal, for 7 s (the last of the three off
    # its start at 9.5 s at the median of 20 such scenes, at 4.0 s since).
    from sim.authoring import map_scene, write_scene

    path = tmp_path / "corner.yaml"
    write_scene(path, map_scene(HOUSE.parents[1] / "maps" / "house.yaml", path, seed=11,
                                apart=5.0))
    out = tmp_path / "out"
    run_mission(scene=path, mission=MissionConfig(robots=3, fidelity="fast", seed=11,
                                                  max_minutes=5 / 60), out=out)
    for k in range(3):
        poses = read_tum(out / f"trajectory_{k}_gt.tum").poses[:, :2, 3]
        assert np.hypot(*(poses - poses[0]).T).max() >= 0.3, k   # off its start within 5 s


def test_extra_robots_start_where_the_given_start_can_drive():
    # Two rooms, the right one sealed off by a wall 0.4 m from the given start: the nearest
    # free places lie behind that wall, where the robots could never leave.
    scene = Scene(name="sealed", wall_height=1.0,
                  walls=[(0, 0, 6, 0), (6, 0, 6, 3), (6, 3, 0, 3), (0, 3, 0, 0), (3, 0, 3, 3)],
                  access_point=(1.0, 1.5), robots=[(2.6, 1.5, 0.0)])
    starts = start_poses(scene, 8, radius=SimConfig().robot.radius, seed=0)
    assert len(starts) == 8
    assert all(x < 3.0 for x, _, _ in starts)


@pytest.mark.slow
def test_a_full_fidelity_mission_maps_with_its_own_odometry(house, tmp_path):
    mission = MissionConfig(robots=1, fidelity="full", max_minutes=0.5, explore_all=True)
    s = run_mission(scene=house, mission=mission, sim=SimConfig(), out=tmp_path,
                    mcap=True).summary
    assert s["fidelity"] == "full" and "KISS-ICP" in s["pose_source"]
    assert s["ended_because"] == "time_limit"
    assert s["path_length_m"][0] > 3.0
    assert s["ate_rmse_m"][0] < 0.05
    cloud = read_pcd(tmp_path / "robot_0.pcd")
    assert len(cloud) > 20_000 and cloud.points[:, 2].max() > 0.8   # 3D: walls up high
    from digitize.ros import BagReader

    with BagReader(tmp_path / "run.mcap", points_topic="/robot_0/points") as bag:
        clouds = [sw for sw in bag.sweeps() if sw.sensor == "lidar_3d"]
    assert len(clouds) == pytest.approx(s["sim_time_s"] * SimConfig().lidar_3d.rate_hz, abs=2)


def test_the_summary_says_which_clouds_merge_maps_refined():
    import trimesh

    from sim.outputs import merged_cloud
    from sim.scene import scene_mesh

    def cloud(scene, seed):
        points, _ = trimesh.sample.sample_surface(scene_mesh(scene), 60_000, seed=seed)
        points = points[points[:, 2] > -0.01].astype(np.float32)   # no ground slab below
        return points, {"intensity": np.ones(len(points), np.float32),
                        "first_seen": np.zeros(len(points), np.float32)}

    room = box_room(6, 4, furniture=[Furniture(center=(2.0, 1.0), size=(0.8, 0.5, 0.7))])
    # Two maps of the room in the shared world frame, and one of another room laid over it.
    other = box_room(3, 8, furniture=[Furniture(center=(1.5, 6.0), size=(0.4, 1.5, 0.7),
                                                yaw=0.3)])
    clouds = [cloud(room, 1), cloud(room, 2), cloud(other, 3)]
    full = MissionConfig(robots=3, fidelity="full")
    points, fields, note = merged_cloud(clouds, full)
    assert len(points) == sum(len(p) for p, _ in clouds)
    assert [m["status"] for m in note["inputs"]] == ["merged", "merged", "unmerged"]
    # The first two agree at their known poses, which merge_maps keeps.
    assert note["method"] == "known start poses, confirmed by merge_maps for robot_1"
    assert np.array_equal(points[:len(clouds[0][0]) + len(clouds[1][0])],
                          np.concatenate([clouds[0][0], clouds[1][0]]))
    # One whose known pose is 30 cm off fails the checks there, and is refined (at 12 cm it
    # passes them: `keep_initial` is for poses known exactly).
    off = (clouds[1][0] + np.float32([0.3, 0.0, 0.0]), clouds[1][1])
    _, _, note = merged_cloud([clouds[0], off], full)
    assert note["method"] == "known start poses; robot_1 refined by merge_maps"
    assert note["inputs"][1]["T_ref_input"][0][3] == pytest.approx(-0.3, abs=0.02)
    _, _, note = merged_cloud([clouds[0], clouds[2]], full)
    assert note["method"] == "known start poses; merge_maps placed none (see pairs)"
    _, _, note = merged_cloud(clouds[:2], MissionConfig(robots=2, fidelity="fast"))
    assert note == {"method": "known start poses"}   # fast: no refinement tried


def test_the_merged_cloud_leaves_out_a_trail_by_the_teammate_s_own_track():
    """Robot 0's cloud holds robot 1's body, seen at 1 s where robot 1's own track had it: the
    merged cloud leaves that out, and keeps the same place seen once robot 1 had driven on,
    the floor under it, what stands higher than a body, and robot 1's own points."""
    from digitize.trajectory import Trajectory, poses_from_planar
    from sim.outputs import without_trails

    robot = SimConfig().robot
    t = np.array([0.0, 1.0, 2.0, 3.0])
    tracks = [Trajectory(t, poses_from_planar(np.zeros(4), np.zeros(4), np.zeros(4))),
              Trajectory(t, poses_from_planar(np.array([0.0, 1.0, 2.0, 3.0]), np.full(4, 1.0),
                                              np.zeros(4)))]
    points = np.array([[1.0, 1.05, 0.1],    # robot 1's body at 1 s
                       [1.0, 1.05, 0.1],    # the same place, seen at 3 s
                       [1.0, 1.0, 0.01],    # the floor under robot 1
                       [1.0, 1.0, 0.6]],    # higher than a body
                      np.float32)
    seen = np.array([1.0, 3.0, 1.0, 1.0], np.float32)
    clouds = [(points, {"first_seen": seen, "intensity": np.arange(4, dtype=np.float32)}),
              (points, {"first_seen": seen, "intensity": np.arange(4, dtype=np.float32)})]
    kept, left_out = without_trails(clouds, tracks, robot)
    assert left_out == 1
    assert kept[0][1]["intensity"].tolist() == [1, 2, 3]
    assert len(kept[0][0]) == 3 and kept[0][1]["first_seen"].tolist() == [3, 1, 1]
    assert len(kept[1][0]) == 4   # robot 0 stood at the origin: nothing of robot 1's is its
