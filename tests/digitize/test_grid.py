import numpy as np
import pytest
import yaml

from digitize.grid import FREE, OCCUPIED, UNKNOWN, LogOddsGrid, OccupancyGrid


def _box_scan(grid, center=(2.0, 1.5), n=720, times=3):
    """Rays from `center` to the walls of a 4 m x 3 m room (faces at 0.05 / 3.95 / 2.95)."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (3.95 - center[0]) / c, (0.05 - center[0]) / c)
        ty = np.where(s > 0, (2.95 - center[1]) / s, (0.05 - center[1]) / s)
    r = np.minimum(np.abs(tx), np.abs(ty)) + 0.01  # just inside the wall
    ends = np.stack([center[0] + r * c, center[1] + r * s], axis=1)
    for _ in range(times):
        grid.update(np.tile(center, (n, 1)), ends)


def _value(occ, x, y):
    (r, c), = occ.cell_of(np.array([[x, y]]))
    return occ.data[r, c]


def test_box_room_cells_are_free_inside_occupied_on_walls_unknown_outside():
    grid = LogOddsGrid(resolution=0.05)
    _box_scan(grid)
    occ = grid.to_grid()
    for x, y in [(1.0, 1.0), (3.5, 2.5), (2.0, 0.3), (0.3, 1.5)]:
        assert _value(occ, x, y) == FREE, (x, y)
    for x, y in [(3.97, 1.5), (0.03, 1.0), (2.0, 2.97), (1.0, 0.03)]:
        assert _value(occ, x, y) == OCCUPIED, (x, y)
    for x, y in [(4.5, 1.5), (-0.5, -0.5)]:
        assert _value(occ, x, y) == UNKNOWN, (x, y)
    assert (occ.data == FREE).sum() * 0.05 ** 2 > 0.9 * 3.8 * 2.8


def test_one_look_is_not_certainty_and_the_grid_grows():
    grid = LogOddsGrid(resolution=0.05, hit=0.4, miss=-0.3)
    grid.update(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]))
    assert (grid.to_grid().data == OCCUPIED).sum() == 0  # 0.4 < the 0.6 threshold
    grid.update(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]))
    assert (grid.to_grid().data == OCCUPIED).sum() == 1
    shape = grid.log_odds.shape
    grid.update(np.array([[0.0, 0.0]]), np.array([[30.0, -25.0]]))
    assert grid.log_odds.shape[0] > shape[0] and grid.log_odds.shape[1] > shape[1]
    assert (grid.to_grid().data == OCCUPIED).sum() == 1  # the old evidence moved with it


def test_misses_free_the_ray_but_not_its_end():
    grid = LogOddsGrid(resolution=0.1)
    for _ in range(3):
        grid.update(np.array([[0.0, 0.0]]), np.array([[2.0, 0.0]]), hits=np.array([False]))
    occ = grid.to_grid()
    assert _value(occ, 1.0, 0.05) == FREE and (occ.data == OCCUPIED).sum() == 0


def test_a_cell_on_an_obstacles_face_stays_known_when_rays_graze_it():
    """Hit once, then passed through by a ray, a face cell is between the thresholds: it stays
    occupied (it was a frontier's unknown cell, flickering with every scan, before). Enough
    misses free it, and a free cell hit once stays free until it is likely occupied."""
    grid = LogOddsGrid(resolution=0.1)
    origin = np.array([[0.05, 0.05]])
    face, beyond = np.array([[1.05, 0.05]]), np.array([[2.05, 0.05]])
    grid.update(origin, face)                                 # hit: 0.85, occupied
    grid.update(origin, beyond, hits=np.array([False]))       # grazed: 0.45
    assert _value(grid.to_grid(), 1.05, 0.05) == OCCUPIED
    for _ in range(3):                                        # -0.75: free
        grid.update(origin, beyond, hits=np.array([False]))
    assert _value(grid.to_grid(), 1.05, 0.05) == FREE
    grid.update(origin, face)                                 # 0.1: still free
    assert _value(grid.to_grid(), 1.05, 0.05) == FREE
    grid.update(origin, face)                                 # 0.95: occupied
    assert _value(grid.to_grid(), 1.05, 0.05) == OCCUPIED
    grid.update(origin, np.array([[30.0, 0.05]]), hits=np.array([False]))   # 0.55; it grows
    assert _value(grid.to_grid(), 1.05, 0.05) == OCCUPIED    # the values moved with the grid
    assert _value(grid.to_grid(), 0.55, 0.05) == FREE


def test_evidence_counts_once_per_update_and_stays_within_the_clamp():
    grid = LogOddsGrid(resolution=0.1, hit=0.85, miss=-0.4, clamp=(-2.0, 3.5))
    origins, ends = np.zeros((5, 2)), np.tile([[1.0, 0.0]], (5, 1))  # five rays, same cells
    grid.update(origins, ends)
    assert grid.log_odds.max() == pytest.approx(0.85) and grid.log_odds.min() == \
        pytest.approx(-0.4)
    for _ in range(10):
        grid.update(origins, ends)
    assert grid.log_odds.max() == pytest.approx(3.5) and grid.log_odds.min() == \
        pytest.approx(-2.0)
    assert np.count_nonzero(grid.log_odds) == 11  # ten free cells and the end, nothing else
    with pytest.raises(ValueError, match="clamp"):
        LogOddsGrid(clamp=(0.5, 3.5))


def test_save_writes_a_nav2_map(tmp_path):
    grid = LogOddsGrid(resolution=0.05)
    _box_scan(grid)
    occ = grid.to_grid()
    pgm, meta = occ.save(tmp_path)
    info = yaml.safe_load(meta.read_text())
    assert info["image"] == "map.pgm" and info["resolution"] == 0.05 and info["mode"] == "trinary"
    assert info["origin"][:2] == list(occ.origin)
    raw = pgm.read_bytes()
    header = raw.split(b"\n", 3)
    assert header[0] == b"P5" and header[1] == f"{occ.shape[1]} {occ.shape[0]}".encode()
    image = np.frombuffer(header[3], np.uint8).reshape(occ.shape)
    # The image's top row is the map's top (largest y).
    assert np.array_equal(image[::-1] == 0, occ.data == OCCUPIED)
    assert np.array_equal(image[::-1] == 254, occ.data == FREE)


def test_a_saved_map_origin_reads_as_written_by_hand(tmp_path):
    # A grid's origin is summed from cells and carries the sum's last bits; its map.yaml (which
    # a scene may name, and people read) does not.
    origin = (-8.0 + 149 * 0.05, -0.05 * 8)            # -0.5499999999999998, -0.4
    OccupancyGrid(np.full((4, 5), FREE, np.int8), 0.05, origin).save(tmp_path)
    assert "origin:\n- -0.55\n- -0.4\n" in (tmp_path / "map.yaml").read_text()


def test_a_saved_map_loads_back_cell_for_cell_with_unknown_kept_unknown(tmp_path):
    from digitize.errors import MapFileError
    from digitize.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

    rng = np.random.default_rng(0)
    data = rng.choice(np.array([UNKNOWN, FREE, OCCUPIED], np.int8), size=(37, 53))
    grid = OccupancyGrid(data, 0.05, (-1.25, 3.5))
    grid.save(tmp_path)
    back = OccupancyGrid.load(tmp_path / "map.yaml")
    assert np.array_equal(back.data, data)
    assert back.resolution == 0.05 and back.origin == (-1.25, 3.5)
    (tmp_path / "map.pgm").write_bytes(b"P5\n")
    with pytest.raises(MapFileError, match="map.yaml: image 'map.pgm' cannot be read"):
        OccupancyGrid.load(tmp_path / "map.yaml")


def test_known_cells_are_those_to_grid_calls_free_or_occupied():
    grid = LogOddsGrid(resolution=0.1)
    rng = np.random.default_rng(0)
    origins = np.zeros((200, 2))
    ends = rng.uniform(-3, 3, (200, 2))
    grid.update(origins, ends, hits=rng.random(200) < 0.5)
    grid.update(origins[:50], ends[:50])          # some cells seen twice: more certain
    data = grid.to_grid().data.reshape(-1)
    flat = np.arange(data.size)
    assert np.array_equal(grid.known(flat), data != UNKNOWN)
    assert grid.known(flat).any() and not grid.known(flat).all()


def test_the_count_of_known_cells_follows_every_update_and_growth():
    # Kept as cells settle, not counted afresh: hits that end in the same cell, rays seen
    # again, and the grid growing to the side must all leave it what a count of the grid says.
    grid = LogOddsGrid(resolution=0.1, chunk=2.0)
    rng = np.random.default_rng(1)
    for k in range(6):
        origins = rng.uniform(-1, 1, (150, 2)) + k
        ends = np.repeat(rng.uniform(-4, 4, (50, 2)) + 2 * k, 3, axis=0)   # each end thrice
        grid.update(origins, ends, hits=rng.random(150) < 0.7)
        assert grid.count_known() == np.count_nonzero(grid.to_grid().data != UNKNOWN) > 0


def test_a_grid_reads_its_value_at_world_points_and_unknown_off_it():
    from digitize.grid import OccupancyGrid

    data = np.array([[FREE, OCCUPIED], [UNKNOWN, FREE]], np.int8)
    grid = OccupancyGrid(data, 0.5, (1.0, 2.0))
    xy = [(1.2, 2.2), (1.7, 2.2), (1.2, 2.7), (1.7, 2.9), (0.9, 2.2), (2.1, 2.2), (1.2, 3.1),
          (np.nan, 2.2), (1e300, 2.2), (1.2, -1e300)]
    assert grid.at(xy).tolist() == [FREE, OCCUPIED, UNKNOWN, FREE] + [UNKNOWN] * 6


def test_a_grid_crops_to_its_known_cells_with_a_margin_kept_within_its_bounds():
    from digitize.grid import OccupancyGrid

    data = np.full((10, 12), UNKNOWN, np.int8)
    data[2:4, 5:9] = FREE
    data[3, 8] = OCCUPIED
    grid = OccupancyGrid(data, 0.1, (1.0, 2.0))
    tight = grid.cropped()
    assert tight.shape == (2, 4) and tight.origin == pytest.approx((1.5, 2.2))
    assert (tight.data == data[2:4, 5:9]).all()
    wide = grid.cropped(margin=3)       # 3 cells each way, but only 2 rows lie below the box
    assert wide.shape == (7, 10) and wide.origin == pytest.approx((1.2, 2.0))
    # The same world point reads the same value in all three.
    xy = [(1.85, 2.35), (1.55, 2.25), (1.45, 2.25)]
    assert grid.at(xy).tolist() == tight.at(xy).tolist() == wide.at(xy).tolist() == \
        [OCCUPIED, FREE, UNKNOWN]
    # Cropping drops unknown cells only (a map's growth is counted on either).
    assert grid.count_known() == tight.count_known() == wide.count_known() == 8
    nothing = OccupancyGrid(np.full((3, 3), UNKNOWN, np.int8), 0.1, (0.0, 0.0))
    assert nothing.cropped(margin=2) is nothing and nothing.count_known() == 0


def test_the_cells_around_a_point_are_every_cell_within_reach_each_with_its_distance():
    grid = OccupancyGrid(np.zeros((40, 60), np.int8), 0.05, (-1.0, -0.5))
    xs, ys = grid.centers()
    gx, gy = np.meshgrid(xs, ys)
    every = np.hypot(gx - 0.31, gy - 0.02)
    window, distance = grid.around((0.31, 0.02), 0.2)
    assert np.array_equal(distance, every[window])
    assert (every <= 0.2).sum() == (distance <= 0.2).sum() > 0   # none outside the window
    window, distance = grid.around((-0.99, 1.4), 0.2)              # by a corner, clipped
    assert distance.shape == every[window].shape and (distance <= 0.2).sum() == \
        (np.hypot(gx + 0.99, gy - 1.4) <= 0.2).sum()


def test_rays_from_one_origin_trace_as_rays_from_many_do():
    # A scan from one origin takes a shortcut (the origin added once); two scans far apart,
    # each from its own origin, traced in one update and in two, must mark the same cells.
    rng = np.random.default_rng(4)
    angle = rng.uniform(0, 2 * np.pi, 300)
    ends = np.stack([np.cos(angle), np.sin(angle)], axis=1) * rng.uniform(0.5, 2.0, (300, 1))
    hits = rng.random(300) < 0.7
    left, right = np.array([-5.0, 0.3]), np.array([5.0, -0.2])
    together, apart = LogOddsGrid(resolution=0.05), LogOddsGrid(resolution=0.05)
    for _ in range(2):   # twice: a cell is free once missed twice
        together.update(np.concatenate([np.tile(left, (150, 1)), np.tile(right, (150, 1))]),
                        np.concatenate([left + ends[:150], right + ends[150:]]), hits=hits)
        apart.update(np.tile(left, (150, 1)), left + ends[:150], hits=hits[:150])
        apart.update(np.tile(right, (150, 1)), right + ends[150:], hits=hits[150:])
    a, b = together.to_grid(), apart.to_grid()   # they grew differently: compare by place
    xs, ys = a.centers()
    xy = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    assert np.array_equal(a.at(xy), b.at(xy))
    assert (a.data == FREE).sum() > 1000 and (a.data == OCCUPIED).sum() > 100
    assert (b.data != UNKNOWN).sum() == (a.data != UNKNOWN).sum()


@pytest.mark.parametrize("field, value, message", [
    ("resolution", ".nan", "resolution: nan is not a positive number"),
    ("resolution", "0", "resolution: 0 is not a positive number"),
    ("origin", "[.inf, 0, 0]", r"origin: \(inf, 0\) is not a finite position"),
    ("origin", "[1.0]", r"origin: expected \[x, y, yaw\], got \[1.0\]"),
    ("origin", "[0, zero, 0]", "origin: 'zero' is not a number"),
    ("free_thresh", "low", "free_thresh: 'low' is not a number"),   # was a traceback
    ("image", None, "not a nav2 map: no image"),                     # was "('image')"
])
def test_a_map_file_with_a_bad_or_missing_field_is_refused_naming_it(tmp_path, field, value,
                                                                      message):
    # NaN had been read as the grid's resolution and failed later as "points hold NaN".
    from digitize.errors import MapFileError
    from digitize.grid import FREE, OccupancyGrid

    OccupancyGrid(np.full((4, 5), FREE, np.int8), 0.05, (0.0, 0.0)).save(tmp_path)
    meta = tmp_path / "map.yaml"
    info = yaml.safe_load(meta.read_text())
    if value is None:
        del info[field]
    else:
        info[field] = yaml.safe_load(value)
    meta.write_text(yaml.safe_dump(info))
    with pytest.raises(MapFileError, match=f"map.yaml: {message}"):
        OccupancyGrid.load(meta)


def test_a_map_file_that_is_not_yaml_is_one_line_naming_its_line(tmp_path):
    from digitize.errors import MapFileError
    from digitize.grid import OccupancyGrid

    meta = tmp_path / "map.yaml"
    meta.write_text("image: map.pgm\nresolution: [0.05\n")
    with pytest.raises(MapFileError) as error:
        OccupancyGrid.load(meta)
    assert "map.yaml: line 3: invalid YAML" in str(error.value), error.value
    assert "\n" not in str(error.value)
    with pytest.raises(MapFileError, match="missing.yaml: cannot read"):
        OccupancyGrid.load(tmp_path / "missing.yaml")


def test_a_map_turned_by_its_origin_yaw_is_read_unturned_and_says_so(tmp_path, caplog):
    OccupancyGrid(np.full((4, 5), FREE, np.int8), 0.05, (0.0, 0.0)).save(tmp_path)
    meta = tmp_path / "map.yaml"
    meta.write_text(meta.read_text().replace("- 0.0\n- 0.0\n- 0.0", "- 0.0\n- 0.0\n- 0.5"))
    with caplog.at_level("WARNING"):
        grid = OccupancyGrid.load(meta)
    assert grid.origin == (0.0, 0.0) and "origin yaw 0.5 ignored" in caplog.text
