"""Configuration of the simulated robot, its sensors and its navigation: small pydantic sections,
loaded from YAML.

Every run writes the config it used (`config.yaml`), so a run can be repeated exactly.
"""

from __future__ import annotations

import math
import os
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from digitize.trails import Body
from sim.errors import ConfigError
from sim.yamlio import as_model, load_mapping, load_model


class _Section(BaseModel):
    # Finite numbers only: a NaN mount or an infinite speed passed every bound (NaN compares
    # false, inf > 0) and the run went on with sensors that saw nothing.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class RobotConfig(_Section):
    """A JetBot-class differential-drive robot (the paper's: 315 mm x 210 mm)."""

    length: float = Field(0.315, gt=0)
    width: float = Field(0.21, gt=0)
    height: float = Field(0.18, gt=0, description="body height above the ground clearance, "
                          "up to the top of the 2D LiDAR's housing")
    ground_clearance: float = Field(0.02, ge=0)
    max_speed: float = Field(0.3, gt=0, description="m/s")
    max_turn_rate: float = Field(1.5, gt=0, description="rad/s")

    @property
    def radius(self) -> float:
        """Circumscribed radius: the room the robot needs to turn in place."""
        return math.hypot(self.length / 2, self.width / 2)

    def body(self, margin: float = 0.02) -> Body:
        """The room the robot takes in a teammate's cloud: its radius and `margin` round it,
        from 5 cm over the floor to 5 cm over its top."""
        return Body(radius=self.radius + margin, top=self.ground_clearance + self.height + 0.05)


class WheelConfig(_Section):
    """Wheel encoders and what makes wheel odometry drift."""

    radius: float = Field(0.0325, gt=0, description="nominal wheel radius")
    base: float = Field(0.18, gt=0, description="nominal distance between the wheels")
    ticks_per_rev: int = Field(1024, gt=0)
    radius_error: float = Field(0.005, ge=0, description="std of each wheel's true/nominal - 1")
    base_error: float = Field(0.01, ge=0, description="std of true/nominal wheel base - 1")
    slip: float = Field(0.01, ge=0, description="std of the per-step share of travel lost")
    tick_noise: float = Field(0.3, ge=0, description="std of each reading's jitter, ticks")


class Lidar2DConfig(_Section):
    """A horizontal RPLiDAR A1M8."""

    rate_hz: float = Field(5.5, gt=0)
    samples: int = Field(1450, gt=0, description="samples per turn (8000 samples/s)")
    min_range: float = Field(0.15, ge=0)
    max_range: float = Field(12.0, gt=0)
    sigma_min: float = Field(0.0005, ge=0, description="noise floor, m")
    sigma_rel: float = Field(0.01, ge=0, description="noise as a share of range")
    mount: tuple[float, float, float] = (0.0, 0.0, 0.15)
    mount_pitch_deg: float = 0.0

    @model_validator(mode="after")
    def _ranges(self):
        if self.min_range >= self.max_range:
            raise ValueError("min_range must be below max_range")
        return self


class Lidar3DConfig(_Section):
    """A tilted multi-beam LiDAR that sees floor, furniture and walls."""

    rate_hz: float = Field(10.0, gt=0)
    beams: int = Field(16, gt=0)
    vertical_fov_deg: float = Field(30.0, gt=0, lt=180)
    columns: int = Field(900, gt=0)
    min_range: float = Field(0.1, ge=0)
    max_range: float = Field(20.0, gt=0)
    sigma: float = Field(0.015, ge=0, description="range noise std, m")
    mount: tuple[float, float, float] = (0.05, 0.0, 0.25)
    mount_pitch_deg: float = Field(10.0, description="tilt down, degrees")

    @model_validator(mode="after")
    def _ranges(self):
        if self.min_range >= self.max_range:
            raise ValueError("min_range must be below max_range")
        return self


class CameraConfig(_Section):
    """The JetBot's front camera, rendered small and slowly with PyBullet's TinyRenderer."""

    width: int = Field(160, ge=16, description="pixels")
    height: int = Field(120, ge=12, description="pixels")
    # The JetBot's IMX219-160 lens sees 160 degrees across its diagonal; a pinhole render that
    # wide is all stretched edges, so this is a pinhole 90 degrees high, 106 wide (4:3).
    fov_deg: float = Field(90.0, gt=0, lt=170, description="vertical field of view")
    rate_hz: float = Field(2.0, gt=0)
    mount: tuple[float, float, float] = (0.12, 0.0, 0.22)
    mount_pitch_deg: float = Field(8.0, description="tilt down, degrees")
    near: float = Field(0.05, gt=0)
    far: float = Field(8.0, gt=0)
    max_range: float = Field(5.0, gt=0, description="detections farther than this are dropped")
    min_pixels: int = Field(6, ge=1, description="smallest blob that counts as a victim")

    @model_validator(mode="after")
    def _planes(self):
        if self.near >= self.far:
            raise ValueError("near must be below far")
        return self


class RadioConfig(_Section):
    """Log-distance path loss with a loss per wall crossed (a 2.4 GHz indoor link)."""

    tx_power_dbm: float = 20.0
    loss_1m_db: float = Field(40.0, ge=0, description="path loss at 1 m")
    exponent: float = Field(2.5, gt=0, description="path-loss exponent")
    wall_loss_db: float = Field(6.0, ge=0, description="per wall crossed")
    sensitivity_dbm: float = Field(-85.0, description="link level 0 at or below this")
    good_dbm: float = Field(-55.0, description="link level 1 at or above this")
    latency_s: float = Field(0.02, ge=0)
    bandwidth_bps: float = Field(2e6, gt=0, description="bytes per second at link level 1")
    reliable_above: float = Field(0.3, gt=0, le=1,
                                  description="link level from which no message is lost")

    @model_validator(mode="after")
    def _levels(self):
        if self.sensitivity_dbm >= self.good_dbm:
            raise ValueError("sensitivity_dbm must be below good_dbm")
        return self


class BatteryConfig(_Section):
    """Energy: a constant draw (computer, sensors) plus the motors' draw while driving."""

    capacity_wh: float = Field(30.0, gt=0, description="three 18650 cells")
    idle_w: float = Field(6.0, ge=0)
    drive_w: float = Field(3.0, ge=0, description="extra draw at full speed")
    reserve: float = Field(0.05, ge=0, lt=1, description="share kept for the way back")


class NavConfig(_Section):
    """How a robot explores: replanning, path following, safety and victims."""

    replan_s: float = Field(2.0, gt=0, description="re-check the goal this often")
    inflate: float = Field(0.22, ge=0, description="paths keep this far from obstacles, m")
    inflate_tight: float = Field(0.14, ge=0, description="when nothing is reachable so, paths "
                                 "may pass this close (a stopped robot in a doorway)")
    lookahead: float = Field(0.35, gt=0)
    lookahead_tight: float = Field(0.15, gt=0, description="held back, the path is followed "
                                   "this closely: cutting its bends brings the body near "
                                   "the corner they go round")
    speed: float = Field(0.3, gt=0, description="cruise speed, m/s")
    goal_tolerance: float = Field(0.3, gt=0)
    frontier_min_cells: int = Field(8, ge=1)
    frontier_min_gain: float = Field(0.1, ge=0, description="a frontier must reveal at least "
                                     "this much unknown area, m^2 (its value V): slivers of "
                                     "unknown along a wall's face reveal nothing")
    speck_cells: int = Field(12, ge=0, description="unknown specks up to this size in open "
                             "space count as free")
    sensor_range: float = Field(4.0, gt=0, description="for a frontier's information gain")
    stuck_s: float = Field(6.0, gt=0, description="no progress this long: give the goal up")
    blacklist_radius: float = Field(0.5, gt=0)
    distance: Literal["path", "euclidean"] = Field(
        "path", description="d of eq. 9 in the allocation: the path length on the team grid, "
        "or the straight line (which runs through walls)")
    held_radius: float = Field(4.0, ge=0, description="frontiers this close to a teammate's "
                               "goal are its (in P): it will see them from there (the sensor "
                               "range)")
    safety_gap: float = Field(0.025, gt=0, description="no move may bring the body closer than "
                              "this to anything the 2D LiDAR sees, m")
    guard_s: float = Field(0.3, gt=0, description="a move is checked this far ahead, s")
    moving_s: float = Field(0.3, gt=0, description="a scan point near a teammate (any near "
                            "point, for a robot alone) is moving when the scan this long "
                            "before saw free space there: its readings within `moving_gap` of "
                            "the point's bearing all reached more than `moving_gap` beyond")
    moving_gap: float = Field(0.04, gt=0, description="m")
    moved_memory_s: float = Field(1.5, ge=0, description="scan points within `moved_reach` of "
                                  "where something was seen moving this recently may be a "
                                  "robot, which may set off again at any moment, s")
    moved_reach: float = Field(0.15, gt=0, description="scan points this near where "
                               "something was seen moving, or this far beyond a teammate's "
                               "body from where it last said it was, may be a robot, m")
    mate_reach: float = Field(0.3, gt=0, description="scan points this far beyond a teammate's "
                              "body from where it last said it was are tested for moving (its "
                              "word may be half a second old), m")
    blind_memory_s: float = Field(3.0, ge=0, description="scan points the body has since come "
                                  "so near that they are inside the 2D LiDAR's minimum range "
                                  "(no longer seen) are still guarded this long, s")
    victim_approach: float = Field(0.6, gt=0, description="stop this far from a victim, m")
    victim_merge: float = Field(1.2, gt=0, description="sightings closer than this are one victim")
    teammate_radius: float = Field(0.12, gt=0, description="a teammate's body, planned around "
                                   "(plus `inflate`) in collaboration")
    yield_s: float = Field(1.0, gt=0, description="robot k held back by its guard this long, "
                           "times k + 1, backs off to give way")
    state_period_s: float = Field(0.5, gt=0)
    map_period_s: float = Field(2.0, gt=0)
    map_growth: float = Field(1.5, gt=1, description="a map whose known cells have grown by "
                              "this factor since the last one sent goes out sooner, one "
                              "`state_period_s` after it; a teammate's map so grown is news "
                              "that frontier goals are chosen again on")
    stale_s: float = Field(5.0, gt=0, description="a teammate unheard this long is gone")
    look_range: float = Field(3.0, gt=0, description="how far a camera is trusted to spot a "
                              "victim, m: once no frontier is left, known free space that no "
                              "camera has looked at from this close is searched")
    look_min_area: float = Field(0.25, ge=0, description="unlooked-at patches smaller than "
                                 "this, m^2, are not worth a trip")
    make_way: float = Field(1.0, gt=0, description="a robot with nothing to do this close to "
                            "a teammate moves off (it may stand in a doorway the teammate "
                            "needs), m")
    stalled_reach: float = Field(0.3, gt=0, description="a robot that gave a goal up for "
                                 "want of progress holds no frontier (tells of no goal) until "
                                 "it is this far from where it gave up, m")


class SimConfig(_Section):
    """Everything a simulated scan run needs besides the scene and the route."""

    dt: float = Field(0.01, gt=0, le=0.05, description="control and physics step, s")
    raycast: Literal["embree", "pybullet"] = "embree"
    threads: int = Field(2, ge=1, description="ray-casting threads")
    map_voxel: float = Field(0.03, gt=0, description="voxel size of the accumulated cloud, m")
    robot: RobotConfig = RobotConfig()
    wheels: WheelConfig = WheelConfig()
    lidar_2d: Lidar2DConfig = Lidar2DConfig()
    lidar_3d: Lidar3DConfig = Lidar3DConfig()
    camera: CameraConfig = CameraConfig()
    radio: RadioConfig = RadioConfig()
    battery: BatteryConfig = BatteryConfig()


def load_config(path: str | os.PathLike | None) -> SimConfig:
    """The defaults, overridden by the YAML file at `path` when given (an empty file
    overrides nothing)."""
    if path is None:
        return SimConfig()
    return load_model(path, SimConfig, ConfigError, empty_ok=True)


def read_run_config(path: str | os.PathLike | None, keys: tuple[str, ...]) -> dict:
    """A `--config` file of a command that writes a config.yaml holding `keys` (a scan's:
    seed, pose, scene, route, sim, odometry): that file's mapping, its `sim:` validated as a
    `SimConfig`; or, as `load_config` reads, the simulation config's fields alone, as
    {"sim": SimConfig}. None: {}. Problems raise `ConfigError` with the file and the field;
    the other parts are the command's to check."""
    if path is None:
        return {}
    raw = load_mapping(path, ConfigError, empty_ok=True)
    other = [k for k in raw if k not in keys]
    if "sim" in raw and other:   # a run's config.yaml, though not of this command (a scan's)
        raise ConfigError(f"{path}: {other[0]}: not a field of this command's config file, "
                          f"which holds {', '.join(keys)} (or the simulation's fields alone)")
    if not raw or other:
        return {"sim": as_model(raw, SimConfig, ConfigError, path)}
    return {**raw, "sim": as_model(raw.get("sim") or {}, SimConfig, ConfigError, path, "sim")}
