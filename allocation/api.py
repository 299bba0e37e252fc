"""`allocate`: frontier tasks for a team of robots, by the paper's greedy or a baseline."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from allocation import baselines
from allocation.cost import CostWeights, RobotState, cost_matrix
from allocation.errors import AllocationError, finite_point
from allocation.frontiers import FREE, Frontier, check_grid, check_options, find_frontiers
from allocation.geometry import polygon_mask
from allocation.greedy import greedy_rounds
from allocation.planning import GridGraph

Strategy = Literal["greedy", "nearest", "utility", "hungarian", "explore_lite"]
STRATEGIES: tuple[str, ...] = ("greedy", "nearest", "utility", "hungarian", "explore_lite")


@dataclass
class Allocation:
    """assignments: robot id -> its frontier (None: no task); objective: eq. 11, the product of
    the assigned robots' t scores (log_objective: its log); scores: robot id -> t of its task
    (0 for none); areas: robot id -> (H, W) bool S^k after removing overlaps (built when first
    read: the allocation itself only needs the owners of the frontiers' goals)."""

    strategy: str
    assignments: dict[int, Frontier | None]
    objective: float
    log_objective: float
    scores: dict[int, float]
    frontiers: list[Frontier] = field(default_factory=list)
    _areas: Callable[[], dict[int, np.ndarray]] | None = field(default=None, repr=False)
    _area_cache: dict[int, np.ndarray] | None = field(default=None, repr=False)

    @property
    def areas(self) -> dict[int, np.ndarray]:
        if self._area_cache is None and self._areas is not None:
            self._area_cache = self._areas()
        return self._area_cache or {}


def allocate(grid: np.ndarray, robots: list[RobotState], *, strategy: Strategy = "greedy",
             resolution: float, origin: tuple[float, float],
             weights: CostWeights | None = None, frontiers: list[Frontier] | None = None,
             areas: dict[int, np.ndarray] | None = None, access_point=None,
             distance: Literal["euclidean", "path"] = "euclidean", sensor_range: float = 4.0,
             min_size: int = 5, link_ref: float = 0.5) -> Allocation:
    """Give each robot at most one frontier; no frontier goes to two robots (except under the
    uncoordinated baselines `nearest` and `explore_lite`, as in their originals).

    grid: (H, W) ROS values; areas: optional robot id -> S^k as a (H, W) bool mask or an (M, 2)
    polygon (default: the free cells nearest to each robot); access_point: (x, y) the trip home
    ends at (default: each robot's own position); distance: eq. 9's Euclidean d, or the path
    length on the grid.
    """
    grid = check_grid(grid, resolution, origin)
    _check_arguments(robots, strategy=strategy, distance=distance, min_size=min_size,
                     sensor_range=sensor_range, link_ref=link_ref, access_point=access_point,
                     weights=weights)
    ids = np.array([r.id for r in robots])
    weights = weights or CostWeights()
    _check_inside(grid, robots, resolution, origin)
    if frontiers is None:
        frontiers = find_frontiers(grid, resolution=resolution, origin=origin,
                                   min_size=min_size, sensor_range=sensor_range)
    claims = _claims(grid, robots, areas, resolution, origin)
    def area_masks():
        return _owners(grid, claims, robots, resolution, origin)

    if not frontiers:
        return Allocation(strategy, dict.fromkeys(ids.tolist()), 0.0, -math.inf,
                          dict.fromkeys(ids.tolist(), 0.0), frontiers, area_masks)

    # Distances (eq. 9), f_cost (eqs. 12-17) and the task scores t = f V / d (eq. 10).
    goals = np.array([f.goal for f in frontiers])
    d, d_home = _distances(grid, robots, goals, resolution=resolution, origin=origin,
                           distance=distance, access_point=access_point)
    value = np.array([f.value for f in frontiers])
    f_cost, feasible = cost_matrix(robots, d, d_home, weights=weights, link_ref=link_ref)
    score = f_cost * value[None, :] / np.maximum(d, resolution)

    if strategy == "greedy":
        task_of = greedy_rounds(score, feasible, _own(claims, goals, d, ids, resolution, origin),
                                ids)
    elif strategy == "nearest":
        task_of = baselines.nearest(d, feasible)
    elif strategy == "utility":
        task_of = baselines.utility(d, feasible, value, goals, robot_ids=ids,
                                    sensor_range=sensor_range)
    elif strategy == "hungarian":
        task_of = baselines.hungarian(d, feasible, value)
    else:
        size_m = np.array([f.size for f in frontiers]) * resolution
        task_of = baselines.explore_lite(d, feasible, size_m)

    assignments, scores = {}, {}
    for k, r in enumerate(robots):
        t = int(task_of[k])
        assignments[r.id] = frontiers[t] if t >= 0 else None
        scores[r.id] = float(score[k, t]) if t >= 0 else 0.0
    held = [s for s in scores.values() if s > 0]
    log_obj = float(np.sum(np.log(held))) if held else -math.inf
    return Allocation(strategy, assignments, float(np.prod(held)) if held else 0.0, log_obj,
                      scores, frontiers, area_masks)


def _check_arguments(robots: list[RobotState], *, strategy, distance, min_size, sensor_range,
                     link_ref, access_point, weights) -> None:
    """`allocate`'s options and robots, each refused with an AllocationError naming it."""
    if weights is not None and not isinstance(weights, CostWeights):
        raise AllocationError(f"weights must be a CostWeights(k1, k2, k3, k4), got "
                              f"{type(weights).__name__} {weights!r}")
    if strategy not in STRATEGIES:
        raise AllocationError(f"strategy {strategy!r} is not one of {', '.join(STRATEGIES)}")
    if distance not in ("euclidean", "path"):
        raise AllocationError(f"distance {distance!r} is not one of euclidean, path")
    check_options(min_size, sensor_range)
    if not (isinstance(link_ref, (int, float, np.number)) and 0 < link_ref <= 1):
        raise AllocationError(f"link_ref must be a link level in (0, 1], got {link_ref!r}")
    if access_point is not None and finite_point(access_point) is None:
        raise AllocationError(f"access_point must be None or a finite (x, y), got "
                              f"{access_point!r}")
    if not robots:
        raise AllocationError("no robots to allocate to")
    for k, r in enumerate(robots):
        if not isinstance(r, RobotState):
            raise AllocationError(f"robots[{k}] must be a RobotState(id, (x, y), ...), got "
                                  f"{type(r).__name__} {r!r}")
    ids = [r.id for r in robots]
    if len(set(ids)) != len(ids):
        raise AllocationError("robot ids must be unique")


def _distances(grid: np.ndarray, robots: list[RobotState], goals: np.ndarray, *,
               resolution: float, origin, distance: str, access_point
               ) -> tuple[np.ndarray, np.ndarray]:
    """(d, d_home): (R, T) from each robot to each task's goal, eq. 9's straight line or the
    path on the grid; and from each goal to the access point, (T,), or, without one, back to
    each robot (R, T)."""
    positions = np.array([r.position for r in robots], dtype=np.float64)
    if distance == "path":
        graph = GridGraph(grid, resolution=resolution, origin=origin)
        home = [] if access_point is None else [tuple(access_point)]
        d = graph.distances_at(list(positions) + home, _cells(goals, resolution, origin))
        if access_point is not None:
            return d[:-1], d[-1]
        return d, d
    d = np.linalg.norm(positions[:, None, :] - goals[None, :, :], axis=2)
    if access_point is not None:
        return d, np.linalg.norm(goals - np.asarray(access_point, float), axis=1)
    return d, d


def _cells(xy: np.ndarray, resolution: float, origin) -> np.ndarray:
    col = np.floor((xy[:, 0] - origin[0]) / resolution).astype(np.int64)
    row = np.floor((xy[:, 1] - origin[1]) / resolution).astype(np.int64)
    return np.stack([row, col], axis=1)


def _check_inside(grid, robots, resolution, origin) -> None:
    h, w = grid.shape
    for r in robots:
        (row, col), = _cells(np.array([r.position], float), resolution, origin)
        if not (0 <= row < h and 0 <= col < w):
            raise AllocationError(f"robot {r.id}: position {tuple(r.position)} is outside the "
                                  "grid")


def _claims(grid, robots, areas, resolution, origin) -> np.ndarray | None:
    """(R, H, W) the cells each robot's given area claims; None: every free cell for all."""
    if areas is None:
        return None
    h, w = grid.shape
    missing = {r.id for r in robots} - set(areas)
    if missing:
        raise AllocationError(f"areas: no area for robots {sorted(missing)}")
    out = []
    for r in robots:
        a = np.asarray(areas[r.id])
        if a.dtype == bool:
            if a.shape != (h, w):
                raise AllocationError(f"areas[{r.id}]: mask shape {a.shape} is not the grid's "
                                      f"{(h, w)}")
            out.append(a & (grid == FREE))
        else:
            out.append(polygon_mask(a, shape=(h, w), resolution=resolution, origin=origin)
                       & (grid == FREE))
    return np.stack(out)


def _own(claims, goals, d, ids, resolution, origin) -> np.ndarray:
    """(R, T) task i lies in S^k: of the robots whose area claims the task's goal cell, the
    nearest owns it (Alg. 1, lines 6-13: overlaps removed), ties to the lower id."""
    R, T = d.shape
    if claims is None:
        claimed = np.ones((R, T), dtype=bool)
    else:
        cells = _cells(goals, resolution, origin)
        claimed = claims[:, cells[:, 0], cells[:, 1]]
    dist = np.where(claimed, d, np.inf)
    # Ties go to the lower id: sort robots by id, take the first minimum.
    by_id = np.argsort(ids, kind="stable")
    owner = by_id[np.argmin(dist[by_id], axis=0)]
    own = np.zeros((R, T), dtype=bool)
    has = np.isfinite(dist.min(axis=0))
    own[owner[has], np.nonzero(has)[0]] = True
    return own


def _owners(grid, claims, robots, resolution, origin) -> dict[int, np.ndarray]:
    """S^k as (H, W) masks: each claimed cell to the nearest claiming robot (ties: lower id)."""
    h, w = grid.shape
    gx, gy = np.meshgrid(origin[0] + (np.arange(w) + 0.5) * resolution,
                         origin[1] + (np.arange(h) + 0.5) * resolution)
    free = grid == FREE
    owner = np.full((h, w), -1, dtype=np.int64)
    best = np.full((h, w), np.inf)
    for k in np.argsort([r.id for r in robots], kind="stable"):
        mine = free if claims is None else claims[k]
        px, py = robots[k].position
        dist = np.where(mine, np.hypot(gx - px, gy - py), np.inf)
        closer = dist < best
        owner[closer], best[closer] = k, dist[closer]
    return {r.id: owner == k for k, r in enumerate(robots)}
