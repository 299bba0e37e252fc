"""The allocators the paper's greedy must beat, on the same inputs as `greedy_rounds`.

- nearest (Yamauchi 1998): each robot to its nearest frontier, no coordination.
- utility (Burgard et al. 2005): repeatedly the robot-task pair with the best utility minus cost
  is fixed, and the utility of frontiers near the chosen one is discounted for the others.
- hungarian: the optimal one-to-one assignment (scipy's linear_sum_assignment) on d - lambda V.
- explore_lite (ROS explore_lite's frontier cost): potential_scale * d - gain_scale * size, each
  robot on its own.
All return (R,) task indices, -1 for none; infeasible pairs are never chosen.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

_BIG = 1e18


def nearest(d: np.ndarray, feasible: np.ndarray) -> np.ndarray:
    masked = np.where(feasible, d, np.inf)
    out = masked.argmin(axis=1)
    return np.where(np.isfinite(masked.min(axis=1)), out, -1)


def utility(d: np.ndarray, feasible: np.ndarray, value: np.ndarray, goals: np.ndarray, *,
            robot_ids: np.ndarray, sensor_range: float = 4.0, beta: float = 1.0) -> np.ndarray:
    R, T = d.shape
    out = np.full(R, -1, dtype=np.int64)
    U = value / max(value.max(), 1e-12)
    scale = max(np.nanmax(np.where(np.isfinite(d), d, np.nan)), 1e-12) if np.isfinite(d).any() \
        else 1.0
    free_robot = np.ones(R, dtype=bool)
    taken = np.zeros(T, dtype=bool)
    for _ in range(min(R, T)):
        gain = np.where(feasible & free_robot[:, None] & ~taken[None, :],
                        U[None, :] - beta * d / scale, -np.inf)
        if not np.isfinite(gain).any():
            break
        best = gain.max()
        # Ties: the lower robot id, then the lower task index.
        rr, tt = np.nonzero(gain == best)
        k = np.lexsort((tt, robot_ids[rr]))[0]
        r, t = rr[k], tt[k]
        out[r] = t
        free_robot[r], taken[t] = False, True
        near = np.linalg.norm(goals - goals[t], axis=1)
        U = U * (1 - np.clip(1 - near / sensor_range, 0, 1))
    return out


def hungarian(d: np.ndarray, feasible: np.ndarray, value: np.ndarray, *,
              lam: float | None = None) -> np.ndarray:
    R, _ = d.shape
    out = np.full(R, -1, dtype=np.int64)
    if not feasible.any():
        return out
    finite_d = d[feasible]
    lam = lam if lam is not None else float(finite_d.mean() / max(value.mean(), 1e-12))
    cost = np.where(feasible, d - lam * value[None, :], _BIG)
    rows, cols = linear_sum_assignment(cost)
    ok = feasible[rows, cols]
    out[rows[ok]] = cols[ok]
    return out


def explore_lite(d: np.ndarray, feasible: np.ndarray, size_m: np.ndarray, *,
                 potential_scale: float = 3.0, gain_scale: float = 1.0) -> np.ndarray:
    cost = np.where(feasible, potential_scale * d - gain_scale * size_m[None, :], np.inf)
    out = cost.argmin(axis=1)
    return np.where(np.isfinite(cost.min(axis=1)), out, -1)
