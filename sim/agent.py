"""One robot's own software in a mission: what it knows, what it decides, how it drives.

An Agent gets only what a real robot would: its LiDAR frames and wheel odometry, its camera
images, its battery and link readings, and the messages the radio delivers. From them it keeps
a pose estimate and its maps (its `Perception`, sim/perception.py), what it has heard from
teammates and the victims it knows of; it picks a goal (a victim to reach, else a frontier by
the chosen allocator), plans a path on the inflated grid, and its `Driver` (sim/driving.py)
follows it. The simulator's truth is never handed to it, except as the pose source of the
`fast` fidelity, which says so in every output.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from allocation import CostWeights, RobotState, allocate
from allocation.frontiers import FREE, OCCUPIED, Frontier, find_frontiers
from allocation.planning import GridGraph
from digitize.grid import OccupancyGrid
from digitize.trajectory import PoseHistory
from sim.camera import Detection, Sight
from sim.config import NavConfig, SimConfig
from sim.driving import Driver
from sim.goals import (
    Plan,
    away_plan,
    cells_ahead,
    look_plan,
    reachable_part,
    rerouted,
    runs_too_near,
)
from sim.guard import DrivingGuard
from sim.perception import Perception
from sim.teammap import team_grid, with_bodies
from sim.victims import KnownVictims

log = logging.getLogger(__name__)

Fidelity = Literal["full", "fast"]


@dataclass
class Teammate:
    id: int
    heard: float
    position: tuple[float, float]
    battery: float
    link: float
    resources: dict[str, bool]
    goal: tuple[float, float] | None
    task: str | None = None   # its plan's kind: "victim" or "home" leaves no frontier to it
    grid: OccupancyGrid | None = None
    viewed: OccupancyGrid | None = None   # free where its camera has looked


@dataclass
class Status:
    """What the robot says about itself (also what the mission records)."""

    idle: bool = True          # no task it can reach
    retired: bool = False      # back home on a low battery
    frontiers: int = 0
    allocations: int = 0
    replans: int = 0
    blacklisted: int = 0
    events: list[str] = field(default_factory=list)


class Agent:
    """Robot `id`'s software. start: its known start pose in the world, (x, y, yaw)."""

    def __init__(self, id: int, *, start: tuple[float, float, float], sim: SimConfig,
                 nav: NavConfig, fidelity: Fidelity, collab: bool, strategy: str,
                 weights: CostWeights, access_point: tuple[float, float],
                 energy_per_m: float, motion: PoseHistory):
        self.id = id
        self.start = start
        self.sim, self.nav = sim, nav
        self.fidelity, self.collab, self.strategy = fidelity, collab, strategy
        self.weights = weights
        self.access_point = access_point
        self.energy_per_m = energy_per_m
        # Its pose estimate and maps, from its own sensors and its dead reckoning (`motion`:
        # the wheel odometry; in the fast fidelity, the true motion, its pose source).
        self.perception = Perception(id, start=start, sim=sim, fidelity=fidelity, motion=motion)
        # What the driving guard allows of the moves it would make (`command`).
        self.guard = DrivingGuard(nav=nav, robot=sim.robot, lidar=sim.lidar_2d,
                                  motion=motion, where=self.pose, collab=collab)
        self.driver = Driver(id, nav=nav, robot=sim.robot, guard=self.guard)
        self.victims = KnownVictims(id, merge_radius=nav.victim_merge)
        self.teammates: dict[int, Teammate] = {}
        self.battery = 1.0
        self.link = 1.0
        self.resources = {"lidar": True, "camera": True}
        self.plan: Plan | None = None
        self.status = Status()
        self.blacklist: list[tuple[float, float]] = []   # given up; cleared on progress
        self.visited: list[tuple[float, float]] = []     # frontier goals reached
        self._given_up: list[tuple[float, float]] = []
        self._next_replan = 0.0
        self._progress = (0.0, math.inf)   # (time, path left) at the last progress to the goal
        self._gave_up_at: tuple[float, float] | None = None
        self._stalled_at: tuple[float, float] | None = None   # gave up there (`outbox`)
        self._last_state = -math.inf
        self._last_map = -math.inf
        self._map_known = 0   # known cells of the last map sent
        self._map_news = False        # a teammate's map much grown, since the last decision
        self.last_allocation = None
        self.last_grid: OccupancyGrid | None = None

    # --- Perception -------------------------------------------------------------------------

    def on_sweep(self, sweep) -> None:
        """A finished LiDAR sweep: a 2D one is the driving guard's newest scan first, then
        each is mapped (`Perception.map_sweep`)."""
        mates = [m.position for m in self.teammates.values()]
        scan = None
        if sweep.sensor == "lidar_2d":
            scan = self.perception.scan_2d(sweep)
            flat, points = scan
            self.guard.take_scan(points[:, :2], flat.stamp, measured=flat.points[:, :2],
                                 mates=mates)
        if self.collab:
            self.perception.map_sweep(sweep, scan, mates=mates,
                                      heard=[m.heard for m in self.teammates.values()])
        else:
            self.perception.map_sweep(sweep, scan)

    def pose(self, now: float) -> tuple[float, float, float]:
        """World (x, y, yaw) at `now`, as the robot estimates it (`Perception.pose`)."""
        return self.perception.pose(now)

    def on_detections(self, stamp: float, detections: list[Detection]) -> list[int]:
        """Place camera detections in the world with the pose estimate at the image's time;
        returns the ids of victims seen for the first time."""
        if not self.resources["camera"]:
            return []
        x, y, yaw = self.pose(stamp)
        c, s = math.cos(yaw), math.sin(yaw)
        new = []
        for d in detections:
            p = np.array([x + c * d.position[0] - s * d.position[1],
                          y + s * d.position[0] + c * d.position[1]])
            track = self.victims.sighted(p, d.pixels, stamp)
            if track is not None:
                new.append(track.id)
                self.status.events.append(f"{stamp:.1f} s: victim seen at "
                                          f"({p[0]:.2f}, {p[1]:.2f})")
        return new

    def on_view(self, stamp: float, sight: Sight) -> None:
        """Mark where the camera has looked clear, with the pose estimate at the image's time,
        and the floor under the robot itself: no victim lies there."""
        if self.resources["camera"]:
            self.perception.look(stamp, sight)

    # --- Radio --------------------------------------------------------------------------------

    def outbox(self, now: float, position) -> list[tuple[str, object, int]]:
        """(kind, payload, bytes) to broadcast now. Without collaboration, nothing."""
        if not self.collab:
            return []
        out = []
        if now - self._last_state >= self.nav.state_period_s:
            self._last_state = now
            # Making way is no task: it holds no frontier (P) and looks at nothing.
            goal = self.plan.goal if self.plan is not None and self.plan.kind != "away" \
                else None
            # Nor does a robot that gave a goal up for want of progress and has not moved off
            # since (wedged, or held up by a teammate): its next goal is no nearer its reach,
            # and the frontiers round it would wait for it. (In generated house 10 two robots
            # held each other up for 15 s, their goals holding the frontiers beyond.)
            if self._stalled_at is not None:
                if math.dist(position[:2], self._stalled_at) >= self.nav.stalled_reach:
                    self._stalled_at = None
                else:
                    goal = None
            task = None if self.plan is None else self.plan.kind
            out.append(("state", {"id": self.id, "t": now, "position": tuple(position[:2]),
                                  "battery": self.battery, "link": self.link,
                                  "resources": dict(self.resources), "goal": goal,
                                  "task": task, "retired": self.status.retired}, 96))
        if self.victims.changed:
            report = self.victims.report()
            out.append(("victims", report, 32 * len(report) + 16))
        # The first sweeps make few cells known (a cell takes two rays to be called free):
        # while the map grows fast, as at the start, it goes out more often.
        since = now - self._last_map
        due = since >= self.nav.map_period_s
        if len(self.perception.mapper.grid.log_odds) and (due or since >= self.nav.state_period_s):
            known = self.perception.mapper.grid.count_known()
            if due or known >= self.nav.map_growth * self._map_known:
                self._last_map, self._map_known = now, known
                grid = self.perception.mapper.grid.to_grid().cropped()
                out.append(("map", grid, grid.data.size + 32))
                if self.perception.viewed_changed:
                    self.perception.viewed_changed = False
                    viewed = self.perception.viewed.to_grid().cropped()
                    out.append(("viewed", viewed, viewed.data.size // 8 + 32))   # a bit a cell
        return out

    def on_message(self, src: int, kind: str, payload, now: float) -> None:
        if not self.collab:
            return
        if kind == "state":
            mate = self.teammates.get(payload["id"])
            if payload["retired"]:
                self.teammates.pop(payload["id"], None)
                return
            if mate is None:
                mate = self.teammates[payload["id"]] = Teammate(
                    payload["id"], now, payload["position"], payload["battery"],
                    payload["link"], payload["resources"], payload["goal"])
            mate.heard, mate.position = now, payload["position"]
            mate.battery, mate.link = payload["battery"], payload["link"]
            mate.resources, mate.goal = payload["resources"], payload["goal"]
            mate.task = payload["task"]
        elif kind == "map" and src in self.teammates:
            old = self.teammates[src].grid
            if old is None or payload.count_known() >= self.nav.map_growth * old.count_known():
                self._map_news, self._next_replan = True, min(self._next_replan, now)
            self.teammates[src].grid = payload
        elif kind == "viewed" and src in self.teammates:
            self.teammates[src].viewed = payload
        elif kind == "victims":
            self.victims.heard(payload)

    def forget_stale(self, now: float) -> None:
        for k in [k for k, m in self.teammates.items() if now - m.heard > self.nav.stale_s]:
            self.status.events.append(f"{now:.1f} s: lost contact with robot_{k}")
            del self.teammates[k]

    # --- Decisions ----------------------------------------------------------------------------

    def team_grid(self) -> OccupancyGrid | None:
        """This robot's grid merged with its teammates' (`sim.teammap.team_grid`); None
        before it has sensed anything."""
        if not len(self.perception.mapper.grid.log_odds):
            return None
        own = self.perception.mapper.grid.to_grid().cropped(margin=3)
        mates = [m.grid for m in self.teammates.values() if m.grid is not None]
        return team_grid(own, mates, speck_cells=self.nav.speck_cells)

    def decide(self, now: float, pose: tuple[float, float, float]) -> None:
        """Keep, or replace, the current plan. Cheap unless a new plan is needed."""
        if self.status.retired:
            return
        xy = np.array(pose[:2])
        if self.plan is not None and (self._arrived(xy, now) or self._stuck(xy, now)):
            self.plan, self._next_replan = None, now
        if now < self._next_replan or self.status.retired:
            return
        grid = self.team_grid()
        if grid is None or not (grid.data == FREE).any():
            return   # nothing sensed yet: decide as soon as something is
        self._next_replan = now + self.nav.replan_s
        self.last_grid = grid
        cells = self._planning_cells(grid)
        # News of a victim, or a victim known and not yet reached: a frontier goal still
        # valid is kept unless the victim is this robot's to reach, the team's closest by
        # path (a fresh allocation from where it stands now would send it elsewhere, and a
        # robot heading for the far end of the house back). A victim out of reach is weighed
        # again at every check: the map may have opened the way.
        news = self.victims.take_news()
        ahead = cells_ahead(grid, self.plan.path, xy) if self.plan is not None else None
        keep = self.plan if ahead is not None and self._still_valid(grid, cells, ahead) else None
        # A teammate's map much grown: a frontier goal chosen without it is chosen again. At
        # the start each robot's own map has the teammates beside it in it, and their
        # shadows, and the first goals were the near edges of those shadows.
        fresh, self._map_news = self._map_news, False
        if fresh and keep is not None and keep.kind == "frontier":
            keep = None
        # A goal still valid whose path now runs too near what has been mapped beside it
        # keeps its goal, by a new path; where no path to it keeps that clear, a goal is
        # chosen afresh.
        reroute = keep is not None and runs_too_near(grid, self.plan, ahead)
        waiting = self.resources["camera"] and any(not v.reached for v in self.victims)
        if keep is not None and not reroute and \
                not ((news or waiting) and keep.kind == "frontier"):
            return
        self._replan(grid, cells, xy, now, keep=keep, reroute=reroute, fresh=fresh)

    def _replan(self, grid: OccupancyGrid, cells: np.ndarray, xy: np.ndarray, now: float, *,
                keep: Plan | None, reroute: bool, fresh: bool) -> None:
        """A new plan (`decide`): a task (`_task_plan`); with none, out of a teammate's way;
        home instead when the battery cannot take the task and the way back."""
        self.status.replans += 1
        plan, tree, trees = self._task_plan(grid, cells, xy, now, keep=keep, reroute=reroute,
                                            fresh=fresh)
        self.status.idle = plan is None
        if plan is None:
            # Nothing to do: out of a teammate's way, if near one.
            plan = next((p for p in (self._away_plan(xy, t, now) for t in trees)
                         if p is not None), None)
            if plan is None:
                self.plan = None
                return
        elif self._must_go_home(plan, xy):
            self.status.events.append(f"{now:.1f} s: battery {self.battery:.0%}, going home")
            cell = tree.nearest(self.start[:2], within=0.5, by="gap")
            if cell is None:
                self.status.retired, self.plan = True, None
                return
            path, _ = tree.path(cell)
            plan = Plan("home", tuple(self.start[:2]), path, since=now,
                        inflate=tree.graph.inflate)
        same = self.plan is not None and \
            math.dist(self.plan.goal, plan.goal) < self.nav.blacklist_radius
        self.plan = plan
        if not same:   # the same goal again keeps its clock: no progress is no progress
            self._progress = (now, plan.remaining(xy))

    def _task_plan(self, grid: OccupancyGrid, cells: np.ndarray, xy: np.ndarray, now: float, *,
                   keep: Plan | None, reroute: bool, fresh: bool) -> tuple:
        """(plan or None, the tree it was found on, every tree searched): a victim this robot
        is to reach, the kept plan (re-routed if asked), or a frontier, planned with the
        inflation of obstacles and then, where nothing was found, with the tighter one."""
        trees = []
        for inflate in (self.nav.inflate, self.nav.inflate_tight):
            graph = GridGraph(cells, resolution=grid.resolution, origin=grid.origin,
                              inflate=inflate)
            tree = graph.tree(tuple(xy))
            trees.append(tree)
            kept = rerouted(keep, tree) if reroute else keep
            plan = self._victim_plan(xy, tree, now) or kept or \
                self._frontier_plan(grid, xy, tree, now, together=fresh)
            if plan is not None:
                return plan, tree, trees
        # Nothing left to map: search what no camera has looked at yet; then, last, when
        # no teammate is searching either, the frontiers whose goals no path reaches, from
        # the cells of them that one does.
        for tree in trees:
            plan = self._look_plan(grid, xy, tree, now)
            if plan is not None:
                return plan, tree, trees
        searching = any(m.goal is not None and m.task in ("frontier", "look")
                        for m in self.teammates.values())
        if not searching:
            for tree in trees:
                plan = self._frontier_plan(grid, xy, tree, now, together=fresh, parts=True)
                if plan is not None:
                    return plan, tree, trees
        return None, None, trees

    def _planning_cells(self, grid: OccupancyGrid) -> np.ndarray:
        """The grid to plan on: with collaboration, teammates' bodies (where they last said
        they were) are obstacles too, so paths go around a robot that has stopped."""
        if not self.collab or not self.teammates:
            return grid.data
        return with_bodies(grid, [m.position for m in self.teammates.values()],
                           radius=self.nav.teammate_radius)

    def _arrived(self, xy, now) -> bool:
        plan = self.plan
        if np.linalg.norm(xy - plan.goal) > self.nav.goal_tolerance and len(plan.path) and \
                np.linalg.norm(xy - plan.path[-1]) > self.nav.goal_tolerance:
            if plan.kind != "victim" or not self._victim_close(xy, plan.victim):
                return False
        if plan.kind == "victim":
            v = self.victims.reached(plan.victim)
            self.status.events.append(f"{now:.1f} s: reached victim at "
                                      f"({v.position[0]:.2f}, {v.position[1]:.2f})")
        elif plan.kind == "home":
            self.status.retired = True
            self.status.events.append(f"{now:.1f} s: home, retired")
        elif plan.kind == "away":
            return True   # made way: no progress on the search, nothing learnt about goals
        else:
            # Been there: whatever is still unknown (or unlooked-at) there cannot be seen
            # from it.
            self.visited.append(tuple(plan.goal))
        # Progress resumed: goals given up earlier may be reachable now.
        self.blacklist.clear()
        return True

    def _victim_close(self, xy, victim: int) -> bool:
        return np.linalg.norm(xy - self.victims[victim].position) <= \
            self.nav.victim_approach + 0.15

    def _stuck(self, xy, now) -> bool:
        t0, remaining0 = self._progress
        remaining = self.plan.remaining(xy)
        if remaining < remaining0 - 0.1:
            self._progress = (now, remaining)
            self.driver.wedged = False
            return False
        if now - t0 < self.nav.stuck_s:
            return False
        if self.plan.kind == "away":
            return True   # somewhere else next time: making way is no search goal to give up
        self.driver.wedged = self._gave_up_at is not None and \
            math.dist(xy, self._gave_up_at) < 0.05
        self._gave_up_at = (float(xy[0]), float(xy[1]))
        self._stalled_at = self._gave_up_at
        self._give_up(self.plan.goal, now, "no progress")
        self.driver.back_off(now)
        return True

    def _give_up(self, goal, now, why: str) -> None:
        self.blacklist.append(tuple(goal))
        # Given up twice: it stays given up, or two such goals would take turns forever.
        if sum(math.dist(goal, g) < self.nav.blacklist_radius for g in self._given_up) >= 1:
            self.visited.append(tuple(goal))
        self._given_up.append(tuple(goal))
        self.status.blacklisted += 1
        self.status.events.append(f"{now:.1f} s: gave up goal ({goal[0]:.2f}, {goal[1]:.2f}): "
                                  f"{why}")

    def _still_valid(self, grid: OccupancyGrid, cells: np.ndarray, ahead) -> bool:
        """Keep the plan while its path ahead (the cells `ahead`, from `cells_ahead`) is
        clear on the newer grid and, for a frontier, while the goal is still next to the
        unknown (news of a victim is `decide`'s to weigh); for a victim, until a teammate
        reaches it; a search goal, never."""
        plan = self.plan
        if plan.kind == "frontier":
            (r, c), = grid.cell_of(np.array([plan.goal]))
            h, w = grid.shape
            patch = grid.data[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3]
            if not (0 <= r < h and 0 <= c < w) or not (patch == -1).any():
                return False
        elif plan.kind == "victim" and self.victims[plan.victim].reached:
            return False
        elif plan.kind in ("look", "away"):
            # Chosen afresh at every check: a frontier, once one is free, comes first, and the
            # nearest cell no camera has looked at moves as the cameras look (and teammates,
            # for a robot making way).
            return False
        rows, cols = ahead
        return not (cells[rows, cols] == OCCUPIED).any()

    def _victim_plan(self, xy, tree, now) -> Plan | None:
        """The nearest victim not yet reached that this robot is the team's closest to, by path."""
        if not self.resources["camera"]:
            return None
        open_victims = [v for v in self.victims if not v.reached]
        for v in sorted(open_victims, key=lambda v: np.linalg.norm(v.position - xy)):
            cell = tree.nearest(v.position, within=self.nav.victim_approach + 0.1,
                                beyond=0.3)
            if cell is None:
                continue
            path, length = tree.path(cell)
            if self.collab and self._teammate_closer(path[-1], length, tree):
                continue
            return Plan("victim", tuple(path[-1]), path, victim=v.id, since=now,
                        inflate=tree.graph.inflate)
        return None

    def _teammate_closer(self, at, mine: float, tree) -> bool:
        """Is a teammate with a camera nearer by path than `mine` to `at` (where this robot
        would stop by a victim)? Paths on this robot's planning graph, from `at`; a
        teammate's body is an obstacle there, so the way to it ends in a straight line from
        the cells around it. A path is never shorter than the straight line, so a teammate
        farther than `mine` in a straight line is not searched for."""
        mates = [m for m in self.teammates.values()
                 if m.resources.get("camera", False) and math.dist(at, m.position) <= mine]
        if not mates:
            return False
        g = tree.graph
        dist = g.distances([at], limit=mine)[0]    # a teammate farther by path is not closer
        reach = int(math.ceil((self.nav.teammate_radius + self.nav.inflate) / g.resolution)) + 2
        h, w = dist.shape
        for m in mates:
            col = int(math.floor((m.position[0] - g.origin[0]) / g.resolution))
            row = int(math.floor((m.position[1] - g.origin[1]) / g.resolution))
            r0, c0 = max(row - reach, 0), max(col - reach, 0)
            patch = dist[r0:min(row + reach + 1, h), c0:min(col + reach + 1, w)]
            if not patch.size:
                continue
            rows, cols = np.mgrid[r0:r0 + patch.shape[0], c0:c0 + patch.shape[1]]
            gap = np.hypot(g.origin[0] + (cols + 0.5) * g.resolution - m.position[0],
                           g.origin[1] + (rows + 0.5) * g.resolution - m.position[1])
            d = float((patch + gap).min())
            if d < mine or (d == mine and m.id < self.id):
                return True
        return False

    def _frontier_plan(self, grid: OccupancyGrid, xy, tree, now, *, together: bool = False,
                       parts: bool = False) -> Plan | None:
        """Frontiers of the (team) grid, minus given-up ones and those teammates hold (P),
        allocated by the strategy; alone, the nearest reachable one. `together`: the team
        chooses afresh at this moment (see `_allocate`). `parts`: a frontier whose goal no
        path reaches is the frontier of its cells that one does (`sim.goals.reachable_part`)."""
        frontiers = find_frontiers(grid.data, resolution=grid.resolution, origin=grid.origin,
                                   min_size=self.nav.frontier_min_cells,
                                   sensor_range=self.nav.sensor_range)
        held = [m.goal for m in self.teammates.values() if m.goal is not None]

        def open_(f: Frontier) -> bool:
            return f.value >= self.nav.frontier_min_gain and not any(
                math.dist(f.goal, b) < self.nav.blacklist_radius
                for b in (*self.blacklist, *self.visited)) and not any(
                math.dist(f.goal, g) < self.nav.held_radius for g in held)

        reachable = []
        for f in frontiers:
            if not open_(f):
                continue
            cell = tree.nearest(f.goal, within=0.5)
            if cell is None:
                if not parts:
                    continue
                # Its goal is out of reach: the middle of a sliver of free space one or two
                # cells wide that the 2D LiDAR saw through a door, far into the unknown, when
                # the frontier runs on along it from the doorway. The doorway is a frontier
                # still: the frontier's reachable cells, with their own goal.
                f = reachable_part(grid, f, tree, min_cells=self.nav.frontier_min_cells,
                                   sensor_range=self.nav.sensor_range)
                if f is None or not open_(f) or \
                        math.dist(f.goal, xy) <= self.nav.goal_tolerance:   # reached already
                    continue
                cell = tuple(int(k) for k in grid.cell_of(np.array([f.goal]))[0])
            reachable.append((f, cell))
        self.status.frontiers = len(reachable)
        if not reachable:
            return None
        for i, (f, _) in enumerate(reachable):
            f.id = i
        choice = self._allocate(grid, xy, [f for f, _ in reachable], together=together) \
            if self.collab else None
        if choice is None:
            # Alone (or the allocator gave this robot nothing): the nearest by path.
            choice = min(range(len(reachable)), key=lambda i: tree.distance[reachable[i][1]])
        f, cell = reachable[choice]
        path, _ = tree.path(cell)
        return Plan("frontier", f.goal, path, since=now, inflate=tree.graph.inflate)

    def _look_plan(self, grid: OccupancyGrid, xy, tree, now) -> Plan | None:
        """The nearest patch no camera of the team has looked at (`sim.goals.look_plan`),
        away from given-up and visited goals and from teammates' goals. Without a camera,
        nothing: it could not see a victim."""
        if not self.resources["camera"]:
            return None
        return look_plan(grid, tree, now, viewed=self._team_viewed,
                         avoid=(*self.blacklist, *self.visited),
                         avoid_radius=self.nav.blacklist_radius,
                         teammate_goals=[m.goal for m in self.teammates.values()
                                         if m.goal is not None],
                         look_range=self.nav.look_range, min_area=self.nav.look_min_area)

    def _away_plan(self, xy, tree, now) -> Plan | None:
        """With nothing to do, out of the way of a teammate within `make_way`
        (`sim.goals.away_plan`; where they last said they were)."""
        if not self.collab:
            return None
        return away_plan(tree, xy, [m.position for m in self.teammates.values()], now,
                         make_way=self.nav.make_way)

    def _team_viewed(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: which world points (N, 2) this robot's camera, or a teammate's (as last
        heard), has looked at."""
        out = np.zeros(len(xy), bool)
        own = self.perception.viewed.to_grid() if len(self.perception.viewed.log_odds) else None
        for g in (own, *(m.viewed for m in self.teammates.values())):
            if g is not None:
                out |= g.at(xy) == FREE
        return out

    def _allocate(self, grid, xy, frontiers: list[Frontier], *,
                  together: bool = False) -> int | None:
        """This robot's frontier, of `frontiers`, by the strategy run for the team as this
        robot knows it. A teammate on its way to a victim or home is not available for a
        frontier and is left out. Left in, it owned the frontiers nearest it and was given
        one of them, which no robot then went to: the corridor to the far end of the house
        went unexplored while the robot nearest it went to the first victim found.

        Choosing on its own (this robot reached, gave up or lost its goal, or weighs a known
        victim again), a teammate with a plan, which it keeps, is busy: it owns its area
        still, but bids on nothing. Bidding, it won the frontiers it would have wanted had it
        been choosing too, and this robot was sent past it, to the far side. Choosing
        `together` (on a teammate's much-grown map, when the team's robots choose afresh at
        about the same moment), every teammate bids."""
        robots = [RobotState(self.id, tuple(xy), battery=self.battery, link=self.link,
                             resources=dict(self.resources), energy_per_m=self.energy_per_m)]
        for m in sorted(self.teammates.values(), key=lambda m: m.id):
            if m.task not in ("victim", "home") and grid.contains(np.array([m.position]))[0]:
                robots.append(RobotState(m.id, tuple(m.position), battery=m.battery,
                                         link=m.link, resources=dict(m.resources),
                                         energy_per_m=self.energy_per_m,
                                         busy=not together and m.task is not None))
        alloc = allocate(grid.data, robots, strategy=self.strategy,
                         resolution=grid.resolution, origin=grid.origin,
                         weights=self.weights, frontiers=frontiers,
                         access_point=self.access_point, sensor_range=self.nav.sensor_range,
                         distance=self.nav.distance)
        self.status.allocations += 1
        self.last_allocation = alloc
        mine = alloc.assignments.get(self.id)
        return None if mine is None else mine.id

    def _must_go_home(self, plan: Plan, xy) -> bool:
        """Can the battery still pay for the task and the way back to the start?"""
        if plan.kind == "home":
            return False
        there = plan.remaining(xy)
        back = math.dist(plan.goal, self.start[:2]) * 1.5
        return self.battery - self.energy_per_m * (there + back) < self.sim.battery.reserve

    # --- Driving ------------------------------------------------------------------------------

    def command(self, now: float, pose: tuple[float, float, float]) -> tuple[float, float]:
        """(v, w): the plan's path followed under the driving guard (`Driver.command`);
        standing, with no plan or retired, once a back-off is done."""
        plan = self.plan
        path = None if plan is None or self.status.retired else plan.path
        return self.driver.command(now, pose, path)

