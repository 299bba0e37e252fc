"""Map merging on partial robot maps from simulated scenes, unknown start poses, against a plain
FPFH + RANSAC baseline without our checks, in the same run.

    .venv/bin/python benchmarks/bench_merge.py [--scenes 4] [--robots 5] [--pose truth|lidar]
        [--flat | --mixed]

Per scene (the default house, then generated houses), robots start at random free places
with random headings and drive a planned route of a few metres; each map is the robot's own
(LiDAR odometry, 3 cm voxels) in its own start frame, so relative yaws and offsets are
arbitrary. The maps are built at the true poses by default, so that the error measured is the
merger's (with `--pose lidar` each map also carries its robot's odometry error, about a degree
of yaw at worst, which no merger can remove). With `--flat` only each map's 2D LiDAR slice is
merged (the points at the RPLiDAR's height: the map of a robot without a 3D LiDAR), and the
baseline is our merger on the same drives' 3D maps (FPFH features need 3D structure). A 2D
map's points hold no free space, so each slice comes with its occupancy grid: the scan's
(`map.yaml`, moved into the start frame), which the 3D LiDAR's floor returns add to. With
`--mixed` the first map of each pair is its 3D map and the second its 2D slice with its grid (a
team of a robot with a 3D LiDAR and one without), against the same baseline. Every pair is
merged with unknown poses. The
overlap of a pair (from ground truth) is the share of the smaller map's 10 cm voxels the other
map also has; maps of two different houses make pairs with no overlap at all.
Targets (issue 4): pairs with >= 30 % overlap merge with error <= 5 cm and <= 1 degree in
>= 95 %; pairs with no overlap: 0 false merges; <= 2 s per pair of 100k-point maps.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from allocation.planning import GridGraph  # noqa: E402
from digitize.grid import OccupancyGrid  # noqa: E402
from digitize.merge import RobotMap, merge_grids, merge_maps  # noqa: E402
from digitize.pcd import read_pcd  # noqa: E402
from digitize.trajectory import planar_matrix as planar  # noqa: E402
from sim.config import SimConfig  # noqa: E402
from sim.errors import MustaksheefError  # noqa: E402
from sim.route import Route, check_route  # noqa: E402
from sim.scan import run_scan  # noqa: E402
from sim.scene import clearance, generate_house, load_scene, truth_grid  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
HEIGHT_2D = SimConfig().lidar_2d.mount[2]


def partial_maps(scene, robots: int, rng, folder: Path, pose: str):
    """[(points in the robot's start frame, T_world_start, the scan's occupancy grid in that
    frame)] from short drives."""
    config = SimConfig()
    grid = truth_grid(scene)
    graph = GridGraph(grid.data, resolution=grid.resolution, origin=grid.origin,
                      inflate=config.robot.radius + 0.08)
    room = clearance(grid)
    rows, cols = np.nonzero(room > 0.45)
    xs, ys = grid.centers()
    maps = []
    while len(maps) < robots:
        a, b = rng.integers(len(rows), size=2)
        start, goal = (xs[cols[a]], ys[rows[a]]), (xs[cols[b]], ys[rows[b]])
        path, length = graph.path(start, goal)
        if not (2.5 < length < 7.0):
            continue
        waypoints = [tuple(map(float, p)) for p in path[::8]] + [tuple(map(float, path[-1]))]
        route = Route(speed=0.25, waypoints=waypoints)
        try:
            check_route(route, scene, config.robot)
            out = folder / f"map{len(maps)}"
            run_scan(scene=scene, route=route, config=config, out=out, pose=pose,
                     seed=int(rng.integers(1 << 30)))
        except MustaksheefError:
            continue
        T_world_start = planar(*route.start_pose())
        world = read_pcd(out / "scan.pcd").points.astype(np.float64)
        local = (world - T_world_start[:3, 3]) @ T_world_start[:3, :3]
        grid_local = merge_grids([(OccupancyGrid.load(out / "map.yaml"),
                                   np.linalg.inv(T_world_start))])
        maps.append((local.astype(np.float32), T_world_start, grid_local))
    return maps


def flat_slice(points: np.ndarray) -> np.ndarray:
    """The 2D LiDAR's points of a map: they lie at its height (the 3D LiDAR's voxels there mix
    in points above and below it)."""
    return points[np.abs(points[:, 2] - HEIGHT_2D) < 0.005]


def overlap(a_world: np.ndarray, b_world: np.ndarray) -> float:
    va = {tuple(v) for v in np.floor(a_world / 0.1).astype(np.int64)}
    vb = {tuple(v) for v in np.floor(b_world / 0.1).astype(np.int64)}
    return len(va & vb) / max(min(len(va), len(vb)), 1)


def fpfh_ransac(a: np.ndarray, b: np.ndarray, seed: int) -> np.ndarray:
    """Open3D's FPFH + RANSAC global registration, as commonly used, no checks: T_a_b."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    clouds, feats = [], []
    for p in (a, b):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p.astype(np.float64)))
        pc = pc.voxel_down_sample(0.1)
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.3, max_nn=30))
        feats.append(reg.compute_fpfh_feature(
            pc, o3d.geometry.KDTreeSearchParamHybrid(radius=0.5, max_nn=100)))
        clouds.append(pc)
    o3d.utility.random.seed(seed)
    result = reg.registration_ransac_based_on_feature_matching(
        clouds[1], clouds[0], feats[1], feats[0], True, 0.15,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
         reg.CorrespondenceCheckerBasedOnDistance(0.15)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    return np.asarray(result.transformation)


def error(T_est: np.ndarray, T_true: np.ndarray, points: np.ndarray) -> tuple[float, float]:
    """RMS displacement of the map's points between the two transforms, and the yaw error."""
    D = T_est @ np.linalg.inv(T_true)
    moved = points @ (T_true[:3, :3].T) + T_true[:3, 3]
    shift = moved @ (D[:3, :3].T - np.eye(3)) + D[:3, 3]
    rms = float(np.sqrt(np.mean(np.sum(shift ** 2, axis=1))))
    return rms, abs(math.degrees(math.atan2(D[1, 0], D[0, 0])))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=4)
    parser.add_argument("--robots", type=int, default=5)
    parser.add_argument("--pose", choices=("truth", "lidar"), default="truth",
                        help="poses the partial maps are built at (lidar: each map carries "
                             "its robot's odometry error too)")
    kind = parser.add_mutually_exclusive_group()
    kind.add_argument("--flat", action="store_true",
                      help="merge only each map's 2D LiDAR slice, against our merger on the "
                           "3D maps")
    kind.add_argument("--mixed", action="store_true",
                      help="merge each pair's first 3D map with the second's 2D LiDAR slice, "
                           "against our merger on the 3D maps")
    args = parser.parse_args()
    kind = "flat" if args.flat else "mixed" if args.mixed else "3d"
    rng = np.random.default_rng(7)
    scenes = [load_scene(REPO / "data" / "scenes" / "house.yaml")] + \
        [generate_house(seed) for seed in range(1, args.scenes)]
    rows, per_scene = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for s, scene in enumerate(scenes):
            t0 = time.perf_counter()
            maps = partial_maps(scene, args.robots, rng, Path(tmp) / f"scene{s}", args.pose)
            per_scene.append(maps)
            print(f"{scene.name}: {len(maps)} maps in {time.perf_counter() - t0:.0f} s",
                  file=sys.stderr)
            for i in range(len(maps)):
                for j in range(i + 1, len(maps)):
                    rows.append(_pair(maps[i], maps[j], seed=i * 31 + j, kind=kind))
        # Maps of two different houses: no overlap at all, whatever the geometry suggests.
        for s in range(len(per_scene) - 1):
            for k in range(args.robots):
                rows.append(_pair(per_scene[s][k], per_scene[s + 1][k], seed=k, other=True,
                                  kind=kind))
    print(f"partial maps built at {args.pose} poses" +
          {"3d": "", "flat": ", their 2D LiDAR slices merged",
           "mixed": ", each pair's 3D map with a 2D LiDAR slice merged"}[kind])
    report(rows, baseline="FPFH+RANSAC" if kind == "3d" else "ours on the 3D maps",
           refusals=kind != "3d")


def _pair(map_a, map_b, *, seed: int, other: bool = False, kind: str = "3d") -> dict:
    """One pair merged by ours and by the baseline. kind: "3d" (both 3D maps), "flat" (both
    2D slices) or "mixed" (a's 3D map, b's 2D slice)."""
    (pa, Ta, ga), (pb, Tb, gb) = map_a, map_b
    true = np.linalg.inv(Ta) @ Tb
    # A 2D map's points hold no free space: its grid comes with it.
    first = RobotMap(flat_slice(pa), grid=ga) if kind == "flat" else RobotMap(pa)
    second = RobotMap(pb) if kind == "3d" else RobotMap(flat_slice(pb), grid=gb)
    sb = second.points
    t0 = time.perf_counter()
    ours = merge_maps([first, second])
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    base = fpfh_ransac(pa, pb, seed=seed) if kind == "3d" else \
        merge_maps([RobotMap(pa), RobotMap(pb)]).transforms[1]
    t_base = time.perf_counter() - t0
    if other:
        shared = 0.0
    else:
        shared = overlap(pa @ Ta[:3, :3].T + Ta[:3, 3], pb @ Tb[:3, :3].T + Tb[:3, 3])
    e_ours = error(ours.transforms[1], true, sb) if ours.transforms[1] is not None else None
    if e_ours is not None and not (e_ours[0] <= 0.05 and e_ours[1] <= 1.0):
        ev = ours.pairs[0]
        print(f"wrong merge: overlap {shared:.2f}, error {e_ours[0] * 100:.1f} cm "
              f"{e_ours[1]:.2f} deg, fitness {ev.fitness:.2f}, rmse {ev.inlier_rmse:.3f}, "
              f"conflicts {ev.conflicts:.3f}, shared {ev.shared:.2f}", file=sys.stderr)
    return {"overlap": shared, "ours": e_ours,
            "base": error(base, true, pb) if base is not None else None,
            "other_house": other, "t_ours": t_ours, "t_base": t_base,
            "points": (len(first.points) + len(sb)) / 2}


def report(rows, baseline: str = "FPFH+RANSAC", refusals: bool = False) -> None:
    """The table; the baseline's refusals get a column of their own when it can refuse."""
    def ok(e):
        return e is not None and e[0] <= 0.05 and e[1] <= 1.0

    groups = {">= 30 % overlap": [r for r in rows if r["overlap"] >= 0.3],
              "1-30 % overlap": [r for r in rows if 0.01 <= r["overlap"] < 0.3],
              "no overlap, same house (< 1 %)": [r for r in rows if r["overlap"] < 0.01 and
                                                 not r["other_house"]],
              "no overlap, two houses": [r for r in rows if r["other_house"]]}
    print(f"Merging {len(rows)} pairs of partial robot maps (unknown poses), median map size "
          f"{statistics.median(r['points'] for r in rows) / 1e3:.0f}k points")
    print("pairs | n | ours: merged correctly / merged wrongly / refused | median error "
          f"cm, deg | {baseline}: correct / wrong" +
          (" / refused" if refusals else ""))
    for name, group in groups.items():
        if not group:
            print(f"{name} | 0 | - | - | -")
            continue
        right = sum(ok(r["ours"]) for r in group)
        wrong = sum(r["ours"] is not None and not ok(r["ours"]) for r in group)
        refused = sum(r["ours"] is None for r in group)
        errs = [r["ours"] for r in group if ok(r["ours"])]
        med = f"{statistics.median(e[0] for e in errs) * 100:.2f}, " \
              f"{statistics.median(e[1] for e in errs):.3f}" if errs else "-"
        b_right = sum(ok(r["base"]) for r in group)
        b_refused = sum(r["base"] is None for r in group)
        print(f"{name} | {len(group)} | {right} / {wrong} / {refused} | {med} | "
              f"{b_right} / {len(group) - b_right - b_refused}" +
              (f" / {b_refused}" if refusals else ""))
    t_ours = [r["t_ours"] for r in rows]
    t_base = [r["t_base"] for r in rows]
    print(f"time per pair: ours median {statistics.median(t_ours):.2f} s (max "
          f"{max(t_ours):.2f}), {baseline} median {statistics.median(t_base):.2f} s: ratio "
          f"{statistics.median(t_ours) / statistics.median(t_base):.2f}")


if __name__ == "__main__":
    main()
