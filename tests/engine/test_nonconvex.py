"""Simple non-convex polygons: validation, convex decomposition, Monte Carlo geometry,
analytic bounds, grids and cost.

References, written here and independent of the engine's geometry:

- two polygons (vertex lists) meet iff two of their edges intersect (closed segments,
  orientation tests) or a vertex of one lies inside the other (crossing number); a
  circle meets a polygon iff its centre is inside or within the radius of an edge;
- the distance of a configuration from touching is judged by the smallest distance of
  a vertex (or a circle's centre, less its radius) to the other shape's boundary: a
  verdict within that of the contact can flip by rounding (1e-9 m: EXACT_TIE) or FCL's
  tolerance (2e-6 m: FCL_TIE), and such pairs are not compared;
- probabilities: plain Monte Carlo of the relative position (and heading) with the
  reference test, compared within 4 standard errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from occrisk_service.engine import fcl_adapter, geometry
from occrisk_service.engine.cost import work_estimate
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.geometry import (
    PosedRobot,
    part_plan,
    sampled_collisions,
    sampled_collisions_counted,
    sampled_collisions_fcl,
    signed_distance,
)
from occrisk_service.engine.grid import OccupancyGrid, overlapped_cells, sample_grid_collisions
from occrisk_service.engine.motion import LinearModel
from occrisk_service.engine.obstacles import (
    NONCONVEX_POLYGON_METHOD,
    NONCONVEX_ROUNDED_METHOD,
    NONCONVEX_TURNING_METHOD,
    Obstacle,
    analytic_collision,
)
from occrisk_service.engine.risk import MonteCarloOptions, Robot, World, assess
from occrisk_service.engine.shapes import (
    MAX_SIMPLE_VERTICES,
    Circle,
    Polygon,
    Shape,
    SimplePolygon,
    polygon,
    polygon_shape,
    rectangle,
    rotation,
)

from ..conftest import uncertainty
from .random_shapes import random_convex

EXACT_TIE = 1e-9
FCL_TIE = 2e-6

L_VERTICES = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
U_VERTICES = np.array([[0, 0], [3, 0], [3, 2], [2, 2], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)


def shoelace(v: np.ndarray) -> float:
    v = v - v.mean(axis=0)
    return 0.5 * float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))


def star(rng: np.random.Generator, k: int, size: float = 1.0) -> np.ndarray:
    """A random star-shaped polygon about the origin: k vertices at jittered angles."""
    angles = 2 * np.pi * (np.arange(k) + rng.uniform(0.1, 0.9, k)) / k
    radii = size * rng.uniform(0.25, 1.0, k)
    return np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])


def random_nonconvex(kind: str, rng: np.random.Generator) -> SimplePolygon:
    """An L, a U or a random star (5-12 vertices, or 30-40 for a "bigstar"), scaled,
    turned and offset (the body origin is sometimes outside the shape)."""
    size = 10 ** rng.uniform(-1.0, 0.0)
    while True:
        if kind in ("star", "bigstar"):
            v = star(
                rng, int(rng.integers(5, 13) if kind == "star" else rng.integers(30, 41)), size
            )
        else:
            base = L_VERTICES if kind == "L" else U_VERTICES
            v = (base - base.mean(axis=0)) * size / np.ptp(base) * rng.uniform(0.8, 1.6)
        v = v @ rotation(rng.uniform(-np.pi, np.pi)).T + rng.normal(0, 0.3 * size, 2)
        shape = polygon(v)
        if isinstance(shape, SimplePolygon):  # a star may come out convex: draw again
            return shape


def random_shape(kind: str, rng: np.random.Generator) -> Shape:
    if kind in ("L", "U", "star", "bigstar"):
        return random_nonconvex(kind, rng)
    return random_convex(kind, rng, max_points=8, min_area=1e-2)


# --------------------------------------------------------------------------- reference


def world(shape: Shape, positions: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """(M, K, 2) world vertices of a polygon at poses (M, 2) + (M,)."""
    c, s = np.cos(headings)[:, None], np.sin(headings)[:, None]
    v = shape.vertices
    return np.stack(
        [
            positions[:, None, 0] + c * v[:, 0] - s * v[:, 1],
            positions[:, None, 1] + s * v[:, 0] + c * v[:, 1],
        ],
        axis=-1,
    )


def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )


def segments_meet(p1, p2, q1, q2) -> np.ndarray:
    """Closed segments p1-p2 and q1-q2 (broadcast (..., 2)) intersect."""
    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    cross = (d1 * d2 <= 0) & (d3 * d4 <= 0)
    boxes = np.all(
        (np.minimum(p1, p2) <= np.maximum(q1, q2)) & (np.minimum(q1, q2) <= np.maximum(p1, p2)),
        axis=-1,
    )
    return cross & boxes


def inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Crossing number: points (M, P, 2) in polygons (M, K, 2) (boundary either way)."""
    a = poly[:, None, :, :]
    b = np.roll(poly, -1, axis=1)[:, None, :, :]
    p = points[:, :, None, :]
    straddles = (a[..., 1] > p[..., 1]) != (b[..., 1] > p[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[..., 0] + (p[..., 1] - a[..., 1]) * (b[..., 0] - a[..., 0]) / (b[..., 1] - a[..., 1])
    return np.sum(straddles & (x > p[..., 0]), axis=-1) % 2 == 1


def boundary_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distances (M, P) from points (M, P, 2) to the boundaries of polygons (M, K, 2)."""
    a = poly[:, None, :, :]
    e = np.roll(poly, -1, axis=1)[:, None, :, :] - a
    rel = points[:, :, None, :] - a
    t = np.clip(np.sum(rel * e, axis=-1) / np.sum(e * e, axis=-1), 0, 1)
    return np.linalg.norm(rel - t[..., None] * e, axis=-1).min(axis=-1)


def reference(
    robot: Shape,
    positions: np.ndarray,
    headings: np.ndarray,
    obstacle: Shape,
    centres: np.ndarray,
    margins: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """(hit, margin), each (M,), for the robot at poses and the obstacle at centres
    (margin None unless ``margins``)."""
    if isinstance(robot, Circle) and isinstance(obstacle, Circle):
        gap = np.linalg.norm(positions - centres, axis=-1) - robot.radius - obstacle.radius
        return gap <= 0, np.abs(gap)
    if isinstance(robot, Circle) or isinstance(obstacle, Circle):
        disc, poly = (robot, obstacle) if isinstance(robot, Circle) else (obstacle, robot)
        assert isinstance(disc, Circle)
        if isinstance(robot, Circle):
            centre, verts = positions, world(poly, centres, np.zeros(len(centres)))
        else:
            centre, verts = centres, world(poly, positions, headings)
        d = boundary_distance(centre[:, None, :], verts)[:, 0]
        hit = inside(centre[:, None, :], verts)[:, 0] | (d <= disc.radius)
        return hit, np.abs(d - disc.radius)
    a = world(robot, positions, headings)
    b = world(obstacle, centres, np.zeros(len(centres)))
    a1, b1 = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    crossing = segments_meet(
        a[:, :, None, :], a1[:, :, None, :], b[:, None, :, :], b1[:, None, :, :]
    ).any(axis=(1, 2))
    hit = crossing | inside(a[:, :1], b)[:, 0] | inside(b[:, :1], a)[:, 0]
    if not margins:
        return hit, None
    margin = np.minimum(boundary_distance(a, b).min(axis=1), boundary_distance(b, a).min(axis=1))
    return hit, margin


def scene(
    robot: Shape, obstacle: Shape, rng: np.random.Generator, n: int = 10, steps: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Poses (n, steps, 3) and centres (n, 2): 40% of the pairs with a vertex (or a
    circle's nearest point) at a signed gap of 1e-8 .. 3e-2 m from an edge of the other
    shape; 30% with a point of one shape in a pocket (hull minus shape) of the other;
    the rest at random within the summed bounding radii."""
    centres = rng.uniform(-20, 20, (n, 2))
    headings = rng.uniform(-10, 10, (n, steps))
    reach = robot.bounding_radius + obstacle.bounding_radius
    rel = rng.uniform(-1.1, 1.1, (n, steps, 2)) * reach
    for s in range(n):
        for t in range(steps):
            u = rng.random()
            if u < 0.4:
                rel[s, t] = near_contact(robot, headings[s, t], obstacle, rng)
            elif u < 0.7:
                rel[s, t] = in_pocket(robot, headings[s, t], obstacle, rng, rel[s, t])
    positions = centres[:, None, :] + rel
    return np.concatenate([positions, headings[..., None]], axis=-1), centres


def pocket(shape: Shape, rng: np.random.Generator) -> np.ndarray | None:
    """A random point (body frame) in the shape's hull but not in the shape."""
    if shape.is_convex:
        return None
    lo, hi = shape.hull.vertices.min(axis=0), shape.hull.vertices.max(axis=0)
    p = rng.uniform(lo, hi, (500, 2))
    ok = np.flatnonzero((signed_distance(p, shape.hull) < 0) & (signed_distance(p, shape) > 0))
    return p[ok[0]] if ok.size else None


def in_pocket(
    robot: Shape, heading: float, obstacle: Shape, rng: np.random.Generator, default: np.ndarray
) -> np.ndarray:
    """A relative position putting a random point of one shape (a vertex, or the centre
    of a circle) in a pocket of the other."""
    rot = rotation(heading)

    def own(x: Shape) -> np.ndarray:
        return np.zeros(2) if isinstance(x, Circle) else x.vertices[rng.integers(x.vertex_count)]

    if rng.random() < 0.5:
        q = pocket(obstacle, rng)  # robot point at q in the obstacle frame
        return default if q is None else q - rot @ own(robot)
    q = pocket(robot, rng)  # obstacle point at R q + p - c
    return default if q is None else own(obstacle) - rot @ q


def edge_point(shape: Shape, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random boundary point and its outward normal (body frame)."""
    if isinstance(shape, Circle):
        u = rotation(rng.uniform(-np.pi, np.pi))[:, 0]
        return shape.radius * u, u
    v = shape.vertices
    k = int(rng.integers(len(v)))
    e = v[(k + 1) % len(v)] - v[k]
    return v[k] + rng.uniform() * e, np.array([e[1], -e[0]]) / np.linalg.norm(e)


def near_contact(
    robot: Shape, heading: float, obstacle: Shape, rng: np.random.Generator
) -> np.ndarray:
    delta = rng.choice([-1.0, 1.0]) * 10 ** rng.uniform(-8, -1.5)
    rot = rotation(heading)
    if rng.random() < 0.5 or isinstance(robot, Circle):  # robot point at an obstacle edge
        q, m = edge_point(obstacle, rng)
        if isinstance(robot, Circle):
            return q + (delta + robot.radius) * m
        v = robot.vertices[int(rng.integers(robot.vertex_count))]
        return q + delta * m - rot @ v
    q, m = edge_point(robot, rng)  # obstacle point at a robot edge
    if isinstance(obstacle, Circle):
        return -(rot @ (q + (delta + obstacle.radius) * m))
    w = obstacle.vertices[int(rng.integers(obstacle.vertex_count))]
    return w - rot @ (q + delta * m)


def flat(poses: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, ...]:
    steps = poses.shape[1]
    return (
        poses[..., :2].reshape(-1, 2),
        poses[..., 2].reshape(-1),
        np.repeat(centres, steps, axis=0),
    )


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("vertices", "words"),
    [
        ([[0, 0], [2, 2], [2, 0], [0, 2]], "self-intersects: the edge from vertex 0 to 1"),
        # A pentagram turns left at every vertex but winds twice.
        (
            [[math.cos(a), math.sin(a)] for a in np.arange(5) * 4 * math.pi / 5],
            "self-intersects",
        ),
        # Vertex 4 lies on the edge 1-2: the boundary touches itself.
        ([[0, 0], [2, 0], [2, 2], [1, 2], [2, 1], [0, 2]], "self-intersects"),
        ([[0, 0], [2, 0], [2, 2], [1, 0.5 + 1e-11], [2, 1], [0, 2]], "self-intersects"),
        ([[0, 0], [2, 0], [2, 1], [2, 0.5], [0, 2]], "doubles back"),
        ([[0, 0], [1, 1], [2, 2]], "non-zero area"),
        ([[0, 0], [2, 0], [1, 0], [3, 0]], "non-zero area"),
        ([[1, 1], [1, 1], [1, 1], [1, 1]], "non-zero area"),
        ([[0, 0], [1, 0]], r"shape \(K, 2\)"),
        ([[0, 0], [1, 0], [np.nan, 1]], "finite"),
    ],
)
def test_invalid_polygons_are_refused_with_a_clear_message(vertices, words):
    with pytest.raises(InvalidInputError, match=words) as info:
        polygon(vertices)
    assert info.value.loc == ("vertices",)


def test_a_pentagram_is_not_a_convex_polygon():
    pentagram = [[math.cos(a), math.sin(a)] for a in np.arange(5) * 4 * math.pi / 5]
    with pytest.raises(InvalidInputError, match="convex"):
        Polygon(np.array(pentagram))


def test_convex_input_is_still_a_polygon_and_non_convex_a_simple_polygon():
    square = polygon([[0, 0], [0, 1], [1, 1], [1, 0]])  # clockwise
    assert isinstance(square, Polygon) and square.area == pytest.approx(1.0)
    # Repeated vertices and vertices on an edge change nothing: dropped.
    padded = polygon([[0, 0], [0.5, 0], [1, 0], [1, 0], [1, 1], [0, 1]])
    assert isinstance(padded, Polygon) and padded.vertex_count == 4
    assert isinstance(polygon([[np.cos(a), np.sin(a)] for a in np.arange(100) / 16]), Polygon)
    shape = polygon(L_VERTICES[::-1])  # clockwise
    assert isinstance(shape, SimplePolygon) and not shape.is_convex
    assert shoelace(shape.vertices) == pytest.approx(3.0)  # made counter-clockwise
    assert shape.vertex_count == 6
    with pytest.raises(InvalidInputError, match="at most 64"):
        polygon(star(np.random.default_rng(0), MAX_SIMPLE_VERTICES + 1))
    assert isinstance(polygon(star(np.random.default_rng(1), MAX_SIMPLE_VERTICES)), SimplePolygon)


def test_polygon_shape_turns_the_shape_and_its_parts():
    for vertices, cls in ((L_VERTICES, SimplePolygon), ([[0, 0], [1, 0], [0, 1]], Polygon)):
        turned = polygon_shape(vertices, 0.7)
        assert isinstance(turned, cls)
        np.testing.assert_allclose(turned.vertices, polygon(vertices).vertices @ rotation(0.7).T)
        for part, base in zip(turned.convex_parts, polygon(vertices).convex_parts, strict=True):
            np.testing.assert_allclose(part.vertices, base.vertices @ rotation(0.7).T)
    assert polygon_shape(L_VERTICES).vertices.tolist() == L_VERTICES.tolist()


# --------------------------------------------------------------------------- decomposition


def decomposition_cases() -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    comb = [[0, 0], [5, 0], [5, 2]]
    for k in range(4, -1, -1):  # teeth pointing up
        comb += [[k + 0.8, 2], [k + 0.8, 1], [k + 0.2, 1], [k + 0.2, 2]]
    comb.append([0, 2])
    stars = []
    while len(stars) < 40:
        v = star(rng, int(rng.integers(5, 65)))
        if not polygon(v).is_convex:
            stars.append(v)
    spiral = [
        [0, 0], [4, 0], [4, 4], [1, 4], [1, 2], [2, 2], [2, 3], [3, 3], [3, 1], [0, 1]
    ]  # fmt: skip
    return [
        L_VERTICES,
        U_VERTICES,
        np.array(comb),
        np.array(spiral, dtype=float),
        1e-4 * L_VERTICES + 1e5,  # small and far from the origin
        *stars,
    ]


@pytest.mark.parametrize("vertices", decomposition_cases(), ids=lambda v: f"{len(v)}")
def test_the_convex_parts_tile_the_polygon(vertices):
    shape = polygon(vertices)
    assert isinstance(shape, SimplePolygon)
    v = shape.vertices
    area = shoelace(v)
    parts = shape.convex_parts
    assert sum(p.area for p in parts) == pytest.approx(area, rel=1e-12)
    assert [p.area for p in parts] == sorted((p.area for p in parts), reverse=True)
    rng = np.random.default_rng(len(v))
    for part in parts:
        assert isinstance(part, Polygon)  # convex, counter-clockwise (validated)
        assert shoelace(part.vertices) > 0
        # Its vertices are the polygon's, and its points lie inside the polygon: with the
        # areas summing up, the parts tile the polygon (overlaps would leave a gap).
        assert all(np.any(np.all(p == v, axis=1)) for p in part.vertices)
        w = rng.dirichlet(np.ones(part.vertex_count), 200) @ part.vertices
        assert inside(w[None], v[None]).all()
    # At most four times the fewest convex parts, which is at least r / 2 + 1 for r
    # reflex vertices... and never more than the triangles.
    e = np.roll(v, -1, axis=0) - v
    reflex = int(
        np.sum(e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, 0)[:, 0] < 0)
    )
    assert len(parts) <= min(len(v) - 2, 4 * (reflex + 1))
    tri = v[shape.triangles]
    assert shape.triangles.shape == (len(v) - 2, 3)
    assert np.all(orient(tri[:, 0], tri[:, 1], tri[:, 2]) > 0)
    assert 0.5 * np.sum(orient(tri[:, 0], tri[:, 1], tri[:, 2])) == pytest.approx(area, rel=1e-12)
    hull = ConvexHull(v)
    assert shape.hull.area == pytest.approx(hull.volume, rel=1e-12)
    assert len(shape.hull.vertices) == len(hull.vertices)


def test_an_l_splits_into_two_convex_parts():
    shape = polygon(L_VERTICES)
    assert len(shape.convex_parts) == 2
    assert shape.hull.vertex_count == 5


def test_radii_of_non_convex_polygons():
    # Origin inside the L's corner square: the nearest edge is 0.25 away.
    shape = polygon(L_VERTICES - 0.25)
    assert shape.inscribed_radius == pytest.approx(0.25)
    assert shape.bounding_radius == pytest.approx(np.hypot(1.75, 0.75))
    # Origin in the U's notch (outside the shape): no inscribed disc.
    assert polygon(U_VERTICES - [1.5, 1.5]).inscribed_radius == 0.0
    # Brute force over random offsets: the distance to the boundary if inside, else 0.
    rng = np.random.default_rng(3)
    for _ in range(50):
        v = star(rng, 9) + rng.normal(0, 0.3, 2)
        shape = polygon(v)
        v = shape.vertices
        d = boundary_distance(np.zeros((1, 1, 2)), v[None])[0, 0]
        expected = d if inside(np.zeros((1, 1, 2)), v[None])[0, 0] else 0.0
        assert shape.inscribed_radius == pytest.approx(expected, abs=1e-15)
        assert shape.bounding_radius == pytest.approx(np.max(np.linalg.norm(v, axis=1)))


def test_signed_distance_of_a_non_convex_polygon():
    shape = polygon(L_VERTICES)
    points = np.array([[0.5, 0.5], [1.5, 1.5], [1.0, 1.0], [3.0, 0.5], [0.5, 1.9]])
    np.testing.assert_allclose(
        signed_distance(points, shape), [-0.5, 0.5, 0.0, 1.0, -0.1], atol=1e-15
    )


# --------------------------------------------------------------------------- Monte Carlo

PAIRS = [
    ("L", "circle"),
    ("L", "rectangle"),
    ("U", "hull"),
    ("star", "rectangle"),
    ("circle", "U"),
    ("rectangle", "star"),
    ("hull", "L"),
    ("L", "star"),
    ("U", "U"),
    ("star", "star"),
    ("bigstar", "bigstar"),
]


def compare(robot_kind: str, obstacle_kind: str, seed: int, tie: float, fcl: bool):
    """Run sampled_collisions (or the FCL reference) on random scenes; yield per shape
    pair (robot, obstacle, poses, centres, result, (hit, margin))."""
    rng = np.random.default_rng([PAIRS.index((robot_kind, obstacle_kind)), seed])
    for _ in range(12):  # 12 shape pairs x 100 poses
        robot_shape = random_shape(robot_kind, rng)
        obstacle_shape = random_shape(obstacle_kind, rng)
        poses, centres = scene(robot_shape, obstacle_shape, rng)
        posed = PosedRobot(robot_shape, poses)
        if fcl:
            result = sampled_collisions_fcl(posed, obstacle_shape, centres)
        else:
            result = sampled_collisions_counted(posed, obstacle_shape, centres)
        ref = reference(
            robot_shape, *flat(poses, centres)[:2], obstacle_shape, flat(poses, centres)[2]
        )
        yield robot_shape, obstacle_shape, poses, centres, result, ref


@pytest.mark.parametrize(("robot_kind", "obstacle_kind"), PAIRS)
def test_sampled_collisions_match_the_reference(robot_kind, obstacle_kind, monkeypatch):
    calls = []
    collide_posed = fcl_adapter.collide_posed

    def counting(*args):
        calls.append(len(args[1]))
        return collide_posed(*args)

    monkeypatch.setattr(fcl_adapter, "collide_posed", counting)
    compared = concave_misses = other_part_hits = queries = 0
    for robot_shape, obstacle_shape, poses, centres, result, (hit, margin) in compare(
        robot_kind, obstacle_kind, 5, EXACT_TIE, fcl=False
    ):
        got = result.hits.reshape(-1)
        tie = FCL_TIE if result.fcl_queries else EXACT_TIE
        clear = margin > tie
        bad = np.flatnonzero(clear & (got != hit))
        assert bad.size == 0, (robot_shape, obstacle_shape, poses.reshape(-1, 3)[bad[0]])
        compared += int(clear.sum())
        queries += result.fcl_queries
        assert result.fcl_queries == 0 or not part_plan(robot_shape, obstacle_shape).complete
        # The stages that matter are exercised: hulls meeting without the shapes, and
        # collisions that the largest parts alone do not find.
        hull_hit, _ = reference(
            robot_shape.hull,
            *flat(poses, centres)[:2],
            obstacle_shape.hull,
            flat(poses, centres)[2],
        )
        big = reference(
            robot_shape.convex_parts[0],
            *flat(poses, centres)[:2],
            obstacle_shape.convex_parts[0],
            flat(poses, centres)[2],
        )[0]
        concave_misses += int(np.sum(clear & hull_hit & ~hit))
        other_part_hits += int(np.sum(clear & hit & ~big))
    assert sum(calls) == queries  # every FCL query is counted
    assert compared >= 1000
    assert concave_misses >= 15 and other_part_hits >= 100
    if robot_kind == "bigstar":
        assert queries > 0  # too many part pairs for the budget: FCL settles the rest
    elif "star" not in (robot_kind, obstacle_kind):
        assert queries == 0  # every part pair fits the budget: exact, no FCL


@pytest.mark.parametrize(("robot_kind", "obstacle_kind"), PAIRS)
def test_what_the_parts_leave_goes_to_fcl(robot_kind, obstacle_kind, monkeypatch):
    """With no budget only the largest part pair is tried: the rest goes to FCL."""
    monkeypatch.setattr(geometry, "PART_PAIR_BUDGET", 0)
    compared = queries = 0
    for _, _, _, _, result, (hit, margin) in compare(
        robot_kind, obstacle_kind, 6, FCL_TIE, fcl=False
    ):
        clear = margin > FCL_TIE
        np.testing.assert_array_equal(result.hits.reshape(-1)[clear], hit[clear])
        compared += int(clear.sum())
        queries += result.fcl_queries
    assert compared >= 1000
    assert queries > 50


@pytest.mark.parametrize(("robot_kind", "obstacle_kind"), PAIRS)
def test_fcl_on_every_pair_matches_the_reference(robot_kind, obstacle_kind):
    """The FCL meshes (sheet plus walls) against the reference, beyond 2e-6 m."""
    compared = 0
    for _, _, _, _, hits, (hit, margin) in compare(robot_kind, obstacle_kind, 7, FCL_TIE, True):
        clear = margin > FCL_TIE
        np.testing.assert_array_equal(hits.reshape(-1)[clear], hit[clear])
        compared += int(clear.sum())
    assert compared >= 1000


def test_one_inside_the_other_is_a_collision_for_fcl_too():
    small_l = polygon(0.1 * L_VERTICES)
    big_l, u = polygon(L_VERTICES), polygon(U_VERTICES)
    cases = [
        (small_l, (0.3, 0.3), big_l, True),  # the small L deep inside the big one
        (big_l, (-0.3, -0.3), small_l, True),  # ... and the other way round
        (small_l, (1.4, 1.4), big_l, False),  # in the notch: hulls meet, shapes do not
        (rectangle(0.2, 0.2), (1.5, 1.5), u, False),
        (rectangle(0.2, 0.2), (0.5, 1.5), u, True),
        (Circle(0.1), (1.5, 1.5), u, False),
        (Circle(0.1), (0.5, 0.5), u, True),
        (Circle(5.0), (1.0, 1.0), u, True),  # U inside the disc
    ]
    for robot_shape, position, obstacle_shape, expected in cases:
        posed = PosedRobot(robot_shape, np.array([[[*position, 0.0]]]))
        for fn in (sampled_collisions, sampled_collisions_fcl):
            assert fn(posed, obstacle_shape, np.zeros((1, 2))).tolist() == [[expected]], fn


def test_convex_pairs_never_call_fcl_and_fcl_meshes_are_cached(monkeypatch):
    rng = np.random.default_rng(1)
    poses = np.concatenate([rng.normal(0, 0.5, (50, 4, 2)), rng.normal(0, 2, (50, 4, 1))], -1)
    robot = PosedRobot(rectangle(0.5, 0.3), poses)
    centres = rng.normal(0, 0.3, (50, 2))

    def refuse(*args):
        raise AssertionError("FCL ran for a convex pair")

    monkeypatch.setattr(fcl_adapter, "collide_posed", refuse)
    for shape in (Circle(0.2), rectangle(0.3, 0.3)):
        assert sampled_collisions_counted(robot, shape, centres).fcl_queries == 0
    monkeypatch.undo()
    star_a, star_b = (polygon(star(rng, 40)) for _ in range(2))
    assert not part_plan(star_a, star_b).complete
    fcl_adapter._CACHE.clear()
    first = sampled_collisions_counted(PosedRobot(star_a, poses), star_b, centres)
    assert first.fcl_queries > 0
    assert set(fcl_adapter._CACHE) == {star_a, star_b}
    built = {k: dict(v) for k, v in fcl_adapter._CACHE.items()}
    again = sampled_collisions_counted(PosedRobot(star_a, poses), star_b, centres)
    np.testing.assert_array_equal(first.hits, again.hits)
    assert all(fcl_adapter._CACHE[k] == v for k, v in built.items())  # the same objects


def test_part_plan_is_exhaustive_within_the_budget_and_ordered_by_area():
    shape_l, rect = polygon(L_VERTICES), rectangle(1, 1)
    plan = part_plan(shape_l, rect)
    assert plan.complete and len(plan.pairs) == 2 and plan.units == 2 * 25
    assert plan.pairs[0][0] is shape_l.convex_parts[0]
    assert part_plan(rect, rect) == geometry.PartPlan((), True, 0)
    big = polygon(star(np.random.default_rng(2), 64))
    plan = part_plan(big, big)
    assert not plan.complete and plan.units <= geometry.PART_PAIR_BUDGET
    products = [a.area * b.area for a, b in plan.pairs]
    assert products == sorted(products, reverse=True)


# --------------------------------------------------------------------------- analytic


def monte_carlo_truth(
    robot: Shape,
    obstacle: Shape,
    mean: np.ndarray,
    cov: np.ndarray,
    rng: np.random.Generator,
    n: int = 40_000,
    heading_sd: float = 0.0,
) -> tuple[float, float]:
    """P(shapes overlap) for r = p - c ~ N(mean, cov) (and heading ~ N(0, sd^2)) by
    plain Monte Carlo with the reference test; returns (estimate, standard error)."""
    r = rng.multivariate_normal(mean, cov, n)
    headings = rng.normal(0.0, heading_sd, n) if heading_sd else np.zeros(n)
    hits = np.zeros(n, dtype=bool)
    for start in range(0, n, 10_000):
        sl = slice(start, start + 10_000)
        hits[sl] = reference(robot, r[sl], headings[sl], obstacle, np.zeros_like(r[sl]), False)[0]
    p = hits.mean()
    return float(p), float(np.sqrt(max(p * (1 - p), 1.0 / n) / n))


ANALYTIC_CASES = {
    # name: robot, obstacle, robot turns, method
    "L vs rectangle": (polygon(L_VERTICES - 0.5), rectangle(0.8, 0.5, 0.3), False),
    "rectangle vs U": (rectangle(0.6, 0.4), polygon(U_VERTICES - [1.5, 1.0]), False),
    "L vs U": (polygon(0.5 * L_VERTICES - 0.2), polygon(U_VERTICES - [1.5, 1.0]), False),
    "circle vs U": (Circle(0.3), polygon(U_VERTICES - [1.5, 1.0]), False),
    "L vs circle": (polygon(L_VERTICES - 0.5), Circle(0.4), False),
    "turning L vs U": (polygon(0.5 * L_VERTICES - 0.2), polygon(U_VERTICES - [1.5, 1.0]), True),
    "turning L vs circle": (polygon(L_VERTICES - 0.5), Circle(0.4), True),
    "turning rectangle vs star": (
        rectangle(0.6, 0.3),
        polygon(star(np.random.default_rng(4), 9, 1.5)),
        True,
    ),
}
METHODS = {
    "L vs rectangle": NONCONVEX_POLYGON_METHOD,
    "rectangle vs U": NONCONVEX_POLYGON_METHOD,
    "L vs U": NONCONVEX_POLYGON_METHOD,
    "circle vs U": NONCONVEX_ROUNDED_METHOD,
    "L vs circle": NONCONVEX_ROUNDED_METHOD,
    "turning L vs U": NONCONVEX_TURNING_METHOD,
    "turning L vs circle": NONCONVEX_TURNING_METHOD,
    "turning rectangle vs star": NONCONVEX_TURNING_METHOD,
}


@pytest.mark.parametrize("name", list(ANALYTIC_CASES))
def test_analytic_bounds_bracket_the_monte_carlo_truth(name):
    robot, obstacle, turns = ANALYTIC_CASES[name]
    rng = np.random.default_rng(list(ANALYTIC_CASES).index(name))
    means = np.array([[0.0, 0.0], [0.0, 0.9], [1.2, 0.3], [-2.0, -1.5], [0.3, -0.6]])
    covs = np.array(
        [
            np.diag([0.05, 0.05]),
            np.diag([0.2, 0.02]),
            [[0.3, 0.1], [0.1, 0.1]],
            np.eye(2),
            np.diag([0.01, 0.2]),
        ]
    )
    result = analytic_collision(
        robot,
        means,
        covs,
        Obstacle("o", obstacle, np.zeros(2), np.zeros((2, 2))),
        robot_turns=turns,
    )
    assert result.kind == "upper_bound" and result.method == METHODS[name]
    assert result.lower_bound is not None
    assert np.all(result.lower_bound <= result.value)
    informative = 0
    for k in range(len(means)):
        truth, se = monte_carlo_truth(
            robot, obstacle, means[k], covs[k], rng, heading_sd=1.0 if turns else 0.0
        )
        assert result.lower_bound[k] <= truth + 4 * se, (k, result.lower_bound[k], truth, se)
        assert result.value[k] >= truth - 4 * se, (k, result.value[k], truth, se)
        informative += int(result.lower_bound[k] > 0.02 or result.value[k] < 0.98)
    assert informative >= 3
    assert np.any(result.lower_bound > 0.01)


def test_convex_shapes_keep_their_analytic_answers():
    rect = rectangle(0.6, 0.4)
    means, covs = np.array([[0.2, 0.1]]), np.array(np.diag([0.1, 0.1]))[None]
    exact = analytic_collision(
        rect,
        means,
        covs,
        Obstacle("o", rectangle(1, 1), np.zeros(2), np.zeros((2, 2))),
        robot_turns=False,
    )
    assert exact.kind == "exact"


def test_risk_assessment_with_non_convex_shapes():
    """End to end with an exact (linear) belief: the Monte Carlo per-step estimate lies
    within the analytic bounds (up to 4 SE), and trajectories in the U's notch count."""
    model = LinearModel(dt=0.1)
    unc = uncertainty(2, 2, cov0=np.diag([0.02, 0.02]), process_noise=np.diag([1e-3, 1e-3]))
    robot = Robot(model, unc, polygon(0.3 * L_VERTICES - 0.15))
    u = polygon(U_VERTICES - [1.5, 1.0])
    controls = np.tile([1.0, 0.0], (10, 1))
    # The robot drives through the U's notch, from its left arm to its right one.
    obstacles = (Obstacle("u", u, np.array([0.5, -0.5]), np.diag([0.01, 0.01])),)
    report = assess(
        robot, controls, World(obstacles), monte_carlo=MonteCarloOptions(samples=4000, seed=3)
    )
    series = report.obstacles[0].p_collision
    assert series.analytic_kind == "upper_bound" and series.analytic_lower_bound is not None
    assert series.monte_carlo is not None
    se = np.sqrt(np.maximum(series.monte_carlo * (1 - series.monte_carlo), 1 / 4000) / 4000)
    assert np.all(series.monte_carlo <= series.analytic + 4 * se)
    assert np.all(series.monte_carlo >= series.analytic_lower_bound - 4 * se)
    assert np.any((series.monte_carlo > 0.05) & (series.monte_carlo < 0.95))
    assert series.monte_carlo.min() < 0.5 * series.analytic[np.argmin(series.monte_carlo)]


# --------------------------------------------------------------------------- grids


def brute_cells(grid: OccupancyGrid, verts: np.ndarray) -> set[int]:
    """Cells (closed boxes) meeting the closed simple polygon ``verts`` (K, 2): a vertex
    in the box, a box corner in the polygon, or crossing edges."""
    boxes = grid.cell_bounds(np.arange(grid.n_cells))
    x0, y0, x1, y1 = boxes.T
    corners = np.stack([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], axis=0).transpose(2, 0, 1)
    vx, vy = verts[:, 0], verts[:, 1]
    v_in = np.any(
        (vx >= x0[:, None]) & (vx <= x1[:, None]) & (vy >= y0[:, None]) & (vy <= y1[:, None]),
        axis=1,
    )
    c_in = inside(corners, np.broadcast_to(verts, (len(boxes), *verts.shape))).any(axis=1)
    a, b = verts[None, :, None, :], np.roll(verts, -1, axis=0)[None, :, None, :]
    q1, q2 = corners[:, None, :, :], np.roll(corners, -1, axis=1)[:, None, :, :]
    e_in = segments_meet(a, b, q1, q2).any(axis=(1, 2))
    return {int(c) for c in np.flatnonzero(v_in | c_in | e_in)}


def test_grid_overlap_of_an_l_shaped_robot_matches_brute_force():
    grid = OccupancyGrid(np.array([-0.35, 0.2]), 0.25, 12, 9, np.zeros(108))
    # The L (kernel: its corner square, about which scaling nests the shapes).
    body = 0.4 * L_VERTICES - [0.2, 0.2]
    shape = polygon(body)
    kernel = np.array([0.0, 0.0])  # inside the corner square [-0.2, 0.2]^2
    rng = np.random.default_rng(11)
    poses = np.column_stack(
        [rng.uniform(0, 2.6, 300), rng.uniform(0.4, 2.2, 300), rng.uniform(-4, 4, 300)]
    )
    got = overlapped_cells(grid, shape, poses)
    hull_got = overlapped_cells(grid, shape.hull, poses)
    notch = 0
    for row, hull_row, pose in zip(got, hull_got, poses, strict=True):
        cells = {int(c) for c in row if c >= 0}
        turned = (body - kernel) @ rotation(pose[2]).T
        inner = brute_cells(grid, pose[:2] + kernel + (1 - 1e-9) * turned)
        outer = brute_cells(grid, pose[:2] + kernel + (1 + 1e-9) * turned)
        assert inner <= cells <= outer, (pose, inner - cells, cells - outer)
        notch += len({int(c) for c in hull_row if c >= 0} - cells)
    assert notch > 100  # cells in the hull but not under the L are left out


def test_grid_monte_carlo_of_an_l_is_that_of_its_parts():
    p = np.random.default_rng(2).uniform(0, 0.4, (9, 12))
    grid = OccupancyGrid(np.array([-0.35, 0.2]), 0.25, 12, 9, p.ravel())
    shape = polygon(0.4 * L_VERTICES - 0.2)
    rng = np.random.default_rng(5)
    poses = np.concatenate(
        [rng.uniform(0.3, 2.5, (500, 3, 2)), rng.uniform(-3, 3, (500, 3, 1))], -1
    )
    hits = sample_grid_collisions(grid, shape, poses, seed=9)
    by_part = np.zeros_like(hits)
    for part in shape.convex_parts:
        by_part |= sample_grid_collisions(grid, part, poses, seed=9)
    np.testing.assert_array_equal(hits, by_part)
    assert 0.05 < hits.mean() < 0.95


# --------------------------------------------------------------------------- cost


def test_cost_counts_parts_and_fcl_queries():
    def estimate(robot, obstacle):
        return work_estimate(
            robot, steps=20, state_dim=3, samples=10_000, obstacles=[obstacle], grids=[]
        )

    rect = rectangle(0.5, 0.5)
    shape_l = polygon(L_VERTICES)
    convex, mixed = estimate(rect, rect), estimate(shape_l, rect)
    assert convex.terms["fcl_queries"] == 0 and mixed.terms["fcl_queries"] == 0
    assert mixed.terms["collision_tests"] > convex.terms["collision_tests"]
    assert mixed.terms["analytic_evaluations"] > convex.terms["analytic_evaluations"]
    big = polygon(star(np.random.default_rng(2), 64))
    stars = estimate(big, big)
    assert stars.terms["fcl_queries"] == pytest.approx(0.25 * 10_000 * 21)
    assert stars.seconds("fcl_queries") > 0.5
