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
             robot: int | None = None, fan: int = 1) -> RayHits:
        """Cast rays (N, 3) origins along unit (N, 3) directions; `robot`'s own body is not hit.
        fan > 1: the rays come in runs of `fan` that share an origin and a plane (a spinning
        LiDAR's columns), which a backend may use to cull rays; the hits are the same."""


def make_caster(world: World, backend: Literal["embree", "pybullet"], *,
                threads: int = 2) -> RayCaster:
    if backend == "embree":
        return EmbreeCaster(world)
    return PyBulletCaster(world, threads=threads)


class PyBulletCaster:
    def __init__(self, world: World, *, threads: int = 2):
        self.world = world
        self.threads = threads

    def cast(self, origins, directions, *, max_range, robot=None, fan=1) -> RayHits:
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

    def cast(self, origins, directions, *, max_range, robot=None, fan=1) -> RayHits:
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
            for index, d_box, c_box in _ray_boxes(self.world, others, origins, directions,
                                                  fan=fan):
                closer = d_box < np.minimum(distance[index], max_range)
                index = index[closer]
                distance[index] = d_box[closer]
                material[index] = ROBOT_MATERIAL
                cos[index] = c_box[closer]
        return RayHits(distance, material, cos.astype(np.float32))


def _ray_boxes(world: World, robots: list, origins: np.ndarray, directions: np.ndarray, *,
               fan: int = 1) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Slab test of rays against each robot's oriented box: for each robot, the rays that hit
    it (indices), their distances and |cos incidence|.

    Only rays whose line passes within a box's bounding sphere are tested: a robot fills a few
    degrees of a sweep, and the slab test of every ray was most of a 3D sweep's cost. Rays in
    fans (`fan` > 1: each run of `fan` rays shares an origin and a plane, as a spinning LiDAR's
    column of beams does) are first culled a fan at a time, by the plane's distance from the
    sphere's centre: no line in the plane passes nearer."""
    origins = np.asarray(origins, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    planes = _fan_planes(origins, directions, fan) if fan > 1 else None
    poses = [world.client.getBasePositionAndOrientation(robot.body) for robot in robots]
    centres = np.array([position for position, _ in poses], dtype=np.float64).reshape(-1, 3)
    halves = np.array([[r.config.length, r.config.width, r.config.height] for r in robots],
                      dtype=np.float64).reshape(-1, 3) / 2
    radii = np.sqrt(np.einsum("ij,ij->i", halves, halves))      # the bounding spheres'
    if planes is None:
        # Every ray against every robot's sphere at once: a 2D sweep's rays are not in fans,
        # and one pass over them per robot was most of the test's cost with a few teammates.
        offsets = origins[None] - centres[:, None]
        along = np.einsum("rij,ij->ri", offsets, directions)   # directions are unit
        reach = radii[:, None]
        near_lines = (np.einsum("rij,rij->ri", offsets, offsets) - along ** 2 <= reach ** 2) \
            & (along < reach)
    out = []
    for k in range(len(robots)):
        quat, half, radius = poses[k][1], halves[k], radii[k]
        if planes is None:
            rays_in = np.flatnonzero(near_lines[k])
            o, d = np.take(offsets[k], rays_in, axis=0), np.take(directions, rays_in, axis=0)
        else:
            normal, offset = planes
            centre = centres[k]
            fans = np.flatnonzero(np.abs(normal @ centre - offset) <= radius)
            rays_in = (fans[:, None] * fan + np.arange(fan)).reshape(-1)
            o = np.repeat(np.take(origins[::fan], fans, axis=0) - centre, fan, axis=0)
            d = np.take(directions.reshape(-1, fan, 3), fans, axis=0).reshape(-1, 3)
            along = np.einsum("ij,ij->i", o, d)
            near_line = (np.einsum("ij,ij->i", o, o) - along ** 2 <= radius ** 2) & \
                (along < radius)
            rays_in = rays_in[near_line]
            o, d = np.compress(near_line, o, axis=0), np.compress(near_line, d, axis=0)
        if len(rays_in) == 0:
            out.append((rays_in, np.zeros(0), np.zeros(0)))
            continue
        yaw = 2 * math.atan2(quat[2], quat[3])
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        o, d = o @ R, d @ R
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-half - o) / d, (half - o) / d
        t_lo, t_hi = np.minimum(t1, t2), np.maximum(t1, t2)
        t_lo = np.where(np.isnan(t_lo), -np.inf, t_lo)
        t_hi = np.where(np.isnan(t_hi), np.inf, t_hi)
        # Across the three slabs column by column (a reduction along a row of 3 is slower).
        near = np.maximum(np.maximum(t_lo[:, 0], t_lo[:, 1]), t_lo[:, 2])
        far = np.minimum(np.minimum(t_hi[:, 0], t_hi[:, 1]), t_hi[:, 2])
        hit = np.flatnonzero((near <= far) & (near > 0))
        near, t_lo, d = near[hit], np.take(t_lo, hit, axis=0), np.take(d, hit, axis=0)
        # The face a ray enters by is the slab it enters last (the first such, as argmax).
        cos = np.where(t_lo[:, 0] == near, d[:, 0], np.where(t_lo[:, 1] == near, d[:, 1], d[:, 2]))
        out.append((rays_in[hit], near, np.abs(cos)))
    return out


def _fan_planes(origins: np.ndarray, directions: np.ndarray, fan: int
                ) -> tuple[np.ndarray, np.ndarray] | None:
    """Each fan's plane as unit normals (F, 3) and offsets (F,) (normal @ x = offset on it),
    from its first and last ray; a fan whose two rays are parallel gets a zero normal, which
    culls nothing. None when the rays do not split into fans."""
    if len(origins) % fan:
        return None
    (ax, ay, az), (bx, by, bz) = directions[::fan].T, directions[fan - 1::fan].T
    normal = np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=1)
    length = np.sqrt(np.einsum("ij,ij->i", normal, normal))[:, None]
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 1e-9)
    return normal, np.einsum("ij,ij->i", normal, origins[::fan])
