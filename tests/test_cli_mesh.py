"""`mustaksheef mesh`: a scan's cloud made a mesh, and that mesh made a scene again."""

import json

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from digitize.grid import FREE, OCCUPIED
from sim.scene import MeshPart, load_scene, truth_grid
from tests.helpers import write_yaml
from tests.test_cli_scan import ROUTE, _fails_cleanly, mustaksheef


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    """The test room (4 x 3 m, a table in it) scanned along the short route, then meshed."""
    from tests.helpers import box_room

    tmp = tmp_path_factory.mktemp("mesh")
    room = box_room(robots=[(1.0, 1.5, 0.0)],
                    furniture=[{"center": [2.2, 2.3], "size": [0.6, 0.4, 0.7]}])
    scene = write_yaml(tmp / "room.yaml", room.model_dump(mode="json"))
    run = mustaksheef("scan", "--scene", scene, "--route", write_yaml(tmp / "route.yaml", ROUTE),
                      "--out", tmp / "scan", "--mesh")
    assert run.returncode == 0, run.stderr
    assert f"mesh: {tmp / 'scan' / 'scan.ply'} (" in run.stdout
    made = mustaksheef("mesh", tmp / "scan", "--out", tmp / "room.ply")
    return room, tmp, made


def test_scan_mesh_writes_the_same_mesh_and_scores_it(scanned):
    """scan --mesh is mesh OUT, byte for byte; against the truth, the mesh lies nearer the
    walls than the cloud's points do (the LiDAR's noise averaged out)."""
    _, tmp, _ = scanned
    assert (tmp / "scan" / "scan.ply").read_bytes() == (tmp / "room.ply").read_bytes()
    metrics = json.loads((tmp / "scan" / "metrics.json").read_text())
    assert metrics["mesh_faces"] == len(trimesh.load(tmp / "room.ply", force="mesh").faces)
    assert metrics["mesh_accuracy_m"] < 0.8 * metrics["map_accuracy_m"]
    assert metrics["mesh_completeness_5cm"] > 0.97


def test_a_scan_folder_becomes_a_mesh_of_its_room(scanned):
    room, tmp, made = scanned
    assert made.returncode == 0, made.stderr
    assert made.stdout.startswith(f"{tmp / 'room.ply'}: ")
    assert "normals towards the track at first_seen" in made.stdout
    mesh = trimesh.load(tmp / "room.ply", force="mesh", process=False)
    # The inner faces of the walls (x 0.05..3.95, y 0.05..2.95) and the floor, seen from inside.
    lo, hi = mesh.bounds
    assert np.all(lo[:2] > -0.05) and np.all(hi[:2] < [4.05, 3.05]) and hi[2] < 1.3
    floor = (mesh.triangles_center[:, 2] < 0.02) & (np.abs(mesh.face_normals[:, 2]) > 0.9)
    assert mesh.area_faces[floor].sum() > 6.0
    assert np.mean(mesh.face_normals[floor, 2] > 0) > 0.99
    assert [p.name for p in tmp.iterdir() if p.name.startswith(".")] == []


def test_the_mesh_as_a_scene_has_the_rooms_floor_plan(scanned):
    """The round trip: the mesh's floor plan walls in the floor the robot could drive, and
    marks the table, where the scanned room's truth has them."""
    room, tmp, _ = scanned
    part = MeshPart(file=str(tmp / "room.ply"), material="wall")
    again = truth_grid(room.model_copy(update={"walls": [], "furniture": [], "meshes": [part]}))
    truth = truth_grid(room)
    xs, ys = truth.centers()
    gx, gy = np.meshgrid(xs, ys)
    seen = again.at(np.column_stack([gx.ravel(), gy.ravel()])).reshape(truth.shape)
    free = truth.data == FREE
    inner = ndimage.binary_erosion(free, iterations=2)
    assert np.mean(seen[inner] == FREE) > 0.98
    # The cells the mesh walls off lie within a cell of the truth's walls and table (401 cells;
    # 25 of them farther: where Poisson closed the table's back, which no sensor saw; near the
    # floor that closure is kept out to the floor trim, 30 cm from the nearest point).
    walls = truth.data == OCCUPIED
    assert np.mean(ndimage.binary_dilation(walls, iterations=1)[seen == OCCUPIED]) > 0.9
    assert np.all(ndimage.binary_dilation(walls, iterations=7)[seen == OCCUPIED])
    # The table's outline, by the sides the route passed (its back is a guess, see above).
    around = (np.abs(gx - 2.2) < 0.4) & (np.abs(gy - 2.3) < 0.3)
    assert np.sum(seen[around] == OCCUPIED) >= 25
    # The walls close the room: its floor does not leak out to the grid's edge.
    drivable, _ = ndimage.label(seen != OCCUPIED)
    start = drivable[np.searchsorted(ys, 1.5), np.searchsorted(xs, 1.0)]
    component = drivable == start
    assert not (component[0].any() or component[-1].any() or component[:, 0].any() or
                component[:, -1].any())


def test_bad_input_is_one_line_exit_2_and_no_mesh(tmp_path, scanned):
    _, tmp, _ = scanned
    out = tmp_path / "m.ply"
    _fails_cleanly(mustaksheef("mesh", tmp_path / "none.pcd", "--out", out), "none.pcd")
    _fails_cleanly(mustaksheef("mesh", tmp / "scan", "--out", tmp_path / "m.pcd"),
                   "m.pcd", "a mesh is written as .ply")
    _fails_cleanly(mustaksheef("mesh", tmp_path, "--out", out), "neither scan.pcd")
    _fails_cleanly(mustaksheef("mesh", tmp / "scan", "--out", out, "--tracks",
                               tmp / "scan" / "trajectory_est.tum"), "--tracks goes with a PCD")
    _fails_cleanly(mustaksheef("mesh", tmp / "scan" / "scan.pcd", "--out", out, "--tracks",
                               tmp_path / "none.tum"), "none.tum")
    _fails_cleanly(mustaksheef("mesh", tmp / "scan", "--out", out, "--voxel", "0"), "voxel")
    _fails_cleanly(mustaksheef("mesh", tmp / "scan", "--out", out, "--sensor-height", "nan"),
                   "sensor_height")
    _fails_cleanly(mustaksheef("mesh", tmp / "scan", "--out", out, "--faces", "2"), "faces")
    _fails_cleanly(mustaksheef("scan", "--bag", tmp_path / "none.mcap", "--points-topic", "/p",
                               "--out", tmp_path / "out", "--mesh"), "--mesh does not go with")
    assert not out.exists() and not list(tmp_path.glob(".*"))


def test_load_scene_reads_the_mesh_scene_written_from_it(scanned):
    room, tmp, _ = scanned
    run = mustaksheef("scene", "--mesh", tmp / "room.ply", "--out", tmp / "again.yaml",
                      "--victims", "1", "--robots", "1", "--apart", "1")
    assert run.returncode == 0, run.stderr
    scene = load_scene(tmp / "again.yaml")
    assert len(scene.meshes) == 1 and len(scene.victims) == 1


def test_a_way_out_under_a_wall_is_found_where_it_is(tmp_path, caplog):
    """A room whose east wall stands over a 60 cm wide, 35 cm high gap: the floor plan to the
    wall height is closed, but a robot fits under; `openings` says where, and the room
    without the gap has none."""
    from sim.authoring import openings
    from sim.config import RobotConfig

    def room(gap: bool):
        walls = [((-0.05, -0.05, 0), (4.05, 0.05, 1.2)), ((-0.05, 2.95, 0), (4.05, 3.05, 1.2)),
                 ((-0.05, -0.05, 0), (0.05, 3.05, 1.2))]
        walls += [((3.95, -0.05, 0), (4.05, 1.2, 1.2)), ((3.95, 1.8, 0), (4.05, 3.05, 1.2)),
                  ((3.95, 1.2, 0.35 if gap else 0), (4.05, 1.8, 1.2))]
        mesh = trimesh.util.concatenate([trimesh.creation.box(bounds=b) for b in walls])
        path = tmp_path / f"room_{gap}.obj"
        mesh.export(path)
        return room_scene(path)

    def room_scene(path):
        from sim.scene import Scene
        return Scene(name="r", wall_height=1.2, meshes=[MeshPart(file=str(path))],
                     access_point=(1, 1.5), robots=[(1.0, 1.5, 0.0)])

    robot = RobotConfig()
    ways = openings(room(True), radius=robot.radius, top=robot.body().top)
    assert len(ways) == 1 and abs(ways[0][0] - 4.0) < 0.1 and abs(ways[0][1] - 1.5) < 0.1
    assert openings(room(False), radius=robot.radius, top=robot.body().top) == []
    assert truth_grid(room(True)).data[30:40, 20:60].min() == FREE   # the plan: closed
    # scene --mesh writes the scene, and says where the way out is.
    from sim.authoring import mesh_scene
    mesh_scene(tmp_path / "room_True.obj", tmp_path / "s.yaml", victims=0, robots=1,
               start=(1.0, 1.5, 0.0))
    assert "a robot can drive out of the building near (4.0" in caplog.text
