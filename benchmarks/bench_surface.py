"""Surface meshes of a scan's cloud (digitize/surface.py) against the cloud, in the same process.

    .venv/bin/python benchmarks/bench_surface.py [--seconds 300] [--repeats 1] [--pose lidar]

Scans the default house along data/routes/house_loop.yaml (its first `--seconds` of simulated
time; the whole loop is about 275 s), then meshes scan.pcd in several ways and scores each
against the house's truth mesh, on the surface the 3D LiDAR could see from the true track
(digitize.metrics; the cloud's own scores are the baseline row):

- ours: screened Poisson, each normal towards the LiDAR's pose when it first saw the point;
- ours, decimated to 100,000 faces (`--faces 100000`);
- normals towards the nearest pose of the track instead (a cloud without first_seen);
- normals by tangent-plane propagation, floor up (a cloud without any track);
- Open3D's ball pivoting (radii one and two voxels) on the same oriented points: the mesh
  that keeps the points where they are, noise and all.

Wall times are medians of `--repeats` runs. The last table is the round trip: the floor plan
(sim.scene.truth_grid) of a scene made of our mesh alone, against the house's own, and the
ways out of the building under a robot's height (sim.authoring.openings); beside it, the same
mesh cut to two voxels near the floor too (`floor_trim=None`), as it was first made.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.bench_scan import _prefix  # noqa: E402
from digitize import metrics as m  # noqa: E402
from digitize.grid import FREE, OCCUPIED  # noqa: E402
from digitize.pcd import read_pcd  # noqa: E402
from digitize.surface import (  # noqa: E402
    Surface,
    SurfaceConfig,
    reconstruct_surface,
    viewpoints_from_tracks,
    write_mesh,
)
from digitize.trajectory import read_tum  # noqa: E402
from sim.config import SimConfig  # noqa: E402
from sim.lidar import mount_transform  # noqa: E402
from sim.route import load_route  # noqa: E402
from sim.scan import run_scan  # noqa: E402
from sim.scene import MeshPart, load_scene, scene_mesh, truth_grid  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def ball_pivoting(points: np.ndarray, viewpoints: np.ndarray, voxel: float) -> Surface:
    """Open3D's ball pivoting on the points thinned and oriented as ours are."""
    import open3d as o3d

    from digitize.surface import _orient, _voxel_means

    thinned, first = _voxel_means(points, voxel)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(thinned))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.1, max_nn=30))
    _orient(cloud, viewpoints[first])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(
        cloud, o3d.utility.DoubleVector([voxel, 2 * voxel]))
    return Surface(np.asarray(mesh.vertices), np.asarray(mesh.triangles, np.int64), 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=300.0)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--pose", default="lidar", choices=("lidar", "wheel", "truth"))
    args = parser.parse_args()
    scene = load_scene(REPO / "data" / "scenes" / "house.yaml")
    route = _prefix(load_route(REPO / "data" / "routes" / "house_loop.yaml"), args.seconds)
    config = SimConfig()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "scan"
        run_scan(scene=scene, route=route, config=config, out=out, seed=0, pose=args.pose)
        cloud = read_pcd(out / "scan.pcd")
        estimate, truth = read_tum(out / "trajectory_est.tum"), read_tum(out / "trajectory_gt.tum")
        points = np.asarray(cloud.points, np.float64)
        first_seen = cloud.fields["first_seen"] + estimate.stamps[0]
        height = config.lidar_3d.mount[2]
        seen = viewpoints_from_tracks(points, [estimate], first_seen=first_seen,
                                      sensor_height=height)
        nearest = viewpoints_from_tracks(points, [estimate], sensor_height=height)
        rows = {
            "ours": lambda: reconstruct_surface(points, seen),
            "ours, 100,000 faces": lambda: reconstruct_surface(
                points, seen, config=SurfaceConfig(faces=100_000)),
            "normals to the nearest pose": lambda: reconstruct_surface(points, nearest),
            "normals by tangent planes": lambda: reconstruct_surface(points),
            "ball pivoting (baseline mesh)": lambda: ball_pivoting(points, seen, 0.03),
        }
        made, walls = {}, {name: [] for name in rows}
        for _ in range(args.repeats):
            for name, make in rows.items():
                start = time.perf_counter()
                made[name] = make()
                walls[name].append(time.perf_counter() - start)

        truth_mesh = scene_mesh(scene)
        lidar = config.lidar_3d
        keep = np.linspace(0, len(truth) - 1, min(len(truth), 80)).astype(int)
        samples = m.observable_samples(
            truth_mesh, truth.poses[keep] @ mount_transform(lidar.mount, lidar.mount_pitch_deg),
            vertical_fov_deg=lidar.vertical_fov_deg, min_range=lidar.min_range)
        base = m.map_scores(np.asarray(cloud.points), truth_mesh, samples)
        print(f"surface of scan.pcd ({len(points)} points, --pose {args.pose}) on {scene.name}, "
              f"{route.length():.1f} m of the loop; median of {args.repeats} run(s)")
        print("row | faces | PLY MB | wall s | accuracy mm | within 5 cm | within 20 cm | "
              "accuracy vs the cloud")
        print(f"the cloud (baseline) | - | {(out / 'scan.pcd').stat().st_size / 1e6:.1f} | - | "
              f"{base['map_accuracy_m'] * 1000:.1f} | {base['map_completeness_5cm']:.2%} | "
              f"{base['map_completeness_20cm']:.2%} | 1.00x")
        for name, surface in made.items():
            s = m.surface_scores(surface.vertices, surface.faces, truth_mesh, samples)
            write_mesh(Path(tmp) / "m.ply", surface)
            size = (Path(tmp) / "m.ply").stat().st_size / 1e6
            print(f"{name} | {len(surface.faces)} | {size:.1f} | "
                  f"{statistics.median(walls[name]):.1f} | {s['mesh_accuracy_m'] * 1000:.1f} | "
                  f"{s['mesh_completeness_5cm']:.2%} | {s['mesh_completeness_20cm']:.2%} | "
                  f"{base['map_accuracy_m'] / s['mesh_accuracy_m']:.2f}x")
        cut = reconstruct_surface(points, seen, config=SurfaceConfig(floor_trim=None))
        print()
        print("the mesh as a scene | free floor kept free | its walls within 5 cm of the "
              "truth's | within 10 cm | truth walls it marks | ways out under a robot")
        for name, surface in (("ours", made["ours"]), ("cut near the floor too", cut)):
            _round_trip(name, scene, surface, Path(tmp), config)


def _round_trip(name: str, scene, surface: Surface, tmp: Path, config: SimConfig) -> None:
    """Our mesh alone as a scene's walls: its floor plan against the house's."""
    from scipy import ndimage

    from sim.authoring import openings

    write_mesh(tmp / "house.ply", surface)
    again = scene.model_copy(update={"walls": [], "blocks": [], "furniture": [],
                                     "meshes": [MeshPart(file=str(tmp / "house.ply"))]})
    truth, plan = truth_grid(scene), truth_grid(again, include_victims=False)
    xs, ys = truth.centers()
    gx, gy = np.meshgrid(xs, ys)
    seen = plan.at(np.column_stack([gx.ravel(), gy.ravel()])).reshape(truth.shape)
    walls = truth.data == OCCUPIED
    inner = ndimage.binary_erosion(truth.data == FREE, iterations=2)
    marked = seen == OCCUPIED
    ways = openings(again, radius=config.robot.radius, top=config.robot.body().top)
    print(f"{name} | {np.mean(seen[inner] == FREE):.2%} | "
          f"{np.mean(ndimage.binary_dilation(walls, iterations=1)[marked]):.2%} | "
          f"{np.mean(ndimage.binary_dilation(walls, iterations=2)[marked]):.2%} | "
          f"{np.mean(ndimage.binary_dilation(marked, iterations=1)[walls]):.2%} | "
          f"{len(ways)}")


if __name__ == "__main__":
    main()
