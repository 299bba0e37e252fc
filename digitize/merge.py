"""Merging robots' maps: known or unknown start poses, and no wrong merges.

For each pair of maps: a transform guess (the known start poses, or a global search), then ICP,
then checks; a pair is accepted only when the evidence holds up.

The global search uses the planar prior - the robots share the floor, so only x, y and yaw are
unknown: the maps' occupancy images are correlated (by FFT) at every yaw step, which scores
every translation at once, and the best distinct peaks are refined. (FPFH features with RANSAC,
tried first, found the right transform for a third of overlapping pairs: indoor walls repeat,
so features match ambiguously.) Deterministic: no random sampling. Refinement is point-to-plane
ICP in x, y and yaw.

Checks: ICP fitness and inlier RMSE; the occupancy grids, where a cell one map saw as clear
floor and the other as a wall is a conflict; the area both maps know, because long straight
walls alone can line up in a wrong place (two halves of a house, shifted along its corridor)
while a shared area of rooms hardly does; and whether the matched walls fix the position in
every direction (in a corridor, ICP slides along it).

N maps are merged along the strongest accepted pairs (a maximum spanning tree) into the first
map's frame; maps that no accepted pair joins to it are reported unmerged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from digitize.errors import MustaksheefError
from digitize.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from digitize.trails import Body, trail_masks
from digitize.trajectory import Trajectory, planar_matrix


class MergeError(MustaksheefError):
    """Maps that cannot be merged at all (empty, too small, not finite)."""


@dataclass
class RobotMap:
    """A robot's map in its own frame: points (N, 3) with the floor at z = 0, optional
    intensity (N,), optional occupancy grid (built from the points when absent), optional
    first_seen (N,): when each point was first seen, s, on the clock of the robots' tracks
    (for `merge_maps(tracks=...)`)."""

    points: np.ndarray
    intensity: np.ndarray | None = None
    grid: OccupancyGrid | None = None
    first_seen: np.ndarray | None = None

    @classmethod
    def from_grid(cls, grid: OccupancyGrid) -> RobotMap:
        """A 2D map (e.g. a nav2 map.yaml): its occupied cells' centres as points at z = 0,
        and the grid itself, whose free space the checks need."""
        walls = _cell_centres(grid, OCCUPIED)
        points = np.column_stack([walls, np.zeros(len(walls))])
        return cls(points.astype(np.float32), grid=grid)


@dataclass
class PairEvidence:
    """How well map j fits map i under T_i_j (maps j's points into i's frame)."""

    i: int
    j: int
    T_i_j: np.ndarray
    fitness: float
    inlier_rmse: float
    overlap: float
    conflicts: float
    shared: float
    constraint: float
    accepted: bool
    reason: str = ""
    refined: bool = True   # False: T_i_j is the known poses', which passed every check


@dataclass
class MergeResult:
    """transforms[k]: T_ref_input (4, 4) of input k into input 0's frame, or None (unmerged).
    refined[k]: whether a refined pair placed input k (False: every pair on its way to input 0
    kept the known poses, so it stands at its own; None: unmerged)."""

    transforms: list[np.ndarray | None]
    points: np.ndarray
    fields: dict[str, np.ndarray]   # intensity, robot; first_seen when every map placed has it
    grid: OccupancyGrid
    pairs: list[PairEvidence] = field(default_factory=list)
    refined: list[bool | None] = field(default_factory=list)
    left_out: list[int] | None = None   # with tracks: each map's points in a teammate's trail

    @property
    def merged(self) -> list[bool]:
        return [t is not None for t in self.transforms]


@dataclass(frozen=True)
class MergeConfig:
    voxel: float = 0.08            # ICP works on this thinning
    floor_z: float = 0.05
    max_height: float = 2.5
    yaw_step_deg: float = 2.0      # the global search's yaw resolution (ICP takes up the rest)
    icp_distance: float = 0.15
    min_fitness: float = 0.3       # share of a map's points with a close neighbour in the other
    max_rmse: float = 0.06
    max_conflicts: float = 0.02    # share of jointly known cells where free meets occupied
    min_shared: float = 0.15       # jointly known cells, share of the smaller map's known cells
    min_constraint: float = 0.25   # weakest direction of the matched wall normals (0 to 0.5)
    candidates: int = 8            # best distinct peaks of the global search, coarse ICP each
    refined: int = 2               # of those, the best few get the fine ICP
    free_weight: float = 0.25      # free-on-free agreement, per cell, in the global search
    grid_resolution: float = 0.1
    search_resolution: float = 0.1
    coarse_voxel: float = 0.2
    plane_z: float = 0.15          # where 2D maps are matched: a 2D LiDAR's height, the JetBot's


def merge_maps(maps: list[RobotMap], *, initial: list[np.ndarray | None] | None = None,
               config: MergeConfig | None = None, names: list[str] | None = None,
               keep_initial: bool = False, tracks: list[Trajectory] | None = None,
               body: Body | None = None) -> MergeResult:
    """Merge `maps` into the first one's frame. initial: known T_ref_input per map (None for
    unknown); names: what to call each map in error messages (default "map k").
    keep_initial: a pair whose known poses pass every check keeps them, and ICP refines only
    the others. It is for poses known exactly (a mission's starts), which refining only fits
    to the reference's drift; the checks pass poses 12 cm off.
    tracks: each robot's own track, in its map's frame, on the clock of the maps' first_seen.
    A point that lay within a teammate's `body` when first seen is left out of the maps
    (`digitize.trails`), before the checks: a trail is where the teammates saw clear floor.
    Without every known pose, the maps are placed first by what stands higher than `body`,
    the trails are cut among the maps placed together (a map placed with none is neither cut
    nor cuts), and the maps are merged again from there."""
    cfg = config or MergeConfig()
    if len(maps) < 2:
        raise MergeError("merging needs at least two maps")
    names = names or [f"map {k}" for k in range(len(maps))]
    if len(names) != len(maps):
        raise MergeError(f"names has {len(names)} entries for {len(maps)} maps")
    if initial is not None:
        initial = _checked_poses(initial, len(maps))
    if tracks is None:
        return _merge(maps, initial, cfg, names, keep_initial)
    points = [_checked_points(name, m) for name, m in zip(names, maps, strict=True)]
    _check_trails(maps, tracks, body, names)
    clouds = [(p, np.asarray(m.first_seen, np.float64)) for p, m in zip(points, maps, strict=True)]
    if initial is not None and all(T is not None for T in initial):
        masks = trail_masks(clouds, tracks, body, initial)
    else:
        # Placed first by what stands higher than a body: the trails, which the search and the
        # checks would count as walls on the other map's floor, lie lower (in generated house
        # 0, they had kept the first robot's map from both others, which then merged blind).
        above = replace(cfg, floor_z=max(cfg.floor_z, body.top))
        first = _merge(maps, initial, above, names, keep_initial)
        masks = [np.zeros(len(p), bool) for p in points]
        # Maps placed among themselves, though not with map 0, cut each other's trails too:
        # a trail had kept two robots alone off the first one's map by its conflicts.
        for members, poses in _groups(len(maps), first.pairs):
            for k, drop in zip(members, trail_masks([clouds[k] for k in members],
                                                    [tracks[k] for k in members], body,
                                                    poses), strict=True):
                masks[k] = drop
        initial = first.transforms
    kept = [replace(m, points=p[~drop], first_seen=np.asarray(m.first_seen)[~drop],
                    intensity=None if m.intensity is None else np.asarray(m.intensity)[~drop])
            for p, m, drop in zip(points, maps, masks, strict=True)]
    result = _merge(kept, initial, cfg, names, keep_initial)
    result.left_out = [int(drop.sum()) for drop in masks]
    return result


def _merge(maps, initial, cfg: MergeConfig, names, keep_initial: bool) -> MergeResult:
    prepared = [_prepare(k, names[k], m, cfg) for k, m in enumerate(maps)]
    pairs = []
    for i in range(len(maps)):
        for j in range(i + 1, len(maps)):
            guess = None
            if initial is not None and initial[i] is not None and initial[j] is not None:
                guess = np.linalg.inv(initial[i]) @ initial[j]
            if guess is not None and keep_initial:
                known = _evidence(prepared[i], prepared[j], guess, cfg)
                if known.accepted:
                    pairs.append(replace(known, refined=False))
                    continue
            pairs.append(_pair(prepared[i], prepared[j], guess, cfg))
    transforms, refined = _spanning_tree(len(maps), pairs)
    return _assemble(maps, prepared, transforms, pairs, refined)


def _check_trails(maps, tracks, body, names) -> None:
    """merge_maps' tracks and body, each fault a MergeError naming the map."""
    if not isinstance(body, Body):
        raise MergeError("tracks go with a body (digitize.trails.Body: the room a teammate "
                         f"takes in a cloud), got {type(body).__name__}")
    if not isinstance(tracks, (list, tuple)):
        raise MergeError(f"tracks must be a list of Trajectory, one per map, got "
                         f"{type(tracks).__name__}")
    if len(tracks) != len(maps):
        raise MergeError(f"tracks has {len(tracks)} entries for {len(maps)} maps, one per map")
    for name, m, track in zip(names, maps, tracks, strict=True):
        if not isinstance(track, Trajectory):
            raise MergeError(f"{name}: its track must be a Trajectory (digitize.trajectory), "
                             f"got {type(track).__name__}")
        if m.first_seen is None:
            raise MergeError(f"{name}: tracks need each map's first_seen (when its points were "
                             "first seen); a 2D grid has none")


def _checked_poses(initial, count: int) -> list[np.ndarray | None]:
    if len(initial) != count:
        raise MergeError(f"initial has {len(initial)} poses for {count} maps")
    out = []
    for k, T in enumerate(initial):
        T = None if T is None else np.asarray(T, dtype=np.float64)
        if T is not None and (T.shape != (4, 4) or not np.isfinite(T).all()):
            raise MergeError(f"initial[{k}]: expected a finite (4, 4) pose or None, got "
                             f"shape {T.shape}" + ("" if T.shape != (4, 4) else " with NaN/inf"))
        if T is not None and not rigid(T):
            raise MergeError(f"initial[{k}]: not a rigid pose (its rotation must be orthonormal "
                             "with determinant 1, its bottom row 0 0 0 1)")
        out.append(T)
    return out


def rigid(T: np.ndarray, tol: float = 1e-3) -> bool:
    """A rotation and translation, to what hand-written matrices hold (0.707 for sin 45)."""
    R = T[:3, :3]
    return bool(np.allclose(T[3], (0, 0, 0, 1), atol=tol) and
                np.allclose(R.T @ R, np.eye(3), atol=tol) and np.linalg.det(R) > 0)


@dataclass
class _Prepared:
    index: int
    name: str
    points: np.ndarray        # thinned, without the floor: what is registered
    normals: np.ndarray
    coarse: np.ndarray        # thinned further, for the first ICP of every candidate
    coarse_normals: np.ndarray
    grid: OccupancyGrid       # for the conflict check and the merged grid
    search_grid: OccupancyGrid  # made from the points, for the global search


def _checked_points(name: str, m: RobotMap) -> np.ndarray:
    """A map's points as (N, 3) float64, each fault of the map a MergeError naming it."""
    if not isinstance(m, RobotMap):
        raise MergeError(f"{name}: expected a RobotMap (RobotMap(points) for a cloud), got "
                         f"{type(m).__name__}")
    try:
        p = np.asarray(m.points, dtype=np.float64)
    except (TypeError, ValueError):
        raise MergeError(f"{name}: points must be an (N, 3) array of numbers, got "
                         f"{type(m.points).__name__}") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise MergeError(f"{name}: points must be (N, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise MergeError(f"{name}: points hold NaN or inf values")
    for what in ("intensity", "first_seen"):
        values = getattr(m, what)
        if values is not None and np.shape(values) != (len(p),):
            raise MergeError(f"{name}: {what} must be ({len(p)},), one per point, got "
                             f"{np.shape(values)}")
    if m.grid is not None and not isinstance(m.grid, OccupancyGrid):
        raise MergeError(f"{name}: grid must be an OccupancyGrid (digitize.grid), got "
                         f"{type(m.grid).__name__}")
    if m.grid is not None and not np.isin(m.grid.data, (UNKNOWN, FREE, OCCUPIED)).all():
        raise MergeError(f"{name}: grid values must be -1 (unknown), 0 (free) or 100 "
                         "(occupied); a grid in percent goes through allocation.trinary first")
    return p


def _prepare(k: int, name: str, m: RobotMap, cfg: MergeConfig) -> _Prepared:
    import open3d as o3d

    p = _checked_points(name, m)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    thin = np.asarray(cloud.voxel_down_sample(cfg.voxel).points)
    # A cloud no thicker than a voxel is a 2D LiDAR's map (a slice at the sensor's height,
    # wherever that is): all of it is walls, and their normals lie in its plane, where a 3D
    # estimate would make them all vertical and leave ICP nothing to hold on to.
    flat = len(thin) > 0 and np.ptp(thin[:, 2]) < cfg.voxel
    structure = thin if flat else \
        thin[(thin[:, 2] >= cfg.floor_z) & (thin[:, 2] <= cfg.max_height)]
    if flat:
        # Matched at one height, whatever its own: a grid's walls lie at z = 0, below any 3D
        # map's walls, and two 2D LiDARs may sit at two heights; each of them had found no
        # point of the other map near its own.
        structure = np.column_stack([structure[:, :2], np.full(len(structure), cfg.plane_z)])
    if len(structure) < 50:
        raise MergeError(f"{name}: {len(structure)} points of walls and furniture after "
                         f"thinning to {cfg.voxel} m; too few to register")
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(structure))
    radius = cfg.voxel * 3
    if flat:
        pc.normals = o3d.utility.Vector3dVector(_normals_in_plane(structure, radius, 30))
    else:
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=30))
    coarse = pc.voxel_down_sample(cfg.coarse_voxel)
    grid = m.grid if m.grid is not None else grid_from_points(thin, cfg.grid_resolution,
                                                               cfg.floor_z, all_walls=flat)
    # The global search works on a grid made from the points (a given grid may be of another
    # kind); when that is what `grid` already is, it is reused. A 2D map's points hold no free
    # space, so its own grid, where given, is searched instead.
    if flat and m.grid is not None:
        search = coarsened(m.grid, cfg.search_resolution)
    elif m.grid is None and cfg.search_resolution == cfg.grid_resolution:
        search = grid
    else:
        search = grid_from_points(thin, cfg.search_resolution, cfg.floor_z, all_walls=flat)
    return _Prepared(k, name, structure, np.asarray(pc.normals), np.asarray(coarse.points),
                     np.asarray(coarse.normals), grid, search)


def grid_from_points(points: np.ndarray, res: float, floor_z: float, *,
                     all_walls: bool = False) -> OccupancyGrid:
    """A coarse occupancy grid of a cloud: floor returns free, obstacle-band returns occupied
    (`all_walls`: every point is an obstacle, whatever its height, as in a 2D map)."""
    lo = points[:, :2].min(axis=0) - res
    cells = np.floor((points[:, :2] - lo) / res).astype(np.int64)
    h, w = cells[:, 1].max() + 1, cells[:, 0].max() + 1
    data = np.full((h, w), UNKNOWN, dtype=np.int8)
    if all_walls:
        floor, band = np.zeros(len(points), bool), np.ones(len(points), bool)
    else:
        floor = points[:, 2] < floor_z
        band = (points[:, 2] >= floor_z) & (points[:, 2] <= 0.5)
    data[cells[floor, 1], cells[floor, 0]] = FREE
    data[cells[band, 1], cells[band, 0]] = OCCUPIED
    return OccupancyGrid(data=data, resolution=res, origin=(float(lo[0]), float(lo[1])))


def coarsened(grid: OccupancyGrid, resolution: float) -> OccupancyGrid:
    """`grid` in cells of about `resolution` (a whole number of its own): a cell is occupied
    if any of its cells is, else free if any is, else unknown. Finer or equal: `grid`."""
    k = round(resolution / grid.resolution)
    if k <= 1:
        return grid
    h, w = grid.shape
    data = np.full((-(-h // k) * k, -(-w // k) * k), UNKNOWN, np.int8)
    data[:h, :w] = grid.data
    blocks = data.reshape(data.shape[0] // k, k, data.shape[1] // k, k)
    out = np.full(blocks.shape[::2], UNKNOWN, np.int8)
    out[(blocks == FREE).any(axis=(1, 3))] = FREE
    out[(blocks == OCCUPIED).any(axis=(1, 3))] = OCCUPIED
    return OccupancyGrid(out, grid.resolution * k, grid.origin)


def _normals_in_plane(points: np.ndarray, radius: float, max_nn: int) -> np.ndarray:
    """(N, 3) unit normals of a flat cloud's walls, in its plane: the least-spread direction
    of each point's neighbours in x and y (up to `max_nn` within `radius`, as Open3D's
    estimate), signed alike (x, then y, non-negative) so that thinning, which averages
    neighbouring normals, does not cancel them."""
    xy = points[:, :2]
    _, idx = cKDTree(xy).query(xy, k=min(max_nn, len(xy)), distance_upper_bound=radius,
                               workers=-1)
    found = idx < len(xy)
    nb = xy[np.where(found, idx, 0)] * found[..., None]
    count = found.sum(axis=1)[:, None]
    mean = nb.sum(axis=1) / count
    d = (nb - mean[:, None, :]) * found[..., None]
    cov = np.einsum("nki,nkj->nij", d, d)
    n = np.linalg.eigh(cov)[1][:, :, 0]   # eigenvalues ascending: the least-spread direction
    n[(n[:, 0] < 0) | ((n[:, 0] == 0) & (n[:, 1] < 0))] *= -1
    return np.column_stack([n, np.zeros(len(n))])


def _global_guesses(a: _Prepared, b: _Prepared, cfg: MergeConfig) -> list[np.ndarray]:
    """Candidate T_a_b, best first, from correlating the occupancy images over yaw.

    For each yaw step, b's occupied and free cells are rotated and rasterized, and their
    cross-correlation with a's image (by FFT) scores every translation at once: b's walls on
    a's walls and (less, being plentiful) b's floor on a's floor count for a placement, walls on
    the other's free floor count twice against it.
    The best distinct peaks over all yaws go to ICP.
    """
    from scipy import fft

    res = cfg.search_resolution
    ga, gb = a.search_grid, b.search_grid
    a_occ = (ga.data == OCCUPIED).astype(np.float64)
    a_free = (ga.data == FREE).astype(np.float64)
    b_occ_xy = _cell_centres(gb, OCCUPIED)
    b_free_xy = _cell_centres(gb, FREE)
    if len(b_occ_xy) == 0 or not a_occ.any():
        return []
    reach = float(np.linalg.norm(np.concatenate([b_occ_xy, b_free_xy]), axis=1).max()) + res
    side = int(math.ceil(2 * reach / res)) + 3
    shape = (fft.next_fast_len(a_occ.shape[0] + side, real=True),
             fft.next_fast_len(a_occ.shape[1] + side, real=True))
    FA_occ = fft.rfft2(a_occ - 2 * a_free, shape, workers=-1)
    FA_free = fft.rfft2(cfg.free_weight * a_free - 2 * a_occ, shape, workers=-1)
    peaks = []  # (score, yaw, tx, ty)
    for yaw in np.radians(np.arange(0.0, 360.0, cfg.yaw_step_deg)):
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s], [s, c]])
        lo = -reach - res  # b's rotated cells sit in a square image with this corner
        images = []
        for xy in (b_occ_xy, b_free_xy):
            cells = np.floor(((xy @ R.T) - lo) / res).astype(np.int64)
            img = np.zeros((side, side))
            img[cells[:, 1], cells[:, 0]] = 1.0
            images.append(img)
        spectrum = FA_occ * np.conj(fft.rfft2(images[0], shape, workers=-1)) + \
            FA_free * np.conj(fft.rfft2(images[1], shape, workers=-1))
        score = fft.irfft2(spectrum, shape, workers=-1)
        # Keep this yaw's best few translations.
        for flat in np.argpartition(score.ravel(), -3)[-3:]:
            row, col = np.unravel_index(flat, shape)
            row = row - shape[0] if row > shape[0] - side else row
            col = col - shape[1] if col > shape[1] - side else col
            tx = ga.origin[0] + col * res - lo
            ty = ga.origin[1] + row * res - lo
            peaks.append((float(score[row % shape[0], col % shape[1]]), yaw, tx, ty))
    peaks.sort(key=lambda p: -p[0])
    out: list[np.ndarray] = []
    for _, yaw, tx, ty in peaks:
        distinct = all(np.hypot(tx - o[0, 3], ty - o[1, 3]) > 0.5 or
                       abs(math.remainder(yaw - math.atan2(o[1, 0], o[0, 0]), 2 * math.pi))
                       > math.radians(5) for o in out)
        if distinct:
            out.append(planar_matrix(tx, ty, yaw))
        if len(out) == cfg.candidates:
            break
    return out


def _cell_centres(grid: OccupancyGrid, value: int) -> np.ndarray:
    rows, cols = np.nonzero(grid.data == value)
    return np.stack([grid.origin[0] + (cols + 0.5) * grid.resolution,
                     grid.origin[1] + (rows + 0.5) * grid.resolution], axis=1)


def _pair(a: _Prepared, b: _Prepared, guess, cfg: MergeConfig) -> PairEvidence:
    if guess is None and not any((m.grid.data == FREE).any() for m in (a, b)):
        # Walls alone line up in many wrong places (a house's rooms repeat); the clear floor
        # that one map saw where the other has a wall is what rules them out.
        return PairEvidence(a.index, b.index, np.eye(4), 0.0, math.inf, 0.0, 0.0, 0.0, 0.0,
                            False, f"neither {a.name} nor {b.name} knows free space (no floor "
                            f"returns: 2D maps' points alone?): give one its occupancy grid, "
                            f"or known poses")
    guesses = [guess] if guess is not None else _global_guesses(a, b, cfg)
    if not guesses:
        return PairEvidence(a.index, b.index, np.eye(4), 0.0, math.inf, 0.0, 1.0, 0.0, 0.0,
                            False, "the global search found no placement")
    # Every candidate gets a coarse ICP; those whose grids do not clash are ranked by how much
    # of b lands on a, and the best few get the fine ICP and the full checks.
    tree = cKDTree(a.coarse)
    ranked = []
    for g in guesses:
        T = _icp(a.coarse, a.coarse_normals, b.coarse, g, (cfg.icp_distance * 2,))
        moved = b.coarse @ T[:3, :3].T + T[:3, 3]
        fit = float(np.mean(tree.query(moved, workers=-1)[0] < cfg.icp_distance))
        clash = _conflicts(a.grid, b.grid, T) > cfg.max_conflicts
        ranked.append((clash, -fit, len(ranked), T))
    ranked.sort(key=lambda r: r[:3])
    fine = [_evidence(a, b, _icp(a.points, a.normals, b.points, T,
                                 (cfg.icp_distance, cfg.icp_distance / 2)), cfg)
            for *_, T in ranked[:cfg.refined]]
    accepted = [e for e in fine if e.accepted]
    return max(accepted or fine, key=lambda e: (e.fitness, -e.conflicts))


def _icp(target_points, target_normals, source_points, guess, distances,
         iterations: int = 25) -> np.ndarray:
    """Point-to-plane ICP in x, y and yaw only (the robots share the floor), from `guess`, at
    each correspondence distance in turn. Solving the planar problem itself, rather than
    projecting a 6-DoF solution onto the plane, is what keeps the yaw right (about 1 degree
    better on partial maps). Targets with near-vertical normals (table tops) constrain nothing
    in the plane and are left out."""
    keep = np.abs(target_normals[:, 2]) < 0.7
    tp, tn = target_points[keep, :2], target_normals[keep, :2]
    tn = tn / np.maximum(np.linalg.norm(tn, axis=1, keepdims=True), 1e-9)
    tree = cKDTree(target_points[keep])
    src = source_points.astype(np.float64)
    x, y, yaw = guess[0, 3], guess[1, 3], math.atan2(guess[1, 0], guess[0, 0])
    for distance in distances:
        for _ in range(iterations):
            c, s = math.cos(yaw), math.sin(yaw)
            p = np.stack([c * src[:, 0] - s * src[:, 1] + x, s * src[:, 0] + c * src[:, 1] + y,
                          src[:, 2]], axis=1)
            d, idx = tree.query(p, distance_upper_bound=distance, workers=-1)
            ok = np.isfinite(d)
            if ok.sum() < 10:
                break
            n, q, m = tn[idx[ok]], p[ok, :2], tp[idx[ok]]
            r = np.einsum("ij,ij->i", n, q - m)
            # Increments applied on the left: q' = R(d_yaw) q + d_t, linearized.
            J = np.stack([n[:, 0], n[:, 1], n[:, 1] * q[:, 0] - n[:, 0] * q[:, 1]], axis=1)
            w = 1.0 / (1.0 + (r / (distance / 3)) ** 2)  # Cauchy weights against outliers
            step = np.linalg.solve((J * w[:, None]).T @ J + 1e-9 * np.eye(3), -(J.T @ (w * r)))
            dc, ds = math.cos(step[2]), math.sin(step[2])
            x, y = dc * x - ds * y + step[0], ds * x + dc * y + step[1]
            yaw += step[2]
            if np.abs(step).max() < 1e-6:
                break
    return planar_matrix(x, y, yaw)


def _evidence(a: _Prepared, b: _Prepared, T: np.ndarray, cfg: MergeConfig) -> PairEvidence:
    """How much of each map finds the other close by under T, and the grids' agreement."""
    moved = b.points @ T[:3, :3].T + T[:3, 3]
    d_ba, _ = cKDTree(a.points).query(moved, workers=-1)
    d_ab, _ = cKDTree(moved).query(a.points, workers=-1)
    close = cfg.icp_distance / 2
    # fitness: the larger share of either map's points near the other (a small map inside a
    # big one scores high); overlap: the smaller share.
    near_b, near_a = float(np.mean(d_ba < close)), float(np.mean(d_ab < close))
    fitness, overlap = max(near_a, near_b), min(near_a, near_b)
    inl = np.concatenate([d_ba[d_ba < close], d_ab[d_ab < close]])
    rmse = float(np.sqrt(np.mean(inl ** 2))) if len(inl) else math.inf
    conflicts, shared = _grid_agreement(a.grid, b.grid, T)
    constraint = _constraint(a, moved, close)
    reasons = []
    if constraint < cfg.min_constraint:
        reasons.append(f"the shared walls do not fix the position in every direction "
                       f"(weakest {constraint:.2f} < {cfg.min_constraint})")
    if shared < cfg.min_shared:
        reasons.append(f"shared area {shared:.0%} < {cfg.min_shared:.0%}")
    if fitness < cfg.min_fitness:
        reasons.append(f"fitness {fitness:.2f} < {cfg.min_fitness}")
    if rmse > cfg.max_rmse:
        reasons.append(f"inlier RMSE {rmse:.3f} m > {cfg.max_rmse}")
    if conflicts > cfg.max_conflicts:
        reasons.append(f"free/occupied conflicts {conflicts:.1%} > {cfg.max_conflicts:.0%}")
    return PairEvidence(a.index, b.index, T, fitness, rmse, overlap, conflicts, shared,
                        constraint, not reasons, "; ".join(reasons))


def _conflicts(ga: OccupancyGrid, gb: OccupancyGrid, T_a_b: np.ndarray) -> float:
    return _grid_agreement(ga, gb, T_a_b)[0]


def _constraint(a: _Prepared, moved: np.ndarray, close: float) -> float:
    """How well the matched walls pin down x and y: the smaller eigenvalue of the wall normals'
    scatter over the correspondences (0: all walls parallel, as in a corridor, where ICP can
    slide; 0.5: walls in every direction)."""
    d, idx = cKDTree(a.points).query(moved, distance_upper_bound=close, workers=-1)
    ok = np.isfinite(d)
    n = a.normals[idx[ok], :2]
    n = n[np.linalg.norm(n, axis=1) > 0.7]  # walls, not table tops
    if len(n) < 10:
        return 0.0
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    return float(np.linalg.eigvalsh(n.T @ n / len(n))[0])


def _grid_agreement(ga: OccupancyGrid, gb: OccupancyGrid, T_a_b: np.ndarray
                    ) -> tuple[float, float]:
    """(conflicts, shared) of b's grid moved into a's.

    conflicts: share of the cells both grids know where one saw a wall and the other clear
    floor (`_clear_floor`: floor within a cell of the coarser grid of a wall does not count:
    walls are a cell thick, so at a wall's edge two correct maps disagree by discretization
    alone). shared: the area both know, as a share of the smaller grid's known area - long
    walls alone can line up in a wrong place, a shared area of rooms hardly does."""
    rows, cols = np.nonzero(gb.data != UNKNOWN)
    if len(rows) == 0:
        return 0.0, 0.0
    xy = np.stack([gb.origin[0] + (cols + 0.5) * gb.resolution,
                   gb.origin[1] + (rows + 0.5) * gb.resolution], axis=1)
    moved = xy @ T_a_b[:2, :2].T + T_a_b[:2, 3]
    row, col, inside = ga.located(moved)
    row, col = row[inside].astype(np.intp), col[inside].astype(np.intp)
    va = np.full(len(rows), UNKNOWN, dtype=np.int8)
    va[inside] = ga.data[row, col]
    a_clear = np.zeros(len(rows), dtype=bool)
    # Within a cell of the coarser grid of a wall: a coarse cell's centre lies up to half its
    # diagonal off the wall it holds, which in the finer grid can be two cells out.
    margin = max(ga.resolution, gb.resolution)
    a_clear[inside] = _clear_floor(ga, margin)[row, col]
    vb = gb.data[rows, cols]
    b_clear = _clear_floor(gb, margin)[rows, cols]
    both = (va != UNKNOWN)
    if both.sum() == 0:
        return 0.0, 0.0
    clash = (a_clear & (vb == OCCUPIED)) | ((va == OCCUPIED) & b_clear)
    # Areas, not cell counts: the grids' cells may differ in size (against a cloud's, at
    # 10 cm, a nav2 map's at 5 cm had shared 3.3-3.9 times the smaller map).
    smaller = min(len(rows) * gb.resolution ** 2, ga.count_known() * ga.resolution ** 2)
    return float(clash[both].sum() / both.sum()), float(both.sum() * gb.resolution ** 2 /
                                                        smaller)


def _clear_floor(grid: OccupancyGrid, margin: float) -> np.ndarray:
    """Free cells with no occupied cell within `margin` (m, rounded up to whole cells; at
    least their 8 neighbours)."""
    k = max(1, math.ceil(margin / grid.resolution - 1e-9))
    near_wall = ndimage.binary_dilation(grid.data == OCCUPIED,
                                        structure=np.ones((2 * k + 1,) * 2, bool))
    return (grid.data == FREE) & ~near_wall


def _spanning_tree(n: int, pairs: list[PairEvidence], root: int = 0
                   ) -> tuple[list[np.ndarray | None], list[bool | None]]:
    """T_ref_input for each map, composing the accepted pairs of a maximum spanning tree (by
    fitness) grown from map `root`; pairs that kept their known poses first, so that a map any
    of them reaches keeps its own (a refined pair of better fitness had moved a map 2.7 cm off
    its known start, though its pair with map 0 had passed there). With it, whether a refined
    pair is on each map's way to the root (None: not reached)."""
    transforms: list[np.ndarray | None] = [None] * n
    refined: list[bool | None] = [None] * n
    transforms[root], refined[root] = np.eye(4), False
    accepted = sorted((p for p in pairs if p.accepted),
                      key=lambda p: (p.refined, -p.fitness, p.i, p.j))
    grown = True
    while grown:
        grown = False
        for p in accepted:
            if transforms[p.i] is not None and transforms[p.j] is None:
                transforms[p.j] = transforms[p.i] @ p.T_i_j
                refined[p.j] = refined[p.i] or p.refined
            elif transforms[p.j] is not None and transforms[p.i] is None:
                transforms[p.i] = transforms[p.j] @ np.linalg.inv(p.T_i_j)
                refined[p.i] = refined[p.j] or p.refined
            else:
                continue
            grown = True
            break  # restart: always extend by the strongest edge available (Prim's order)
    return transforms, refined


def _groups(n: int, pairs: list[PairEvidence]) -> list[tuple[list[int], list[np.ndarray]]]:
    """The maps the accepted pairs join, group by group: each group's members and their poses
    in its first member's frame (map 0's group first)."""
    groups, placed = [], set()
    for root in range(n):
        if root in placed:
            continue
        transforms, _ = _spanning_tree(n, pairs, root)
        members = [k for k, T in enumerate(transforms) if T is not None]
        placed.update(members)
        groups.append((members, [transforms[k] for k in members]))
    return groups


def _assemble(maps, prepared, transforms, pairs, refined) -> MergeResult:
    parts, robot, intensity, grids = [], [], [], []
    for k, (m, T) in enumerate(zip(maps, transforms, strict=True)):
        if T is None:
            continue
        p = np.asarray(m.points, dtype=np.float64)
        parts.append((p @ T[:3, :3].T + T[:3, 3]).astype(np.float32))
        robot.append(np.full(len(p), k, dtype=np.uint16))
        intensity.append(np.zeros(len(p), np.float32) if m.intensity is None
                         else np.asarray(m.intensity, np.float32))
        grids.append((prepared[k].grid, T))
    fields = {"intensity": np.concatenate(intensity), "robot": np.concatenate(robot)}
    placed = [m for m, T in zip(maps, transforms, strict=True) if T is not None]
    if all(m.first_seen is not None for m in placed):
        fields["first_seen"] = np.concatenate([np.asarray(m.first_seen, np.float64)
                                               for m in placed])
    return MergeResult(transforms, np.concatenate(parts), fields, merge_grids(grids), pairs,
                       refined)


def merge_grids(grids: list[tuple[OccupancyGrid, np.ndarray]], *, evidence: float = 1.0
                ) -> OccupancyGrid:
    """Combine grids (each with its T_ref_grid) in log-odds: free and occupied cells add
    -evidence and +evidence, so agreeing maps reinforce and disagreeing ones cancel, unlike a
    per-cell maximum."""
    _check_posed_grids(grids)
    res = min(g.resolution for g, _ in grids)
    if all(_on_lattice(g, T, res) for g, T in grids):
        return _merge_aligned([g for g, _ in grids], res)
    corners = []
    for g, T in grids:
        h, w = g.shape
        box = np.array([[0, 0], [w, 0], [0, h], [w, h]]) * g.resolution + g.origin
        corners.append(box @ T[:2, :2].T + T[:2, 3])
    corners = np.concatenate(corners)
    lo = np.floor(corners.min(axis=0) / res) * res
    shape = tuple((np.ceil((corners.max(axis=0) - lo) / res).astype(int) + 1)[::-1])
    log_odds = np.zeros(shape, dtype=np.float32)
    out = OccupancyGrid(np.zeros(shape, np.int8), res, (float(lo[0]), float(lo[1])))
    xs, ys = out.centers()
    gx, gy = np.meshgrid(xs, ys)
    centres = np.stack([gx.ravel(), gy.ravel()], axis=1)
    for g, T in grids:
        # Each output cell looks up the input cell under it (nearest, in the input's frame).
        back = (centres - T[:2, 3]) @ T[:2, :2]
        v = g.at(back)
        log_odds.ravel()[v == FREE] -= evidence
        log_odds.ravel()[v == OCCUPIED] += evidence
    data = np.full(shape, UNKNOWN, dtype=np.int8)
    data[log_odds < 0] = FREE
    data[log_odds > 0] = OCCUPIED
    return OccupancyGrid(data, res, out.origin)


def _check_posed_grids(grids) -> None:
    """merge_grids' argument: (grid, T) pairs, each refused with a MergeError naming it. (The
    mission merges the team's grids at every replan: the grids' cells are not scanned.)"""
    if not isinstance(grids, (list, tuple)) or not grids:
        raise MergeError("merge_grids needs a non-empty list of (OccupancyGrid, T_ref_grid) "
                         "pairs")
    for k, item in enumerate(grids):
        if not (isinstance(item, (list, tuple)) and len(item) == 2):
            raise MergeError(f"grids[{k}] must be a pair (OccupancyGrid, T_ref_grid), got "
                             f"{type(item).__name__}")
        g, T = item
        if not isinstance(g, OccupancyGrid):
            raise MergeError(f"grids[{k}]: expected an OccupancyGrid (digitize.grid), got "
                             f"{type(g).__name__}")
        if np.shape(T) != (4, 4) or not np.isfinite(T).all():
            raise MergeError(f"grids[{k}]: T_ref_grid must be a finite 4x4 matrix, got shape "
                             f"{np.shape(T)}")


def _on_lattice(g: OccupancyGrid, T: np.ndarray, res: float) -> bool:
    """Is the grid already in the output frame, on the same cells (only shifted by whole cells)?"""
    cells = np.asarray(g.origin) / res
    return (np.allclose(T, np.eye(4)) and abs(g.resolution - res) < 1e-9 and
            np.allclose(cells, np.round(cells), atol=1e-4))


def _merge_aligned(grids: list[OccupancyGrid], res: float) -> OccupancyGrid:
    """merge_grids for grids that share one lattice: add the votes by whole-cell offsets."""
    lo = np.min([np.round(np.asarray(g.origin) / res) for g in grids], axis=0).astype(np.int64)
    hi = np.max([np.round(np.asarray(g.origin) / res) + g.shape[::-1] for g in grids],
                axis=0).astype(np.int64)
    # Every vote weighs the same (merge_grids' evidence), so only their count matters: the
    # occupied votes minus the free ones, in integers.
    votes = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), dtype=np.int32)
    for g in grids:
        c, r = np.round(np.asarray(g.origin) / res).astype(np.int64) - lo
        h, w = g.shape
        view = votes[r:r + h, c:c + w]
        view += g.data == OCCUPIED
        view -= g.data == FREE
    data = np.full(votes.shape, UNKNOWN, dtype=np.int8)
    data[votes < 0] = FREE
    data[votes > 0] = OCCUPIED
    return OccupancyGrid(data, res, (float(lo[0] * res), float(lo[1] * res)))


def report(result: MergeResult, names: list[str]) -> dict:
    """The merge as plain data: per input its status, T_ref_input (row-major 4x4), whether a
    refined pair placed it and (with tracks) how many of its points lay in a teammate's
    trail, and the evidence of every pair."""
    def matrix(T):
        return [[round(float(v), 9) for v in row] for row in T]

    left_out = result.left_out or [None] * len(names)
    return {
        "reference": names[0],
        "inputs": [{"file": name, "status": "merged" if T is not None else "unmerged",
                    "T_ref_input": matrix(T) if T is not None else None, "refined": refined,
                    **({} if left is None else {"teammate_points_left_out": left})}
                   for name, T, refined, left in zip(names, result.transforms, result.refined,
                                                     left_out, strict=True)],
        "pairs": [{"files": [names[p.i], names[p.j]], "accepted": p.accepted,
                   "fitness": round(p.fitness, 4), "inlier_rmse_m": round(p.inlier_rmse, 4),
                   "overlap": round(p.overlap, 4), "conflicts": round(p.conflicts, 4),
                   "shared_area": round(p.shared, 4), "constraint": round(p.constraint, 4),
                   "reason": p.reason, "refined": p.refined,
                   "T_i_j": matrix(p.T_i_j)} for p in result.pairs],
    }
