"""The victims a robot knows of: from its own camera's sightings and its teammates' reports."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np


@dataclass
class VictimTrack:
    """A victim as this robot knows it: world (x, y), from its own sightings or a report."""

    id: int
    position: np.ndarray
    weight: float
    seen_at: float
    seen_by: int
    reached: bool = False
    reached_by: int | None = None


# A victim as the radio carries it: (position, weight, seen_at, seen_by, reached, reached_by).
Report = tuple[np.ndarray, float, float, int, bool, "int | None"]


class KnownVictims:
    """Robot `robot`'s victims, in the order it learnt of them (a track's id is its index).
    A sighting within `merge_radius` of a track is that victim again, and moves it to the
    sightings' mean weighted by their pixels.

    `changed`: a sighting, or a victim reached by this robot, since the last `report()`
    (what a teammate reports is its own to send). `news`: a victim new to this robot since
    the last `take_news()`."""

    def __init__(self, robot: int, *, merge_radius: float):
        self.robot = robot
        self.merge_radius = merge_radius
        self.tracks: list[VictimTrack] = []
        self.changed = False
        self.news = False

    def __iter__(self) -> Iterator[VictimTrack]:
        return iter(self.tracks)

    def __len__(self) -> int:
        return len(self.tracks)

    def __getitem__(self, k: int) -> VictimTrack:
        return self.tracks[k]

    def sighted(self, p: np.ndarray, pixels: float, stamp: float) -> VictimTrack | None:
        """Seen by this robot's camera at world `p`, (2,); the new track, if it is one."""
        track, new = self.near(p), None
        if track is None:
            track = new = self._add(p, float(pixels), stamp, self.robot)
        else:
            w = track.weight + pixels
            track.position = (track.position * track.weight + p * pixels) / w
            track.weight = w
        self.changed = True
        return new

    def heard(self, report: Iterable[Report]) -> None:
        """A teammate's victims: those new to this robot are added as reported, and a victim
        the teammate says is reached is reached."""
        for position, weight, seen_at, seen_by, reached, reached_by in report:
            track = self.near(position)
            if track is None:
                track = self._add(np.asarray(position), weight, seen_at, seen_by)
            if reached and not track.reached:
                track.reached, track.reached_by = True, reached_by

    def reached(self, k: int) -> VictimTrack:
        """Victim `k` reached by this robot."""
        track = self.tracks[k]
        track.reached, track.reached_by = True, self.robot
        self.changed = True
        return track

    def report(self) -> list[Report]:
        """Every victim, to send (and `changed` is cleared)."""
        self.changed = False
        return [(v.position.copy(), v.weight, v.seen_at, v.seen_by, v.reached, v.reached_by)
                for v in self.tracks]

    def take_news(self) -> bool:
        """Was a victim new to this robot added since the last call?"""
        news, self.news = self.news, False
        return news

    def near(self, p) -> VictimTrack | None:
        """The nearest track within `merge_radius` of `p`."""
        near = [v for v in self.tracks if np.linalg.norm(v.position - p) < self.merge_radius]
        return min(near, key=lambda v: np.linalg.norm(v.position - p)) if near else None

    def _add(self, position, weight, seen_at, seen_by) -> VictimTrack:
        track = VictimTrack(len(self.tracks), position, weight, seen_at, seen_by)
        self.tracks.append(track)
        self.news = True
        return track
