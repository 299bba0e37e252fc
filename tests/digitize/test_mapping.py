import numpy as np
import pytest

from digitize.frames import SENSOR_2D, SENSOR_3D, BaseFrame
from digitize.grid import FREE, OCCUPIED, UNKNOWN
from digitize.mapping import RobotMapper, _first_of_each


@pytest.mark.parametrize("span", [2, 1 << 40, 1 << 62])   # the last does not pack: np.unique
@pytest.mark.parametrize("n", [0, 1, 7, 16_000])
def test_each_keys_first_index_is_numpys(n, span):
    """The rays a frame traces (one per distinct end cell and kind) are those np.unique's
    first occurrences give, in the same order: the same grid."""
    key = np.random.default_rng(n).integers(-span, span, n)
    assert np.array_equal(_first_of_each(key), np.unique(key, return_index=True)[1])


def _room_frame(t: float, *, body: bool) -> BaseFrame:
    """A robot standing at the origin, its 2D LiDAR at 0.15 m, looking at a wall at x = 2:
    with `body`, a teammate's body (x 1-1.3, |y| < 0.15, 0.2 m high) stands in the way. Also,
    always there, a low box (0.1 m high) and a table's top (at 0.3 m) the 2D LiDAR sees under
    or over. 3D returns are laid on each surface, 2D returns where the rays end."""
    bearing = np.radians(np.linspace(-50, 50, 400))
    x = np.full(len(bearing), 2.0)
    if body:
        x = np.where(np.abs(np.tan(bearing)) <= 0.15, 1.0, x)
    flat = np.column_stack([x, x * np.tan(bearing), np.full(len(x), 0.15)])
    g = np.linspace(0, 1, 12)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    surfaces = [np.column_stack([np.full(len(u), 1.99), -1 + 2 * u, 0.05 + 0.45 * v]),    # wall
                np.column_stack([1.4 + 0.2 * u, 0.5 + 0.2 * v, np.full(len(u), 0.1)]),  # low box
                np.column_stack([1.4 + 0.3 * u, -0.8 + 0.3 * v, np.full(len(u), 0.3)])]  # table
    if body:
        surfaces += [np.column_stack([np.full(len(u), 1.0), -0.15 + 0.3 * u, 0.05 + 0.15 * v]),
                     np.column_stack([1 + 0.3 * u, -0.15 + 0.3 * v, np.full(len(u), 0.2)])]
    solid = np.concatenate(surfaces)
    points = np.concatenate([flat, solid])
    sensor = np.r_[np.full(len(flat), SENSOR_2D), np.full(len(solid), SENSOR_3D)].astype(np.uint8)
    origin = np.where(sensor[:, None] == SENSOR_2D, [0.0, 0.0, 0.15], [0.0, 0.0, 0.25])
    return BaseFrame(stamp=t, period=0.1, points=points, times=np.full(len(points), t),
                     intensity=np.ones(len(points), np.float32), sensor=sensor, origin=origin)


def _in_box(points, lo, hi) -> np.ndarray:
    return np.all((points >= np.array(lo) - 0.02) & (points <= np.array(hi) + 0.02), axis=1)


BODY = ([0.98, -0.15, 0.05], [1.3, 0.15, 0.2])   # the teammate's body of `_room_frame`
FRONT = np.array([[1.02, 0.0], [1.02, 0.1], [1.02, -0.1]])   # its face's cells


@pytest.mark.parametrize("plane", [True, False])
def test_the_static_cloud_leaves_out_a_body_that_drove_away(plane):
    """A teammate's body seen for 2 s, then gone: the 2D LiDAR sees through where it stood, so
    the static cloud leaves it out, its top with it; the wall, and what stands lower or higher
    than the 2D LiDAR where it sees through (a low box, a table's top), stay. Without the
    plane grid, the whole cloud."""
    mapper = RobotMapper(plane=plane)
    for i in range(40):
        frame = _room_frame(0.1 * i, body=i < 20)
        mapper.integrate(frame, np.eye(4), frame.points)
    raw, _ = mapper.cloud.cloud()
    points, fields = mapper.static_cloud()
    assert _in_box(raw, *BODY).sum() > 50
    if not plane:
        assert len(points) == len(raw)
        return
    assert _in_box(points, *BODY).sum() == 0
    for lo, hi in (([1.99, -1, 0.05], [1.99, 1, 0.5]), ([1.4, 0.5, 0.1], [1.6, 0.7, 0.1]),
                   ([1.4, -0.8, 0.3], [1.7, -0.5, 0.3])):
        assert _in_box(points, lo, hi).sum() == _in_box(raw, lo, hi).sum() > 50
    assert len(points) == len(raw) - _in_box(raw, *BODY).sum()
    assert all(len(f) == len(points) for f in fields.values())


def test_the_plane_grid_frees_where_a_body_stood_long_after_a_few_sweeps_through_it():
    """A teammate stood in view for 4 s, then drove off: five sweeps of the 2D LiDAR through
    where it stood free its cells in the plane grid, which says only what moved away; the grid
    the robots plan on, which weighs the past more, holds them still (it takes eleven)."""
    mapper = RobotMapper(plane=True)

    def sweeps(n, body):
        for _ in range(n):
            frame = _room_frame(0.1 * len(mapper.trajectory()), body=body)
            mapper.integrate(frame, np.eye(4), frame.points)

    sweeps(40, True)
    assert (mapper.plane.to_grid().at(FRONT) == OCCUPIED).all()
    sweeps(5, False)
    assert (mapper.plane.to_grid().at(FRONT) == FREE).all()
    assert (mapper.grid.to_grid().at(FRONT) == OCCUPIED).all()
    sweeps(6, False)
    assert (mapper.grid.to_grid().at(FRONT) == FREE).all()


def test_a_trail_the_grid_still_holds_goes_once_the_2d_lidar_sees_through_it():
    """Five sweeps after a teammate left, the plane grid holds where it stood free, and the
    grid the robots plan on holds it occupied on its hysteresis alone: the static cloud leaves
    the body out. (What lies near a cell that grid holds occupied stays only while the cell is
    still hit: kept round every such cell, the trail stayed as long as the grid held it.)"""
    mapper = RobotMapper(plane=True)
    for i in range(45):
        frame = _room_frame(0.1 * i, body=i < 40)
        mapper.integrate(frame, np.eye(4), frame.points)
    assert (mapper.grid.to_grid().at(FRONT) == OCCUPIED).all()
    raw, _ = mapper.cloud.cloud()
    points, _ = mapper.static_cloud()
    assert _in_box(raw, *BODY).sum() > 50
    assert _in_box(points, *BODY).sum() == 0
    assert len(points) == len(raw) - _in_box(raw, *BODY).sum()


def test_a_mapper_of_2d_scans_alone_sees_through_with_its_own_grid():
    """The fast fidelity maps 2D scans alone: its grid is the plane grid, and the body's
    returns go as they do at the full fidelity."""
    mapper = RobotMapper()
    for i in range(40):
        frame = _room_frame(0.1 * i, body=i < 20)
        flat = np.flatnonzero(frame.sensor == SENSOR_2D)
        frame = BaseFrame(frame.stamp, frame.period, frame.points[flat], frame.times[flat],
                          frame.intensity[flat], frame.sensor[flat], frame.origin[flat])
        mapper.integrate(frame, np.eye(4), frame.points)
    raw, _ = mapper.cloud.cloud()
    points, _ = mapper.static_cloud()
    assert _in_box(raw, *BODY).sum() > 5
    assert _in_box(points, *BODY).sum() == 0
    assert len(points) == len(raw) - _in_box(raw, *BODY).sum()


def test_what_the_grid_holds_as_an_obstacle_stays_where_the_plane_lost_it():
    """A wall the 2D LiDAR saw only at a slant can fade from the plane grid; the grid, which
    the 3D returns hold too, keeps it, and so does the static cloud."""
    mapper = RobotMapper(plane=True)
    for i in range(40):
        frame = _room_frame(0.1 * i, body=i < 20)
        mapper.integrate(frame, np.eye(4), frame.points)
    y = np.linspace(-1.2, 1.2, 200)
    for _ in range(20):   # the wall faded from the plane grid alone
        mapper.plane.update(np.column_stack([np.zeros_like(y), y]),
                            np.column_stack([np.full_like(y, 2.6), y]), hits=np.zeros(200, bool))
    raw, _ = mapper.cloud.cloud()
    points, _ = mapper.static_cloud()
    wall = ([1.99, -1, 0.05], [1.99, 1, 0.5])
    assert _in_box(points, *wall).sum() == _in_box(raw, *wall).sum() > 50
    assert _in_box(points, *BODY).sum() == 0


def _over_a_victim(t: float) -> BaseFrame:
    """3D returns only, from 0.25 m: a victim lying across the way (x 1-1.4, 0.2 m high, its
    top seen), a wall behind it at x = 2 (0.3-0.5 m high: every ray to it passes over the victim
    and the floor between, higher than the 2D LiDAR's 0.15 m) and the floor before the victim
    (x 0.5-0.9, its rays below 0.15 m from x = 0.2 on)."""
    g = np.linspace(0, 1, 12)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    points = np.concatenate([
        np.column_stack([1.0 + 0.4 * u, -0.3 + 0.6 * v, np.full(len(u), 0.2)]),   # its top
        np.column_stack([np.full(len(u), 2.0), -0.3 + 0.6 * u, 0.3 + 0.2 * v]),   # the wall
        np.column_stack([0.5 + 0.4 * u, -0.3 + 0.6 * v, np.full(len(u), 0.0)])])  # floor
    n = len(points)
    return BaseFrame(stamp=t, period=0.1, points=points, times=np.full(n, t),
                     intensity=np.ones(n, np.float32), sensor=np.full(n, SENSOR_3D, np.uint8),
                     origin=np.tile([0.0, 0.0, 0.25], (n, 1)))


def _mapped_over_a_victim(**options) -> np.ndarray:
    """The grid's values at the victim, the wall, the floor before and between them."""
    mapper = RobotMapper(**options)
    for i in range(20):
        frame = _over_a_victim(0.1 * i)
        mapper.integrate(frame, np.eye(4), frame.points)
    return mapper.grid.to_grid().at(np.array([[1.22, 0.0], [2.02, 0.0], [0.7, 0.0],
                                              [1.7, 0.0]]))


def test_a_3d_ray_clears_only_where_it_passes_lower_than_the_2d_lidar():
    """What a 3D ray passed over higher than the 2D LiDAR is not known to be clear: rays over
    a victim to a wall (and to the floor beyond) had called its cells free, and the mission's
    map showed victims lying there as clear floor."""
    victim, wall, before, between = _mapped_over_a_victim()
    assert victim == OCCUPIED and wall == OCCUPIED and before == FREE
    assert between == UNKNOWN
    # With the height above every ray, they clear all the way, as before.
    assert _mapped_over_a_victim(free_below=1.0)[3] == FREE


def test_the_part_of_a_3d_ray_that_clears_is_its_end_below_the_2d_lidar():
    mapper = RobotMapper(free_below=0.15)
    origins = np.array([[0, 0, 0.25], [0, 0, 0.25], [0, 0, 0.1], [0, 0, 0.1], [0, 0, 0.25]])
    ends = np.array([[2, 0, 0.0], [2, 0, 0.4], [2, 0, 0.0], [2, 0, 0.3], [2, 0, 0.15]])
    starts = mapper._low_part(origins.astype(float), ends.astype(float))
    # Down to the floor from 0.25 m: from 0.15 m on, 40 % of the way. Up to a wall: nothing.
    # From a sensor below 0.15 m: all of a ray that stays low, none of one that rises past it.
    assert np.allclose(starts[:, 0], [0.8, 2.0, 0.0, 2.0, 2.0])
