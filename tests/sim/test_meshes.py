"""Scenes with triangle meshes read from files: the simulator's geometry, and their floor plan
(the truth grid, the radio's walls) from horizontal slices."""

import math

import numpy as np
import pytest
import trimesh
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from digitize.grid import FREE, OCCUPIED, UNKNOWN
from sim.config import RadioConfig
from sim.errors import SceneError
from sim.meshes import rasterize_mesh
from sim.mission import MissionConfig, run_mission
from sim.radio import Radio
from sim.raycast import HIT_MATERIALS, make_caster
from sim.scene import (
    MATERIALS,
    Box,
    _box_transform,
    load_scene,
    rasterize_boxes,
    scene_boxes,
    scene_mesh,
    truth_grid,
)
from sim.world import World
from tests.helpers import HOUSE, REPO, write_yaml

ROTUNDA = REPO / "data" / "scenes" / "rotunda.yaml"


def _house_as_meshes(tmp_path):
    """The default house with its walls in an OBJ file and its furniture in an STL one, beside
    the house itself."""
    house = load_scene(HOUSE)
    for material, name in (("wall", "walls.obj"), ("furniture", "furniture.stl")):
        boxes = [b for b in scene_boxes(house, include_floor=False) if b.material == material]
        trimesh.util.concatenate([trimesh.creation.box(extents=b.extents,
                                                       transform=_box_transform(b))
                                  for b in boxes]).export(tmp_path / name)
    raw = yaml.safe_load(HOUSE.read_text())
    del raw["walls"], raw["furniture"]
    raw["meshes"] = [{"file": "walls.obj"}, {"file": "furniture.stl", "material": "furniture"}]
    return house, load_scene(write_yaml(tmp_path / "house_mesh.yaml", raw))


def test_the_house_read_as_meshes_is_the_house_of_boxes(tmp_path, client):
    house, meshed = _house_as_meshes(tmp_path)
    # A mesh has no walls' centre lines: its bounds are its outer faces, 5 cm further out,
    # so its grid has one more cell all round.
    a, b = truth_grid(house), truth_grid(meshed)
    assert np.allclose(b.origin, np.subtract(a.origin, 0.05))
    inner = b.data[1:1 + a.shape[0], 1:1 + a.shape[1]]
    differ = inner != a.data
    # Only the cells whose centres lie exactly on a box's face, which the two rasterizers
    # may place either side.
    assert differ.mean() < 0.002
    assert np.isin(a.data[differ], [FREE, OCCUPIED]).all()
    assert (b.data[[0, -1]] == UNKNOWN).all() and (b.data[:, [0, -1]] == UNKNOWN).all()
    ra, rb = Radio(house, RadioConfig()), Radio(meshed, RadioConfig())
    assert np.array_equal(ra.walls, rb.walls[1:1 + ra.walls.shape[0], 1:1 + ra.walls.shape[1]])
    # The simulator's geometry is the same triangles: a LiDAR's rays hit the same faces.
    rng = np.random.default_rng(3)
    origins = np.column_stack([rng.uniform(0.5, 11.5, 400), rng.uniform(0.5, 8.5, 400),
                               np.full(400, 0.2)])
    angle = rng.uniform(-math.pi, math.pi, 400)
    directions = np.column_stack([np.cos(angle), np.sin(angle), np.full(400, -0.05)])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    hits = [make_caster(World(client, scene), "embree").cast(origins, directions,
                                                             max_range=12.0)
            for scene in (house, meshed)]
    assert np.allclose(hits[0].distance, hits[1].distance, atol=1e-4)
    assert np.array_equal(hits[0].material, hits[1].material)
    assert {HIT_MATERIALS[m] for m in hits[1].material} >= {"wall", "furniture", "floor"}


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31))
def test_turned_boxes_as_a_mesh_cover_the_cells_the_boxes_do(seed):
    # Boxes at any place, size and yaw, overlapping or not: as triangles on the floor plan,
    # they cover the cells whose centres the boxes' footprints hold, cell for cell.
    rng = np.random.default_rng(seed)
    boxes = [Box((*rng.uniform(1, 5, 2), 0.5), (*rng.uniform(0.2, 2.0, 2), 1.0),
                 float(rng.uniform(-math.pi, math.pi)), "wall") for _ in range(rng.integers(1, 6))]
    mesh = trimesh.util.concatenate([trimesh.creation.box(extents=b.extents,
                                                          transform=_box_transform(b))
                                     for b in boxes])
    shape, origin = (130, 130), (-0.5, -0.5)
    expected = rasterize_boxes(boxes, shape, 0.05, origin)
    assert np.array_equal(rasterize_mesh(mesh, shape, 0.05, origin, top=1.2), expected)


def _round_room(tmp_path, **part):
    """A round room 3 m in radius (its wall 20 cm thick) with a pillar 0.5 m in radius at its
    middle, (5, 5), written y-up as glTF writes it, as a GLB file; a sheet wall, one plane of
    two triangles with no thickness, across the room at y = 6.5; and a ceiling at 2 m."""
    up = trimesh.transformations.rotation_matrix(-math.pi / 2, (1, 0, 0))  # z-up -> y-up
    wall = trimesh.creation.annulus(r_min=3.0, r_max=3.2, height=1.0, sections=64)
    pillar = trimesh.creation.cylinder(radius=0.5, height=1.0, sections=32)
    solid = trimesh.util.concatenate([wall, pillar])
    solid.apply_translation((5, 5, 0.5))
    solid.apply_transform(up)
    solid.export(tmp_path / "room.glb")
    sheet = trimesh.Trimesh([(3.5, 6.5, 0), (6.5, 6.5, 0), (6.5, 6.5, 1), (3.5, 6.5, 1)],
                            [(0, 1, 2), (0, 2, 3)])
    sheet.export(tmp_path / "sheet.ply")
    ceiling = trimesh.creation.cylinder(radius=3.2, height=0.1, sections=64)
    ceiling.apply_translation((5, 5, 2.0))
    ceiling.export(tmp_path / "ceiling.stl")   # a part with nothing below the wall height
    raw = {"name": "round", "wall_height": 1.2,
           "meshes": [{"file": "room.glb", "up": "y", **part}, {"file": "sheet.ply"},
                      {"file": "ceiling.stl"}],
           "access_point": [5, 3], "robots": [[5, 3, 0]]}
    return write_yaml(tmp_path / "round.yaml", raw)


def test_a_round_room_fills_its_solids_and_marks_a_sheet(tmp_path):
    grid = truth_grid(load_scene(_round_room(tmp_path)))
    rows, cols = np.indices(grid.shape)
    x = grid.origin[0] + (cols + 0.5) * grid.resolution
    y = grid.origin[1] + (rows + 0.5) * grid.resolution
    r = np.hypot(x - 5, y - 5)
    # Read y-up: the room stands on the floor at (5, 5).
    assert (grid.data[r < 0.45] == OCCUPIED).all()                       # the pillar, filled
    assert (grid.data[(r > 3.03) & (r < 3.17)] == OCCUPIED).all()         # in the wall, filled
    assert (grid.data[r > 3.25] == UNKNOWN).all()                         # outside
    sheet = np.abs(y - 6.5) < 0.025
    assert (grid.data[sheet & (x > 3.55) & (x < 6.45)] == OCCUPIED).all()
    free = grid.data == FREE
    assert free[(r > 0.55) & (r < 2.95) & (np.abs(y - 6.5) > 0.06)].all()
    # The sheet parts nothing (the room's free floor is one piece round the pillar) and
    # spills no fill: free floor lies on both sides of it.
    assert ndimage.label(free)[1] == 1
    assert free[(np.abs(y - 6.6) < 0.03) & (np.abs(x - 5) < 1)].all()
    assert free[(np.abs(y - 6.4) < 0.03) & (np.abs(x - 5) < 1)].all()


def test_a_mesh_part_is_scaled_turned_and_moved(tmp_path):
    # A block 4 m x 1 m x 1 m written in centimetres about its own middle, turned a quarter
    # turn and stood in a room at (5, 5).
    trimesh.creation.box(extents=(400, 100, 100)).export(tmp_path / "cm.stl")
    scene = load_scene(write_yaml(tmp_path / "cm.yaml", {
        "name": "cm", "wall_height": 1.2, "access_point": [8, 5], "robots": [[8, 5, 0]],
        "walls": [(0, 0, 10, 0), (10, 0, 10, 10), (10, 10, 0, 10), (0, 10, 0, 0)],
        "meshes": [{"file": "cm.stl", "scale": 0.01, "yaw": math.pi / 2,
                    "offset": [5, 5, 0.5]}]}))
    v = scene.meshes[0].mesh().vertices
    assert np.allclose(v.min(axis=0), (4.5, 3, 0)) and np.allclose(v.max(axis=0), (5.5, 7, 1))
    grid = truth_grid(scene)
    at = grid.cell_of(np.array([[5.0, 6.8], [5.3, 3.2], [6.8, 5.0], [3.2, 5.0]]))
    assert grid.data[at[:, 0], at[:, 1]].tolist() == [OCCUPIED, OCCUPIED, FREE, FREE]


def _box(size, centre, *, inward=False):
    box = trimesh.creation.box(extents=size,
                               transform=trimesh.transformations.translation_matrix(centre))
    if inward:
        box.invert()
    return box


def test_closed_pieces_fill_what_their_faces_wind_round(tmp_path):
    # Two boxes that overlap; a box wound inward, a closet's surface seen from inside it, its
    # ceiling higher than the walls; and a shell as high, an outer box round an inner one
    # whose faces look into the room it holds.
    pieces = [_box((2, 1, 1), (2, 2, 0.5)), _box((1, 2, 1), (2.5, 2.5, 0.5)),
              _box((0.6, 0.6, 1.5), (4.52, 4.53, 0.75), inward=True),
              _box((1.6, 1.6, 1.5), (4.3, 1.7, 0.75)),
              _box((1.2, 1.2, 1.5), (4.3, 1.7, 0.75), inward=True)]
    trimesh.util.concatenate(pieces).export(tmp_path / "boxes.obj")
    walls = [(0, 0, 6, 0), (6, 0, 6, 6), (6, 6, 0, 6), (0, 6, 0, 0)]
    scene = load_scene(write_yaml(tmp_path / "boxes.yaml", {
        "name": "boxes", "wall_height": 1.2, "walls": walls, "access_point": [1, 5],
        "robots": [[1, 5, 0]], "meshes": [{"file": "boxes.obj", "material": "furniture"}]}))
    grid = truth_grid(scene)
    solid = [(2.25, 2.25), (1.2, 2.0), (2.5, 3.4), (4.3, 2.4), (3.6, 1.7),
             (4.23, 4.53), (4.52, 4.82)]   # the last two on the closet's walls
    free = [(3.0, 3.3), (5.0, 5.5), (4.3, 1.7), (4.0, 2.0), (4.52, 4.53)]
    at = grid.cell_of(np.array(solid + free))
    assert grid.data[at[:, 0], at[:, 1]].tolist() == \
        [OCCUPIED] * len(solid) + [FREE] * len(free)


def test_thin_and_flat_parts_are_on_the_floor_plan_up_to_wall_height(tmp_path):
    # A table whose top (0.75-0.78 m) lies between two of the 5 cm slices, on thin legs; a
    # shelf of one flat sheet at 0.5 m; and a ceiling's sheet at 2 m, above the walls.
    legs = [_box((0.08, 0.08, 0.75), (x, y, 0.375)) for x in (1.1, 1.9) for y in (1.1, 1.9)]
    table = [_box((1, 1, 0.03), (1.5, 1.5, 0.765)), *legs]
    def sheet(x0, x1, y0, y1, z):
        return trimesh.Trimesh([(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)],
                               [(0, 1, 2), (0, 2, 3)])
    trimesh.util.concatenate([*table, sheet(3.02, 3.98, 1.02, 1.98, 0.5),
                              sheet(0.1, 5.9, 0.1, 5.9, 2.0)]).export(tmp_path / "in.obj")
    walls = [(0, 0, 6, 0), (6, 0, 6, 6), (6, 6, 0, 6), (0, 6, 0, 0)]
    scene = load_scene(write_yaml(tmp_path / "in.yaml", {
        "name": "in", "wall_height": 1.2, "walls": walls, "access_point": [5, 5],
        "robots": [[5, 5, 0]], "meshes": [{"file": "in.obj", "material": "furniture"}]}))
    grid = truth_grid(scene)
    solid = [(1.5, 1.5), (1.05, 1.95), (3.5, 1.5), (3.05, 1.05)]
    free = [(0.9, 1.5), (2.1, 2.1), (3.5, 2.1), (5.0, 4.0)]
    at = grid.cell_of(np.array(solid + free))
    assert grid.data[at[:, 0], at[:, 1]].tolist() == \
        [OCCUPIED] * len(solid) + [FREE] * len(free)
    # With the band's top at 0.3 m, only what a JetBot could hit: the legs, not the table's
    # top or the shelf. (A leg narrower than a cell may fall between cell centres, as a box
    # that narrow does: these are 8 cm.)
    low = truth_grid(scene.model_copy(update={"wall_height": 0.3}))
    at = low.cell_of(np.array([(1.1, 1.1), (1.9, 1.9), (1.5, 1.5), (3.5, 1.5)]))
    assert low.data[at[:, 0], at[:, 1]].tolist() == [OCCUPIED, OCCUPIED, FREE, FREE]


def test_a_room_s_surface_seen_from_inside_keeps_its_floor(tmp_path):
    # A room 4 m x 3 m as a reconstruction from scans leaves it: one closed surface, floor,
    # walls and a ceiling at 2.5 m, its faces looking in.
    _box((4.03, 3.02, 2.5), (2.025, 1.52, 1.25), inward=True).export(tmp_path / "scan.ply")
    scene = load_scene(write_yaml(tmp_path / "scan.yaml", {
        "name": "scan", "wall_height": 1.2, "access_point": [2, 1.5], "robots": [[2, 1.5, 0]],
        "meshes": [{"file": "scan.ply"}]}))
    grid = truth_grid(scene)
    rows, cols = np.indices(grid.shape)
    x = grid.origin[0] + (cols + 0.5) * grid.resolution
    y = grid.origin[1] + (rows + 0.5) * grid.resolution
    inside = (x > 0.06) & (x < 3.96) & (y > 0.07) & (y < 2.97)
    assert (grid.data[inside] == FREE).all()
    # Its walls are the cells their faces pass through, one cell thick, closing the room.
    (r, c), = grid.cell_of(np.array([[2.0, 1.5]]))
    walls = [grid.cell_of(np.array([p]))[0] for p in ((0.02, 1.5), (4.03, 1.5))]
    assert np.flatnonzero(grid.data[r] == OCCUPIED).tolist() == [walls[0][1], walls[1][1]]
    walls = [grid.cell_of(np.array([p]))[0] for p in ((2.0, 0.02), (2.0, 3.02))]
    assert np.flatnonzero(grid.data[:, c] == OCCUPIED).tolist() == [walls[0][0], walls[1][0]]
    assert (grid.data[(x < -0.05) | (x > 4.1)] == UNKNOWN).all()
    # Its floor is floor, to the LiDAR and the camera.
    mesh = scene_mesh(scene, include_floor=False)
    floor = mesh.face_attributes["material"] == MATERIALS.index("floor")
    assert np.allclose(mesh.vertices[mesh.faces[floor]][:, :, 2], 0.0, atol=1e-6)
    assert floor.sum() == 2


def test_the_rotunda_s_robots_reach_both_victims(tmp_path):
    result = run_mission(scene=load_scene(ROTUNDA), out=tmp_path / "run",
                         mission=MissionConfig(robots=3, collab=True, seed=0, fidelity="fast",
                                               max_minutes=2))
    summary = result.summary
    assert summary["ended_because"] == "all_victims_reached"
    assert all(v["found"] and v["error_m"] < 0.5 for v in summary["victims"])
    assert (tmp_path / "run" / "merged.pcd").stat().st_size > 0


@pytest.mark.parametrize("part, says", [
    ({"file": "missing.obj"}, "meshes[0]: cannot read"),
    ({"file": "junk.obj"}, "holds no triangles"),
    ({"file": "nan.obj"}, "not a finite number"),
    ({"file": "high.obj"}, "meshes: nothing between 0.02 m and wall_height (1.2 m)"),
    ({"file": "room.glb"}, "a y-up file needs up: y"),
    ({"file": "room.glb", "up": "y", "material": "glass"}, "'glass' is not one of wall, "
                                                            "furniture"),
    ({"file": "room.glb", "up": "y", "scale": 0}, "meshes[0].scale"),
    ({"file": "room.glb", "up": "y", "scale": 1000}, "more than 200 m a side"),
])
def test_a_bad_mesh_part_is_one_line_naming_it(tmp_path, part, says):
    _round_room(tmp_path)
    (tmp_path / "junk.obj").write_text("this is not a mesh\n")
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv 1 0 nan\nv 0 1 1\nf 1 2 3\n")
    (tmp_path / "high.obj").write_text("v 0 0 5\nv 1 0 5\nv 0 1 6\nf 1 2 3\n")
    path = write_yaml(tmp_path / "bad.yaml", {
        "name": "bad", "wall_height": 1.2, "access_point": [5, 3], "robots": [[5, 3, 0]],
        "meshes": [part]})
    with pytest.raises(SceneError) as err:
        load_scene(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and says in text and "\n" not in text
