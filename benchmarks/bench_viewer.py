"""The web viewer with a real browser (headless Chromium through Selenium) connected.

    .venv/bin/python benchmarks/bench_viewer.py [--repeats 5]

1. Update latency: the server replaces a 200k-point cloud, then asks the page for a render; the
   page answers after it has taken the cloud (messages arrive in order). Against a render
   request alone, in the same session: the difference is what the cloud costs to reach the page.
2. A 1M-point cloud still loads: the same, once, and the render is not blank.
3. Live slowdown: a fast-fidelity mission (3 robots exploring the default house for 2 simulated
   minutes) with the live viewer, with
   the page open, and both, against the same mission without either (target: at most 10 %
   slower).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

REPO = Path(__file__).resolve().parent.parent


_DRIVER = shutil.which("chromedriver")


def _browser(url: str):
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = shutil.which("chromium")
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                "--window-size=1280,800", "--enable-unsafe-swiftshader"):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(_DRIVER), options=options)
    driver.get(url)
    return driver


def _client(server, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        clients = list(server.get_clients().values())
        if clients:
            return clients[0]
        time.sleep(0.2)
    raise RuntimeError("the page never connected")


def _timed_render(client) -> tuple[float, np.ndarray]:
    start = time.perf_counter()
    image = client.get_render(height=240, width=320, timeout=120)
    return time.perf_counter() - start, image


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--split-cores", action="store_true",
                        help="the browser on core 1, this process on core 0: as if the page "
                             "were on another machine (Linux, 2+ cores)")
    args = parser.parse_args()
    if args.split_cores:
        global _DRIVER
        wrapper = Path(tempfile.mkdtemp()) / "chromedriver"
        wrapper.write_text(f"#!/bin/sh\nexec taskset -c 1 {_DRIVER} \"$@\"\n")
        wrapper.chmod(0o755)
        _DRIVER = str(wrapper)
        os.sched_setaffinity(0, {0})
    from viewer import LiveView, start_server

    rng = np.random.default_rng(0)
    server, url = start_server(port=8123)
    driver = _browser(url)
    try:
        client = _client(server)
        _timed_render(client)                                   # warm up
        alone = [_timed_render(client)[0] for _ in range(args.repeats)]
        with_cloud = []
        for _ in range(args.repeats):
            points = rng.uniform([-10, -10, 0], [10, 10, 2], (200_000, 3)).astype(np.float32)
            server.scene.add_point_cloud("/bench", points=points, colors=(200, 80, 30),
                                         point_size=0.02, precision="float32")
            with_cloud.append(_timed_render(client)[0])
        big = rng.uniform([-10, -10, 0], [10, 10, 2], (1_000_000, 3)).astype(np.float32)
        server.scene.add_point_cloud("/bench", points=big, colors=(30, 80, 200),
                                     point_size=0.02, precision="float32")
        million_s, image = _timed_render(client)
    finally:
        driver.quit()
        server.stop()
    a, c = statistics.median(alone), statistics.median(with_cloud)
    print(f"{'what':<34} {'median s':>9} {'vs render alone':>16}")
    print(f"{'render request alone':<34} {a:>9.3f} {1.0:>15.2f}x")
    print(f"{'200k-point cloud, then render':<34} {c:>9.3f} {c / a:>15.2f}x")
    print(f"{'1M-point cloud, then render':<34} {million_s:>9.3f} {million_s / a:>15.2f}x")
    print(f"200k cloud reaches the page in {c - a:.3f} s (median of {args.repeats}); "
          f"1M render not blank: {bool(image.std() > 5)}")
    print()
    slowdown(LiveView, start_server)


def slowdown(LiveView, start_server) -> None:
    from sim.config import SimConfig
    from sim.mission import MissionConfig, run_mission
    from sim.scene import load_scene

    scene = load_scene(REPO / "data" / "scenes" / "house.yaml")
    # Long enough (2 simulated minutes of exploring) that the page's own start-up does not
    # dominate; the page is given a few seconds to settle before the mission starts.
    mission = MissionConfig(robots=3, fidelity="fast", seed=0, explore_all=True, max_minutes=2)
    walls = {}
    # (live view, page open): the page is a headless Chromium on this machine's 2 cores,
    # drawing with software WebGL, so it competes with the mission; a user's browser would
    # draw on a GPU, or on another machine.
    variants = {"without viewer": (False, False), "live view, no page": (True, False),
                "page open, no live view": (False, True), "live view and page": (True, True)}
    for _ in range(3):                       # alternated, against drift
        for name, (live, page) in variants.items():
            watch = driver = server = None
            if live or page:
                server, url = start_server(port=8124)
            if page:
                driver = _browser(url)
                _client(server)
                time.sleep(5.0)
            if live:
                watch = LiveView(server, mission.robots)
            try:
                with tempfile.TemporaryDirectory() as out:
                    start = time.perf_counter()
                    s = run_mission(scene=scene, mission=mission, sim=SimConfig(), out=out,
                                    watch=watch).summary
                    walls.setdefault(name, []).append(time.perf_counter() - start)
            finally:
                if driver is not None:
                    driver.quit()
                if server is not None:
                    server.stop()
            if watch is not None:
                print(f"  {name}: {watch.updates} updates ({watch.map_updates} with maps), "
                      f"{watch.seconds:.2f} s in the hook")
    base = statistics.median(walls["without viewer"])
    print(f"{'mission (fast, 3 robots)':<26} {'sim s':>6} {'median wall s':>14} "
          f"{'vs without':>11}")
    for name, w in walls.items():
        m = statistics.median(w)
        print(f"{name:<26} {s['sim_time_s']:>6.1f} {m:>14.2f} {m / base:>10.2f}x")


if __name__ == "__main__":
    main()
