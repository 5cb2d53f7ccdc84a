"""Shapes: convexity judged independently of size and position, radii, normals, the
questions every shape answers (non-convex polygons: test_nonconvex.py)."""

from __future__ import annotations

import numpy as np
import pytest

from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.shapes import (
    Circle,
    Polygon,
    bounding_radius,
    inscribed_radius,
    polygon,
    rectangle,
)


@pytest.mark.parametrize(
    ("size", "offset"),
    # Sizes that floats can still resolve at that offset.
    [(1e-200, 0.0), (1e-3, 0.0), (1e9, 0.0), (1e-3, 1e7), (1.0, 1e7), (1.0, -1e12)],
)
def test_convexity_does_not_depend_on_size_or_offset(size, offset):
    triangle = Polygon(offset + size * np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
    normals = triangle.edge_normals
    assert np.all(np.isfinite(normals))
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, rtol=1e-15)
    with pytest.raises(InvalidInputError, match="convex"):
        Polygon(offset + size * np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 0.2], [2.0, 2.0]]))


def test_clockwise_input_is_made_counter_clockwise():
    square = Polygon(np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]]))
    v = square.vertices
    area2 = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    assert area2 > 0


def test_radii_of_a_rectangle_and_of_a_polygon_without_its_origin():
    r = rectangle(2.0, 1.0)
    assert bounding_radius(r) == pytest.approx(np.hypot(1.0, 0.5))
    assert inscribed_radius(r) == pytest.approx(0.5)
    away = Polygon(np.array([[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]))
    assert inscribed_radius(away) == 0.0
    assert bounding_radius(away) == pytest.approx(np.hypot(2.0, 2.0))


def test_every_shape_answers_the_same_questions():
    circle, square = Circle(0.5), rectangle(2.0, 2.0)
    shape_l = polygon([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]])
    for shape in (circle, square):
        assert shape.is_convex and shape.hull is shape and shape.convex_parts == (shape,)
    assert not shape_l.is_convex and isinstance(shape_l.hull, Polygon)
    assert [s.vertex_count for s in (circle, square, shape_l)] == [0, 4, 6]
    assert [s.area for s in (square, shape_l)] == pytest.approx([4.0, 3.0])
    assert circle.area == pytest.approx(np.pi / 4)
    for shape in (circle, square, shape_l):
        assert bounding_radius(shape) == shape.bounding_radius
        assert inscribed_radius(shape) == shape.inscribed_radius
    assert circle.rotated(1.0) is circle
    np.testing.assert_allclose(square.rotated(np.pi / 2).vertices, np.roll(square.vertices, -1, 0))
