import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from allocation import AllocationError, points_in_polygon, polygon_mask


@st.composite
def star_polygons(draw):
    """Random simple (often concave) polygons: random radii at sorted angles, with some
    collinear vertices inserted and some vertices sharing a y coordinate."""
    n = draw(st.integers(3, 14))
    angles = np.sort(np.array(draw(st.lists(st.floats(0, 2 * np.pi - 1e-3), min_size=n,
                                            max_size=n, unique=True))))
    radii = np.array(draw(st.lists(st.floats(0.2, 3.0), min_size=n, max_size=n)))
    poly = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    poly = np.round(poly, 1)  # on a 0.1 lattice: many vertices share rows and columns
    if draw(st.booleans()):  # a collinear midpoint on one edge
        i = draw(st.integers(0, n - 1))
        mid = (poly[i] + poly[(i + 1) % n]) / 2
        poly = np.insert(poly, i + 1, mid, axis=0)
    return poly


@settings(max_examples=300, deadline=None)
@given(poly=star_polygons(), seed=st.integers(0, 2**31 - 1))
def test_agrees_with_shapely_away_from_the_boundary(poly, seed):
    shape = shapely.Polygon(poly)
    if not shape.is_valid or shape.area < 1e-6:
        return
    rng = np.random.default_rng(seed)
    points = rng.uniform(-3.2, 3.2, (400, 2))
    # Points on the rows of the vertices: rays through vertices and along horizontal edges.
    rows = rng.choice(poly[:, 1], 200)
    points = np.vstack([points, np.stack([rng.uniform(-3.2, 3.2, 200), rows], axis=1)])
    ours = points_in_polygon(points, poly)
    theirs = shapely.contains_xy(shape, points[:, 0], points[:, 1])
    far = shapely.distance(shape.boundary, shapely.points(points)) > 1e-9
    assert np.array_equal(ours[far], theirs[far])


def test_boundary_rule_and_shared_edges():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    on = np.array([[0, 0.5], [1, 0.5], [0.5, 0], [0.5, 1]])
    assert points_in_polygon(on, square).tolist() == [True, False, True, False]
    # Two squares sharing the edge x = 1: a point on it belongs to exactly one of them.
    right = square + [1, 0]
    shared = np.array([[1.0, 0.25], [1.0, 0.5], [1.0, 0.75]])
    assert (points_in_polygon(shared, square) ^ points_in_polygon(shared, right)).all()


def test_concave_and_self_touching_cases():
    u_shape = np.array([[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]], float)
    pts = np.array([[0.5, 2], [1.5, 2], [2.5, 2], [1.5, 0.5]])
    assert points_in_polygon(pts, u_shape).tolist() == [True, False, True, True]


def test_polygon_mask_matches_the_cells():
    mask = polygon_mask(np.array([[0, 0], [1, 0], [1, 0.5], [0, 0.5]]), shape=(20, 20),
                        resolution=0.1, origin=(0, 0))
    assert mask.sum() == 10 * 5 and mask[:5, :10].all()


def test_bad_input_is_refused():
    with pytest.raises(AllocationError):
        points_in_polygon(np.zeros((3, 3)), np.zeros((4, 2)))
    with pytest.raises(AllocationError):
        points_in_polygon(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(AllocationError):
        points_in_polygon(np.array([[np.nan, 0]]), np.eye(3)[:, :2])
    assert points_in_polygon(np.zeros((0, 2)), np.eye(3)[:, :2]).shape == (0,)
