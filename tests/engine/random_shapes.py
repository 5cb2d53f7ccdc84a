"""Random convex shapes for the collision tests (test_geometry, test_nonconvex)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.shapes import Circle, Polygon, Shape, rectangle


def random_convex(
    kind: str, rng: np.random.Generator, *, max_points: int = 12, min_area: float = 1e-3
) -> Shape:
    """A circle, a rectangle with a random yaw, or the convex hull of 3..``max_points``
    random points about a random offset (so the body origin is sometimes outside the
    shape), redrawn while its area is below ``min_area`` x its size squared (a sliver)."""
    size = 10 ** rng.uniform(-1.3, 0.0)
    if kind == "circle":
        return Circle(size)
    if kind == "rectangle":
        return rectangle(size, size * rng.uniform(0.1, 1.0), yaw=rng.uniform(-np.pi, np.pi))
    while True:
        points = rng.uniform(-1, 1, (int(rng.integers(3, max_points + 1)), 2)) * size
        points += rng.normal(0, 0.5 * size, 2)
        hull = ConvexHull(points)
        if hull.volume > min_area * size**2:
            try:
                return Polygon(points[hull.vertices])  # counter-clockwise in 2-D
            except InvalidInputError:  # three hull vertices (nearly) collinear: redraw
                continue
