"""LiDAR ray-casting speed on the default house, against raw PyBullet in the same run.

    .venv/bin/python benchmarks/bench_lidar.py [--repeats 15] [--poses 6]

1. Overhead of our LiDAR module (pybullet backend: ray building, batching, result parsing,
   noise, intensity) over bare `rayTestBatch` called with the same rays, prepared beforehand.
   Target: under 25 %.
2. The embree backend on the same sweeps, as a ratio against the pybullet backend.
3. Frames per second of each sensor (2D RPLiDAR, 3D multi-beam) with each backend.

Medians over repeats, because machines here are shared and noisy.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from digitize.trajectory import PoseHistory  # noqa: E402
from sim.config import Lidar2DConfig, Lidar3DConfig, RobotConfig, SimConfig  # noqa: E402
from sim.lidar import SpinningLidar  # noqa: E402
from sim.raycast import BATCH, make_caster  # noqa: E402
from sim.route import load_route  # noqa: E402
from sim.scene import load_scene  # noqa: E402
from sim.world import World, connect, ray_mask  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def _median_times(fns, repeats: int) -> list[float]:
    """Median wall time of each function; they take turns, so noise hits all of them alike."""
    times = [[] for _ in fns]
    for _ in range(repeats):
        for fn, out in zip(fns, times, strict=True):
            start = time.perf_counter()
            fn()
            out.append(time.perf_counter() - start)
    return [statistics.median(t) for t in times]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--poses", type=int, default=6)
    args = parser.parse_args()

    scene = load_scene(REPO / "data" / "scenes" / "house.yaml")
    route = load_route(REPO / "data" / "routes" / "house_loop.yaml")
    threads = SimConfig().threads
    world = World(connect(), scene)
    world.add_robot(route.start_pose(), RobotConfig())
    casters = {b: make_caster(world, b, threads=threads) for b in ("pybullet", "embree")}
    sensors = [SpinningLidar.rplidar(Lidar2DConfig()), SpinningLidar.multibeam(Lidar3DConfig())]
    # Robot poses spread along the route, standing still during each sweep.
    stops = np.asarray(route.waypoints)[np.linspace(0, len(route.waypoints) - 1,
                                                    args.poses).astype(int)]
    histories = []
    for x, y in stops:
        h = PoseHistory()
        h.append(-1.0, (x, y, 0.4))
        h.append(1.0, (x, y, 0.4))
        histories.append(h)

    rows, per_second = [], []
    for sensor in sensors:
        rays = [sensor.rays(0.0, h)[:2] for h in histories]
        n_rays = sum(len(o) for o, _ in rays)
        # Bare rayTestBatch on the same rays, prepared beforehand (not timed) as contiguous
        # arrays: PyBullet reads those faster than lists, so this is its fastest form.
        batches = [(np.ascontiguousarray(o[i:i + BATCH]),
                    np.ascontiguousarray((o + d * sensor.max_range)[i:i + BATCH]))
                   for o, d in rays for i in range(0, len(o), BATCH)]
        mask = ray_mask(0)

        def raw(batches=batches, mask=mask):
            for origins, targets in batches:
                world.client.rayTestBatch(origins, targets, numThreads=threads,
                                          collisionFilterMask=mask)

        def ours(backend, sensor=sensor):
            def run():
                rng = np.random.default_rng(0)
                for h in histories:
                    sensor.sweep(0.0, h, casters[backend], robot=0, rng=rng)
            return run

        # Embree's worker threads stay busy a moment after a cast; time it apart from the two
        # PyBullet runs so that it does not slow them down.
        t_raw, t_pb = _median_times([raw, ours("pybullet")], args.repeats)
        (t_em,) = _median_times([ours("embree")], args.repeats)
        sweeps = len(histories)
        rows.append((sensor.name, sensor.rays_per_sweep, n_rays / t_raw, n_rays / t_pb,
                     t_pb / t_raw - 1, n_rays / t_em, t_pb / t_em, sweeps / t_pb, sweeps / t_em,
                     1 / sensor.period))
        per_second.append((t_raw / sweeps / sensor.period, t_pb / sweeps / sensor.period,
                           t_em / sweeps / sensor.period, n_rays / sweeps / sensor.period))

    header = ("sensor", "rays/sweep", "raw rayTestBatch", "ours pybullet", "overhead",
              "ours embree", "embree/pybullet", "frames/s pybullet", "frames/s embree",
              "sensor Hz")
    print(f"LiDAR ray casting on {scene.name}, {args.poses} poses, median of {args.repeats}, "
          f"{threads} threads")
    print(" | ".join(header))
    for name, per, raw_rate, pb_rate, overhead, em_rate, speedup, fps_pb, fps_em, hz in rows:
        print(" | ".join([name, f"{per}", f"{raw_rate / 1e6:.3f} M rays/s",
                          f"{pb_rate / 1e6:.3f} M rays/s", f"{overhead:+.1%}",
                          f"{em_rate / 1e6:.2f} M rays/s", f"{speedup:.1f}x",
                          f"{fps_pb:.1f}", f"{fps_em:.1f}", f"{hz:g}"]))
    # One simulated second of the dual LiDAR: both sensors at their own rates.
    raw_s, pb_s, em_s, rays_s = (sum(col) for col in zip(*per_second, strict=True))
    print(" | ".join(["dual, 1 s simulated", f"{rays_s:.0f}",
                      f"{rays_s / raw_s / 1e6:.3f} M rays/s",
                      f"{rays_s / pb_s / 1e6:.3f} M rays/s", f"{pb_s / raw_s - 1:+.1%}",
                      f"{rays_s / em_s / 1e6:.2f} M rays/s", f"{pb_s / em_s:.1f}x",
                      f"{1 / pb_s:.2f}x real time", f"{1 / em_s:.2f}x real time", "-"]))


if __name__ == "__main__":
    main()
