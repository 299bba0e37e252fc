"""Tuning the cost function's weights k1..k4 (eq. 9) by particle swarm, as the paper says it
picks them "by bio-inspired methods".

Particles live on the simplex (k >= 0, sum 1): after each move a particle is projected back onto
it. A particle's cost is the mean max duration of 3 collaborating robots over the training
seeds; the best weights found are then scored, with equal weights, on held-out seeds.

The swarm is a few lines of numpy: the one PSO package on PyPI (pyswarms) has not been released
since 2021, and this one needs the simplex projection anyway.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from sim.cases import Job, Situation, process_pool, run_job
from sim.errors import ConfigError, check_seed

log = logging.getLogger(__name__)

EQUAL_WEIGHTS = (0.25, 0.25, 0.25, 0.25)


@dataclass
class TuningResult:
    weights: tuple[float, float, float, float]
    train_minutes: float                 # mean max duration on the training seeds
    default_train_minutes: float         # the baseline's
    test_minutes: float                  # the same on held-out seeds
    default_test_minutes: float
    history: list[float] = field(default_factory=list)   # best cost after each iteration
    missions: int = 0


def project_to_simplex(v: np.ndarray) -> np.ndarray:
    """Euclidean projection of each row of `v` onto {k >= 0, sum k = 1} (Held et al.'s
    sort-based rule)."""
    v = np.atleast_2d(np.asarray(v, dtype=np.float64))
    u = -np.sort(-v, axis=1)
    css = np.cumsum(u, axis=1) - 1
    k = np.arange(1, v.shape[1] + 1)
    rho = (u - css / k > 0).sum(axis=1)
    theta = css[np.arange(len(v)), rho - 1] / rho
    return np.maximum(v - theta[:, None], 0.0)


def tune_weights(*, situation: Situation, train_seeds: list[int], test_seeds: list[int],
                 particles: int = 8, iterations: int = 5, robots: int = 3,
                 strategy: str = "greedy", workers: int | None = None, seed: int = 0,
                 baseline: tuple[float, float, float, float] = EQUAL_WEIGHTS,
                 progress: Callable[[int, int], None] | None = None) -> TuningResult:
    """PSO over k1..k4 (inertia 0.7, pulls 1.5 to the particle's best and the swarm's),
    starting from `baseline` (equal weights), which it is scored against."""
    if particles < 2 or iterations < 1 or not train_seeds or not test_seeds:
        raise ConfigError("tune-weights needs >= 2 particles, >= 1 iteration and seeds to "
                          "train and test on")
    if set(train_seeds) & set(test_seeds):
        raise ConfigError("tune-weights: training and held-out seeds must differ")
    rng = np.random.default_rng(check_seed(seed, "tune-weights: seed"))
    total = particles * (iterations + 1) * len(train_seeds) + 2 * len(test_seeds)
    done = [0]

    with process_pool(workers) as pool:
        def cost(weights: np.ndarray, seeds: list[int]) -> np.ndarray:
            """Mean max duration (min) of each row of `weights` over `seeds`, in parallel."""
            jobs = [(Job("", robots, True, strategy, 0, k, s),
                     replace(situation, weights=tuple(float(x) for x in w)))
                    for w in weights for k, s in enumerate(seeds)]
            rows = list(pool.map(run_job, *zip(*jobs, strict=True)))
            done[0] += len(rows)
            if progress is not None:
                progress(done[0], total)
            minutes = np.array([r["max_duration_min"] for r in rows])
            return minutes.reshape(len(weights), len(seeds)).mean(axis=1)

        # 1. The swarm starts at the baseline and at random points of the simplex.
        x = np.vstack([baseline, rng.dirichlet(np.ones(4), particles - 1)])
        v = np.zeros_like(x)
        f = cost(x, train_seeds)
        default_train = float(f[0])
        best_x, best_f = x.copy(), f.copy()
        g = int(np.argmin(best_f))
        history = [float(best_f[g])]
        for it in range(iterations):
            # 2. Move: inertia, pull to each particle's best and to the swarm's best.
            r1, r2 = rng.random(x.shape), rng.random(x.shape)
            v = 0.7 * v + 1.5 * r1 * (best_x - x) + 1.5 * r2 * (best_x[g] - x)
            x = project_to_simplex(x + v)
            f = cost(x, train_seeds)
            better = f < best_f
            best_x[better], best_f[better] = x[better], f[better]
            g = int(np.argmin(best_f))
            history.append(float(best_f[g]))
            log.info("PSO iteration %d: best %.3f min at %s", it + 1, best_f[g],
                     np.round(best_x[g], 3))
        # 3. Score the winner and the baseline on seeds the swarm never saw.
        tuned = best_x[g]
        test = cost(np.vstack([tuned, baseline]), test_seeds)
    k = [round(float(w), 6) for w in tuned / tuned.sum()]
    weights = (*k[:3], round(1.0 - sum(k[:3]), 6))
    return TuningResult(weights=weights, train_minutes=float(best_f[g]),
                        default_train_minutes=default_train, test_minutes=float(test[0]),
                        default_test_minutes=float(test[1]), history=history,
                        missions=done[0])
