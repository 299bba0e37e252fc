"""Triangle meshes from files as parts of a scene: read with trimesh, placed, and laid on the
floor plan.

A mesh part is the simulator's own geometry, like the boxes (PyBullet's bodies, the Embree
mesh and the truth mesh hold its triangles). Its floor plan, for the truth grid and the radio's
walls, is what it holds between `FLOOR_CLEARANCE` and the scene's wall height, by horizontal
slices of the mesh (`rasterize_mesh`).
"""

from __future__ import annotations

import functools
import math
import os
from pathlib import Path

import numpy as np

FLOOR_CLEARANCE = 0.02   # m: faces wholly below this are floor; the floor plan starts above it
SLICE_STEP = 0.05        # m between the floor plan's slices
MAX_LEVELS = 200         # vertex heights a mesh is also sliced at, at most (see _slice_heights)


def load_mesh(file: str | os.PathLike, *, up: str = "z", scale: float = 1.0,
              offset=(0.0, 0.0, 0.0), yaw: float = 0.0):
    """The mesh in `file` (any format trimesh reads: OBJ, STL, PLY, OFF, glTF/GLB; a file of
    several meshes is joined), turned z-up (`up="y"`: glTF's convention), scaled, turned by
    `yaw` about z and moved by `offset`, as a plain trimesh.Trimesh of (V, 3) vertices and
    (F, 3) faces. Raises ValueError with what is wrong. Each file is read once a run (cached by
    its path, size and modification time)."""
    import trimesh

    path = Path(file)
    try:
        stat = path.stat()
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    vertices, faces = _read(str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    v = vertices * scale
    if up == "y":   # (x, y, z) y-up -> (x, -z, y) z-up
        v = np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    c, s = math.cos(yaw), math.sin(yaw)
    v = v @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) + np.asarray(offset, float)
    return trimesh.Trimesh(vertices=v, faces=faces, process=False)


@functools.lru_cache(maxsize=16)
def _read(path: str, size: int, mtime_ns: int) -> tuple[np.ndarray, np.ndarray]:
    import trimesh
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:   # trimesh raises many kinds for a file it cannot parse
        raise ValueError(f"cannot read {path} as a mesh: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path} holds no triangles")
    if not np.isfinite(mesh.vertices).all():
        raise ValueError(f"{path} has a vertex that is not a finite number")
    mesh.process()   # vertices at one place made one, so that pieces share their edges
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    vertices.flags.writeable = faces.flags.writeable = False   # shared through the cache
    return vertices, faces


def floor_plan(file: str | os.PathLike, *, up: str, scale: float, offset, yaw: float,
               shape: tuple[int, int], resolution: float, origin, top: float) -> np.ndarray:
    """`rasterize_mesh` of the placed mesh in `file` (as `load_mesh` places it), read-only and
    kept for the run: a mission asks for the same floor plan several times (the scene's checks,
    the truth grid, the radio), and a mesh of 100,000 faces takes 0.6 s to lay."""
    path = Path(file)
    stat = path.stat()
    return _floor_plan(str(path.resolve()), stat.st_size, stat.st_mtime_ns, up, float(scale),
                       tuple(map(float, offset)), float(yaw), tuple(shape), float(resolution),
                       tuple(map(float, origin)), float(top))


@functools.lru_cache(maxsize=8)
def _floor_plan(path: str, size: int, mtime_ns: int, up: str, scale: float, offset: tuple,
                yaw: float, shape: tuple, resolution: float, origin: tuple,
                top: float) -> np.ndarray:
    mesh = load_mesh(path, up=up, scale=scale, offset=offset, yaw=yaw)
    mask = rasterize_mesh(mesh, shape, resolution, origin, top=top)
    mask.flags.writeable = False
    return mask


def floor_faces(mesh) -> np.ndarray:
    """(F,) bool: the faces wholly below `FLOOR_CLEARANCE`, the mesh's own floor."""
    return mesh.vertices[mesh.faces][:, :, 2].max(axis=1) < FLOOR_CLEARANCE


def rasterize_mesh(mesh, shape: tuple[int, int], resolution: float, origin: tuple[float, float],
                   *, top: float) -> np.ndarray:
    """(H, W) bool: the cells of a grid (row = y) that the mesh fills or crosses anywhere
    between `FLOOR_CLEARANCE` and `top` (m above the floor), by horizontal slices
    (`_slice_heights`).

    The closed pieces of the mesh (every edge shared by an even number of a piece's faces)
    fill the cells whose centres they wind round, on each slice, by their faces' normals (a
    winding number above 0): solids that overlap or touch fill their union, and a room inside a
    shell whose inner faces look into it stays empty. A closed piece wound inward as a whole
    (a room's surface seen from inside, as a scan's reconstruction is) fills nothing and marks
    the cells its surface passes through, as an open piece (a wall as one sheet of triangles)
    does; such a surface lying flat, which no slice cuts, marks the cells it covers."""
    import trimesh

    mask = np.zeros(shape, dtype=bool)
    if len(mesh.faces) == 0:
        return mask
    z = mesh.vertices[mesh.faces][:, :, 2]
    body = trimesh.graph.connected_component_labels(mesh.face_adjacency,
                                                    node_count=len(mesh.faces))
    wound = _piece_winding(mesh, body)[body]
    closed, surface = wound != 0, wound <= 0
    # A slice misses a surface of no thickness that lies flat (a solid's flat faces bound
    # what the slices fill): it is seen from above.
    flat = surface & (np.ptp(z, axis=1) < 1e-9) & (z[:, 0] > FLOOR_CLEARANCE) & (z[:, 0] < top)
    if flat.any():
        mask |= _covered(mesh.vertices[mesh.faces[flat]][:, :, :2], shape, resolution, origin)
    heights = _slice_heights(mesh.vertices[:, 2], top)
    heights = heights[(heights > z.min()) & (heights < z.max())]
    # Crossing a face whose normal points to -x, along a row towards +x, enters a solid.
    entering = -np.sign(mesh.face_normals[:, 0])
    for height in heights:
        lines, faces = trimesh.intersections.mesh_plane(mesh, (0, 0, 1), (0, 0, height),
                                                        return_faces=True)
        if len(lines) == 0:
            continue
        lines = lines[:, :, :2]
        if surface[faces].any():
            mask |= _crossed(lines[surface[faces]], shape, resolution, origin)
        if closed[faces].any():
            mask |= _wound(lines[closed[faces]], entering[faces][closed[faces]], shape,
                           resolution, origin)
    return mask


def _slice_heights(z: np.ndarray, top: float) -> np.ndarray:
    """Where to slice a mesh whose vertices stand at heights `z`: every `SLICE_STEP` from
    `FLOOR_CLEARANCE`, and 1 mm above each height a vertex stands at in between (to the mm),
    so that a part thinner than a step, a table's top say, is cut too. A mesh with more than
    `MAX_LEVELS` such heights (a scan's, whose every vertex stands at its own) is cut every
    centimetre instead."""
    every = np.arange(FLOOR_CLEARANCE + SLICE_STEP / 2, top, SLICE_STEP)
    levels = np.unique(np.round(z[(z >= FLOOR_CLEARANCE) & (z < top)], 3)) + 0.001
    if len(levels) > MAX_LEVELS:
        levels = np.arange(FLOOR_CLEARANCE + 0.005, top, 0.01)
    heights = np.union1d(every, levels[levels < top])
    # Not through a vertex, where a slice's segments could meet in a point or be counted twice.
    stands = np.unique(z)
    i = np.searchsorted(stands, heights)
    near = np.minimum(np.abs(heights - stands[np.clip(i - 1, 0, len(stands) - 1)]),
                      np.abs(heights - stands[np.clip(i, 0, len(stands) - 1)]))
    return np.where(near < 1e-6, heights + 1e-5, heights)


def _piece_winding(mesh, body: np.ndarray) -> np.ndarray:
    """(B,) for each connected piece: 0 if it is open (an edge that an odd number of its faces
    share), else the sign of its volume: +1 wound outward, -1 inward."""
    edges = np.sort(mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    odd = counts[inverse.ravel()] % 2 == 1
    v = mesh.vertices[mesh.faces]
    volume = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2]))
    sign = np.sign(np.bincount(body, weights=volume, minlength=body.max() + 1))
    sign[body[np.arange(len(edges)) // 3][odd]] = 0
    return sign


def _crossed(lines: np.ndarray, shape, resolution: float, origin) -> np.ndarray:
    """The cells that segments (N, 2, 2) pass through, sampled a quarter cell apart."""
    length = np.linalg.norm(lines[:, 1] - lines[:, 0], axis=1)
    n = np.maximum(np.ceil(length / (resolution / 4)).astype(np.int64), 1) + 1
    seg = np.repeat(np.arange(len(lines)), n)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n - 1, n)
    xy = lines[seg, 0] + t[:, None] * (lines[seg, 1] - lines[seg, 0])
    col = np.floor((xy[:, 0] - origin[0]) / resolution).astype(np.int64)
    row = np.floor((xy[:, 1] - origin[1]) / resolution).astype(np.int64)
    h, w = shape
    ok = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    mask = np.zeros(shape, dtype=bool)
    mask[row[ok], col[ok]] = True
    return mask


def _covered(triangles: np.ndarray, shape, resolution: float, origin) -> np.ndarray:
    """The cells that triangles (N, 3, 2) seen from above cover: those whose centres lie in
    one, and those its edges pass through."""
    import cv2

    h, w = shape
    mask = np.zeros(shape, dtype=np.uint8)
    shift = 8   # OpenCV's fixed point: 1/256 of a cell
    # In cell units, with cell (r, c)'s centre at (c, r), as OpenCV places a pixel's.
    at = (triangles - origin) / resolution - 0.5
    cv2.fillPoly(mask, np.round(at * (1 << shift)).astype(np.int32), 1, lineType=cv2.LINE_8,
                 shift=shift)
    edges = triangles[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2, 2)
    return mask.astype(bool) | _crossed(edges, (h, w), resolution, origin)


def _wound(lines: np.ndarray, entering: np.ndarray, shape, resolution: float,
           origin) -> np.ndarray:
    """The cells whose centres have a winding number above 0: along each row of cell
    centres, the segments (N, 2, 2) it crosses to their left, +1 for each that `entering`
    says enters a solid (towards +x) and -1 for each that leaves one."""
    h, w = shape
    # Row r's centre is at y = origin + (r + 0.5) res; a segment crosses it when y0 <= y < y1
    # (half open, so a vertex on the row counts once).
    y0 = np.minimum(lines[:, 0, 1], lines[:, 1, 1])
    y1 = np.maximum(lines[:, 0, 1], lines[:, 1, 1])
    first = np.clip(np.ceil((y0 - origin[1]) / resolution - 0.5).astype(np.int64), 0, h)
    end = np.clip(np.ceil((y1 - origin[1]) / resolution - 0.5).astype(np.int64), 0, h)
    n = end - first
    if n.sum() == 0:
        return np.zeros(shape, dtype=bool)
    seg = np.repeat(np.arange(len(lines)), n)
    row = first[seg] + np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    y = origin[1] + (row + 0.5) * resolution
    (ax, ay), (bx, by) = lines[seg, 0].T, lines[seg, 1].T
    x = ax + (y - ay) * (bx - ax) / (by - ay)   # by != ay: a flat segment crosses no row
    # The first cell whose centre lies right of the crossing, and every one after it.
    col = np.clip(np.floor((x - origin[0]) / resolution - 0.5).astype(np.int64) + 1, 0, w)
    winding = np.zeros((h, w + 1), dtype=np.int32)
    np.add.at(winding, (row, col), entering[seg].astype(np.int32))
    return np.cumsum(winding, axis=1)[:, :w] > 0
