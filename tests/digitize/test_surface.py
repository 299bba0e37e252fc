"""Surface meshes of clouds (digitize/surface.py): against the surfaces the clouds sample."""

import numpy as np
import pytest
import trimesh

from digitize.metrics import distances_to_triangles
from digitize.pcd import write_pcd
from digitize.surface import (
    Surface,
    SurfaceConfig,
    SurfaceError,
    read_surface_input,
    reconstruct_surface,
    viewpoints_from_tracks,
    write_mesh,
)
from digitize.trajectory import Trajectory, poses_from_planar, write_tum

SENSOR = 0.25   # m over the floor, as the JetBot's 3D LiDAR


def two_rooms(*, noise: float = 0.01, seed: int = 0):
    """A floor of 4 x 2 m walled 1 m high, split by a 10 cm thick partition at x = 2 with a
    door (y 0.8-1.2), sampled every ~1.5 cm with `noise` (m): the points (N, 3), where each
    was seen from (a sensor in its own room's middle) and the truth as a trimesh of the faces
    seen (each wall face, the partition's two faces, the floor)."""
    rng = np.random.default_rng(seed)

    quads = []

    def plane(origin, u, v, nu, nv):
        origin = np.asarray(origin, float)
        quads.append(trimesh.Trimesh([origin, origin + u, origin + u + v, origin + v],
                                     [[0, 1, 2], [0, 2, 3]]))
        a, b = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv))
        return origin + a.reshape(-1, 1) * u + b.reshape(-1, 1) * v

    x, y, z = np.eye(3)
    faces = [plane([0, 0, 0], 4 * x, 2 * y, 260, 130),                        # floor
             plane([0, 0, 0], 4 * x, z, 260, 66), plane([0, 2, 0], 4 * x, z, 260, 66),
             plane([0, 0, 0], 2 * y, z, 130, 66), plane([4, 0, 0], 2 * y, z, 130, 66)]
    for side in (1.95, 2.05):   # the partition, either side of its door
        faces += [plane([side, 0, 0], 0.8 * y, z, 52, 66),
                  plane([side, 1.2, 0], 0.8 * y, z, 52, 66)]
    truth = trimesh.util.concatenate(quads)
    points = np.concatenate(faces)
    # The partition's own footprint is no floor anyone saw.
    inside = (points[:, 2] < 1e-9) & (np.abs(points[:, 0] - 2) < 0.05) & \
        ((points[:, 1] < 0.8) | (points[:, 1] > 1.2))
    points = points[~inside]
    points = points + rng.normal(0, noise, points.shape)
    viewpoints = np.where(points[:, :1] < 2.0, [[1.0, 1.0, SENSOR]], [[3.0, 1.0, SENSOR]])
    return points, viewpoints, truth


def distances(surface: Surface, truth) -> tuple[np.ndarray, np.ndarray]:
    """From the mesh to the truth (its area sampled), and from the truth to the mesh."""
    mesh = trimesh.Trimesh(surface.vertices, surface.faces, process=False)
    on_mesh, _ = trimesh.sample.sample_surface(mesh, 20000, seed=1)
    on_truth, _ = trimesh.sample.sample_surface(truth, 20000, seed=2)
    return distance_to(truth, on_mesh), distance_to(mesh, on_truth)


def distance_to(mesh, points: np.ndarray) -> np.ndarray:
    return distances_to_triangles(mesh.vertices, mesh.faces, points)


@pytest.fixture(scope="module")
def rooms():
    points, viewpoints, truth = two_rooms()
    return points, viewpoints, truth, reconstruct_surface(points, viewpoints)


def test_the_mesh_lies_on_the_surface_nearer_than_the_points_do(rooms):
    points, _, truth, surface = rooms
    to_truth, to_mesh = distances(surface, truth)
    noise = distance_to(truth, points).mean()
    assert noise > 0.007                      # the cloud's 1 cm noise
    assert to_truth.mean() < 0.5 * noise      # Poisson averages it out
    assert np.mean(to_mesh <= 0.05) > 0.98    # and leaves no face unmade
    assert 0.9 < surface.area / truth.area < 1.1


def test_both_faces_of_a_thin_wall_are_kept_and_face_their_rooms(rooms):
    _, _, _, surface = rooms
    mesh = trimesh.Trimesh(surface.vertices, surface.faces, process=False)
    centres, normals = mesh.triangles_center, mesh.face_normals
    band = (centres[:, 2] > 0.2) & (centres[:, 2] < 0.8) & (np.abs(centres[:, 1] - 0.4) < 0.3)
    for side, facing in ((1.95, -1), (2.05, 1)):
        here = band & (np.abs(centres[:, 0] - side) < 0.02)
        assert here.sum() > 20, side
        assert np.mean(np.sign(normals[here, 0]) == facing) > 0.95, side
    floor = (centres[:, 2] < 0.02) & (np.abs(normals[:, 2]) > 0.9)
    assert np.mean(normals[floor, 2] > 0) > 0.99


def test_normals_turned_at_random_make_a_worse_surface(rooms):
    """The oracle for the orientation: the same cloud with each normal facing either room at
    random (the walls' half of them wrong) makes a surface farther off the truth, with holes
    (measured: 6.0 mm and 94 % within 2 cm, against 3.8 mm and 99 %)."""
    points, _, truth, surface = rooms
    either = np.random.default_rng(0).integers(0, 2, len(points))
    anywhere = np.where(either[:, None] == 0, [[1.0, 1.0, SENSOR]], [[3.0, 1.0, SENSOR]])
    wrong, wrong_holes = distances(reconstruct_surface(points, anywhere), truth)
    right, right_holes = distances(surface, truth)
    assert wrong.mean() > 1.3 * right.mean()
    assert np.mean(right_holes <= 0.02) > np.mean(wrong_holes <= 0.02) + 0.025


def test_without_sensor_positions_the_tangent_planes_orient_the_floor_up():
    points, _, truth = two_rooms(seed=3)
    surface = reconstruct_surface(points)
    to_truth, to_mesh = distances(surface, truth)
    assert to_truth.mean() < 0.01 and np.mean(to_mesh <= 0.05) > 0.95
    mesh = trimesh.Trimesh(surface.vertices, surface.faces, process=False)
    floor = (mesh.triangles_center[:, 2] < 0.02) & (np.abs(mesh.face_normals[:, 2]) > 0.9)
    assert np.mean(mesh.face_normals[floor, 2] > 0) > 0.95


def test_a_walls_foot_no_sensor_saw_is_closed_near_the_floor():
    """Furniture against a wall hides the wall's foot: with the points of 60 cm of the east
    wall's lowest 25 cm gone, Poisson's closure of the gap is kept near the floor (the floor
    trim), where trimmed to two voxels it left a hole (measured: 1.7 cm from the foot on
    average, and 80 % of the foot farther than 5 cm)."""
    points, viewpoints, truth = two_rooms(seed=4)
    hidden = (points[:, 0] > 3.9) & (np.abs(points[:, 1] - 1.0) < 0.3) & (points[:, 2] < 0.25)
    points, viewpoints = points[~hidden], viewpoints[~hidden]
    a, b = np.meshgrid(np.linspace(0.8, 1.2, 9), np.linspace(0.03, 0.2, 5))
    foot = np.column_stack([np.full(a.size, 4.0), a.ravel(), b.ravel()])
    closed = trimesh.Trimesh(*_arrays(reconstruct_surface(points, viewpoints)))
    cut = trimesh.Trimesh(*_arrays(reconstruct_surface(
        points, viewpoints, config=SurfaceConfig(floor_trim=None))))
    assert distance_to(closed, foot).mean() < 0.03
    assert np.mean(distance_to(cut, foot) > 0.05) > 0.5


def _arrays(surface: Surface):
    return surface.vertices, surface.faces


def test_same_cloud_same_mesh_and_decimation_keeps_it_on_the_surface(rooms):
    points, viewpoints, truth, surface = rooms
    again = reconstruct_surface(points, viewpoints)
    assert np.array_equal(again.vertices, surface.vertices)
    assert np.array_equal(again.faces, surface.faces)
    fewer = reconstruct_surface(points, viewpoints, config=SurfaceConfig(faces=3000))
    assert len(fewer.faces) <= 3000 < len(surface.faces)
    to_truth, to_mesh = distances(fewer, truth)
    assert to_truth.mean() < 0.01 and np.mean(to_mesh <= 0.05) > 0.97


def test_viewpoints_are_each_robots_pose_when_it_first_saw_the_point():
    t = np.array([0.0, 10.0])
    tracks = [Trajectory(t, poses_from_planar(np.array([0.0, 10.0]), np.zeros(2), np.zeros(2))),
              Trajectory(t, poses_from_planar(np.full(2, 5.0), np.array([0.0, 4.0]),
                                              np.zeros(2)))]
    points = np.array([[9.0, 9.0, 0.0], [9.0, 9.0, 0.0], [1.0, 0.0, 0.0]])
    seen = viewpoints_from_tracks(points, tracks, first_seen=np.array([2.5, 5.0, 10.0]),
                                  robot=np.array([0, 1, 1]), sensor_height=0.3)
    assert np.allclose(seen, [[2.5, 0, 0.3], [5, 2, 0.3], [5, 4, 0.3]])
    nearest = viewpoints_from_tracks(points[:1], tracks[:1], sensor_height=0.3)
    assert np.allclose(nearest, [[10, 0, 0.3]])   # the nearer of the track's two poses
    with pytest.raises(SurfaceError, match="robot"):
        viewpoints_from_tracks(points, tracks, robot=np.array([0, 1, 2]))


@pytest.mark.parametrize("points, viewpoints, config, message", [
    (np.zeros((10, 2)), None, SurfaceConfig(), r"expected \(N, 3\)"),
    (np.full((200, 3), np.nan), None, SurfaceConfig(), "200 are not finite"),
    (np.zeros((500, 3)), None, SurfaceConfig(), "1 points after thinning"),
    (np.random.default_rng(0).random((500, 3)), np.zeros((4, 3)), SurfaceConfig(),
     "viewpoints: 4 for 500 points"),
    (np.random.default_rng(0).random((500, 3)), np.zeros(2), SurfaceConfig(),
     r"viewpoints: one is \(3,\)"),
])
def test_bad_clouds_are_refused_with_what_is_wrong(points, viewpoints, config, message):
    with pytest.raises(SurfaceError, match=message):
        reconstruct_surface(points, viewpoints, config=config)


@pytest.mark.parametrize("field, value", [("voxel", 0.0), ("cell", float("nan")),
                                          ("trim", -1.0), ("faces", 2), ("min_piece", -1),
                                          ("floor_trim", 0.0), ("floor_band", -0.1)])
def test_bad_settings_name_their_field(field, value):
    with pytest.raises(SurfaceError, match=field):
        SurfaceConfig(**{field: value})


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl", ".off", ".glb"])
def test_each_format_reads_back_as_the_same_triangles(tmp_path, rooms, suffix):
    surface = rooms[3]
    write_mesh(tmp_path / f"m{suffix}", surface)
    back = trimesh.load(tmp_path / f"m{suffix}", force="mesh", process=False)
    assert len(back.faces) == len(surface.faces)
    assert abs(back.area - surface.area) < 1e-3 * surface.area
    assert [p.name for p in tmp_path.iterdir()] == [f"m{suffix}"]   # no temporary left


def test_write_mesh_refuses_an_unknown_format_and_writes_nothing(tmp_path, rooms):
    with pytest.raises(SurfaceError, match=r"\.ply, \.obj"):
        write_mesh(tmp_path / "m.pcd", rooms[3])
    assert not list(tmp_path.iterdir())


def run_folder(tmp_path, points, *, robots: int = 1):
    """A scan's (one robot) or a mission's (several) output folder holding `points`."""
    folder = tmp_path / ("scan" if robots == 1 else "mission")
    folder.mkdir()
    t = np.linspace(0.0, 1.0, 3)
    for k in range(robots):
        track = Trajectory(t + 5.0, poses_from_planar(np.full(3, 1.0 + 2 * k), np.ones(3),
                                                      np.zeros(3)))
        write_tum(folder / ("trajectory_est.tum" if robots == 1 else
                            f"trajectory_{k}_est.tum"), track)
    fields = {"first_seen": np.full(len(points), 0.5, np.float32),
              "robot": (points[:, 0] > 2).astype(np.uint8) if robots > 1 else
              np.zeros(len(points), np.uint8)}
    write_pcd(folder / ("scan.pcd" if robots == 1 else "merged.pcd"), points, fields=fields)
    (folder / "config.yaml").write_text("sim:\n  lidar_3d:\n    mount: [0.05, 0.0, 0.4]\n")
    return folder


def test_a_run_folder_gives_its_cloud_tracks_and_sensor_height(tmp_path, rooms):
    points = rooms[0]
    scan = read_surface_input(run_folder(tmp_path, points))
    assert scan.oriented_by == "the track at first_seen"
    assert np.allclose(scan.viewpoints, [1.0, 1.0, 0.4])
    mission = read_surface_input(run_folder(tmp_path, points, robots=2))
    assert mission.oriented_by == "2 tracks at first_seen"
    right = points[:, 0] > 2
    assert np.allclose(mission.viewpoints[right], [3.0, 1.0, 0.4])
    assert np.allclose(mission.viewpoints[~right], [1.0, 1.0, 0.4])


def test_a_pcd_takes_its_tracks_or_its_viewpoint(tmp_path):
    points = np.random.default_rng(0).random((300, 3)).astype(np.float32)
    plain = tmp_path / "plain.pcd"
    write_pcd(plain, points)
    assert read_surface_input(plain).viewpoints is None
    write_pcd(tmp_path / "vp.pcd", points, viewpoint=(1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0))
    assert np.allclose(read_surface_input(tmp_path / "vp.pcd").viewpoints, [1, 2, 3])
    track = tmp_path / "t.tum"
    write_tum(track, Trajectory(np.array([0.0]), poses_from_planar(
        np.zeros(1), np.zeros(1), np.zeros(1))))
    near = read_surface_input(plain, tracks=[track], sensor_height=0.1)
    assert near.oriented_by == "the nearest pose of the track (no first_seen field)"
    assert np.allclose(near.viewpoints, [0, 0, 0.1])
    with pytest.raises(SurfaceError, match="no robot field"):
        read_surface_input(plain, tracks=[track, track])
    with pytest.raises(SurfaceError, match="--tracks goes with a PCD"):
        read_surface_input(tmp_path, tracks=[track])
    with pytest.raises(SurfaceError, match="neither scan.pcd"):
        read_surface_input(tmp_path)
