"""The search-and-rescue mission: N robots explore a house until every victim is reached.

The loop is the world's: it moves the robots, runs their sensors and the radio, and hands each
robot's software (`sim.agent.Agent`) only what that robot would get. Ground truth is read
for evaluation only (`sim.evaluation.Evaluator`): when a victim counts as found and reached,
coverage, path lengths, contacts between robots.
"""

from __future__ import annotations

import base64
import contextlib
import json
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
)

from allocation import STRATEGIES, CostWeights
from digitize.atomic import ensure_output_dir, write_text
from digitize.grid import OccupancyGrid
from digitize.mapping import CloudKind
from digitize.trajectory import PoseHistory, planar_matrix
from sim.agent import Agent, Fidelity
from sim.camera import Camera
from sim.config import NavConfig, SimConfig, read_run_config
from sim.errors import ConfigError, SceneError
from sim.evaluation import Evaluator
from sim.lidar import DualLidar
from sim.outputs import team_map, write_outputs
from sim.radio import MessageBus, Radio
from sim.raycast import make_caster
from sim.robot import DiffDriveRobot, WheelOdometry
from sim.scene import Scene, load_scene, start_poses
from sim.world import MAX_ROBOTS, World, connect
from sim.yamlio import describe
from sim.yamlio import message as first_message

log = logging.getLogger(__name__)

TUNED_WEIGHTS = (0.608, 0.003, 0.190, 0.199)   # weights.yaml rounded; they sum to 1
EndReason = Literal["all_victims_reached", "nothing_left_to_search", "time_limit",
                    "no_robots_left"]


class Failure(BaseModel):
    """Robot `robot` loses `what` at `at_s`: everything (it stops dead) or its camera."""

    model_config = ConfigDict(extra="forbid")
    robot: int = Field(ge=0)
    at_s: float = Field(ge=0, allow_inf_nan=False)   # inf: a failure asked for and never run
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
                              f">= 0 and SECONDS a time >= 0 ({_first_error(exc)})") from None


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
    cloud: CloudKind = Field("static", description="what robot_<k>.pcd and merged.pcd hold: "
                             "the static cloud, or every return")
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
            raise ValueError(f"{v!r} is not one of {', '.join(STRATEGIES)}")
        return v

    @field_validator("failures")
    @classmethod
    def _of_robots(cls, v, info: ValidationInfo):
        robots = info.data.get("robots")
        for f in v:
            if robots is not None and f.robot >= robots:
                raise ValueError(f"{f.robot}@{f.at_s:g} names no robot_{f.robot} (robots are "
                                 f"numbered 0-{robots - 1})")
        return v

    @field_validator("start_battery")
    @classmethod
    def _one_each(cls, v, info: ValidationInfo):
        robots = info.data.get("robots")
        if v is not None and robots is not None and len(v) != robots:
            raise ValueError(f"{len(v)} values for {robots} robots")
        if v is not None and not all(0 <= b <= 1 for b in v):
            raise ValueError("each must be within [0, 1]")
        return v


@dataclass
class MissionFile:
    """What a `mission --config` file holds: the simulation config, the mission's own fields
    (a mapping, for the command's flags to override before it is validated) and the scene
    it names, if any."""

    sim: SimConfig
    mission: dict
    scene: str | None = None


def load_mission_file(path: str | Path | None) -> MissionFile:
    """A `mission --config` file: a mission's own config.yaml (its `mission:` and `sim:`
    sections and the `scene:` it ran on, each optional), or, as `scan --config` takes, the
    simulation config's fields alone. None: the defaults. Problems raise `ConfigError` with
    the file and the field."""
    raw = read_run_config(path, ("mission", "sim", "scene"))
    mission, scene = raw.get("mission"), raw.get("scene")
    mission = {} if mission is None else mission
    if not isinstance(mission, dict):
        raise ConfigError(f"{path}: mission: expected a mapping of MissionConfig's fields, got "
                          f"{type(mission).__name__}")
    if scene is not None and not isinstance(scene, str):
        raise ConfigError(f"{path}: scene: expected the scene file's path, got "
                          f"{type(scene).__name__}")
    return MissionFile(raw.get("sim", SimConfig()), mission, scene)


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

    def drive(self, t: float, t_next: float, sim: SimConfig) -> None:
        """One step (`sim.dt`), t to t_next: the command the software gives on its pose
        estimate, the body's motion, the wheels' and the truth's record of it, the energy it
        takes."""
        v, w = self.agent.command(t, self.agent.pose(t))
        before = self.body.pose
        moved = self.body.step(v, w, sim.dt)
        self.wheel_odometry.update(self.body.encoder_ticks())
        self.truth.append(t_next, self.body.pose)
        self.wheel.append(t_next, self.wheel_odometry.pose)
        if self.motion is not self.wheel:
            self.motion.append(t_next, _relative(self.agent.start, self.body.pose))
        self.path_m += math.dist(before[:2], self.body.pose[:2])
        if moved.by_robot is not None:
            self.contacts += 1
        battery = sim.battery
        self.energy_j -= (battery.idle_w + battery.drive_w * abs(v) / sim.robot.max_speed) * sim.dt
        self.agent.battery = max(self.energy_j, 0.0) / (battery.capacity_wh * 3600)

    def sense(self, t: float, caster, rng, rec: _Recording | None, clock: _Clock, *,
              sim: SimConfig, look_range: float) -> None:
        """The LiDAR sweeps finished by `t` and, at the camera's rate, an image, handed to the
        software (`clock`: the simulated sensors are "sense", its processing "map")."""
        sweeps = self.lidar.poll(t, self.truth, caster, robot=self.index, rng=rng)
        clock.lap("sense")
        for sweep in sweeps:
            self.agent.on_sweep(sweep)
        if rec is not None and sweeps:
            rec.sensed(self, sweeps, t)
        clock.lap("map")
        if t >= self.next_image:
            self.next_image += 1.0 / sim.camera.rate_hz
            image = self.camera.capture(t, self.body.pose)
            clock.lap("sense")
            self.agent.on_detections(t, self.camera.detect(image))
            self.agent.on_view(t, self.camera.sight(image, look_range))
            clock.lap("map")

    def decide(self, t: float, bus: MessageBus) -> None:
        """What the software sends, whom it has lost, and its goal kept or replaced."""
        pose_est = self.agent.pose(t)
        for kind, payload, size in self.agent.outbox(t, pose_est):
            bus.broadcast(t, self.index, kind, payload, size=size)
        self.agent.forget_stale(t)
        self.agent.decide(t, pose_est)
        busy = not self.agent.status.idle or self.agent.status.retired
        self.idle_since = None if busy else (self.idle_since if self.idle_since is not None
                                             else t)


def run_mission(*, scene: Scene | str | Path, out: str | Path,
                mission: MissionConfig | Mapping | None = None,
                sim: SimConfig | Mapping | None = None,
                progress: Callable[[dict], None] | None = None, mcap: bool = False,
                watch: Callable[[float, MissionSnapshot], None] | None = None,
                sources: dict[str, str] | None = None) -> MissionResult:
    """Run one mission and write its outputs into `out` (see DESIGN.md, "Outputs of a run");
    with `mcap`, also out/run.mcap, the run as ROS 2 messages (`_Recording`). mission and sim
    default to `MissionConfig()` (3 collaborating robots, full fidelity) and `SimConfig()`, or
    are given as those or as mappings of their fields; scene is a Scene or the path of its YAML
    file.

    watch(t, snapshot) is called after every step (a live viewer), and once more at the end
    with snapshot.done set; it reads what it wants from the snapshot, at its own pace.

    progress(state) is called about once per simulated second with sim_time_s, max_time_s,
    coverage, victims_reached and victims.
    """
    if isinstance(scene, (str, Path)):
        sources = sources or {"scene": str(scene)}
        scene = load_scene(scene)
    if not isinstance(scene, Scene):
        raise SceneError(f"scene must be a Scene or the path of its YAML file, got "
                         f"{type(scene).__name__}")
    mission = _config("mission", mission, MissionConfig)
    sim = _config("sim", sim, SimConfig)
    _check(scene, mission)
    out = ensure_output_dir(out)
    wall_start = time.perf_counter()
    given_sim = sim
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
    evaluator = Evaluator(scene, world, robots, mission, sim)
    replay = _Replay()
    recording = _Recording(out / "run.mcap", robots, sim) if mcap else contextlib.nullcontext()
    clock = _Clock(wall_start)
    with recording as rec:
        snapshot = (MissionSnapshot(robots, evaluator, bus, cloud=mission.cloud)
                    if watch is not None else None)
        clock.lap("setup")
        run = _loop(robots, caster, bus, evaluator, replay, rec, mission, sim, rng,
                    progress, None if watch is None else (lambda t: watch(t, snapshot)), clock)
        if watch is not None:
            snapshot.done = True                   # the last look: the mission's end state
            watch(run.sim_time_s, snapshot)
        replay.record(run.sim_time_s, robots, evaluator, bus, final=True)
        if rec is not None:
            rec.team(run.sim_time_s, robots)   # the recording ends as the mission did
    summary = evaluator.summary(run, bus, starts, wall_start, sources)
    files = write_outputs(out, robots, evaluator, summary, replay, mission, given_sim, sources)
    if rec is not None:
        files.append(out / "run.mcap")
    summary["wall_time_s"] = round(time.perf_counter() - wall_start, 2)
    clock.lap("outputs")
    summary["wall_time_by_phase_s"] = {k: round(v, 2) for k, v in clock.spent.items()}
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    files.append(out / "summary.json")
    return MissionResult(summary, out, files)


def _config(name: str, value, kind: type[BaseModel]):
    """`value` as a `kind`: itself, the default for None, or validated from a mapping of its
    fields (what a YAML or JSON file gives)."""
    if value is None:
        return kind()
    if isinstance(value, kind):
        return value
    if isinstance(value, Mapping):
        try:
            return kind.model_validate(value)
        except ValidationError as exc:
            raise ConfigError(describe(exc, name)) from None
    raise ConfigError(f"{name} must be a {kind.__name__} or a mapping of its fields, got "
                      f"{type(value).__name__}")


def _check(scene: Scene, mission: MissionConfig) -> None:
    if not scene.victims and not mission.explore_all:
        raise SceneError(f"scene {scene.name!r} has no victims to search for (map it with "
                         "--explore-all)")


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


def _loop(robots: list[_Robot], caster, bus: MessageBus, evaluator: Evaluator,
          replay: _Replay, rec: _Recording | None, mission: MissionConfig, sim: SimConfig, rng,
          progress, watch, clock: _Clock) -> _Run:
    dt, max_time = sim.dt, mission.max_minutes * 60
    failures = sorted(mission.failures, key=lambda f: f.at_s)
    step, t = 0, 0.0
    while True:
        # 1. Drive: each robot's software steers on its own pose estimate.
        step += 1
        t_next = step * dt
        for r in robots:
            if r.alive:
                r.drive(t, t_next, sim)
        t = t_next
        clock.lap("drive")
        # 2. Sense: LiDAR sweeps as they finish, camera images at the camera's rate.
        for r in robots:
            if r.alive:
                r.sense(t, caster, rng, rec, clock, sim=sim, look_range=mission.nav.look_range)
        # 3. Radio: where everyone is and the links they measure (from the first step, each
        # quarter second), what arrives; what they send is step 4's.
        _radio(robots, bus, t, measure=(step - 1) % max(int(round(0.25 / dt)), 1) == 0)
        clock.lap("radio")
        # 4. Decide: keep or replace each robot's goal.
        for r in robots:
            if r.alive:
                r.decide(t, bus)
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
            evaluator.measure_coverage(t)   # the end's, for the summary and the last frames
            if progress is not None:
                progress(evaluator.progress(t, max_time))
            return _Run(t, ended)


def _radio(robots: list[_Robot], bus: MessageBus, t: float, *, measure: bool) -> None:
    """With `measure`, each robot's place on the network and its uplink measured; then the
    messages due by `t` delivered. Measured from the first step: a robot not yet on the network
    is sent nothing (the first state and map messages went to no one, and the first goals were
    chosen without word of any teammate)."""
    if measure:
        for r in robots:
            if r.alive:
                bus.move(r.index, r.body.pose[:2])
                r.agent.link = bus.uplink(r.index)
    for message in bus.receive(t):
        if isinstance(message.dst, int) and robots[message.dst].alive:
            robots[message.dst].agent.on_message(message.src, message.kind, message.payload, t)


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


def _ended(robots: list[_Robot], evaluator: Evaluator, mission: MissionConfig, t: float,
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


class _Replay:
    """What the viewer replays: poses, goals and paths every half second, the team's map and
    the victims reported every `map_period_s`, and events."""

    map_period_s = 2.0

    def __init__(self):
        self.lines: list[str] = []
        self._next_map = 0.0

    def record(self, t: float, robots: list[_Robot], evaluator: Evaluator,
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

    def __init__(self, robots: list[_Robot], evaluator: Evaluator, bus: MessageBus, *,
                 cloud: CloudKind = "static"):
        self._robots, self._evaluator, self._bus = robots, evaluator, bus
        self._cloud = cloud        # what the mission's files hold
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
            track = r.agent.perception.mapper.trajectory() if trajectories else None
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

    def clouds(self, kind: CloudKind | None = None
               ) -> dict[int, tuple[np.ndarray, dict[str, np.ndarray]]]:
        """Each robot's cloud of `kind` (`RobotMapper.cloud_of`): by default what its file
        holds, which the mission's `cloud` says."""
        kind = kind or self._cloud
        return {r.index: r.agent.perception.mapper.cloud_of(kind) for r in self._robots}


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
    return first_message(exc) if callable(getattr(exc, "errors", None)) else str(exc)
