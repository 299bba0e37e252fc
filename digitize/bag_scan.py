"""Scan-to-PCD from a recorded bag: the simulator path's odometry and fusion on a real robot's
data (or on a recording of our own).

With an odometry topic, LiDAR odometry runs with that odometry as its prior and deskew, as in
the simulator; without one, KISS-ICP as shipped (constant velocity). The map is in the bag's
`map` frame when its transforms place the odometry frame there, else in the odometry frame
(without an odometry topic: the first base pose).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from digitize.atomic import discard_if_empty, ensure_output_dir, write_text
from digitize.frames import FrameAssembler
from digitize.mapping import CloudKind, RobotMapper, check_cloud_kind
from digitize.odometry import LidarOdometry, OdometryConfig, StockKissICP
from digitize.pcd import write_pcd
from digitize.ros import BagError, BagReader
from digitize.trajectory import planar_matrix, write_tum

log = logging.getLogger(__name__)


@dataclass
class BagScanResult:
    out: Path
    points: int
    frames: int
    duration_s: float
    wall_time_s: float
    path_length_m: float
    frame_id: str
    left_out: int = 0   # points fused, left out of scan.pcd: the 2D LiDAR later saw through
    cloud: CloudKind = "static"   # what scan.pcd holds: every return if the bag had no scans
    files: list[Path] = field(default_factory=list)


def scan_bag(*, bag: str | os.PathLike, points_topic: str | None, out: str | os.PathLike,
             scan_topic: str | None = None, odom_topic: str | None = None,
             odometry: OdometryConfig | None = None, voxel: float = 0.03,
             cloud: CloudKind = "static",
             progress: Callable[[int], None] | None = None) -> BagScanResult:
    """Read `bag`; write scan.pcd, trajectory_est.tum, map.pgm/yaml and config.yaml in `out`.

    Without `points_topic`, the 2D scans alone are the frames (a robot with a 2D LiDAR only;
    the cloud is then the scan plane's). A "static" `cloud` leaves out of scan.pcd what the
    2D LiDAR later saw through (`RobotMapper.static_cloud`: someone who walked past); without
    a scan topic, nothing tells, and it holds "every-return", as it does when asked.
    progress(frames) is called after each registered frame.
    """
    if points_topic is None and scan_topic is None:
        raise BagError(f"{bag}: give a points topic (PointCloud2), a scan topic (LaserScan), "
                       f"or both")
    check_cloud_kind(cloud, "cloud", BagError)
    if points_topic is None and odom_topic is None:
        # KISS-ICP as shipped, on a 2D scan alone, drove 332 m of our 55 m house loop.
        raise BagError(f"{bag}: 2D scans alone need an odometry topic (--odom-topic) as the "
                       f"prior")
    wall_start = time.perf_counter()
    odometry = odometry or OdometryConfig()
    existed = Path(out).exists()
    try:
        return _scan_bag(bag=bag, out=out, points_topic=points_topic, scan_topic=scan_topic,
                         odom_topic=odom_topic, voxel=voxel, odometry=odometry,
                         cloud=cloud, progress=progress, wall_start=wall_start)
    except BaseException:
        discard_if_empty(Path(out), existed)   # a bag it could not read leaves no folder
        raise


def _scan_bag(*, bag, out, points_topic, scan_topic, odom_topic, voxel, odometry, cloud, progress,
              wall_start) -> BagScanResult:
    with BagReader(bag, points_topic=points_topic, scan_topic=scan_topic,
                   odom_topic=odom_topic) as reader:
        wheel, odom_frame, base_frame = reader.odometry()
        out = ensure_output_dir(out)
        # Without odometry: KISS-ICP as shipped (its constant-velocity model), sized to the
        # sensor's reach, which the first cloud tells.
        registration = LidarOdometry(odometry) if odom_topic else None
        assembler = FrameAssembler(with_2d=scan_topic is not None,
                                   with_3d=points_topic is not None)
        mapper, fixed, frames = None, "odom", 0
        # What moved is what the 2D scans later saw through: with 3D points too, in their own
        # grid (with 2D scans alone, the grid is that already).
        if scan_topic is None:
            cloud = "every-return"
        plane = cloud == "static" and points_topic is not None
        # A 3D ray clears only what it passes lower than the 2D LiDAR (RobotMapper), whose
        # height the bag's transforms give; without one, the mapper's default.
        base_frame = base_frame or None
        heights = {}
        if scan_topic is not None and points_topic is not None:
            heights["free_below"] = float(reader.mount(scan_topic, base_frame=base_frame)[2, 3])
        for frame in _frames(reader.sweeps(base_frame=base_frame), assembler):
            if mapper is None:
                mapper, fixed = _mapper(reader, wheel, odom_frame, frame.stamp, voxel, plane,
                                        **heights)
            if registration is None:
                registration = StockKissICP(max_range=_reach(frame, odometry.max_range),
                                            min_range=odometry.min_range)
            step = registration.register(frame, wheel)
            mapper.integrate(frame, step.pose, step.points)
            frames += 1
            if progress is not None:
                progress(frames)
        if mapper is None:
            raise BagError(f"{bag}: {points_topic or scan_topic} has no messages")
        # Where the 3D LiDAR sat over the track: `mustaksheef mesh` turns normals to it.
        lidar_height = None if points_topic is None else \
            float(reader.mount(points_topic, base_frame=base_frame)[2, 3])
    estimate = mapper.trajectory()
    # first_seen counts from the first pose: the bag's own clock is in trajectory_est.tum.
    since = float(estimate.stamps[0])
    points, fields = mapper.cloud_of(cloud, since=since)
    write_pcd(out / "scan.pcd", points, fields=fields)
    write_tum(out / "trajectory_est.tum", estimate)
    mapper.grid.to_grid().save(out)
    used = {"bag": str(bag), "points_topic": points_topic, "scan_topic": scan_topic,
            "odom_topic": odom_topic, "map_frame": fixed,
            "odometry": "ours, odometry topic as prior" if odom_topic else "KISS-ICP as shipped",
            "voxel": voxel, "cloud": cloud,
            "free_below": mapper.free_below if points_topic is not None else None,
            "lidar_3d_height": lidar_height,
            "odometry_config": odometry.model_dump(mode="json")}
    write_text(out / "config.yaml", yaml.safe_dump(used, sort_keys=False))
    log.info("bag scan: %d points from %d frames", len(points), frames)
    return BagScanResult(out=out, points=len(points), frames=frames,
                         duration_s=float(np.ptp(estimate.stamps)) if frames else 0.0,
                         wall_time_s=time.perf_counter() - wall_start,
                         path_length_m=estimate.path_length(), frame_id=fixed,
                         left_out=len(mapper.cloud) - len(points), cloud=cloud,
                         files=[out / n for n in ("scan.pcd", "trajectory_est.tum", "map.pgm",
                                                  "map.yaml", "config.yaml")])


def _frames(sweeps, assembler: FrameAssembler):
    """The assembled frames of `sweeps`, in time order, the last ones at the end."""
    for sweep in sweeps:
        yield from assembler.add(sweep)
    yield from assembler.flush()


def _mapper(reader: BagReader, wheel, odom_frame: str, first_stamp: float, voxel: float,
            plane: bool, **heights) -> tuple[RobotMapper, str]:
    """The mapper, placed where the odometry frame lies. The LiDAR odometry starts at the base
    pose of the first frame; the odometry topic says where that is in its frame, and the bag's
    transforms where that frame is in `map`."""
    T_odom_first = np.eye(4)
    if len(wheel):
        T_odom_first = planar_matrix(*wheel.at(np.array([first_stamp]))[0])
    T_map_odom = reader.transform("map", odom_frame) if odom_frame else None
    fixed = "map" if T_map_odom is not None else (odom_frame or "odom")
    T_world = (T_map_odom if T_map_odom is not None else np.eye(4)) @ T_odom_first
    return RobotMapper(robot=0, T_world_odom=T_world, voxel=voxel, plane=plane,
                       **heights), fixed


def _reach(frame, limit: float) -> float:
    """The sensor's working range from a frame: its 99.5th percentile range, at least 5 m.
    KISS-ICP sizes its voxels by it (max_range / 100)."""
    r = np.linalg.norm(frame.points - frame.origin, axis=1)
    return float(np.clip(np.percentile(r, 99.5), 5.0, limit)) if len(r) else limit
