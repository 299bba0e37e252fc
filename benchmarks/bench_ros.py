"""ROS 2 recording and bag import on the default house loop, in the same process.

    .venv/bin/python benchmarks/bench_ros.py [--seconds 120]

Runs the first `--seconds` of data/routes/house_loop.yaml as a plain `scan` (the baseline), the
same scan with `--mcap`, then `scan --bag` on that recording with the wheel odometry topic,
without any odometry topic, and with the 2D scans alone (a robot with only the RPLiDAR; the
wheel odometry topic as its prior). Reports wall time, the recording's cost and size, and how
far each bag run's map and trajectory are from the simulator path's and from the truth.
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
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.bench_scan import _prefix  # noqa: E402
from digitize.bag_scan import scan_bag  # noqa: E402
from digitize.grid import UNKNOWN, OccupancyGrid  # noqa: E402
from digitize.metrics import ate_rmse  # noqa: E402
from digitize.pcd import read_pcd  # noqa: E402
from digitize.trajectory import PoseHistory, Trajectory, poses_from_planar, read_tum  # noqa: E402
from sim.config import SimConfig  # noqa: E402
from sim.route import load_route  # noqa: E402
from sim.scan import run_scan  # noqa: E402
from sim.scene import load_scene  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def _dir(name: str) -> str:
    return "".join(c for c in name if c.isalnum())


def _truth_at(truth: Trajectory, stamps: np.ndarray) -> Trajectory:
    """The (planar) truth interpolated at `stamps` within its span: the 2D frames' stamps
    are not the 3D frames' at which the truth was written."""
    stamps = stamps[(stamps >= truth.stamps[0]) & (stamps <= truth.stamps[-1])]
    history = PoseHistory()
    for t, T in zip(truth.stamps, truth.poses, strict=True):
        history.append(float(t), (T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])))
    x, y, yaw = history.at(stamps).T
    return Trajectory(stamps, poses_from_planar(x, y, yaw))


def _compare(reference: Path, run: Path, *, same_frame: bool = True) -> dict:
    """Against the reference run's outputs (when both are in the map frame), and ATE (after
    alignment) against the truth the reference run wrote (interpolated at the run's stamps
    when they are others)."""
    ref_t, run_t = (read_tum(p / "trajectory_est.tum") for p in (reference, run))
    truth = read_tum(reference / "trajectory_gt.tum")   # the bag runs have no truth
    same = len(ref_t) == len(run_t)
    if not same:
        truth = _truth_at(truth, run_t.stamps)
        keep = np.isin(run_t.stamps, truth.stamps)
        run_t = Trajectory(run_t.stamps[keep], run_t.poses[keep])
    if not same_frame:
        return {"ate_cm": 100 * ate_rmse(run_t, truth)}
    d, _ = cKDTree(read_pcd(reference / "scan.pcd").points).query(read_pcd(run / "scan.pcd")
                                                                  .points)
    a, b = (OccupancyGrid.load(p / "map.yaml") for p in (reference, run))
    agree = float("nan")
    if a.shape == b.shape and a.origin == b.origin:
        known = (a.data != UNKNOWN) | (b.data != UNKNOWN)
        agree = float((a.data[known] == b.data[known]).mean())
    return {"trajectory_max_cm": 100 * float(np.abs(ref_t.poses[:, :3, 3] -
                                                    run_t.poses[:, :3, 3]).max())
            if same else float("nan"),
            "ate_cm": 100 * ate_rmse(run_t, truth),
            "cloud_median_mm": 1000 * float(np.median(d)), "grid_agree": agree}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    scene = load_scene(REPO / "data" / "scenes" / "house.yaml")
    route = _prefix(load_route(REPO / "data" / "routes" / "house_loop.yaml"), args.seconds)
    config = SimConfig()
    walls: dict[str, list[float]] = {"scan": [], "scan --mcap": [], "bag, wheel odometry": [],
                                     "bag, no odometry": [], "bag, 2D scans alone": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for k in range(args.repeats):
            for name, mcap in (("scan", False), ("scan --mcap", True)):
                start = time.perf_counter()
                result = run_scan(scene=scene, route=route, config=config, mcap=mcap,
                                  out=tmp / f"{_dir(name)}{k}")
                walls[name].append(time.perf_counter() - start)
            sim_s = result.sim_time_s
            bag = result.out / "run.mcap"
            size_mb = bag.stat().st_size / 1e6
            for name, points, odom in (
                    ("bag, wheel odometry", "/robot_0/points", "/robot_0/wheel_odom"),
                    ("bag, no odometry", "/robot_0/points", None),
                    ("bag, 2D scans alone", None, "/robot_0/wheel_odom")):
                start = time.perf_counter()
                scan_bag(bag=bag, points_topic=points, scan_topic="/robot_0/scan",
                         odom_topic=odom, out=tmp / f"{_dir(name)}{k}")
                walls[name].append(time.perf_counter() - start)
        reference = tmp / f"{_dir('scan --mcap')}0"
        scores = {name: _compare(reference, tmp / f"{_dir(name)}0")
                  for name in ("scan", "bag, wheel odometry", "bag, 2D scans alone")}
        # Without odometry the map is in the first pose's frame, not the map frame.
        scores["bag, no odometry"] = _compare(reference, tmp / f"{_dir('bag, no odometry')}0",
                                              same_frame=False)
    base = statistics.median(walls["scan"])
    print(f"house loop, first {sim_s:.0f} s simulated; recording {size_mb:.0f} MB "
          f"({size_mb / sim_s:.2f} MB per simulated second); median of {args.repeats}")
    print(f"{'run':22} {'wall s':>8} {'x scan':>7} {'x real time':>11} {'traj. max cm':>12} "
          f"{'ATE cm':>7} {'cloud mm':>9} {'grid agree':>10}")
    for name, times in walls.items():
        wall = statistics.median(times)
        s = scores.get(name, {})
        print(f"{name:22} {wall:8.1f} {wall / base:7.2f} {sim_s / wall:11.2f} "
              f"{s.get('trajectory_max_cm', float('nan')):12.2f} "
              f"{s.get('ate_cm', float('nan')):7.2f} {s.get('cloud_median_mm', float('nan')):9.2f}"
              f" {s.get('grid_agree', float('nan')):10.3f}")
    print("traj./cloud/grid: against the `scan --mcap` run's own outputs (the recording's "
          "source); ATE against the truth (aligned); the run without odometry maps in its "
          "first pose's frame, so only its ATE compares; the 2D run's cloud is the scan "
          "plane's, its grid of another kind")


if __name__ == "__main__":
    main()
