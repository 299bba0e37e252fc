"""One robot's maps: the voxel cloud and the 2D occupancy grid, built from posed frames."""

from __future__ import annotations

import numpy as np

from digitize.frames import SENSOR_2D, BaseFrame
from digitize.fusion import VoxelMap
from digitize.grid import LogOddsGrid
from digitize.trajectory import Trajectory


class RobotMapper:
    """Fuses deskewed frames at their poses into `cloud` (world frame) and `grid`.

    T_world_odom: where the odometry frame lies in the world (the robot's known start pose).
    The grid takes the 2D scan and the 3D points in the obstacle band [band_low, band_high]
    (base frame heights) as obstacles, and floor returns as free space; one ray per distinct
    end cell keeps the tracing cheap.
    """

    def __init__(self, *, robot: int = 0, T_world_odom: np.ndarray | None = None,
                 voxel: float = 0.03, grid_resolution: float = 0.05,
                 band: tuple[float, float] = (0.05, 0.5)):
        self.T_world_odom = np.eye(4) if T_world_odom is None else T_world_odom
        self.cloud = VoxelMap(voxel, robot=robot)
        self.grid = LogOddsGrid(resolution=grid_resolution)
        self.band = band
        self._stamps: list[float] = []
        self._poses: list[np.ndarray] = []

    def integrate(self, frame: BaseFrame, T_odom_base: np.ndarray, points: np.ndarray, *,
                  not_in_cloud: np.ndarray | None = None) -> None:
        """Add a frame: `points` (N, 3) deskewed to the frame's stamp, in the base frame.
        not_in_cloud: (N,) bool, points the grid takes and the cloud does not."""
        T = self.T_world_odom @ T_odom_base
        self._stamps.append(frame.stamp)
        self._poses.append(T)
        if len(points) == 0:
            return
        world = points @ T[:3, :3].T + T[:3, 3]
        if not_in_cloud is None:
            self.cloud.add(world, frame.intensity, frame.stamp)
        else:
            keep = ~not_in_cloud
            self.cloud.add(world[keep], frame.intensity[keep], frame.stamp)
        z = points[:, 2]
        obstacle = (frame.sensor == SENSOR_2D) | ((z >= self.band[0]) & (z <= self.band[1]))
        floor = (frame.sensor != SENSOR_2D) & (z < self.band[0])
        use = np.flatnonzero(obstacle | floor)
        # One ray per distinct (end cell, kind): the grid cannot resolve more.
        cell = np.floor(np.take(world[:, :2], use, axis=0) / self.grid.resolution
                        ).astype(np.int64) + (1 << 24)
        key = (cell[:, 0] << 26) | (cell[:, 1] << 1) | obstacle[use]
        ray = use[_first_of_each(key)]
        origins = np.take(frame.origin, ray, axis=0) @ T[:3, :3].T + T[:3, 3]
        self.grid.update(origins[:, :2], np.take(world[:, :2], ray, axis=0), hits=obstacle[ray])

    def trajectory(self) -> Trajectory:
        return Trajectory(np.asarray(self._stamps), np.asarray(self._poses).reshape(-1, 4, 4))


def _first_of_each(key: np.ndarray) -> np.ndarray:
    """`np.unique(key, return_index=True)[1]`: the index of each distinct key's first
    occurrence, in key order. With each index packed into the low bits of its key's offset
    from the smallest (when they fit in 63 bits), a plain sort does it, at a quarter of
    the stable argsort's time on a frame's keys."""
    n = len(key)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    low = int(key.min())
    bits = max(n - 1, 1).bit_length()
    if (int(key.max()) - low).bit_length() + bits > 63:
        return np.unique(key, return_index=True)[1]
    packed = np.sort(((key - low) << bits) | np.arange(n))
    first = np.empty(n, dtype=bool)
    first[0] = True
    np.not_equal(packed[1:] >> bits, packed[:-1] >> bits, out=first[1:])
    return packed[first] & ((1 << bits) - 1)
