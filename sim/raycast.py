"""Two ray-cast backends for the LiDARs, same rays, same hits.

- `pybullet`: `rayTestBatch` on the world's bodies (the reference; ~0.3 M rays/s here).
- `embree`: Open3D's `RaycastingScene` (Intel Embree) on the static house mesh built from the same
  boxes as the PyBullet bodies, plus the other robots' boxes intersected analytically (~30x faster).

Open3D lives in `digitize/` otherwise; this module is the one place `sim/` uses it, imported
lazily, because Embree is what makes full-fidelity missions run in real time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import chain
from operator import itemgetter
from typing import Literal, Protocol

import numpy as np

from sim.scene import MATERIALS
from sim.world import World, ray_mask

HIT_MATERIALS = (*MATERIALS, "robot")
ROBOT_MATERIAL = HIT_MATERIALS.index("robot")
NO_HIT = -1
BATCH = 16383  # rayTestBatch's documented cap is 16384 and the last ray can be lost at the cap
_BODY, _FRACTION, _NORMAL = itemgetter(0), itemgetter(2), itemgetter(4)


@dataclass
class RayHits:
    """distance: (N,) metres, inf where nothing was hit within range; material: (N,) int8 index
    into HIT_MATERIALS (-1 for no hit); cos_incidence: (N,) float32 |cos| of the hit angle."""

    distance: np.ndarray
    material: np.ndarray
    cos_incidence: np.ndarray


class RayCaster(Protocol):
    def cast(self, origins: np.ndarray, directions: np.ndarray, *, max_range: float,
             robot: int | None = None) -> RayHits:
        """Cast rays (N, 3) origins along unit (N, 3) directions; `robot`'s own body is not hit."""


def make_caster(world: World, backend: Literal["embree", "pybullet"], *,
                threads: int = 2) -> RayCaster:
    if backend == "embree":
        return EmbreeCaster(world)
    return PyBulletCaster(world, threads=threads)


class PyBulletCaster:
    def __init__(self, world: World, *, threads: int = 2):
        self.world = world
        self.threads = threads

    def cast(self, origins, directions, *, max_range, robot=None) -> RayHits:
        origins = np.asarray(origins, dtype=np.float64)
        targets = origins + np.asarray(directions, dtype=np.float64) * max_range
        mask = -1 if robot is None else ray_mask(robot)
        n = len(origins)
        body = np.empty(n, dtype=np.int64)
        fraction = np.empty(n)
        normal = np.empty((n, 3))
        for start in range(0, n, BATCH):
            stop = min(start + BATCH, n)
            hits = self.world.client.rayTestBatch(
                origins[start:stop], targets[start:stop], numThreads=self.threads,
                collisionFilterMask=mask)
            k = stop - start  # each hit: (body, link, fraction, position, normal)
            body[start:stop] = np.fromiter(map(_BODY, hits), np.int64, k)
            fraction[start:stop] = np.fromiter(map(_FRACTION, hits), np.float64, k)
            normal[start:stop] = np.fromiter(chain.from_iterable(map(_NORMAL, hits)), np.float64,
                                             3 * k).reshape(k, 3)
        hit = body >= 0
        material = np.full(n, NO_HIT, dtype=np.int8)
        lookup = self._material_lookup()
        material[hit] = lookup[body[hit]]
        distance = np.where(hit, fraction * max_range, np.inf)
        cos = np.abs(np.einsum("ij,ij->i", normal, directions)).astype(np.float32)
        return RayHits(distance, material, np.where(hit, cos, 0).astype(np.float32))

    def _material_lookup(self) -> np.ndarray:
        bodies = list(self.world.material_of) + [r.body for r in self.world.robots]
        lookup = np.full(max(bodies) + 1, NO_HIT, dtype=np.int8)
        for b, name in self.world.material_of.items():
            lookup[b] = HIT_MATERIALS.index(name)
        for r in self.world.robots:
            lookup[r.body] = ROBOT_MATERIAL
        return lookup


class EmbreeCaster:
    def __init__(self, world: World):
        import open3d as o3d

        self._o3d = o3d
        self.world = world
        mesh = world.mesh
        self._scene = o3d.t.geometry.RaycastingScene(nthreads=0)
        self._scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                                  o3d.core.Tensor(mesh.faces.astype(np.uint32)))
        self._face_material = mesh.face_attributes["material"].astype(np.int8)

    def cast(self, origins, directions, *, max_range, robot=None) -> RayHits:
        o3d = self._o3d
        directions = np.asarray(directions, dtype=np.float32)
        rays = np.hstack([np.asarray(origins, dtype=np.float32), directions])
        out = self._scene.cast_rays(o3d.core.Tensor(rays))
        distance = out["t_hit"].numpy().astype(np.float64)
        hit = np.isfinite(distance) & (distance <= max_range)
        distance[~hit] = np.inf
        material = np.full(len(rays), NO_HIT, dtype=np.int8)
        material[hit] = self._face_material[out["primitive_ids"].numpy()[hit]]
        normals = out["primitive_normals"].numpy()
        cos = np.where(hit, np.abs(np.einsum("ij,ij->i", normals, directions)), 0)
        others = [other for other in self.world.robots if other.index != robot]
        if others:
            for index, d_box, c_box in _ray_boxes(self.world, others,
                                                  _Rays.of(origins, directions)):
                closer = d_box < np.minimum(distance[index], max_range)
                index = index[closer]
                distance[index] = d_box[closer]
                material[index] = ROBOT_MATERIAL
                cos[index] = c_box[closer]
        return RayHits(distance, material, cos.astype(np.float32))


@dataclass
class _Rays:
    """Rays in float64 with the terms of the bounding-sphere test that do not depend on the
    box: for a box at p, o - p along d is `od - d @ p`, and |o - p|^2 is `oo - 2 o @ p + p @ p`
    (two matrix-vector products per box, not a pass over every ray's (o - p))."""

    origins: np.ndarray
    directions: np.ndarray
    od: np.ndarray
    oo: np.ndarray

    @classmethod
    def of(cls, origins, directions) -> _Rays:
        o = np.asarray(origins, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64)
        return cls(o, d, np.einsum("ij,ij->i", o, d), np.einsum("ij,ij->i", o, o))


def _ray_boxes(world: World, robots: list, rays: _Rays
               ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Slab test of rays against each robot's oriented box: for each robot, the rays that hit
    it (indices), their distances and |cos incidence|.

    Only rays whose line passes within a box's bounding sphere are tested (the spheres of all
    boxes in one pass over the rays): a robot fills a few degrees of a sweep, and the slab
    test of every ray was most of a 3D sweep's cost."""
    poses = [world.client.getBasePositionAndOrientation(r.body) for r in robots]
    centres = np.array([position for position, _ in poses])       # (K, 3)
    along = rays.od[:, None] - rays.directions @ centres.T         # directions are unit
    off2 = rays.oo[:, None] - 2 * (rays.origins @ centres.T) + \
        np.einsum("ij,ij->i", centres, centres) - along ** 2
    out = []
    for k, robot in enumerate(robots):
        half = np.array([robot.config.length, robot.config.width, robot.config.height]) / 2
        radius2 = half @ half                                      # the bounding sphere's
        rays_in = np.nonzero((off2[:, k] <= radius2) & (along[:, k] < math.sqrt(radius2)))[0]
        if len(rays_in) == 0:
            out.append((rays_in, np.zeros(0), np.zeros(0)))
            continue
        yaw = 2 * math.atan2(poses[k][1][2], poses[k][1][3])
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        o, d = (rays.origins[rays_in] - centres[k]) @ R, rays.directions[rays_in] @ R
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-half - o) / d, (half - o) / d
        t_lo, t_hi = np.minimum(t1, t2), np.maximum(t1, t2)
        t_lo = np.where(np.isnan(t_lo), -np.inf, t_lo)
        t_hi = np.where(np.isnan(t_hi), np.inf, t_hi)
        near, far = t_lo.max(axis=1), t_hi.min(axis=1)
        hit = (near <= far) & (near > 0)
        axis = t_lo.argmax(axis=1)
        out.append((rays_in[hit], near[hit], np.abs(d[np.arange(len(d)), axis])[hit]))
    return out
