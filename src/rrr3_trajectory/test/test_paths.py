import math

import numpy as np
import pytest
from rrr3_trajectory.paths import (
    BASE_CENTROID,
    DEFAULT_RECTANGLE_SIZE,
    DEFAULT_TRIANGLE_SIDE,
    PathError,
    Polygon,
    default_triangle_vertices,
    rectangle,
    rectangle_vertices,
    triangle,
)


def signed_area(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def test_default_triangle_is_equilateral_around_the_base_centroid():
    p = triangle()
    assert p.vertices.shape == (3, 2)
    np.testing.assert_allclose(p.edge_lengths, DEFAULT_TRIANGLE_SIDE, rtol=1e-12)
    np.testing.assert_allclose(p.vertices.mean(axis=0), BASE_CENTROID, atol=1e-12)
    assert p.perimeter == pytest.approx(3 * DEFAULT_TRIANGLE_SIDE)
    assert signed_area(p.vertices) > 0  # counter-clockwise
    assert p.vertices[0, 1] == pytest.approx(p.vertices[1, 1])  # horizontal base edge first
    assert p.vertices[0, 0] < p.vertices[1, 0]  # starting at the lower-left vertex
    assert p.phi == 0.0 and p.closed


def test_base_centroid_is_the_centroid_of_the_paper_base_joints():
    base = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, math.sqrt(3) / 2]])
    np.testing.assert_allclose(base.mean(axis=0), BASE_CENTROID, atol=1e-15)


def test_default_rectangle_size_centre_and_right_angles():
    p = rectangle()
    w, h = DEFAULT_RECTANGLE_SIZE
    np.testing.assert_allclose(p.edge_lengths, [w, h, w, h], rtol=1e-12)
    np.testing.assert_allclose(p.vertices.mean(axis=0), BASE_CENTROID, atol=1e-12)
    assert p.perimeter == pytest.approx(2 * (w + h))
    e = p.edge_vectors
    np.testing.assert_allclose(np.sum(e * np.roll(e, -1, axis=0), axis=1), 0.0, atol=1e-15)
    assert signed_area(p.vertices) == pytest.approx(w * h)


def test_rectangle_by_corner_equals_rectangle_by_centre():
    a = rectangle(centre=(0.5, 0.3), size=(0.2, 0.1), phi=0.3)
    b = rectangle(corner=(0.4, 0.25), size=(0.2, 0.1), phi=0.3)
    np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-15)
    np.testing.assert_allclose(b.vertices[0], (0.4, 0.25))
    assert a.phi == b.phi == 0.3


def test_rotated_rectangle_accepted_skewed_quadrilateral_refused():
    rot = np.array([[math.cos(0.4), -math.sin(0.4)], [math.sin(0.4), math.cos(0.4)]])
    v = rectangle_vertices((0.0, 0.0), (0.2, 0.1)) @ rot.T + (0.4, 0.2)
    assert rectangle(vertices=v).perimeter == pytest.approx(0.6)
    skewed = v.copy()
    skewed[2] += (0.01, 0.0)
    with pytest.raises(PathError, match="not a rectangle: the corner at vertex"):
        rectangle(vertices=skewed)


def test_custom_triangle_keeps_given_vertices_and_phi():
    v = [(0.4, 0.2), (0.6, 0.25), (0.45, 0.4)]
    p = triangle(v, phi=-0.2)
    np.testing.assert_array_equal(p.vertices, v)
    assert p.perimeter == pytest.approx(sum(math.dist(v[k], v[(k + 1) % 3]) for k in range(3)))
    np.testing.assert_array_equal(p.waypoints[-1], v[0])
    assert p.n_edges == 3


def test_open_polygon_has_no_closing_edge():
    p = Polygon(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), closed=False)
    assert p.n_edges == 2
    assert p.perimeter == pytest.approx(2.0)
    np.testing.assert_array_equal(p.waypoints[-1], (1.0, 1.0))


def test_vertices_are_copied_and_read_only():
    v = default_triangle_vertices()
    p = Polygon(v)
    v[0] = (9.0, 9.0)
    assert p.vertices[0, 0] != 9.0
    for derived in (p.vertices, p.waypoints, p.edge_vectors, p.edge_lengths):
        with pytest.raises(ValueError, match="read-only"):
            derived[0] = 1.0


@pytest.mark.parametrize("poly", [triangle(), rectangle(phi=0.7)])
def test_dense_sample_spacing_vertices_and_constant_phi(poly):
    step = 1e-3
    poses, arcs = poly.sample(step)
    gaps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert np.all(gaps <= step + 1e-12)
    np.testing.assert_allclose(poses[:, 2], poly.phi)
    assert np.all(np.diff(arcs) > 0)
    assert arcs[-1] == pytest.approx(poly.perimeter)
    np.testing.assert_allclose(arcs[1:], np.cumsum(gaps), atol=1e-12)  # straight edges: arc = chord sum
    for w in poly.waypoints:
        assert np.min(np.hypot(*(poses[:, :2] - w).T)) < 1e-12


@pytest.mark.parametrize(
    ("vertices", "message"),
    [
        ([(0.0, 0.0), (1.0, 0.0)], "at least 3 vertices"),
        ([(0.0, 0.0), (1.0, 0.0), (math.nan, 1.0)], "vertex 3 is not finite"),
        ([(0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (0.0, 1.0)], "edge from vertex 2 to vertex 3"),
        ([(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (0.0, 0.0)], "edge from vertex 4 to vertex 1"),
        ([(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)], "collinear"),
        ([0.0, 1.0, 2.0], r"shape \(n, 2\)"),
        ([("a", 0.0), (1.0, 0.0), (0.0, 1.0)], "array of numbers"),
    ],
)
def test_bad_vertices_refused(vertices, message):
    with pytest.raises(PathError, match=message):
        Polygon(vertices)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: triangle(rectangle().vertices), "a triangle needs 3 vertices, got 4"),
        (lambda: rectangle(vertices=triangle().vertices), "a rectangle needs 4 vertices, got 3"),
        (lambda: rectangle(size=(0.2, 0.0)), "'size' must be positive"),
        (lambda: rectangle(size=(0.2,)), "'size' must be two finite numbers"),
        (lambda: rectangle(centre=(0.5, 0.3), corner=(0.4, 0.2)), "either 'centre' or 'corner'"),
        (lambda: rectangle(centre=(0.5, 0.3), vertices=rectangle().vertices), "either 'vertices'"),
        (lambda: default_triangle_vertices(side=-0.1), "'side' = -0.1 must be above 0"),
        (lambda: triangle().sample(0.0), "'step' = 0.0 must be above 0"),
    ],
)
def test_bad_arguments_refused(make, message):
    with pytest.raises(PathError, match=message):
        make()
