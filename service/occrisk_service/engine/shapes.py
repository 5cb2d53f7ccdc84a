"""Planar shapes of robots and obstacles.

A shape lives in its own body frame: the robot's frame is posed by its state
(x, y, heading), an obstacle's by its centre and fixed yaw. Shapes are circles,
convex polygons (:class:`Polygon`; a rectangle is one) and simple non-convex polygons
(:class:`SimplePolygon`). Build polygons from caller-given vertices with
:func:`polygon` (or :func:`polygon_shape`, which also applies a yaw): a convex input
gives a :class:`Polygon`, a non-convex one a :class:`SimplePolygon`.

Every shape answers the same questions, so callers need not ask which kind it is:

- ``is_convex``; ``hull``, the smallest convex shape containing it (itself if convex);
- ``convex_parts``, convex shapes whose union is the shape, by decreasing area (itself
  if convex; for a non-convex polygon an ear-clipping triangulation merged into larger
  convex pieces by Hertel-Mehlhorn);
- ``bounding_radius`` and ``inscribed_radius``, the smallest origin-centred disc
  containing it and the largest one inside it (0 if the origin is not inside);
- ``vertex_count`` (0 for a circle), ``area``, ``rotated(angle)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: Most vertices of a non-convex polygon (the wire limit of every polygon).
MAX_SIMPLE_VERTICES = 64

# Every geometric judgement is made on the polygon moved to its centre and scaled to unit
# size (no overflow, independent of its size and of where its body origin is).
# Convexity (as Polygon has always judged it): cross products of successive edges > this.
_CONVEX_TOL = 1e-12
# A vertex this close to its predecessor is a repeat, this close to the chord of its
# neighbours (going straight on) is dropped: it adds nothing to the shape.
_MERGE_TOL = 1e-12
# Non-adjacent edges closer than this touch: the polygon is not simple.
_TOUCH_TOL = 1e-9
# Ear tips and merged corners of the convex parts turn by a cross product above this,
# twice Polygon's threshold, so that every part is a valid Polygon.
_PART_TOL = 2e-12


def _unit(v: FloatArray) -> FloatArray:
    """``v`` moved to its bounding-box centre and scaled so that its larger side is 1."""
    lo, hi = v.min(axis=0), v.max(axis=0)
    size = float(np.max(hi - lo))
    return (v - 0.5 * (lo + hi)) / size if size > 0 else v - lo


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _edge_normals(v: FloatArray) -> FloatArray:
    """Outward unit normals (K, 2) of the edges ``v[k] -> v[k+1]`` of a CCW polygon."""
    e = np.roll(v, -1, axis=0) - v
    n = np.column_stack([e[:, 1], -e[:, 0]])
    n = n / np.max(np.abs(n), axis=1, keepdims=True)  # no underflow for tiny edges
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _shoelace(v: FloatArray) -> float:
    """Signed area (positive counter-clockwise), about the first vertex (no
    cancellation far from the origin)."""
    u = v - v[0]
    return 0.5 * float(np.sum(_cross(u, np.roll(u, -1, axis=0))))


def _as_vertices(vertices: ArrayLike) -> FloatArray:
    try:
        v = np.array(vertices, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError("vertices must be numbers", ("vertices",)) from exc
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise InvalidInputError("vertices must have shape (K, 2) with K >= 3", ("vertices",))
    if not np.all(np.isfinite(v)):
        raise InvalidInputError("vertices must be finite", ("vertices",))
    return v


class _Convex:
    """A convex shape is its own hull and its only convex part."""

    is_convex = True

    @property
    def hull(self) -> Self:
        return self

    @property
    def convex_parts(self) -> tuple[Self]:
        return (self,)


@dataclass(frozen=True)
class Circle(_Convex):
    """A disc of ``radius`` (m) centred on the body origin."""

    radius: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise InvalidInputError("radius must be a finite number > 0", ("radius",))

    @property
    def bounding_radius(self) -> float:
        return float(self.radius)

    @property
    def inscribed_radius(self) -> float:
        return float(self.radius)

    @property
    def vertex_count(self) -> int:
        return 0

    @property
    def area(self) -> float:
        return math.pi * self.radius**2

    def rotated(self, angle: float) -> Circle:
        """The same disc: a rotation about its centre changes nothing."""
        return self


class _Vertices:
    """What a polygon, convex or not, derives from its ``vertices`` (K, 2), counter-
    clockwise in the body frame: edge normals, bounding radius, vertex count, area."""

    vertices: FloatArray

    @cached_property
    def edge_normals(self) -> FloatArray:
        """Outward unit normals (K, 2) of the edges ``v[k] -> v[k+1]``."""
        n = _edge_normals(self.vertices)
        n.setflags(write=False)
        return n

    @property
    def bounding_radius(self) -> float:
        """The largest vertex distance from the body origin (m)."""
        return float(np.max(np.linalg.norm(self.vertices, axis=1)))

    @property
    def vertex_count(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def area(self) -> float:
        return _shoelace(self.vertices)


@dataclass(frozen=True, eq=False)
class Polygon(_Convex, _Vertices):
    """A convex polygon with ``vertices`` (K, 2) in the body frame, counter-clockwise.

    Raises
    ------
    InvalidInputError
        ``loc=("vertices",)`` unless the vertices, in order (clockwise input is
        reversed), turn strictly left at every vertex and wind once.
    """

    vertices: FloatArray

    def __post_init__(self) -> None:
        v = _as_vertices(self.vertices)
        # Judge convexity on the polygon moved to its centroid and scaled to unit size:
        # no overflow, and independent of its size and of where its body origin is.
        u = v - v.mean(axis=0)
        size = np.max(np.abs(u))
        u = u / size if size > 0 else u
        edges = np.roll(u, -1, axis=0) - u
        nxt = np.roll(edges, -1, axis=0)
        cross = _cross(edges, nxt)
        if np.all(cross <= _CONVEX_TOL):
            v = v[::-1]
            edges, nxt, cross = -nxt[::-1], -edges[::-1], -cross[::-1]
        # Turning left everywhere is not enough: a pentagram does, winding twice.
        turn = float(np.sum(np.arctan2(cross, np.einsum("kj,kj->k", edges, nxt))))
        if not np.all(cross > _CONVEX_TOL) or abs(turn - 2 * math.pi) > 1e-6:
            raise InvalidInputError(
                "vertices must form a convex polygon with non-zero area, "
                "listed in order (clockwise or counter-clockwise)",
                ("vertices",),
            )
        v.setflags(write=False)
        object.__setattr__(self, "vertices", v)

    @property
    def inscribed_radius(self) -> float:
        """The smallest distance from the body origin to an edge line (m); 0 if the
        origin is not inside."""
        # n_k . v_k is the distance from the origin to edge k's line (outward normals),
        # positive on the inner side; the nearest edge line bounds the disc.
        d = np.einsum("kj,kj->k", self.edge_normals, self.vertices)
        return float(max(0.0, d.min()))

    def rotated(self, angle: float) -> Polygon:
        """The polygon turned by ``angle`` (rad) about its body origin."""
        return Polygon(self.vertices @ rotation(angle).T)


@dataclass(frozen=True, eq=False)
class SimplePolygon(_Vertices):
    """A simple (non-self-intersecting) polygon, convex or not.

    ``vertices`` (K, 2) in the body frame, counter-clockwise after normalisation
    (clockwise input is reversed), 3 <= K <= :data:`MAX_SIMPLE_VERTICES`, with repeated
    vertices and vertices on the chord of their neighbours (within 1e-12 of the size)
    dropped. Build polygons with :func:`polygon`, which gives a :class:`Polygon` for
    convex input (faster everywhere): this class is for the non-convex ones.

    Attributes
    ----------
    triangles : array (K-2, 3) of int
        Vertex indices of an ear-clipping triangulation, each counter-clockwise.
    convex_parts : tuple of Polygon
        The triangles merged into convex pieces (Hertel-Mehlhorn: a diagonal goes
        when both its ends stay convex; at most four times the fewest pieces
        possible), by decreasing area. Their union is the polygon, their interiors
        are disjoint.
    hull : Polygon
        The convex hull.

    Raises
    ------
    InvalidInputError
        ``loc=("vertices",)``: not finite, fewer than 3 or more than 64 vertices, zero
        area, a boundary that doubles back, self-intersects or touches itself
        (non-adjacent edges closer than 1e-9 of the polygon's size), or too close to
        degenerate to split into convex parts.
    """

    vertices: FloatArray
    triangles: IntArray = field(init=False, repr=False)
    convex_parts: tuple[Polygon, ...] = field(init=False, repr=False)
    hull: Polygon = field(init=False, repr=False)

    def __post_init__(self) -> None:
        v, u = _simple(_as_vertices(self.vertices))
        triangles = _ear_clip(u)
        try:
            parts = [Polygon(v[p]) for p in _merge_convex(u, triangles)]
        except InvalidInputError:  # a sliver Polygon cannot resolve
            raise _degenerate() from None
        parts.sort(key=lambda p: -p.area)
        v.setflags(write=False)
        triangles.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "triangles", triangles)
        object.__setattr__(self, "convex_parts", tuple(parts))
        object.__setattr__(self, "hull", _hull(v))

    is_convex = False

    @cached_property
    def inscribed_radius(self) -> float:
        """The distance from the body origin to the nearest edge (m) if the origin is
        inside, else 0: the largest origin-centred disc inside the polygon."""
        v = self.vertices
        w = np.roll(v, -1, axis=0)
        # Crossing number of the ray from the origin along +x.
        straddles = (v[:, 1] > 0) != (w[:, 1] > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = v[:, 0] - v[:, 1] * (w[:, 0] - v[:, 0]) / (w[:, 1] - v[:, 1])
        if int(np.sum(straddles & (x_cross > 0))) % 2 == 0:
            return 0.0
        e = w - v
        length2 = np.sum(e * e, axis=1)
        t = np.clip(np.einsum("kj,kj->k", -v, e) / length2, 0.0, 1.0)
        return float(np.min(np.linalg.norm(v + t[:, None] * e, axis=1)))

    def rotated(self, angle: float) -> SimplePolygon:
        """The polygon turned by ``angle`` (rad) about its body origin (the
        triangulation and parts turn with it; nothing is re-derived)."""
        r = rotation(angle).T
        out = object.__new__(SimplePolygon)
        v = self.vertices @ r
        v.setflags(write=False)
        object.__setattr__(out, "vertices", v)
        object.__setattr__(out, "triangles", self.triangles)
        object.__setattr__(
            out, "convex_parts", tuple(Polygon(p.vertices @ r) for p in self.convex_parts)
        )
        object.__setattr__(out, "hull", Polygon(self.hull.vertices @ r))
        return out


Shape = Circle | Polygon | SimplePolygon
ConvexShape = Circle | Polygon


def polygon(vertices: ArrayLike) -> Polygon | SimplePolygon:
    """The polygon through ``vertices``: a :class:`Polygon` if convex, else a
    :class:`SimplePolygon`.

    Repeated vertices and vertices on the chord of their neighbours (within 1e-12 of
    the polygon's size) are dropped first: they change nothing.

    Parameters
    ----------
    vertices : array_like (K, 2)
        In order, clockwise or counter-clockwise (m), body frame.

    Returns
    -------
    Polygon or SimplePolygon
        Counter-clockwise.

    Raises
    ------
    InvalidInputError
        ``loc=("vertices",)``: not a finite (K, 2) array with K >= 3; the vertices
        enclose no area (collinear or repeated); the boundary doubles back on itself
        or self-intersects (the message names the two edges); a non-convex polygon
        has more than :data:`MAX_SIMPLE_VERTICES` vertices.
    """
    v = _as_vertices(vertices)
    keep = _significant(v)
    if keep.size < 3:
        raise _no_area()
    v = v[keep]
    u = _unit(v)
    _check_area(u)
    # Convex (left turns everywhere, winding once, either way round): no O(K^2) checks.
    try:
        return Polygon(v)
    except InvalidInputError:
        pass
    if v.shape[0] > MAX_SIMPLE_VERTICES:
        raise InvalidInputError(
            f"a non-convex polygon may have at most {MAX_SIMPLE_VERTICES} vertices, "
            f"got {v.shape[0]}",
            ("vertices",),
        )
    _check_simple(u, keep)
    return SimplePolygon(v)


def polygon_shape(vertices: ArrayLike, yaw: float = 0.0) -> Polygon | SimplePolygon:
    """:func:`polygon` of body-frame ``vertices`` turned by a fixed ``yaw`` (rad), e.g.
    an obstacle's orientation: what a wire polygon becomes."""
    shape = polygon(vertices)
    return shape if yaw == 0.0 else shape.rotated(yaw)


def _no_area() -> InvalidInputError:
    return InvalidInputError(
        "vertices must enclose a non-zero area (they are collinear or repeated)",
        ("vertices",),
    )


def _check_area(u: FloatArray) -> None:
    """Refuse vertices on one line (``u`` at unit size)."""
    # The smaller singular value of the centred vertices: their spread off the best line.
    if np.linalg.svd(u - u.mean(axis=0), compute_uv=False)[-1] <= _MERGE_TOL:
        raise _no_area()


def _simple(v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Validated simple polygon: insignificant vertices dropped, counter-clockwise.
    Returns the vertices and their unit-size copy."""
    keep = _significant(v)
    if keep.size < 3:
        raise _no_area()
    v = v[keep]
    u = _unit(v)
    _check_area(u)
    if v.shape[0] > MAX_SIMPLE_VERTICES:
        raise InvalidInputError(
            f"a non-convex polygon may have at most {MAX_SIMPLE_VERTICES} vertices, "
            f"got {v.shape[0]}",
            ("vertices",),
        )
    _check_simple(u, keep)
    area = _shoelace(u)
    if abs(area) <= _MERGE_TOL:
        raise _no_area()
    if area < 0:
        return v[::-1].copy(), u[::-1].copy()
    return v.copy(), u


def _significant(v: FloatArray) -> IntArray:
    """Indices of the vertices that matter: repeats of the previous vertex and vertices
    going straight on (within ``_MERGE_TOL`` of their neighbours' chord) dropped."""
    keep = np.arange(v.shape[0])
    u = _unit(v)
    far = np.hypot(*(u - np.roll(u, 1, axis=0)).T) > _MERGE_TOL
    keep, u = keep[far], u[far]
    if keep.size < 3:
        return keep
    e = u - np.roll(u, 1, axis=0)  # into each vertex
    f = np.roll(e, -1, axis=0)  # out of it
    height = np.abs(_cross(e, f)) / np.maximum(np.hypot(*(e + f).T), _MERGE_TOL)
    straight = (height <= _MERGE_TOL) & (np.einsum("kj,kj->k", e, f) > 0)
    return keep[~straight]


def _check_simple(u: FloatArray, labels: IntArray) -> None:
    """Refuse a boundary that doubles back or whose non-adjacent edges meet or come
    within ``_TOUCH_TOL``; ``labels`` are the caller's indices of the vertices ``u``."""
    k = u.shape[0]
    e = np.roll(u, -1, axis=0) - u
    into = np.roll(e, 1, axis=0)
    height = np.abs(_cross(into, e)) / np.maximum(np.hypot(*(into + e).T), _MERGE_TOL)
    back = np.flatnonzero((height <= _TOUCH_TOL) & (np.einsum("kj,kj->k", into, e) < 0))
    if back.size:
        raise InvalidInputError(
            "vertices must form a simple polygon, but the boundary doubles back on itself "
            f"at vertex {labels[back[0]]}",
            ("vertices",),
        )
    i, j = np.triu_indices(k, 2)
    adjacent = (i == 0) & (j == k - 1)
    i, j = i[~adjacent], j[~adjacent]
    if i.size == 0:
        return
    a, b = u[i], u[(i + 1) % k]
    c, d = u[j], u[(j + 1) % k]
    o1, o2 = _cross(b - a, c - a), _cross(b - a, d - a)
    o3, o4 = _cross(d - c, a - c), _cross(d - c, b - c)
    proper = (o1 * o2 < 0) & (o3 * o4 < 0)
    gap = np.minimum(
        np.minimum(_point_segment(c, a, b), _point_segment(d, a, b)),
        np.minimum(_point_segment(a, c, d), _point_segment(b, c, d)),
    )
    bad = np.flatnonzero(proper | (gap <= _TOUCH_TOL))
    if bad.size:
        p, q = int(i[bad[0]]), int(j[bad[0]])
        raise InvalidInputError(
            "vertices must form a simple polygon, but it self-intersects: the edge from "
            f"vertex {labels[p]} to {labels[(p + 1) % k]} meets the edge from vertex "
            f"{labels[q]} to {labels[(q + 1) % k]}",
            ("vertices",),
        )


def _point_segment(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distances (M,) from points p to segments a-b, all (M, 2)."""
    e = b - a
    length2 = np.sum(e * e, axis=-1)
    t = np.clip(np.einsum("mj,mj->m", p - a, e) / np.maximum(length2, 1e-300), 0.0, 1.0)
    return np.hypot(*(p - a - t[:, None] * e).T)


def _degenerate() -> InvalidInputError:
    return InvalidInputError(
        "vertices are too close to degenerate (nearly touching edges or needle-thin "
        "corners) to split into convex parts",
        ("vertices",),
    )


def _ear_clip(u: FloatArray) -> IntArray:
    """Triangles (K-2, 3) of the simple CCW polygon ``u`` (unit size), by ear clipping.

    Each step clips, among the ears (a tip turning left by more than ``_PART_TOL``
    whose closed triangle holds no other vertex, with a 1e-12 margin), the fattest
    one (largest area over squared longest side): well-shaped triangles.
    """
    idx = np.arange(u.shape[0])
    out = []
    while idx.size > 3:
        n = idx.size
        own = np.arange(n)
        p = u[idx]
        corners = p[np.stack([own - 1, own, (own + 1) % n])]  # (3, n, 2): prev, tip, next
        sides = corners[[1, 2, 0]] - corners  # (3, n, 2): prev->tip, tip->next, next->prev
        lengths = np.hypot(sides[..., 0], sides[..., 1])  # (3, n)
        tip = _cross(sides[0], sides[1])
        # Distance of every vertex q inside each side line of each candidate triangle.
        dist = _cross(sides[:, :, None, :], p[None, None, :, :] - corners[:, :, None, :])
        inside = np.all(dist >= -_MERGE_TOL * np.maximum(lengths, 1e-300)[..., None], axis=0)
        for shift in (-1, 0, 1):
            inside[own, (own + shift) % n] = False
        ok = (tip > _PART_TOL) & ~inside.any(axis=1)
        if not ok.any():
            raise _degenerate()
        fat = np.where(ok, tip / np.max(lengths, axis=0) ** 2, -np.inf)
        ear = int(np.argmax(fat))
        out.append((idx[ear - 1], idx[ear], idx[(ear + 1) % n]))
        idx = np.delete(idx, ear)
    a, b, c = u[idx]
    if _cross(b - a, c - b) <= _PART_TOL:
        raise _degenerate()
    out.append((idx[0], idx[1], idx[2]))
    tris = np.array(out, dtype=np.intp)
    area = 0.5 * np.sum(_cross(u[tris[:, 1]] - u[tris[:, 0]], u[tris[:, 2]] - u[tris[:, 0]]))
    if abs(area - _shoelace(u)) > 1e-9 * _shoelace(u):  # the ears tile the polygon
        raise _degenerate()
    return tris


def _merge_convex(u: FloatArray, triangles: IntArray) -> list[list[int]]:
    """Hertel-Mehlhorn: merge pieces across a diagonal whenever both its ends stay
    convex (turn left by more than ``_PART_TOL``), the largest merged piece first.
    Returns the pieces as CCW vertex-index lists."""
    pts = u.tolist()

    def turn(a: int, b: int, c: int) -> float:
        (ax, ay), (bx, by), (cx, cy) = pts[a], pts[b], pts[c]
        return (bx - ax) * (cy - by) - (by - ay) * (cx - bx)

    pieces = {t: [int(i) for i in tri] for t, tri in enumerate(triangles)}
    area = {t: turn(*p) for t, p in pieces.items()}  # twice the area
    while True:
        owner = {(p[k - 1], p[k]): t for t, p in pieces.items() for k in range(len(p))}
        best: tuple[float, int, int, list[int]] | None = None
        for (a, b), t in owner.items():
            s = owner.get((b, a))
            if s is None or t > s:  # a boundary edge, or a diagonal seen from its other side
                continue
            merged_area = area[t] + area[s]
            if best is not None and merged_area <= best[0]:
                continue
            pa, pb = pieces[t], pieces[s]
            # pa holds a -> b: roll it to run b ... a; pb holds b -> a: roll it to a ... b.
            ka, kb = pa.index(b), pb.index(a)
            run_a, run_b = pa[ka:] + pa[:ka], pb[kb:] + pb[:kb]
            if (
                turn(run_a[-2], a, run_b[1]) > _PART_TOL
                and turn(run_b[-2], b, run_a[1]) > _PART_TOL
            ):
                best = (merged_area, t, s, run_a + run_b[1:-1])
        if best is None:
            return list(pieces.values())
        merged_area, t, s, merged = best
        del pieces[s], area[s]
        pieces[t], area[t] = merged, merged_area


def _hull(v: FloatArray) -> Polygon:
    """Convex hull (Andrew's monotone chain) as a Polygon: vertices that Polygon would
    judge straight (within rounding of the hull line) are dropped."""
    u = _unit(v)
    order = np.lexsort((u[:, 1], u[:, 0]))

    def chain(points: IntArray) -> list[int]:
        out: list[int] = []
        for i in points:
            while (
                len(out) >= 2 and _cross(u[out[-1]] - u[out[-2]], u[i] - u[out[-1]]) <= _CONVEX_TOL
            ):
                out.pop()
            out.append(int(i))
        return out

    lower, upper = chain(order), chain(order[::-1])
    idx = lower[:-1] + upper[:-1]
    while True:
        try:
            return Polygon(v[idx])
        except InvalidInputError:  # a corner Polygon judges straight: drop the flattest
            w = u[idx]
            e = np.roll(w, -1, axis=0) - w
            idx.pop(int(np.argmin(_cross(np.roll(e, 1, axis=0), e))))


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
    """Radius of the smallest origin-centred disc containing a shape (m):
    ``shape.bounding_radius``."""
    return shape.bounding_radius


def inscribed_radius(shape: Shape) -> float:
    """Radius of the largest origin-centred disc inside a shape (m), 0 if the origin is
    not inside it: ``shape.inscribed_radius``."""
    return shape.inscribed_radius


def posed_vertices(
    polygon: Polygon | SimplePolygon, position: FloatArray, heading: FloatArray
) -> FloatArray:
    """World-frame vertices of ``polygon`` at many poses.

    Parameters
    ----------
    polygon : Polygon or SimplePolygon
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
