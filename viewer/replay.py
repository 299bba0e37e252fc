"""Replaying a recorded mission: its replay.jsonl (poses, goals, paths, the team's map and the
victims reported, over time) and robot_<k>.pcd (each point with the time it was first seen),
with play/pause and a time slider."""

from __future__ import annotations

import base64
import json
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from digitize.errors import MustaksheefError
from digitize.grid import OccupancyGrid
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


def load_run(folder: str | os.PathLike) -> Recording:
    """Read a mission's output folder; RunError naming the file and what is wrong."""
    from digitize.pcd import read_pcd

    folder = Path(folder)
    path = folder / "replay.jsonl"
    if not path.is_file():
        raise RunError(f"{folder}: no replay.jsonl (is it a mission's output folder?)")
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
        if "t" not in item:
            continue                                   # an event line
        entries.append(item)
        if "grid" in item:
            grids.append((item["t"], _grid(item["grid"], path, n)))
        if "victims" in item:
            victims.append((item["t"], np.asarray(item["victims"], float).reshape(-1, 2)))
    if header is None or not entries:
        raise RunError(f"{path}: no recorded states")
    clouds = {}
    for k in range(header["robots"]):
        pcd = folder / f"robot_{k}.pcd"
        if pcd.is_file():
            c = read_pcd(pcd)
            clouds[k] = Cloud(c.points, np.asarray(c.fields.get("intensity", np.zeros(len(c))),
                                                   np.float32).reshape(-1),
                              np.asarray(c.fields["first_seen"]).reshape(-1)
                              if "first_seen" in c.fields else None)
    return Recording(folder, header, entries, grids, victims, clouds)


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


class Replay:
    """A recording on a viser server: the scene at the slider's time; Play advances it."""

    def __init__(self, server, recording: Recording):
        self.server, self.rec = server, recording
        n = recording.header["robots"]
        self.scene = MissionScene(server, n, title=f"{recording.header.get('scene', 'run')}: "
                                                   f"{n} robot(s), replay")
        times = np.array([e["t"] for e in recording.entries])
        self._times = times
        self._tracks = {k: np.array([[e["robots"][k]["estimate"][0],
                                      e["robots"][k]["estimate"][1]]
                                     for e in recording.entries]) for k in range(n)}
        gui = server.gui
        with gui.add_folder("Replay"):
            self.slider = gui.add_slider("time (s)", min=0.0, max=max(recording.duration, 0.5),
                                         step=0.5, initial_value=recording.duration)
            self.play = gui.add_button("Play / pause")
            self.speed = gui.add_dropdown("speed", ("1x", "4x", "16x"), initial_value="4x")
        self._playing = threading.Event()
        self._shown_cloud_t = None
        self.slider.on_update(lambda _: self.show(float(self.slider.value)))
        self.play.on_click(lambda _: self._toggle())
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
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

    def _toggle(self) -> None:
        if self._playing.is_set():
            self._playing.clear()
        else:
            if self.slider.value >= self.rec.duration:
                self.slider.value = 0.0
            self._playing.set()

    def _run(self) -> None:
        while True:
            self._playing.wait()
            speed = float(self.speed.value.rstrip("x"))
            t = min(float(self.slider.value) + 0.5, self.rec.duration)
            self.slider.value = t          # on_update draws it
            if t >= self.rec.duration:
                self._playing.clear()
            time.sleep(0.5 / speed)


def _last(series: list[tuple[float, object]], t: float):
    """The last item recorded at or before `t`, or None."""
    chosen = None
    for when, item in series:
        if when > t:
            break
        chosen = item
    return chosen
