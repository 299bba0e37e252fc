"""A whole `scan` run on the default house loop with each ray-cast backend, in the same process.

    .venv/bin/python benchmarks/bench_scan.py [--seconds 60] [--repeats 1]

Drives the first `--seconds` of simulated time of data/routes/house_loop.yaml (the full loop is
about 275 s) and reports the real-time factor of each backend and their ratio (pybullet is the
baseline). A third row runs the embree backend with ICP stopping at KISS-ICP's own 1e-4 (ours
until 2026-12-18's sixteenth session; `OdometryConfig.convergence`), and a fourth writes every
return, without the static cut and its grid of the 2D scans (`--cloud every-return`; scan.pcd
until 2026-12-25). With --repeats, the rows take turns and each wall time is the median of its
runs.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from digitize.odometry import OdometryConfig  # noqa: E402
from sim.config import SimConfig  # noqa: E402
from sim.route import Route, load_route  # noqa: E402
from sim.scan import run_scan  # noqa: E402
from sim.scene import load_scene  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def _prefix(route: Route, seconds: float) -> Route:
    """The part of the route the robot covers in about `seconds` (turns included roughly)."""
    keep, length = [route.waypoints[0]], 0.0
    for a, b in zip(route.waypoints[:-1], route.waypoints[1:], strict=True):
        length += ((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5
        keep.append(b)
        if length / route.speed * 1.25 >= seconds:
            break
    return route.model_copy(update={"waypoints": keep})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    scene = load_scene(REPO / "data" / "scenes" / "house.yaml")
    route = _prefix(load_route(REPO / "data" / "routes" / "house_loop.yaml"), args.seconds)
    rows = {"pybullet": ("pybullet", OdometryConfig(), "static"),
            "embree": ("embree", OdometryConfig(), "static"),
            "embree, ICP to 1e-4": ("embree", OdometryConfig(convergence=1e-4), "static"),
            "embree, every return": ("embree", OdometryConfig(), "every-return")}
    walls = {name: [] for name in rows}
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            for name, (backend, odometry, cloud) in rows.items():
                r = run_scan(scene=scene, route=route, config=SimConfig(raycast=backend),
                             odometry=odometry, cloud=cloud,
                             out=Path(tmp) / f"{k}_{backend}_{odometry.convergence}_{cloud}",
                             seed=0)
                walls[name].append(r.wall_time_s)
                results[name] = r
    print(f"scan on {scene.name}, first {len(route.waypoints)} waypoints "
          f"({route.length():.1f} m), median of {args.repeats} run(s) each")
    print("run | simulated s | wall s | real-time factor | points | ATE cm | vs pybullet")
    base = statistics.median(walls["pybullet"])
    for name, r in results.items():
        wall = statistics.median(walls[name])
        print(f"{name} | {r.sim_time_s:.1f} | {wall:.1f} | {r.sim_time_s / wall:.1f}x | "
              f"{r.points} | {100 * r.metrics['ate_rmse_m']:.2f} | {base / wall:.2f}x")


if __name__ == "__main__":
    main()
