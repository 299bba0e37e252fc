"""One robot's maps: the voxel cloud and the 2D occupancy grid, built from posed frames."""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np
from scipy import ndimage

from digitize.frames import SENSOR_2D, BaseFrame
from digitize.fusion import VoxelMap
from digitize.grid import FREE, LogOddsGrid
from digitize.trajectory import Trajectory

# What a scan writes: the static cloud (`RobotMapper.static_cloud`) or every return fused.
CloudKind = Literal["static", "every-return"]
CLOUD_KINDS: tuple[str, ...] = get_args(CloudKind)


def check_cloud_kind(cloud: str, where: str, error: type[Exception]) -> None:
    """Raise `error` naming `where` (a flag, or a file's field) unless `cloud` is a CloudKind."""
    if cloud not in CLOUD_KINDS:
        raise error(f"{where}: {cloud!r} is not one of {', '.join(CLOUD_KINDS)}")


class RobotMapper:
    """Fuses deskewed frames at their poses into `cloud` (world frame) and `grid`.

    T_world_odom: where the odometry frame lies in the world (the robot's known start pose).
    The grid takes the 2D scan and the 3D points in the obstacle band [band_low, band_high]
    (base frame heights) as obstacles, and floor returns as free space; one ray per distinct
    end cell keeps the tracing cheap. A 3D ray clears only the cells it passes lower than
    `free_below` (m, base frame; the 2D LiDAR's height by default) over: one that passed higher
    says nothing of what lies lower (a victim lying on the floor, whose cells every ray over it
    to a wall or the floor beyond had called free), so what the 3D rays clear, the 2D LiDAR
    would have seen through too.

    With `plane`, a second grid (`plane`) takes the 2D scan alone: where it is free, the 2D
    LiDAR has seen through its own height, which `static_cloud` uses to leave out what moved.
    (The grid's free space cannot tell: it takes the 3D LiDAR's obstacles too.)
    """

    def __init__(self, *, robot: int = 0, T_world_odom: np.ndarray | None = None,
                 voxel: float = 0.03, grid_resolution: float = 0.05,
                 band: tuple[float, float] = (0.05, 0.5), plane: bool = False,
                 free_below: float = 0.15):
        self.T_world_odom = np.eye(4) if T_world_odom is None else T_world_odom
        self.cloud = VoxelMap(voxel, robot=robot)
        self.grid = LogOddsGrid(resolution=grid_resolution)
        # The plane grid says only what has moved away, so the latest rays weigh more there:
        # a cell holds a little more than one hit, and four rays through free it again (at the
        # robots' grid's clamp of 3.5 it took eleven, and more of a body that stood stayed).
        self.plane = (LogOddsGrid(resolution=grid_resolution, clamp=(-2.0, 1.0)) if plane
                      else None)
        self._plane_z = [0.0, 0]   # the 2D returns' world heights: sum, count
        self._only_2d = True       # no 3D return yet: `grid` is then a plane grid too
        self.band = band
        self.free_below = free_below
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
        two_d = frame.sensor == SENSOR_2D
        obstacle = two_d | ((z >= self.band[0]) & (z <= self.band[1]))
        floor = ~two_d & (z < self.band[0])
        use = np.flatnonzero(obstacle | floor)
        # One ray per distinct (end cell, kind): the grid cannot resolve more.
        cell = _end_cells(np.take(world[:, :2], use, axis=0), self.grid.resolution)
        key = (cell[:, 0] << 26) | (cell[:, 1] << 1) | obstacle[use]
        ray = use[_first_of_each(key)]
        starts = np.take(frame.origin, ray, axis=0)
        three_d = np.flatnonzero(~np.take(two_d, ray))
        if len(three_d):
            starts[three_d] = self._low_part(np.take(starts, three_d, axis=0),
                                             np.take(points, np.take(ray, three_d), axis=0))
        origins = starts @ T[:3, :3].T + T[:3, 3]
        self.grid.update(origins[:, :2], np.take(world[:, :2], ray, axis=0), hits=obstacle[ray])
        flat = np.flatnonzero(two_d)
        self._only_2d &= len(flat) == len(points)
        if len(flat):
            ends = world if self._only_2d else np.take(world, flat, axis=0)
            self._plane_z[0] += float(ends[:, 2].sum())
            self._plane_z[1] += len(flat)
            if self.plane is not None:
                self._update_plane(frame, T, flat, ends)

    def _low_part(self, origins: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Where the part of each ray from `origins` to `ends` (N, 3, base frame) that clears
        cells starts: where it drops below `free_below` on its way down to its end. A ray that
        ends higher (one that rises from a sensor mounted lower, too: the grid's tracing runs
        to the ray's end) starts at its end, and clears nothing."""
        zo, ze, h = origins[:, 2], ends[:, 2], self.free_below
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(ze > h, 1.0, np.where(zo <= h, 0.0, (zo - h) / (zo - ze)))
        return origins + f[:, None] * (ends - origins)

    def _update_plane(self, frame: BaseFrame, T: np.ndarray, flat: np.ndarray,
                      ends: np.ndarray) -> None:
        """The 2D returns (`flat`: their rows; `ends`: in the world) into `plane`, one ray per
        distinct end cell."""
        cell = _end_cells(ends[:, :2], self.plane.resolution)
        ray = _first_of_each((cell[:, 0] << 26) | cell[:, 1])
        origins = np.take(frame.origin, np.take(flat, ray), axis=0) @ T[:3, :3].T + T[:3, 3]
        self.plane.update(origins[:, :2], np.take(ends[:, :2], ray, axis=0))

    def cloud_of(self, kind: CloudKind, *, since: float = 0.0
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The cloud a file of this kind holds: `static_cloud`, or every return fused."""
        return (self.static_cloud(since=since) if kind == "static" else
                self.cloud.cloud(since=since))

    def static_cloud(self, *, clearance: float = 0.1, tolerance: float = 0.03,
                     since: float = 0.0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """`cloud.cloud(since=since)` without what has moved away: a body (a teammate driving past)
        leaves its returns in the cloud, which keeps every return. Where the 2D LiDAR later saw
        through a point's height (within `tolerance`, m) at a cell `plane` holds free, with every
        cell within `clearance` (m: a wall's face falls either side of its cells), that point was
        not there to stay; nor was anything in the obstacle band that joins it over such free cells
        (the body's top and foot). What stands lower or higher than the 2D LiDAR where it sees
        through (a low box, a table's top) stays, and so does what lies within `clearance` of a
        cell `grid`, which the 3D returns hold too, holds firmly occupied (`_firm`): a wall the 2D
        LiDAR saw only at a slant can fade from `plane` (in a generated house, 352 of robot 0's
        wall points went with it).
        Heights are the world's (a level floor at z = 0); the 2D LiDAR's is its returns' mean. A
        mapper given 2D scans alone has that grid in `grid`; one given 3D returns too, without
        `plane`, gives the whole cloud."""
        points, fields = self.cloud.cloud(since=since)
        seeing = self.grid if self._only_2d else self.plane
        if seeing is None or self._plane_z[1] == 0 or len(points) == 0:
            return points, fields
        grid = seeing.to_grid()
        reach = int(np.ceil(clearance / grid.resolution))
        free = ndimage.binary_erosion(grid.data == FREE, np.ones((2 * reach + 1,) * 2, bool),
                                      border_value=False)
        z = points[:, 2]
        band = np.flatnonzero((z >= self.band[0]) & (z <= self.band[1]))
        row, col, on = grid.located(points[band, :2])
        band, row, col = band[on], row[on].astype(np.intp), col[on].astype(np.intp)
        on = free[row, col]
        band, row, col = band[on], row[on], col[on]
        if len(band) and seeing is not self.grid:
            solid = self.grid.to_grid()
            near = ndimage.binary_dilation(self._firm(), np.ones((2 * reach + 1,) * 2, bool))
            r, c, inside = solid.located(points[band, :2])
            on = ~inside
            on[inside] = ~near[r[inside].astype(np.intp), c[inside].astype(np.intp)]
            band, row, col = band[on], row[on], col[on]
        if len(band) == 0:
            return points, fields
        held = np.zeros(free.shape, bool)
        held[row, col] = True
        parts, _ = ndimage.label(held, structure=np.ones((3, 3), bool))
        seen = np.abs(z[band] - self._plane_z[0] / self._plane_z[1]) <= tolerance
        gone = np.zeros(parts.max() + 1, bool)
        gone[parts[row[seen], col[seen]]] = True
        gone[0] = False
        drop = np.zeros(len(points), bool)
        drop[band[gone[parts[row, col]]]] = True
        if not drop.any():
            return points, fields
        keep = ~drop
        return points[keep], {name: value[keep] for name, value in fields.items()}

    def _firm(self) -> np.ndarray:
        """The cells `grid` holds occupied on its latest rays: hit at its last look, or passed
        through once since (log-odds within one and a half misses of its clamp). A teammate's
        trail stays occupied in `grid` long after the rays pass through it (a cell turns free
        only at its threshold): kept round every occupied cell, it was 1.2-2.0 times the body
        points left, in the recordings of ten missions."""
        grid = self.grid
        return grid.log_odds >= grid.clamp[1] + 1.5 * grid.miss

    def trajectory(self) -> Trajectory:
        return Trajectory(np.asarray(self._stamps), np.asarray(self._poses).reshape(-1, 4, 4))


def _end_cells(xy: np.ndarray, resolution: float) -> np.ndarray:
    """(N, 2) int64: the cells of world points (N, 2), offset to be non-negative for keys."""
    return np.floor(xy / resolution).astype(np.int64) + (1 << 24)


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
