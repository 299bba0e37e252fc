"""Scenes made from occupancy maps: a nav2 map's cells that are not free become the walls."""

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from digitize.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from sim.errors import SceneError
from sim.generator import place_victims
from sim.mission import MissionConfig, run_mission
from sim.scene import Box, Scene, Victim, blocks_from_map, load_scene, rasterize_boxes, truth_grid
from tests.helpers import HOUSE, REPO, box_room, write_yaml

HOUSE_MAP = REPO / "data" / "scenes" / "house_map.yaml"


def _walled_map() -> OccupancyGrid:
    """Unknown all round; inside, a 3 m x 2 m room walled by occupied cells, with a pillar and
    an unknown speck (a cell no ray reached) in it."""
    data = np.full((60, 80), UNKNOWN, np.int8)
    data[9:51, 9:71] = OCCUPIED
    data[10:50, 10:70] = FREE
    data[25:29, 30:34] = OCCUPIED
    data[40, 60] = UNKNOWN
    return OccupancyGrid(data, 0.05, (-1.0, 2.0))


def test_a_map_becomes_few_blocks_over_exactly_its_cells_that_are_not_free():
    grid = _walled_map()
    blocks = blocks_from_map(grid)
    # The free cells' box and one cell beyond it: the ring of wall round it (top, bottom,
    # left, right), the pillar and the speck, each one rectangle.
    assert len(blocks) == 6
    boxes = [Box((*b.center, 0.6), (*b.size, 1.2), b.yaw, "wall") for b in blocks]
    covered = rasterize_boxes(boxes, grid.shape, grid.resolution, grid.origin)
    around = np.zeros(grid.shape, bool)
    around[9:51, 9:71] = True
    assert np.array_equal(covered, around & (grid.data != FREE))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 2 ** 31), st.integers(3, 24), st.integers(3, 24))
def test_blocks_cover_every_cell_that_is_not_free_once_and_no_free_one(seed, h, w):
    # Any map, however speckled: the blocks, rasterized back, are the cells that are not free
    # round the free ones (one cell beyond), each cell under exactly one block.
    rng = np.random.default_rng(seed)
    data = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], np.int8), size=(h, w),
                      p=[0.6, 0.25, 0.15])
    data[rng.integers(h), rng.integers(w)] = FREE
    grid = OccupancyGrid(np.pad(data, 2, constant_values=UNKNOWN), 0.05, (-0.3, 0.7))
    blocks = blocks_from_map(grid)
    rows, cols = np.nonzero(grid.data == FREE)
    around = np.zeros(grid.shape, bool)
    around[rows.min() - 1:rows.max() + 2, cols.min() - 1:cols.max() + 2] = True
    under = np.zeros(grid.shape, int)
    for b in blocks:
        box = Box((*b.center, 0.6), (*b.size, 1.2), b.yaw, "wall")
        under += rasterize_boxes([box], grid.shape, grid.resolution, grid.origin)
    assert np.array_equal(under, (around & (grid.data != FREE)).astype(int))


def test_the_edge_of_a_map_is_a_wall():
    data = np.full((20, 30), FREE, np.int8)        # free to the map's edge
    blocks = blocks_from_map(OccupancyGrid(data, 0.1, (0.0, 0.0)))
    xs = [b.center[0] for b in blocks]
    assert len(blocks) == 4 and min(xs) == pytest.approx(-0.05) and max(xs) == pytest.approx(3.05)


def _scene_file(tmp_path, grid, **fields):
    grid.save(tmp_path, stem="plan")
    data = {"name": "mapped", "map": "plan.yaml", "wall_height": 1.2,
            "access_point": [1.0, 1.0], "robots": [[1.0, 1.0, 0.0]], **fields}
    return write_yaml(tmp_path / "scene.yaml", data)


def test_a_scene_made_from_a_map_has_the_map_free_space(tmp_path):
    room = box_room(5, 3, robots=[(1.0, 1.0, 0.0)],
                    furniture=[{"center": (3.5, 1.5), "size": (0.8, 0.6, 0.7)}])
    truth = truth_grid(room)
    scene = load_scene(_scene_file(tmp_path, truth))
    again = truth_grid(scene)
    # The same free floor, cell for cell, in the world's coordinates.
    xs, ys = truth.centers()
    rows, cols = np.nonzero(truth.data == FREE)
    cells = again.cell_of(np.column_stack([xs[cols], ys[rows]]))
    assert np.all(again.data[cells[:, 0], cells[:, 1]] == FREE)
    assert (again.data == FREE).sum() == len(rows)
    assert scene.walls == [] and all(b.size[0] > 0 for b in scene.blocks)


def test_a_map_and_walls_of_its_own_make_one_scene(tmp_path):
    # A wall across the room, drawn in the scene over the map: the room's east half is walled
    # off from the robot, and the wall is there in the truth.
    path = _scene_file(tmp_path, truth_grid(box_room(5, 3)), walls=[[2.5, 0.0, 2.5, 3.0]])
    grid = truth_grid(load_scene(path))
    r, c = grid.cell_of(np.array([[2.5, 1.5]]))[0]
    assert grid.data[r, c] == OCCUPIED


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(map="missing.yaml"), "missing.yaml: cannot read"),
    (lambda d: d.update(map=3), "map: expected the path of a map.yaml, got 3"),
    (lambda d: d.update(blocks=[{"center": [1, 1], "size": [0, 1]}]),
     "blocks[0].size: every size must be positive"),
    (lambda d: d.update(victims=[{"position": [0.0, 0.0]}]), "victims[0]"),
])
def test_every_error_of_a_scene_made_from_a_map_names_its_field(tmp_path, change, message):
    path = _scene_file(tmp_path, truth_grid(box_room(5, 3)))
    data = yaml.safe_load(path.read_text())
    change(data)
    with pytest.raises(SceneError) as info:
        load_scene(write_yaml(path, data))
    text = str(info.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text


def test_a_map_that_cannot_be_read_is_named_after_the_scene(tmp_path):
    path = _scene_file(tmp_path, truth_grid(box_room(5, 3)))
    (tmp_path / "plan.pgm").write_bytes(b"not an image")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value) == f"{path}: map: {tmp_path / 'plan.yaml'}: image 'plan.pgm' cannot " \
        "be read"


@pytest.mark.parametrize("data, resolution, message", [
    (np.full((10, 10), OCCUPIED, np.int8), 0.05, "map: no free cells"),
    (np.full((10, 300), FREE, np.int8), 1.0, "more than 200 m a side"),
])
def test_a_map_with_nowhere_to_drive_or_too_large_is_refused(tmp_path, data, resolution,
                                                             message):
    path = _scene_file(tmp_path, OccupancyGrid(data, resolution, (0.0, 0.0)))
    with pytest.raises(SceneError, match=message):
        load_scene(path)


def test_robots_search_a_scene_made_from_the_map_a_robot_made(tmp_path):
    """The round trip: a robot maps an empty room (its own map.pgm, with its noise and its
    unknown specks), the map becomes a scene, a victim is placed in it, and a robot finds it."""
    room = box_room(5, 3, robots=[(1.0, 1.5, 0.0)],
                    furniture=[{"center": (2.5, 2.4), "size": (1.0, 0.5, 0.7)}])
    explored = run_mission(scene=room, out=tmp_path / "explore", mission=MissionConfig(
        robots=1, fidelity="fast", explore_all=True, max_minutes=1)).summary
    assert explored["coverage"] > 0.95
    mapped = tmp_path / "mapped.yaml"
    write_yaml(mapped, {"name": "mapped", "map": "explore/map.yaml", "wall_height": 1.2,
                        "victims": [{"position": [3.6, 1.0], "yaw": 1.57}],
                        "access_point": [1.0, 1.5], "robots": [[1.0, 1.5, 0.0]]})
    scene = load_scene(mapped)
    s = run_mission(scene=mapped, out=tmp_path / "search",
                    mission=MissionConfig(robots=1, fidelity="fast", max_minutes=1)).summary
    assert s["ended_because"] == "all_victims_reached" and s["victims"][0]["found"]
    assert s["scene"] == "mapped" and len(scene.blocks) > 4


def test_victims_are_placed_where_the_robots_can_get_to_them(tmp_path):
    # A 5 m x 3 m room and, beside it, a 2 m x 2 m one seen only through a wall's gap that
    # the map closed: free cells no robot gets to. Victims go to the first, never the second.
    data = np.full((80, 180), UNKNOWN, np.int8)
    data[9:71, 9:111] = OCCUPIED
    data[10:70, 10:110] = FREE
    data[9:51, 119:161] = OCCUPIED
    data[10:50, 120:160] = FREE
    path = _scene_file(tmp_path, OccupancyGrid(data, 0.05, (0.0, 0.0)),
                       victims=[{"position": [4.0, 2.5]}, {"position": [4.0, 1.0]}])
    scene = load_scene(path)
    for seed in range(3):
        placed = place_victims(scene, seed)
        assert len(placed.victims) == 2
        assert all(v.position[0] < 5.5 for v in placed.victims), placed.victims


def test_the_default_house_as_its_robots_mapped_it_is_the_default_house():
    """data/scenes/house_map.yaml: the free floor of the map three robots made of the default
    house (KISS-ICP's poses) is the house's own, but for the map's thicker walls."""
    mapped = truth_grid(load_scene(HOUSE_MAP), include_victims=False)
    drawn = truth_grid(load_scene(HOUSE), include_victims=False)
    xs, ys = mapped.centers()
    rows, cols = np.nonzero(mapped.data == FREE)
    cells = drawn.cell_of(np.column_stack([xs[cols], ys[rows]]))
    inside = (cells >= 0).all(axis=1) & (cells < drawn.shape).all(axis=1)
    both = int((drawn.data[cells[inside, 0], cells[inside, 1]] == FREE).sum())
    assert both / len(rows) > 0.995                       # free in the map: free in the house
    assert both / (drawn.data == FREE).sum() > 0.9        # and most of the house's floor


def test_a_scene_with_nowhere_to_turn_has_no_room_for_victims():
    cell = Scene(name="cell", wall_height=1.2, walls=[(0, 0, 0.4, 0), (0.4, 0, 0.4, 0.4),
                                                       (0.4, 0.4, 0, 0.4), (0, 0.4, 0, 0)],
                 victims=[Victim(position=(0.2, 0.2))], access_point=(0.2, 0.2),
                 robots=[(0.2, 0.2, 0.0)])
    with pytest.raises(SceneError, match="no room for 1 victims"):
        place_victims(cell, 0)


def test_a_map_given_where_a_scene_is_wanted_says_how_to_use_it():
    with pytest.raises(SceneError) as info:
        load_scene(REPO / "data" / "maps" / "house.yaml")
    assert str(info.value).endswith("house.yaml: a nav2 map, not a scene: name it in a scene "
                                    "file (map: house.yaml) with the victims, access_point and "
                                    "robots")
