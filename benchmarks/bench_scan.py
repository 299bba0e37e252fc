"""A whole `scan` run on the default house loop with each ray-cast backend, in the same process.

    .venv/bin/python benchmarks/bench_scan.py [--seconds 60]

Drives the first `--seconds` of simulated time of data/routes/house_loop.yaml (the full loop is
about 275 s) and reports the real-time factor of each backend and their ratio (pybullet is the
baseline).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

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
    args = parser.parse_args()
    scene = load_scene(REPO / "data" / "scenes" / "house.yaml")
    route = _prefix(load_route(REPO / "data" / "routes" / "house_loop.yaml"), args.seconds)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for backend in ("pybullet", "embree"):
            config = SimConfig(raycast=backend)
            results[backend] = run_scan(scene=scene, route=route, config=config,
                                        out=Path(tmp) / backend, seed=0)
    print(f"scan on {scene.name}, first {len(route.waypoints)} waypoints "
          f"({route.length():.1f} m)")
    print("backend | simulated s | wall s | real-time factor | points | vs pybullet")
    base = results["pybullet"]
    for backend, r in results.items():
        print(f"{backend} | {r.sim_time_s:.1f} | {r.wall_time_s:.1f} | "
              f"{r.sim_time_s / r.wall_time_s:.1f}x | {r.points} | "
              f"{base.wall_time_s / r.wall_time_s:.2f}x")


if __name__ == "__main__":
    main()
