"""Teammates' trails: what a robot's cloud holds of a teammate that drove past it.

A robot's LiDAR sees its teammates, and a body that moves on leaves a trail of points where the
other robots' maps hold clear floor. The static cloud (`RobotMapper.static_cloud`) leaves out
what the robot's own 2D LiDAR later saw through; what it never looked at again stays. Each
teammate's own track says where it was: a point that lay within its body when it was first
seen is one of its returns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from digitize.trajectory import Trajectory


@dataclass(frozen=True)
class Body:
    """A teammate's room in a cloud: within `radius` (m) of its track, from `floor` to `top` (m
    over the floor). The simulated robot's is `sim.config.RobotConfig.body()`."""

    radius: float
    top: float
    floor: float = 0.05


def in_body(points: np.ndarray, first_seen: np.ndarray, track: Trajectory, body: Body,
            pose: np.ndarray | None = None) -> np.ndarray:
    """(N,) bool: which points (N, 3) lay within `body` round `track` when they were first seen
    (`first_seen`, s on the track's clock; the track is held at its ends outside it). pose:
    T_cloud_track, when the track is in another frame than the points."""
    xy = track.poses[:, :2, 3]
    if pose is not None:
        xy = xy @ pose[:2, :2].T + pose[:2, 3]
    x = np.interp(first_seen, track.stamps, xy[:, 0])
    y = np.interp(first_seen, track.stamps, xy[:, 1])
    return ((points[:, 2] >= body.floor) & (points[:, 2] <= body.top) &
            (np.hypot(points[:, 0] - x, points[:, 1] - y) < body.radius))


def trail_masks(clouds: list[tuple[np.ndarray, np.ndarray]], tracks: list[Trajectory],
                body: Body, poses: list[np.ndarray | None] | None = None) -> list[np.ndarray]:
    """For each robot's cloud (points, first_seen), on one clock with the `tracks` (one per
    robot, each in its own cloud's frame): (N,) bool, the points that lay within a teammate's
    `body` while that teammate's track ran. poses: each cloud's T_ref_cloud, when the clouds
    are in frames of their own (None for one not placed: it is neither cut nor cuts)."""
    masks = []
    for k, (points, first_seen) in enumerate(clouds):
        drop = np.zeros(len(points), bool)
        for j, track in enumerate(tracks):
            if j == k or len(track) == 0:
                continue
            pose = None
            if poses is not None:
                if poses[k] is None or poses[j] is None:
                    continue
                pose = np.linalg.inv(poses[k]) @ poses[j]
            running = (first_seen >= track.stamps[0]) & (first_seen <= track.stamps[-1])
            drop |= running & in_body(points, first_seen, track, body, pose)
        masks.append(drop)
    return masks
