import math
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from digitize.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from digitize.merge import MergeError, RobotMap, merge_grids, merge_maps
from digitize.trajectory import planar_matrix as planar
from sim.scene import load_scene, scene_mesh, truth_grid
from tests.helpers import HOUSE, trail_maps


@pytest.fixture(scope="module")
def house_points():
    mesh = scene_mesh(load_scene(HOUSE))
    points, _ = trimesh.sample.sample_surface(mesh, 400_000, seed=3)
    inside = (points[:, 0] > -0.1) & (points[:, 0] < 12.1) & (points[:, 1] > -0.1) & \
        (points[:, 1] < 9.1)
    return points[inside].astype(np.float32)


@pytest.fixture(scope="module")
def house_slice():
    """The house cut at a 2D LiDAR's height (15 cm): its walls and furniture as points 1 cm
    apart, as a robot with a 2D LiDAR alone maps them."""
    mesh = scene_mesh(load_scene(HOUSE))
    segments = trimesh.intersections.mesh_plane(mesh, (0, 0, 1), (0, 0, 0.15))
    points = []
    for a, b in segments:
        steps = max(int(np.linalg.norm(b - a) / 0.01), 1)
        points.append(a + np.linspace(0, 1, steps, endpoint=False)[:, None] * (b - a))
    points = np.concatenate(points)
    inside = (points[:, 0] > -0.1) & (points[:, 0] < 12.1) & (points[:, 1] > -0.1) & \
        (points[:, 1] < 9.1)
    return points[inside].astype(np.float32)


def _part(points, lo, hi, T_world_robot):
    """The points with lo <= x < hi, seen in a robot frame placed at T_world_robot."""
    part = points[(points[:, 0] >= lo) & (points[:, 0] < hi)]
    return RobotMap(((part - T_world_robot[:3, 3]) @ T_world_robot[:3, :3]).astype(np.float32))


def _error(T_est, T_true):
    d = np.linalg.inv(T_true) @ T_est
    return math.hypot(d[0, 3], d[1, 3]), abs(math.degrees(math.atan2(d[1, 0], d[0, 0])))


@pytest.mark.parametrize("yaw", [0.4, 2.5, -1.9])
def test_unknown_poses_overlapping_maps_merge_accurately(house_points, yaw):
    T_a = planar(0.5, 4.7, 0.0)
    T_b = planar(9.0, 1.0, yaw)
    a = _part(house_points, -1, 7.5, T_a)
    b = _part(house_points, 4.0, 13, T_b)
    result = merge_maps([a, b])
    assert result.merged == [True, True]
    dt, dyaw = _error(result.transforms[1], np.linalg.inv(T_a) @ T_b)
    assert dt < 0.05 and dyaw < 1.0
    pair = result.pairs[0]
    assert pair.accepted and pair.conflicts < 0.05 and pair.fitness > 0.3
    assert len(result.points) == len(a.points) + len(b.points)
    assert set(np.unique(result.fields["robot"])) == {0, 1}


def test_maps_without_overlap_are_not_merged(house_points):
    a = _part(house_points, -1, 4.0, planar(0.5, 4.7, 0.0))
    b = _part(house_points, 8.5, 13, planar(10.0, 6.0, 1.0))
    result = merge_maps([a, b])
    assert result.merged == [True, False]
    assert not result.pairs[0].accepted and result.pairs[0].reason
    assert len(result.points) == len(a.points)  # the merged cloud holds the rest


def _grid_part(grid, lo, hi, T_world_robot):
    """The grid's cells with lo <= x < hi (the rest unknown), resampled in a robot frame."""
    data = grid.data.copy()
    xs, _ = grid.centers()
    data[:, (xs < lo) | (xs >= hi)] = UNKNOWN
    return merge_grids([(OccupancyGrid(data, grid.resolution, grid.origin),
                         np.linalg.inv(T_world_robot))])


@pytest.mark.parametrize("height", [0.15, 0.0])
def test_2d_maps_with_known_poses_are_refined(house_slice, height):
    # A 2D map is one slice of points: a 3D estimate makes every normal vertical, which left
    # ICP and the check on the walls' directions nothing. At z = 0 (a LaserScan turned into a
    # cloud in the plane) it is still walls, not floor.
    points = house_slice + np.float32([0, 0, height - 0.15])
    T_a, T_b = planar(0.5, 4.7, 0.0), planar(9.0, 1.0, 2.2)
    a, b = _part(points, -1, 7.5, T_a), _part(points, 4.0, 13, T_b)
    rough = np.linalg.inv(T_a) @ T_b @ planar(0.08, -0.06, math.radians(2))
    result = merge_maps([a, b], initial=[np.eye(4), rough])
    assert result.merged == [True, True], result.pairs[0].reason
    dt, dyaw = _error(result.transforms[1], np.linalg.inv(T_a) @ T_b)
    assert dt < 0.03 and dyaw < 0.5


def test_2d_points_alone_are_not_placed_blind(house_slice):
    # Without free space no check can tell a right placement from one where walls alone line
    # up (the house's two ends look alike in a slice: this pair merged 8.5 m off).
    a = _part(house_slice, -1, 4.0, planar(0.5, 4.7, 0.0))
    b = _part(house_slice, 8.5, 13, planar(10.0, 6.0, 1.0))
    result = merge_maps([a, b])
    assert result.merged == [True, False]
    assert "neither map 0 nor map 1 knows free space" in result.pairs[0].reason


def test_a_2d_map_merges_with_a_3d_one_blind(house_points, house_slice):
    # The 3D map's clear floor is enough for the conflict check: the 2D walls must not land
    # on it. The house's two ends stay apart.
    T_a, T_b = planar(0.5, 4.7, 0.0), planar(9.0, 1.0, 2.2)
    result = merge_maps([_part(house_points, -1, 7.5, T_a), _part(house_slice, 4.0, 13, T_b)])
    assert result.merged == [True, True], result.pairs[0].reason
    dt, dyaw = _error(result.transforms[1], np.linalg.inv(T_a) @ T_b)
    assert dt < 0.05 and dyaw < 1.0
    result = merge_maps([_part(house_points, -1, 4.0, T_a),
                         _part(house_slice, 8.5, 13, planar(10.0, 6.0, 1.0))])
    assert result.merged == [True, False]


def test_2d_maps_with_their_grids_merge_and_refuse_blind(house_slice):
    grid = truth_grid(load_scene(HOUSE))
    T_a, T_b = planar(0.5, 4.7, 0.0), planar(9.0, 1.0, 2.2)
    a = RobotMap(_part(house_slice, -1, 7.5, T_a).points, grid=_grid_part(grid, -1, 7.5, T_a))
    b = RobotMap(_part(house_slice, 4.0, 13, T_b).points, grid=_grid_part(grid, 4.0, 13, T_b))
    result = merge_maps([a, b])
    assert result.merged == [True, True], result.pairs[0].reason
    dt, dyaw = _error(result.transforms[1], np.linalg.inv(T_a) @ T_b)
    assert dt < 0.05 and dyaw < 1.0
    # The two ends of the house, which their points alone matched wrongly, with their grids.
    T_c = planar(10.0, 6.0, 1.0)
    a = RobotMap(_part(house_slice, -1, 4.0, T_a).points, grid=_grid_part(grid, -1, 4.0, T_a))
    c = RobotMap(_part(house_slice, 8.5, 13, T_c).points, grid=_grid_part(grid, 8.5, 13, T_c))
    result = merge_maps([a, c])
    assert result.merged == [True, False]


def test_an_occupancy_grid_alone_is_a_2d_map():
    grid = truth_grid(load_scene(HOUSE))
    T_a, T_b = planar(0.5, 4.7, 0.0), planar(9.0, 1.0, 2.2)
    a = RobotMap.from_grid(_grid_part(grid, -1, 7.5, T_a))
    b = RobotMap.from_grid(_grid_part(grid, 4.0, 13, T_b))
    assert a.grid is not None and np.all(a.points[:, 2] == 0)
    result = merge_maps([a, b])
    assert result.merged == [True, True], result.pairs[0].reason
    dt, dyaw = _error(result.transforms[1], np.linalg.inv(T_a) @ T_b)
    assert dt < 0.05 and dyaw < 1.0


def test_a_2d_lidar_cloud_and_an_occupancy_grid_of_the_same_walls_merge():
    # A 2D LiDAR's cloud lies at its height (15 cm), a grid's walls at z = 0: matched each at
    # its own height, no point of the one had any of the other near it (fitness 0), and
    # the cloud's grid, in 10 cm cells, put its walls on the 5 cm grid's floor beside them.
    walls = [((0, 0), (4, 0)), ((4, 0), (4, 3)), ((4, 3), (2, 3)), ((2, 3), (2, 2)),
             ((2, 2), (0, 2)), ((0, 2), (0, 0))]                       # an L-shaped room
    ring = np.concatenate([np.linspace(a, b, int(np.hypot(*np.subtract(b, a)) / 0.01))
                           for a, b in walls])
    cloud = RobotMap(np.column_stack([ring, np.full(len(ring), 0.15)]).astype(np.float32))
    res, origin = 0.05, (-0.5, -0.5)
    data = np.full((80, 110), UNKNOWN, np.int8)
    xs = origin[0] + (np.arange(110) + 0.5) * res
    ys = origin[1] + (np.arange(80) + 0.5) * res
    x, y = np.meshgrid(xs, ys)
    data[((x > 0) & (x < 4) & (y > 0) & (y < 2)) | ((x > 2) & (x < 4) & (y > 0) & (y < 3))] = FREE
    grid = OccupancyGrid(data, res, origin)
    cells = grid.cell_of(ring)
    data[cells[:, 0], cells[:, 1]] = OCCUPIED
    result = merge_maps([cloud, RobotMap.from_grid(grid)], initial=[np.eye(4)] * 2,
                        keep_initial=True)
    assert result.merged == [True, True], result.pairs[0].reason
    assert result.refined == [False, False] and result.pairs[0].fitness > 0.8
    assert result.pairs[0].shared <= 1.0   # of areas: the two grids' cells differ in size


def test_known_poses_are_refined(house_points):
    T_a, T_b = planar(0.5, 4.7, 0.0), planar(9.0, 1.0, 2.0)
    a = _part(house_points, -1, 7.5, T_a)
    b = _part(house_points, 4.0, 13, T_b)
    rough = planar(*(np.array([9.0, 1.0, 2.0]) + [0.08, -0.06, math.radians(2)]))
    result = merge_maps([a, b], initial=[T_a, rough])
    dt, dyaw = _error(result.transforms[1], np.linalg.inv(T_a) @ T_b)
    assert result.merged == [True, True] and dt < 0.03 and dyaw < 0.5


def test_known_poses_that_pass_every_check_are_kept_when_asked(house_points):
    T_a, T_b = planar(0.5, 4.7, 0.0), planar(9.0, 1.0, 2.0)
    a = _part(house_points, -1, 7.5, T_a)
    b = _part(house_points, 4.0, 13, T_b)
    exact = merge_maps([a, b], initial=[T_a, T_b], keep_initial=True)
    assert np.allclose(exact.transforms[1], np.linalg.inv(T_a) @ T_b, atol=1e-12)
    assert exact.pairs[0].accepted and not exact.pairs[0].refined
    assert exact.refined == [False, False]
    # Refined, the same maps land a little off the exact poses; the rough ones fail the
    # checks where they are, and are refined.
    moved = merge_maps([a, b], initial=[T_a, T_b])
    assert moved.refined == [False, True]
    assert moved.pairs[0].refined and not np.allclose(moved.transforms[1], exact.transforms[1],
                                                      atol=1e-6)
    rough = planar(*(np.array([9.0, 1.0, 2.0]) + [0.08, -0.06, math.radians(2)]))
    result = merge_maps([a, b], initial=[T_a, rough], keep_initial=True)
    dt, dyaw = _error(result.transforms[1], np.linalg.inv(T_a) @ T_b)
    assert result.pairs[0].refined and result.refined == [False, True]
    assert dt < 0.03 and dyaw < 0.5


def test_maps_that_kept_their_known_poses_join_by_those_pairs_first():
    """With keep_initial, a map that any confirmed pair reaches keeps its known pose, though a
    refined pair to it fits a little better (in a mission of three robots alone, that pair's
    2.7 cm had moved robot 1 off its true start)."""
    from digitize.merge import PairEvidence, _spanning_tree

    def pair(i, j, T, fitness, refined):
        return PairEvidence(i, j, T, fitness, 0.03, 0.8, 0.01, 0.9, 0.4, True, refined=refined)

    off = planar(0.015, -0.022, math.radians(0.37))
    pairs = [pair(0, 1, np.eye(4), 0.926, False), pair(0, 2, np.eye(4), 0.953, False),
             pair(1, 2, off, 0.941, True)]
    transforms, refined = _spanning_tree(3, pairs)
    assert all(np.array_equal(T, np.eye(4)) for T in transforms)
    assert refined == [False, False, False]
    # Unconfirmed, the strongest pairs make the tree, as before.
    unconfirmed = [replace(p, refined=True) for p in pairs]
    transforms, refined = _spanning_tree(3, unconfirmed)
    assert np.allclose(transforms[1], np.linalg.inv(off)) and refined == [False, True, True]
    # A map reached through a refined pair was refined, though its own pair kept the poses.
    transforms, refined = _spanning_tree(3, [pairs[0], pairs[2]])
    assert refined == [False, False, True]
    _, refined = _spanning_tree(3, [pairs[0]])
    assert refined == [False, False, None]


def test_three_maps_join_through_the_middle_one(house_points):
    T = [planar(0.5, 4.7, 0.0), planar(6.0, 4.7, 1.2), planar(11.0, 4.7, -2.0)]
    maps = [_part(house_points, -1, 5.0, T[0]), _part(house_points, 3.0, 9.0, T[1]),
            _part(house_points, 7.5, 13, T[2])]
    result = merge_maps(maps)
    assert result.merged == [True, True, True]
    for k in (1, 2):
        dt, dyaw = _error(result.transforms[k], np.linalg.inv(T[0]) @ T[k])
        assert dt < 0.05 and dyaw < 1.0, k


def test_a_teammate_s_trail_is_left_out_by_its_own_track(house_points):
    """With each robot's track, what lay in a teammate's body when first seen is left out
    before the checks, and nothing else goes. A trail 2.4 m long kept the maps apart at their
    known poses (free/occupied conflicts 2.5 %), and misled the search without them; placed
    first by what stands higher than a body, they merge."""
    from digitize.trails import Body

    body = Body(radius=0.2, top=0.25)
    maps, tracks, T_a, T_b, trail = trail_maps(house_points)
    refused = merge_maps(maps, initial=[T_a, T_b])
    assert refused.merged == [True, False] and "conflicts" in refused.pairs[0].reason
    assert merge_maps(maps).merged == [True, False]
    for initial in ([T_a, T_b], None):
        result = merge_maps(maps, initial=initial, tracks=tracks, body=body)
        assert result.merged == [True, True] and result.left_out == [trail, 0]
        assert len(result.points) == len(maps[0].points) + len(maps[1].points) - trail
        dt, dyaw = _error(result.transforms[1], np.linalg.inv(T_a) @ T_b)
        assert dt < 0.05 and dyaw < 1.0
        assert result.pairs[0].conflicts < 0.01

    for tracks_, body_, what in ((tracks[:1], body, "1 entries for 2 maps"),
                                 (tracks, None, "tracks go with a body"),
                                 ([tracks[0], "b.tum"], body, "map 1: its track must be")):
        with pytest.raises(MergeError, match=what):
            merge_maps(maps, tracks=tracks_, body=body_)
    with pytest.raises(MergeError, match="map 1: tracks need each map's first_seen"):
        merge_maps([maps[0], RobotMap(maps[1].points)], tracks=tracks, body=body)


def test_bad_maps_are_refused():
    good = RobotMap(np.random.default_rng(0).uniform(0, 3, (5000, 3)).astype(np.float32))
    with pytest.raises(MergeError, match="at least two"):
        merge_maps([good])
    with pytest.raises(MergeError, match="map 1: points hold NaN"):
        merge_maps([good, RobotMap(np.full((10, 3), np.nan, np.float32))])
    with pytest.raises(MergeError, match="too few"):
        merge_maps([good, RobotMap(np.zeros((1, 3), np.float32))])
    with pytest.raises(MergeError, match=r"\(N, 3\)"):
        merge_maps([good, RobotMap(np.zeros((10, 2), np.float32))])
    # Each of these had gone through: a short intensity to a merged cloud whose fields no
    # longer matched its points, the others to an AttributeError, IndexError or ValueError.
    with pytest.raises(MergeError, match=r"map 1: intensity must be \(5000,\)"):
        merge_maps([good, RobotMap(good.points, intensity=np.zeros(5))])
    with pytest.raises(MergeError, match="map 0: grid must be an OccupancyGrid"):
        merge_maps([RobotMap(good.points, grid=np.zeros((10, 10))), good])
    with pytest.raises(MergeError, match="names has 1 entries for 2 maps"):
        merge_maps([good, good], names=["a"])
    with pytest.raises(MergeError, match=r"initial\[0\]: expected a finite \(4, 4\) pose"):
        merge_maps([good, good], initial=[np.eye(3), np.eye(4)])
    with pytest.raises(MergeError, match=r"initial\[1\]: .* with NaN/inf"):
        merge_maps([good, good], initial=[np.eye(4), np.full((4, 4), np.nan)])
    # A scaled or mirrored matrix is no pose (it went through, and the maps were merged).
    for T in (np.diag([2.0, 2.0, 2.0, 1.0]), np.diag([1.0, -1.0, 1.0, 1.0]), np.eye(4) * 2):
        with pytest.raises(MergeError, match=r"initial\[1\]: not a rigid pose"):
            merge_maps([good, good], initial=[np.eye(4), T])
    # A grid in percent (a SLAM node's) had made a map with no walls: "too few points".
    percent = OccupancyGrid(np.full((50, 50), 37, np.int8), 0.05, (0.0, 0.0))
    with pytest.raises(MergeError, match="map 1: grid values must be -1.*allocation.trinary"):
        merge_maps([good, RobotMap.from_grid(percent)])
    # A bare array for a map, or a file name for its points, had raised AttributeError and
    # numpy's ValueError.
    with pytest.raises(MergeError, match=r"map 1: expected a RobotMap \(RobotMap\(points\)"):
        merge_maps([good, good.points])
    with pytest.raises(MergeError, match="map 1: points must be an .N, 3. array of numbers"):
        merge_maps([good, RobotMap("scan.pcd")])


def test_grids_combine_in_log_odds_not_by_maximum():
    one = OccupancyGrid(np.array([[FREE, OCCUPIED, UNKNOWN]], np.int8), 1.0, (0, 0))
    two = OccupancyGrid(np.array([[FREE, FREE, OCCUPIED]], np.int8), 1.0, (0, 0))
    three = OccupancyGrid(np.array([[UNKNOWN, FREE, UNKNOWN]], np.int8), 1.0, (0, 0))
    merged = merge_grids([(one, np.eye(4)), (two, np.eye(4)), (three, np.eye(4))])
    (r, c), = merged.cell_of(np.array([[1.5, 0.5]]))
    assert merged.data[r, c] == FREE  # two "free" outweigh one "occupied"
    (r, c), = merged.cell_of(np.array([[2.5, 0.5]]))
    assert merged.data[r, c] == OCCUPIED


def test_grids_of_the_wrong_kind_are_refused():
    grid = OccupancyGrid(np.zeros((4, 4), np.int8), 0.1, (0, 0))
    # Each used to fail deep inside: 'cannot unpack', 'min() arg is an empty sequence', numpy's
    # broadcast error, "'numpy.ndarray' object has no attribute 'resolution'".
    for grids, message in (([grid, grid], r"grids\[0\] must be a pair"),
                           ([], "non-empty list"),
                           ([(grid, np.eye(4)), (grid, np.eye(3))], r"grids\[1\]: T_ref_grid"),
                           ([(grid.data, np.eye(4))], r"grids\[0\]: expected an OccupancyGrid")):
        with pytest.raises(MergeError, match=message):
            merge_grids(grids)
