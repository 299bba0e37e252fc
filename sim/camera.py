"""The front camera (PyBullet's TinyRenderer) and the victim detector (OpenCV).

The camera renders the world from where the robot truly is, as a real camera would; the
detector sees only the RGB-D image. It finds the victims' high-visibility orange by colour,
measures each blob's points from the depth image and returns them in the robot's base frame.
Placing them in the map is the robot's job, with its own pose estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from sim.config import CameraConfig
from sim.lidar import mount_transform

# High-visibility orange in OpenCV's HSV (hue 0-180): saturated and bright, unlike the brown
# furniture (saturation ~0.5) or the grey walls and floor.
_HUE = (0, 18)
_MIN_SATURATION = 180
_MIN_VALUE = 70


@dataclass
class Image:
    stamp: float
    rgb: np.ndarray    # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres along the optical axis, inf where nothing


@dataclass
class Detection:
    """A victim seen in one image: `position` (x, y, z) of the blob's median point in the
    robot's base frame at the image's time, `pixels` its size, `distance` metres."""

    position: np.ndarray
    pixels: int
    distance: float


@dataclass
class Sight:
    """How far the camera saw clear floor in each image column: `bearing` (W,) radians in the
    robot's base frame, `range` (W,) metres from the camera's (x, y) to the first thing above
    the floor (at most the range asked for), `origin` the camera's (x, y) in the base frame."""

    bearing: np.ndarray
    range: np.ndarray
    origin: tuple[float, float]


class Camera:
    """A pinhole camera on the robot; `capture(pose)` renders at the planar pose (x, y, yaw)."""

    def __init__(self, client, config: CameraConfig):
        self.client, self.config = client, config
        self.T_robot_camera = mount_transform(config.mount, config.mount_pitch_deg)
        aspect = config.width / config.height
        self._projection = client.computeProjectionMatrixFOV(
            fov=config.fov_deg, aspect=aspect, nearVal=config.near, farVal=config.far)
        # Ray of each pixel centre in the camera frame (x forward, y left, z up), x = 1.
        tan_v = math.tan(math.radians(config.fov_deg) / 2)
        u = (2 * (np.arange(config.width) + 0.5) / config.width - 1) * tan_v * aspect
        v = (1 - 2 * (np.arange(config.height) + 0.5) / config.height) * tan_v
        uu, vv = np.meshgrid(u, v)
        self._rays = np.stack([np.ones_like(uu), -uu, vv], axis=-1).astype(np.float32)
        # Each column's bearing in the base frame (the tilt is about the y axis only).
        R = self.T_robot_camera[:3, :3]
        middle = self._rays[config.height // 2] @ R.T
        self._bearing = np.arctan2(middle[:, 1], middle[:, 0])

    def capture(self, stamp: float, pose: tuple[float, float, float]) -> Image:
        cfg = self.config
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        T = np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1]]) @ \
            self.T_robot_camera
        eye, forward, up = T[:3, 3], T[:3, 0], T[:3, 2]
        view = self.client.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), up.tolist())
        _, _, rgba, z_buffer, _ = self.client.getCameraImage(
            cfg.width, cfg.height, view, self._projection,
            renderer=self.client.ER_TINY_RENDERER, flags=self.client.ER_NO_SEGMENTATION_MASK)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(cfg.height, cfg.width, 4)[..., :3]
        z = np.asarray(z_buffer, dtype=np.float32).reshape(cfg.height, cfg.width)
        # OpenGL's depth buffer to metres; the far plane means nothing was there.
        depth = cfg.far * cfg.near / (cfg.far - (cfg.far - cfg.near) * z)
        depth[z >= 1.0 - 1e-6] = np.inf
        return Image(stamp, np.ascontiguousarray(rgb), depth)

    def detect(self, image: Image) -> list[Detection]:
        """Victims in the image: orange blobs of at least `min_pixels`, within `max_range`."""
        cfg = self.config
        hsv = cv2.cvtColor(image.rgb, cv2.COLOR_RGB2HSV)
        mask = cv2.inRange(hsv, (_HUE[0], _MIN_SATURATION, _MIN_VALUE), (_HUE[1], 255, 255))
        count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        out = []
        for label in range(1, count):
            if stats[label, cv2.CC_STAT_AREA] < cfg.min_pixels:
                continue
            rows, cols = np.nonzero(labels == label)
            depth = image.depth[rows, cols]
            ok = np.isfinite(depth)
            if not ok.any():
                continue
            points = self._rays[rows[ok], cols[ok]] * depth[ok, None]
            median = np.median(points, axis=0)
            if median[0] > cfg.max_range:
                continue
            base = self.T_robot_camera[:3, :3] @ median + self.T_robot_camera[:3, 3]
            out.append(Detection(base, int(ok.sum()), float(np.linalg.norm(median))))
        return out

    def sight(self, image: Image, max_range: float) -> Sight:
        """What the image shows clear, column by column: the floor up to the first point
        more than 5 cm above it (a wall, furniture, a victim), or `max_range`. The robot
        knows from it where its camera has looked, and so where a victim could still lie."""
        T = self.T_robot_camera
        seen = np.isfinite(image.depth)
        depth = np.where(seen, image.depth, 0)[..., None]
        points = (self._rays * depth) @ T[:3, :3].T.astype(np.float32)   # from the camera
        z = points[..., 2] + T[2, 3]
        gap = np.where(seen & (z > 0.05), np.hypot(points[..., 0], points[..., 1]), np.inf)
        reach = np.minimum(gap.min(axis=0), max_range)
        return Sight(self._bearing.copy(), reach, (float(T[0, 3]), float(T[1, 3])))
