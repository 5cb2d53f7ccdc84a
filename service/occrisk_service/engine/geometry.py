"""Exact, vectorized collision tests of a robot at sampled poses against obstacles.

The robot's shape is posed by (x, y, heading); an obstacle's shape is posed at its
sampled centre with no extra rotation (its fixed yaw is already in its vertices). Shapes
are closed sets: touching counts as a collision. Between convex shapes (circles and
convex polygons):

- circle vs circle: the squared centre distance against the squared summed radii;
- circle vs polygon (either way round): the distance from the circle's centre,
  expressed in the polygon's body frame, to the polygon against the radius;
- polygon vs polygon: the separating-axis theorem on the edge normals of both.

A pair with a non-convex polygon (:class:`shapes.SimplePolygon`) is settled in stages,
each on the pairs the previous one left:

1. the convex HULLS, by the tests above: hulls apart, shapes apart (every miss);
2. pairs of CONVEX PARTS (``shape.convex_parts``; a convex shape is its own part), the
   largest first: a part pair that meets is a collision (sure hits). Part pairs are
   tested while their cost per pose stays within :data:`PART_PAIR_BUDGET` vertex-pair
   units (about one FCL query's time); when every part pair fits, the stage is
   complete and exact (the parts tile the shapes), and what is left are misses;
3. otherwise FCL, one query per pair left (triangle meshes, :mod:`fcl_adapter`).

:func:`sampled_collisions_counted` also reports the number of FCL queries; convex pairs
never make any.

:class:`PosedRobot` holds the per-pose work that does not depend on the obstacle
(cos/sin of the headings), computed once, on first use, and shared by every obstacle.
A bounding/inscribed-circle test first settles the clear-cut pairs so the exact tests
run only on the rest; they gather the cos/sin of those poses only and form every
rotated vertex or normal where it is used (gathering cached rotated polygons cost more
than the arithmetic they saved).
:func:`sampled_collisions_fcl` sends every pair through FCL instead: the reference.

Memory, for M = N (T+1) poses: a polygon robot caches 2 floats per pose (cos and sin
of its heading); each obstacle adds a few (M,) arrays and blocks of at most 8192
floats per array, never an (M, K_r, K_o) array. Two circles need only the (M,) result
and two blocks of about 32768 floats, reading the positions in place.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import fcl_adapter
from .shapes import Circle, ConvexShape, Polygon, Shape, SimplePolygon

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# The circle pre-test only sorts pairs into sure hits, sure misses and "ask the exact
# test"; widening its ambiguous band by a relative 1e-12 leaves every tie to the exact
# test instead of to the rounding of a squared distance.
_PAD = 1e-12
# Pairs per block of the exact tests: temporaries of (K, _BLOCK) floats stay in cache.
_BLOCK = 8192
# Poses per block of the circle-circle test: its two (rows, N) float temporaries stay in
# the per-core cache (256 kB each).
_ROW_BLOCK = 32768
#: Most vertex-pair units, sum over the part pairs tested of (1 + k_a)(1 + k_b) (k the
#: vertex count, 0 for a circle), spent per pose on convex-part tests: at the measured
#: 5-6 ns per unit and pose (parts rotated on the fly), ~14 us, about the time of one
#: FCL query (~15 us with its Python overhead).
PART_PAIR_BUDGET = 2500


class PosedRobot:
    """The robot's shape at sampled poses, with the per-pose work shared by every
    obstacle (computed lazily, once): positions, and for a polygon the cos and sin of
    every heading. ``vertices`` and ``edge_normals`` (world frame) are computed on
    request; the collision tests do not use them.

    Parameters
    ----------
    shape : Circle, Polygon or SimplePolygon
        The robot's body-frame shape.
    poses : array_like (N, T+1, 3)
        Sampled poses (x, y, heading) in m, m, rad: sample ``s`` at step ``t``. Finite.
        Not copied: do not modify the array while this object is in use (the cached
        per-pose quantities would go stale).

    Raises
    ------
    TypeError
        If ``shape`` is not a Circle or Polygon (or SimplePolygon).
    ValueError
        If ``poses`` does not have shape (N, T+1, 3) or is not finite.
    """

    shape: Shape
    poses: FloatArray

    def __init__(self, shape: Shape, poses: ArrayLike) -> None:
        if not isinstance(shape, Circle | Polygon | SimplePolygon):
            raise TypeError(
                f"shape must be a Circle or Polygon (or SimplePolygon), got {type(shape).__name__}"
            )
        p = np.asarray(poses, dtype=float)
        if p.ndim != 3 or p.shape[2] != 3:
            raise ValueError(f"poses must have shape (N, T+1, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("poses must be finite")
        p = p.view()
        p.setflags(write=False)  # a read-only view: the caches stay valid through it
        self.shape = shape
        self.poses = p

    @property
    def positions(self) -> FloatArray:
        """Body origins (N, T+1, 2) in the world frame (m), a view of ``poses``."""
        return self.poses[..., :2]

    @cached_property
    def vertices(self) -> FloatArray:
        """World-frame vertices (N, T+1, K, 2) of a polygon robot at every pose (m)."""
        ox, oy = self._offsets  # (K, M) each
        x, y = (a.reshape(-1) for a in self._planar)
        n, steps = self.poses.shape[:2]
        world = np.stack([ox + x, oy + y], axis=-1)  # (K, M, 2)
        return np.moveaxis(world, 0, 1).reshape(n, steps, ox.shape[0], 2)

    @property
    def edge_normals(self) -> FloatArray:
        """World-frame outward unit edge normals (N, T+1, K, 2) of a polygon robot:
        the body-frame ``shape.edge_normals`` rotated by each heading."""
        n, steps = self.poses.shape[:2]
        normals = self._normals.reshape(2, self._normals.shape[1], n, steps)
        return np.moveaxis(normals, (0, 1), (3, 2))

    # Internal layouts put the pose axis last and flat (M = N (T+1)): a reduction over
    # the few vertices (axis 0) then runs as K - 1 vectorized passes over contiguous
    # rows, and a subset of poses is one np.take on the last axis.

    @cached_property
    def _planar(self) -> FloatArray:
        """(2, N, T+1): contiguous x and y of the body origins."""
        return np.ascontiguousarray(np.moveaxis(self.poses[..., :2], -1, 0))

    @cached_property
    def _cos_sin(self) -> FloatArray:
        """(2, M): cos and sin of every heading, the only trigonometry per pose."""
        heading = self.poses[..., 2].reshape(-1)
        return np.stack([np.cos(heading), np.sin(heading)])

    def _rotated(self, body: FloatArray) -> FloatArray:
        """(2, K, M): body-frame vectors (K, 2) rotated by every heading."""
        c, s = self._cos_sin
        out = np.empty((2, body.shape[0], c.size))
        for k, (bx, by) in enumerate(body):  # K row passes, no (K, M) temporaries
            np.multiply(c, bx, out=out[0, k])
            out[0, k] -= by * s
            np.multiply(s, bx, out=out[1, k])
            out[1, k] += by * c
        return out

    @cached_property
    def _offsets(self) -> FloatArray:
        """(2, K, M): polygon vertices rotated by each heading (world axes, relative to
        the body origin; kept relative so that tests near a distant origin stay precise)."""
        return self._rotated(_polygon(self.shape).vertices)

    @cached_property
    def _normals(self) -> FloatArray:
        """(2, K, M): the polygon's outward unit edge normals rotated by each heading."""
        return self._rotated(_polygon(self.shape).edge_normals)


@dataclass(frozen=True)
class SampledCollisions:
    """What :func:`sampled_collisions_counted` found: ``hits`` (N, T+1) of bool and the
    number of FCL queries it made (0 unless a shape is non-convex)."""

    hits: BoolArray
    fcl_queries: int


@dataclass(frozen=True)
class PartPlan:
    """The convex-part pairs that stage 2 tests, in order, and whether they are all of
    them (then the stage is exact and no FCL query is needed). ``units`` is their cost
    per pose, sum of (1 + k_a)(1 + k_b)."""

    pairs: tuple[tuple[ConvexShape, ConvexShape], ...]
    complete: bool
    units: int


def part_plan(robot_shape: Shape, obstacle_shape: Shape) -> PartPlan:
    """The part pairs a pair of shapes gets in stage 2 (see the module docstring): by
    decreasing product of the parts' areas, while the summed units stay within
    :data:`PART_PAIR_BUDGET` (the largest pair always). Empty for two convex shapes."""
    if robot_shape.is_convex and obstacle_shape.is_convex:
        return PartPlan((), True, 0)
    pairs = sorted(
        ((a, b) for a in robot_shape.convex_parts for b in obstacle_shape.convex_parts),
        key=lambda ab: -ab[0].area * ab[1].area,
    )
    chosen: list[tuple[ConvexShape, ConvexShape]] = []
    units = 0
    for a, b in pairs:
        cost = (1 + a.vertex_count) * (1 + b.vertex_count)
        if chosen and units + cost > PART_PAIR_BUDGET:
            break
        chosen.append((a, b))
        units += cost
    return PartPlan(tuple(chosen), len(chosen) == len(pairs), units)


def sampled_collisions(robot: PosedRobot, obstacle_shape: Shape, centres: ArrayLike) -> BoolArray:
    """``hits`` (N, T+1) of :func:`sampled_collisions_counted` (same parameters and
    errors), without the count of FCL queries."""
    return sampled_collisions_counted(robot, obstacle_shape, centres).hits


def sampled_collisions_counted(
    robot: PosedRobot, obstacle_shape: Shape, centres: ArrayLike
) -> SampledCollisions:
    """Whether the robot at each sampled pose overlaps the obstacle at its sampled
    centre, and how many FCL queries that took.

    Exact for convex shapes (touching counts as collision), up to floating-point
    rounding, with no FCL: pairs whose bounding circles miss or whose inscribed circles
    meet are settled first; only the rest get the exact test. With a non-convex shape,
    the stages of the module docstring: hulls, convex parts, FCL for what is left (FCL
    is accurate to ~1e-6 m near contact).

    Parameters
    ----------
    robot : PosedRobot
        The robot's shape at its sampled poses (N, T+1, 3); reuse one object for all
        obstacles so the per-pose work is done once.
    obstacle_shape : Circle, Polygon or SimplePolygon
        The obstacle's body-frame shape (its fixed yaw applied), posed at each centre
        with no further rotation.
    centres : array_like (N, 2) or (N, T+1, 2)
        The obstacle centre of each sampled trajectory (m), drawn once per trajectory
        (a static obstacle), or at each state (a moving one: ``centres[s, t]``).

    Returns
    -------
    SampledCollisions
        ``hits`` (N, T+1) of bool, ``hits[s, t]``: robot at ``poses[s, t]`` overlaps
        the obstacle at ``centres[s]`` (or ``centres[s, t]``); ``fcl_queries``, the
        number of pairs sent to FCL (0 for convex pairs).

    Raises
    ------
    TypeError
        If ``obstacle_shape`` is not a Circle or Polygon (or SimplePolygon).
    ValueError
        If ``centres`` does not have shape (N, 2) or (N, T+1, 2), or is not finite.
    """
    c = _check(robot, obstacle_shape, centres)
    if isinstance(robot.shape, Circle) and isinstance(obstacle_shape, Circle):
        return SampledCollisions(_circles_meet(robot.poses, c, robot.shape, obstacle_shape), 0)
    x, y = robot._planar
    # The robot's origin relative to the obstacle centre: the obstacle frame up to its
    # (absent) rotation, and small numbers however far from the world origin.
    rx = x - (c[:, 0, None] if c.ndim == 2 else c[:, :, 0])
    ry = y - (c[:, 1, None] if c.ndim == 2 else c[:, :, 1])
    d2 = rx * rx
    d2 += ry * ry
    rs, os = robot.shape, obstacle_shape
    hits = _convex_hits(robot, rs.hull, os.hull, rx, ry, d2)
    if rs.is_convex and os.is_convex:
        return SampledCollisions(hits, 0)
    # The hulls meet at the poses `todo`: sure hits where the shapes' own inscribed discs
    # meet, then convex part pairs, then FCL.
    rx_flat, ry_flat, hits_flat = rx.reshape(-1), ry.reshape(-1), hits.reshape(-1)
    todo = np.flatnonzero(hits_flat)
    inner_r, inner_o = rs.inscribed_radius, os.inscribed_radius
    if inner_r > 0 and inner_o > 0:
        todo = todo[d2.reshape(-1)[todo] > ((inner_r + inner_o) * (1 - _PAD)) ** 2]
    hits_flat[todo] = False
    plan = part_plan(rs, os)
    for part_r, part_o in plan.pairs:
        if todo.size == 0:
            break
        found = np.zeros(todo.size, dtype=bool)
        for start in range(0, todo.size, _BLOCK):
            idx = todo[start : start + _BLOCK]
            found[start : start + idx.size] = _pair_meets(
                robot, part_r, part_o, idx, rx_flat[idx], ry_flat[idx]
            )
        hits_flat[todo[found]] = True
        todo = todo[~found]
    if plan.complete or todo.size == 0:
        return SampledCollisions(hits, 0)
    steps = robot.poses.shape[1]
    centre = c[todo // steps] if c.ndim == 2 else c.reshape(-1, 2)[todo]
    obstacle_poses = np.column_stack([centre, np.zeros(todo.size)])
    hits_flat[todo] = fcl_adapter.collide_posed(
        rs, robot.poses.reshape(-1, 3)[todo], os, obstacle_poses
    )
    return SampledCollisions(hits, int(todo.size))


def _circles_meet(poses: FloatArray, c: FloatArray, robot: Circle, obstacle: Circle) -> BoolArray:
    """(N, T+1): ``|p - c|^2 <= (r_robot + r_obstacle)^2`` at every pose, the circle-circle
    test of :func:`_convex_hits` (the same operations, so the same bits), in blocks.

    The positions are read where they lie (no copy): along the sample axis when it is
    the inner one in memory (the layout :func:`sampling.simulate_many` produces), else
    along the step axis; blocks of about :data:`_ROW_BLOCK` pairs keep the two
    temporaries cache-resident (the whole-array version was memory bound, ~2.5x slower).
    """
    hits = np.empty(poses.shape[:2], dtype=bool)
    xs, ys, out = poses[..., 0], poses[..., 1], hits
    cx, cy = (c[:, 0, None], c[:, 1, None]) if c.ndim == 2 else (c[..., 0], c[..., 1])
    if poses.strides[0] < poses.strides[1]:  # sample axis inner: go step by step
        xs, ys, out, cx, cy = xs.T, ys.T, out.T, cx.T, cy.T
    limit = (robot.radius + obstacle.radius) ** 2
    rows = max(1, _ROW_BLOCK // max(1, xs.shape[1]))
    buf_x, buf_y = np.empty((rows, xs.shape[1])), np.empty((rows, xs.shape[1]))
    for start in range(0, xs.shape[0], rows):
        block = slice(start, start + rows)
        k = min(rows, xs.shape[0] - start)
        rx, ry = buf_x[:k], buf_y[:k]
        # The robot origin relative to the obstacle centre, as in sampled_collisions_counted.
        np.subtract(xs[block], cx if cx.shape[0] == 1 else cx[block], out=rx)
        np.subtract(ys[block], cy if cy.shape[0] == 1 else cy[block], out=ry)
        rx *= rx
        ry *= ry
        rx += ry
        np.less_equal(rx, limit, out=out[block])
    return hits


def _convex_hits(
    robot: PosedRobot,
    rs: ConvexShape,
    os: ConvexShape,
    rx: FloatArray,
    ry: FloatArray,
    d2: FloatArray,
) -> BoolArray:
    """(N, T+1): whether the convex ``rs`` (the robot's shape or hull) at every pose
    meets the convex ``os`` at its centre; (rx, ry) the robot origin relative to it,
    d2 its squared distance."""
    if isinstance(rs, Circle) and isinstance(os, Circle):
        return d2 <= (rs.radius + os.radius) ** 2
    # Each shape lies inside its bounding disc about its origin and contains its
    # inscribed disc (when > 0), whatever its heading.
    outer = (rs.bounding_radius + os.bounding_radius) * (1 + _PAD)
    inner_r, inner_o = rs.inscribed_radius, os.inscribed_radius
    if inner_r > 0 and inner_o > 0:
        hits = d2 <= ((inner_r + inner_o) * (1 - _PAD)) ** 2
        ambiguous = (d2 <= outer**2) & ~hits
    else:
        ambiguous = d2 <= outer**2
        hits = np.zeros_like(ambiguous)
    todo = np.flatnonzero(ambiguous)
    rx_flat, ry_flat, hits_flat = rx.reshape(-1), ry.reshape(-1), hits.reshape(-1)
    # Blocks of pairs keep the exact tests' temporaries small (cache-resident), whatever
    # the number of ambiguous pairs.
    for start in range(0, todo.size, _BLOCK):
        idx = todo[start : start + _BLOCK]
        hits_flat[idx] = _pair_meets(robot, rs, os, idx, rx_flat[idx], ry_flat[idx])
    return hits


def _pair_meets(
    robot: PosedRobot,
    rs: ConvexShape,
    os: ConvexShape,
    idx: NDArray[np.intp],
    px: FloatArray,
    py: FloatArray,
) -> BoolArray:
    """Exact test of the convex ``rs`` (the robot's shape, hull or a convex part) at the
    poses ``idx`` against the convex ``os``; (px, py) the robot origin relative to the
    obstacle centre at those poses."""
    if isinstance(rs, Circle):
        if isinstance(os, Circle):
            return px * px + py * py <= (rs.radius + os.radius) ** 2
        return _disc_meets_polygon(px, py, os, rs.radius)
    # Only the headings' cos and sin are gathered (2 numbers per pose); every rotated
    # vertex or normal is formed from them where it is used.
    cos, sin = _pick(robot._cos_sin, idx)
    if isinstance(os, Circle):
        # The obstacle centre in the robot's body frame: R(-heading) (c - p), c - p = -r.
        qx = -(cos * px + sin * py)
        qy = sin * px - cos * py
        return _disc_meets_polygon(qx, qy, rs, os.radius)
    return _polygons_meet(rs, cos, sin, px, py, os)


def sampled_collisions_fcl(
    robot: PosedRobot, obstacle_shape: Shape, centres: ArrayLike
) -> BoolArray:
    """:func:`sampled_collisions` with every pair decided by FCL, one query each.

    The reference the tests and benchmarks compare against (~12 us per pair). Within
    ~1e-6 m of contact FCL may go either way (see :func:`fcl_adapter.collide_posed`).

    Parameters
    ----------
    robot : PosedRobot
        The robot's shape at its sampled poses (N, T+1, 3).
    obstacle_shape : Circle, Polygon or SimplePolygon
        The obstacle's body-frame shape, posed at each centre with no rotation.
    centres : array_like (N, 2) or (N, T+1, 2)
        The obstacle centre of each sampled trajectory (m), or at each state.

    Returns
    -------
    hits : array (N, T+1) of bool

    Raises
    ------
    TypeError
        If ``obstacle_shape`` is not a Circle or Polygon (or SimplePolygon).
    ValueError
        If ``centres`` does not have shape (N, 2) or (N, T+1, 2), or is not finite.
    """
    c = _check(robot, obstacle_shape, centres)
    n, steps = robot.poses.shape[:2]
    per_pose = np.repeat(c, steps, axis=0) if c.ndim == 2 else c.reshape(-1, 2)
    obstacle_poses = np.column_stack([per_pose, np.zeros(n * steps)])
    hits = fcl_adapter.collide_posed(
        robot.shape, robot.poses.reshape(-1, 3), obstacle_shape, obstacle_poses
    )
    return hits.reshape(n, steps)


def signed_distance(points: ArrayLike, shape: Shape) -> FloatArray:
    """Signed distance from points to a shape, in the shape's body frame.

    A disc of radius rho about a point meets the shape exactly when the distance is
    <= rho.

    Parameters
    ----------
    points : array_like (..., 2)
        Points in the shape's body frame (m).
    shape : Circle, Polygon or SimplePolygon

    Returns
    -------
    array (...)
        Distance (m) to the shape's boundary: positive outside, negative inside.

    Raises
    ------
    ValueError
        If ``points`` does not have shape (..., 2).
    """
    points = np.asarray(points, dtype=float)
    if points.ndim < 1 or points.shape[-1] != 2:
        raise ValueError(f"points must have shape (..., 2), got {points.shape}")
    if isinstance(shape, Circle):
        return np.linalg.norm(points, axis=-1) - shape.radius
    v = shape.vertices
    rel = points[..., None, :] - v  # (..., K, 2)
    # Outside: the nearest point of the boundary lies on some edge v_k -> v_k+1.
    edges = np.roll(v, -1, axis=0) - v
    along, length2 = np.einsum("...kj,kj->...k", rel, edges), np.sum(edges**2, axis=1)
    # An edge too short to square (1e-160 m) is a point: its nearest point is its start.
    t = np.clip(np.divide(along, length2, out=np.zeros_like(along), where=length2 > 0), 0, 1)
    gap = np.linalg.norm(rel - t[..., None] * edges, axis=-1).min(axis=-1)
    if not shape.is_convex:
        # Inside by the crossing number of a ray along +x (points on the boundary: gap 0).
        y0, y1 = rel[..., 1], rel[..., 1] - edges[:, 1]  # v_k - p and v_k+1 - p, negated
        straddles = (y0 < 0) != (y1 < 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = -rel[..., 0] + rel[..., 1] * edges[:, 0] / edges[:, 1]
        inside = np.sum(straddles & (x_cross > 0), axis=-1) % 2 == 1
        return np.where(inside, -gap, gap)
    inside_depth = np.max(np.einsum("...kj,kj->...k", rel, shape.edge_normals), axis=-1)
    return np.where(inside_depth <= 0, inside_depth, gap)


def _check(robot: PosedRobot, obstacle_shape: Shape, centres: ArrayLike) -> FloatArray:
    if not isinstance(obstacle_shape, Circle | Polygon | SimplePolygon):
        raise TypeError(
            "obstacle_shape must be a Circle or Polygon (or SimplePolygon), got "
            f"{type(obstacle_shape).__name__}"
        )
    c = np.asarray(centres, dtype=float)
    n, steps = robot.poses.shape[:2]
    if c.shape not in ((n, 2), (n, steps, 2)):
        raise ValueError(
            f"centres must have shape (N, 2) = ({n}, 2) or (N, T+1, 2) = ({n}, {steps}, 2), "
            f"got {c.shape}"
        )
    if not np.all(np.isfinite(c)):
        raise ValueError("centres must be finite")
    return c


def _pick(a: FloatArray, idx: NDArray[np.intp]) -> FloatArray:
    """The poses ``idx`` (last axis) of a cached array, C-contiguous: ``a[..., idx]``
    would lay the picked axis out first in memory and slow every later pass ~5x."""
    return np.take(a, idx, axis=-1)


def _polygon(shape: Shape) -> Polygon | SimplePolygon:
    if isinstance(shape, Circle):
        raise TypeError("the robot is a circle: it has no vertices or edge normals")
    return shape


def _disc_meets_polygon(
    px: FloatArray, py: FloatArray, polygon: Polygon, radius: float
) -> BoolArray:
    """Whether discs of ``radius`` about points (px, py) (M,), in the polygon's body
    frame, meet the closed polygon: inside it, or within ``radius`` of its boundary.

    One pass per edge over (M,) arrays; squared distances, so no square roots.
    """
    v = polygon.vertices
    edges = np.roll(v, -1, axis=0) - v
    length2 = np.sum(edges**2, axis=1)
    # An edge too short to square (1e-160 m) is a point: its nearest point is its start.
    inv_length2 = np.divide(1.0, length2, out=np.zeros_like(length2), where=length2 > 0)
    depth = np.full(px.shape, -np.inf)  # max over edges of the outward offset: <= 0 inside
    gap2 = np.full(px.shape, np.inf)  # squared distance to the nearest edge segment
    for (ax, ay), (ex, ey), (nx, ny), inv in zip(
        v, edges, polygon.edge_normals, inv_length2, strict=True
    ):
        dx, dy = px - ax, py - ay
        np.maximum(depth, dx * nx + dy * ny, out=depth)
        t = np.clip((dx * ex + dy * ey) * inv, 0.0, 1.0)
        gx, gy = dx - t * ex, dy - t * ey
        np.minimum(gap2, gx * gx + gy * gy, out=gap2)
    return (depth <= 0) | (gap2 <= radius * radius)


def _polygons_meet(
    robot_shape: Polygon,
    cos: FloatArray,
    sin: FloatArray,
    rx: FloatArray,
    ry: FloatArray,
    obstacle: Polygon,
) -> BoolArray:
    """Separating-axis test of a convex robot polygon at the selected poses against the
    obstacle polygon: ``cos, sin`` (M,) of the robot's headings; (rx, ry) (M,) the robot
    origin relative to the obstacle centre.

    Two convex polygons are disjoint iff on some edge normal of either the projections
    are disjoint: max of one < min of the other. Equality (touching) is no separation.
    Everything is measured relative to the robot origin (robot axes) or the obstacle
    centre (obstacle axes), so no projection carries a large world coordinate. An axis
    whose exact opposite is also an edge normal (a rectangle's) shares the projections
    of its twin: the minimum along -n is minus the maximum along n, exactly.
    """
    separated = np.zeros(rx.shape, dtype=bool)
    proj, low, high, along = (np.empty(rx.shape) for _ in range(4))
    # Robot axis j, world normal n = R nb_j: the robot's extent max_i n.(R v_i) =
    # max_i nb_j.v_i is the same at every heading (rotation keeps dot products); the
    # obstacle's vertices relative to the robot origin are w_i - r.
    robot_extent = _extents(robot_shape)
    w = obstacle.vertices  # obstacle vertices - obstacle centre (world axes)
    for j, twin in _axes(robot_shape.edge_normals):
        bx, by = robot_shape.edge_normals[j]
        nx = cos * bx - sin * by
        ny = sin * bx + cos * by
        _project(nx, ny, w, proj, low, high if twin is not None else None)
        np.multiply(nx, rx, out=along)
        along += ny * ry  # n . r
        separated |= low - along > robot_extent[j]
        if twin is not None:  # along -n: min is -max, -n . r is -along
            separated |= along - high > robot_extent[twin]
    # Obstacle axis k, fixed normal m: the robot's vertices relative to the obstacle
    # centre are r + R v_i, projected m.r + (R^T m).v_i.
    obstacle_extent = _extents(obstacle)
    v = robot_shape.vertices
    for k, twin in _axes(obstacle.edge_normals):
        mx, my = obstacle.edge_normals[k]
        ax = cos * mx + sin * my  # R^T m
        ay = cos * my - sin * mx
        _project(ax, ay, v, proj, low, high if twin is not None else None)
        np.multiply(rx, mx, out=along)
        along += ry * my  # m . r
        separated |= low + along > obstacle_extent[k]
        if twin is not None:
            separated |= -high - along > obstacle_extent[twin]
    return ~separated


def _extents(polygon: Polygon) -> FloatArray:
    """(K,): max over the vertices of their projection on each edge normal (body frame)."""
    return np.max(polygon.vertices @ polygon.edge_normals.T, axis=0)


def _axes(normals: FloatArray) -> list[tuple[int, int | None]]:
    """Separating axes to test: (k, twin) with ``twin`` the index of the normal exactly
    opposite to normal k (tested from the same projections), or None; each normal once."""
    out: list[tuple[int, int | None]] = []
    done: set[int] = set()
    for k, n in enumerate(normals):
        if k in done:
            continue
        opposite = np.flatnonzero(np.all(normals == -n, axis=1))
        twin = next((int(t) for t in opposite if t not in done and t != k), None)
        done.update([k] if twin is None else [k, twin])
        out.append((k, twin))
    return out


def _project(
    dx: FloatArray,
    dy: FloatArray,
    points: FloatArray,
    proj: FloatArray,
    low: FloatArray,
    high: FloatArray | None,
) -> None:
    """``low`` (and ``high``) (M,): min (max) over ``points`` (K, 2) of their projection
    on the directions (dx, dy) (M,); ``proj`` a scratch array."""
    for k, (x, y) in enumerate(points):
        np.multiply(dx, x, out=proj)
        proj += dy * y
        if k == 0:
            low[...] = proj
            if high is not None:
                high[...] = proj
        else:
            np.minimum(low, proj, out=low)
            if high is not None:
                np.maximum(high, proj, out=high)


__all__ = [
    "PART_PAIR_BUDGET",
    "PartPlan",
    "PosedRobot",
    "SampledCollisions",
    "part_plan",
    "sampled_collisions",
    "sampled_collisions_counted",
    "sampled_collisions_fcl",
    "signed_distance",
]
