"""A scan run: one robot drives a route through a house; its dual LiDAR frames become a PCD.

In this version the cloud is assembled at the true poses (each point at the pose of its own
instant); the odometry issue switches it to the robot's estimated poses.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from digitize.atomic import ensure_output_dir, replace_dir, temporary_dir_for, write_text
from digitize.fusion import VoxelMap
from digitize.pcd import write_pcd
from digitize.trajectory import Trajectory, poses_from_planar, write_tum
from sim.config import SimConfig
from sim.errors import RouteError
from sim.lidar import DualLidar, LidarFrame, PoseHistory
from sim.raycast import make_caster
from sim.robot import DiffDriveRobot
from sim.route import Route, RouteFollower, check_route
from sim.scene import Scene
from sim.world import World, connect

log = logging.getLogger(__name__)

_STUCK_SECONDS = 1.0   # blocked this long without a break: the route cannot be followed


@dataclass
class ScanResult:
    out: Path
    points: int
    frames_2d: int
    frames_3d: int
    sim_time_s: float
    wall_time_s: float
    path_length_m: float
    files: list[Path] = field(default_factory=list)


def run_scan(*, scene: Scene, route: Route, config: SimConfig, out: str | Path, seed: int = 0,
             frames: bool = False, progress: Callable[[float, float], None] | None = None,
             sources: dict[str, str] | None = None) -> ScanResult:
    """Drive `route` in `scene` and write scan.pcd, trajectory_gt.tum, config.yaml (+ frames/).

    progress(sim_time, expected_total) is called as the simulation advances.
    sources: where the scene and route came from, recorded in config.yaml.
    """
    check_route(route, scene, config.robot)
    out = ensure_output_dir(out)
    frames_tmp = temporary_dir_for(out / "frames") if frames else None
    try:
        result = _drive(scene, route, config, seed, out, frames_tmp, progress)
        if frames_tmp is not None:
            replace_dir(frames_tmp, out / "frames")
            result.files.append(out / "frames")
    except BaseException:
        if frames_tmp is not None and frames_tmp.exists():
            import shutil
            shutil.rmtree(frames_tmp, ignore_errors=True)
        raise
    used = {"seed": seed, **(sources or {}), "sim": config.model_dump(mode="json")}
    write_text(out / "config.yaml", yaml.safe_dump(used, sort_keys=False))
    result.files.append(out / "config.yaml")
    return result


def _drive(scene, route, config: SimConfig, seed, out: Path, frames_dir, progress) -> ScanResult:
    wall_start = time.perf_counter()
    world = World(connect(), scene)
    robot = DiffDriveRobot(world, route.start_pose(), config=config.robot, wheels=config.wheels,
                           rng=np.random.default_rng([seed, 0, 0]))
    caster = make_caster(world, config.raycast, threads=config.threads)
    lidar = DualLidar(config.lidar_2d, config.lidar_3d)
    lidar_rng = np.random.default_rng([seed, 0, 1])
    follower = RouteFollower(route, config.robot)
    history = PoseHistory()
    history.append(0.0, robot.pose)
    cloud = VoxelMap(config.map_voxel, robot=robot.index)
    gt_t, gt_pose = [], []
    counts = {"lidar_2d": 0, "lidar_3d": 0}
    expected = route.length() / route.speed * 1.3 + 10.0
    limit = 3 * expected + 60.0
    t, blocked_for, step = 0.0, 0.0, 0
    while not follower.done:
        # 1. Drive one step and record where the robot truly went.
        v, w = follower.command(robot.pose)
        moved = robot.step(v, w, config.dt)
        step += 1
        t = step * config.dt
        history.append(t, robot.pose)
        blocked_for = blocked_for + config.dt if moved.blocked else 0.0
        if blocked_for >= _STUCK_SECONDS or t > limit:
            x, y, _ = robot.pose
            why = "is stuck" if blocked_for >= _STUCK_SECONDS else "ran out of time"
            raise RouteError(f"route: the robot {why} at ({x:.2f}, {y:.2f}) on the way to "
                             f"waypoints[{follower.target}] after {t:.1f} s")
        # 2. Collect finished sweeps; place their points in the world at their own instants.
        for frame in lidar.poll(t, history, caster, robot=robot.index, rng=lidar_rng):
            counts[frame.sensor] += 1
            cloud.add(_to_world(frame, history), frame.intensity)
            if frame.sensor == "lidar_3d":
                gt_t.append(frame.stamp)
                gt_pose.append(history.at(np.array([frame.stamp]))[0])
                if frames_dir is not None:
                    _write_frame(frames_dir, counts["lidar_3d"] - 1, frame)
        history.trim_before(lidar.oldest_pending)
        if progress is not None and step % 10 == 0:
            progress(t, expected)
    points, fields = cloud.cloud()
    write_pcd(out / "scan.pcd", points, fields=fields)
    gt = np.asarray(gt_pose).reshape(-1, 3)
    trajectory = Trajectory(np.asarray(gt_t), poses_from_planar(gt[:, 0], gt[:, 1], gt[:, 2]))
    write_tum(out / "trajectory_gt.tum", trajectory)
    log.info("scan: %d points from %d 3D and %d 2D frames", len(points), counts["lidar_3d"],
             counts["lidar_2d"])
    if progress is not None:
        progress(t, t)
    return ScanResult(out=out, points=len(points), frames_2d=counts["lidar_2d"],
                      frames_3d=counts["lidar_3d"], sim_time_s=t,
                      wall_time_s=time.perf_counter() - wall_start,
                      path_length_m=trajectory.path_length(),
                      files=[out / "scan.pcd", out / "trajectory_gt.tum"])


def _to_world(frame: LidarFrame, history: PoseHistory) -> np.ndarray:
    """Each point through T_world_robot(t_i) @ T_robot_sensor."""
    T = frame.T_robot_sensor
    p_robot = frame.points.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    x, y, yaw = history.at(frame.times).T
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([x + c * p_robot[:, 0] - s * p_robot[:, 1],
                     y + s * p_robot[:, 0] + c * p_robot[:, 1], p_robot[:, 2]], axis=1)


def _write_frame(folder: Path, index: int, frame: LidarFrame) -> None:
    """One 3D frame in its sensor frame: x y z intensity beam, plus the per-point time offset."""
    write_pcd(folder / f"{index:06d}.pcd", frame.points,
              fields={"intensity": frame.intensity, "beam": frame.beam,
                      "t": (frame.times - frame.stamp).astype(np.float32)})
