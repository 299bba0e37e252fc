"""`mustaksheef merge` end to end on maps sampled from the default house."""

import json
import math

import numpy as np
import pytest
import trimesh
import yaml

from digitize.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from digitize.merge import merge_grids
from digitize.pcd import read_pcd, write_pcd
from digitize.trajectory import planar_matrix as planar
from sim.scene import load_scene, scene_mesh, truth_grid
from tests.helpers import HOUSE, trail_maps
from tests.test_cli_scan import _fails_cleanly, mustaksheef


@pytest.fixture(scope="module")
def maps(tmp_path_factory):
    folder = tmp_path_factory.mktemp("maps")
    points, _ = trimesh.sample.sample_surface(scene_mesh(load_scene(HOUSE)), 300_000, seed=5)
    points = points[(points[:, 0] > -0.1) & (points[:, 0] < 12.1) & (points[:, 1] > -0.1) &
                    (points[:, 1] < 9.1)]
    T = {"a": planar(0.5, 4.7, 0.0), "b": planar(9.0, 1.0, 2.2), "c": planar(11.0, 8.0, -1.0)}
    ranges = {"a": (-1, 7.5), "b": (4.0, 13), "c": (9.0, 13)}
    ranges_far = {"c": (9.0, 13), "a_west": (-1, 3.5)}
    out = {}
    for name, (lo, hi) in {**ranges, **ranges_far}.items():
        part = points[(points[:, 0] >= lo) & (points[:, 0] < hi)]
        pose = T.get(name, T["a"])
        local = (part - pose[:3, 3]) @ pose[:3, :3]
        write_pcd(folder / f"{name}.pcd", local.astype(np.float32),
                  fields={"intensity": np.full(len(local), 0.5, np.float32)})
        out[name] = folder / f"{name}.pcd"
    return folder, out, T


def test_merge_with_unknown_poses_reports_transforms(maps, tmp_path):
    _, files, T = maps
    run = mustaksheef("merge", files["a"], files["b"], "--out", tmp_path / "m.pcd", "--report",
                      tmp_path / "r.json")
    assert run.returncode == 0, run.stderr
    r = json.loads((tmp_path / "r.json").read_text())
    assert [i["status"] for i in r["inputs"]] == ["merged", "merged"]
    assert [i["refined"] for i in r["inputs"]] == [False, True]
    got = np.array(r["inputs"][1]["T_ref_input"])
    err = np.linalg.inv(np.linalg.inv(T["a"]) @ T["b"]) @ got
    assert math.hypot(err[0, 3], err[1, 3]) < 0.05
    assert abs(math.degrees(math.atan2(err[1, 0], err[0, 0]))) < 1.0
    assert r["pairs"][0]["accepted"] and r["pairs"][0]["conflicts"] < 0.05
    merged = read_pcd(tmp_path / "m.pcd")
    assert set(np.unique(merged.fields["robot"])) == {0, 1}


def test_an_unmergeable_input_exits_3_and_the_cloud_holds_the_rest(maps, tmp_path):
    _, files, _ = maps
    run = mustaksheef("merge", files["a_west"], files["c"], "-o", tmp_path / "m.pcd",
                      "--report", tmp_path / "r.json")
    assert run.returncode == 3, (run.stdout, run.stderr)
    r = json.loads((tmp_path / "r.json").read_text())
    assert [i["status"] for i in r["inputs"]] == ["merged", "unmerged"]
    assert r["inputs"][1]["T_ref_input"] is None and r["inputs"][1]["refined"] is None
    assert r["pairs"][0]["reason"]
    assert len(read_pcd(tmp_path / "m.pcd")) == len(read_pcd(files["a_west"]))


def test_occupancy_grids_merge_into_a_grid(tmp_path):
    # 2D maps as nav2 map.yaml files (what a robot with a 2D LiDAR alone makes), merged into
    # a map.yaml of the same kind.
    grid = truth_grid(load_scene(HOUSE))
    T_a, T_b = planar(0.5, 4.7, 0.0), planar(9.0, 1.0, 2.2)
    xs, _ = grid.centers()
    for name, (lo, hi), T in (("a", (-1, 7.5), T_a), ("b", (4.0, 13), T_b)):
        data = grid.data.copy()
        data[:, (xs < lo) | (xs >= hi)] = UNKNOWN
        part = OccupancyGrid(data, grid.resolution, grid.origin)
        merge_grids([(part, np.linalg.inv(T))]).save(tmp_path, stem=name)
    run = mustaksheef("merge", tmp_path / "a.yaml", tmp_path / "b.yaml", "-o",
                      tmp_path / "merged.yaml")
    assert run.returncode == 0, run.stderr
    merged = OccupancyGrid.load(tmp_path / "merged.yaml")
    # The whole house, in a's frame: its walls where the world's are.
    world = truth_grid(load_scene(HOUSE))
    rows, cols = np.nonzero(world.data == OCCUPIED)
    wx, wy = world.centers()
    walls = np.column_stack([wx[cols], wy[rows]]) - T_a[:2, 3]
    assert np.mean(merged.at(walls) == OCCUPIED) > 0.8
    assert (merged.data == FREE).sum() > 0.8 * (world.data == FREE).sum()


def test_2d_clouds_without_free_space_are_refused_with_the_reason(maps, tmp_path):
    _, files, _ = maps
    for name in ("a", "b"):
        flat = read_pcd(files[name]).points.copy()
        flat[:, 2] = 0.15
        write_pcd(tmp_path / f"flat_{name}.pcd", flat)
    run = mustaksheef("merge", tmp_path / "flat_a.pcd", tmp_path / "flat_b.pcd", "-o",
                      tmp_path / "m.pcd")
    assert run.returncode == 3
    assert "not merged: " + str(tmp_path / "flat_b.pcd") in run.stderr
    assert "knows free space" in run.stderr


def test_known_poses_file(maps, tmp_path):
    _, files, T = maps
    rough = np.linalg.inv(T["a"]) @ T["b"] @ planar(0.05, -0.05, math.radians(1.5))
    poses = tmp_path / "poses.yaml"
    poses.write_text(yaml.safe_dump({"poses": [[0, 0, 0], rough.tolist()]}))
    run = mustaksheef("merge", files["a"], files["b"], "-o", tmp_path / "m.pcd", "--init",
                      poses, "--report", tmp_path / "r.json")
    assert run.returncode == 0, run.stderr
    got = np.array(json.loads((tmp_path / "r.json").read_text())["inputs"][1]["T_ref_input"])
    err = np.linalg.inv(np.linalg.inv(T["a"]) @ T["b"]) @ got
    assert math.hypot(err[0, 3], err[1, 3]) < 0.03


def test_known_poses_that_pass_every_check_are_kept_when_asked(maps, tmp_path):
    _, files, T = maps
    exact = np.linalg.inv(T["a"]) @ T["b"]
    poses = tmp_path / "poses.yaml"
    poses.write_text(yaml.safe_dump({"poses": [[0, 0, 0], exact.tolist()]}))
    got = {}
    for keep in (True, False):
        report = tmp_path / f"r_{keep}.json"
        run = mustaksheef("merge", files["a"], files["b"], "-o", tmp_path / f"m_{keep}.pcd",
                          "--init", poses, "--report", report,
                          *(["--keep-initial"] if keep else []))
        assert run.returncode == 0, run.stderr
        got[keep] = json.loads(report.read_text())["inputs"][1]
    assert got[True]["refined"] is False and got[False]["refined"] is True
    assert np.allclose(got[True]["T_ref_input"], exact, atol=1e-8)   # as the report rounds
    assert not np.allclose(got[False]["T_ref_input"], exact, atol=1e-6)   # ICP moved it


def test_tracks_leave_a_teammate_s_trail_out(tmp_path):
    """Robot 0's cloud holds robot 1's body where it drove; at their known poses the trail's
    conflicts keep the maps apart, and with each robot's track (on a bag's clock, from which
    each cloud's first_seen counts) the trail is left out and they merge."""
    from digitize.trajectory import Trajectory, write_tum

    points, _ = trimesh.sample.sample_surface(scene_mesh(load_scene(HOUSE)), 400_000, seed=3)
    maps, tracks, T_a, T_b, trail = trail_maps(points)
    clock = 1.7e9
    for name, m, track in zip("ab", maps, tracks, strict=True):
        write_pcd(tmp_path / f"{name}.pcd", m.points,
                  fields={"first_seen": (m.first_seen - track.stamps[0]).astype(np.float32)})
        write_tum(tmp_path / f"{name}.tum", Trajectory(track.stamps + clock, track.poses))
    poses = tmp_path / "poses.yaml"
    poses.write_text(yaml.safe_dump({"poses": [T_a.tolist(), T_b.tolist()]}))
    both = (tmp_path / "a.pcd", tmp_path / "b.pcd", "--init", poses, "--keep-initial")
    run = mustaksheef("merge", *both, "-o", tmp_path / "m.pcd")
    assert run.returncode == 3 and "conflicts" in run.stderr, (run.stdout, run.stderr)
    run = mustaksheef("merge", *both, "-o", tmp_path / "m.pcd", "--report", tmp_path / "r.json",
                      "--tracks", tmp_path / "a.tum", "--tracks", tmp_path / "b.tum")
    assert run.returncode == 0 and not run.stderr, run.stderr
    assert f"{trail} points in the teammates' trails left out" in run.stdout
    inputs = json.loads((tmp_path / "r.json").read_text())["inputs"]
    assert [i["teammate_points_left_out"] for i in inputs] == [trail, 0]
    merged = read_pcd(tmp_path / "m.pcd")
    assert len(merged) == len(maps[0].points) + len(maps[1].points) - trail
    assert 0 <= merged.fields["first_seen"].min() and merged.fields["first_seen"].max() <= 10
    # A body smaller than the rings leaves them in.
    run = mustaksheef("merge", *both, "-o", tmp_path / "m2.pcd", "--tracks", tmp_path / "a.tum",
                      "--tracks", tmp_path / "b.tum", "--body-radius", "0.1")
    assert run.returncode == 3 and "; 0 points in the teammates' trails" in run.stdout

    # Tracks on two clocks cut nothing, and say so.
    write_tum(tmp_path / "late.tum", Trajectory(tracks[1].stamps + clock + 1000, tracks[1].poses))
    run = mustaksheef("merge", *both, "-o", tmp_path / "m3.pcd", "--tracks", tmp_path / "a.tum",
                      "--tracks", tmp_path / "late.tum")
    assert run.returncode == 3 and "; 0 points in the teammates' trails" in run.stdout
    assert "b.pcd: no point was first seen while a teammate's track ran (its points " \
        "1000.0-1010.0 s" in run.stderr and "do the tracks share one clock?" in run.stderr

    out = tmp_path / "x.pcd"
    write_pcd(tmp_path / "bare.pcd", maps[1].points)
    (tmp_path / "bad.tum").write_text("0 1 2\n")
    (tmp_path / "empty.tum").write_text("")
    truth_grid(load_scene(HOUSE)).save(tmp_path, stem="grid")
    tum = ("--tracks", tmp_path / "a.tum", "--tracks", tmp_path / "b.tum")
    for args, needle in (
            ((*both, "--tracks", tmp_path / "a.tum"), "--tracks: 1 given for 2 inputs"),
            ((*both, "--body-top", "0.3"), "--body-radius and --body-top go with --tracks"),
            ((tmp_path / "a.pcd", tmp_path / "bare.pcd", *tum), "bare.pcd: no first_seen"),
            ((*both, "--tracks", tmp_path / "a.tum", "--tracks", tmp_path / "bad.tum"),
             "bad.tum: line 1: expected 8 values"),
            ((*both, "--tracks", tmp_path / "a.tum", "--tracks", tmp_path / "empty.tum"),
             "empty.tum: no poses"),
            ((*both, "--tracks", tmp_path / "a.tum", tmp_path / "b.tum"),
             "b.tum: a track is not a map; each track goes after a --tracks of its own"),
            ((tmp_path / "a.pcd", tmp_path / "grid.yaml", *tum),
             "grid.yaml: a 2D grid has no first_seen")):
        _fails_cleanly(mustaksheef("merge", *args, "-o", out), needle)
    assert not out.exists()


def test_bad_input_is_one_line_and_exit_2(maps, tmp_path):
    folder, files, _ = maps
    out = tmp_path / "x.pcd"
    write_pcd(tmp_path / "one.pcd", np.zeros((1, 3), np.float32))
    write_pcd(tmp_path / "empty.pcd", np.zeros((0, 3), np.float32))
    nan = np.zeros((10, 3), np.float32)
    nan[3] = np.nan
    write_pcd(tmp_path / "nan.pcd", nan)
    (tmp_path / "broken.pcd").write_bytes(b"VERSION 0.7\nFIELDS x y\n")
    (tmp_path / "bad.yaml").write_text("poses: [[0, 0, 0], [1, 2]]\n")
    cases = [
        ((files["a"], files["b"], "--keep-initial"), "--keep-initial goes with --init"),
        ((files["a"], tmp_path / "one.pcd"), "a single point"),
        ((files["a"], tmp_path / "empty.pcd"), "an empty cloud"),
        ((files["a"], tmp_path / "nan.pcd"), "NaN"),
        ((files["a"], tmp_path / "broken.pcd"), "broken.pcd"),
        ((files["a"],), "at least two"),
        ((files["a"], tmp_path / "missing.pcd"), "cannot read"),
        ((files["a"], tmp_path / "missing.yaml"), "missing.yaml: cannot read"),
    ]
    for args, needle in cases:
        _fails_cleanly(mustaksheef("merge", *args, "-o", out), needle)
    _fails_cleanly(mustaksheef("merge", files["a"], files["b"], "-o", out, "--init",
                               tmp_path / "bad.yaml"), "poses[1]")
    (tmp_path / "scaled.yaml").write_text(
        "poses: [null, [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]]\n")
    _fails_cleanly(mustaksheef("merge", files["a"], files["b"], "-o", out, "--init",
                               tmp_path / "scaled.yaml"), "poses[1]: not a rigid pose")
    _fails_cleanly(mustaksheef("merge", files["a"], files["b"], "-o", tmp_path / "m.ply"),
                   "a .pcd cloud or a .yaml grid")
    # Checked before the merge: a folder in the output's place had been a traceback after it,
    # and a report it could not write had left the merged map behind.
    (tmp_path / "taken.pcd").mkdir()
    _fails_cleanly(mustaksheef("merge", files["a"], files["b"], "-o", tmp_path / "taken.pcd"),
                   "taken.pcd: is a folder, not a file")
    (tmp_path / "a_file").write_text("")
    _fails_cleanly(mustaksheef("merge", files["a"], files["b"], "-o", out, "--report",
                               tmp_path / "a_file" / "report.json"),
                   "report.json: cannot write:", "a_file is not a folder")
    assert not out.exists()
    # Into folders not there yet, the merge makes them, as `mission --out` does; one that
    # fails leaves none behind.
    _fails_cleanly(mustaksheef("merge", files["a"], tmp_path / "missing.pcd", "-o",
                               tmp_path / "new" / "deeper" / "m.pcd"), "cannot read")
    assert not (tmp_path / "new").exists()
    run = mustaksheef("merge", files["a"], files["b"], "-o", tmp_path / "new" / "m.pcd",
                      "--report", tmp_path / "reports" / "r.json")
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "new" / "m.pcd").is_file() and (tmp_path / "reports" / "r.json").is_file()
