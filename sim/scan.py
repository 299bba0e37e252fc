"""A scan run: one robot drives a route through a house and digitizes it.

The robot's own pipeline builds everything it writes: LiDAR odometry (or, to compare, wheel
odometry alone, or the true poses), a voxel cloud and an occupancy grid. Ground truth is used
after the run, for metrics.json only.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import yaml

from digitize.atomic import (
    discard_if_empty,
    ensure_output_dir,
    replace_dir,
    temporary_dir_for,
    write_text,
)
from digitize.frames import BaseFrame, FrameAssembler
from digitize.mapping import CloudKind, RobotMapper, check_cloud_kind
from digitize.odometry import LidarOdometry, OdometryConfig, deskew
from digitize.pcd import write_pcd
from digitize.trajectory import (
    PoseHistory,
    Trajectory,
    planar_matrix,
    poses_from_planar,
    write_tum,
)
from sim.config import SimConfig
from sim.errors import ConfigError, RouteError, SceneError, check_seed
from sim.lidar import LidarFrame
from sim.route import Route, RouteFollower, check_route
from sim.run import simulate
from sim.scene import Scene

log = logging.getLogger(__name__)

PoseSource = Literal["lidar", "wheel", "truth"]
_MAP_PERIOD_S = 2.0   # how often run.mcap gets the map


@dataclass
class ScanResult:
    out: Path
    points: int
    frames_2d: int
    frames_3d: int
    sim_time_s: float
    wall_time_s: float
    path_length_m: float
    left_out: int = 0   # points fused, left out of scan.pcd: the 2D LiDAR later saw through
    metrics: dict = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)


def run_scan(*, scene: Scene, route: Route, config: SimConfig, out: str | Path, seed: int = 0,
             pose: PoseSource = "lidar", odometry: OdometryConfig | None = None,
             frames: bool = False, mcap: bool = False, cloud: CloudKind = "static",
             mesh: bool = False, progress: Callable[[float, float], None] | None = None,
             sources: dict[str, str] | None = None) -> ScanResult:
    """Drive `route` in `scene`; write scan.pcd, trajectory_est/gt.tum, map.pgm/yaml,
    metrics.json, config.yaml (and frames/ with `frames`, run.mcap with `mcap`: see
    digitize.ros; scan.ply with `mesh`, scan.pcd's surface: see digitize.surface).

    cloud: "static", scan.pcd without what the 2D LiDAR later saw through
    (`RobotMapper.static_cloud`), or "every-return" the robot fused.

    progress(sim_time, expected_total) is called as the simulation advances.
    sources: where the scene and route came from, recorded in config.yaml.
    """
    seed = check_seed(seed)
    for arg, value, kind, error in (("scene", scene, Scene, SceneError),
                                    ("route", route, Route, RouteError),
                                    ("config", config, SimConfig, ConfigError)):
        if not isinstance(value, kind):
            raise error(f"run_scan: {arg} must be a {kind.__name__}, got "
                        f"{type(value).__name__} (load_scene, load_route and load_config "
                        "read the files)")
    check_cloud_kind(cloud, "run_scan: cloud", ConfigError)
    name = (sources or {}).get("route", "route")
    check_route(route, scene, config.robot, name=name)
    existed = Path(out).exists()
    out = ensure_output_dir(out)
    odometry = odometry or OdometryConfig()
    frames_tmp = temporary_dir_for(out / "frames") if frames else None
    try:
        recorder = _recorder(out, config) if mcap else contextlib.nullcontext()
        with recorder as rec:
            result = _scan(scene, route, config, odometry, seed, pose, cloud, out, frames_tmp,
                           rec, progress, name, mesh)
        if rec is not None:
            result.files.append(out / "run.mcap")
        if frames_tmp is not None:
            replace_dir(frames_tmp, out / "frames")
            result.files.append(out / "frames")
    except BaseException:
        if frames_tmp is not None and frames_tmp.exists():
            shutil.rmtree(frames_tmp, ignore_errors=True)
        discard_if_empty(out, existed)
        raise
    used = {"seed": seed, "pose": pose, "cloud": cloud, **(sources or {}),
            "sim": config.model_dump(mode="json"), "odometry": odometry.model_dump(mode="json")}
    write_text(out / "config.yaml", yaml.safe_dump(used, sort_keys=False))
    result.files.append(out / "config.yaml")
    return result


class _PoseStep:
    """Pose of each frame from the chosen source, and its points deskewed to the frame's stamp."""

    def __init__(self, source: PoseSource, odometry: OdometryConfig):
        self.source = source
        self.lidar = LidarOdometry(odometry) if source == "lidar" else None
        self.seconds = 0.0
        self.frames = 0

    def __call__(self, frame: BaseFrame, wheel: PoseHistory, truth: PoseHistory
                 ) -> tuple[np.ndarray, np.ndarray]:
        start = time.perf_counter()
        if self.lidar is not None:
            step = self.lidar.register(frame, wheel)
            pose, points = step.pose, step.points
        else:
            # Truth is in the world frame; make it relative to the start like the others.
            history = wheel if self.source == "wheel" else truth
            x, y, yaw = history.relative(0.0, np.array([frame.stamp]))[0]
            pose, points = planar_matrix(x, y, yaw), deskew(frame, history)
        self.seconds += time.perf_counter() - start
        self.frames += 1
        return pose, points


def _recorder(out: Path, config: SimConfig):
    from digitize.ros import McapRecorder

    return McapRecorder(out / "run.mcap", scan_columns=config.lidar_2d.samples)


def _scan(scene, route, config: SimConfig, odometry: OdometryConfig, seed, pose: PoseSource,
          cloud: CloudKind, out: Path, frames_dir, rec, progress, name: str,
          mesh: bool) -> ScanResult:
    wall_start = time.perf_counter()
    start = route.start_pose()
    # The odometry frame starts at the route's start pose, which the user gave.
    mapper = RobotMapper(robot=0, T_world_odom=planar_matrix(*start), voxel=config.map_voxel,
                         plane=cloud == "static", free_below=config.lidar_2d.mount[2])
    assembler = FrameAssembler()
    pose_step = _PoseStep(pose, odometry)
    written = [0]
    T_map_odom = planar_matrix(*start)
    next_map = [0.0]

    def integrate(combined, wheel: PoseHistory, truth: PoseHistory) -> None:
        T_odom_base, points = pose_step(combined, wheel, truth)
        mapper.integrate(combined, T_odom_base, points)
        if rec is not None:
            rec.odometry(0, combined.stamp, T_odom_base, T_map_odom=T_map_odom)
            if combined.stamp >= next_map[0]:
                next_map[0] = combined.stamp + _MAP_PERIOD_S
                rec.grid(combined.stamp, mapper.grid.to_grid())

    def on_frame(frame: LidarFrame, wheel: PoseHistory, truth: PoseHistory) -> None:
        if frames_dir is not None and frame.sensor == "lidar_3d":
            _write_frame(frames_dir, written[0], frame)
            written[0] += 1
        if rec is not None:
            rec.odometry_history(0, wheel)
            rec.sweep(0, frame)
        for combined in assembler.add(frame):
            integrate(combined, wheel, truth)

    expected = route.length() / route.speed * 1.3 + 10.0
    run = simulate(scene=scene, config=config, seed=seed, start=start,
                   driver=RouteFollower(route, config.robot), on_frame=on_frame,
                   max_time=3 * expected + 60.0,
                   progress=None if progress is None else (lambda t: progress(t, expected)))
    for combined in assembler.flush():
        integrate(combined, run.wheel, run.truth)
    if not pose_step.frames:   # each frame mapped went through it
        raise RouteError(f"{name}: {route.length():.2f} m at {route.speed:g} m/s ended after "
                         f"{run.sim_time_s:.2f} s, before a 3D sweep "
                         f"({1 / config.lidar_3d.rate_hz:g} s) was complete: nothing to map")
    if rec is not None:
        rec.odometry_history(0, run.wheel)
        rec.grid(run.sim_time_s, mapper.grid.to_grid())

    # Outputs of the robot's own pipeline.
    points, fields = mapper.cloud_of(cloud)
    write_pcd(out / "scan.pcd", points, fields=fields)
    estimate = mapper.trajectory()
    write_tum(out / "trajectory_est.tum", estimate)
    gt_planar = run.truth.at(estimate.stamps)
    truth = Trajectory(estimate.stamps, poses_from_planar(*gt_planar.T))
    write_tum(out / "trajectory_gt.tum", truth)
    mapper.grid.to_grid().save(out)
    surface = _surface(points, fields["first_seen"], estimate, config, out) if mesh else None
    # Evaluation against ground truth.
    metrics = evaluate(scene=scene, config=config, estimate=estimate, truth=truth,
                       cloud=points, grid=mapper.grid.to_grid(), surface=surface)
    metrics.update({"pose_source": pose, "frames": pose_step.frames,
                    "odometry_hz": pose_step.frames / max(pose_step.seconds, 1e-9),
                    "path_length_m": truth.path_length(), "sim_time_s": run.sim_time_s,
                    "wall_time_s": time.perf_counter() - wall_start})
    if pose_step.lidar is not None:
        metrics["odometry_fallbacks"] = pose_step.lidar.fallbacks
    write_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    log.info("scan: %d points from %d 3D and %d 2D frames", len(points), run.frames_3d,
             run.frames_2d)
    if progress is not None:
        progress(run.sim_time_s, run.sim_time_s)
    return ScanResult(out=out, points=len(points), frames_2d=run.frames_2d,
                      frames_3d=run.frames_3d, sim_time_s=run.sim_time_s,
                      wall_time_s=time.perf_counter() - wall_start,
                      path_length_m=truth.path_length(), left_out=len(mapper.cloud) - len(points),
                      metrics=metrics,
                      files=[out / n for n in ("scan.pcd", "trajectory_est.tum",
                                               "trajectory_gt.tum", "map.pgm", "map.yaml",
                                               "metrics.json")] +
                      ([out / "scan.ply"] if mesh else []))


def _surface(points: np.ndarray, first_seen: np.ndarray, estimate: Trajectory,
             config: SimConfig, out: Path):
    """scan.ply: the cloud's surface, each point's normal towards the 3D LiDAR's pose when it
    first saw it (on the robot's own track)."""
    from digitize.surface import reconstruct_surface, viewpoints_from_tracks, write_mesh

    viewpoints = viewpoints_from_tracks(points, [estimate],
                                        first_seen=first_seen + estimate.stamps[0],
                                        sensor_height=config.lidar_3d.mount[2])
    surface = reconstruct_surface(points, viewpoints)
    write_mesh(out / "scan.ply", surface)
    return surface


def evaluate(*, scene: Scene, config: SimConfig, estimate: Trajectory, truth: Trajectory,
             cloud: np.ndarray, grid, surface=None) -> dict:
    """Trajectory and map metrics (digitize.metrics) against the scene's ground truth; of
    `surface` too (a digitize.surface.Surface), when given."""
    from digitize import metrics as m
    from sim.lidar import mount_transform
    from sim.scene import scene_mesh, truth_grid

    out = {"ate_rmse_m": m.ate_rmse(estimate, truth), "rpe_percent": m.rpe_percent(estimate, truth),
           "drift_percent": m.drift_percent(estimate, truth),
           "yaw_drift_deg_per_10m": m.yaw_drift_deg_per_10m(estimate, truth)}
    mesh = scene_mesh(scene)
    lidar = config.lidar_3d
    T_robot_sensor = mount_transform(lidar.mount, lidar.mount_pitch_deg)
    keep = np.linspace(0, len(truth) - 1, min(len(truth), 80)).astype(int)
    sensors = truth.poses[keep] @ T_robot_sensor
    samples = m.observable_samples(mesh, sensors, vertical_fov_deg=lidar.vertical_fov_deg,
                                   min_range=lidar.min_range)
    if len(cloud) and len(samples):
        out.update(m.map_scores(cloud, mesh, samples))
    if surface is not None and len(samples):
        out.update(m.surface_scores(surface.vertices, surface.faces, mesh, samples))
    out.update(m.occupancy_iou(grid, truth_grid(scene, resolution=grid.resolution)))
    return {k: (round(v, 6) if isinstance(v, float) and math.isfinite(v) else v)
            for k, v in out.items()}


def _write_frame(folder: Path, index: int, frame: LidarFrame) -> None:
    """One 3D frame in its sensor frame: x y z intensity beam, plus the per-point time offset."""
    write_pcd(folder / f"{index:06d}.pcd", frame.points,
              fields={"intensity": frame.intensity, "beam": frame.beam,
                      "t": (frame.times - frame.stamp).astype(np.float32)})
