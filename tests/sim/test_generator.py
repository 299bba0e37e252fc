import pytest

from digitize.grid import FREE
from sim.config import RobotConfig
from sim.errors import SceneError
from sim.scene import check_layout, generate_house, reachability, truth_grid

RADIUS = RobotConfig().radius


@pytest.mark.parametrize("seed", range(16))
def test_every_generated_house_is_reachable_everywhere(seed):
    scene = generate_house(seed)
    r = reachability(truth_grid(scene), RADIUS)
    assert r.components == 1, f"seed {seed}: {r.components} separate spaces"
    assert not r.unreachable.any(), f"seed {seed}: {r.unreachable_share:.2%} unreachable"
    check_layout(scene)  # start poses and victims stand in free space


@pytest.mark.parametrize("seed", [3, 21])
def test_generated_house_has_the_asked_for_contents(seed):
    scene = generate_house(seed, victims=3, robots=2)
    assert len(scene.victims) == 3 and len(scene.robots) == 2
    assert len(scene.furniture) >= 5
    (x0, y0), (x1, y1) = scene.bounds()
    assert 10 <= x1 - x0 <= 14 and 8 <= y1 - y0 <= 10
    free_area = (truth_grid(scene).data == FREE).sum() * 0.05 ** 2
    assert free_area > 0.6 * (x1 - x0) * (y1 - y0)


def test_same_seed_same_house_other_seed_other_house():
    assert generate_house(5) == generate_house(5)
    assert generate_house(5) != generate_house(6)


def test_impossible_requests_are_refused():
    with pytest.raises(SceneError, match="width and depth must be 6-200 m, got 3 x 3"):
        generate_house(0, width=3, depth=3)
    # NaN had raised numpy's OverflowError; 1000 m ran for more than ten minutes in 6 GB.
    with pytest.raises(SceneError, match="got nan x 9"):
        generate_house(0, width=float("nan"), depth=9)
    with pytest.raises(SceneError, match="got 12 x 1000"):
        generate_house(0, width=12, depth=1000)
    with pytest.raises(SceneError):
        generate_house(0, robots=0)
    with pytest.raises(SceneError, match="seed must be a whole number >= 0, got -1"):
        generate_house(-1)   # numpy's ValueError before


def test_rooms_are_separated_by_walls_with_doors():
    scene = generate_house(9)
    # Remove every wall segment but the outline: then there is one big room, so the interior
    # walls were what separated the rooms, and the doors in them are what joins them.
    outline = scene.model_copy(update={"walls": scene.walls[:4], "furniture": [], "victims": []})
    interior = scene.model_copy(update={"furniture": [], "victims": []})
    big = 0.9  # a disc this wide fits through no doorway
    assert reachability(truth_grid(outline), big).components == 1
    assert reachability(truth_grid(interior), big).components >= 5
