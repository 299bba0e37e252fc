"""The PyBullet world of one scene: static house bodies and the robots' bodies.

The client is injected (`connect()` makes one); nothing here touches PyBullet's implicit global
client, so two worlds in one process never see each other. The house is one concave triangle
mesh per material, built from the same boxes as the Embree ray-casting mesh, so both ray-cast
backends see exactly the same triangles.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
from dataclasses import dataclass

import numpy as np

from sim.config import RobotConfig
from sim.errors import SceneError
from sim.scene import MATERIALS, Scene, scene_mesh

STATIC_GROUP = 1
MAX_ROBOTS = 30  # one collision-filter bit per robot, so a robot's rays can skip its own body
_COLOURS = {"floor": (0.75, 0.72, 0.68, 1), "wall": (0.92, 0.92, 0.9, 1),
            "furniture": (0.45, 0.32, 0.22, 1), "victim": (1.0, 0.35, 0.05, 1)}
_ROBOT_COLOUR = (0.1, 0.5, 0.2, 1)


@contextlib.contextmanager
def _silenced_c_output():
    """PyBullet's C code prints a banner (stderr) on import and `argv[0]=` (stdout) on connect."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
        ctypes.CDLL(None).fflush(None)  # C stdio buffers stdout: flush while it goes nowhere
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


def connect():
    """A new headless PyBullet client (pybullet_utils' BulletClient in DIRECT mode)."""
    with _silenced_c_output():
        import pybullet
        from pybullet_utils import bullet_client

        return bullet_client.BulletClient(connection_mode=pybullet.DIRECT)


@dataclass
class RobotBody:
    index: int
    body: int
    config: RobotConfig


class World:
    """A scene in a PyBullet client. `material_of[body]` names what each static body is."""

    def __init__(self, client, scene: Scene):
        self.client = client
        # Bound once: a BulletClient builds a new partial on every attribute it is asked for,
        # and a mission asks for these every step.
        self._closest_points = client.getClosestPoints
        self._reset_pose = client.resetBasePositionAndOrientation
        self.scene = scene
        self.mesh = scene_mesh(scene)
        self.material_of: dict[int, str] = {}
        self.robots: list[RobotBody] = []
        material = self.mesh.face_attributes["material"]
        for k, name in enumerate(MATERIALS):
            faces = self.mesh.faces[material == k]
            if len(faces):
                self.material_of[self._add_static(faces, _COLOURS[name])] = name

    def _add_static(self, faces: np.ndarray, colour) -> int:
        c = self.client
        used, inverse = np.unique(faces.ravel(), return_inverse=True)
        vertices = self.mesh.vertices[used].tolist()
        indices = inverse.astype(int).tolist()
        collision = c.createCollisionShape(c.GEOM_MESH, vertices=vertices, indices=indices,
                                           flags=c.GEOM_FORCE_CONCAVE_TRIMESH)
        visual = c.createVisualShape(c.GEOM_MESH, vertices=vertices, indices=indices,
                                     rgbaColor=colour)
        body = c.createMultiBody(baseMass=0, baseCollisionShapeIndex=collision,
                                 baseVisualShapeIndex=visual)
        c.setCollisionFilterGroupMask(body, -1, STATIC_GROUP, -1)
        return body

    def add_robot(self, pose: tuple[float, float, float], config: RobotConfig) -> RobotBody:
        """A robot body at planar `pose` (x, y, yaw). SceneError if it starts in collision."""
        index = len(self.robots)
        if index >= MAX_ROBOTS:
            raise SceneError(f"at most {MAX_ROBOTS} robots in one world")
        c = self.client
        half = [config.length / 2, config.width / 2, config.height / 2]
        collision = c.createCollisionShape(c.GEOM_BOX, halfExtents=half)
        visual = c.createVisualShape(c.GEOM_BOX, halfExtents=half, rgbaColor=_ROBOT_COLOUR)
        body = c.createMultiBody(baseMass=1.0, baseCollisionShapeIndex=collision,
                                 baseVisualShapeIndex=visual)
        c.setCollisionFilterGroupMask(body, -1, robot_group(index), -1)
        robot = RobotBody(index, body, config)
        self.robots.append(robot)
        self.place(robot, pose)
        if self.collides(robot):
            raise SceneError(f"robots[{index}]: start pose ({pose[0]:g}, {pose[1]:g}) collides "
                             "with the house or another robot")
        return robot

    def place(self, robot: RobotBody, pose: tuple[float, float, float]) -> None:
        x, y, yaw = pose
        z = robot.config.ground_clearance + robot.config.height / 2
        self._reset_pose(robot.body, [x, y, z],
                         [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])

    def collides(self, robot: RobotBody) -> bool:
        """Does the robot's body touch the house or another robot where it stands now?"""
        return self.touching(robot) is not None

    def touching(self, robot: RobotBody) -> str | int | None:
        """What the robot's body touches first: a material name, another robot's index, or
        None."""
        for body, material in self.material_of.items():
            if self._closest_points(robot.body, body, distance=0.0):
                return material
        for other in self.robots:
            if other is not robot and self._closest_points(robot.body, other.body,
                                                           distance=0.0):
                return other.index
        return None


def robot_group(index: int) -> int:
    return 1 << (1 + index)


def ray_mask(index: int) -> int:
    """The rayTestBatch collision-filter mask of robot `index`'s rays: everything but itself."""
    return ~robot_group(index) & 0x7FFFFFFF
