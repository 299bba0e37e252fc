"""Missions: how much faster a collaborating team reaches every victim, and how fast it runs.

Quality (fast fidelity, a process pool): for each seed, the default house (the seed changes the
sensor noise and every robot's wheels) and a generated house (the seed changes the layout and
where the victims lie). On each: 3 collaborating robots (greedy, and utility), 3 robots alone
and 1 robot, each until every victim is reached, and 3 collaborating robots of which two lose
their cameras at 3 s (the third must search for both victims); then 3 collaborating (greedy)
and 1 robot again with --explore-all (at most 10 simulated minutes) for coverage and T_90. A
mission that did not reach every victim counts as the slowest in its case's median. Medians, and
per-situation ratios, over the same situations, each speedup with a 95 % bootstrap interval
(situations resampled: how far another set of situations could move it). Against each, the
bound from ground truth: how soon a team (and one robot) that knew where the victims lie could
reach them all at full speed (`sim.evaluation.fastest_possible`), so the speedup over one robot
that any team could show.

Speed: full fidelity with 3 robots on the default house (until every victim is reached, and
3 minutes of exploring), and fast fidelity with 3 and 1, as simulated seconds per wall second
(against real time), with and without writing the outputs; then each run's wall time by phase,
and the speed it would have if sensing and mapping cost nothing (the mission's own logic: driving,
radio, decisions, evaluation).

With --full N: 3 collaborating robots at the full fidelity (KISS-ICP's poses) on N situations of
each kind, for the victims reached, their time, the worst ATE (of any robot, and of the median
mission's worst robot) and contacts. With --sweep FIRST COUNT: 3 collaborating robots on
COUNT more generated houses, for the victims and contacts.
With --teams FIRST COUNT: teams of 1, 2, 3 and 5 robots, the other strategies, three robots
alone and a team that loses a robot at 20 s, on COUNT generated houses, each case's speedup
over one robot on the same houses. With --victims FIRST COUNT: one robot, 3 collaborating and
3 alone on COUNT generated houses, each with every number of victims in --victim-counts
(2 and 4 unless given), for the team's lead as the victims grow in number, and the bound's.
With --radio SEEDS: 3 collaborating robots with the radios' transmit power at each of
--tx-powers, down to none getting through, against 3 alone, on SEEDS situations of each kind.
With --sizes FIRST COUNT: one robot, 3 collaborating and 3 alone on COUNT generated houses,
each at every size of --house-sizes (12x9, 18x12 and 24x15 m unless given), for the team's
lead as the area to search grows, and the bound's. With --mapped SEEDS: the same three on the
default house as drawn and as its robots mapped it (data/scenes/house_map.yaml), and on SEEDS
generated houses and the scenes made of the maps three robots wrote exploring them, SEEDS
seeds each, and on the house's map with victims and starts placed by `mustaksheef scene` for
each seed: scenes made from occupancy maps against the houses they were made of. With --placed
SEEDS: the same three on the house's map with its starts packed in the corner and victims at
least --apart m (5 unless given) from them, placed for each seed, where the team's lead is
weakest.

    python benchmarks/bench_mission.py [--seeds 10] [--workers 2] [--no-speed | --speed-only]
                                       [--full N] [--sweep FIRST COUNT] [--teams FIRST COUNT]
                                       [--victims FIRST COUNT [--victim-counts N ...]]
                                       [--radio SEEDS [--tx-powers DBM ...]]
                                       [--sizes FIRST COUNT [--house-sizes WxD ...]]
                                       [--mapped SEEDS] [--placed SEEDS [--apart M]]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sim.cases import process_pool  # noqa: E402

# case: (robots, collaboration, strategy, robots whose cameras fail at 3 s)
CASES = {"3 collab": (3, True, "greedy", ()), "3 collab utility": (3, True, "utility", ()),
         "3 alone": (3, False, "greedy", ()), "1 robot": (1, True, "greedy", ()),
         "3 collab 2 blind": (3, True, "greedy", (0, 1))}
EXPLORED = ("3 collab", "1 robot")   # also run to exhaustion
# --teams: team sizes, the other strategies and a robot lost at 20 s; each a CASES entry with,
# last, the robots that fail whole at 20 s.
TEAMS = {"1 robot": (*CASES["1 robot"], ()), "2 collab": (2, True, "greedy", (), ()),
         "3 collab": (*CASES["3 collab"], ()), "5 collab": (5, True, "greedy", (), ()),
         "3 collab nearest": (3, True, "nearest", (), ()),
         "3 collab utility": (*CASES["3 collab utility"], ()),
         "3 collab hungarian": (3, True, "hungarian", (), ()),
         "3 collab explore_lite": (3, True, "explore_lite", (), ()),
         "3 alone": (*CASES["3 alone"], ()), "3 collab, 1 lost": (3, True, "greedy", (), (1,))}
HOUSE = Path(__file__).resolve().parents[1] / "data" / "scenes" / "house.yaml"
HOUSE_MAP = HOUSE.with_name("house_map.yaml")   # the default house as its robots mapped it


def _scene(kind: str, seed: int, victims: int | None = None,
           size: tuple[float, float] | None = None):
    """The default house (kind "house"), the default house as its robots mapped it ("mapped"),
    a scene file ("file:PATH"), or generated house `seed` (with `victims` victims, default 2,
    and `size` (width, depth) in metres, default the generator's, about 12 x 9)."""
    from sim.scene import generate_house, load_scene
    if kind == "house":
        return load_scene(HOUSE)
    if kind == "mapped":
        return load_scene(HOUSE_MAP)
    if kind.startswith("file:"):
        return load_scene(kind.removeprefix("file:"))
    width, depth = size if size is not None else (None, None)
    return generate_house(seed, victims=2 if victims is None else victims, width=width,
                          depth=depth)


def run_one(job: tuple) -> dict:
    """One mission. job: (kind, seed, case, explore_all, fidelity[, minutes[, victims[,
    tx_dbm[, size]]]]); tx_dbm, the radios' transmit power (default: `RadioConfig`'s); size,
    a generated house's (width, depth)."""
    kind, seed, case, explore_all, fidelity = job[:5]
    minutes = job[5] if len(job) > 5 else 30
    victims = job[6] if len(job) > 6 else None
    tx_dbm = job[7] if len(job) > 7 else None
    size = job[8] if len(job) > 8 else None
    from sim.config import RadioConfig, SimConfig
    from sim.mission import Failure, MissionConfig, run_mission

    robots, collab, strategy, blind, lost = TEAMS[case] if case in TEAMS else (*CASES[case], ())
    failures = [Failure(robot=k, at_s=3.0, what="camera") for k in blind] + \
        [Failure(robot=k, at_s=20.0) for k in lost]
    mission = MissionConfig(robots=robots, collab=collab, strategy=strategy, fidelity=fidelity,
                            seed=seed, max_minutes=minutes, explore_all=explore_all,
                            failures=failures)
    sim = SimConfig() if tx_dbm is None else SimConfig(radio=RadioConfig(tx_power_dbm=tx_dbm))
    with tempfile.TemporaryDirectory() as out:
        s = run_mission(scene=_scene(kind, seed, victims, size), mission=mission, sim=sim,
                        out=out).summary
    return {"kind": kind, "seed": seed, "case": case, "explore_all": explore_all,
            "tx_dbm": tx_dbm, "sent": s["messages"]["sent"],
            "delivered": s["messages"]["delivered"],
            "victims": len(s["victims"]),
            "max_duration_s": s["max_duration_s"], "t90_s": s["t90_s"],
            "coverage": s["coverage"], "overlap_rate": s["overlap_rate"],
            "ended_because": s["ended_because"], "contacts": s["robot_contacts"],
            "sim_time_s": s["sim_time_s"], "wall_time_s": s["wall_time_s"],
            "loop_factor": s["real_time_factor"], "phases": s["wall_time_by_phase_s"],
            "ate_m": max(s["ate_rmse_m"]) if s.get("ate_rmse_m") else None,
            "all_reached": s["max_duration_s"] is not None}


def bounds(job: tuple) -> dict:
    """Ground truth's fastest possible times for one situation: 3 robots and 1 robot.
    job: (kind, seed[, victims[, size]])."""
    kind, seed, victims, size = (*job, None, None)[:4]
    from sim.config import SimConfig
    from sim.evaluation import fastest_possible
    from sim.mission import start_poses

    scene, robot = _scene(kind, seed, victims, size), SimConfig().robot
    starts = start_poses(scene, 3, radius=robot.radius, seed=seed)
    team, one = fastest_possible(scene, starts, radius=robot.radius, speed=robot.max_speed)
    return {"kind": kind, "seed": seed, "victims": len(scene.victims), "team": team,
            "one": one}


def median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else float("nan")


def median_or_slower(values):
    """The median with None (never reached) as infinitely slow."""
    values = [math.inf if v is None else v for v in values]
    return statistics.median(values) if values else float("nan")


def speedup_ci(other: list[float], lead: list[float]) -> tuple[tuple, tuple]:
    """95 % percentile-bootstrap intervals, over situations (paired: `other[i]` and `lead[i]`
    are one situation's times), of the median of per-situation ratios and of the ratio of
    medians. Seeded: the same runs give the same intervals."""
    import numpy as np
    from scipy import stats

    other, lead = np.asarray(other, float), np.asarray(lead, float)
    if len(lead) < 2:
        return (math.nan, math.nan), (math.nan, math.nan)

    def ratio_of_medians(o, t, axis=-1):
        return np.median(o, axis=axis) / np.median(t, axis=axis)

    opts = dict(method="percentile", n_resamples=4000)
    per = stats.bootstrap((other / lead,), np.median, random_state=np.random.default_rng(0),
                          **opts).confidence_interval
    of = stats.bootstrap((other, lead), ratio_of_medians, paired=True,
                         random_state=np.random.default_rng(0), **opts).confidence_interval
    return (float(per.low), float(per.high)), (float(of.low), float(of.high))


def machine_reference() -> tuple[float, float]:
    """Seconds this machine takes for a fixed pure-Python loop and a fixed numpy workload (the
    best of 3 each): what the mission's speed scales with, so runs on different days (or a
    loaded machine) can be told apart from changes to the code."""
    import numpy as np

    def python_loop():
        total = 0.0
        for i in range(2_000_000):
            total += (i % 7) * 0.5
        return total

    def numpy_work():   # what the mission's numpy does most: sort, arithmetic, gather
        rng = np.random.default_rng(0)
        a, index = rng.random(1_000_000), rng.integers(0, 1_000_000, 1_000_000)
        for _ in range(5):
            np.sort(a)
            (a * 1.5 + 0.25)[index]
        return a

    best = []
    for work in (python_loop, numpy_work):
        times = []
        for _ in range(3):
            start = time.perf_counter()
            work()
            times.append(time.perf_counter() - start)
        best.append(min(times))
    return best[0], best[1]


def speed() -> None:
    from sim.mission import PHASES

    py, npy = machine_reference()
    print(f"Machine reference (lower is faster; the mission's speed scales with it): a fixed "
          f"Python loop {py:.3f} s, a fixed numpy workload {npy:.3f} s\n")
    print("Speed on the default house (simulated s per wall s, against real time): the whole "
          "run, and without writing the outputs (merge_maps, PCD, pictures)")
    print(f"{'fidelity':<9} {'robots':>6} {'run':>14} {'sim s':>7} {'wall s':>7} "
          f"{'x real time':>12} {'without outputs':>16}")
    runs = []
    # Full fidelity until both victims are reached (the demo's mission), and for 3 simulated
    # minutes of exploring, where the maps grow larger.
    for fidelity, case, explore in (("full", "3 collab", False), ("full", "3 collab", True),
                                    ("fast", "3 collab", True), ("fast", "1 robot", True)):
        start = time.perf_counter()
        r = run_one(("house", 0, case, explore, fidelity, 3.0 if explore else 30))  # 3 min
        wall = time.perf_counter() - start
        run = "explore 3 min" if explore else "to the victims"
        print(f"{fidelity:<9} {CASES[case][0]:>6} {run:>14} {r['sim_time_s']:>7.1f} "
              f"{wall:>7.1f} {r['sim_time_s'] / wall:>12.2f} {r['loop_factor']:>16.2f}")
        runs.append((fidelity, CASES[case][0], run, r))
    print("\nWhere the wall time goes (share of the run, `wall_time_by_phase_s`), and how fast "
          "the run would be if\nsensing and mapping cost nothing: the bound that the mission's "
          "own logic sets")
    print(f"{'fidelity':<9} {'robots':>6} {'run':>14} " +
          " ".join(f"{p:>8}" for p in PHASES) + f" {'bound x':>8}")
    for fidelity, robots, run, r in runs:
        phases = r["phases"]
        total = sum(phases.values())
        logic = total - phases["sense"] - phases["map"]
        print(f"{fidelity:<9} {robots:>6} {run:>14} " +
              " ".join(f"{phases[p] / total:>8.0%}" for p in PHASES) +
              f" {r['sim_time_s'] / logic:>8.1f}")
    print()


def run_all(jobs: list[tuple], workers: int) -> tuple[list[dict], float]:
    """`run_one` of every job on a pool of `workers`: the rows, in job order, and the wall
    seconds they took."""
    start = time.perf_counter()
    with process_pool(workers) as pool:
        rows = list(pool.map(run_one, jobs))
    return rows, time.perf_counter() - start


def quality(seeds: int, workers: int) -> None:
    jobs = [(kind, seed, case, explore_all, "fast", 10 if explore_all else 30)
            for kind in ("house", "generated") for seed in range(seeds)
            for case in CASES for explore_all in (False, True)
            if not explore_all or case in EXPLORED]
    rows, wall = run_all(jobs, workers)
    print(f"{len(rows)} missions in {wall:.0f} s with {workers} workers (fast fidelity)\n")
    best = {(b["kind"], b["seed"]): b for b in map(bounds, sorted({j[:2] for j in jobs}))}
    for kind in ("house", "generated", "both"):
        mine = [r for r in rows if kind == "both" or r["kind"] == kind]
        label = {"house": "default house", "generated": "generated houses",
                 "both": "all"}[kind]
        print(f"== {label}: {seeds * (2 if kind == 'both' else 1)} situations ==")
        print(f"{'case':<17} {'all victims':>11} {'median max duration':>20} "
              f"{'median T90':>11} {'coverage min/median':>20} {'overlap':>8} {'contacts':>9}")
        search = {c: {(r["kind"], r["seed"]): r for r in mine
                      if r["case"] == c and not r["explore_all"]} for c in CASES}
        explore = {c: {(r["kind"], r["seed"]): r for r in mine
                       if r["case"] == c and r["explore_all"]} for c in CASES}
        for c in CASES:
            s, e = list(search[c].values()), list(explore[c].values())
            covs = [r["coverage"] for r in e] or [float("nan")]
            # A mission that did not reach every victim counts as the slowest.
            print(f"{c:<17} {sum(r['all_reached'] for r in s):>5}/{len(s):<5} "
                  f"{median_or_slower(r['max_duration_s'] for r in s):>18.1f} s "
                  f"{median(r['t90_s'] for r in e):>9.1f} s "
                  f"{min(covs):>9.3f}/{median(covs):.3f} "
                  f"{median(r['overlap_rate'] for r in e):>8.2f} "
                  f"{sum(r['contacts'] for r in s + e):>9}")
        # Speedups on identical situations: per situation, then the median.
        for lead, other in (("3 collab", "1 robot"), ("3 collab", "3 alone"),
                            ("3 collab utility", "1 robot"), ("3 collab utility", "3 alone")):
            both = [k for k in search[lead]
                    if search[lead][k]["all_reached"] and search[other][k]["all_reached"]]
            per = [search[other][k]["max_duration_s"] / search[lead][k]["max_duration_s"]
                   for k in both]
            (p_lo, p_hi), (m_lo, m_hi) = speedup_ci(
                [search[other][k]["max_duration_s"] for k in both],
                [search[lead][k]["max_duration_s"] for k in both])
            t90 = [explore[other][k]["t90_s"] / explore[lead][k]["t90_s"]
                   for k in explore[lead]
                   if explore[lead][k]["t90_s"] and k in explore[other] and
                   explore[other][k]["t90_s"]]
            ratio_of_medians = median(r["max_duration_s"] for r in search[other].values()) / \
                median(r["max_duration_s"] for r in search[lead].values())
            t90_text = f"; T90 {median(t90):.2f}x (n={len(t90)})" if t90 else ""
            print(f"speedup of {lead} over {other}: median of per-situation ratios "
                  f"{median(per):.2f}x [{p_lo:.2f}-{p_hi:.2f}] (ratio of medians "
                  f"{ratio_of_medians:.2f}x [{m_lo:.2f}-{m_hi:.2f}], n={len(per)}){t90_text}")
        # The bound: no team can beat ground truth's straight drive to the victims.
        bound = {k: b for k, b in best.items() if kind == "both" or k[0] == kind}
        alone = search["1 robot"]
        room = [alone[k]["max_duration_s"] / b["team"] for k, b in bound.items()
                if alone[k]["all_reached"]]
        gap = [search["3 collab"][k]["max_duration_s"] / b["team"] for k, b in bound.items()
               if search["3 collab"][k]["all_reached"]]
        print(f"fastest possible (ground truth, straight to the victims): 3 robots median "
              f"{median(b['team'] for b in bound.values()):.1f} s, 1 robot "
              f"{median(b['one'] for b in bound.values()):.1f} s; the most any team could lead "
              f"our 1 robot by: median {median(room):.2f}x per situation, >= 3x in "
              f"{sum(r >= 3 for r in room)}/{len(room)}; 3 collab takes {median(gap):.2f}x "
              "the bound")
        for c in EXPLORED:
            runs = [r for r in mine if r["explore_all"] and r["case"] == c]
            stops = [r["ended_because"] for r in runs]
            print(f"{c} to exhaustion ended: " +
                  ", ".join(f"{s} x{stops.count(s)}" for s in sorted(set(stops))) +
                  f"; median {median(r['sim_time_s'] for r in runs):.0f} s simulated")
        print()


def full(seeds: int, workers: int) -> None:
    """The full fidelity's own quality: 3 collaborating robots, KISS-ICP's poses, the 3D
    LiDAR, on `seeds` situations of each kind (the quality runs above are at the fast one)."""
    jobs = [(kind, seed, "3 collab", False, "full", 8)
            for kind in ("house", "generated") for seed in range(seeds)]
    rows, wall = run_all(jobs, workers)
    print(f"Full fidelity, 3 collab: {len(rows)} missions in {wall:.0f} s "
          f"with {workers} workers (their real-time factors are with {workers} at once)")
    print(f"{'situations':<17} {'all victims':>11} {'median max duration':>20} "
          f"{'worst ATE':>10} {'median worst ATE':>17} {'contacts':>9} "
          f"{'median x real time':>19}")
    for kind in ("house", "generated", "both"):
        mine = [r for r in rows if kind == "both" or r["kind"] == kind]
        print(f"{kind:<17} {sum(r['all_reached'] for r in mine):>5}/{len(mine):<5} "
              f"{median(r['max_duration_s'] for r in mine):>18.1f} s "
              f"{max(r['ate_m'] for r in mine) * 100:>7.2f} cm "
              f"{median(r['ate_m'] for r in mine) * 100:>14.2f} cm "
              f"{sum(r['contacts'] for r in mine):>9} "
              f"{median(r['loop_factor'] for r in mine):>19.2f}")
    print()


def sweep(first: int, count: int, workers: int) -> None:
    """3 collaborating robots (greedy, fast fidelity) on `count` generated houses from seed
    `first` on: every victim reached, and no contact, beyond the situations above."""
    jobs = [("generated", seed, "3 collab", False, "fast", 30)
            for seed in range(first, first + count)]
    rows, wall = run_all(jobs, workers)
    print(f"Sweep, 3 collab on generated houses {first}-{first + count - 1}: {len(rows)} "
          f"missions in {wall:.0f} s with {workers} workers")
    unreached = [r["seed"] for r in rows if not r["all_reached"]]
    touched = [(r["seed"], r["contacts"]) for r in rows if r["contacts"]]
    print(f"all victims {len(rows) - len(unreached)}/{len(rows)} (not: {unreached or 'none'}), "
          f"median max duration {median_or_slower([r['max_duration_s'] for r in rows]):.1f} s, "
          f"contact steps {sum(c for _, c in touched)} (house, steps: {touched or 'none'})")
    print()


def teams(first: int, count: int, workers: int) -> None:
    """Every TEAMS case on `count` generated houses from seed `first` on (fast fidelity, until
    every victim is reached): how the time falls with the team's size, the other strategies,
    and a team that loses a robot at 20 s, with each case's speedup over one robot on the
    same houses."""
    jobs = [("generated", seed, case, False, "fast", 30)
            for seed in range(first, first + count) for case in TEAMS]
    rows, wall = run_all(jobs, workers)
    print(f"Teams on generated houses {first}-{first + count - 1}: {len(rows)} missions in "
          f"{wall:.0f} s with {workers} workers (fast fidelity)")
    print(f"{'case':<22} {'all victims':>11} {'median max duration':>20} {'slowest':>8} "
          f"{'over 1 robot':>13} {'contacts':>9}")
    one = {r["seed"]: r for r in rows if r["case"] == "1 robot"}
    for case in TEAMS:
        mine = [r for r in rows if r["case"] == case]
        times = [r["max_duration_s"] for r in mine]
        per = [one[r["seed"]]["max_duration_s"] / r["max_duration_s"] for r in mine
               if r["all_reached"] and one[r["seed"]]["all_reached"]]
        print(f"{case:<22} {sum(r['all_reached'] for r in mine):>5}/{len(mine):<5} "
              f"{median_or_slower(times):>18.1f} s "
              f"{max((math.inf if t is None else t for t in times), default=math.nan):>6.1f} s "
              f"{median(per):>12.2f}x {sum(r['contacts'] for r in mine):>9}")
    print()


def radio(seeds: int, powers: list[float], workers: int) -> None:
    """3 collaborating robots with the radios' transmit power at each of `powers` (dBm), and 3
    alone, on `seeds` situations of each kind (fast fidelity, until every victim is reached):
    how the team's lead falls as fewer messages get through, down to none, where it should
    drive as three robots alone."""
    powers = list(dict.fromkeys(powers))   # each once: its rows are found by their power
    situations = [(kind, seed) for kind in ("house", "generated") for seed in range(seeds)]
    jobs = [(kind, seed, "3 alone", False, "fast", 30) for kind, seed in situations] + \
        [(kind, seed, "3 collab", False, "fast", 30, None, tx)
         for tx in powers for kind, seed in situations]
    rows, wall = run_all(jobs, workers)
    print(f"Radio: {len(rows)} missions in {wall:.0f} s with {workers} workers (fast fidelity, "
          f"{len(situations)} situations: default house and generated houses 0-{seeds - 1})")
    print(f"{'case':<24} {'delivered':>10} {'all victims':>11} {'median max duration':>20} "
          f"{'over 3 alone':>13} {'same as alone':>14} {'contacts':>9}")
    alone = [r for r in rows if r["tx_dbm"] is None]
    for tx in [None, *powers]:
        mine = [r for r in rows if r["tx_dbm"] == tx]
        sent = sum(r["sent"] for r in mine)
        share = f"{sum(r['delivered'] for r in mine) / sent:.1%}" if sent else "-"
        case = "3 alone" if tx is None else f"3 collab, {tx:g} dBm"
        same = sum(r["max_duration_s"] == a["max_duration_s"] for r, a in zip(mine, alone,
                                                                                strict=True))
        print(f"{case:<24} {share:>10} {sum(r['all_reached'] for r in mine):>5}/{len(mine):<5} "
              f"{median_or_slower([r['max_duration_s'] for r in mine]):>18.1f} s "
              f"{_lead(alone, mine):>13} {same:>8}/{len(mine):<5} "
              f"{sum(r['contacts'] for r in mine):>9}")
    print()


VICTIM_CASES = ("1 robot", "3 collab", "3 alone")


def _lead(other: list[dict], team: list[dict]) -> str:
    """The team's lead over `other` (the same houses, in order): the ratio of the medians,
    then the median per house of the houses where both reached every victim."""
    per = [o["max_duration_s"] / t["max_duration_s"] for o, t in zip(other, team, strict=True)
           if o["all_reached"] and t["all_reached"]]
    ratio = median_or_slower([r["max_duration_s"] for r in other]) / \
        median_or_slower([r["max_duration_s"] for r in team])
    return f"{ratio:.2f}x, {median(per):.2f}x"


def victim_counts(first: int, count: int, counts: list[int], workers: int) -> None:
    """One robot, 3 collaborating and 3 alone (fast fidelity, until every victim is reached)
    on `count` generated houses from seed `first` on, each house once with each number of
    victims in `counts` (`generate_house(seed, victims=n)`; a house with no room for them is
    left out, and said): how the team's lead moves with the victims, against the bound."""
    groups = [(str(n), [("generated", seed, n, None) for seed in range(first, first + count)])
              for n in counts]
    _lead_table(f"Victims on generated houses {first}-{first + count - 1}", "victims", groups,
                workers)


def house_sizes(first: int, count: int, sizes: list[tuple[float, float]],
                workers: int) -> None:
    """One robot, 3 collaborating and 3 alone (fast fidelity, until every victim is reached)
    on `count` generated houses from seed `first` on, each house once at each (width, depth)
    of `sizes` (`generate_house(seed, width=, depth=)`: its rooms drawn as at its own size,
    each larger): how the team's lead moves with the area to search, against the bound."""
    groups = [(f"{w:g} x {d:g}", [("generated", seed, None, (w, d))
                                  for seed in range(first, first + count)])
              for w, d in sizes]
    _lead_table(f"House sizes, generated houses {first}-{first + count - 1}", "size (m)",
                groups, workers)


def mapped(seeds: int, workers: int) -> None:
    """One robot, 3 collaborating and 3 alone (fast fidelity, until every victim is reached)
    on houses as drawn and as their robots mapped them, `seeds` seeds each: the default house
    (data/scenes/house.yaml) and data/scenes/house_map.yaml, whose walls are a robot-made
    map's cells; generated houses 0 to `seeds` - 1 and scenes made of the map.yaml that three
    robots (fast fidelity) wrote exploring each without its victims, with the house's
    victims and starts; and the default house's map with victims and starts placed by
    `mustaksheef scene` (`_placed_on_map`). Whether a scene made from a map searches as its
    house does."""
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        with process_pool(workers) as pool:
            scenes = list(pool.map(_mapped_house, range(seeds), [folder] * seeds))
        print(f"Generated houses 0-{seeds - 1} mapped by 3 robots exploring them in "
              f"{time.perf_counter() - start:.0f} s with {workers} workers")
        placed = [_placed_on_map(seed, folder) for seed in range(seeds)]
        groups = [("house", [("house", seed, None, None) for seed in range(seeds)]),
                  ("its map", [("mapped", seed, None, None) for seed in range(seeds)]),
                  ("its map, placed", [(f"file:{path}", seed, None, None)
                                       for seed, path in enumerate(placed)]),
                  ("generated", [("generated", seed, None, None) for seed in range(seeds)]),
                  ("their maps", [(f"file:{path}", seed, None, None)
                                  for seed, path in enumerate(scenes)])]
        _lead_table("Houses as drawn and as their robots mapped them", "scenes", groups,
                    workers)


def placed(seeds: int, apart: float, workers: int) -> None:
    """One robot, 3 collaborating and 3 alone (fast fidelity, until every victim is reached)
    on the default house's map with its 3 starts packed in the corner and 2 victims at least
    `apart` m from them, placed for seeds 0 to `seeds` - 1 (`_placed_on_map`): the team sets
    out from one corner, through the same doorways."""
    with tempfile.TemporaryDirectory() as folder:
        scenes = [_placed_on_map(seed, folder, apart=apart) for seed in range(seeds)]
        _lead_table(f"The house's map, starts in its corner, victims {apart:g} m from them",
                    "scenes", [(f"placed, {apart:g} m", [(f"file:{path}", seed, None, None)
                                                        for seed, path in enumerate(scenes)])],
                    workers)


def _placed_on_map(seed: int, folder: str, *, apart: float = 2.0) -> str:
    """The scene file, in `folder`, that `mustaksheef scene --map data/maps/house.yaml --seed
    SEED --apart APART` writes: the default house's map with 3 start poses from the map's
    origin (the house's corner) and 2 victims placed for `seed`, `apart` m from them."""
    from sim.authoring import map_scene, write_scene

    path = Path(folder) / f"placed_{apart:g}_{seed}.yaml"
    write_scene(path, map_scene(HOUSE.parents[1] / "maps" / "house.yaml", path, seed=seed,
                                apart=apart))
    return str(path)


def _mapped_house(seed: int, folder: str) -> str:
    """Generated house `seed` as its robots mapped it: the scene file, in `folder`, of the map
    three robots made exploring it without its victims, with the house's victims and starts."""
    import yaml

    from sim.mission import MissionConfig, run_mission
    house = _scene("generated", seed)
    out = Path(folder) / f"explore_{seed}"
    run_mission(scene=house.model_copy(update={"victims": []}), out=out, mission=MissionConfig(
        robots=3, fidelity="fast", explore_all=True, seed=seed))
    scene = Path(folder) / f"mapped_{seed}.yaml"
    scene.write_text(yaml.safe_dump({
        "name": f"generated {seed}, mapped", "map": f"{out.name}/map.yaml",
        "wall_height": house.wall_height, "victims": [v.model_dump() for v in house.victims],
        "access_point": list(house.access_point), "robots": [list(r) for r in house.robots]}))
    return str(scene)


def _lead_table(title: str, label: str, groups: list[tuple[str, list[tuple]]],
                workers: int) -> None:
    """VICTIM_CASES on each group's houses ((kind, seed, victims, size); one whose scene
    cannot be made, a generated house with no room for its victims, is left out, and said):
    all victims reached, the medians, the team's lead over one robot and over three alone,
    and the bound's lead over one robot (its time against the ground truth's fastest
    possible team)."""
    from sim.errors import SceneError

    places, left_out = [], []
    for name, houses in groups:
        for kind, seed, n, size in houses:
            try:
                _scene(kind, seed, n, size)
            except SceneError:
                left_out.append((name, seed))
                continue
            places.append((name, kind, seed, n, size))
    jobs = [(kind, seed, case, False, "fast", 30, n, None, size)
            for _, kind, seed, n, size in places for case in VICTIM_CASES]
    rows, wall = run_all(jobs, workers)
    with process_pool(workers) as pool:
        best = list(pool.map(bounds, [(kind, seed, n, size)
                                      for _, kind, seed, n, size in places]))
    print(f"{title}: {len(rows)} missions in {wall:.0f} s with {workers} workers (fast "
          f"fidelity); left out, no room ({label}, house): {left_out or 'none'}")
    width = max(9, len(label), *(len(name) for name, _ in groups))
    print(f"{label:>{width}} {'houses':>6} {'all victims: 1, team, alone':>28} "
          f"{'median: 1 robot':>16} {'team':>7} {'alone':>7} {'team over 1':>12} "
          f"{'team over alone':>16} {'bound over 1':>13} {'contacts':>9}")
    cases = len(VICTIM_CASES)
    for name, _ in groups:
        at = [k for k, place in enumerate(places) if place[0] == name]
        if not at:
            continue
        by = {c: [rows[k * cases + i] for k in at] for i, c in enumerate(VICTIM_CASES)}
        times = {c: [r["max_duration_s"] for r in by[c]] for c in VICTIM_CASES}
        room = [r["max_duration_s"] / best[k]["team"]
                for k, r in zip(at, by["1 robot"], strict=True)
                if r["all_reached"]]
        reached = ", ".join(str(sum(r["all_reached"] for r in by[c])) for c in VICTIM_CASES)
        print(f"{name:>{width}} {len(at):>6} {reached:>28} "
              f"{median_or_slower(times['1 robot']):>14.1f} s "
              f"{median_or_slower(times['3 collab']):>5.1f} s "
              f"{median_or_slower(times['3 alone']):>5.1f} s "
              f"{_lead(by['1 robot'], by['3 collab']):>12} "
              f"{_lead(by['3 alone'], by['3 collab']):>16} {median(room):>12.2f}x "
              f"{sum(r['contacts'] for rs in by.values() for r in rs):>9}")
    print()


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def _distance(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a distance in metres: {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a distance of 0 m or more, got {text!r}")
    return value


def _size(text: str) -> tuple[float, float]:
    """WIDTHxDEPTH in metres, as `generate_house` takes them (each at least 6)."""
    try:
        width, depth = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not WIDTHxDEPTH in metres: {text!r}") from None
    if not (math.isfinite(width) and math.isfinite(depth) and width >= 6 and depth >= 6):
        raise argparse.ArgumentTypeError(f"width and depth must be at least 6 m, got {text!r}")
    return width, depth


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=_count, default=10,
                        help="per scene kind: 10 gives 20 situations (0: none)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-speed", action="store_true")
    parser.add_argument("--speed-only", action="store_true")
    parser.add_argument("--full", type=_count, default=0, metavar="SEEDS",
                        help="also run 3 collaborating robots at the full fidelity on SEEDS "
                        "situations of each kind")
    parser.add_argument("--sweep", type=_count, nargs=2, metavar=("FIRST", "COUNT"),
                        help="also run 3 collaborating robots on COUNT generated houses from "
                        "seed FIRST on")
    parser.add_argument("--teams", type=_count, nargs=2, metavar=("FIRST", "COUNT"),
                        help="also run teams of 1-5 robots, the other strategies and a robot "
                        "lost at 20 s on COUNT generated houses from seed FIRST on")
    parser.add_argument("--victims", type=_count, nargs=2, metavar=("FIRST", "COUNT"),
                        help="also run 1 robot, 3 collaborating and 3 alone on COUNT "
                        "generated houses from seed FIRST on, each with every number of "
                        "victims in --victim-counts")
    parser.add_argument("--victim-counts", type=_count, nargs="+", default=[2, 4],
                        metavar="N", help="for --victims (default: 2 4)")
    parser.add_argument("--radio", type=_count, default=0, metavar="SEEDS",
                        help="also run 3 collaborating robots with weaker radios (--tx-powers) "
                        "and 3 alone on SEEDS situations of each kind")
    parser.add_argument("--tx-powers", type=float, nargs="+",
                        default=[20.0, 0.0, -10.0, -20.0, -30.0, -40.0, -60.0], metavar="DBM",
                        help="for --radio (default: 20, RadioConfig's, then 0 -10 -20 -30 -40, "
                        "and -60, at which no message gets through)")
    parser.add_argument("--mapped", type=_count, default=0, metavar="SEEDS",
                        help="also run 1 robot, 3 collaborating and 3 alone on the default "
                        "house and on SEEDS generated houses, each as drawn and as its robots "
                        "mapped it, SEEDS seeds each")
    parser.add_argument("--placed", type=_count, default=0, metavar="SEEDS",
                        help="also run 1 robot, 3 collaborating and 3 alone on the house's map "
                        "with its starts in the corner and victims --apart m from them, placed "
                        "for SEEDS seeds")
    parser.add_argument("--apart", type=_distance, default=5.0, metavar="M",
                        help="for --placed (default: 5)")
    parser.add_argument("--sizes", type=_count, nargs=2, metavar=("FIRST", "COUNT"),
                        help="also run 1 robot, 3 collaborating and 3 alone on COUNT generated "
                        "houses from seed FIRST on, each at every size of --house-sizes")
    parser.add_argument("--house-sizes", type=_size, nargs="+",
                        default=[(12.0, 9.0), (18.0, 12.0), (24.0, 15.0)], metavar="WxD",
                        help="for --sizes (default: 12x9, about the generator's own, 18x12 "
                        "and 24x15)")
    args = parser.parse_args()
    if not args.no_speed:
        speed()
    if args.full:
        full(args.full, args.workers)
    if args.sweep:
        sweep(*args.sweep, args.workers)
    if args.teams:
        teams(*args.teams, args.workers)
    if args.victims:
        victim_counts(*args.victims, args.victim_counts, args.workers)
    if args.radio:
        radio(args.radio, args.tx_powers, args.workers)
    if args.mapped:
        mapped(args.mapped, args.workers)
    if args.placed:
        placed(args.placed, args.apart, args.workers)
    if args.sizes:
        house_sizes(*args.sizes, args.house_sizes, args.workers)
    if not args.speed_only and args.seeds > 0:
        quality(args.seeds, args.workers)


if __name__ == "__main__":
    main()
