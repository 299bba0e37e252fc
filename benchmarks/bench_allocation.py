"""Allocation: solve time, quality against the optimum, point-in-polygon throughput.

    .venv/bin/python benchmarks/bench_allocation.py [--quick]

1. Solve time of `allocate(strategy="greedy")` on random instances (robots x frontiers), with
   the `hungarian` strategy on the same instances; the curve's log-log slope.
   Targets: 3 x 200 <= 5 ms, 20 x 2,000 <= 100 ms, 100 x 10,000 <= 2 s.
2. Quality: on random instances, greedy's summed utility (sum of t = f_cost V / d over the
   robots) against the optimum of that same sum (scipy's linear_sum_assignment on -t).
   Target: >= 0.9 on average, never below 0.5.
3. points_in_polygon against a plain vectorized even-odd test (all points x all edges) in the
   same run. Target: >= 10 million point tests per second.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from allocation import Frontier, RobotState, allocate, points_in_polygon  # noqa: E402
from allocation.frontiers import FREE  # noqa: E402

RES = 0.05


def instance(rng, robots: int, tasks: int, side: float = 15.0):
    """A free square of `side` metres with random frontier goals, values and robot states."""
    n = int(side / RES)
    grid = np.full((n, n), FREE, dtype=np.int8)
    goals = rng.uniform(0.1, side - 0.1, (tasks, 2))
    frontiers = [Frontier(i, np.array([[int(g[1] / RES), int(g[0] / RES)]]), tuple(g),
                          tuple(g), float(v))
                 for i, (g, v) in enumerate(zip(goals, rng.uniform(0.5, 10, tasks),
                                                strict=True))]
    states = [RobotState(k, tuple(rng.uniform(0.1, side - 0.1, 2)),
                         battery=float(rng.uniform(0.3, 1)), link=float(rng.uniform(0.2, 1)))
              for k in range(robots)]
    return grid, states, frontiers


def _time(fn, repeats: int) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def solve_times(quick: bool) -> None:
    sizes = [(3, 200), (10, 1000), (20, 2000), (50, 5000), (100, 10000)]
    targets = {(3, 200): 0.005, (20, 2000): 0.1, (100, 10000): 2.0}
    print("Solve time (median), greedy vs hungarian on the same instances")
    print("robots x frontiers | greedy | hungarian | greedy/hungarian | target")
    xs, ys = [], []
    rng = np.random.default_rng(0)
    for r, t in sizes:
        grid, robots, fronts = instance(rng, r, t)
        reps = 3 if (quick or r * t > 100_000) else 15
        kw = dict(resolution=RES, origin=(0, 0), frontiers=fronts)
        tg = _time(lambda: allocate(grid, robots, strategy="greedy", **kw), reps)  # noqa: B023
        th = _time(lambda: allocate(grid, robots, strategy="hungarian", **kw), reps)  # noqa: B023
        xs.append(np.log(r * t))
        ys.append(np.log(tg))
        target = targets.get((r, t))
        mark = "-" if target is None else f"<= {target * 1e3:g} ms " + \
            ("met" if tg <= target else "MISSED")
        print(f"{r} x {t} | {tg * 1e3:.1f} ms | {th * 1e3:.1f} ms | {tg / th:.2f} | {mark}")
    slope = np.polyfit(xs, ys, 1)[0]
    print(f"log-log slope of greedy time against robots x frontiers: {slope:.2f}")


def quality(quick: bool) -> None:
    rng = np.random.default_rng(1)
    ratios = []
    for _ in range(60 if quick else 300):
        r = int(rng.integers(2, 11))
        t = int(rng.integers(r, 60))
        grid, robots, fronts = instance(rng, r, t, side=12.0)
        a = allocate(grid, robots, strategy="greedy", resolution=RES, origin=(0, 0),
                     frontiers=fronts)
        # The same t scores the allocator used, for every pair, and their optimum.
        goals = np.array([f.goal for f in fronts])
        pos = np.array([rb.position for rb in robots])
        d = np.maximum(np.linalg.norm(pos[:, None] - goals[None], axis=2), RES)
        from allocation.cost import CostWeights, cost_matrix
        f, feasible = cost_matrix(robots, d, d, weights=CostWeights())
        score = np.where(feasible, f * np.array([x.value for x in fronts])[None] / d, 0)
        rows, cols = linear_sum_assignment(-score)
        best = score[rows, cols].sum()
        got = sum(a.scores.values())
        ratios.append(got / best if best > 0 else 1.0)
    ratios = np.array(ratios)
    print(f"Quality on {len(ratios)} random instances (2-10 robots, up to 60 frontiers): "
          f"greedy / optimum of summed utility: mean {ratios.mean():.3f}, median "
          f"{np.median(ratios):.3f}, min {ratios.min():.3f}")


def naive_even_odd(points, polygon):
    """All points against all edges at once: the plain vectorized baseline."""
    x, y = points[:, :1], points[:, 1:]
    a, b = polygon, np.roll(polygon, -1, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = ((a[:, 1] > y) != (b[:, 1] > y)) & \
            (x < a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1]))
    return np.bitwise_xor.reduce(cross, axis=1)


def pip(quick: bool) -> None:
    rng = np.random.default_rng(2)
    n = 2_000_000 if quick else 10_000_000
    print(f"points_in_polygon, {n / 1e6:g} M points, median of 5")
    print("polygon | ours | plain vectorized | ratio")
    for m in (12, 60):
        angles = np.sort(rng.uniform(0, 2 * np.pi, m))
        radii = rng.uniform(0.4, 1.0, m)
        poly = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
        points = rng.uniform(-1, 1, (n, 2))
        t_ours = _time(lambda: points_in_polygon(points, poly), 5)  # noqa: B023
        chunk = points[:200_000]
        t_naive = _time(lambda: naive_even_odd(chunk, poly), 5) * (n / len(chunk))  # noqa: B023
        assert np.array_equal(points_in_polygon(chunk, poly), naive_even_odd(chunk, poly))
        print(f"{m} vertices | {n / t_ours / 1e6:.1f} M points/s | "
              f"{n / t_naive / 1e6:.1f} M points/s | {t_naive / t_ours:.1f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    solve_times(args.quick)
    print()
    quality(args.quick)
    print()
    pip(args.quick)


if __name__ == "__main__":
    main()
