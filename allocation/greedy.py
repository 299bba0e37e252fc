"""The paper's greedy Algorithm 1, decentralized, with deterministic conflict resolution.

Each robot k, on its own copy of the shared state, scores the unassigned tasks of its own area
S^k by t_i^k = f_cost^k * V_i / d_i^k (eq. 10) and bids on the best; a robot whose area holds no
task it can do is "encircled" (lines 26-43) and bids on the best task in the others' areas.
Bids are exchanged; each task goes to its best bid, ties to the lower robot id; the losers bid
again without the tasks now in P (assigned). The result depends on the robots' ids, never on
the order they are listed in.
"""

from __future__ import annotations

import numpy as np


def greedy_rounds(score: np.ndarray, feasible: np.ndarray, own: np.ndarray,
                  robot_ids: np.ndarray) -> np.ndarray:
    """(R,) index of each robot's task, -1 for none.

    score: (R, T) t_i^k; feasible: (R, T) hard constraints met; own: (R, T) task i lies in S^k.
    """
    R, T = score.shape
    task_of = np.full(R, -1, dtype=np.int64)
    P_assigned = np.zeros(T, dtype=bool)
    bidding = feasible.any(axis=1)
    while bidding.any():
        # 1. Each bidding robot picks its best open task: in its own area, else anywhere.
        open_ = feasible & ~P_assigned[None, :]
        mine = open_ & own
        encircled = ~mine.any(axis=1)
        pool = np.where(encircled[:, None], open_, mine)
        pool &= bidding[:, None]
        has = pool.any(axis=1)
        bidding &= has
        if not bidding.any():
            break
        masked = np.where(pool, score, -np.inf)
        rows = np.nonzero(bidding)[0]
        best = masked[rows].argmax(axis=1)  # ties: the lower task index
        bid = masked[rows, best]
        # 2. Conflicts: per task the highest bid wins, ties to the lower robot id.
        order = np.lexsort((robot_ids[rows], -bid, best))
        first = np.ones(len(order), dtype=bool)
        first[1:] = best[order][1:] != best[order][:-1]
        winners = rows[order[first]]
        tasks = best[order[first]]
        task_of[winners] = tasks
        P_assigned[tasks] = True
        bidding[winners] = False
    return task_of
