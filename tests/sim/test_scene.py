import math

import numpy as np
import pytest

from digitize.grid import FREE, OCCUPIED, UNKNOWN
from sim.config import RobotConfig, SimConfig, load_config
from sim.errors import SceneError
from sim.scene import (
    MATERIALS,
    Furniture,
    load_scene,
    reachability,
    reachable_from,
    scene_mesh,
    truth_grid,
)
from tests.helpers import HOUSE, box_room, house_dict, write_yaml

RADIUS = RobotConfig().radius


def test_default_house_matches_the_paper_layout():
    scene = load_scene(HOUSE)
    (x0, y0), (x1, y1) = scene.bounds()
    assert 11 <= x1 - x0 <= 13 and 8 <= y1 - y0 <= 10
    assert len(scene.victims) == 2 and len(scene.robots) == 3
    assert reachability(truth_grid(scene), RADIUS).ok
    starts = np.array([r[:2] for r in scene.robots])
    assert np.linalg.norm(starts - starts.mean(axis=0), axis=1).max() < 1.0


def test_default_house_doorways_are_at_least_08_m():
    # Without furniture, a 0.78 m disc passes every doorway: one connected space.
    empty = load_scene(HOUSE).model_copy(update={"furniture": [], "victims": []})
    assert reachability(truth_grid(empty), 0.39).components == 1
    assert reachability(truth_grid(empty), 0.5).components > 1


def test_truth_grid_of_a_box_room():
    grid = truth_grid(box_room(4, 3), resolution=0.05)
    xs, ys = grid.centers()
    inside = (xs > 0.1) & (xs < 3.9)
    row = np.searchsorted(ys, 1.5)
    assert (grid.data[row, inside] == FREE).all()
    assert grid.data[row, np.searchsorted(xs, 0.0)] == OCCUPIED
    assert grid.data[row, np.searchsorted(xs, -0.3)] == UNKNOWN
    free_area = (grid.data == FREE).sum() * grid.resolution ** 2
    assert free_area == pytest.approx(3.9 * 2.9, rel=0.03)


def test_truth_mesh_covers_walls_furniture_floor():
    scene = box_room(furniture=[Furniture(center=(1, 1), size=(0.5, 0.5, 0.5))])
    mesh = scene_mesh(scene)
    material = mesh.face_attributes["material"]
    counts = np.bincount(material, minlength=len(MATERIALS))
    # One box (12 triangles) of floor, four of walls, one piece of furniture, no victim.
    assert dict(zip(MATERIALS, counts.tolist(), strict=True)) == \
        {"floor": 12, "wall": 48, "furniture": 12, "victim": 0}
    assert mesh.bounds[1][2] == pytest.approx(1.2)
    assert mesh.bounds[0][2] == pytest.approx(-0.05)
    furniture = mesh.vertices[mesh.faces[material == MATERIALS.index("furniture")].ravel()]
    assert np.allclose(furniture.min(axis=0), [0.75, 0.75, 0.0])
    assert np.allclose(furniture.max(axis=0), [1.25, 1.25, 0.5])


def test_reachability_finds_a_sealed_room_and_a_pocket():
    sealed = box_room(6, 3).model_copy(update={"walls": [*box_room(6, 3).walls, (3, 0, 3, 3)]})
    assert reachability(truth_grid(sealed), RADIUS).components == 2
    # A cabinet 15 cm from the wall leaves a slot no robot gets into.
    pocket = box_room(furniture=[Furniture(center=(2.0, 0.05 + 0.15 + 0.25), size=(1.5, 0.5, 1))])
    r = reachability(truth_grid(pocket), RADIUS)
    assert r.components == 1 and not r.ok and r.unreachable.any()


def test_the_floor_reachable_from_the_starts_leaves_a_sealed_room_out():
    sealed = box_room(6, 3).model_copy(update={"walls": [*box_room(6, 3).walls, (3, 0, 3, 3)]})
    grid = truth_grid(sealed)
    xs, _ = grid.centers()
    everywhere = (grid.data == FREE) & ~reachability(grid, RADIUS).unreachable
    drivable, near = reachable_from(grid, RADIUS, [(1.0, 1.5)])
    assert near.any() and (near <= everywhere).all()
    assert not (near & (xs > 3)[None, :]).any() and not (drivable & (xs > 3)[None, :]).any()
    assert np.array_equal(near | (everywhere & (xs > 3)[None, :]), everywhere)
    # From both rooms, all of it; a start by a wall (on no piece) is on the nearest one.
    assert np.array_equal(reachable_from(grid, RADIUS, [(1.0, 1.5), (4.5, 1.5)])[1], everywhere)
    assert np.array_equal(reachable_from(grid, RADIUS, [(0.12, 1.5)])[1], near)


def _error_for(tmp_path, data) -> str:
    path = write_yaml(tmp_path / "scene.yaml", data)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message
    return message


@pytest.mark.parametrize("change, field", [
    (lambda d: d.pop("walls"), "walls"),
    (lambda d: d.update(walls=[]), "walls"),
    (lambda d: d.update(walls=[[0, 0, 1]]), "walls[0]"),
    (lambda d: d.update(walls=[[1, 1, 1, 1], *d["walls"]]), "wall 0 has zero length"),
    (lambda d: d.update(wall_height=-1), "wall_height"),
    (lambda d: d.update(wall_thickness="thick"), "wall_thickness"),
    (lambda d: d["furniture"][2].update(size=[1, -1, 1]), "furniture[2].size"),
    (lambda d: d["furniture"][0].update(colour="red"), "furniture[0].colour"),
    (lambda d: d.update(victims=[{"position": [1, 2, 3]}]), "victims[0].position"),
    (lambda d: d.update(victims=[{"position": [40, 2]}]), "victims[0] lies outside"),
    (lambda d: d.update(victims=[{"position": [2.0, 0.45]}]), "victims[0]: overlaps"),
    (lambda d: d.update(robots=[]), "robots"),
    (lambda d: d.update(robots=[[50, 50, 0]]), "robots[0] lies outside"),
    (lambda d: d.update(robots=[[4.0, 2.5, 0]]), "robots[0]: start pose"),
    (lambda d: d.update(access_point=[-5, 1]), "access_point"),
    (lambda d: d.update(rooms=3), "rooms"),
    # Not a number, or no end: NaN passes every bound and broke the rasterizer.
    (lambda d: d["victims"][1].update(yaw=math.nan), "victims[1].yaw: Input should be a finite"),
    (lambda d: d["walls"][3].__setitem__(1, math.inf), "walls[3][1]: Input should be a finite"),
    (lambda d: d["furniture"][0].update(center=[math.nan, 1]), "furniture[0].center[0]"),
    # A house written in millimetres: its ground truth alone would take gigabytes.
    (lambda d: d.update(walls=[[c * 1000 for c in w] for w in d["walls"]]),
     "(top level): the walls span 12000 x 9000 m, more than 200 m a side (a scene is in metres)"),
])
def test_every_scene_error_names_the_field(tmp_path, change, field):
    data = house_dict()
    change(data)
    assert field in _error_for(tmp_path, data)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(SceneError, match=r"line \d+: invalid YAML"):
        load_scene(bad)
    # A key given twice: PyYAML kept the last and dropped the first without a word.
    twice = tmp_path / "twice.yaml"
    twice.write_text("name: a\nwall_height: 1.2\nwall_height: 2.0\n")
    with pytest.raises(SceneError, match="line 3: invalid YAML: 'wall_height' is given twice"):
        load_scene(twice)
    listing = tmp_path / "list.yaml"
    listing.write_text("- 1\n- 2\n")
    with pytest.raises(SceneError, match="expected a mapping"):
        load_scene(listing)
    empty = tmp_path / "empty.yaml"
    empty.write_text("# a scene, one day\n")
    with pytest.raises(SceneError, match="the file is empty"):   # "got NoneType" before
        load_scene(empty)
    # An empty --config overrides nothing (it was refused as "got NoneType").
    assert load_config(empty) == SimConfig()


def test_victims_are_human_sized():
    scene = box_room(6, 4, victims=[{"position": (3, 2), "yaw": math.pi / 2}])
    grid = truth_grid(scene, resolution=0.02)
    empty = truth_grid(box_room(6, 4), resolution=0.02)
    body = (grid.data == OCCUPIED) & (empty.data == FREE)
    rows, cols = np.nonzero(body)
    assert (rows.max() - rows.min() + 1) * 0.02 == pytest.approx(1.7, abs=0.05)  # along y
    assert (cols.max() - cols.min() + 1) * 0.02 == pytest.approx(0.45, abs=0.05)
