"""Spinning LiDARs: the horizontal 2D RPLiDAR and the tilted 3D multi-beam of the paper's JetBot.

A sweep takes one rotation period; column j is measured at stamp + j / columns * period from the
pose the robot had at that instant, and its points are given in the sensor frame of that instant
- so a moving robot skews its own scan, as a real spinning sensor does. Deskewing is the
odometry's job, with the per-point times each frame carries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from digitize.trajectory import PoseHistory
from sim.config import Lidar2DConfig, Lidar3DConfig
from sim.raycast import HIT_MATERIALS, RayCaster

# Share of light returned by each material (HIT_MATERIALS order), for the intensity channel.
_REFLECTIVITY = {"floor": 0.3, "wall": 0.6, "furniture": 0.45, "victim": 0.85, "robot": 0.5}


@dataclass
class LidarFrame:
    """One sweep. points: (N, 3) float32 in the sensor frame; times: (N,) float64 absolute
    seconds, non-decreasing; beam: (N,) uint16; intensity: (N,) float32 in [0, 1].
    stamp: time of the first column. T_robot_sensor: (4, 4) the mounting (extrinsics)."""

    sensor: str
    robot: int
    stamp: float
    period: float
    points: np.ndarray
    times: np.ndarray
    beam: np.ndarray
    intensity: np.ndarray
    T_robot_sensor: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def mount_transform(mount: tuple[float, float, float], pitch_down_deg: float) -> np.ndarray:
    """T_robot_sensor: translation `mount`, then a tilt that points the sensor's x axis down."""
    p = math.radians(pitch_down_deg)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]]
    T[:3, 3] = mount
    return T


class SpinningLidar:
    """A spinning sensor with `beams` elevations (radians) and `columns` azimuths per turn."""

    def __init__(self, name: str, *, rate_hz: float, elevations: np.ndarray, columns: int,
                 min_range: float, max_range: float, sigma_min: float, sigma_rel: float,
                 T_robot_sensor: np.ndarray):
        self.name = name
        self.period = 1.0 / rate_hz
        self.columns = columns
        self.min_range, self.max_range = min_range, max_range
        self.sigma_min, self.sigma_rel = sigma_min, sigma_rel
        self.T_robot_sensor = T_robot_sensor
        azimuth = 2 * math.pi * np.arange(columns) / columns
        el = np.asarray(elevations, dtype=np.float64)
        az, el = np.meshgrid(azimuth, el, indexing="ij")          # (columns, beams)
        self.directions = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                                    np.sin(el)], axis=-1)           # sensor frame
        self._dir_robot = self.directions @ T_robot_sensor[:3, :3].T
        self._beam = np.broadcast_to(np.arange(len(el[0]), dtype=np.uint16), az.shape)
        self._reflect = np.array([_REFLECTIVITY[m] for m in HIT_MATERIALS], dtype=np.float32)

    @classmethod
    def rplidar(cls, cfg: Lidar2DConfig) -> SpinningLidar:
        return cls("lidar_2d", rate_hz=cfg.rate_hz, elevations=np.zeros(1), columns=cfg.samples,
                   min_range=cfg.min_range, max_range=cfg.max_range, sigma_min=cfg.sigma_min,
                   sigma_rel=cfg.sigma_rel,
                   T_robot_sensor=mount_transform(cfg.mount, cfg.mount_pitch_deg))

    @classmethod
    def multibeam(cls, cfg: Lidar3DConfig) -> SpinningLidar:
        half = math.radians(cfg.vertical_fov_deg) / 2
        return cls("lidar_3d", rate_hz=cfg.rate_hz,
                   elevations=np.linspace(-half, half, cfg.beams), columns=cfg.columns,
                   min_range=cfg.min_range, max_range=cfg.max_range, sigma_min=cfg.sigma,
                   sigma_rel=0.0, T_robot_sensor=mount_transform(cfg.mount, cfg.mount_pitch_deg))

    @property
    def rays_per_sweep(self) -> int:
        return self.directions.shape[0] * self.directions.shape[1]

    def rays(self, stamp: float, poses: PoseHistory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World rays of the turn that starts at `stamp`: origins (N, 3), unit directions (N, 3)
        and column times (columns,), column by column, beams within a column."""
        n_col, n_beam = self.directions.shape[:2]
        col_times = stamp + np.arange(n_col) * (self.period / n_col)
        x, y, yaw = poses.at(col_times).T
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        d = self._dir_robot
        dirs = np.stack([c * d[..., 0] - s * d[..., 1], s * d[..., 0] + c * d[..., 1],
                         d[..., 2]], axis=-1).reshape(-1, 3)
        m = self.T_robot_sensor[:3, 3]
        origin = np.stack([x + c[:, 0] * m[0] - s[:, 0] * m[1],
                           y + s[:, 0] * m[0] + c[:, 0] * m[1], np.full(n_col, m[2])], axis=1)
        return np.repeat(origin, n_beam, axis=0), dirs, col_times

    def sweep(self, stamp: float, poses: PoseHistory, caster: RayCaster, *, robot: int,
              rng: np.random.Generator) -> LidarFrame:
        """Measure one turn that starts at `stamp`, from the robot's poses during it."""
        n_beam = self.directions.shape[1]
        # 1. Sensor origin and ray directions in the world at each column's instant.
        origins, dirs, col_times = self.rays(stamp, poses)
        # 2. Cast, keep returns within the sensor's range, add range noise.
        hits = caster.cast(origins, dirs, max_range=self.max_range, robot=robot,
                           fan=n_beam)
        keep = (hits.distance >= self.min_range) & (hits.distance <= self.max_range)
        r = hits.distance[keep]
        r = r + rng.normal(0, 1, len(r)) * np.maximum(self.sigma_min, self.sigma_rel * r)
        # 3. Points in the sensor frame of their own instant; intensity from material and angle.
        points = (np.compress(keep, self.directions.reshape(-1, 3), axis=0) *
                  r[:, None]).astype(np.float32)
        reflect = self._reflect[hits.material[keep]]
        intensity = reflect * (0.25 + 0.75 * hits.cos_incidence[keep])
        intensity = np.clip(intensity + rng.normal(0, 0.01, len(r)), 0, 1).astype(np.float32)
        return LidarFrame(sensor=self.name, robot=robot, stamp=stamp, period=self.period,
                          points=points, times=np.repeat(col_times, n_beam)[keep],
                          beam=self._beam.reshape(-1)[keep].copy(), intensity=intensity,
                          T_robot_sensor=self.T_robot_sensor.copy())


class DualLidar:
    """The paper's improved JetBot: a 2D RPLiDAR and a tilted 3D LiDAR on one robot."""

    def __init__(self, lidar_2d: Lidar2DConfig, lidar_3d: Lidar3DConfig | None, *,
                 start: float = 0.0):
        """lidar_3d None: the 2D LiDAR alone (the fast fidelity)."""
        self.sensors = [SpinningLidar.rplidar(lidar_2d)]
        if lidar_3d is not None:
            self.sensors.append(SpinningLidar.multibeam(lidar_3d))
        self._start = start
        self._count = [0, 0]

    def poll(self, now: float, poses: PoseHistory, caster: RayCaster, *, robot: int,
             rng: np.random.Generator) -> list[LidarFrame]:
        """Every sweep that has finished by `now`, in time order."""
        frames = []
        for k, sensor in enumerate(self.sensors):
            while self._start + (self._count[k] + 1) * sensor.period <= now + 1e-9:
                stamp = self._start + self._count[k] * sensor.period
                frames.append(sensor.sweep(stamp, poses, caster, robot=robot, rng=rng))
                self._count[k] += 1
        frames.sort(key=lambda f: f.stamp)
        return frames
