"""Odometry and map accuracy on the default house loop, with same-run baselines, plus a
failure suite.

    .venv/bin/python benchmarks/bench_odometry.py [--seeds 0 1 2] [--no-failures | --failures-only]

Every method sees the same frames (both LiDARs, one frame per 3D sweep) as the simulation
produces them:
- ours: KISS-ICP registration with the wheel prior, floor left out, planar, keyframes;
- stock KISS-ICP: its constant-velocity model and deskew, voxel = max_range / 100 (its loader's
  default), evaluated at the instant within the sweep where it scores best (in its favour);
- wheel odometry alone;
- ours with the floor kept in registration, ours registering every frame (no keyframes),
  ours with 10 (our former default) and KISS-ICP's 20 points per map voxel instead of 5, and
  ours with ICP run to KISS-ICP's convergence of 1e-4 (our former default) instead of 1e-3:
  the design choices, measured.
Targets (issue 3): ATE <= 5 cm, RPE <= 1 %, yaw drift <= 0.5 deg per 10 m, beating both
baselines; map accuracy <= 3 cm and completeness >= 90 % at 5 cm; >= 40 frames/s, reported as
a ratio against stock KISS-ICP on the same frames. Failure suite: no divergence, ATE < 10 cm.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from digitize import metrics  # noqa: E402
from digitize.frames import FrameAssembler  # noqa: E402
from digitize.fusion import VoxelMap  # noqa: E402
from digitize.odometry import LidarOdometry, OdometryConfig, StockKissICP  # noqa: E402
from digitize.trajectory import Trajectory, planar_matrix, poses_from_planar  # noqa: E402
from sim.config import SimConfig  # noqa: E402
from sim.lidar import mount_transform  # noqa: E402
from sim.route import Route, RouteFollower, load_route  # noqa: E402
from sim.run import ScriptDriver, simulate  # noqa: E402
from sim.scene import Scene, load_scene, scene_mesh  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def _methods(with_variants: bool):
    methods = {"ours": LidarOdometry(), "stock KISS-ICP": StockKissICP(), "wheel only": None}
    if with_variants:
        methods["ours, floor kept"] = LidarOdometry(OdometryConfig(floor_z=-1.0))
        methods["ours, every frame"] = LidarOdometry(OdometryConfig(key_distance=0.0,
                                                                    key_angle_deg=0.0))
        methods["ours, 10 points per voxel"] = LidarOdometry(OdometryConfig(
            max_points_per_voxel=10))
        methods["ours, 20 points per voxel"] = LidarOdometry(OdometryConfig(
            max_points_per_voxel=20))
        methods["ours, ICP converged to 1e-4"] = LidarOdometry(OdometryConfig(
            convergence=1e-4))
    return methods


def run_case(scene: Scene, start, driver, *, seed: int, with_variants: bool, skip_until=0.0,
             map_ours: bool = False) -> dict:
    """Simulate once; every method estimates the poses of the same frames."""
    config = SimConfig()
    methods = _methods(with_variants)
    poses = {name: [] for name in methods}
    seconds = dict.fromkeys(methods, 0.0)
    stamps: list[float] = []
    assembler = FrameAssembler()
    cloud = VoxelMap(config.map_voxel) if map_ours else None
    T_world_odom = planar_matrix(*start)

    def consume(frame, wheel):
        if frame.stamp < skip_until:
            return
        stamps.append(frame.stamp)
        for name, method in methods.items():
            t0 = time.perf_counter()
            if method is None:
                x, y, yaw = wheel.relative(skip_until, np.array([frame.stamp]))[0]
                pose = planar_matrix(x, y, yaw)
            else:
                step = method.register(frame, wheel)
                pose = step.pose
                if cloud is not None and name == "ours":
                    T = T_world_odom @ pose
                    cloud.add(step.points @ T[:3, :3].T + T[:3, 3], frame.intensity)
            seconds[name] += time.perf_counter() - t0
            poses[name].append(pose)

    def on_frame(frame, wheel, truth):
        for combined in assembler.add(frame):
            consume(combined, wheel)

    run = simulate(scene=scene, config=config, seed=seed, start=start, driver=driver,
                   on_frame=on_frame, max_time=1e6)
    for combined in assembler.flush():
        consume(combined, run.wheel)
    stamps_a = np.asarray(stamps)
    results = {}
    for name in methods:
        est = Trajectory(stamps_a, np.asarray(poses[name]))
        best = None
        # The stock pipeline's pose may refer to another instant of the sweep; try them all.
        offsets = (0.0, 0.05, 0.1) if name == "stock KISS-ICP" else (0.0,)
        for offset in offsets:
            rel = run.truth.relative(skip_until + offset, stamps_a + offset)
            gt = Trajectory(stamps_a, poses_from_planar(*rel.T))
            scores = {"ate": metrics.ate_rmse(est, gt), "rpe": metrics.rpe_percent(est, gt),
                      "drift": metrics.drift_percent(est, gt),
                      "yaw": metrics.yaw_drift_deg_per_10m(est, gt)}
            if best is None or scores["ate"] < best["ate"]:
                best = scores
        best["fps"] = len(stamps) / max(seconds[name], 1e-9)
        best["fallbacks"] = getattr(methods[name], "fallbacks", 0)
        results[name] = best
    if cloud is not None:
        points, _ = cloud.cloud()
        world = run.truth.at(stamps_a)
        truth = poses_from_planar(*world.T)
        lidar = SimConfig().lidar_3d
        keep = np.linspace(0, len(truth) - 1, 80).astype(int)
        sensors = truth[keep] @ mount_transform(lidar.mount, lidar.mount_pitch_deg)
        mesh = scene_mesh(scene)
        samples = metrics.observable_samples(mesh, sensors,
                                             vertical_fov_deg=lidar.vertical_fov_deg)
        results["ours"].update(metrics.map_scores(points, mesh, samples))
    results["_length_m"] = Trajectory(stamps_a, poses_from_planar(*run.truth.at(stamps_a).T)) \
        .path_length()
    return results


def corridor() -> Scene:
    """A straight, featureless corridor: 30 m x 1.6 m, nothing in it."""
    return Scene(name="corridor", wall_height=1.2, wall_thickness=0.1,
                 walls=[(0, 0, 30, 0), (30, 0, 30, 1.6), (30, 1.6, 0, 1.6), (0, 1.6, 0, 0)],
                 access_point=(1, 0.8), robots=[(1.0, 0.8, 0.0)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--no-failures", action="store_true")
    parser.add_argument("--failures-only", action="store_true")
    args = parser.parse_args()
    house = load_scene(REPO / "data" / "scenes" / "house.yaml")
    route = load_route(REPO / "data" / "routes" / "house_loop.yaml")

    if not args.failures_only:
        summary(house, route, args.seeds)
    if not args.no_failures:
        failures(house, args.seeds[0])


def summary(house, route, seeds) -> None:
    per_seed = []
    for seed in seeds:
        t0 = time.perf_counter()
        per_seed.append(run_case(house, route.start_pose(),
                                 RouteFollower(route, SimConfig().robot), seed=seed,
                                 with_variants=True, map_ours=True))
        print(f"seed {seed}: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    names = [n for n in per_seed[0] if not n.startswith("_")]
    print(f"Odometry on the house loop ({per_seed[0]['_length_m']:.1f} m), seeds {seeds}: "
          "median (min-max) over seeds")
    print("method | ATE cm | RPE % | drift % | yaw deg/10 m | frames/s | vs stock fps | "
          "fallbacks")

    def cell(name, key, scale=1.0, fmt="{:.2f}"):
        values = [r[name][key] * scale for r in per_seed]
        return f"{fmt.format(statistics.median(values))} ({fmt.format(min(values))}-" \
               f"{fmt.format(max(values))})"

    for name in names:
        ratio = statistics.median(r[name]["fps"] / r["stock KISS-ICP"]["fps"] for r in per_seed)
        fallbacks = sum(r[name]["fallbacks"] for r in per_seed)
        print(f"{name} | {cell(name, 'ate', 100)} | {cell(name, 'rpe')} | "
              f"{cell(name, 'drift')} | {cell(name, 'yaw')} | {cell(name, 'fps', 1, '{:.0f}')} "
              f"| {ratio:.2f}x | {fallbacks}")
    print()
    print("Map of 'ours' (3 cm voxels) against the scene mesh:")
    print("accuracy cm | completeness 5 cm | completeness 20 cm | Chamfer-L1 cm")
    print(f"{cell('ours', 'map_accuracy_m', 100)} | {cell('ours', 'map_completeness_5cm')} | "
          f"{cell('ours', 'map_completeness_20cm')} | {cell('ours', 'chamfer_l1_m', 100)}")


def failures(house, seed: int) -> None:
    start = tuple(house.robots[0])
    robot = SimConfig().robot

    def drive(speed, *waypoints):  # driven like a route (the true wheels are not the nominal)
        return RouteFollower(Route(speed=speed, waypoints=list(waypoints)), robot)

    cases = [
        ("30 s standstill", house, start, ScriptDriver([(30, 0.0, 0.0)]), 0.0),
        ("spin in place", house, start, ScriptDriver([(1, 0, 0), (16, 0.0, 1.2)]), 0.0),
        ("featureless corridor, 20 m", corridor(), (1.0, 0.8, 0.0),
         drive(0.25, (1.0, 0.8), (21.0, 0.8)), 0.0),
        ("0.05 m/s creep, 2 m", house, start, drive(0.05, start[:2], (2.6, 4.7)), 0.0),
        ("start while moving", house, start, drive(0.25, start[:2], (5.0, 4.7)), 4.0),
    ]
    print()
    print(f"Failure suite (seed {seed}): ATE cm (target < 10) / fallbacks")
    print("case | ours | stock KISS-ICP | wheel only")
    for label, scene, pose, driver, skip in cases:
        r = run_case(scene, pose, driver, seed=seed, with_variants=False,
                     skip_until=skip)
        print(f"{label} | " + " | ".join(f"{r[n]['ate'] * 100:.2f} / {r[n]['fallbacks']}"
                                         for n in ("ours", "stock KISS-ICP", "wheel only")))


if __name__ == "__main__":
    main()
