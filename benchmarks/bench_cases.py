"""The paper's Cases table as a sweep: 3 experiments x 10 trials x 5 cases = 150 missions at the
fast fidelity on the default house, in a local process pool, against one process.

    .venv/bin/python benchmarks/bench_cases.py [--experiments 3] [--trials 10] [--workers 2]
        [--serial 20] [--out out/cases]

Runs the whole sweep with `--workers` processes (target: 150 missions in <= 10 minutes here),
writes its trials.csv, tables.md and plots into --out, then runs the first `--serial` of the
same missions in one process as the baseline, and prints missions per minute for both.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sim.cases import Situation, plan, run_sweep  # noqa: E402
from sim.cases_report import write_report  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=3)
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--serial", type=int, default=20)
    parser.add_argument("--out", type=Path, default=REPO / "out" / "cases")
    args = parser.parse_args()
    situation = Situation(scene=str(REPO / "data" / "scenes" / "house.yaml"))
    jobs = plan(experiments=args.experiments, trials=args.trials)
    if args.out.exists():
        shutil.rmtree(args.out)   # a fresh sweep, not a resumed one
    start = time.perf_counter()
    rows = run_sweep(jobs, situation, args.out, workers=args.workers)
    pool_s = time.perf_counter() - start
    write_report(rows, args.out, main_strategy="greedy",
                 command=" ".join(["python benchmarks/bench_cases.py", *sys.argv[1:]]))
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        run_sweep(jobs[:args.serial], situation, tmp, workers=1)
        serial_s = time.perf_counter() - start
    reached = sum(r["all_reached"] for r in rows)
    print(f"{len(rows)} missions ({reached} reached every victim), fast fidelity, default house")
    print(f"{'run':<22} {'missions':>8} {'wall s':>8} {'missions/min':>13} {'vs 1 process':>13}")
    serial_rate = args.serial / serial_s * 60
    for name, n, wall in ((f"pool, {args.workers} workers", len(rows), pool_s),
                          ("1 process", args.serial, serial_s)):
        rate = n / wall * 60
        print(f"{name:<22} {n:>8} {wall:>8.1f} {rate:>13.1f} {rate / serial_rate:>12.2f}x")
    print(f"target: 150 missions in <= 600 s; tables and plots in {args.out}")


if __name__ == "__main__":
    main()
