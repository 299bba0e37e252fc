"""Scene files written for the user: `mustaksheef scene` from a map or a generated house."""

import math

import cv2
import numpy as np
import pytest
import trimesh

from digitize.errors import MapFileError
from digitize.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from sim.authoring import generated_scene, map_scene, mesh_scene, write_scene
from sim.config import RobotConfig
from sim.errors import SceneError
from sim.mission import MissionConfig, run_mission
from sim.picture import COLOURS
from sim.scene import generate_house, load_scene, reachability, truth_grid
from tests.helpers import REPO
from tests.test_cli_scan import mustaksheef

RADIUS = RobotConfig().radius
ROTUNDA_MESH = REPO / "data" / "meshes" / "rotunda.obj"


def _two_rooms(folder):
    """A nav2 map as a mapping robot leaves it, its frame's origin where it set out: an 8 m x
    4 m room around (0, 0) and, through a wall, a sealed 2 m x 4 m pocket it saw into; unknown
    all round."""
    data = np.full((100, 220), UNKNOWN, np.int8)
    data[9:91, 9:211] = OCCUPIED
    data[10:90, 10:170] = FREE              # x -1.5..6.5, y -1.5..2.5
    data[10:90, 172:210] = FREE             # the pocket, x 6.6..8.5
    grid = OccupancyGrid(data, 0.05, (-2.0, -2.0))
    grid.save(folder, stem="floor")
    return folder / "floor.yaml"


def test_a_map_scene_names_its_map_and_puts_everyone_where_the_robots_can_go(tmp_path):
    (tmp_path / "maps").mkdir()
    meta = _two_rooms(tmp_path / "maps")
    out = tmp_path / "scenes" / "lab.yaml"
    out.parent.mkdir()
    doc = map_scene(meta, out, victims=2, robots=3, seed=4)
    assert doc["map"] == "../maps/floor.yaml" and doc["name"] == "floor"
    write_scene(out, doc, made_by="test")
    scene = load_scene(out)
    # Robot 0 sets out where the map began, the others beside it; the access point with them.
    assert math.dist(scene.robots[0][:2], (0, 0)) < 0.1
    assert scene.access_point == scene.robots[0][:2]
    assert len(scene.robots) == 3 and len(scene.victims) == 2
    floor = truth_grid(scene, include_victims=False)
    pieces = reachability(floor, RADIUS).pieces
    for x, y in [p[:2] for p in scene.robots] + [v.position for v in scene.victims]:
        assert x < 6.5                        # none behind the wall, in the pocket
        (r, c), = floor.cell_of(np.array([[x, y]]))
        assert pieces[r, c] == pieces[tuple(floor.cell_of(np.array([[0.0, 0.0]]))[0])]
    for a, b in zip(scene.robots, scene.robots[1:], strict=False):
        assert math.dist(a[:2], b[:2]) >= 0.5
    # Same seed, same file; another seed, other victims.
    again = tmp_path / "scenes" / "again.yaml"
    write_scene(again, map_scene(meta, again, victims=2, robots=3, seed=4), made_by="test")
    assert again.read_text() == out.read_text()
    assert map_scene(meta, out, victims=2, seed=5)["victims"] != doc["victims"]


def test_victims_keep_the_distance_asked_from_the_starts_and_each_other(tmp_path):
    meta = _two_rooms(tmp_path)
    for apart in (1.0, 3.0):
        doc = map_scene(meta, tmp_path / "lab.yaml", victims=2, robots=2, seed=1, apart=apart)
        points = [p[:2] for p in doc["robots"]] + [v["position"] for v in doc["victims"]]
        assert min(math.dist(v["position"], p) for v in doc["victims"] for p in points
                   if p is not v["position"]) >= apart - 0.002      # positions to the mm
    with pytest.raises(SceneError, match="no room for 2 victims 6 m from every start"):
        map_scene(meta, tmp_path / "lab.yaml", victims=2, apart=6.0)


def test_a_map_scene_runs_a_mission_that_reaches_its_victim(tmp_path):
    meta = _two_rooms(tmp_path)
    out = tmp_path / "lab.yaml"
    write_scene(out, map_scene(meta, out, victims=1, robots=2, start=(0.5, 0.0, math.pi)))
    scene = load_scene(out)
    assert scene.robots[0] == (0.5, 0.0, round(math.pi, 4))
    summary = run_mission(scene=scene, out=tmp_path / "run", mission=MissionConfig(
        robots=2, fidelity="fast", max_minutes=2)).summary
    assert summary["ended_because"] == "all_victims_reached", summary["ended_because"]


@pytest.mark.parametrize("kwargs, message", [
    ({"start": (7.5, 0.0)}, r"start \(7.5, 0\): not on the map's largest stretch"),
    ({"start": (30.0, 0.0)}, r"start \(30, 0\)"),
    ({"access_point": (40.0, 0.0)}, r"access point \(40, 0\): outside"),
    ({"victims": 12}, "no room for 12 victims"),
])
def test_a_map_scene_refuses_what_cannot_be(tmp_path, kwargs, message):
    meta = _two_rooms(tmp_path)
    with pytest.raises(SceneError, match=message):
        map_scene(meta, tmp_path / "lab.yaml", **kwargs)


def test_a_map_with_no_floor_to_turn_on_or_none_at_all_is_refused(tmp_path):
    data = np.full((40, 40), OCCUPIED, np.int8)
    data[10:30, 19:24] = FREE                     # a corridor 25 cm wide
    OccupancyGrid(data, 0.05, (0.0, 0.0)).save(tmp_path, stem="narrow")
    with pytest.raises(SceneError, match="narrow.yaml: no floor a robot of 0.19 m"):
        map_scene(tmp_path / "narrow.yaml", tmp_path / "s.yaml")
    with pytest.raises(MapFileError, match="missing.yaml"):
        map_scene(tmp_path / "missing.yaml", tmp_path / "s.yaml")


def test_a_scene_that_does_not_read_back_is_not_left_written(tmp_path):
    doc = generated_scene(2)
    doc["robots"][0][:2] = doc["walls"][0][:2]       # a start on a wall's corner
    with pytest.raises(SceneError, match=r"robots\[0\]"):
        write_scene(tmp_path / "s.yaml", doc, picture=True)
    assert list(tmp_path.iterdir()) == []


def test_a_generated_scene_reads_back_as_the_same_house(tmp_path):
    out = tmp_path / "g.yaml"
    write_scene(out, generated_scene(11, width=14.0, depth=9.0, victims=3, robots=2))
    assert load_scene(out) == generate_house(11, width=14.0, depth=9.0, victims=3, robots=2)


def test_the_scene_command_writes_a_scene_that_loads_from_anywhere(tmp_path, monkeypatch):
    meta = _two_rooms(tmp_path)
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    run = mustaksheef("scene", "--map", meta, "--out", "../lab.yaml", "--robots", 4, "--seed", 2)
    assert run.returncode == 0, run.stderr
    assert "../lab.yaml: floor, 2 victims, 4 start poses (picture: ../lab.png)" in run.stdout
    text = (tmp_path / "lab.yaml").read_text()
    assert text.startswith("# mustaksheef scene --map ") and "map: floor.yaml" in text
    assert len(load_scene(tmp_path / "lab.yaml").robots) == 4
    # The picture shows the victims (red) and each start in its robot's colour, at their
    # size (more pixels than the key above the plan has of each: a victim is some 5000 at 4
    # pixels a cell, a start some 700, the key's marks under 200).
    image = cv2.imread(str(tmp_path / "lab.png"))
    count = {c: int((image == c).all(axis=2).sum()) for c in [(0, 0, 255), *COLOURS[:4]]}
    assert count[(0, 0, 255)] > 2 * 2000 and min(count.values()) > 400, count
    run = mustaksheef("scene", "--generated", "--seed", 3, "--out", tmp_path / "g.yaml")
    assert run.returncode == 0, run.stderr
    assert load_scene(tmp_path / "g.yaml") == generate_house(3)


def test_the_scene_command_makes_the_folders_its_file_goes_in(tmp_path):
    # As `mission --out` makes its folder; a scene that fails makes none.
    out = tmp_path / "scenes" / "new" / "g.yaml"
    run = mustaksheef("scene", "--generated", "--seed", 3, "--width", 3, "--out", out)
    assert run.returncode == 2 and not (tmp_path / "scenes").exists()
    run = mustaksheef("scene", "--generated", "--seed", 3, "--out", out)
    assert run.returncode == 0, run.stderr
    assert load_scene(out) == generate_house(3) and out.with_suffix(".png").is_file()
    (tmp_path / "a_file").write_text("")
    run = mustaksheef("scene", "--generated", "--out", tmp_path / "a_file" / "g.yaml")
    assert run.returncode == 2
    assert run.stderr.strip().endswith("cannot write: " + str(tmp_path / "a_file") +
                                       " is not a folder"), run.stderr


def test_a_mesh_scene_names_its_mesh_and_puts_everyone_on_its_floor(tmp_path):
    # A round room 3 m in radius round (5, 5), written y-up and in centimetres, and a sealed
    # round closet beside it that no one may be put in.
    room = trimesh.util.concatenate([
        trimesh.creation.annulus(r_min=300, r_max=320, height=100, sections=64),
        trimesh.creation.annulus(r_min=60, r_max=80, height=100, sections=32,
                                 transform=trimesh.transformations.translation_matrix(
                                     (420, 0, 0)))])
    room.apply_translation((500, 500, 50))
    room.apply_transform(trimesh.transformations.rotation_matrix(-math.pi / 2, (1, 0, 0)))
    (tmp_path / "meshes").mkdir()
    room.export(tmp_path / "meshes" / "room.glb")
    out = tmp_path / "scenes" / "room.yaml"
    out.parent.mkdir()
    doc = mesh_scene(tmp_path / "meshes" / "room.glb", out, up="y", scale=0.01, victims=2,
                     robots=3, seed=1, apart=1.5)
    assert doc["meshes"] == [{"file": "../meshes/room.glb", "up": "y", "scale": 0.01}]
    assert doc["name"] == "room"
    scene = write_scene(out, doc, made_by="test", picture=True)
    assert (tmp_path / "scenes" / "room.png").is_file()
    assert len(scene.robots) == 3 and len(scene.victims) == 2
    for x, y in [p[:2] for p in scene.robots] + [v.position for v in scene.victims]:
        assert math.dist((x, y), (5, 5)) < 3.0 - RADIUS
    # By the CLI, the same file.
    again = tmp_path / "scenes" / "again.yaml"
    run = mustaksheef("scene", "--mesh", tmp_path / "meshes" / "room.glb", "--up", "y",
                      "--scale", "0.01", "--seed", "1", "--apart", "1.5", "--out", again)
    assert run.returncode == 0, run.stderr
    body = [line for line in again.read_text().splitlines() if not line.startswith("#")]
    assert body == [line for line in out.read_text().splitlines() if not line.startswith("#")]


@pytest.mark.parametrize("args, message", [
    ([], "give one of --map MAP.yaml, --mesh FILE and --generated"),
    (["--map", "MAP", "--mesh", "MESH"], "give one of"),
    (["--map", "MAP", "--up", "y"], "--up goes with --mesh"),
    (["--generated", "--scale", "2"], "--scale goes with --mesh"),
    (["--mesh", "MESH", "--width", "20"], "--width goes with --generated"),
    (["--mesh", "MESH", "--up", "x"], "--up: 'x' is not one of z, y"),
    (["--mesh", "MESH", "--scale", "0"], "--scale must be above 0"),
    (["--mesh", "MESH", "--up", "y"], "read y-up, is 8.2 m x 1.2 m and 8.2 m high"),  # z-up
    (["--mesh", "nowhere.obj"], "cannot read nowhere.obj"),
    (["--map", "MAP", "--generated"], "give one of"),
    (["--generated", "--start", "1,1"], "--start goes with --map"),
    (["--map", "MAP", "--width", "20"], "--width goes with --generated"),
    (["--map", "MAP", "--start", "1,a"], "--start: expected X,Y or X,Y,YAW"),
    (["--map", "MAP", "--start", "1,2,3,4"], "--start: expected"),
    (["--map", "MAP", "--access-point", "1,2,3"], "--access-point: expected X,Y (finite"),
    (["--map", "MAP", "--start", "nan,1"], "--start: expected"),
    (["--map", "MAP", "--wall-height", "0"], "--wall-height must be above 0"),
    (["--map", "MAP", "--apart", "nan"], "--apart must be above 0"),
    (["--generated", "--apart", "3"], "--apart goes with --map"),
    (["--generated", "--wall-height", "2"], "--wall-height goes with --map"),   # was ignored
    (["--map", "MAP", "--start", "7.5,0"], "start (7.5, 0): not on the map's largest"),
    (["--map", "nowhere.yaml"], "nowhere.yaml: cannot read"),
    (["--generated", "--width", "3"], "width and depth must be 6-200 m"),
])
def test_the_scene_command_answers_bad_input_in_one_line_and_writes_nothing(tmp_path, args,
                                                                             message):
    meta = _two_rooms(tmp_path)
    args = [{"MAP": str(meta), "MESH": str(ROTUNDA_MESH)}.get(a, a) for a in args]
    run = mustaksheef("scene", *args, "--out", tmp_path / "s.yaml")
    assert run.returncode == 2
    assert message in run.stderr and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert not (tmp_path / "s.yaml").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["floor.pgm", "floor.yaml"]
