"""A triangle mesh of the surface a cloud samples: screened Poisson reconstruction (Open3D).

Poisson fits one smooth surface to the points and their normals, so it averages the LiDAR's
noise out of walls and floors; on the default house's scan the mesh lies nearer the truth than
the cloud it came from (see the README's Measured). Its normals must point to the side the
surface was seen from: each point's is turned towards the sensor that saw it (`viewpoints`).
Where no sensor positions are known, Open3D's tangent-plane propagation orients them
consistently, and the floor is taken to face up; that is slower, and pieces the propagation
does not join keep whichever side they got.

Poisson closes the surface where nothing was seen (over rooms without a ceiling, behind
walls); what lies farther than `trim` from every point is cut away, and so are pieces smaller
than `min_piece` triangles. Near the floor, where furniture standing against a wall hid the
wall's foot and its own back from every sensor, what Poisson closed is kept out to
`floor_trim`: cut there too, it left openings under the walls that a robot drove out of the
building through, once the mesh was a scene's walls (see the README's Measured).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from digitize.atomic import atomic_open
from digitize.errors import MustaksheefError
from digitize.trajectory import Trajectory

log = logging.getLogger(__name__)

FORMATS = (".ply", ".obj", ".stl", ".off", ".glb")
MAX_DEPTH = 10   # the octree's finest level: 2^10 cells a side, ~1.5 GB of memory at most


class SurfaceError(MustaksheefError):
    """A cloud no surface can be made of, or a mesh that cannot be written."""


@dataclass(frozen=True)
class SurfaceConfig:
    """voxel: the cloud is thinned to one point per voxel (m) first. cell: the finest octree
    cell (m) sought; the depth is the power of two nearest to the cloud's extent over it.
    normal_radius: the neighbourhood a normal is fitted to (m). trim: faces farther than this
    from every thinned point are cut (m; None: two voxels). min_piece: smaller connected
    pieces (triangles) are dropped. faces: at most this many, by quadric decimation (None:
    as many as Poisson makes). floor_band, floor_trim: up to `floor_band` (m) over the floor
    (the lowest 1 % of the points), faces are cut only farther than `floor_trim` (m) from
    every point (None: `trim` there too)."""

    voxel: float = 0.03
    cell: float = 0.03
    normal_radius: float = 0.1
    trim: float | None = None
    min_piece: int = 100
    faces: int | None = None
    floor_band: float = 0.3
    floor_trim: float | None = 0.3

    def __post_init__(self):
        for name in ("voxel", "cell", "normal_radius", "trim", "floor_band", "floor_trim"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise SurfaceError(f"{name}: must be a positive number of metres, not {value}")
        if self.min_piece < 0:
            raise SurfaceError(f"min_piece: must be 0 or more, not {self.min_piece}")
        if self.faces is not None and self.faces < 4:
            raise SurfaceError(f"faces: must be at least 4, not {self.faces}")


@dataclass(frozen=True)
class Surface:
    """A triangle mesh: vertices (V, 3) float64 and faces (F, 3) int64, counter-clockwise
    seen from the side the sensors were on."""

    vertices: np.ndarray
    faces: np.ndarray
    depth: int

    @property
    def area(self) -> float:
        a, b, c = (self.vertices[self.faces[:, i]] for i in range(3))
        return float(np.linalg.norm(np.cross(b - a, c - a), axis=1).sum() / 2)


def reconstruct_surface(points: np.ndarray, viewpoints: np.ndarray | None = None, *,
                        config: SurfaceConfig = SurfaceConfig()) -> Surface:
    """The surface the cloud `points` (N, 3) samples. viewpoints: where each point's sensor
    was when it saw it, (N, 3), or one position (3,) for all (see `viewpoints_from_tracks`).
    The same input gives the same mesh (Poisson runs on one thread: on two, its vertices
    differ in the last bits from run to run)."""
    import open3d as o3d

    points = _checked(points, "points")
    viewpoints = _viewpoints_of(points, viewpoints)
    # 1. One point per voxel (their mean), each keeping the viewpoint of its voxel's first.
    thinned, first = _voxel_means(points, config.voxel)
    if len(thinned) < 100:
        raise SurfaceError(f"{len(thinned)} points after thinning to {config.voxel} m: a "
                           "surface needs at least 100")
    if np.ptp(thinned[:, 2]) < 2 * config.voxel:
        raise SurfaceError("the points lie in one level slice (a 2D LiDAR's?): no surface to "
                           "make of them")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(thinned))
    # 2. Normals from each point's neighbourhood, turned to face the sensor.
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=config.normal_radius,
                                                                max_nn=30))
    _orient(cloud, None if viewpoints is None else viewpoints[first])
    # 3. Poisson, to the depth whose finest cell is nearest `cell`.
    extent = float(np.max(thinned.max(axis=0) - thinned.min(axis=0)))
    depth = int(np.clip(round(math.log2(max(1.1 * extent / config.cell, 2.0))), 1, MAX_DEPTH))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
            cloud, depth=depth, n_threads=1)
    # 4. What nothing was seen near is cut, then the crumbs.
    trim = 2 * config.voxel if config.trim is None else config.trim
    floor = float(np.quantile(thinned[:, 2], 0.01))
    _trim(mesh, thinned, trim, below=floor + config.floor_band,
          low=trim if config.floor_trim is None else max(trim, config.floor_trim))
    _drop_small_pieces(mesh, config.min_piece)
    # 5. Fewer faces where the surface is flat.
    if config.faces is not None and len(mesh.triangles) > config.faces:
        mesh = mesh.simplify_quadric_decimation(config.faces)
        mesh.remove_unreferenced_vertices()
    if len(mesh.triangles) == 0:
        raise SurfaceError("no surface is left after trimming: the points lie too far apart "
                           f"for voxel {config.voxel} m (a larger voxel or trim joins them)")
    return Surface(np.asarray(mesh.vertices, np.float64).copy(),
                   np.asarray(mesh.triangles, np.int64).copy(), depth)


def viewpoints_from_tracks(points: np.ndarray, tracks: list[Trajectory], *,
                           first_seen: np.ndarray | None = None,
                           robot: np.ndarray | None = None,
                           sensor_height: float = 0.25) -> np.ndarray:
    """(N, 3): where the sensor was that saw each point, `sensor_height` above its robot's
    track. With `first_seen` (s on the tracks' clock), the track's position then; without,
    the nearest position along the track (a wall seen only from its far side may then face
    the wrong way). robot: each point's index into `tracks` (one track: all 0)."""
    from scipy.spatial import cKDTree

    points = _checked(points, "points")
    if not math.isfinite(sensor_height):
        raise SurfaceError(f"sensor_height: must be a finite number of metres, not "
                           f"{sensor_height}")
    if not tracks or any(len(t) == 0 for t in tracks):
        raise SurfaceError("tracks: each needs at least one pose")
    owner = np.zeros(len(points), np.int64) if robot is None else \
        np.asarray(robot, np.int64).reshape(-1)
    if len(owner) != len(points) or (len(owner) and (owner.min() < 0 or
                                                     owner.max() >= len(tracks))):
        raise SurfaceError(f"robot: one index below {len(tracks)} (the tracks given) per point")
    out = np.empty_like(points)
    for k, track in enumerate(tracks):
        mine = owner == k
        xyz = track.poses[:, :3, 3]
        if first_seen is None:
            out[mine] = xyz[cKDTree(xyz).query(points[mine], workers=-1)[1]]
        else:
            t = np.asarray(first_seen, np.float64).reshape(-1)[mine]
            out[mine] = np.column_stack([np.interp(t, track.stamps, xyz[:, i])
                                         for i in range(3)])
    out[:, 2] += sensor_height
    return out


@dataclass(frozen=True)
class SurfaceInput:
    """A cloud to mesh, as read from a file or a run's folder: its points (N, 3), where each
    was seen from (N, 3; None when that is not known) and how that was found (`oriented_by`)."""

    points: np.ndarray
    viewpoints: np.ndarray | None
    oriented_by: str


def read_surface_input(source: str | os.PathLike, *, tracks: list[str | os.PathLike] = (),
                       sensor_height: float | None = None) -> SurfaceInput:
    """The cloud of `source`, a PCD file or a scan's or a mission's output folder, with its
    viewpoints. A folder gives its cloud (`scan.pcd`, a mission's `merged.pcd`), its estimated
    tracks and its config's 3D LiDAR height; a PCD takes its `tracks` (one per robot of its
    `robot` field), or, without any, its VIEWPOINT when that is not PCL's default. Each
    cloud's `first_seen` counts from its tracks' first stamp, as scan, scan --bag and mission
    write it. sensor_height: the 3D LiDAR above the tracks (m; default: the folder's config,
    else the simulated JetBot's 0.25)."""
    from digitize.pcd import read_pcd
    from digitize.trajectory import read_tum

    source = Path(source)
    if source.is_dir():
        if tracks:
            raise SurfaceError(f"{source}: a folder's own tracks are read; --tracks goes with "
                               "a PCD file")
        cloud_path, tracks = _run_files(source)
        sensor_height = _run_sensor_height(source) if sensor_height is None else sensor_height
    else:
        cloud_path = source
    cloud = read_pcd(cloud_path)
    if len(cloud) == 0:
        raise SurfaceError(f"{cloud_path}: an empty cloud")
    points = np.asarray(cloud.points, np.float64)
    if not tracks:
        if tuple(cloud.viewpoint) == (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0):
            return SurfaceInput(points, None, "tangent planes (no sensor positions)")
        return SurfaceInput(points, np.asarray(cloud.viewpoint[:3], np.float64),
                            "the PCD's VIEWPOINT")
    read = [read_tum(path) for path in tracks]
    robot = cloud.fields.get("robot")
    if robot is None and len(read) > 1:
        raise SurfaceError(f"{cloud_path}: no robot field to tell which of the {len(read)} "
                           "tracks saw each point (give one track)")
    robot = None if robot is None else np.asarray(robot).reshape(-1)
    if robot is not None and len(robot) and int(robot.max()) >= len(read):
        raise SurfaceError(f"{cloud_path}: robot {int(robot.max())} has no track: "
                           f"{len(read)} given, one per robot from 0")
    first_seen = cloud.fields.get("first_seen")
    if first_seen is not None:
        first_seen = np.asarray(first_seen, np.float64).reshape(-1) + read[0].stamps[0]
    height = 0.25 if sensor_height is None else sensor_height
    viewpoints = viewpoints_from_tracks(points, read, first_seen=first_seen, robot=robot,
                                        sensor_height=height)
    how = "the track" if len(read) == 1 else f"{len(read)} tracks"
    return SurfaceInput(points, viewpoints, f"{how} at first_seen" if first_seen is not None
                        else f"the nearest pose of {how} (no first_seen field)")


def _run_files(folder: Path) -> tuple[Path, list[Path]]:
    if (folder / "scan.pcd").is_file():
        return folder / "scan.pcd", [folder / "trajectory_est.tum"]
    if (folder / "merged.pcd").is_file():
        tracks = sorted(folder.glob("trajectory_*_est.tum"),
                        key=lambda p: int(p.name.split("_")[1]))
        return folder / "merged.pcd", tracks
    raise SurfaceError(f"{folder}: holds neither scan.pcd (a scan's) nor merged.pcd (a "
                       "mission's)")


def _run_sensor_height(folder: Path) -> float | None:
    """The 3D LiDAR's height over the track in the folder's config.yaml, if it says: a scan's
    or a mission's simulation config, or a bag scan's `lidar_3d_height` (from its /tf)."""
    import yaml

    try:
        config = yaml.safe_load((folder / "config.yaml").read_text())
        height = float(config["lidar_3d_height"] if "lidar_3d_height" in config
                       else config["sim"]["lidar_3d"]["mount"][2])
    except (OSError, yaml.YAMLError, KeyError, IndexError, TypeError, ValueError):
        return None
    return height if math.isfinite(height) else None


def write_mesh(path: str | os.PathLike, surface: Surface) -> None:
    """Write `surface` as PLY (binary), OBJ, STL, OFF or GLB, by the suffix of `path`; under a
    temporary name, then renamed."""
    import trimesh

    mesh = trimesh.Trimesh(surface.vertices, surface.faces, process=False)
    blob = mesh.export(file_type=mesh_format(path))
    with atomic_open(path, "wb") as f:
        f.write(blob if isinstance(blob, bytes) else blob.encode())


def mesh_format(path: str | os.PathLike) -> str:
    """The format `path` is written in, by its suffix: ply, obj, stl, off or glb."""
    kind = Path(path).suffix.lower()
    if kind not in FORMATS:
        raise SurfaceError(f"{path}: a mesh is written as {', '.join(FORMATS)} (by the "
                           "name's suffix)")
    return kind[1:]


def _checked(array, name: str) -> np.ndarray:
    array = np.asarray(array, np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise SurfaceError(f"{name}: expected (N, 3), got {array.shape}")
    if not np.isfinite(array).all():
        raise SurfaceError(f"{name}: {int((~np.isfinite(array).all(axis=1)).sum())} are not "
                           "finite numbers")
    return array


def _viewpoints_of(points: np.ndarray, viewpoints) -> np.ndarray | None:
    """viewpoints as (N, 3), one for each of the `points`; None stays None."""
    if viewpoints is None:
        return None
    if np.ndim(viewpoints) == 1:
        if np.size(viewpoints) != 3:
            raise SurfaceError(f"viewpoints: one is (3,), not ({np.size(viewpoints)},)")
        return np.broadcast_to(_checked(np.reshape(viewpoints, (1, 3)), "viewpoints"),
                               points.shape)
    viewpoints = _checked(viewpoints, "viewpoints")
    if len(viewpoints) != len(points):
        raise SurfaceError(f"viewpoints: {len(viewpoints)} for {len(points)} points")
    return viewpoints


def _voxel_means(points: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """The mean of each occupied voxel's points (M, 3), and the index of its first point (M,)."""
    keys = np.floor((points - points.min(axis=0)) / voxel).astype(np.int64)
    _, first, inverse, counts = np.unique(keys, axis=0, return_index=True,
                                          return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    means = np.column_stack([np.bincount(inverse, points[:, i]) for i in range(3)])
    return means / counts[:, None], first


def _orient(cloud, viewpoints: np.ndarray | None) -> None:
    normals = np.asarray(cloud.normals)
    points = np.asarray(cloud.points)
    if viewpoints is None:
        log.info("no sensor positions: normals oriented by tangent-plane propagation")
        cloud.orient_normals_consistent_tangent_plane(10)
        normals = np.asarray(cloud.normals)
        low = points[:, 2] <= np.quantile(points[:, 2], 0.05)   # the floor, seen from above
        if np.mean(normals[low, 2] > 0) < 0.5:
            normals *= -1
    else:
        normals[np.sum(normals * (viewpoints - points), axis=1) < 0] *= -1
    cloud.normals = type(cloud.normals)(normals)


def _trim(mesh, points: np.ndarray, distance: float, *, below: float, low: float) -> None:
    """Cut the vertices farther than `distance` from every point, or than `low` for those
    lower than `below`."""
    from scipy.spatial import cKDTree

    vertices = np.asarray(mesh.vertices)
    near, _ = cKDTree(points).query(vertices, workers=-1, distance_upper_bound=low)
    mesh.remove_vertices_by_mask(near > np.where(vertices[:, 2] < below, low, distance))


def _drop_small_pieces(mesh, min_piece: int) -> None:
    if min_piece == 0 or len(mesh.triangles) == 0:
        return
    piece, sizes, _ = mesh.cluster_connected_triangles()
    small = np.asarray(sizes)[np.asarray(piece)] < min_piece
    mesh.remove_triangles_by_mask(small)
    mesh.remove_unreferenced_vertices()
