"""Cases I-V sweeps (sim.cases), their report (sim.cases_report) and the weight tuning
(sim.tuning), on a small room at the fast fidelity."""

import math
import multiprocessing
import os
import shutil
import struct
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.cases import CASES, Situation, case_of, plan, process_pool, read_trials, run_sweep
from sim.cases_report import write_report
from sim.errors import ConfigError
from sim.generator import place_victims
from sim.scene import Victim, load_scene
from sim.tuning import project_to_simplex, tune_weights
from tests.helpers import HOUSE, box_room, write_yaml
from tests.test_cli_scan import _fails_cleanly, mustaksheef


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    scene = box_room(7, 4, robots=[(1.0, 1.0, 0.0), (1.0, 2.0, 0.0), (1.0, 3.0, 0.0)],
                     victims=[Victim(position=(5.0, 1.0)), Victim(position=(5.0, 3.0))])
    path = tmp_path_factory.mktemp("room") / "room.yaml"
    return str(write_yaml(path, scene.model_dump(mode="json")))


@pytest.fixture(scope="module")
def sweep(room, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    jobs = plan(experiments=2, trials=1)
    rows = run_sweep(jobs, Situation(scene=room), out, workers=2)
    return jobs, rows, out


def test_every_case_runs_on_the_same_situation_and_experiments_do_not_share_seeds():
    jobs = plan(experiments=3, trials=10)
    assert len(jobs) == 3 * 10 * 5
    by_trial = {}
    for j in jobs:
        by_trial.setdefault((j.experiment, j.trial), set()).add(j.seed)
    assert all(len(seeds) == 1 for seeds in by_trial.values())
    seeds = [next(iter(s)) for s in by_trial.values()]
    assert len(set(seeds)) == len(seeds)
    assert sorted(j.case for j in jobs[:5]) == sorted(CASES)
    assert all(j.case == case_of(j.robots, j.collab, j.strategy, "greedy") for j in jobs)
    # The extended sweep adds teams, never a mission twice.
    more = plan(experiments=1, trials=2, strategies=["greedy", "utility"], max_robots=4)
    assert len({j.key for j in more}) == len(more) == 2 * (5 + 1 + 4)
    assert {j.case for j in more if j.strategy == "utility"} == {""}
    with pytest.raises(ConfigError, match="--strategies: 'best' is not one of"):
        plan(experiments=1, trials=1, strategies=["best"])
    # 31 robots had been found only when the sweep reached them, missions later.
    with pytest.raises(ConfigError, match="--max-robots must be 1-30"):
        plan(experiments=1, trials=1, max_robots=31)


def test_victims_are_placed_by_the_seed_in_open_reachable_floor():
    house = load_scene(HOUSE)
    a, b, again = (place_victims(house, s) for s in (1, 2, 1))
    assert [v.position for v in a.victims] == [v.position for v in again.victims]
    assert [v.position for v in a.victims] != [v.position for v in b.victims]
    assert len(a.victims) == len(house.victims)
    for scene in (a, b):
        for v in scene.victims:
            assert all(math.dist(v.position, p[:2]) >= 2.0 for p in scene.robots)


def test_a_sweep_writes_one_row_per_mission_with_times_in_minutes(sweep):
    jobs, rows, out = sweep
    assert len(rows) == len(jobs) == 10
    stored = read_trials(out / "trials.csv")
    assert sorted(r["seed"] for r in stored) == sorted(j.seed for j in jobs)
    for r in rows:
        assert r["all_reached"] and r["ended_because"] == "all_victims_reached"
        assert r["max_duration_min"] == pytest.approx(max(r["victim_1_min"],
                                                          r["victim_2_min"]))
        assert r["max_duration_min"] * 60 <= r["sim_time_s"] + 0.1


def test_a_stopped_sweep_resumes_and_runs_only_what_is_missing(sweep, room):
    jobs, rows, out = sweep
    path = out / "trials.csv"
    whole = path.read_text()
    path.write_text(whole[:-30])           # stopped while writing the last row
    progress = []
    again = run_sweep(jobs, Situation(scene=room), out, workers=1,
                      progress=lambda done, total: progress.append((done, total)))
    assert progress[0] == (9, 10) and progress[-1] == (10, 10)
    assert len(read_trials(path)) == 10 and path.read_text().count("\n") == 11
    key = ("seed", "robots", "collab")
    strip = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in again]
    assert sorted(strip, key=lambda r: tuple(r[k] for k in key)) == sorted(
        [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows],
        key=lambda r: tuple(r[k] for k in key))
    with pytest.raises(ConfigError, match="holds missions at fast fidelity"):
        run_sweep(jobs, Situation(scene=None), out)


@pytest.fixture
def ray_tmpdir(monkeypatch):
    """Ray keeps each session's logs and sockets in RAY_TMPDIR (/tmp/ray, kept, when unset): a
    folder of its own, removed after, and short, as pytest's are not (a socket's path must
    stay within the 107 bytes Unix allows)."""
    folder = tempfile.mkdtemp(prefix="ray")
    monkeypatch.setenv("RAY_TMPDIR", folder)
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


@pytest.mark.skipif("forkserver" not in multiprocessing.get_all_start_methods(),
                    reason="no fork server on this platform")
def test_sweep_workers_are_not_forked_from_the_process_that_starts_them():
    # A fork copies whatever lock another thread of this process held at that moment (on
    # Python 3.13 this suite's sweeps warned of it); a fork server's workers are its
    # children, not ours.
    with process_pool(1) as pool:
        assert pool.submit(os.getppid).result() != os.getpid()


def test_the_pool_and_ray_give_the_same_numbers(sweep, room, tmp_path, ray_tmpdir):
    pytest.importorskip("ray", reason="Ray is not installed (pip install mustaksheef[cluster])")
    jobs, rows, _ = sweep
    wanted = jobs[:3]
    on_ray = run_sweep(wanted, Situation(scene=room), tmp_path, workers=2, use_ray=True)

    def numbers(rs):
        return sorted(({k: v for k, v in r.items() if k != "wall_time_s"} for r in rs),
                      key=lambda r: (r["seed"], r["robots"], r["collab"]))
    mine = [r for r in rows if (r["robots"], r["collab"], r["strategy"], r["experiment"],
                                r["trial"], r["seed"]) in {j.key for j in wanted}]
    assert numbers(on_ray) == numbers(mine)
    assert any(Path(ray_tmpdir).iterdir())       # Ray did use the folder it was given


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_the_report_has_the_papers_tables_and_plots(sweep, tmp_path):
    import cv2

    _, rows, _ = sweep
    files = write_report(rows, tmp_path, main_strategy="greedy")
    text = (tmp_path / "tables.md").read_text()
    for title in ["Table 2", "Table 3: Case I", "Table 7: Case V", "Table 8", "Table 9",
                  "95 % CI", "(105.2)"]:
        assert title in text, title
    case_v = [r for r in rows if (r["robots"], r["collab"]) == (3, True)]
    mean_v = np.mean([r["max_duration_min"] for r in case_v if r["experiment"] == 1])
    assert f"| 3WCollab | {mean_v:.2f} (20.7) | " in text
    names = {p.name for p in files}
    assert {"fig16_one_robot.png", "fig17_by_experiment.png", "fig18_max_min.png",
            "box_cases.png"} <= names
    for p in files[1:]:
        w, h = _png_size(p)
        image = cv2.imread(str(p))
        assert w > 300 and h > 200 and image.std() > 10   # drawn, not blank


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=4, max_size=4))
def test_projection_onto_the_simplex_is_the_nearest_point_on_it(v):
    p = project_to_simplex(np.array(v))[0]
    assert p.min() >= 0 and p.sum() == pytest.approx(1.0)
    # No point of a fine grid on the simplex is nearer.
    rng = np.random.default_rng(0)
    others = rng.dirichlet(np.ones(4), 400)
    assert np.linalg.norm(p - v) <= np.linalg.norm(others - v, axis=1).min() + 1e-9


def test_the_swarm_never_does_worse_on_its_training_seeds_than_where_it_starts(room):
    result = tune_weights(situation=Situation(scene=room, uneven=True), train_seeds=[5],
                          test_seeds=[6], particles=3, iterations=1, workers=2, seed=1)
    assert sum(result.weights) == pytest.approx(1.0) and min(result.weights) >= 0
    assert result.train_minutes <= result.default_train_minutes
    assert result.history == sorted(result.history, reverse=True)
    assert result.missions == 3 * 2 * 1 + 2
    with pytest.raises(ConfigError, match="must differ"):
        tune_weights(situation=Situation(scene=room), train_seeds=[1], test_seeds=[1])


def test_the_cases_command_answers_bad_input_in_one_line(tmp_path, room):
    for args, expected in [(["--strategies", "best"], "--strategies: 'best'"),
                           (["--scene", room, "--generated"], "exclude each other"),
                           (["--trials", "0"], "at least 1"),
                           (["--fidelity", "medium"], "'medium' is not one of full, fast"),
                           (["--max-minutes", "nan"], "--max-minutes must be above 0")]:
        _fails_cleanly(mustaksheef("cases", "--out", tmp_path / "out", *args), expected)
    assert not (tmp_path / "out" / "trials.csv").exists()
    for args, expected in [(["--particles", "1"], "--particles must be at least 2"),
                           (["--iterations", "0"], "--iterations at least 1"),
                           (["--train", "0"], "at least 1")]:
        _fails_cleanly(mustaksheef("tune-weights", "--out", tmp_path / "tuned", *args), expected)
    assert not (tmp_path / "tuned").exists()   # it had been made, and left empty
