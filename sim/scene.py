"""Scenes: the house as a YAML file, validated; its geometry as boxes; its ground truth.

The boxes from `scene_boxes`, with the scene's mesh parts (`meshes`, read from files by
`sim.meshes`), are the single source of geometry: PyBullet's bodies, the Embree ray-casting
mesh, the truth mesh and the truth grid are all built from them, so every consumer sees the
same house. Ground truth is for evaluation only.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from scipy import ndimage

from digitize.errors import MapFileError
from digitize.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from sim.errors import SceneError, check_seed
from sim.meshes import FLOOR_CLEARANCE, floor_faces, floor_plan, load_mesh
from sim.yamlio import load_model

Material = Literal["floor", "wall", "furniture", "victim"]
MATERIALS: tuple[Material, ...] = ("floor", "wall", "furniture", "victim")

# A person lying on the floor, along the victim's yaw: (x offset, length, width, height).
_VICTIM_PARTS = ((-0.425, 0.85, 0.32, 0.16),   # legs
                 (0.30, 0.60, 0.45, 0.22),     # torso
                 (0.71, 0.22, 0.20, 0.20))     # head
VICTIM_LENGTH, VICTIM_WIDTH = 1.7, 0.5
# The largest house, m a side. Its ground truth is a 5 cm grid (4000 x 4000 cells at this size);
# a scene written in millimetres by mistake would otherwise take minutes and gigabytes to check.
MAX_SIDE = 200.0


# Every number in a scene must be finite: a NaN yaw or an infinite wall end would otherwise
# pass the checks (NaN compares false) and fail deep inside the rasterizer.
_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)


def _every_size_positive(cls, size):
    if min(size) <= 0:
        raise ValueError("every size must be positive")
    return size


class Furniture(BaseModel):
    model_config = _STRICT
    center: tuple[float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    _positive = field_validator("size")(_every_size_positive)


class Block(BaseModel):
    """A piece of wall as a rectangle of the floor plan, as high as the walls: what the cells
    of an occupancy map that are not free become (`blocks_from_map`)."""
    model_config = _STRICT
    center: tuple[float, float]
    size: tuple[float, float]
    yaw: float = 0.0

    _positive = field_validator("size")(_every_size_positive)


class Victim(BaseModel):
    model_config = _STRICT
    position: tuple[float, float]
    yaw: float = 0.0


class MeshPart(BaseModel):
    """A triangle mesh from a file (OBJ, STL, PLY, OFF, glTF/GLB: what trimesh reads), in
    metres once `scale` is applied, `up` the axis that points up in the file, turned by `yaw`
    about z and moved by `offset`. Its faces are walls or furniture (to the LiDAR's intensity,
    the camera and the radio), but those wholly on the floor, which are floor."""
    model_config = _STRICT
    file: str = Field(min_length=1)
    material: Literal["wall", "furniture"] = "wall"
    up: Literal["z", "y"] = "z"
    scale: float = Field(1.0, gt=0)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0

    @model_validator(mode="after")
    def _readable(self):
        self.mesh()   # ValueError, with what is wrong, for a file that is not a mesh
        return self

    def mesh(self):
        """The part's triangles, placed (a trimesh.Trimesh; the file is read once a run)."""
        return load_mesh(self.file, up=self.up, scale=self.scale, offset=self.offset,
                         yaw=self.yaw)

    def floor_plan(self, shape: tuple[int, int], resolution: float, origin, *, top: float
                   ) -> np.ndarray:
        """(H, W) bool, read-only: the cells of a grid the part stands on between 2 cm and
        `top` (`sim.meshes.rasterize_mesh`; each grid's is laid once a run)."""
        return floor_plan(self.file, up=self.up, scale=self.scale, offset=self.offset,
                          yaw=self.yaw, shape=shape, resolution=resolution, origin=origin,
                          top=top)


class Scene(BaseModel):
    """A house: units m/rad, z up, world origin at a corner. Doorways are gaps between walls.
    Walls are segments of `wall_thickness`, blocks rectangles, meshes triangles read from
    files; a scene needs at least one of them. What a mesh holds between 2 cm and
    `wall_height` above the floor is its floor plan (the truth grid's obstacles)."""

    model_config = _STRICT
    name: str = Field(min_length=1)
    wall_height: float = Field(gt=0)
    wall_thickness: float = Field(0.1, gt=0)
    walls: list[tuple[float, float, float, float]] = []
    blocks: list[Block] = []
    furniture: list[Furniture] = []
    meshes: list[MeshPart] = []
    victims: list[Victim] = []
    access_point: tuple[float, float]
    robots: list[tuple[float, float, float]] = Field(min_length=1)

    @field_validator("walls")
    @classmethod
    def _walls_have_length(cls, walls):
        for i, (x1, y1, x2, y2) in enumerate(walls):
            if math.hypot(x2 - x1, y2 - y1) < 1e-6:
                raise ValueError(f"wall {i} has zero length")
        return walls

    @field_validator("meshes")
    @classmethod
    def _meshes_stand_on_the_floor(cls, meshes, info):
        """Without walls or blocks, the meshes must hold something between 2 cm and the wall
        height: else the house has no floor plan (a y-up file read z-up, most likely). A part
        with nothing there, a ceiling, is fine beside others."""
        top = info.data.get("wall_height")
        if not meshes or top is None or info.data.get("walls") or info.data.get("blocks"):
            return meshes
        z = [mesh.vertices[mesh.faces][:, :, 2] for mesh in (part.mesh() for part in meshes)]
        if not any(((f.min(axis=1) < top) & (f.max(axis=1) > FLOOR_CLEARANCE)).any() for f in z):
            low, high = min(f.min() for f in z), max(f.max() for f in z)
            raise ValueError(f"nothing between {FLOOR_CLEARANCE:g} m and wall_height ({top:g} "
                             f"m) above the floor: the meshes' z runs {low:.3g} to {high:.3g} "
                             f"(z is up; a y-up file needs up: y, offset moves a mesh)")
        return meshes

    @model_validator(mode="after")
    def _inside(self):
        if not self.walls and not self.blocks and not self.meshes:
            raise ValueError("walls: a scene needs walls (or blocks, a map or meshes)")
        (x0, y0), (x1, y1) = self.bounds()
        if max(x1 - x0, y1 - y0) > MAX_SIDE:
            raise ValueError(f"the walls span {x1 - x0:g} x {y1 - y0:g} m, more than "
                             f"{MAX_SIDE:g} m a side (a scene is in metres)")
        def inside(p):
            return x0 <= p[0] <= x1 and y0 <= p[1] <= y1
        if not inside(self.access_point):
            raise ValueError("access_point lies outside the walls")
        for i, r in enumerate(self.robots):
            if not inside(r):
                raise ValueError(f"robots[{i}] lies outside the walls")
        for i, v in enumerate(self.victims):
            if not inside(v.position):
                raise ValueError(f"victims[{i}] lies outside the walls")
        return self

    def bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((xmin, ymin), (xmax, ymax)) of the walls' centre lines, the blocks' corners and
        the meshes' vertices."""
        w = np.asarray(self.walls, dtype=np.float64).reshape(-1, 4)
        xs, ys = [w[:, 0], w[:, 2]], [w[:, 1], w[:, 3]]
        for part in self.meshes:
            v = part.mesh().vertices
            xs.append(v[:, 0])
            ys.append(v[:, 1])
        for b in self.blocks:
            rx, ry = _half_reach(b.size, b.yaw)
            xs.append(np.array([b.center[0] - rx, b.center[0] + rx]))
            ys.append(np.array([b.center[1] - ry, b.center[1] + ry]))
        xs, ys = np.concatenate(xs), np.concatenate(ys)
        return (float(xs.min()), float(ys.min())), (float(xs.max()), float(ys.max()))


@dataclass(frozen=True)
class Box:
    """An oriented box standing on (or in) the floor. center (x, y, z), extents (sx, sy, sz)."""

    center: tuple[float, float, float]
    extents: tuple[float, float, float]
    yaw: float
    material: Material


def load_scene(path: str | os.PathLike, *, robot_radius: float | None = None) -> Scene:
    """Read and validate a scene file. Raises SceneError: 'file: field: what is wrong'.

    A scene may name a `map`, a nav2 map.yaml (relative to the scene file), in place of walls
    or beside them: the map's cells that are not free become blocks (`blocks_from_map`). The
    files of its `meshes` are relative to the scene file too."""
    def prepare(raw: dict) -> dict:
        return _with_mesh_files(_with_map(raw, Path(path)), Path(path))

    scene = load_model(path, Scene, SceneError, prepare=prepare)
    try:
        check_layout(scene, robot_radius=robot_radius)
    except SceneError as exc:
        raise SceneError(f"{path}: {exc}") from None
    return scene


def _with_map(raw: dict, path: Path) -> dict:
    """The scene file's mapping as `Scene` takes it, its `map` made blocks; a nav2 map.yaml
    given in place of a scene file is told so."""
    if {"image", "resolution", "origin"} <= raw.keys() and "name" not in raw:
        raise SceneError(f"{path}: a nav2 map, not a scene: name it in a scene file (map: "
                         f"{path.name}) with the victims, access_point and robots")
    if "map" not in raw:
        return raw
    raw = dict(raw)
    where = raw.pop("map")
    if not isinstance(where, str):
        raise SceneError(f"{path}: map: expected the path of a map.yaml, got {where!r}")
    try:
        grid = OccupancyGrid.load(path.parent / where)
        made = blocks_from_map(grid)
    except (MapFileError, SceneError) as exc:
        raise SceneError(f"{path}: map: {exc}") from None
    blocks = raw.get("blocks", [])
    if isinstance(blocks, list):   # anything else is for validation to refuse
        raw["blocks"] = [*blocks, *made]
    return raw


def _with_mesh_files(raw: dict, path: Path) -> dict:
    """The mapping with each of its `meshes`' files relative to the scene file's folder (an
    absolute one stays as it is), made absolute: a part reads its file when it is first asked
    for its mesh, maybe in a worker process or after a change of folder."""
    parts = raw.get("meshes")
    if not isinstance(parts, list):   # anything else is for validation to refuse
        return raw
    resolved = []
    for part in parts:
        if isinstance(part, dict) and isinstance(part.get("file"), str) and part["file"]:
            part = {**part, "file": os.path.abspath(path.parent / part["file"])}
        resolved.append(part)
    return {**raw, "meshes": resolved}


def blocks_from_map(grid: OccupancyGrid) -> list[Block]:
    """An occupancy map's walls as blocks: every cell that is not free (occupied, or unknown:
    a robot in the scene cannot drive where the map knows nothing), in rectangles of cells
    (each row's runs, stacked while the rows below repeat them), around the free cells'
    bounding box and one cell beyond, so that the map's edge is a wall too. Raises SceneError
    when nothing is free or the map spans more than `MAX_SIDE`."""
    free = grid.data == FREE
    if not free.any():
        raise SceneError("no free cells")
    rows, cols = np.flatnonzero(free.any(axis=1)), np.flatnonzero(free.any(axis=0))
    r0, c0 = rows[0], cols[0]
    solid = np.pad(~free[r0:rows[-1] + 1, c0:cols[-1] + 1], 1, constant_values=True)
    res = grid.resolution
    if max(solid.shape) * res > MAX_SIDE:
        raise SceneError(f"its free cells span {solid.shape[1] * res:g} x "
                         f"{solid.shape[0] * res:g} m, more than {MAX_SIDE:g} m a side")
    # Cell (r, c) of `solid` is cell (r0 - 1 + r, c0 - 1 + c) of the map.
    x0 = grid.origin[0] + (c0 - 1) * res
    y0 = grid.origin[1] + (r0 - 1) * res
    blocks, open_since = [], {}                  # (first, end) column run -> its first row
    edges = np.diff(np.pad(solid, ((0, 1), (1, 1))).astype(np.int8), axis=1)
    for r in range(solid.shape[0] + 1):
        starts, ends = np.flatnonzero(edges[r] == 1), np.flatnonzero(edges[r] == -1)
        runs = set(zip(starts.tolist(), ends.tolist(), strict=True))
        for run in [run for run in open_since if run not in runs]:
            first = open_since.pop(run)
            blocks.append(Block(center=(x0 + (run[0] + run[1]) / 2 * res,
                                        y0 + (first + r) / 2 * res),
                                size=((run[1] - run[0]) * res, (r - first) * res)))
        for run in sorted(runs):
            open_since.setdefault(run, r)
    return blocks


def generate_house(seed: int, **kwargs) -> Scene:
    """A random apartment; see `sim.generator.generate_house` for the parameters."""
    from sim.generator import generate_house as generate
    return generate(seed, **kwargs)


def scene_boxes(scene: Scene, *, include_floor: bool = True) -> list[Box]:
    boxes: list[Box] = []
    if include_floor:
        (x0, y0), (x1, y1) = scene.bounds()
        pad = 0.5
        boxes.append(Box(((x0 + x1) / 2, (y0 + y1) / 2, -0.025),
                         (x1 - x0 + 2 * pad, y1 - y0 + 2 * pad, 0.05), 0.0, "floor"))
    t, h = scene.wall_thickness, scene.wall_height
    for x1, y1, x2, y2 in scene.walls:
        length = math.hypot(x2 - x1, y2 - y1)
        # Each wall runs t/2 past its end points, so walls meeting at a corner close it.
        boxes.append(Box(((x1 + x2) / 2, (y1 + y2) / 2, h / 2), (length + t, t, h),
                         math.atan2(y2 - y1, x2 - x1), "wall"))
    for b in scene.blocks:
        boxes.append(Box((b.center[0], b.center[1], h / 2), (*b.size, h), b.yaw, "wall"))
    for f in scene.furniture:
        boxes.append(Box((f.center[0], f.center[1], f.size[2] / 2), f.size, f.yaw, "furniture"))
    for v in scene.victims:
        boxes.extend(victim_boxes(v))
    return boxes


def victim_boxes(victim: Victim) -> list[Box]:
    c, s = math.cos(victim.yaw), math.sin(victim.yaw)
    x, y = victim.position
    return [Box((x + dx * c, y + dx * s, hz / 2), (lx, wy, hz), victim.yaw, "victim")
            for dx, lx, wy, hz in _VICTIM_PARTS]


def scene_mesh(scene: Scene, *, include_floor: bool = True):
    """The house as one trimesh.Trimesh, with `face_attributes['material']` (index in MATERIALS)."""
    import trimesh

    meshes = []
    for box in scene_boxes(scene, include_floor=include_floor):
        m = trimesh.creation.box(extents=box.extents, transform=_box_transform(box))
        m.face_attributes["material"] = np.full(len(m.faces), MATERIALS.index(box.material))
        meshes.append(m)
    for part in scene.meshes:
        m = part.mesh()
        m.face_attributes["material"] = np.where(floor_faces(m), MATERIALS.index("floor"),
                                                 MATERIALS.index(part.material))
        meshes.append(m)
    mesh = trimesh.util.concatenate(meshes)
    return mesh


def _box_transform(box: Box) -> np.ndarray:
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = box.center
    return T


def _half_reach(size, yaw: float) -> tuple[float, float]:
    """How far a rectangle of `size` (sx, sy, ...) turned by `yaw` reaches from its centre
    along x and along y."""
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    return (c * size[0] + s * size[1]) / 2, (s * size[0] + c * size[1]) / 2


def rasterize_boxes(boxes: list[Box], shape: tuple[int, int], resolution: float,
                    origin: tuple[float, float]) -> np.ndarray:
    """(H, W) bool: cells whose centre lies inside the footprint of any box."""
    h, w = shape
    mask = np.zeros(shape, dtype=bool)
    for box in boxes:
        c, s = math.cos(box.yaw), math.sin(box.yaw)
        hx, hy = box.extents[0] / 2, box.extents[1] / 2
        reach = _half_reach(box.extents, box.yaw)
        c0 = max(int((box.center[0] - reach[0] - origin[0]) / resolution) - 1, 0)
        c1 = min(int((box.center[0] + reach[0] - origin[0]) / resolution) + 2, w)
        r0 = max(int((box.center[1] - reach[1] - origin[1]) / resolution) - 1, 0)
        r1 = min(int((box.center[1] + reach[1] - origin[1]) / resolution) + 2, h)
        if c0 >= c1 or r0 >= r1:
            continue
        xs = origin[0] + (np.arange(c0, c1) + 0.5) * resolution - box.center[0]
        ys = origin[1] + (np.arange(r0, r1) + 0.5) * resolution - box.center[1]
        dx, dy = np.meshgrid(xs, ys)
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        mask[r0:r1, c0:c1] |= (np.abs(lx) <= hx) & (np.abs(ly) <= hy)
    return mask


def truth_grid(scene: Scene, *, resolution: float = 0.05, margin: float = 0.5,
               include_victims: bool = True) -> OccupancyGrid:
    """Ground-truth grid: 100 on walls, furniture (and victims), and where the meshes stand
    between 2 cm and the wall height; 0 inside the house, -1 outside."""
    (x0, y0), (x1, y1) = scene.bounds()
    origin = (x0 - margin, y0 - margin)
    shape = (int(math.ceil((y1 - y0 + 2 * margin) / resolution)),
             int(math.ceil((x1 - x0 + 2 * margin) / resolution)))
    boxes = [b for b in scene_boxes(scene, include_floor=False)
             if include_victims or b.material != "victim"]
    occupied = rasterize_boxes(boxes, shape, resolution, origin)
    for part in scene.meshes:
        occupied |= part.floor_plan(shape, resolution, origin, top=scene.wall_height)
    # Open space connected to the grid's border is outside the house.
    labels, _ = ndimage.label(~occupied)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    outside = np.isin(labels, border[border > 0])
    data = np.full(shape, FREE, dtype=np.int8)
    data[occupied] = OCCUPIED
    data[outside] = UNKNOWN
    return OccupancyGrid(data=data, resolution=resolution, origin=origin)


def clearance(grid: OccupancyGrid) -> np.ndarray:
    """(H, W) metres from each free cell's centre to the nearest non-free cell; 0 elsewhere."""
    free = grid.data == FREE
    d = ndimage.distance_transform_edt(free) * grid.resolution - grid.resolution / 2
    return np.where(free, np.maximum(d, 0.0), 0.0)


@dataclass
class Reachability:
    components: int           # connected pieces of the space the robot can turn in
    unreachable_share: float  # share of free cells the robot cannot get near
    unreachable: np.ndarray   # (H, W) bool
    pieces: np.ndarray        # (H, W) int: each cell's piece (1..components), 0 outside them

    @property
    def ok(self) -> bool:
        return self.components == 1 and not self.unreachable.any()


def reachability(grid: OccupancyGrid, radius: float) -> Reachability:
    """Where a robot of circumscribed `radius` can go and what free space it can get near.

    The robot's centre may be where it can turn in place (clearance >= radius); a free cell counts
    as reachable when it lies within radius*sqrt(2) + one cell of such a place (that is how close
    the robot's body gets into a corner).
    """
    cspace = clearance(grid) >= radius
    pieces, components = ndimage.label(cspace, structure=np.ones((3, 3)))
    reach = radius * math.sqrt(2) + grid.resolution
    dist = ndimage.distance_transform_edt(~cspace) * grid.resolution
    free = grid.data == FREE
    unreachable = free & (dist > reach)
    share = float(unreachable.sum() / max(free.sum(), 1))
    return Reachability(int(components), share, unreachable, pieces)


def reachable_from(grid: OccupancyGrid, radius: float, starts) -> tuple[np.ndarray, np.ndarray]:
    """(drivable, near): where a robot of circumscribed `radius` starting at `starts` ((N, 2)
    x, y) can put its centre, the pieces of `reachability` those starts are on (a start on no
    piece counts as on the nearest), and the free cells it can get near there, as
    `reachability` counts them. A room closed off from the starts is in neither."""
    pieces = reachability(grid, radius).pieces
    cspace = pieces > 0
    if not cspace.any():
        return cspace, cspace.copy()
    cells = grid.cell_of(np.asarray(starts, dtype=np.float64).reshape(-1, 2))
    h, w = grid.data.shape
    cells = cells[(cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)]
    _, (rows, cols) = ndimage.distance_transform_edt(~cspace, return_indices=True)
    on = pieces[rows[cells[:, 0], cells[:, 1]], cols[cells[:, 0], cells[:, 1]]]
    drivable = np.isin(pieces, on)
    dist = ndimage.distance_transform_edt(~drivable) * grid.resolution
    near = (grid.data == FREE) & (dist <= radius * math.sqrt(2) + grid.resolution)
    return drivable, near


_START_TRIES = 50   # places tested for shutting a robot in, per start placed


def start_poses(scene: Scene, n: int, *, radius: float, seed: int
                ) -> list[tuple[float, float, float]]:
    """The scene's start poses, and for more robots, free places near them: at least 0.5 m
    from every other start, with room to turn, nearest to the given ones first, on the floor
    the given ones can turn on (not behind a wall, on floor they cannot get to), and where the
    robot's body shuts no robot in: placed nearest, two robots had shut a third into the
    corner it started in for 7 s (`_shut_in`). Where none of the next `_START_TRIES` places
    keeps every way open, the next one is taken all the same."""
    seed = check_seed(seed)
    given = [tuple(map(float, p)) for p in scene.robots[:n]]
    if n <= len(given):
        return given
    grid = truth_grid(scene)
    room = clearance(grid)
    rows, cols = np.nonzero(room >= radius + 0.05)
    xs, ys = grid.centers()
    candidates = np.stack([xs[cols], ys[rows]], axis=1)
    rng = np.random.default_rng([seed, 3])
    shuffle = rng.permutation(len(candidates))          # ties broken by the seed
    candidates, rows, cols = candidates[shuffle], rows[shuffle], cols[shuffle]
    pieces = reachability(grid, radius).pieces
    theirs = _pieces_near(pieces, grid, [p[:2] for p in given], radius)
    if theirs:
        on = np.isin(pieces[rows, cols], list(theirs))
        candidates = candidates[on]
    anchor = np.array([p[:2] for p in given])
    order = np.argsort(np.min(np.linalg.norm(candidates[:, None] - anchor[None], axis=2),
                              axis=1), kind="stable")
    turn = (room >= radius) & (np.isin(pieces, list(theirs)) if theirs else True)
    out = list(given)
    shut, tries = _shut_in(turn, grid, out, radius), 0
    for c in candidates[order]:
        if not all(math.dist(c, p[:2]) >= 0.5 for p in out):
            continue
        pose = (float(c[0]), float(c[1]), given[len(out) % len(given)][2])
        after = _shut_in(turn, grid, [*out, pose], radius) if tries < _START_TRIES else None
        if after is not None and after - shut:
            tries += 1
            continue
        out.append(pose)
        if len(out) == n:
            return out
        shut, tries = (after if after is not None else _shut_in(turn, grid, out, radius)), 0
    raise SceneError(f"scene {scene.name!r}: no room for {n} robots to start")


def _shut_in(turn: np.ndarray, grid: OccupancyGrid, starts, radius: float) -> set[int]:
    """Which of `starts` the others' bodies shut in: where a robot can turn (`turn`), less a
    disk of twice `radius` round every start (no other centre comes nearer), the largest
    piece left does not border a start's own disk (less the others')."""
    gap = 2 * radius
    near = [grid.around(p[:2], gap + 2 * grid.resolution) for p in starts]
    free = turn.copy()
    for window, own_distance in near:
        free[window] &= own_distance > gap
    labels, count = ndimage.label(free, structure=np.ones((3, 3)))
    if count == 0:
        return set(range(len(starts)))
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    main = labels == int(np.argmax(sizes))
    shut = set()
    for k, ((window, own_distance), p) in enumerate(zip(near, starts, strict=True)):
        own = turn[window] & (own_distance <= gap)
        for q in starts:
            if q is not p and math.dist(q[:2], p[:2]) < 2 * gap + grid.resolution:
                own &= grid.distances(window, q[:2]) > gap
        if not (ndimage.binary_dilation(own, np.ones((3, 3), bool)) & main[window]).any():
            shut.add(k)
    return shut


def _pieces_near(pieces: np.ndarray, grid: OccupancyGrid, points, reach: float) -> set[int]:
    """The labels of `pieces` (`Reachability.pieces`) within `reach` m of any of `points`."""
    out = set()
    for xy in points:
        window, distance = grid.around(xy, reach)
        patch = pieces[window][distance <= reach]
        out.update(int(k) for k in np.unique(patch[patch > 0]))
    return out


def check_layout(scene: Scene, *, robot_radius: float | None = None) -> None:
    """Start poses and victims must stand in free space. Raises SceneError naming the field."""
    from sim.config import RobotConfig

    radius = robot_radius if robot_radius is not None else RobotConfig().radius
    grid = truth_grid(scene, include_victims=False)
    static = grid.data == OCCUPIED
    for i, victim in enumerate(scene.victims):
        cells = rasterize_boxes(victim_boxes(victim), grid.shape, grid.resolution, grid.origin)
        if (cells & static).any():
            raise SceneError(f"victims[{i}]: overlaps a wall or furniture")
        if (cells & (grid.data == UNKNOWN)).any():
            raise SceneError(f"victims[{i}]: lies outside the house")
    full = truth_grid(scene)
    room = clearance(full)
    # A start pose needs the robot's half width of room (it may start close to a wall).
    half_width = radius * 0.5
    for i, (x, y, _) in enumerate(scene.robots):
        r, c = full.cell_of(np.array([[x, y]]))[0]
        if not (0 <= r < full.shape[0] and 0 <= c < full.shape[1]) or full.data[r, c] != FREE:
            raise SceneError(f"robots[{i}]: start pose ({x:g}, {y:g}) is not in free space")
        if room[r, c] < half_width:
            raise SceneError(f"robots[{i}]: start pose ({x:g}, {y:g}) is too close to an "
                             f"obstacle ({room[r, c]:.2f} m)")
