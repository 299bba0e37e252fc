"""Replaying a recorded run with play/pause and a time slider: a mission's replay.jsonl (poses,
goals, paths, the team's map and the victims reported, over time) and robot_<k>.pcd, a scan's
scan.pcd, trajectories, map and metrics (and scan.ply, its surface, when there is one), a PCD
file alone (a merged cloud), one cloud per robot its `robot` field names, or a mesh file alone
(what `mustaksheef mesh` writes). Each point cloud holds the time each point was first seen,
so the clouds grow as the replay plays."""

from __future__ import annotations

import base64
import json
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from digitize.errors import MustaksheefError
from digitize.grid import OccupancyGrid
from digitize.trajectory import Trajectory, read_tum
from viewer.scene import Cloud, MissionScene, RobotState, Status


class RunError(MustaksheefError):
    """A run folder the viewer cannot replay."""


@dataclass
class Recording:
    folder: Path
    header: dict
    entries: list[dict]                               # time order, one per half second
    grids: list[tuple[float, OccupancyGrid]]
    victims: list[tuple[float, np.ndarray]]
    clouds: dict[int, Cloud] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return self.entries[-1]["t"] if self.entries else 0.0


@dataclass
class ScanRecording:
    """A scan run's folder: its cloud, the estimated trajectory it was mapped with, the true
    one, the final grid and the metrics (metrics.json; empty when it is missing)."""

    folder: Path
    cloud: Cloud
    estimate: Trajectory
    truth: Trajectory | None
    grid: OccupancyGrid | None
    metrics: dict
    surface: tuple[np.ndarray, np.ndarray] | None = None   # scan.ply: (V, 3), (F, 3)

    @property
    def start(self) -> float:
        """The first pose's stamp: the replay's time 0 (a bag's stamps are the robot's clock)."""
        return float(self.estimate.stamps[0])

    @property
    def duration(self) -> float:
        return float(self.estimate.stamps[-1]) - self.start


@dataclass
class CloudRecording:
    """A PCD file alone: its points, one cloud per robot its `robot` field names (all robot 0's
    without one), each with its first_seen when the file has it."""

    path: Path
    clouds: dict[int, Cloud]

    @property
    def duration(self) -> float:
        seen = [c.first_seen for c in self.clouds.values() if c.first_seen is not None]
        return float(max(s.max() for s in seen)) if seen else 0.0


@dataclass
class MeshRecording:
    """A mesh file alone: its triangles, (V, 3) vertices and (F, 3) faces."""

    path: Path
    vertices: np.ndarray
    faces: np.ndarray
    duration: float = 0.0


MESH_FORMATS = (".ply", ".obj", ".stl", ".off", ".glb", ".gltf")


def load_run(folder: str | os.PathLike
             ) -> Recording | ScanRecording | CloudRecording | MeshRecording:
    """Read the output folder of a mission (replay.jsonl) or of a scan (scan.pcd), a PCD file
    or a mesh file; RunError, or the file reader's own typed error, naming the file and what
    is wrong."""
    folder = Path(folder)
    if folder.suffix.lower() == ".pcd" and not folder.is_dir():
        return _load_cloud_file(folder)
    if folder.suffix.lower() in MESH_FORMATS and not folder.is_dir():
        return MeshRecording(folder, *_mesh(folder))
    if (folder / "replay.jsonl").is_file():
        return _load_mission(folder)
    if (folder / "scan.pcd").is_file():
        return _load_scan(folder)
    raise RunError(f"{folder}: no replay.jsonl or scan.pcd (is it the output folder of a "
                   "mission or a scan, a PCD file or a mesh?)")


def _mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A mesh file's triangles, read as a scene's mesh part reads them."""
    from sim.meshes import load_mesh

    try:
        mesh = load_mesh(path)
    except ValueError as exc:
        raise RunError(str(exc)) from None
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int64)


def _load_cloud_file(path: Path) -> CloudRecording:
    from digitize.pcd import read_pcd

    pcd = read_pcd(path)
    cloud = _as_cloud(pcd)
    if not len(cloud.points):
        raise RunError(f"{path}: no points to show")
    if cloud.first_seen is not None and not np.isfinite(cloud.first_seen).all():
        raise RunError(f"{path}: field first_seen: NaN or infinite values")
    robot = pcd.fields.get("robot")
    if robot is None:
        return CloudRecording(path, {0: cloud})
    robot = np.asarray(robot).reshape(-1)
    if not np.issubdtype(robot.dtype, np.integer) or robot.min() < 0 or robot.max() > 255:
        raise RunError(f"{path}: field robot: expected whole numbers from 0 to 255, got "
                       f"{robot.dtype} from {robot.min()} to {robot.max()}")
    clouds = {}
    for k in np.unique(robot):
        mine = robot == k
        clouds[int(k)] = Cloud(cloud.points[mine], cloud.intensity[mine],
                               None if cloud.first_seen is None else cloud.first_seen[mine])
    return CloudRecording(path, clouds)


def _cloud(path: Path) -> Cloud:
    """A run's PCD as the viewer draws it: points, intensity and first_seen when it has them."""
    from digitize.pcd import read_pcd

    return _as_cloud(read_pcd(path))


def _as_cloud(c) -> Cloud:
    return Cloud(c.points, np.asarray(c.fields.get("intensity", np.zeros(len(c))),
                                      np.float32).reshape(-1),
                 np.asarray(c.fields["first_seen"]).reshape(-1)
                 if "first_seen" in c.fields else None)


def _load_scan(folder: Path) -> ScanRecording:
    cloud = _cloud(folder / "scan.pcd")
    path = folder / "trajectory_est.tum"
    if not path.is_file():
        raise RunError(f"{folder}: scan.pcd without trajectory_est.tum")
    estimate = read_tum(path)
    if not len(estimate):
        raise RunError(f"{path}: no poses")
    truth = read_tum(folder / "trajectory_gt.tum") if (folder / "trajectory_gt.tum").is_file() \
        else None
    grid = OccupancyGrid.load(folder / "map.yaml") if (folder / "map.yaml").is_file() else None
    metrics = {}
    if (folder / "metrics.json").is_file():
        try:
            metrics = json.loads((folder / "metrics.json").read_text())
        except json.JSONDecodeError:
            raise RunError(f"{folder / 'metrics.json'}: not JSON") from None
        if not isinstance(metrics, dict):
            raise RunError(f"{folder / 'metrics.json'}: not a JSON object")
    surface = _mesh(folder / "scan.ply") if (folder / "scan.ply").is_file() else None
    return ScanRecording(folder, cloud, estimate, truth, grid, metrics, surface)


def _load_mission(folder: Path) -> Recording:
    path = folder / "replay.jsonl"
    header, entries, grids, victims = None, [], [], []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        try:
            item = json.loads(line)
        except json.JSONDecodeError:
            raise RunError(f"{path}: line {n} is not JSON") from None
        if header is None:
            header = item
            if not isinstance(header.get("robots"), int):
                raise RunError(f"{path}: line 1: the header has no robot count")
            continue
        if not isinstance(item, dict) or "t" not in item:
            continue                                   # an event line
        problem = _state_problem(item, header["robots"], entries[-1]["t"] if entries else None)
        if problem:
            raise RunError(f"{path}: line {n}: {problem}")
        entries.append(item)
        if "grid" in item:
            grids.append((item["t"], _grid(item["grid"], path, n)))
        if "victims" in item:
            try:
                victims.append((item["t"], np.asarray(item["victims"], float).reshape(-1, 2)))
            except (ValueError, TypeError):
                raise RunError(f"{path}: line {n}: victims must be [x, y] pairs") from None
    if header is None or not entries:
        raise RunError(f"{path}: no recorded states")
    clouds = {}
    for k in range(header["robots"]):
        pcd = folder / f"robot_{k}.pcd"
        if pcd.is_file():
            clouds[k] = _cloud(pcd)
    return Recording(folder, header, entries, grids, victims, clouds)


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _point(x) -> bool:
    return isinstance(x, list) and len(x) >= 2 and all(_number(v) for v in x)


def _state_problem(item: dict, robots: int, last_t: float | None) -> str | None:
    """What keeps a state line of replay.jsonl from being shown (None: nothing), as the
    mission writes them: t, coverage and one entry per robot, in order."""
    if not _number(item["t"]) or (last_t is not None and item["t"] < last_t):
        return f"t {item['t']!r} is not a time at or after the line before's"
    if not _number(item.get("coverage")):
        return "a state without a coverage"
    states = item.get("robots")
    if not isinstance(states, list) or len(states) != robots:
        return f"a state without its {robots} robots"
    for k, r in enumerate(states):
        if not (isinstance(r, dict) and r.get("id") == k and _point(r.get("estimate")) and
                isinstance(r.get("alive"), bool) and _number(r.get("battery")) and
                (r.get("goal") is None or _point(r.get("goal"))) and
                isinstance(r.get("path"), list)):
            return f"robot {k}'s state needs id {k}, estimate, alive, goal, path and battery"
    return None


def _grid(item: dict, path: Path, line: int) -> OccupancyGrid:
    import cv2

    try:
        png = np.frombuffer(base64.b64decode(item["png"]), np.uint8)
        cells = cv2.imdecode(png, cv2.IMREAD_UNCHANGED)
        data = (cells.astype(np.int16) - 1).astype(np.int8)   # stored as value + 1
        return OccupancyGrid(data, float(item["resolution"]),
                             (float(item["origin"][0]), float(item["origin"][1])))
    except (KeyError, ValueError, TypeError, AttributeError):
        raise RunError(f"{path}: line {line}: a grid snapshot that cannot be decoded") from None


def play(server, recording: Recording | ScanRecording | CloudRecording | MeshRecording
         ) -> _Player:
    """The recording on `server`, as a mission's, a scan's, a cloud's or a mesh's replay."""
    kind = {ScanRecording: ScanReplay, CloudRecording: CloudReplay,
            MeshRecording: MeshReplay}.get(type(recording), Replay)
    return kind(server, recording)


class _Player:
    """The replay panel (a time slider, play/pause and speed) and the thread that plays it;
    `show(t)` draws the run as it was at `t`."""

    def __init__(self, server, duration: float):
        self.server, self.duration = server, duration
        gui = server.gui
        with gui.add_folder("Replay"):
            self.slider = gui.add_slider("time (s)", min=0.0, max=max(duration, 0.5),
                                         step=0.5, initial_value=duration)
            self.play = gui.add_button("Play / pause")
            self.speed = gui.add_dropdown("speed", ("1x", "4x", "16x"), initial_value="4x")
        self._playing = threading.Event()
        self.slider.on_update(lambda _: self.show(float(self.slider.value)))
        self.play.on_click(lambda _: self._toggle())
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def show(self, t: float) -> None:
        raise NotImplementedError

    def _toggle(self) -> None:
        if self._playing.is_set():
            self._playing.clear()
        else:
            if self.slider.value >= self.duration:
                self.slider.value = 0.0
            self._playing.set()

    def _run(self) -> None:
        while True:
            self._playing.wait()
            speed = float(self.speed.value.rstrip("x"))
            t = min(float(self.slider.value) + 0.5, self.duration)
            self.slider.value = t          # on_update draws it
            if t >= self.duration:
                self._playing.clear()
            time.sleep(0.5 / speed)


class Replay(_Player):
    """A recorded mission on a viser server: the scene at the slider's time; Play advances
    it."""

    def __init__(self, server, recording: Recording):
        self.rec = recording
        n = recording.header["robots"]
        self.scene = MissionScene(server, n, title=f"{recording.header.get('scene', 'run')}: "
                                                   f"{n} robot(s), replay")
        times = np.array([e["t"] for e in recording.entries])
        self._times = times
        self._tracks = {k: np.array([[e["robots"][k]["estimate"][0],
                                      e["robots"][k]["estimate"][1]]
                                     for e in recording.entries]) for k in range(n)}
        self._shown_cloud_t = None
        super().__init__(server, recording.duration)
        self.show(recording.duration)

    def show(self, t: float) -> None:
        """Everything as it was at `t` (simulated seconds)."""
        i = max(int(np.searchsorted(self._times, t, side="right")) - 1, 0)
        entry = self.rec.entries[i]
        header = self.rec.header
        robots = []
        for r in entry["robots"]:
            k = r["id"]
            robots.append(RobotState(
                k, tuple(r["estimate"]), alive=r["alive"],
                goal=None if r["goal"] is None else tuple(r["goal"]),
                path=np.asarray(r["path"], float).reshape(-1, 2),
                trajectory=self._tracks[k][:i + 1], battery=r["battery"]))
        self.scene.update_robots(robots)
        messages = entry.get("messages", {"lost": 0, "sent": 0})
        self.scene.update_status(Status(entry["t"], entry["coverage"],
                                        entry.get("victims_reached", 0),
                                        len(header.get("victims", [])), messages["lost"],
                                        messages["sent"]))
        grid = _last(self.rec.grids, t)
        if grid is not None:
            self.scene.update_grid(grid, {r.id: r.pose[:2] for r in robots})
        victims = _last(self.rec.victims, t)
        self.scene.update_victims(victims if victims is not None else np.empty((0, 2)))
        if self.rec.clouds and (self._shown_cloud_t is None or
                                abs(t - self._shown_cloud_t) >= 0.5):
            self.scene.update_clouds(self.rec.clouds, until=t)
            self._shown_cloud_t = t


class ScanReplay(_Player):
    """A recorded scan: the robot on its estimated trajectory, the true one beside it (grey,
    `/robot_0/truth`), the cloud as seen by the slider's time, the final grid under it, and
    the run's metrics against ground truth."""

    def __init__(self, server, recording: ScanRecording):
        self.rec = recording
        self.scene = MissionScene(server, 1, title=f"{recording.folder.name}: scan, replay")
        est = recording.estimate
        self._times = est.stamps
        self._planar = np.column_stack([est.poses[:, 0, 3], est.poses[:, 1, 3],
                                        np.arctan2(est.poses[:, 1, 0], est.poses[:, 0, 0])])
        if recording.grid is not None:   # the map alone: no areas to share
            self.scene.update_grid(recording.grid, {})
        if recording.surface is not None:
            self.scene.show_surface(*recording.surface, label="surface (scan.ply)")
        self._shown_cloud_t = None
        super().__init__(server, recording.duration)
        self.show(recording.duration)

    def show(self, t: float) -> None:
        """The scan as it was `t` seconds after its first pose."""
        now = self.rec.start + t                      # on the run's own clock
        i = max(int(np.searchsorted(self._times, now, side="right")) - 1, 0)
        x, y, yaw = self._planar[i]
        self.scene.update_robots([RobotState(0, (float(x), float(y), float(yaw)),
                                             trajectory=self._planar[:i + 1, :2])])
        truth = self.rec.truth
        if truth is not None:
            j = int(np.searchsorted(truth.stamps, now, side="right"))
            self.scene.update_line("/robot_0/truth", truth.poses[:j, :2, 3], (120, 120, 120))
        self.scene.update_text(self._status(t, i))
        if self._shown_cloud_t is None or abs(t - self._shown_cloud_t) >= 0.5:
            # first_seen counts from the first pose too (see VoxelMap.cloud).
            self.scene.update_clouds({0: self.rec.cloud}, until=t)
            self._shown_cloud_t = t

    def _status(self, t: float, i: int) -> str:
        steps = np.linalg.norm(np.diff(self._planar[:i + 1, :2], axis=0), axis=1)
        lines = [f"**time** {t:.1f} s of {self.duration:.1f} s",
                 f"**driven** {steps.sum():.1f} m (its own estimate)"]
        m = self.rec.metrics
        for key, label, scale, unit in _SCAN_METRICS:
            if isinstance(m.get(key), (int, float)):
                lines.append(f"**{label}** {m[key] * scale:.2f} {unit}")
        return "  \n".join(lines)


class CloudReplay(_Player):
    """A PCD file alone: each robot's points, as first seen by the slider's time when the file
    says when (first_seen), else all of them."""

    def __init__(self, server, recording: CloudRecording):
        self.rec = recording
        self.scene = MissionScene(server, max(recording.clouds) + 1, bodies=False,
                                  title=f"{recording.path.name}: cloud")
        self._shown_cloud_t = None
        super().__init__(server, recording.duration)
        self.show(recording.duration)

    def show(self, t: float) -> None:
        if self._shown_cloud_t is not None and abs(t - self._shown_cloud_t) < 0.5:
            return
        self.scene.update_clouds(self.rec.clouds, until=t)
        self._shown_cloud_t = t
        shown = {k: len(c.points) for k, c in self.scene._clouds.items()}
        total = sum(len(c.points) for c in self.rec.clouds.values())
        timed = any(c.first_seen is not None for c in self.rec.clouds.values())
        lines = [f"**points** {sum(shown.values())} of {total}"
                 + (f", first seen by {t:.1f} s of {self.duration:.1f} s" if timed else ""),
                 "**robots** " + ", ".join(f"robot_{k}: {n}" for k, n in shown.items())]
        self.scene.update_text("  \n".join(lines))


class MeshReplay(_Player):
    """A mesh file alone, whole (there is no time in it)."""

    def __init__(self, server, recording: MeshRecording):
        self.rec = recording
        self.scene = MissionScene(server, 0, bodies=False, title=f"{recording.path.name}: mesh")
        self.scene.show_surface(recording.vertices, recording.faces,
                                label=f"surface ({recording.path.name})")
        lo, hi = recording.vertices.min(axis=0), recording.vertices.max(axis=0)
        size = " x ".join(f"{v:.2f}" for v in hi - lo)
        self.scene.update_text(f"**faces** {len(recording.faces)}  \n**size** {size} m")
        super().__init__(server, 0.0)

    def show(self, t: float) -> None:
        pass


# metrics.json's figures (the whole run's, against ground truth) that the scan's panel shows:
# key, label, scale, unit.
_SCAN_METRICS = [("ate_rmse_m", "ATE", 100, "cm"), ("rpe_percent", "RPE", 1, "%"),
                 ("map_accuracy_m", "map accuracy", 100, "cm"),
                 ("map_completeness_5cm", "completeness at 5 cm", 100, "%"),
                 ("mesh_accuracy_m", "mesh accuracy", 100, "cm")]


def _last(series: list[tuple[float, object]], t: float):
    """The last item recorded at or before `t`, or None."""
    chosen = None
    for when, item in series:
        if when > t:
            break
        chosen = item
    return chosen
