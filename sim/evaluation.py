"""Ground truth, for evaluation only: when a victim counts as found and reached, coverage and
T_90, a mission's summary, and the fastest possible times. The mission (`sim.mission`) reads
these to score and report a run; nothing here is handed to a robot's software (`sim.agent`).
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from allocation.planning import GridGraph
from digitize import trails
from digitize.grid import FREE, OCCUPIED, LogOddsGrid
from sim.config import SimConfig
from sim.radio import MessageBus
from sim.scene import (
    VICTIM_LENGTH,
    VICTIM_WIDTH,
    Scene,
    clearance,
    reachable_from,
    truth_grid,
)
from sim.world import World, ray_mask

if TYPE_CHECKING:
    from digitize.trajectory import Trajectory
    from sim.agent import Agent
    from sim.config import RobotConfig
    from sim.mission import MissionConfig, _Robot, _Run


class Evaluator:
    """Ground truth, for evaluation only: victims found and reached, coverage, T_90."""

    def __init__(self, scene: Scene, world: World, robots: list[_Robot],
                 mission: MissionConfig, sim: SimConfig):
        self.scene, self.world, self.robots = scene, world, robots
        self.mission, self.sim = mission, sim
        grid = truth_grid(scene, include_victims=True)
        # The floor the robots can get near from their starts: a room closed off from them
        # (a door shut in a map) counts neither for nor against them.
        drivable, area = reachable_from(grid, sim.robot.radius,
                                        [r.body.pose[:2] for r in robots])
        xs, ys = grid.centers()
        gx, gy = np.meshgrid(xs, ys)
        self._cells = np.stack([gx[area], gy[area]], axis=1)
        self.truth_grid = grid
        self.victims = [{"found": False, "time_s": None, "robot": None, "position": None,
                         "found_time_s": None, "found_by": None}
                        for _ in scene.victims]
        self.unreachable = self._unreachable_victims(grid, drivable)
        self.coverage = 0.0
        self.robot_coverage = [0.0] * len(robots)
        self.t90: float | None = None
        self._next_coverage = 0.0
        self._lookup: dict[int, tuple] = {}   # robot -> (its grid's extent, where _cells lie)

    def _unreachable_victims(self, grid, drivable: np.ndarray) -> list[int]:
        """Victims with no place within reach_m that a robot can drive to from its start."""
        xs, ys = grid.centers()
        gx, gy = np.meshgrid(xs, ys)
        return [i for i, v in enumerate(self.scene.victims)
                if not (drivable & (_footprint_distance(v, gx, gy) <= self.mission.reach_m)
                        ).any()]

    def step(self, t: float) -> None:
        for i, v in enumerate(self.scene.victims):
            state = self.victims[i]
            if state["time_s"] is not None:
                continue
            for r in self.robots:
                if not r.alive:
                    continue
                track = _known_track(r.agent, v, self.mission.reach_m)
                if track is None:
                    continue
                if not state["found"]:
                    state.update(found=True, found_time_s=round(t, 2), found_by=track.seen_by)
                state["position"] = [round(float(c), 3) for c in track.position]
                x, y = r.body.pose[:2]
                if _footprint_distance(v, np.array(x), np.array(y)) <= self.mission.reach_m \
                        and self._in_sight(r, v):
                    state.update(time_s=round(t, 2), robot=r.index,
                                 position=[round(float(c), 3) for c in track.position])
                    break
        if t >= self._next_coverage:
            self._next_coverage = t + 1.0
            self.measure_coverage(t)

    def _in_sight(self, r: _Robot, victim) -> bool:
        """Nothing but the victim between the robot's camera and the victim's body."""
        x, y = r.body.pose[:2]
        target = _nearest_on_footprint(victim, (x, y))
        camera_z = self.sim.camera.mount[2]
        hit = self.world.client.rayTestBatch(
            [[x, y, camera_z]], [[target[0], target[1], 0.1]],
            collisionFilterMask=ray_mask(r.index))[0]
        return hit[0] < 0 or self.world.material_of.get(hit[0]) == "victim" or hit[2] > 0.98

    def measure_coverage(self, t: float) -> None:
        """Coverage (the team's and each robot's) now; `step` does it each simulated second,
        and the mission once more at its end, so that its last figures are the end's."""
        known = np.zeros(len(self._cells), bool)
        for r in self.robots:
            grid = r.agent.perception.mapper.grid
            if not len(grid.log_odds):
                continue
            mine = self._known(r.index, grid)
            self.robot_coverage[r.index] = float(mine.mean()) if len(mine) else 0.0
            known |= mine
        self.coverage = float(known.mean()) if len(known) else 0.0
        if self.t90 is None and self.coverage >= 0.9:
            self.t90 = round(t, 2)

    def _known(self, k: int, grid: LogOddsGrid) -> np.ndarray:
        """Which of the area's cells robot k's grid knows (free or occupied), read off its
        log-odds; where the cells lie in the grid is found once per extent (it grows)."""
        extent = (tuple(grid.origin), grid.log_odds.shape)
        if k not in self._lookup or self._lookup[k][0] != extent:
            located = grid.to_grid()
            inside = located.contains(self._cells)
            rows, cols = located.cell_of(self._cells[inside]).T
            self._lookup[k] = (extent, inside, rows * located.shape[1] + cols)
        _, inside, flat = self._lookup[k]
        out = np.zeros(len(self._cells), bool)
        out[inside] = grid.known(flat)
        return out

    def camera_coverage(self) -> float:
        """The share of the area some robot's camera has looked at (from each robot's own
        record of where it looked, `Perception.viewed`)."""
        seen = np.zeros(len(self._cells), bool)
        for r in self.robots:
            if len(r.agent.perception.viewed.log_odds):
                seen |= r.agent.perception.viewed.to_grid().at(self._cells) == FREE
        return float(seen.mean()) if len(seen) else 0.0

    def all_reached(self) -> bool:
        return all(v["time_s"] is not None for v in self.victims)

    def progress(self, t: float, max_time: float) -> dict:
        return {"sim_time_s": t, "max_time_s": max_time, "coverage": self.coverage,
                "victims_reached": sum(v["time_s"] is not None for v in self.victims),
                "victims": len(self.victims)}

    def summary(self, run: _Run, bus: MessageBus, starts, wall_start: float, sources) -> dict:
        self.measure_coverage(run.sim_time_s)   # as the loop's end did: the same figures
        m = self.mission
        victims = []
        for i, v in enumerate(self.scene.victims):
            s = self.victims[i]
            entry = {"found": s["found"], "found_time_s": s["found_time_s"],
                     "time_s": s["time_s"], "robot": s["robot"], "position": s["position"],
                     "error_m": None, "truth": [float(c) for c in v.position]}
            if s["position"] is not None:
                p = np.array(s["position"])
                # The camera sees the body's near side: error to the scene's centre of the
                # victim, and to the body itself.
                entry["error_m"] = round(float(np.linalg.norm(p - v.position)), 3)
                entry["body_error_m"] = round(float(_footprint_distance(v, p[0], p[1])), 3)
            victims.append(entry)
        times = [v["time_s"] for v in victims]
        # How much of what was covered more than one robot covered (0: nothing covered twice,
        # nor when nothing was covered at all).
        overlap = sum(self.robot_coverage) / self.coverage - 1 if self.coverage > 0 else 0.0
        return {
            "scene": self.scene.name, "robots": m.robots, "collab": m.collab,
            "strategy": m.strategy if m.collab else "nearest (own map)",
            "fidelity": m.fidelity,
            "pose_source": "lidar odometry (KISS-ICP, wheel prior)" if m.fidelity == "full"
            else "simulator truth (fast fidelity)", "cloud": m.cloud,
            "seed": m.seed, "victims": victims,
            "max_duration_s": max(times) if times and None not in times else None,
            "coverage": round(self.coverage, 4), "t90_s": self.t90,
            "camera_coverage": round(self.camera_coverage(), 4),
            "path_length_m": [round(r.path_m, 2) for r in self.robots],
            "robot_coverage": [round(c, 4) for c in self.robot_coverage],
            "overlap_rate": round(overlap, 4),
            "messages": {"sent": bus.sent, "delivered": bus.delivered, "lost": bus.lost,
                         "in_flight": bus.in_flight, "bytes": bus.bytes_sent},
            "robot_contacts": sum(r.contacts for r in self.robots),
            "battery_left": [round(r.agent.battery, 4) for r in self.robots],
            "failed": [r.index for r in self.robots if not r.alive],
            "retired": [r.index for r in self.robots if r.agent.status.retired],
            "unreachable_victims": self.unreachable,
            "starts": [list(map(float, s)) for s in starts],
            "sim_time_s": round(run.sim_time_s, 2),
            "wall_time_s": round(time.perf_counter() - wall_start, 2),
            "real_time_factor": round(run.sim_time_s / max(time.perf_counter() - wall_start,
                                                           1e-9), 2),
            "ended_because": run.ended_because,
            **({"sources": sources} if sources else {}),
        }


def in_body(points: np.ndarray, first_seen: np.ndarray, track: Trajectory, robot: RobotConfig,
            *, margin: float = 0.02) -> np.ndarray:
    """(N,) bool: which points (N, 3, world frame) lay within a robot's body (`robot.body`)
    round its true `track` when they were first seen (`first_seen`, s on the track's clock): a
    teammate's returns in a cloud (`digitize.trails.in_body`, which the merged cloud gives the
    robot's own estimate)."""
    return trails.in_body(points, first_seen, track, robot.body(margin))


def fastest_possible(scene: Scene, starts, *, reach_m: float = 1.0, radius: float,
                     speed: float) -> tuple[float, float]:
    """Lower bounds from ground truth, for evaluation: the seconds until every victim is
    reached (within `reach_m` of its body) by a team starting at `starts` that knew where the
    victims lie and drove straight there at `speed`, and by one robot from `starts[0]` (the
    best order of victims). Paths run on the truth grid through cells with room for the
    robot's `radius`; 8-connected grid lengths are divided by 1.0824, the most by which they
    can exceed the straight line. inf when a victim cannot be reached."""
    grid = truth_grid(scene, include_victims=True)
    room = clearance(grid) >= radius
    graph = GridGraph(np.where(room, FREE, OCCUPIED), resolution=grid.resolution,
                      origin=grid.origin)
    xs, ys = grid.centers()
    gx, gy = np.meshgrid(xs, ys)
    goals = [graph.index[room & (_footprint_distance(v, gx, gy) <= reach_m)]
             for v in scene.victims]
    from_starts = dijkstra(graph.graph, directed=True,
                           indices=[graph.node(p[:2]) for p in starts])  # (S, nodes)
    edges = graph.graph.tocoo()
    n = graph.graph.shape[0]

    def least(cost: np.ndarray, goal: np.ndarray) -> float:
        return float(cost[goal].min()) if len(goal) else math.inf

    def onward(cost: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Least cost to every node after a first leg that ends at `ends` costing `cost`: a
        search from an extra node joined to those ends by edges of their cost."""
        ends = ends[np.isfinite(cost[ends])]
        joined = coo_matrix((np.concatenate([edges.data, cost[ends] + 1e-9]),
                             (np.concatenate([edges.row, np.full(len(ends), n)]),
                              np.concatenate([edges.col, ends]))), shape=(n + 1, n + 1))
        return dijkstra(joined.tocsr(), directed=True, indices=n)[:n]

    team = max((least(from_starts.min(axis=0), g) for g in goals), default=0.0)
    # One robot, the best order of victims (Held-Karp): at[(reached, last)] is the least cost
    # to each node of the last victim's goal area, with the victims of the bit set `reached`
    # reached, `last` the last of them. The way on depends only on where in that area the
    # robot stands, so of every order that ends so the cheapest is enough: 6 victims take
    # 186 searches, where every order (720) took 3600.
    k = len(goals)
    at = {(1 << j, j): from_starts[0][goals[j]] for j in range(k)}
    for count in range(1, k):
        for (reached, last), cost in [(key, c) for key, c in at.items()
                                      if key[0].bit_count() == count]:
            there = np.full(n, np.inf)
            there[goals[last]] = cost
            on = onward(there, goals[last])
            for j in range(k):
                if not reached >> j & 1:
                    key = (reached | 1 << j, j)
                    best = on[goals[j]]
                    at[key] = best if key not in at else np.minimum(at[key], best)
    full = (1 << k) - 1
    one = min((float(at[full, j].min(initial=math.inf)) for j in range(k)), default=0.0)
    scale = 1.0824 * speed
    return team / scale, one / scale


def _known_track(agent: Agent, victim, match_m: float):
    """The robot's own record of this victim, if it has one close to it."""
    best = None
    for track in agent.victims:
        d = float(_footprint_distance(victim, *track.position))
        if d <= match_m and (best is None or d < best[0]):
            best = (d, track)
    return None if best is None else best[1]


def _footprint_distance(victim, x, y):
    """Distance from (x, y) (arrays) to the victim's body outline on the floor."""
    c, s = math.cos(victim.yaw), math.sin(victim.yaw)
    dx, dy = x - victim.position[0], y - victim.position[1]
    u, v = c * dx + s * dy, -s * dx + c * dy
    return np.hypot(np.maximum(np.abs(u) - VICTIM_LENGTH / 2, 0),
                    np.maximum(np.abs(v) - VICTIM_WIDTH / 2, 0))


def _nearest_on_footprint(victim, xy) -> tuple[float, float]:
    c, s = math.cos(victim.yaw), math.sin(victim.yaw)
    dx, dy = xy[0] - victim.position[0], xy[1] - victim.position[1]
    u = np.clip(c * dx + s * dy, -VICTIM_LENGTH / 2, VICTIM_LENGTH / 2)
    v = np.clip(-s * dx + c * dy, -VICTIM_WIDTH / 2, VICTIM_WIDTH / 2)
    return victim.position[0] + c * u - s * v, victim.position[1] + s * u + c * v
