"""Planar shapes of robots and obstacles.

A shape lives in its own body frame: the robot's frame is posed by its state
(x, y, heading), an obstacle's by its centre and fixed yaw. Shapes are circles or
convex polygons; a rectangle is a polygon.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Circle:
    """A disc of ``radius`` (m) centred on the body origin."""

    radius: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise InvalidInputError("radius must be a finite number > 0", ("radius",))


@dataclass(frozen=True, eq=False)
class Polygon:
    """A convex polygon with ``vertices`` (K, 2) in the body frame, counter-clockwise."""

    vertices: FloatArray

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise InvalidInputError("vertices must have shape (K, 2) with K >= 3", ("vertices",))
        if not np.all(np.isfinite(v)):
            raise InvalidInputError("vertices must be finite", ("vertices",))
        # Judge convexity on the polygon moved to its centroid and scaled to unit size:
        # no overflow, and independent of its size and of where its body origin is.
        u = v - v.mean(axis=0)
        size = np.max(np.abs(u))
        u = u / size if size > 0 else u
        edges = np.roll(u, -1, axis=0) - u
        nxt = np.roll(edges, -1, axis=0)
        cross = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
        if np.all(cross <= 1e-12):
            v = v[::-1]
            cross = -cross[::-1]
        if not np.all(cross > 1e-12):
            raise InvalidInputError(
                "vertices must form a convex polygon with non-zero area, "
                "listed in order (clockwise or counter-clockwise)",
                ("vertices",),
            )
        v.setflags(write=False)
        object.__setattr__(self, "vertices", v)

    @property
    def edge_normals(self) -> FloatArray:
        """Outward unit normals (K, 2) of the edges ``v[k] -> v[k+1]``."""
        e = np.roll(self.vertices, -1, axis=0) - self.vertices
        n = np.column_stack([e[:, 1], -e[:, 0]])
        n = n / np.max(np.abs(n), axis=1, keepdims=True)  # no underflow for tiny edges
        return n / np.linalg.norm(n, axis=1, keepdims=True)


Shape = Circle | Polygon


def rectangle(length: float, width: float, yaw: float = 0.0) -> Polygon:
    """Rectangle centred on the body origin, as a :class:`Polygon`.

    Parameters
    ----------
    length : float
        Side along the body x axis before rotation (m), finite and > 0.
    width : float
        Side along the body y axis before rotation (m), finite and > 0.
    yaw : float, optional
        Rotation within the body frame (rad), e.g. an obstacle's fixed yaw.

    Returns
    -------
    Polygon
        The four corners, counter-clockwise, shape (4, 2) (m).

    Raises
    ------
    InvalidInputError
        If ``length`` or ``width`` is not a finite number > 0.
    """
    if not (np.isfinite(length) and length > 0 and np.isfinite(width) and width > 0):
        raise InvalidInputError("length and width must be finite numbers > 0", ("size",))
    hx, hy = 0.5 * length, 0.5 * width
    corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return Polygon(corners @ rotation(yaw).T)


def rotation(angle: float) -> FloatArray:
    """Planar rotation matrix.

    Parameters
    ----------
    angle : float
        Counter-clockwise rotation angle (rad).

    Returns
    -------
    ndarray, shape (2, 2)
        ``[[cos, -sin], [sin, cos]]``; ``rotation(a) @ v`` rotates column vectors.
    """
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def bounding_radius(shape: Shape) -> float:
    """Radius of the smallest origin-centred disc containing a shape.

    Parameters
    ----------
    shape : Circle or Polygon
        Shape in its body frame.

    Returns
    -------
    float
        The circle's radius, or the largest vertex distance from the body origin (m).
    """
    if isinstance(shape, Circle):
        return shape.radius
    return float(np.max(np.linalg.norm(shape.vertices, axis=1)))


def inscribed_radius(shape: Shape) -> float:
    """Radius of the largest origin-centred disc inside a shape.

    Parameters
    ----------
    shape : Circle or Polygon
        Shape in its body frame.

    Returns
    -------
    float
        The circle's radius, or the smallest distance from the body origin to an
        edge line of the polygon (m); 0 if the origin is not inside the polygon.
    """
    if isinstance(shape, Circle):
        return shape.radius
    # n_k . v_k is the distance from the origin to edge k's line (outward normals),
    # positive on the inner side; the nearest edge line bounds the disc.
    d = np.einsum("kj,kj->k", shape.edge_normals, shape.vertices)
    return float(max(0.0, d.min()))


def posed_vertices(polygon: Polygon, position: FloatArray, heading: FloatArray) -> FloatArray:
    """World-frame vertices of ``polygon`` at many poses.

    Parameters
    ----------
    polygon : Polygon
        Body-frame polygon with K vertices.
    position : array (N, 2)
        Body origins in the world frame (m).
    heading : array (N,)
        Body headings (rad).

    Returns
    -------
    array (N, K, 2)
        ``position + R(heading) @ v`` for each vertex ``v``.
    """
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    vx, vy = polygon.vertices[:, 0], polygon.vertices[:, 1]
    x = position[:, None, 0] + c * vx - s * vy
    y = position[:, None, 1] + s * vx + c * vy
    return np.stack([x, y], axis=-1)
