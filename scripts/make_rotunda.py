"""Writes the meshes of data/scenes/rotunda.yaml, a round house 8.2 m across:
data/meshes/rotunda.obj, its walls (an outer ring wall, a round hall in the middle with a pillar
and three doorways, and three radial walls that part the ring round the hall into three
rooms), and data/meshes/rotunda_table.obj, a round table in one of the rooms. Each piece is a
closed solid, built with trimesh. Run from the repository: python scripts/make_rotunda.py"""

import math
from pathlib import Path

import numpy as np
import trimesh

HEIGHT = 1.2
CENTRE = (4.1, 4.1)            # the scene's origin at the house's corner
ROOMS = (math.pi / 6, math.pi * 5 / 6, math.pi * 3 / 2)   # each room's middle, and its door's
DOOR = 0.9                     # m, each doorway's width in the hall's wall


def arc(inner: float, outer: float, start: float, end: float) -> trimesh.Trimesh:
    """A curved wall between radii `inner` and `outer`, from angle `start` to `end`."""
    n = max(int(math.degrees(end - start) / 4), 1) + 1
    a = np.linspace(start, end, n)
    ring = [np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, z)])
            for z in (0.0, HEIGHT) for r in (inner, outer)]
    vertices = np.concatenate(ring)          # blocks of n: bottom in, bottom out, top in, top out
    faces = []
    for i in range(n - 1):
        for p, q in ((0, 1), (1, 3), (3, 2), (2, 0)):   # bottom, outside, top, inside
            a0, a1, b0, b1 = p * n + i, p * n + i + 1, q * n + i, q * n + i + 1
            faces += [(a0, b0, b1), (a0, b1, a1)]
    i = n - 1                                            # the two ends, wound apart
    faces += [(0, 2 * n, 3 * n), (0, 3 * n, n), (i, 3 * n + i, 2 * n + i), (i, n + i, 3 * n + i)]
    mesh = trimesh.Trimesh(vertices, faces)
    if mesh.volume < 0:   # every face wound outward
        mesh.invert()
    assert mesh.is_watertight and mesh.is_winding_consistent
    return mesh


def radial_wall(angle: float, start: float, end: float) -> trimesh.Trimesh:
    T = trimesh.transformations.rotation_matrix(angle, (0, 0, 1))
    T = T @ trimesh.transformations.translation_matrix(((start + end) / 2, 0, HEIGHT / 2))
    return trimesh.creation.box(extents=(end - start, 0.1, HEIGHT), transform=T)


def cylinder(radius: float, height: float, x: float, y: float) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, height=height, sections=48,
                                     transform=trimesh.transformations.translation_matrix(
                                         (x, y, height / 2)))


def main() -> None:
    outer = trimesh.creation.annulus(r_min=4.0, r_max=4.1, height=HEIGHT, sections=96,
                                     transform=trimesh.transformations.translation_matrix(
                                         (0, 0, HEIGHT / 2)))
    walls = [outer, cylinder(0.3, HEIGHT, 0.0, 0.0)]
    half = DOOR / 2 / 1.8
    for room, following in zip(ROOMS, (*ROOMS[1:], ROOMS[0] + 2 * math.pi), strict=True):
        walls.append(arc(1.8, 1.9, room + half, following - half))
        walls.append(radial_wall((room + following) / 2, 1.85, 4.05))
    table = cylinder(0.45, 0.72, 2.9 * math.cos(ROOMS[0] + 0.45),
                     2.9 * math.sin(ROOMS[0] + 0.45))
    folder = Path(__file__).resolve().parent.parent / "data" / "meshes"
    for name, mesh in (("rotunda", trimesh.util.concatenate(walls)), ("rotunda_table", table)):
        mesh.apply_translation((*CENTRE, 0))
        text = trimesh.exchange.obj.export_obj(mesh, include_normals=False,
                                               include_color=False, include_texture=False,
                                               digits=5)
        (folder / f"{name}.obj").write_text(text)
        print(f"{name}.obj: {len(mesh.vertices)} vertices, {len(mesh.faces)} faces, "
              f"{np.ptp(mesh.bounds, axis=0)} m")


if __name__ == "__main__":
    main()
