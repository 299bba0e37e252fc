"""Scene files written for the user to run and edit: a building's occupancy map or triangle
mesh with victims placed and start poses chosen (`map_scene`, `mesh_scene`), or a generated
house (`generated_scene`).

A map scene names its map (`map:`, relative to the scene file) rather than copying the walls,
so the file stays a few lines long and the map stays the one source of the walls; a mesh
scene names its mesh file the same way.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import pydantic
import yaml
from scipy import ndimage

from digitize.atomic import write_text
from digitize.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from sim.config import RobotConfig
from sim.errors import SceneError
from sim.scene import (
    MeshPart,
    Scene,
    blocks_from_map,
    check_layout,
    clearance,
    generate_house,
    load_scene,
    reachability,
    start_poses,
    truth_grid,
)
from sim.yamlio import describe, message

log = logging.getLogger(__name__)


def map_scene(map_path: str | os.PathLike, out: str | os.PathLike, *, victims: int = 2,
              robots: int = 3, start: tuple[float, ...] | None = None,
              access_point: tuple[float, float] | None = None, seed: int = 0,
              name: str | None = None, wall_height: float = 1.2, apart: float = 2.0,
              robot_radius: float | None = None) -> dict:
    """The mapping of a scene file to be written at `out` that names the nav2 map at
    `map_path`, with `robots` start poses and `victims` victims (placed for `seed`, at least
    `apart` m from every start and from each other).

    Robot 0 starts at `start` (x, y[, yaw]), by default on the free floor nearest the map
    frame's origin, where a mapping robot usually set out; the others beside it (the
    mission's `start_poses`). All stand on the largest stretch of floor a robot can turn in,
    as the victims do. The access point is `access_point`, by default robot 0's start.
    Raises MapFileError for a map that cannot be read, SceneError for one with no room."""
    map_path, out = Path(map_path), Path(out)
    grid = OccupancyGrid.load(map_path)
    try:
        blocks = blocks_from_map(grid)
    except SceneError as exc:
        raise SceneError(f"{map_path}: {exc}") from None
    (row, col), xs, ys = np.argwhere(grid.data == FREE)[0], *grid.centers()
    anywhere = (float(xs[col]), float(ys[row]))
    placed = _peopled(map_path, dict(name=name or map_path.stem, wall_height=wall_height,
                                     blocks=blocks), anywhere, victims=victims, robots=robots,
                      start=start, access_point=access_point, seed=seed, apart=apart,
                      robot_radius=robot_radius)
    return {"name": placed.name, "map": _relative(map_path, out.parent),
            "wall_height": wall_height, **_people(placed)}


def mesh_scene(mesh_path: str | os.PathLike, out: str | os.PathLike, *, up: str = "z",
               scale: float = 1.0, victims: int = 2, robots: int = 3,
               start: tuple[float, ...] | None = None,
               access_point: tuple[float, float] | None = None, seed: int = 0,
               name: str | None = None, wall_height: float = 1.2, apart: float = 2.0,
               robot_radius: float | None = None) -> dict:
    """The mapping of a scene file to be written at `out` whose walls are the triangle mesh at
    `mesh_path` (a building's model: `up` and `scale` as a `MeshPart` takes them), with start
    poses and victims placed as `map_scene` places them; robot 0 by default on the free floor
    nearest the mesh's origin. Raises SceneError for a mesh that cannot be read or has no room."""
    mesh_path, out = Path(mesh_path), Path(out)
    robot = RobotConfig()
    radius = robot_radius if robot_radius is not None else robot.radius
    part = {"file": str(mesh_path), "up": up, "scale": scale}
    try:
        vertices = MeshPart(**part).mesh().vertices
    except pydantic.ValidationError as exc:   # the file's problems name the file
        raise SceneError(describe(exc) if exc.errors()[0]["loc"] else message(exc)) from None
    middle = tuple(float(v) for v in (vertices[:, :2].min(axis=0) + vertices[:, :2].max(axis=0))
                   / 2)
    size = np.ptp(vertices, axis=0)
    placed = _peopled(mesh_path, dict(name=name or mesh_path.stem, wall_height=wall_height,
                                      meshes=[part]), middle, victims=victims, robots=robots,
                      start=start, access_point=access_point, seed=seed, apart=apart,
                      robot_radius=radius,
                      hint=f" (the mesh, read {up}-up, is {size[0]:.3g} m x {size[1]:.3g} m "
                           f"and {size[2]:.3g} m high: is that the building? up and scale "
                           f"place it)")
    top = robot.body().top
    ways_out = openings(placed, radius=radius, top=top)
    if ways_out:
        log.warning("%s: below %.2f m, a robot can drive out of the building near %s, where "
                    "the mesh has an opening that its walls above close (a scan's mesh has "
                    "them where furniture hid a wall's foot; mesh --floor-trim 0.5 closes more)",
                    mesh_path, top,
                    ", ".join(f"({x:.2f}, {y:.2f})" for x, y in ways_out[:3]))
    written = {"file": _relative(mesh_path, out.parent)}
    written.update({k: v for k, v in (("up", up), ("scale", scale))
                    if v != MeshPart.model_fields[k].default})
    return {"name": placed.name, "wall_height": wall_height, "meshes": [written],
            **_people(placed)}


def openings(scene: Scene, *, radius: float, top: float) -> list[tuple[float, float]]:
    """Where a robot of `radius` starting at robot 0's pose can drive out of a mesh scene's
    building below `top` (m; its body's height), though the meshes' floor plan up to the wall
    height closes it: the centres (x, y) of the places where that floor crosses the plan's
    outer walls. [] when it cannot. The simulator's bodies are the meshes themselves, so a
    robot can take such a way out."""
    full = truth_grid(scene, include_victims=False)
    resolution, origin = full.resolution, full.origin
    # The same grid (the bounds do not change with the height), with what stands below `top`.
    below = scene.model_copy(update={"wall_height": min(top, scene.wall_height)})
    low = truth_grid(below, include_victims=False).data == OCCUPIED
    room = ndimage.distance_transform_edt(~low) * resolution - resolution / 2 >= radius
    pieces, _ = ndimage.label(room, structure=np.ones((3, 3)))
    x, y = scene.robots[0][:2]
    col, row = (int((x - origin[0]) / resolution), int((y - origin[1]) / resolution))
    mine = pieces == pieces[row, col] if pieces[row, col] else np.zeros(low.shape, bool)
    if not (mine[0].any() or mine[-1].any() or mine[:, 0].any() or mine[:, -1].any()):
        return []
    outer = (full.data == OCCUPIED) & ndimage.binary_dilation(full.data == UNKNOWN)
    crossing = mine & outer
    places, count = ndimage.label(crossing, structure=np.ones((3, 3)))
    centres = ndimage.center_of_mass(crossing, places, range(1, count + 1))
    return [(origin[0] + (c + 0.5) * resolution, origin[1] + (r + 0.5) * resolution)
            for r, c in centres]


def _peopled(source: Path, fields: dict, anywhere: tuple[float, float], *, victims: int,
             robots: int, start, access_point, seed: int, apart: float,
             robot_radius: float | None, hint: str = "") -> Scene:
    """The scene of `fields` (its walls) with start poses and victims placed on its largest
    stretch of floor a robot can turn in (see `map_scene`); `anywhere`: a point within its
    bounds, to validate it before anyone is placed; `source` names it in errors, and `hint`
    follows the one for no floor."""
    from sim.generator import place_victims

    radius = robot_radius if robot_radius is not None else RobotConfig().radius
    bare = _scene(**fields, access_point=anywhere, robots=[(*anywhere, 0.0)])
    floor = truth_grid(bare, include_victims=False)
    pieces = reachability(floor, radius).pieces
    sizes = np.bincount(pieces.ravel())
    sizes[0] = 0
    if sizes.max() == 0:
        raise SceneError(f"{source}: no floor a robot of {radius:.2f} m radius can turn on"
                         f"{hint}")
    largest = pieces == np.argmax(sizes)
    first = _first_start(floor, largest, start, radius)
    ap = tuple(access_point) if access_point is not None else first[:2]
    try:
        placed = _scene(**{**bare.model_dump(), "robots": [first], "access_point": ap})
    except SceneError:
        raise SceneError(f"access point ({ap[0]:g}, {ap[1]:g}): outside the walls") from None
    placed = placed.model_copy(update={
        "robots": start_poses(placed, robots, radius=radius, seed=seed)})
    placed = place_victims(placed, seed, count=victims, robot_radius=radius, min_apart=apart)
    check_layout(placed, robot_radius=radius)
    return placed


def _people(placed: Scene) -> dict:
    """A placed scene's victims, access point and start poses, as a scene file writes them."""
    return {"victims": [{"position": _mm(v.position), "yaw": round(v.yaw, 4)}
                        for v in placed.victims],
            "access_point": _mm(placed.access_point),
            "robots": [[*_mm(p[:2]), round(p[2], 4)] for p in placed.robots]}


def generated_scene(seed: int, **kwargs) -> dict:
    """The mapping of a scene file for `generate_house(seed, **kwargs)`, every field written
    out (walls, furniture, victims), to read back as the same house."""
    return generate_house(seed, **kwargs).model_dump(mode="json")


def write_scene(path: str | os.PathLike, scene: dict, *, made_by: str = "",
                picture: bool = False) -> Scene:
    """Write the scene mapping as YAML at `path` (a temporary name, then renamed), headed by
    `made_by` (the command that made it) as a comment, and read it back: the scene, as
    `load_scene` gives it (a file that does not read back is removed, and the SceneError
    raised). picture: also draw it (`draw_scene`) at `path` with the suffix .png."""
    path = Path(path)
    head = f"# {made_by}\n" if made_by else ""
    write_text(path, head + yaml.safe_dump(scene, sort_keys=False, default_flow_style=None,
                                           width=100))
    try:
        back = load_scene(path)
    except SceneError:
        path.unlink()
        raise
    if picture:
        from sim.picture import draw_scene

        draw_scene(path.with_suffix(".png"), back)
    return back


def _scene(**fields) -> Scene:
    try:
        return Scene(**fields)
    except pydantic.ValidationError as exc:
        raise SceneError(describe(exc)) from None


def _first_start(floor: OccupancyGrid, largest: np.ndarray, start, radius: float
                 ) -> tuple[float, float, float]:
    """Robot 0's start: `start` if a robot can turn there on the `largest` stretch of floor,
    else a SceneError; None: the cell of that stretch, with room to spare, nearest (0, 0)."""
    room = clearance(floor)
    if start is not None:
        x, y = start[:2]
        yaw = float(start[2]) if len(start) > 2 else 0.0
        (r, c), = floor.cell_of(np.array([[x, y]]))
        inside = 0 <= r < floor.shape[0] and 0 <= c < floor.shape[1]
        if not inside or not largest[r, c]:
            raise SceneError(f"start ({x:g}, {y:g}): not on the map's largest stretch of floor "
                             f"a robot can turn in (it needs {radius:.2f} m all round)")
        return float(x), float(y), yaw
    cells = np.argwhere(largest & (room >= radius + 0.05))
    if not len(cells):
        cells = np.argwhere(largest)
    xs, ys = floor.centers()
    xy = np.stack([xs[cells[:, 1]], ys[cells[:, 0]]], axis=1)
    best = int(np.argmin(np.hypot(xy[:, 0], xy[:, 1])))
    return float(xy[best, 0]), float(xy[best, 1]), 0.0


def _relative(target: Path, folder: Path) -> str:
    """`target` as a path from `folder` (absolute where no relative one exists)."""
    try:
        return Path(os.path.relpath(target.resolve(), folder.resolve())).as_posix()
    except ValueError:   # another drive
        return target.resolve().as_posix()


def _mm(xy) -> list[float]:
    return [round(float(v), 3) + 0.0 for v in xy]   # + 0.0: no -0.0 in the file

