"""The search-and-rescue mission: N robots explore a house until every victim is reached.

The loop is the world's: it moves the robots, runs their sensors and the radio, and hands each
robot's software (`sim.agent.Agent`) only what that robot would get. Ground truth is read
here for evaluation only (`_Evaluator`): when a victim counts as found and reached, coverage,
path lengths, contacts between robots.
"""

from __future__ import annotations

import base64
import contextlib
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from allocation import STRATEGIES, CostWeights
from allocation.planning import GridGraph
from digitize.atomic import atomic_open, ensure_output_dir, write_text
from digitize.grid import FREE, OCCUPIED, LogOddsGrid, OccupancyGrid
from digitize.merge import merge_grids
from digitize.trajectory import PoseHistory, Trajectory, planar_matrix, poses_from_planar
from sim.agent import Agent, Fidelity, NavConfig
from sim.camera import Camera
from sim.config import SimConfig
from sim.errors import ConfigError, SceneError, check_seed
from sim.lidar import DualLidar
from sim.radio import MessageBus, Radio
from sim.raycast import make_caster
from sim.robot import DiffDriveRobot, WheelOdometry
from sim.scene import (
    VICTIM_LENGTH,
    VICTIM_WIDTH,
    Scene,
    clearance,
    load_scene,
    reachability,
    truth_grid,
)
from sim.world import MAX_ROBOTS, World, connect, ray_mask

log = logging.getLogger(__name__)

TUNED_WEIGHTS = (0.608, 0.003, 0.190, 0.199)   # weights.yaml rounded; they sum to 1
EndReason = Literal["all_victims_reached", "nothing_left_to_search", "time_limit",
                    "no_robots_left"]


class Failure(BaseModel):
    """Robot `robot` loses `what` at `at_s`: everything (it stops dead) or its camera."""

    model_config = ConfigDict(extra="forbid")
    robot: int = Field(ge=0)
    at_s: float = Field(ge=0)
    what: Literal["robot", "camera"] = "robot"

    @classmethod
    def parse(cls, text: str) -> Failure:
        """'ROBOT@SECONDS' or 'ROBOT@SECONDS:camera'."""
        head, _, what = text.partition(":")
        robot, at, seconds = head.partition("@")
        if not at:
            raise ConfigError(f"--fail {text!r}: expected ROBOT@SECONDS[:camera], e.g. 1@60 or "
                              "1@60:camera")
        try:
            return cls(robot=int(robot), at_s=float(seconds), what=what or "robot")
        except ValueError as exc:
            raise ConfigError(f"--fail {text!r}: expected ROBOT@SECONDS[:camera] with ROBOT "
                              f">= 0 and SECONDS >= 0 ({_first_error(exc)})") from None


class MissionConfig(BaseModel):
    """What a mission is asked to do; saved with its outputs."""

    model_config = ConfigDict(extra="forbid")
    robots: int = Field(3, ge=1, le=MAX_ROBOTS)
    collab: bool = True
    strategy: str = "greedy"
    fidelity: Fidelity = "full"
    seed: int = Field(0, ge=0)
    max_minutes: float = Field(30.0, gt=0)
    explore_all: bool = Field(False, description="keep exploring after every victim is reached")
    reach_m: float = Field(1.0, gt=0, description="a victim is reached this close, in sight")
    # k1..k4 of the cost function, tuned by `mustaksheef tune-weights` (see the README; with
    # equal robots they seldom change a mission).
    weights: tuple[float, float, float, float] = TUNED_WEIGHTS
    failures: list[Failure] = []
    start_battery: list[float] | None = Field(
        None, description="each robot's charge at the start, as a share of a full battery")
    nav: NavConfig = NavConfig()
    fast_dt: float = Field(0.05, gt=0, le=0.05)
    fast_samples_2d: int = Field(720, gt=0, description="2D samples per turn, fast fidelity")
    fast_lidar_hz: float = Field(5.5, gt=0, description="2D turns per second, fast fidelity")
    fast_camera_hz: float = Field(1.0, gt=0)

    @field_validator("strategy")
    @classmethod
    def _known(cls, v):
        if v not in STRATEGIES:
            raise ValueError(f"must be one of {', '.join(STRATEGIES)}")
        return v


@dataclass
class MissionResult:
    summary: dict
    out: Path
    files: list[Path] = field(default_factory=list)


@dataclass
class _Robot:
    """The world's side of one robot, and its software."""

    index: int
    body: DiffDriveRobot
    agent: Agent
    lidar: DualLidar
    camera: Camera
    wheel_odometry: WheelOdometry
    truth: PoseHistory = field(default_factory=PoseHistory)    # world frame, evaluation only
    wheel: PoseHistory = field(default_factory=PoseHistory)    # odometry frame
    motion: PoseHistory | None = None                          # what the agent dead-reckons on
    energy_j: float = 0.0
    alive: bool = True
    next_image: float = 0.0
    idle_since: float | None = None
    path_m: float = 0.0
    contacts: int = 0


def run_mission(*, scene: Scene | str | Path, out: str | Path,
                mission: MissionConfig | None = None,
                sim: SimConfig | None = None,
                progress: Callable[[dict], None] | None = None, mcap: bool = False,
                watch: Callable[[float, MissionSnapshot], None] | None = None,
                sources: dict[str, str] | None = None) -> MissionResult:
    """Run one mission and write its outputs into `out` (see DESIGN.md, "Outputs of a run");
    with `mcap`, also out/run.mcap, the run as ROS 2 messages (`_Recording`). mission and sim
    default to `MissionConfig()` (3 collaborating robots, full fidelity) and `SimConfig()`;
    scene is a Scene or the path of its YAML file.

    watch(t, snapshot) is called after every step (a live viewer), and once more at the end
    with snapshot.done set; it reads what it wants from the snapshot, at its own pace.

    progress(state) is called about once per simulated second with sim_time_s, max_time_s,
    coverage, victims_reached and victims.
    """
    if isinstance(scene, (str, Path)):
        sources = sources or {"scene": str(scene)}
        scene = load_scene(scene)
    mission = mission or MissionConfig()
    sim = sim or SimConfig()
    _check(scene, mission)
    out = ensure_output_dir(out)
    wall_start = time.perf_counter()
    if mission.fidelity == "fast":
        sim = sim.model_copy(update={
            "dt": mission.fast_dt,
            "lidar_2d": sim.lidar_2d.model_copy(update={"samples": mission.fast_samples_2d,
                                                        "rate_hz": mission.fast_lidar_hz}),
            "camera": sim.camera.model_copy(update={
                "rate_hz": mission.fast_camera_hz, "width": sim.camera.width // 2,
                "height": sim.camera.height // 2, "min_pixels": 3})})
    starts = start_poses(scene, mission.robots, radius=sim.robot.radius, seed=mission.seed)
    world = World(connect(), scene)
    rng = np.random.default_rng([mission.seed, 1])
    robots = [_make_robot(k, world, start, scene, mission, sim) for k, start in enumerate(starts)]
    caster = make_caster(world, sim.raycast, threads=sim.threads)
    bus = MessageBus(Radio(scene, sim.radio), scene.access_point,
                     rng=np.random.default_rng([mission.seed, 2]))
    evaluator = _Evaluator(scene, world, robots, mission, sim)
    replay = _Replay()
    recording = _Recording(out / "run.mcap", robots, sim) if mcap else contextlib.nullcontext()
    clock = _Clock(wall_start)
    with recording as rec:
        snapshot = MissionSnapshot(robots, evaluator, bus) if watch is not None else None
        clock.lap("setup")
        run = _loop(robots, world, caster, bus, evaluator, replay, rec, mission, sim, rng,
                    progress, None if watch is None else (lambda t: watch(t, snapshot)), clock)
        if watch is not None:
            snapshot.done = True                   # the last look: the mission's end state
            watch(run.sim_time_s, snapshot)
        replay.record(run.sim_time_s, robots, evaluator, bus, final=True)
        if rec is not None:
            rec.team(run.sim_time_s, robots)   # the recording ends as the mission did
    summary = evaluator.summary(run, bus, starts, wall_start, sources)
    files = _write_outputs(out, robots, evaluator, summary, replay, mission, sim, sources)
    if rec is not None:
        files.append(out / "run.mcap")
    summary["wall_time_s"] = round(time.perf_counter() - wall_start, 2)
    clock.lap("outputs")
    summary["wall_time_by_phase_s"] = {k: round(v, 2) for k, v in clock.spent.items()}
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    files.append(out / "summary.json")
    return MissionResult(summary, out, files)


def _check(scene: Scene, mission: MissionConfig) -> None:
    if not scene.victims and not mission.explore_all:
        raise SceneError(f"scene {scene.name!r} has no victims to search for (map it with "
                         "--explore-all)")
    if mission.start_battery is not None:
        if len(mission.start_battery) != mission.robots:
            raise ConfigError(f"start_battery: {len(mission.start_battery)} values for "
                              f"{mission.robots} robots")
        if not all(0 <= b <= 1 for b in mission.start_battery):
            raise ConfigError("start_battery: each must be within [0, 1]")
    for f in mission.failures:
        if f.robot >= mission.robots:
            raise ConfigError(f"--fail {f.robot}@{f.at_s:g}: there is no robot_{f.robot} "
                              f"(robots are numbered 0-{mission.robots - 1})")


def start_poses(scene: Scene, n: int, *, radius: float, seed: int
                ) -> list[tuple[float, float, float]]:
    """The scene's start poses, and for more robots, free places near them: at least 0.5 m
    from every other start, with room to turn, nearest to the given ones first."""
    seed = check_seed(seed)
    given = [tuple(map(float, p)) for p in scene.robots[:n]]
    if n <= len(given):
        return given
    grid = truth_grid(scene)
    room = clearance(grid)
    rows, cols = np.nonzero(room >= radius + 0.05)
    xs, ys = grid.centers()
    candidates = np.stack([xs[cols], ys[rows]], axis=1)
    rng = np.random.default_rng([seed, 3])
    candidates = candidates[rng.permutation(len(candidates))]  # ties broken by the seed
    anchor = np.array([p[:2] for p in given])
    order = np.argsort(np.min(np.linalg.norm(candidates[:, None] - anchor[None], axis=2),
                              axis=1), kind="stable")
    out = list(given)
    for c in candidates[order]:
        if all(math.dist(c, p[:2]) >= 0.5 for p in out):
            out.append((float(c[0]), float(c[1]), given[len(out) % len(given)][2]))
            if len(out) == n:
                return out
    raise SceneError(f"scene {scene.name!r}: no room for {n} robots to start")


def _make_robot(k, world, start, scene, mission: MissionConfig, sim: SimConfig) -> _Robot:
    body = DiffDriveRobot(world, start, config=sim.robot, wheels=sim.wheels,
                          rng=np.random.default_rng([mission.seed, 10, k]))
    odometry = WheelOdometry(sim.wheels)
    odometry.update(body.encoder_ticks())
    truth, wheel = PoseHistory(), PoseHistory()
    truth.append(0.0, body.pose)
    wheel.append(0.0, odometry.pose)
    if mission.fidelity == "full":
        motion = wheel
    else:
        motion = PoseHistory()   # the true motion in the odometry frame: fast fidelity's pose
        motion.append(0.0, (0.0, 0.0, 0.0))
    battery = sim.battery
    energy_per_m = (battery.idle_w + battery.drive_w) / mission.nav.speed / \
        (battery.capacity_wh * 3600)
    agent = Agent(k, start=start, sim=sim, nav=mission.nav, fidelity=mission.fidelity,
                  collab=mission.collab, strategy=mission.strategy,
                  weights=CostWeights(*mission.weights), access_point=scene.access_point,
                  energy_per_m=energy_per_m, motion=motion)
    lidar = DualLidar(sim.lidar_2d, sim.lidar_3d if mission.fidelity == "full" else None)
    camera = Camera(world.client, sim.camera)
    charge = 1.0 if mission.start_battery is None else mission.start_battery[k]
    agent.battery = charge
    return _Robot(k, body, agent, lidar, camera, odometry, truth, wheel, motion,
                  energy_j=charge * battery.capacity_wh * 3600,
                  next_image=k * 0.1 / sim.camera.rate_hz)


@dataclass
class _Run:
    sim_time_s: float
    ended_because: EndReason


PHASES = ("setup", "drive", "sense", "map", "radio", "decide", "evaluate", "outputs")


class _Clock:
    """Wall time by phase of the mission (PHASES), for `wall_time_by_phase_s`: where a run's
    time goes. sense is the simulated sensors (ray casting, rendering), map the robots' own
    processing of what they sensed (odometry, fusion, grid, detection)."""

    def __init__(self, start: float):
        self.spent = dict.fromkeys(PHASES, 0.0)
        self._last = start

    def lap(self, phase: str) -> None:
        """The time since the last lap was spent on `phase`."""
        now = time.perf_counter()
        self.spent[phase] += now - self._last
        self._last = now


def _loop(robots: list[_Robot], world, caster, bus: MessageBus, evaluator: _Evaluator,
          replay: _Replay, rec: _Recording | None, mission: MissionConfig, sim: SimConfig, rng,
          progress, watch, clock: _Clock) -> _Run:
    dt, max_time = sim.dt, mission.max_minutes * 60
    failures = sorted(mission.failures, key=lambda f: f.at_s)
    battery = sim.battery
    step, t = 0, 0.0
    while True:
        # 1. Drive: each robot's software steers on its own pose estimate.
        step += 1
        t_next = step * dt
        for r in robots:
            if not r.alive:
                continue
            pose_est = r.agent.pose(t)
            v, w = r.agent.command(t, pose_est)
            before = r.body.pose
            moved = r.body.step(v, w, dt)
            r.wheel_odometry.update(r.body.encoder_ticks())
            r.truth.append(t_next, r.body.pose)
            r.wheel.append(t_next, r.wheel_odometry.pose)
            if r.motion is not r.wheel:
                r.motion.append(t_next, _relative(r.agent.start, r.body.pose))
            r.path_m += math.dist(before[:2], r.body.pose[:2])
            if moved.by_robot is not None:
                r.contacts += 1
            r.energy_j -= (battery.idle_w + battery.drive_w * abs(v) / sim.robot.max_speed) * dt
            r.agent.battery = max(r.energy_j, 0.0) / (battery.capacity_wh * 3600)
        t = t_next
        clock.lap("drive")
        # 2. Sense: LiDAR sweeps as they finish, camera images at the camera's rate.
        for r in robots:
            if not r.alive:
                continue
            sweeps = r.lidar.poll(t, r.truth, caster, robot=r.index, rng=rng)
            clock.lap("sense")
            for sweep in sweeps:
                r.agent.on_sweep(sweep)
            if rec is not None and sweeps:
                rec.sensed(r, sweeps, t)
            clock.lap("map")
            if t >= r.next_image:
                r.next_image += 1.0 / sim.camera.rate_hz
                image = r.camera.capture(t, r.body.pose)
                clock.lap("sense")
                r.agent.on_detections(t, r.camera.detect(image))
                r.agent.on_view(t, r.camera.sight(image, mission.nav.look_range))
                clock.lap("map")
        # 3. Radio: where everyone is, the links they measure, what arrives, what they send.
        # From the first step: a robot not yet on the network is sent nothing (the first
        # state and map messages went to no one, and the first goals were chosen without
        # word of any teammate).
        if (step - 1) % max(int(round(0.25 / dt)), 1) == 0:
            for r in robots:
                if r.alive:
                    bus.move(r.index, r.body.pose[:2])
                    r.agent.link = bus.uplink(r.index)
        for message in bus.receive(t):
            if isinstance(message.dst, int) and robots[message.dst].alive:
                robots[message.dst].agent.on_message(message.src, message.kind,
                                                     message.payload, t)
        clock.lap("radio")
        # 4. Decide: keep or replace each robot's goal.
        for r in robots:
            if not r.alive:
                continue
            pose_est = r.agent.pose(t)
            for kind, payload, size in r.agent.outbox(t, pose_est):
                bus.broadcast(t, r.index, kind, payload, size=size)
            r.agent.forget_stale(t)
            r.agent.decide(t, pose_est)
            busy = not r.agent.status.idle or r.agent.status.retired
            r.idle_since = None if busy else (r.idle_since if r.idle_since is not None else t)
        clock.lap("decide")
        # 5. The world's events and the evaluation.
        while failures and failures[0].at_s <= t:
            _fail(failures.pop(0), robots, bus, t)
        evaluator.step(t)
        if step % max(int(round(0.5 / dt)), 1) == 0:
            replay.record(t, robots, evaluator, bus)
        if rec is not None and step % max(int(round(rec.map_period_s / dt)), 1) == 0:
            rec.team(t, robots)
        if progress is not None and step % max(int(round(1.0 / dt)), 1) == 0:
            progress(evaluator.progress(t, max_time))
        if watch is not None:
            watch(t)
        ended = _ended(robots, evaluator, mission, t, max_time)
        clock.lap("evaluate")
        if ended is not None:
            if progress is not None:
                progress(evaluator.progress(t, max_time))
            return _Run(t, ended)


def _fail(failure: Failure, robots: list[_Robot], bus: MessageBus, t: float) -> None:
    r = robots[failure.robot]
    if failure.what == "robot":
        r.alive = False          # stops where it is, an obstacle; silent on the radio
        r.agent.plan = None
        bus.silence(r.index)
    else:
        r.agent.resources["camera"] = False
    r.agent.status.events.append(f"{t:.1f} s: {failure.what} failed")
    log.info("robot_%d: %s failed at %.1f s", r.index, failure.what, t)


def _ended(robots: list[_Robot], evaluator: _Evaluator, mission: MissionConfig, t: float,
           max_time: float) -> EndReason | None:
    if not mission.explore_all and evaluator.all_reached():
        return "all_victims_reached"
    active = [r for r in robots if r.alive and not r.agent.status.retired]
    if not active:
        return "no_robots_left"
    # Exhausted: every working robot has had nothing it can reach (no frontier, and nothing
    # its camera has yet to look at) for a while.
    patience = 2.5 * mission.nav.replan_s
    if all(r.idle_since is not None and t - r.idle_since >= patience for r in active):
        return "nothing_left_to_search"
    if t >= max_time:
        return "time_limit"
    return None


def _relative(start, pose) -> tuple[float, float, float]:
    x0, y0, yaw0 = start
    c, s = math.cos(yaw0), math.sin(yaw0)
    dx, dy = pose[0] - x0, pose[1] - y0
    return c * dx + s * dy, -s * dx + c * dy, math.remainder(pose[2] - yaw0, 2 * math.pi)


class _Evaluator:
    """Ground truth, for evaluation only: victims found and reached, coverage, T_90."""

    def __init__(self, scene: Scene, world: World, robots: list[_Robot],
                 mission: MissionConfig, sim: SimConfig):
        self.scene, self.world, self.robots = scene, world, robots
        self.mission, self.sim = mission, sim
        grid = truth_grid(scene, include_victims=True)
        reach = reachability(grid, sim.robot.radius)
        area = (grid.data == FREE) & ~reach.unreachable
        xs, ys = grid.centers()
        gx, gy = np.meshgrid(xs, ys)
        self._cells = np.stack([gx[area], gy[area]], axis=1)
        self.truth_grid = grid
        self.victims = [{"found": False, "time_s": None, "robot": None, "position": None,
                         "found_time_s": None, "found_by": None}
                        for _ in scene.victims]
        self.unreachable = self._unreachable_victims(grid)
        self.coverage = 0.0
        self.robot_coverage = [0.0] * len(robots)
        self.t90: float | None = None
        self._next_coverage = 0.0
        self._lookup: dict[int, tuple] = {}   # robot -> (its grid's extent, where _cells lie)

    def _unreachable_victims(self, grid) -> list[int]:
        """Victims with no place within reach_m that a robot can drive to from its start."""
        room = clearance(grid) >= self.sim.robot.radius
        labels, _ = ndimage.label(room, structure=np.ones((3, 3)))
        starts = grid.cell_of(np.array([r.body.pose[:2] for r in self.robots]))
        ok = labels[starts[:, 0], starts[:, 1]]
        drivable = np.isin(labels, ok[ok > 0])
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
            self._measure_coverage(t)

    def _in_sight(self, r: _Robot, victim) -> bool:
        """Nothing but the victim between the robot's camera and the victim's body."""
        x, y = r.body.pose[:2]
        target = _nearest_on_footprint(victim, (x, y))
        camera_z = self.sim.camera.mount[2]
        hit = self.world.client.rayTestBatch(
            [[x, y, camera_z]], [[target[0], target[1], 0.1]],
            collisionFilterMask=ray_mask(r.index))[0]
        return hit[0] < 0 or self.world.material_of.get(hit[0]) == "victim" or hit[2] > 0.98

    def _measure_coverage(self, t: float) -> None:
        known = np.zeros(len(self._cells), bool)
        for r in self.robots:
            grid = r.agent.mapper.grid
            if not len(grid.log_odds):
                continue
            mine = self._known(r.index, grid)
            self.robot_coverage[r.index] = float(mine.mean())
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
        record of where it looked, `Agent.viewed`)."""
        seen = np.zeros(len(self._cells), bool)
        for r in self.robots:
            if len(r.agent.viewed.log_odds):
                seen |= r.agent.viewed.to_grid().at(self._cells) == FREE
        return float(seen.mean()) if len(seen) else 0.0

    def all_reached(self) -> bool:
        return all(v["time_s"] is not None for v in self.victims)

    def progress(self, t: float, max_time: float) -> dict:
        return {"sim_time_s": t, "max_time_s": max_time, "coverage": self.coverage,
                "victims_reached": sum(v["time_s"] is not None for v in self.victims),
                "victims": len(self.victims)}

    def summary(self, run: _Run, bus: MessageBus, starts, wall_start: float, sources) -> dict:
        self._measure_coverage(run.sim_time_s)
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
        union = max(self.coverage, 1e-9)
        return {
            "scene": self.scene.name, "robots": m.robots, "collab": m.collab,
            "strategy": m.strategy if m.collab else "nearest (own map)",
            "fidelity": m.fidelity,
            "pose_source": "lidar odometry (KISS-ICP, wheel prior)" if m.fidelity == "full"
            else "simulator truth (fast fidelity)",
            "seed": m.seed, "victims": victims,
            "max_duration_s": max(times) if times and None not in times else None,
            "coverage": round(self.coverage, 4), "t90_s": self.t90,
            "camera_coverage": round(self.camera_coverage(), 4),
            "path_length_m": [round(r.path_m, 2) for r in self.robots],
            "robot_coverage": [round(c, 4) for c in self.robot_coverage],
            "overlap_rate": round(sum(self.robot_coverage) / union - 1, 4),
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


class _Replay:
    """What the viewer replays: poses, goals and paths every half second, the team's map and
    the victims reported every `map_period_s`, and events."""

    map_period_s = 2.0

    def __init__(self):
        self.lines: list[str] = []
        self._next_map = 0.0

    def record(self, t: float, robots: list[_Robot], evaluator: _Evaluator,
               bus: MessageBus, *, final: bool = False) -> None:
        entry = {"t": round(t, 2), "coverage": round(evaluator.coverage, 4),
                 "victims_reached": sum(v["time_s"] is not None for v in evaluator.victims),
                 "messages": {"sent": bus.sent, "delivered": bus.delivered, "lost": bus.lost},
                 "robots": []}
        for r in robots:
            plan = r.agent.plan
            entry["robots"].append({
                "id": r.index, "alive": r.alive, "truth": [round(v, 3) for v in r.body.pose],
                "estimate": [round(v, 3) for v in r.agent.pose(t)],
                "battery": round(r.agent.battery, 4),
                "goal": None if plan is None else [round(v, 3) for v in plan.goal],
                "task": None if plan is None else plan.kind,
                "path": [] if plan is None else np.round(plan.path[::4], 2).tolist()})
        if t >= self._next_map or final:
            self._next_map = t + self.map_period_s
            grid = team_map(robots)
            if grid is not None:
                ok, png = cv2.imencode(".png", (grid.data.astype(np.int16) + 1).astype(np.uint8))
                entry["grid"] = {"origin": list(grid.origin), "resolution": grid.resolution,
                                 "png": base64.b64encode(png.tobytes()).decode("ascii")}
            entry["victims"] = np.round(reported_victims(robots), 3).tolist()
        self.lines.append(json.dumps(entry))


class MissionSnapshot:
    """What a live viewer may read of a running mission: the robots' own estimates, maps and
    reports, and the evaluation's figures (coverage, victims reached), never the truth."""

    def __init__(self, robots: list[_Robot], evaluator: _Evaluator, bus: MessageBus):
        self._robots, self._evaluator, self._bus = robots, evaluator, bus
        self.done = False          # True on the last call, after the mission ended

    def status(self, t: float) -> dict:
        e = self._evaluator
        return {"t": t, "coverage": e.coverage,
                "victims_reached": sum(v["time_s"] is not None for v in e.victims),
                "victims": len(e.victims), "messages_lost": self._bus.lost,
                "messages_sent": self._bus.sent}

    def robots(self, t: float, *, trajectories: bool = True) -> list[dict]:
        """Each robot's pose, goal, path and battery; with `trajectories`, also the path it
        drove (the costly part, growing with the mission)."""
        out = []
        for r in self._robots:
            plan = r.agent.plan
            track = r.agent.mapper.trajectory() if trajectories else None
            out.append({"id": r.index, "pose": tuple(r.agent.pose(t)), "alive": r.alive,
                        "battery": r.agent.battery,
                        "goal": None if plan is None else tuple(plan.goal),
                        "path": np.empty((0, 2)) if plan is None else plan.path,
                        "trajectory": track.poses[:, :2, 3] if track is not None and len(track)
                        else np.empty((0, 2))})
        return out

    def grid(self) -> OccupancyGrid | None:
        return team_map(self._robots)

    def victims(self) -> np.ndarray:
        return reported_victims(self._robots)

    def clouds(self) -> dict[int, tuple[np.ndarray, dict[str, np.ndarray]]]:
        return {r.index: r.agent.mapper.cloud.cloud() for r in self._robots}


def team_map(robots: list[_Robot]) -> OccupancyGrid | None:
    """The robots' own grids merged: the team's map, as a viewer or a recording shows it."""
    grids = [r.agent.mapper.grid.to_grid() for r in robots
             if len(r.agent.mapper.grid.log_odds)]
    return merge_grids([(g, np.eye(4)) for g in grids]) if grids else None


def reported_victims(robots: list[_Robot]) -> np.ndarray:
    """(N, 2) the victims the robots have detected (their reports, not the truth), those within
    victim_merge of each other counted once."""
    merge_m = robots[0].agent.nav.victim_merge
    victims: list[np.ndarray] = []
    for r in robots:
        for track in r.agent.victims:
            if all(np.linalg.norm(track.position - v) > merge_m for v in victims):
                victims.append(track.position)
    return np.array(victims, dtype=np.float64).reshape(-1, 2)


class _Recording:
    """The mission as ROS 2 messages (digitize.ros): each robot's sweeps, its own pose estimate
    as /robot_k/odom with /tf, its wheel odometry, and every map_period_s the team's merged
    map and the victims the robots have detected (their reports, not the truth)."""

    map_period_s = 2.0

    def __init__(self, path: Path, robots: list[_Robot], sim: SimConfig):
        from digitize.ros import McapRecorder

        self._rec = McapRecorder(path, scan_columns=sim.lidar_2d.samples)
        self._T_map_odom = [planar_matrix(*r.agent.start) for r in robots]

    def __enter__(self) -> _Recording:
        self._rec.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._rec.__exit__(*exc)

    def sensed(self, r: _Robot, sweeps, t: float) -> None:
        self._rec.odometry_history(r.index, r.wheel)
        for sweep in sweeps:
            self._rec.sweep(r.index, sweep)
        T_odom_map = np.linalg.inv(self._T_map_odom[r.index])
        self._rec.odometry(r.index, t, T_odom_map @ planar_matrix(*r.agent.pose(t)),
                           T_map_odom=self._T_map_odom[r.index])

    def team(self, t: float, robots: list[_Robot]) -> None:
        grid = team_map(robots)
        if grid is not None:
            self._rec.grid(t, grid)
        self._rec.victims(t, reported_victims(robots))


def _first_error(exc: Exception) -> str:
    errors = getattr(exc, "errors", None)
    return errors()[0]["msg"] if callable(errors) else str(exc)


def _write_outputs(out: Path, robots: list[_Robot], evaluator: _Evaluator, summary: dict,
                   replay: _Replay, mission: MissionConfig, sim: SimConfig, sources
                   ) -> list[Path]:
    """Every file of DESIGN.md's list; each written to a temporary name, then renamed."""
    from digitize.pcd import write_pcd
    from digitize.trajectory import write_tum
    from sim.picture import draw_partition

    files = []
    clouds = []
    for r in robots:
        points, fields = r.agent.mapper.cloud.cloud()
        write_pcd(out / f"robot_{r.index}.pcd", points, fields=fields)
        clouds.append((points, fields))
        estimate = r.agent.mapper.trajectory()
        truth_xy = r.truth.at(estimate.stamps)
        write_tum(out / f"trajectory_{r.index}_est.tum", estimate)
        write_tum(out / f"trajectory_{r.index}_gt.tum",
                  Trajectory(estimate.stamps, poses_from_planar(*truth_xy.T)))
        files += [out / f"robot_{r.index}.pcd", out / f"trajectory_{r.index}_est.tum",
                  out / f"trajectory_{r.index}_gt.tum"]
        summary.setdefault("ate_rmse_m", []).append(_ate(estimate, truth_xy))
    merged_points, merged_fields, merge_note = _merged_cloud(robots, clouds, mission)
    summary["merge"] = merge_note
    write_pcd(out / "merged.pcd", merged_points, fields=merged_fields)
    team = team_map(robots)
    if team is None:   # ended before the first sweep: nothing is known yet
        team = OccupancyGrid(np.full((1, 1), -1, np.int8), robots[0].agent.mapper.grid.resolution,
                             (0.0, 0.0))
    team.save(out)
    draw_partition(out / "partition.png", team, robots, scene=evaluator.scene)
    files += [out / "merged.pcd", out / "map.pgm", out / "map.yaml", out / "partition.png"]
    with atomic_open(out / "replay.jsonl", "w") as f:
        header = {"scene": evaluator.scene.name, "robots": len(robots),
                  "fidelity": mission.fidelity, "collab": mission.collab,
                  "victims": [list(v.position) for v in evaluator.scene.victims]}
        f.write(json.dumps(header) + "\n")
        for line in replay.lines:
            f.write(line + "\n")
        for r in robots:
            for event in r.agent.status.events:
                f.write(json.dumps({"robot": r.index, "event": event}) + "\n")
    used = {"mission": mission.model_dump(mode="json"), **(sources or {}),
            "sim": sim.model_dump(mode="json")}
    write_text(out / "config.yaml", yaml.safe_dump(used, sort_keys=False))
    files += [out / "replay.jsonl", out / "config.yaml"]
    return files


def _ate(estimate: Trajectory, truth_xy: np.ndarray) -> float | None:
    """RMSE of the estimated positions against the true ones (same world frame: no alignment,
    the start pose is known)."""
    if len(estimate) == 0:
        return None
    err = estimate.poses[:, :2, 3] - truth_xy[:, :2]
    return round(float(np.sqrt((err ** 2).sum(axis=1).mean())), 4)


def _merged_cloud(robots, clouds, mission: MissionConfig):
    """All robots' clouds in the world frame. The maps already share it through the known start
    poses; at full fidelity merge_maps refines each against the others and its evidence is
    kept (a map it cannot place stays at its known pose)."""
    transforms = [np.eye(4) for _ in robots]
    note = {"method": "known start poses"}
    usable = [k for k, (p, _) in enumerate(clouds) if len(p) >= 100]
    if mission.fidelity == "full" and len(usable) >= 2:
        from digitize.merge import MergeError, RobotMap, merge_maps, report
        try:
            result = merge_maps([RobotMap(clouds[k][0], clouds[k][1]["intensity"])
                                 for k in usable], initial=[np.eye(4)] * len(usable),
                                names=[f"robot_{k}" for k in usable])
        except MergeError as exc:
            note["refinement"] = f"not refined: {exc}"
        else:
            for k, T in zip(usable, result.transforms, strict=True):
                if T is not None:
                    transforms[k] = T
            note = {"method": "known start poses, refined by merge_maps",
                    **report(result, [f"robot_{k}" for k in usable])}
    parts = []
    for k, (points, _) in enumerate(clouds):
        T = transforms[k]
        parts.append((points @ T[:3, :3].T + T[:3, 3]).astype(np.float32))
    fields = {name: np.concatenate([f[name] for _, f in clouds])
              for name in ("intensity", "first_seen")}
    fields["robot"] = np.concatenate([np.full(len(p), k, np.uint8)
                                      for k, (p, _) in enumerate(clouds)])
    return np.concatenate(parts), fields, note
