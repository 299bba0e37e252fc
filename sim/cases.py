"""The paper's experiments (its section 4): Cases I-V over experiments and trials, on identical
situations, run in a local process pool or on a Ray cluster, resumable.

Case I is one robot; II and IV are two and three robots alone (no collaboration); III and V two
and three collaborating. Every case of one experiment and trial runs on the same situation: the
trial's seed places the victims (and, for generated houses, makes the house) and seeds the
noise. Experiments use disjoint seeds. With more strategies or robots than the paper's, the
extended sweep adds collaborating teams of 1..max_robots for every strategy.

Each finished mission is appended to trials.csv as one row, so a sweep that was stopped resumes
where it was when run again with the same arguments.
"""

from __future__ import annotations

import csv
import io
import logging
import os
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from sim.errors import ConfigError, check_seed

log = logging.getLogger(__name__)

# Case: (robots, collaboration). Case I's lone robot plans with the strategy like a team would.
CASES = {"I": (1, True), "II": (2, False), "III": (2, True), "IV": (3, False), "V": (3, True)}
CASE_NAMES = {"I": "OneRobot", "II": "2NoCollab", "III": "2WCollab", "IV": "3NoCollab",
              "V": "3WCollab"}
SEEDS_PER_EXPERIMENT = 1000


@dataclass(frozen=True)
class Job:
    """One mission of a sweep; `case` is its paper case (I-V), "" for the extended sweep."""

    case: str
    robots: int
    collab: bool
    strategy: str
    experiment: int      # from 1
    trial: int           # from 1
    seed: int

    @property
    def key(self) -> tuple:
        return (self.robots, self.collab, self.strategy, self.experiment, self.trial, self.seed)


@dataclass(frozen=True)
class Situation:
    """Where the missions run: a scene file with the victims placed by each seed, or a
    generated house per seed; at what fidelity, for how long, with which cost weights."""

    scene: str | None = None          # path; None: generated houses
    fidelity: str = "fast"
    max_minutes: float = 30.0
    weights: tuple[float, float, float, float] | None = None   # None: the mission's defaults
    uneven: bool = False              # robots of unequal means (`uneven_team`)

    @property
    def label(self) -> str:
        return self.scene if self.scene is not None else "generated"


def case_of(robots: int, collab: bool, strategy: str, main_strategy: str) -> str:
    """The paper's case of a team (I-V), or "" for the extended sweep's other teams."""
    for name, (n, c) in CASES.items():
        if (robots, collab, strategy) == (n, c, main_strategy):
            return name
    return ""


def plan(*, experiments: int, trials: int, strategies: Iterable[str] = ("greedy",),
         max_robots: int = 3) -> list[Job]:
    """Cases I-V with the first strategy, then (with more strategies or robots) collaborating
    teams of 1..max_robots with every strategy; each (team, seed) once."""
    from allocation import STRATEGIES

    strategies = list(strategies)
    if experiments < 1 or trials < 1:
        raise ConfigError("--experiments and --trials must be at least 1")
    if trials >= SEEDS_PER_EXPERIMENT:
        raise ConfigError(f"--trials: at most {SEEDS_PER_EXPERIMENT - 1}")
    if not strategies:
        raise ConfigError("--strategies: give at least one")
    for s in strategies:
        if s not in STRATEGIES:
            raise ConfigError(f"--strategies: {s!r} is not one of {', '.join(STRATEGIES)}")
    from sim.world import MAX_ROBOTS

    if not 1 <= max_robots <= MAX_ROBOTS:   # found before any mission runs, not at robot 31
        raise ConfigError(f"--max-robots must be 1-{MAX_ROBOTS}")
    teams = [(robots, collab, strategies[0]) for robots, collab in CASES.values()]
    teams += [(n, True, s) for s in strategies for n in range(1, max_robots + 1)]
    jobs, seen = [], set()
    for e in range(1, experiments + 1):
        for t in range(1, trials + 1):
            for robots, collab, strategy in teams:
                job = Job(case_of(robots, collab, strategy, strategies[0]), robots, collab,
                          strategy, e, t, e * SEEDS_PER_EXPERIMENT + t)
                if job.key not in seen:
                    seen.add(job.key)
                    jobs.append(job)
    return jobs


COLUMNS = [f.name for f in fields(Job)] + [
    "victim_1_min", "victim_2_min", "max_duration_min", "all_reached", "coverage", "t90_min",
    "path_length_m", "ended_because", "sim_time_s", "wall_time_s", "fidelity", "scene"]


def run_job(job: Job, situation: Situation) -> dict:
    """Run one mission; its row for trials.csv. Times in minutes; a victim not reached counts
    at the time the mission ended (and all_reached says so)."""
    from sim.config import SimConfig
    from sim.mission import MissionConfig, run_mission

    scene = scene_for(situation, job.seed)
    batteries, failures = uneven_team(job.robots, job.seed) if situation.uneven else (None, [])
    mission = MissionConfig(robots=job.robots, collab=job.collab, strategy=job.strategy,
                            fidelity=situation.fidelity, seed=job.seed,
                            max_minutes=situation.max_minutes,
                            weights=situation.weights or MissionConfig().weights,
                            start_battery=batteries, failures=failures)
    with tempfile.TemporaryDirectory(prefix="mustaksheef-case-") as out:
        s = run_mission(scene=scene, mission=mission, sim=SimConfig(), out=out).summary
    end = s["sim_time_s"]
    times = [(v["time_s"] if v["time_s"] is not None else end) / 60 for v in s["victims"]]
    times += [None] * (2 - len(times))
    return {**asdict(job), "victim_1_min": _round(times[0]), "victim_2_min": _round(times[1]),
            "max_duration_min": _round((s["max_duration_s"] or end) / 60),
            "all_reached": s["max_duration_s"] is not None, "coverage": s["coverage"],
            "t90_min": _round(s["t90_s"] / 60) if s["t90_s"] is not None else None,
            "path_length_m": round(sum(s["path_length_m"]), 2),
            "ended_because": s["ended_because"], "sim_time_s": s["sim_time_s"],
            "wall_time_s": s["wall_time_s"], "fidelity": situation.fidelity,
            "scene": situation.label}


def _round(v):
    return None if v is None else round(float(v), 4)


def uneven_team(robots: int, seed: int) -> tuple[list[float], list]:
    """Robots that differ in what the cost function weighs: each starts with a little charge
    left above the reserve (from seconds to minutes of work), and one in two teams has a robot
    whose camera is out from the start (Disp^All)."""
    import numpy as np

    from sim.config import BatteryConfig
    from sim.mission import Failure

    rng = np.random.default_rng([check_seed(seed), 11])
    reserve = BatteryConfig().reserve
    batteries = [round(float(b), 4) for b in reserve + rng.uniform(0.002, 0.03, robots)]
    failures = [Failure(robot=int(rng.integers(robots)), at_s=0.0, what="camera")] \
        if robots > 1 and rng.random() < 0.5 else []
    return batteries, failures


def scene_for(situation: Situation, seed: int):
    from sim.generator import place_victims
    from sim.scene import generate_house, load_scene

    if situation.scene is None:
        return generate_house(seed)
    return place_victims(load_scene(situation.scene), seed)


# --- The sweep ----------------------------------------------------------------------------

def run_sweep(jobs: list[Job], situation: Situation, out: str | os.PathLike, *,
              workers: int | None = None, ray_address: str | None = None, use_ray: bool = False,
              progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Run every job not yet in out/trials.csv, appending each row as it finishes; all rows.

    progress(done, total) after each mission (missions already done count as done).
    """
    from digitize.atomic import ensure_output_dir

    out = ensure_output_dir(out)
    path = out / "trials.csv"
    rows = read_trials(path)
    for row in rows:
        if (row["fidelity"], row["scene"]) != (situation.fidelity, situation.label):
            raise ConfigError(f"{path}: holds missions at {row['fidelity']} fidelity on "
                              f"{row['scene']}; this sweep is {situation.fidelity} on "
                              f"{situation.label} (use another --out)")
    done = {_key(row) for row in rows}
    todo = [j for j in jobs if j.key not in done]
    total = len(jobs)
    finished = total - len(todo)
    if progress is not None:
        progress(finished, total)
    log.info("sweep: %d missions, %d already in %s", total, finished, path)
    execute = _on_ray if use_ray else _on_pool
    with open(path, "a", newline="") as f:
        if f.tell() == 0:
            _write_line(f, COLUMNS)
        for row in execute(todo, situation, workers=workers, address=ray_address):
            _write_line(f, [row[c] for c in COLUMNS])
            rows.append(_typed(row))
            finished += 1
            if progress is not None:
                progress(finished, total)
    wanted = {j.key for j in jobs}
    return [r for r in rows if _key(r) in wanted]


def _write_line(f, values) -> None:
    """One whole line per write, flushed: a stopped sweep leaves whole rows (or a tail that
    `read_trials` drops)."""
    buffer = io.StringIO()
    csv.writer(buffer).writerow(["" if v is None else v for v in values])
    f.write(buffer.getvalue())
    f.flush()
    os.fsync(f.fileno())


def process_pool(workers: int | None):
    """A `ProcessPoolExecutor` of `workers` processes (None: one a core), started by a fork
    server where the platform has one. Forked from this process, a worker would inherit every
    lock that another thread (a library's thread pool) held at that moment, and could hang on
    it; Python 3.12 warns of that, and 3.14 makes the fork server Linux's default. A script
    that starts a sweep needs `if __name__ == "__main__":`, as with any start but a fork."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else None
    return ProcessPoolExecutor(max_workers=workers,
                               mp_context=multiprocessing.get_context(method))


def _on_pool(jobs: list[Job], situation: Situation, *, workers, address):
    from concurrent.futures import as_completed

    if not jobs:
        return
    workers = workers or os.cpu_count() or 1
    with process_pool(min(workers, len(jobs))) as pool:
        futures = [pool.submit(run_job, job, situation) for job in jobs]
        for future in as_completed(futures):
            yield future.result()


def _on_ray(jobs: list[Job], situation: Situation, *, workers, address):
    """Each mission a Ray task on the cluster at `address` (None: a local Ray instance)."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--ray needs Ray: pip install 'mustaksheef[cluster]'") from None
    if not jobs:
        return
    started_here = not ray.is_initialized()
    if started_here:
        options = {"address": address} if address else {"num_cpus": workers or os.cpu_count()}
        ray.init(**options, include_dashboard=False, log_to_driver=False,
                 ignore_reinit_error=True)
    try:
        task = ray.remote(num_cpus=1)(run_job)
        pending = [task.remote(job, situation) for job in jobs]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if started_here:
            ray.shutdown()


# --- trials.csv -----------------------------------------------------------------------------

def read_trials(path: str | os.PathLike) -> list[dict]:
    """The rows of a trials.csv, typed; a last line cut short by a stop is dropped."""
    from digitize.atomic import write_text

    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]   # the unfinished last row
        write_text(path, text)
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is not None and reader.fieldnames != COLUMNS:
        raise ConfigError(f"{path}: not a trials.csv of this version (columns differ)")
    return [_typed(row) for row in reader]


_INTS = {"robots", "experiment", "trial", "seed"}
_BOOLS = {"collab", "all_reached"}
_TEXT = {"case", "strategy", "ended_because", "fidelity", "scene"}


def _typed(row: dict) -> dict:
    out = {}
    for k, v in row.items():
        if k in _TEXT or v is None:
            out[k] = v
        elif isinstance(v, str) and v == "":
            out[k] = None
        elif k in _BOOLS:
            out[k] = v if isinstance(v, bool) else v == "True"
        elif k in _INTS:
            out[k] = int(v)
        else:
            out[k] = float(v)
    return out


def _key(row: dict) -> tuple:
    return (row["robots"], row["collab"], row["strategy"], row["experiment"], row["trial"],
            row["seed"])
