"""Tables and plots of a Cases sweep (sim.cases): the analogues of the paper's Tables 2-9 and
Figs. 16-18, with the medians and 95 % intervals the paper lacks, and the extended comparison.

Times are in minutes, as in the paper. A mission that did not reach every victim counts at the
time it ended (a lower bound); the tables say how many did.
"""

from __future__ import annotations

import math
import os
import statistics
from pathlib import Path

import numpy as np

from digitize.atomic import atomic_open, write_text
from sim.cases import CASE_NAMES, CASES, case_of

# The paper's Tables 8 and 9 (minutes), to set ours beside.
PAPER_TABLE_8 = {"I": (105.2, 120.6, 90.7), "II": (66.0, 95.2, 85.3), "III": (66.0, 47.5, 34.2),
                 "IV": (73.9, 69.1, 76.5), "V": (20.7, 24.0, 22.7)}


def write_report(rows: list[dict], out: str | os.PathLike, *, main_strategy: str,
                 command: str = "") -> list[Path]:
    """Write out/tables.md and the plots; the paths written."""
    out = Path(out)
    cases = _by_case(rows, main_strategy)
    text = tables(rows, main_strategy=main_strategy, command=command)
    write_text(out / "tables.md", text)
    return [out / "tables.md", *plots(cases, rows, out)]


def _by_case(rows, main_strategy) -> dict[str, list[dict]]:
    cases: dict[str, list[dict]] = {c: [] for c in CASES}
    for r in rows:
        c = case_of(r["robots"], r["collab"], r["strategy"], main_strategy)
        if c:
            cases[c].append(r)
    for c in cases:
        cases[c].sort(key=lambda r: (r["experiment"], r["trial"]))
    return cases


def _mean(values) -> float:
    values = [v for v in values if v is not None]
    return statistics.fmean(values) if values else math.nan


def _ci95(values) -> tuple[float, float]:
    """95 % interval of the mean (Student's t)."""
    from scipy import stats

    values = [v for v in values if v is not None]
    if len(values) < 2:
        return math.nan, math.nan
    m, se = statistics.fmean(values), statistics.stdev(values) / math.sqrt(len(values))
    h = float(stats.t.ppf(0.975, len(values) - 1)) * se
    return m - h, m + h


def _f(v, digits=2) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _table(header: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def tables(rows: list[dict], *, main_strategy: str, command: str = "") -> str:
    cases = _by_case(rows, main_strategy)
    experiments = sorted({r["experiment"] for r in rows})
    n_missions = len(rows)
    short = sum(not r["all_reached"] for r in rows)
    parts = ["# Cases I-V\n",
             f"{n_missions} missions; {rows[0]['fidelity'] if rows else '-'} fidelity on "
             f"{rows[0]['scene'] if rows else '-'}; allocation: {main_strategy}. Times in "
             "minutes of simulated time. "
             f"{short} mission(s) did not reach every victim and count at the time they ended."
             + (f"\n\nMade by `{command}`." if command else "") + "\n"]
    # Table 2: one robot, first experiment, attempt by attempt.
    first = [r for r in cases["I"] if r["experiment"] == experiments[0]] if experiments else []
    if first:
        parts.append(f"\n## Table 2: one robot, experiment {experiments[0]}, time to each "
                     "victim\n\n")
        body = [[str(r["trial"]), _f(r["victim_1_min"]), _f(r["victim_2_min"]),
                 _f(r["max_duration_min"])] for r in first]
        body.append(["Average", _f(_mean(r["victim_1_min"] for r in first)),
                     _f(_mean(r["victim_2_min"] for r in first)),
                     _f(_mean(r["max_duration_min"] for r in first))])
        parts.append(_table(["Attempt", "Victim 1", "Victim 2", "til task's end"], body))
    # Tables 3-7: per case, the averages per experiment.
    for number, (case, members) in enumerate(cases.items(), start=3):
        if not members:
            continue
        robots, collab = CASES[case]
        parts.append(f"\n## Table {number}: Case {case}, {robots} robot(s)"
                     f"{', collaborating' if collab and robots > 1 else ''}"
                     f"{', alone' if not collab else ''} ({CASE_NAMES[case]}), averages\n\n")
        body = []
        for e in experiments:
            mine = [r for r in members if r["experiment"] == e]
            body.append([f"Experiment {e}", _f(_mean(r["victim_1_min"] for r in mine)),
                         _f(_mean(r["victim_2_min"] for r in mine)),
                         _f(_mean(r["max_duration_min"] for r in mine)),
                         f"{sum(r['all_reached'] for r in mine)}/{len(mine)}"])
        parts.append(_table(["", "victim 1", "victim 2", "max duration", "all reached"], body))
    # Table 8: max duration by case and experiment, ours beside the paper's.
    present = [c for c in cases if cases[c]]
    means = {c: [_mean(r["max_duration_min"] for r in cases[c] if r["experiment"] == e)
                 for e in experiments] for c in present}
    parts.append("\n## Table 8: max duration, average by experiment (ours; the paper's in "
                 "brackets)\n\n")
    body = []
    for c in present:
        paper = PAPER_TABLE_8[c]
        body.append([CASE_NAMES[c]] + [
            _f(m) + (f" ({paper[k]:.1f})" if k < len(paper) else "")
            for k, m in enumerate(means[c])])
    parts.append(_table([""] + [f"Exper. {e}" for e in experiments], body))
    # Table 9: maxima and minima of those averages.
    parts.append("\n## Table 9: max and min of the experiment averages (the paper's in "
                 "brackets)\n\n")
    header = [""] + [CASE_NAMES[c] for c in present]
    body = [["Maxima"] + [f"{_f(max(means[c]))} ({max(PAPER_TABLE_8[c]):.1f})"
                          for c in present],
            ["Minima"] + [f"{_f(min(means[c]))} ({min(PAPER_TABLE_8[c]):.1f})"
                          for c in present]]
    parts.append(_table(header, body))
    # What the paper lacks: medians, intervals and speedups on identical situations.
    parts.append("\n## All trials per case: spread and speedups\n\nSpeedup: the median over "
                 "situations of (case's max duration / Case I's), and likewise against the "
                 "same number of robots alone; the ratio of means, as the paper's tables give "
                 "it, in brackets.\n\n")
    body = []
    for c in present:
        d = [r["max_duration_min"] for r in cases[c]]
        lo, hi = _ci95(d)
        vs_one = _speedup(cases["I"], cases[c])
        alone = {"III": "II", "V": "IV"}.get(c)
        vs_alone = _speedup(cases[alone], cases[c]) if alone and cases[alone] else None
        body.append([f"{c} ({CASE_NAMES[c]})", str(len(d)),
                     f"{sum(r['all_reached'] for r in cases[c])}/{len(d)}", _f(_mean(d)),
                     _f(statistics.median(d)), f"{_f(lo)} - {_f(hi)}", _f(min(d)), _f(max(d)),
                     _ratio(vs_one), _ratio(vs_alone)])
    parts.append(_table(["case", "n", "all reached", "mean", "median", "95 % CI of mean",
                         "min", "max", "speedup over I", "over alone"], body))
    parts.append("\nThe paper's speedups of 3WCollab from its Table 8 averages: over OneRobot "
                 f"{_paper_ratio('I', 'V'):.1f}x, over 3NoCollab {_paper_ratio('IV', 'V'):.1f}x."
                 "\n")
    extended = _extended(rows)
    if extended:
        parts.append(extended)
    return "".join(parts)


def _speedup(base: list[dict], lead: list[dict]) -> tuple[float, float] | None:
    paired = {(r["experiment"], r["trial"]): r for r in base}
    ratios = [paired[k]["max_duration_min"] / r["max_duration_min"]
              for r in lead if (k := (r["experiment"], r["trial"])) in paired
              and r["max_duration_min"]]
    if not ratios:
        return None
    return statistics.median(ratios), _mean(r["max_duration_min"] for r in base) / \
        _mean(r["max_duration_min"] for r in lead)


def _ratio(pair) -> str:
    return "-" if pair is None else f"{pair[0]:.2f}x ({pair[1]:.2f}x)"


def _paper_ratio(base: str, lead: str) -> float:
    return statistics.fmean(PAPER_TABLE_8[base]) / statistics.fmean(PAPER_TABLE_8[lead])


def _extended(rows: list[dict]) -> str:
    teams = sorted({(r["strategy"], r["robots"]) for r in rows if r["collab"]})
    strategies = sorted({s for s, _ in teams})
    if len(strategies) < 2 and max((n for _, n in teams), default=0) <= 3:
        return ""
    body = []
    for strategy, robots in teams:
        mine = [r for r in rows if r["collab"] and r["strategy"] == strategy and
                r["robots"] == robots]
        d = [r["max_duration_min"] for r in mine]
        cov = [r["coverage"] for r in mine]
        body.append([strategy, str(robots), str(len(d)),
                     f"{sum(r['all_reached'] for r in mine)}/{len(d)}", _f(_mean(d)),
                     _f(statistics.median(d)), _f(statistics.median(cov), 3)])
    return ("\n## Extended: every strategy and team size (collaborating)\n\n" +
            _table(["strategy", "robots", "n", "all reached", "mean max duration",
                    "median max duration", "median coverage"], body))


# --- Plots ----------------------------------------------------------------------------------

def plots(cases: dict[str, list[dict]], rows: list[dict], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    experiments = sorted({r["experiment"] for r in rows})
    present = [c for c in cases if cases[c]]

    def save(fig, name):
        path = out / name
        with atomic_open(path, "wb") as f:
            fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(path)

    first = [r for r in cases.get("I", []) if experiments and r["experiment"] == experiments[0]]
    if first:   # Fig. 16: one robot, attempt by attempt
        fig, ax = plt.subplots(figsize=(7, 3.5))
        x = np.arange(len(first))
        for k, (key, label) in enumerate((("victim_1_min", "victim 1"),
                                          ("victim_2_min", "victim 2"),
                                          ("max_duration_min", "til task's end"))):
            ax.bar(x + (k - 1) * 0.27, [r[key] or 0 for r in first], 0.27, label=label)
        ax.set_xticks(x, [str(r["trial"]) for r in first])
        ax.set(xlabel="attempt", ylabel="minutes",
               title=f"One robot, experiment {experiments[0]}: time to each victim")
        ax.legend()
        save(fig, "fig16_one_robot.png")
    if present:  # Fig. 17: max duration by experiment
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for c in present:
            ax.plot(experiments, [_mean(r["max_duration_min"] for r in cases[c]
                                        if r["experiment"] == e) for e in experiments],
                    marker="o", label=CASE_NAMES[c])
        ax.set(xlabel="experiment", ylabel="average max duration (min)", xticks=experiments,
               title="Time to reach every victim, by experiment")
        ax.legend()
        save(fig, "fig17_by_experiment.png")
        # Fig. 18: max and min of the experiment averages
        fig, ax = plt.subplots(figsize=(6, 3.5))
        means = [[_mean(r["max_duration_min"] for r in cases[c] if r["experiment"] == e)
                  for e in experiments] for c in present]
        x = np.arange(len(present))
        ax.bar(x - 0.2, [max(m) for m in means], 0.4, label="maxima")
        ax.bar(x + 0.2, [min(m) for m in means], 0.4, label="minima")
        ax.set_xticks(x, [CASE_NAMES[c] for c in present])
        ax.set(ylabel="minutes", title="Max and min of the experiment averages")
        ax.legend()
        save(fig, "fig18_max_min.png")
        # Box plot per case over every trial
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.boxplot([[r["max_duration_min"] for r in cases[c]] for c in present])
        ax.set_xticks(range(1, len(present) + 1), [CASE_NAMES[c] for c in present])
        ax.set(ylabel="max duration (min)", title="Every trial, per case")
        save(fig, "box_cases.png")
    return written
