"""Random apartments: a corridor across the house, rooms on both sides, doors, furniture, victims.

Every room opens on the corridor through a door (and sometimes on its neighbour), so the house
is connected by construction; each piece of furniture and each victim is kept only if the whole
free space stays reachable for the robot (`sim.scene.reachability`), so that holds by check.
"""

from __future__ import annotations

import math

import numpy as np

from sim.config import RobotConfig
from sim.errors import SceneError, check_seed
from sim.scene import (
    MAX_SIDE,
    VICTIM_LENGTH,
    VICTIM_WIDTH,
    Furniture,
    Reachability,
    Scene,
    Victim,
    clearance,
    reachability,
    truth_grid,
)

# (length along the wall, depth, height) of furniture that stands against a wall.
_WALL_PIECES = ((2.0, 1.4, 0.5), (1.8, 0.8, 0.8), (1.0, 0.45, 1.0), (0.8, 0.35, 1.2),
                (1.4, 0.6, 0.9), (1.2, 0.6, 0.75))
# Free-standing pieces (tables).
_FREE_PIECES = ((1.2, 0.8, 0.75), (0.9, 0.9, 0.75), (0.5, 0.5, 0.9))
_DOOR_CLEAR = 1.0   # keep furniture this far from a doorway's centre line
_VICTIM_HALF = (VICTIM_LENGTH / 2, VICTIM_WIDTH / 2)


def generate_house(seed: int, *, width: float | None = None, depth: float | None = None,
                   victims: int = 2, robots: int = 3, wall_height: float = 1.2,
                   wall_thickness: float = 0.1, robot_radius: float | None = None,
                   name: str | None = None) -> Scene:
    """A random house for `seed` (same seed, same house). Sizes in metres; default ~12 x 9 m."""
    if victims < 0 or robots < 1:
        raise SceneError("generate_house: victims must be >= 0 and robots >= 1")
    rng = np.random.default_rng(check_seed(seed, "generate_house: seed", SceneError))
    radius = robot_radius if robot_radius is not None else RobotConfig().radius
    W = float(width if width is not None else rng.uniform(10.5, 13.5))
    D = float(depth if depth is not None else rng.uniform(8.0, 10.0))
    if not (6 <= W <= MAX_SIDE and 6 <= D <= MAX_SIDE):   # False for NaN too
        raise SceneError(f"generate_house: width and depth must be 6-{MAX_SIDE:g} m, got "
                         f"{W:g} x {D:g}")
    t = wall_thickness

    # 1. A corridor across the house and the rooms on each side of it.
    corridor_w = rng.uniform(1.3, 1.6)
    y_lo = rng.uniform(0.4, 0.6) * (D - corridor_w)
    y_hi = y_lo + corridor_w
    bottom = _split(rng, 0.0, W, rng.integers(2, 4))
    top = _split(rng, 0.0, W, rng.integers(3, 5) if len(bottom) == 2 else rng.integers(2, 5))
    rooms = [(a, b, 0.0, y_lo) for a, b in bottom] + [(a, b, y_hi, D) for a, b in top]

    # 2. Walls: the outline, the corridor's two sides with a door per room, room dividers.
    walls = [(0.0, 0.0, W, 0.0), (W, 0.0, W, D), (W, D, 0.0, D), (0.0, D, 0.0, 0.0)]
    doors: list[tuple[float, float, str]] = []  # (x, y, axis of the wall)
    for y_wall, side in ((y_lo, bottom), (y_hi, top)):
        gaps = []
        for a, b in side:
            half = rng.uniform(0.45, 0.55)
            cx = rng.uniform(a + 0.4 + half, b - 0.4 - half)
            gaps.append((cx - half, cx + half))
            doors.append((cx, y_wall, "x"))
        walls += _with_gaps((0.0, W), gaps, lambda u, v, y=y_wall: (u, y, v, y))
    for (y0, y1), side in (((0.0, y_lo), bottom), ((y_hi, D), top)):
        for (_, b), _next in zip(side[:-1], side[1:], strict=True):
            gaps = []
            if rng.random() < 0.5 and y1 - y0 > 2.4:
                half = rng.uniform(0.45, 0.5)
                cy = rng.uniform(y0 + 0.5 + half, y1 - 0.5 - half)
                gaps.append((cy - half, cy + half))
                doors.append((b, cy, "y"))
            walls += _with_gaps((y0, y1), gaps, lambda u, v, x=b: (x, u, x, v))

    # 3. Start poses at one end of the corridor, facing along it; the access point beside them.
    yc = (y_lo + y_hi) / 2
    starts = [(0.6 + 0.5 * k, yc, 0.0) for k in range(robots)]
    if starts[-1][0] > W - 1.0:
        raise SceneError("generate_house: too many robots for the corridor")
    scene = Scene(name=name or f"generated_{seed}", wall_height=wall_height, wall_thickness=t,
                  walls=walls, furniture=[], victims=[], access_point=(0.4, y_hi - 0.2),
                  robots=starts)

    # 4. Furniture, each piece kept only if everything stays reachable.
    keep_clear = [(x, y) for x, y, _ in starts]
    for room in rooms:
        placed = 0
        for _ in range(12):
            if placed >= 3:
                break
            piece = _furniture(rng, room, t)
            if piece is None or _near_any(piece, doors, keep_clear):
                continue
            candidate = scene.model_copy(update={"furniture": [*scene.furniture, piece]})
            if _reachable(candidate, radius):
                scene, placed = candidate, placed + 1

    # 5. Victims in open floor of different rooms (tried room by room, starting from a random one).
    order = [int(i) for i in rng.permutation(len(rooms))]
    for k in range(victims):
        for attempt in range(120):
            room = rooms[order[(k + attempt // 20) % len(rooms)]]
            v = _victim_candidate(rng, scene, room, radius)
            if v is None:
                continue
            candidate = scene.model_copy(update={"victims": [*scene.victims, v]})
            if _victim_fits(candidate, radius):
                scene = candidate
                break
        else:
            raise SceneError(f"generate_house: found no free place for victim {k} (a victim "
                             "is 1.7 m long: try another seed, fewer victims or a larger "
                             "house)")
    return Scene.model_validate(scene.model_dump())


def _split(rng: np.random.Generator, a: float, b: float, n: int) -> list[tuple[float, float]]:
    """Cut [a, b] into n rooms of at least 2.4 m."""
    n = int(min(n, (b - a) // 2.4))
    weights = rng.uniform(0.8, 1.2, n)
    edges = a + np.concatenate([[0.0], np.cumsum(weights) / weights.sum()]) * (b - a)
    return [(float(edges[i]), float(edges[i + 1])) for i in range(n)]


def _with_gaps(span, gaps, make):
    """The segments of a wall over `span` with the door `gaps` left open."""
    out, start = [], span[0]
    for g0, g1 in sorted(gaps):
        if g0 > start:
            out.append(make(start, g0))
        start = g1
    if span[1] > start:
        out.append(make(start, span[1]))
    return out


def _furniture(rng, room, t) -> Furniture | None:
    x0, x1, y0, y1 = room
    inner = (x0 + t / 2, x1 - t / 2, y0 + t / 2, y1 - t / 2)
    if rng.random() < 0.25:
        sx, sy, sz = _FREE_PIECES[rng.integers(len(_FREE_PIECES))]
        cx = rng.uniform(inner[0] + 0.9 + sx / 2, inner[1] - 0.9 - sx / 2) if \
            inner[1] - inner[0] > sx + 1.8 else None
        cy = rng.uniform(inner[2] + 0.9 + sy / 2, inner[3] - 0.9 - sy / 2) if \
            inner[3] - inner[2] > sy + 1.8 else None
        if cx is None or cy is None:
            return None
        return Furniture(center=(cx, cy), size=(sx, sy, sz), yaw=0.0)
    length, depth, height = _WALL_PIECES[rng.integers(len(_WALL_PIECES))]
    side = int(rng.integers(4))  # 0 bottom, 1 right, 2 top, 3 left wall of the room
    along = (inner[0], inner[1]) if side in (0, 2) else (inner[2], inner[3])
    if along[1] - along[0] < length + 0.1:
        return None
    u = rng.uniform(along[0] + length / 2, along[1] - length / 2)
    if side == 0:
        return Furniture(center=(u, inner[2] + depth / 2), size=(length, depth, height))
    if side == 2:
        return Furniture(center=(u, inner[3] - depth / 2), size=(length, depth, height))
    if side == 1:
        return Furniture(center=(inner[1] - depth / 2, u), size=(depth, length, height))
    return Furniture(center=(inner[0] + depth / 2, u), size=(depth, length, height))


def _near_any(piece: Furniture, doors, points) -> bool:
    """Does the piece come within `_DOOR_CLEAR` of a doorway or a start pose?"""
    cx, cy = piece.center
    hx, hy = piece.size[0] / 2, piece.size[1] / 2
    for px, py in [(x, y) for x, y, _ in doors] + list(points):
        dx = max(abs(px - cx) - hx, 0.0)
        dy = max(abs(py - cy) - hy, 0.0)
        if math.hypot(dx, dy) < _DOOR_CLEAR:
            return True
    return False


def _victim_candidate(rng, scene: Scene, room, radius: float) -> Victim | None:
    """A victim lying in open floor of `room`: its centre well away from anything."""
    grid = truth_grid(scene)
    xs, ys = grid.centers()
    x0, x1, y0, y1 = room
    inside = (xs[None, :] > x0) & (xs[None, :] < x1) & (ys[:, None] > y0) & (ys[:, None] < y1)
    cells = np.argwhere(inside & (clearance(grid) >= _VICTIM_HALF[1] + 2 * radius + 0.1))
    if len(cells) == 0:
        return None
    row, col = cells[rng.integers(len(cells))]
    return Victim(position=(float(xs[col]), float(ys[row])),
                  yaw=float(rng.uniform(-math.pi, math.pi)))


def _reachable(scene: Scene, radius: float) -> bool:
    return reachability(truth_grid(scene), radius).ok


def _victim_fits(scene: Scene, radius: float, before: Reachability | None = None) -> bool:
    """The victims stand clear, and leave every free cell as reachable as `before` (the
    scene without them; None: every free cell)."""
    from sim.scene import check_layout

    try:
        check_layout(scene, robot_radius=radius)
    except SceneError:
        return False
    if before is None:
        return _reachable(scene, radius)
    after = reachability(truth_grid(scene), radius)
    return after.components == before.components and \
        not (after.unreachable & ~before.unreachable).any()


def place_victims(scene: Scene, seed: int, *, count: int | None = None,
                  robot_radius: float | None = None, min_apart: float = 2.0) -> Scene:
    """`scene` with its victims moved to random open floor for `seed` (as many as it has, or
    `count`): at least `min_apart` from every start and from each other, every one reachable."""
    count = len(scene.victims) if count is None else count
    radius = robot_radius if robot_radius is not None else RobotConfig().radius
    rng = np.random.default_rng([check_seed(seed, "place_victims: seed", SceneError), 7])
    grid = truth_grid(scene.model_copy(update={"victims": []}))
    before = reachability(grid, radius)
    xs, ys = grid.centers()
    # On the largest stretch of floor the robot can turn in: a scene made from a map may hold
    # pockets of free cells (a room seen through a closed door) that no robot gets to.
    largest = np.argmax(np.bincount(before.pieces.ravel())[1:]) + 1 if before.components else -1
    cells = np.argwhere((clearance(grid) >= _VICTIM_HALF[1] + 2 * radius + 0.1) &
                        (before.pieces == largest))
    starts = [tuple(p[:2]) for p in scene.robots]
    for _ in range(20):   # a first victim in the middle can leave no room: draw again
        placed, taken = scene.model_copy(update={"victims": []}), list(starts)
        for row, col in cells[rng.permutation(len(cells))]:
            if len(placed.victims) == count:
                break
            xy = (float(xs[col]), float(ys[row]))
            if any(math.dist(xy, p) < min_apart for p in taken):
                continue
            v = Victim(position=xy, yaw=float(rng.uniform(-math.pi, math.pi)))
            candidate = placed.model_copy(update={"victims": [*placed.victims, v]})
            if _victim_fits(candidate, radius, before):
                placed = candidate
                taken.append(xy)
        if len(placed.victims) == count:
            return Scene.model_validate(placed.model_dump())
    raise SceneError(f"scene {scene.name!r}: no room for {count} victims {min_apart:g} m "
                     "from every start and from each other")
