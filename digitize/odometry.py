"""LiDAR odometry for a wheeled indoor robot: KISS-ICP's registration with a wheel prior.

KISS-ICP alone predicts each pose with a constant-velocity model and deskews with it. A wheeled
robot knows better: its wheel odometry. So each step here
  1. deskews the frame with the wheel odometry's motion at each point's own time,
  2. keeps the floor out of what is registered (a large flat floor gives point-to-point ICP
     nothing in x, y or yaw; DESIGN.md measured it biasing bare KISS-ICP - with the wheel prior
     it still costs accuracy and speed, see benchmarks/bench_odometry.py) but in the map,
  3. registers only once the wheels say the robot has moved 15 cm or turned 7 degrees since the
     last registered frame (keyframe), chaining wheel increments in between: about 3x the
     throughput of registering every frame for a few millimetres of ATE, and a standing robot
     cannot drift at all;
  4. starts ICP from the keyframe pose composed with the wheel increment, stops it once a step
     moves the pose by under 1 mm (to KISS-ICP's 0.1 mm, aligns took 2.7x as long), and falls
     back to the wheel increment when ICP disagrees with it beyond a bound or the frame is too
     sparse (logged), and
  5. on a flat floor, keeps z, roll and pitch fixed (planar).

KISS-ICP pitfalls handled here: `voxel_size` is always set; the adaptive threshold's
`min_motion_th` is lowered to what a JetBot moves per frame (3 cm, where the stock 0.1 m would
never update it); sparse frames are checked after the double down-sampling; equal timestamps
need no deskew and are never divided by.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from digitize.frames import BaseFrame
from digitize.trajectory import PoseHistory, planar_matrix, to_planar

log = logging.getLogger(__name__)


class OdometryConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    voxel_size: float = Field(0.1, gt=0, description="KISS-ICP map voxel, m")
    max_points_per_voxel: int = Field(5, gt=0, description="KISS-ICP's default is 20: four "
                                      "times the points per correspondence search, and no "
                                      "more accurate indoors (benchmarks/bench_odometry.py)")
    min_range: float = Field(0.15, ge=0)
    max_range: float = Field(20.0, gt=0)
    floor_z: float = Field(0.05, description="points below this (base frame) are not registered")
    planar: bool = True
    wheel_prior: bool = True
    initial_threshold: float = Field(0.3, gt=0, description="m, before the threshold adapts")
    min_motion: float = Field(0.01, gt=0, description="m, KISS-ICP's min_motion_th")
    max_deviation_m: float = Field(0.10, gt=0, description="ICP vs wheel per frame, m")
    max_deviation_deg: float = Field(3.0, gt=0, description="ICP vs wheel per frame, degrees")
    min_points: int = Field(80, gt=0, description="fewer registration points: use the wheel")
    key_distance: float = Field(0.15, ge=0, description="register after moving this far, m")
    key_angle_deg: float = Field(7.0, ge=0, description="or after turning this much, degrees")
    max_iterations: int = Field(500, gt=0)
    convergence: float = Field(1e-3, gt=0, description="ICP stops once an iteration changes "
                               "the pose by less (m and rad); KISS-ICP's default is 1e-4")
    threads: int = Field(1, ge=0, description="KISS-ICP threads (0: all cores)")


@dataclass
class OdometryStep:
    """pose: (4, 4) T_odom_base at the frame's stamp; points: (N, 3) the frame's points (same
    order) deskewed to that instant; icp: whether ICP's estimate was used (else the wheel
    increment, for `reason`)."""

    stamp: float
    pose: np.ndarray
    points: np.ndarray
    icp: bool
    reason: str = ""


def deskew(frame: BaseFrame, motion: PoseHistory) -> np.ndarray:
    """Frame points moved into the base frame at the frame's stamp, using `motion` (planar
    poses over time, e.g. wheel odometry) for where the body was at each point's instant."""
    if len(frame) == 0 or np.ptp(frame.times) == 0:
        return frame.points.copy()
    # A spinning sensor measures a column of beams at one instant: each run of equal times is
    # moved once, the same motion as point by point for a sixteenth of a 16-beam sweep's work.
    t = frame.times
    run = np.empty(len(t), dtype=bool)
    run[0] = True
    np.not_equal(t[1:], t[:-1], out=run[1:])
    first = np.flatnonzero(run)
    rel = motion.relative(frame.stamp, t[first])  # body at t_i, seen from the body at stamp
    c, s, dx, dy = np.cos(rel[:, 2]), np.sin(rel[:, 2]), rel[:, 0], rel[:, 1]
    if len(first) < len(t):
        count = np.diff(first, append=len(t))
        c, s, dx, dy = (np.repeat(v, count) for v in (c, s, dx, dy))
    p = frame.points
    return np.stack([c * p[:, 0] - s * p[:, 1] + dx,
                     s * p[:, 0] + c * p[:, 1] + dy, p[:, 2]], axis=1)


class LidarOdometry:
    """Our odometry: one `register` call per frame, in time order."""

    def __init__(self, config: OdometryConfig | None = None):
        from kiss_icp.mapping import VoxelHashMap
        from kiss_icp.pybind import kiss_icp_pybind
        from kiss_icp.registration import Registration
        from kiss_icp.voxelization import voxel_down_sample

        self.config = cfg = config or OdometryConfig()
        self._voxelize = voxel_down_sample
        self._registration = Registration(max_num_iterations=cfg.max_iterations,
                                          convergence_criterion=cfg.convergence,
                                          max_num_threads=cfg.threads)
        self._map = VoxelHashMap(voxel_size=cfg.voxel_size, max_distance=cfg.max_range,
                                 max_points_per_voxel=cfg.max_points_per_voxel)
        self._threshold = kiss_icp_pybind._AdaptiveThreshold(
            initial_threshold=cfg.initial_threshold, min_motion_th=cfg.min_motion,
            max_range=cfg.max_range)
        self.pose = np.eye(4)
        self._key_pose = np.eye(4)
        self._key_stamp: float | None = None
        self.fallbacks = 0
        self.frames = 0

    def register(self, frame: BaseFrame, wheel: PoseHistory) -> OdometryStep:
        """Estimate T_odom_base at `frame.stamp` from the frame and the wheel odometry."""
        cfg = self.config
        # 1. Deskew with the wheel motion during the sweep.
        deskewed = deskew(frame, wheel)
        # 2. Initial guess: the last registered pose moved by the wheels since (or held still).
        delta = self._wheel_delta(frame.stamp, wheel) if cfg.wheel_prior else np.eye(4)
        guess = self._key_pose @ delta
        first = self._key_stamp is None
        self.frames += 1
        moved = float(np.hypot(delta[0, 3], delta[1, 3]))
        turned = abs(math.degrees(math.atan2(delta[1, 0], delta[0, 0])))
        if not first and cfg.wheel_prior and moved < cfg.key_distance and \
                turned < cfg.key_angle_deg:
            # Too little motion for ICP to measure against a map of the same sampling pattern.
            self.pose = guess
            return OdometryStep(frame.stamp, guess.copy(), deskewed, False, "between keyframes")
        # 3. A keyframe: what lies within range, KISS-ICP's double down-sampling of what is
        # not floor.
        r = np.linalg.norm(deskewed - frame.origin, axis=1)
        points = np.compress((r >= cfg.min_range) & (r <= cfg.max_range), deskewed, axis=0)
        above = np.compress(points[:, 2] >= cfg.floor_z, points, axis=0)
        frame_down = self._voxelize(above, cfg.voxel_size * 0.5)
        source = self._voxelize(frame_down, cfg.voxel_size * 1.5)
        icp, reason, new_pose = True, "", guess
        if first:
            reason = "first frame"  # the map is empty; the odometry frame starts here
        elif len(source) < cfg.min_points:
            icp, reason = False, f"{len(source)} points to register"
        else:
            sigma = self._threshold._compute_threshold()
            new_pose = self._registration.align_points_to_map(
                points=source, voxel_map=self._map, initial_guess=guess,
                max_correspondance_distance=3 * sigma, kernel=sigma / 3)
            if cfg.planar:
                new_pose = to_planar(new_pose)
            # 4. Divergence guard: ICP must stay near what the wheels say.
            dev = np.linalg.inv(guess) @ new_pose
            dev_t = float(np.linalg.norm(dev[:3, 3]))
            dev_r = math.degrees(math.acos(np.clip((np.trace(dev[:3, :3]) - 1) / 2, -1, 1)))
            if dev_t > cfg.max_deviation_m or dev_r > cfg.max_deviation_deg:
                icp, reason, new_pose = False, f"ICP off the wheels by {dev_t:.3f} m, " \
                    f"{dev_r:.2f} deg", guess
            else:
                self._threshold._update_model_deviation(model_deviation=dev)
        if not icp:
            self.fallbacks += 1
            log.info("odometry at %.2f s: wheel increment used (%s)", frame.stamp, reason)
        # 5. Update the local map with the registered frame; it is the new keyframe.
        if len(frame_down):
            self._map.update(frame_down, new_pose)
        self.pose = self._key_pose = new_pose
        self._key_stamp = frame.stamp
        return OdometryStep(frame.stamp, new_pose.copy(), deskewed, icp, reason)

    def _wheel_delta(self, stamp: float, wheel: PoseHistory) -> np.ndarray:
        if self._key_stamp is None:
            return np.eye(4)
        dx, dy, dyaw = wheel.relative_one(self._key_stamp, stamp)
        return planar_matrix(dx, dy, dyaw)


class StockKissICP:
    """KISS-ICP as shipped (constant-velocity prediction and deskew), for comparison: the
    baseline the wheel prior must beat. `voxel_size` set as KISS-ICP's own loader does
    (max_range / 100)."""

    def __init__(self, *, max_range: float = 20.0, min_range: float = 0.15):
        from kiss_icp.config import KISSConfig
        from kiss_icp.kiss_icp import KissICP

        config = KISSConfig()
        config.data.max_range, config.data.min_range = max_range, min_range
        config.mapping.voxel_size = max_range / 100.0
        self._icp = KissICP(config)

    def register(self, frame: BaseFrame, wheel: PoseHistory | None = None) -> OdometryStep:
        span = np.ptp(frame.times) if len(frame) else 0.0
        stamps = (frame.times - frame.times.min()) / span if span > 0 else \
            np.zeros(len(frame))
        self._icp.register_frame(frame.points, stamps)
        return OdometryStep(frame.stamp, self._icp.last_pose.copy(), frame.points, True)
