"""Exact vectorized collision tests of sampled poses (engine.geometry).

Two references, both independent of the code under test:

- the exact signed separation of the two shapes: r = p - c against the Minkowski sum
  O + (-R(heading) V) of the polygonal parts (region.minkowski_sum), rounded by the
  circles' radii, through ``signed_distance`` (itself checked against dense sampling
  of the boundary). The tests must agree with its sign beyond 1e-9 m of contact.
- FCL (``sampled_collisions_fcl``), which is only accurate to ~1e-6 m near contact
  (measured here: FCL's own GJK, used for two polygons, reports overlaps up to 1.0e-6 m
  apart; libccd, used with a circle, misses overlaps up to 0.9e-6 m deep). Pairs are
  compared beyond 2e-6 m of touching, judged from signed distances of centres and
  vertices: for convex polygons the distance between disjoint ones is attained at a
  vertex of one, and a penetration of depth delta leaves some vertex within delta of
  the other's boundary, so the smallest |signed distance| of a vertex to the other
  polygon is at most the true separation or penetration.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from occrisk_service.engine import fcl_adapter, geometry
from occrisk_service.engine.gaussian import sample_normal
from occrisk_service.engine.geometry import (
    PosedRobot,
    sampled_collisions,
    sampled_collisions_fcl,
    signed_distance,
)
from occrisk_service.engine.motion import Unicycle
from occrisk_service.engine.region import minkowski_sum
from occrisk_service.engine.sampling import sample_trajectories
from occrisk_service.engine.shapes import (
    Circle,
    Polygon,
    Shape,
    bounding_radius,
    inscribed_radius,
    posed_vertices,
    rectangle,
    rotation,
)

from ..conftest import uncertainty
from .random_shapes import random_convex

#: Closer than this (m) to touching, the exact separation is not compared (rounding).
EXACT_TIE = 1e-9
#: Closer than this (m) to touching, FCL's verdict is not compared (see the docstring).
FCL_TIE = 2e-6

SHAPES = {
    "circle": Circle(0.3),
    "rectangle": rectangle(0.6, 0.25, yaw=0.4),
    "triangle": Polygon(np.array([[0.3, 0.0], [-0.2, 0.25], [-0.1, -0.3]])),
    "offset square": Polygon(np.array([[0.1, 0.1], [0.5, 0.1], [0.5, 0.5], [0.1, 0.5]])),
}

KINDS = ["circle", "rectangle", "hull"]


def random_shape(kind: str, rng: np.random.Generator) -> Shape:
    """A circle, a rectangle or the hull of 3-12 random points (:func:`random_convex`)."""
    return random_convex(kind, rng)


def support(shape: Shape, direction: np.ndarray) -> np.ndarray:
    """The point of ``shape`` (body frame) farthest along the unit ``direction``."""
    if isinstance(shape, Circle):
        return shape.radius * direction
    return shape.vertices[np.argmax(shape.vertices @ direction)]


def face(shape: Shape, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random boundary point of ``shape`` (body frame) and its outward unit normal."""
    if isinstance(shape, Circle):
        u = rotation(rng.uniform(-np.pi, np.pi))[:, 0]
        return shape.radius * u, u
    k = int(rng.integers(shape.vertices.shape[0]))
    a, b = shape.vertices[k], shape.vertices[(k + 1) % shape.vertices.shape[0]]
    return a + rng.uniform(0.0, 1.0) * (b - a), shape.edge_normals[k]


def near_contact_offset(
    robot: Shape, heading: float, obstacle: Shape, rng: np.random.Generator, closest: float
) -> np.ndarray:
    """A robot position relative to the obstacle centre that puts the shapes at a
    signed gap delta, |delta| log-uniform in ``closest`` .. 3e-2 m: a face of one shape
    (an edge or the circle) and the support point of the other in the opposite
    direction."""
    delta = rng.choice([-1.0, 1.0]) * 10 ** rng.uniform(np.log10(closest), -1.5)
    rot = rotation(heading)
    if rng.random() < 0.5:  # the obstacle's face, the robot's support point
        q, m = face(obstacle, rng)
        s = rot @ support(robot, rot.T @ -m)
        return q + delta * m - s
    q, m = face(robot, rng)
    q, m = rot @ q, rot @ m
    return support(obstacle, -m) - q - delta * m


def random_scene(
    robot: Shape,
    obstacle: Shape,
    rng: np.random.Generator,
    n: int = 10,
    steps: int = 10,
    closest: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray]:
    """Poses (n, steps, 3) and centres (n, 2): half the pairs near contact (gaps down
    to ``closest`` m), half at random within the summed bounding radii (where the exact
    test decides)."""
    centres = rng.uniform(-20, 20, (n, 2))
    headings = rng.uniform(-10, 10, (n, steps))
    reach = bounding_radius(robot) + bounding_radius(obstacle)
    rel = rng.uniform(-1.1, 1.1, (n, steps, 2)) * reach
    for s in range(n):
        for t in range(steps):
            if rng.random() < 0.5:
                rel[s, t] = near_contact_offset(robot, headings[s, t], obstacle, rng, closest)
    positions = centres[:, None, :] + rel
    return np.concatenate([positions, headings[..., None]], axis=-1), centres


def rotate(points: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Points (..., 2) rotated by angle (...) counter-clockwise."""
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    x, y = points[..., :1], points[..., 1:]
    return np.concatenate([c * x - s * y, s * x + c * y], axis=-1)


def contact_margin(
    robot: Shape, poses: np.ndarray, obstacle: Shape, centres: np.ndarray
) -> np.ndarray:
    """(N, T+1): a lower bound on how far each pair is from touching (m), exact when
    a circle is involved or the shapes are disjoint (see the module docstring)."""
    rel = poses[..., :2] - centres[:, None, :]  # robot origin in the obstacle frame
    heading = poses[..., 2]
    local = rotate(-rel, -heading)  # obstacle centre in the robot frame
    if isinstance(robot, Circle) and isinstance(obstacle, Circle):
        return np.abs(np.linalg.norm(rel, axis=-1) - robot.radius - obstacle.radius)
    if isinstance(robot, Circle):
        return np.abs(signed_distance(rel, obstacle) - robot.radius)
    if isinstance(obstacle, Circle):
        return np.abs(signed_distance(local, robot) - obstacle.radius)
    n, steps = heading.shape
    robot_world = posed_vertices(robot, poses[..., :2].reshape(-1, 2), heading.reshape(-1))
    robot_in_obstacle = robot_world.reshape(n, steps, -1, 2) - centres[:, None, None, :]
    heading_k = np.broadcast_to(heading[..., None], (n, steps, obstacle.vertices.shape[0]))
    obstacle_in_robot = local[..., None, :] + rotate(
        np.broadcast_to(obstacle.vertices, (n, steps, *obstacle.vertices.shape)), -heading_k
    )
    return np.minimum(
        np.abs(signed_distance(robot_in_obstacle, obstacle)).min(axis=-1),
        np.abs(signed_distance(obstacle_in_robot, robot)).min(axis=-1),
    )


def separation(robot: Shape, poses: np.ndarray, obstacle: Shape, centres: np.ndarray) -> np.ndarray:
    """(N, T+1): exact signed separation (m) of each pair, > 0 apart, <= 0 overlapping:
    the signed distance of r = p - c to O + (-R(heading) V) minus the circles' radii."""
    out = np.empty(poses.shape[:2])
    for s in range(poses.shape[0]):
        for t in range(poses.shape[1]):
            r = poses[s, t, :2] - centres[s]
            rounding = sum(x.radius for x in (robot, obstacle) if isinstance(x, Circle))
            parts = [
                x.vertices @ rotation(a).T * sign
                for x, a, sign in ((obstacle, 0.0, 1), (robot, poses[s, t, 2], -1))
                if isinstance(x, Polygon)
            ]
            if not parts:
                out[s, t] = np.linalg.norm(r) - rounding
                continue
            region = parts[0] if len(parts) == 1 else minkowski_sum(*parts)
            out[s, t] = float(signed_distance(r, Polygon(region))) - rounding
    return out


@pytest.mark.parametrize("obstacle_kind", KINDS)
@pytest.mark.parametrize("robot_kind", KINDS)
def test_random_convex_pairs_agree_with_the_exact_separation(robot_kind, obstacle_kind):
    """Near contact down to 1e-8 m, beyond FCL's accuracy: the tests are exact."""
    rng = np.random.default_rng([KINDS.index(robot_kind), KINDS.index(obstacle_kind), 13])
    compared, near = 0, 0
    for _ in range(20):  # 20 shape pairs x 100 poses = 2,000 pairs
        robot_shape = random_shape(robot_kind, rng)
        obstacle_shape = random_shape(obstacle_kind, rng)
        poses, centres = random_scene(robot_shape, obstacle_shape, rng, closest=1e-8)
        hits = sampled_collisions(PosedRobot(robot_shape, poses), obstacle_shape, centres)
        gap = separation(robot_shape, poses, obstacle_shape, centres)
        clear = np.abs(gap) > EXACT_TIE
        np.testing.assert_array_equal(hits[clear], gap[clear] <= 0)
        compared += int(clear.sum())
        near += int(np.sum(clear & (np.abs(gap) < 2e-6)))
    assert compared >= 1_950
    assert near >= 150  # many pairs closer to contact than FCL can judge


@pytest.mark.parametrize("robot_kind", ["rectangle", "hull"])
def test_contact_margin_bounds_the_distance_from_touching(robot_kind):
    """The oracle of the FCL comparison, checked for two polygons: the shapes overlap iff
    r = p - c lies in the Minkowski sum O + (-R(heading) V), and the signed distance of r
    to it is the exact separation (> 0) or penetration depth (< 0). The margin is at
    most its magnitude, and equal to it for disjoint shapes."""
    rng = np.random.default_rng([KINDS.index(robot_kind), 21])
    disjoint = 0
    for _ in range(10):
        robot_shape, obstacle_shape = random_shape(robot_kind, rng), random_shape("hull", rng)
        assert isinstance(robot_shape, Polygon) and isinstance(obstacle_shape, Polygon)
        poses, centres = random_scene(robot_shape, obstacle_shape, rng)
        margin = contact_margin(robot_shape, poses, obstacle_shape, centres)
        for s in range(poses.shape[0]):
            for t in range(poses.shape[1]):
                turned = robot_shape.vertices @ rotation(poses[s, t, 2]).T
                region = Polygon(minkowski_sum(obstacle_shape.vertices, -turned))
                d = float(signed_distance(poses[s, t, :2] - centres[s], region))
                assert margin[s, t] <= abs(d) + 1e-12
                if d > 0:
                    disjoint += 1
                    assert margin[s, t] == pytest.approx(d, rel=1e-9, abs=1e-12)
    assert disjoint > 200


@pytest.mark.parametrize("obstacle_kind", KINDS)
@pytest.mark.parametrize("robot_kind", KINDS)
def test_random_convex_pairs_agree_with_fcl(robot_kind, obstacle_kind):
    rng = np.random.default_rng([KINDS.index(robot_kind), KINDS.index(obstacle_kind), 11])
    agree, compared, near, hits = 0, 0, 0, 0
    for _ in range(40):  # 40 shape pairs x 100 poses = 4,000 pairs
        robot_shape = random_shape(robot_kind, rng)
        obstacle_shape = random_shape(obstacle_kind, rng)
        poses, centres = random_scene(robot_shape, obstacle_shape, rng)
        robot = PosedRobot(robot_shape, poses)
        fast = sampled_collisions(robot, obstacle_shape, centres)
        slow = sampled_collisions_fcl(robot, obstacle_shape, centres)
        assert fast.shape == poses.shape[:2] and fast.dtype == np.bool_
        margin = contact_margin(robot_shape, poses, obstacle_shape, centres)
        clear = margin > FCL_TIE
        bad = np.argwhere(clear & (fast != slow))
        assert bad.size == 0, (
            robot_shape,
            obstacle_shape,
            poses[tuple(bad[0])],
            fast[tuple(bad[0])],
        )
        agree += int(np.sum(clear & (fast == slow)))
        compared += int(clear.sum())
        near += int(np.sum(clear & (margin < 1e-3)))
        hits += int(fast[clear].sum())
    assert compared >= 3_800  # near ties are rare: almost every pair is compared
    assert agree == compared
    assert near >= 1_000  # many pairs within 1 mm of contact (but beyond 2e-6 m)
    assert 0.25 < hits / compared < 0.75  # hits and misses both well represented


@pytest.mark.parametrize(
    ("robot_shape", "position", "obstacle_shape", "hit"),
    [
        # Exactly representable contacts (heading 0): touching counts as collision.
        (Circle(2.0), (3.0, 4.0), Circle(3.0), True),
        (Circle(2.0), (3.0, 4.0 + 2**-30), Circle(3.0), False),
        (Circle(1.0), (2.0, 0.5), rectangle(2.0, 2.0), True),
        (Circle(1.0), (2.0 + 2**-30, 0.5), rectangle(2.0, 2.0), False),
        (Circle(1.0), (2.0, 2.0), rectangle(2.0, 2.0), False),  # the corner: sqrt(2) - 1 off
        (rectangle(2.0, 2.0), (2.0, 0.5), Circle(1.0), True),
        (rectangle(2.0, 2.0), (2.0 + 2**-30, 0.5), Circle(1.0), False),
        (rectangle(2.0, 2.0), (2.0, 0.5), rectangle(2.0, 2.0), True),  # edge on edge
        (rectangle(2.0, 2.0), (2.0, 2.0), rectangle(2.0, 2.0), True),  # corner on corner
        (rectangle(2.0, 2.0), (2.0 + 2**-30, 2.0), rectangle(2.0, 2.0), False),
        (rectangle(2.0, 2.0), (2.0, 2.0 + 2**-30), rectangle(2.0, 2.0), False),
    ],
)
def test_contact_is_a_collision(robot_shape, position, obstacle_shape, hit):
    poses = np.array([[[*position, 0.0]]])
    hits = sampled_collisions(PosedRobot(robot_shape, poses), obstacle_shape, np.zeros((1, 2)))
    assert hits.tolist() == [[hit]]


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    st.floats(0.01, 2.0),
    st.floats(0.01, 2.0),
    st.floats(1e-3, 1e3),
    st.integers(0, 2**32 - 1),
)
def test_circle_pairs_match_the_closed_form(r1, r2, scale, seed):
    rng = np.random.default_rng(seed)
    n, steps = 50, 8
    centres = rng.uniform(-scale, scale, (n, 2))
    rel = rng.normal(0, r1 + r2, (n, steps, 2))
    poses = np.concatenate(
        [centres[:, None, :] + rel, rng.uniform(-50, 50, (n, steps, 1))], axis=-1
    )
    hits = sampled_collisions(PosedRobot(Circle(r1), poses), Circle(r2), centres)
    # The heading plays no part.
    level = poses.copy()
    level[..., 2] = 0.0
    np.testing.assert_array_equal(
        hits, sampled_collisions(PosedRobot(Circle(r1), level), Circle(r2), centres)
    )
    for s in range(n):
        for t in range(steps):
            dx, dy = poses[s, t, :2] - centres[s]
            gap = math.hypot(dx, dy) - (r1 + r2)
            if abs(gap) > 1e-12 * (scale + r1 + r2):  # clear of rounding at a tie
                assert hits[s, t] == (gap <= 0), (poses[s, t], centres[s], r1, r2)


def moved(shape: Shape, angle: float) -> Shape:
    """An obstacle shape turned by ``angle`` about its centre (its yaw is in its vertices)."""
    if isinstance(shape, Circle):
        return shape
    return Polygon(rotate(shape.vertices, np.full(shape.vertices.shape[0], angle)))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    st.sampled_from(KINDS),
    st.sampled_from(KINDS),
    st.floats(-np.pi, np.pi),
    st.tuples(st.floats(-100.0, 100.0), st.floats(-100.0, 100.0)),
    st.integers(0, 2**32 - 1),
)
def test_rigid_motion_of_the_whole_scene_changes_nothing(
    robot_kind, obstacle_kind, angle, shift, seed
):
    rng = np.random.default_rng(seed)
    robot_shape, obstacle_shape = random_shape(robot_kind, rng), random_shape(obstacle_kind, rng)
    poses, centres = random_scene(robot_shape, obstacle_shape, rng, n=8, steps=6, closest=1e-8)
    before = sampled_collisions(PosedRobot(robot_shape, poses), obstacle_shape, centres)
    # Rotate the world about its origin by ``angle``, then translate by ``shift``: every
    # position turns and shifts, every heading and the obstacle's yaw grow by ``angle``.
    offset = np.asarray(shift)
    turned = poses.copy()
    turned[..., :2] = rotate(poses[..., :2], np.full(poses.shape[:2], angle)) + offset
    turned[..., 2] += angle
    turned_centres = rotate(centres, np.full(centres.shape[0], angle)) + offset
    after = sampled_collisions(
        PosedRobot(robot_shape, turned), moved(obstacle_shape, angle), turned_centres
    )
    clear = contact_margin(robot_shape, poses, obstacle_shape, centres) > EXACT_TIE
    np.testing.assert_array_equal(before[clear], after[clear])


@pytest.mark.parametrize("robot_kind", KINDS)
def test_a_shared_posed_robot_answers_like_a_fresh_one_per_obstacle(robot_kind, monkeypatch):
    rng = np.random.default_rng([KINDS.index(robot_kind), 3])
    robot_shape = random_shape(robot_kind, rng)
    obstacles = [random_shape(KINDS[k % 3], rng) for k in (0, 1, 2, 0, 2, 1)]
    n, steps = 300, 7
    poses = np.concatenate(
        [rng.normal(0, 0.5, (n, steps, 2)), rng.uniform(-4, 4, (n, steps, 1))], axis=-1
    )
    centres = [rng.normal(0, 0.3, (n, 2)) for _ in obstacles]
    fresh = [
        sampled_collisions(PosedRobot(robot_shape, poses.copy()), o, c)
        for o, c in zip(obstacles, centres, strict=True)
    ]
    assert 0.05 < np.mean(fresh) < 0.95
    shared = PosedRobot(robot_shape, poses)
    for o, c, expected in zip(obstacles, centres, fresh, strict=True):
        np.testing.assert_array_equal(sampled_collisions(shared, o, c), expected)
    # The caches do not depend on which obstacle filled them first, nor does the answer
    # depend on how the exact tests are split into blocks.
    monkeypatch.setattr(geometry, "_BLOCK", 7)
    backwards = PosedRobot(robot_shape, poses)
    for o, c, expected in reversed(list(zip(obstacles, centres, fresh, strict=True))):
        np.testing.assert_array_equal(sampled_collisions(backwards, o, c), expected)


def test_posed_robot_exposes_world_frame_vertices_and_normals():
    rng = np.random.default_rng(8)
    shape = random_shape("hull", rng)
    assert isinstance(shape, Polygon)
    poses = np.concatenate([rng.normal(0, 3, (5, 4, 2)), rng.uniform(-4, 4, (5, 4, 1))], axis=-1)
    robot = PosedRobot(shape, poses)
    k = shape.vertices.shape[0]
    expected = posed_vertices(shape, poses[..., :2].reshape(-1, 2), poses[..., 2].reshape(-1))
    np.testing.assert_allclose(robot.vertices, expected.reshape(5, 4, k, 2), atol=1e-12)
    np.testing.assert_array_equal(robot.positions, poses[..., :2])
    normals = rotate(
        np.broadcast_to(shape.edge_normals, (5, 4, k, 2)), np.repeat(poses[..., 2:], k, axis=-1)
    )
    np.testing.assert_allclose(robot.edge_normals, normals, atol=1e-12)
    with pytest.raises(TypeError, match="circle"):
        _ = PosedRobot(Circle(1.0), poses).vertices


def test_public_edge_validates_its_inputs():
    poses = np.zeros((4, 3, 3))
    with pytest.raises(ValueError, match=r"\(N, T\+1, 3\)"):
        PosedRobot(Circle(1.0), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="finite"):
        PosedRobot(Circle(1.0), np.full((4, 3, 3), np.nan))
    with pytest.raises(TypeError, match="Circle or Polygon"):
        PosedRobot("circle", poses)
    robot = PosedRobot(Circle(1.0), poses)
    for fn in (sampled_collisions, sampled_collisions_fcl):
        with pytest.raises(ValueError, match=r"\(N, 2\) = \(4, 2\)"):
            fn(robot, Circle(1.0), np.zeros((3, 2)))
        with pytest.raises(ValueError, match="finite"):
            fn(robot, Circle(1.0), np.full((4, 2), np.inf))
        with pytest.raises(TypeError, match="Circle or Polygon"):
            fn(robot, None, np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        signed_distance(np.zeros(3), Circle(1.0))
    # Lists are accepted, and no samples give an empty (0, T+1) answer.
    hits = sampled_collisions(
        PosedRobot(rectangle(1, 1), poses.tolist()), rectangle(1, 1), [[0, 0]] * 4
    )
    assert hits.shape == (4, 3) and hits.all()
    empty = PosedRobot(rectangle(1, 1), np.zeros((0, 5, 3)))
    for fn in (sampled_collisions, sampled_collisions_fcl):
        assert fn(empty, rectangle(1, 1), np.zeros((0, 2))).shape == (0, 5)


@pytest.mark.parametrize("robot_shape", ["rectangle", "triangle", "circle"])
@pytest.mark.parametrize("obstacle_shape", list(SHAPES))
def test_exact_tests_and_fcl_agree_on_every_sampled_trajectory(
    robot_shape, obstacle_shape, monkeypatch
):
    model = Unicycle(dt=0.1)
    unc = uncertainty(
        3,
        2,
        cov0=np.diag([0.05, 0.05, 0.3]),
        process_noise=np.diag([1e-3, 1e-3, 0.02]),
        parameter_mean=np.ones(2),
        parameter_cov=np.zeros((2, 2)),
    )
    controls = np.tile([1.0, 0.5], (10, 1))
    states, _ = sample_trajectories(model, unc, controls, 300, np.random.default_rng(4))
    mean, cov = np.array([0.5, 0.2]), np.diag([0.05, 0.05])
    centres = sample_normal(mean, cov, 300, np.random.default_rng(5))
    shape, obstacle = SHAPES[robot_shape], SHAPES[obstacle_shape]
    robot = PosedRobot(shape, states)

    queries = []
    collide_posed = fcl_adapter.collide_posed

    def counting(*args):
        queries.append(len(args[1]))
        return collide_posed(*args)

    monkeypatch.setattr(fcl_adapter, "collide_posed", counting)
    slow = sampled_collisions_fcl(robot, obstacle, centres)
    assert sum(queries) == states.shape[0] * states.shape[1]  # every pair went to FCL

    def refuse(*args):
        raise AssertionError("sampled_collisions called FCL")

    monkeypatch.setattr(fcl_adapter, "collide_posed", refuse)
    fast = sampled_collisions(robot, obstacle, centres)
    np.testing.assert_array_equal(fast, slow)
    # The sample is informative: collisions and misses, and, between two polygons, some
    # pairs that neither bounding nor inscribed circles settle (the exact test decides).
    assert 0.05 < fast.mean() < 0.95
    if "circle" not in (robot_shape, obstacle_shape):
        d = np.linalg.norm(states[..., :2] - centres[:, None, :], axis=-1)
        inner_r, inner_o = inscribed_radius(shape), inscribed_radius(obstacle)
        inner = inner_r + inner_o if inner_r > 0 and inner_o > 0 else -np.inf
        undecided = (d <= bounding_radius(shape) + bounding_radius(obstacle)) & (d > inner)
        assert undecided.sum() > 0


@given(
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
    st.sampled_from([k for k in SHAPES if k != "circle"]),
)
def test_signed_distance_against_dense_boundary_sampling(x, y, name):
    polygon = SHAPES[name]
    assert isinstance(polygon, Polygon)
    v = polygon.vertices
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    boundary = np.concatenate(
        [a + t * (b - a) for a, b in zip(v, np.roll(v, -1, axis=0), strict=True)]
    )
    point = np.array([x, y])
    nearest = np.min(np.linalg.norm(boundary - point, axis=1))
    inside = np.all(np.einsum("kj,kj->k", point - v, polygon.edge_normals) <= 0)
    d = float(signed_distance(point, polygon))
    assert d == pytest.approx(-nearest if inside else nearest, abs=1e-3)


def _sample_inner(poses: np.ndarray) -> np.ndarray:
    """The same poses laid out as sampling.simulate_many lays them out: the sample axis
    inner in memory (a view of a (T+1, 3, N) array)."""
    base = np.empty((poses.shape[1], 3, poses.shape[0]))
    base[...] = poses.transpose(1, 2, 0)
    view = base.transpose(2, 0, 1)
    assert view.strides[0] < view.strides[1]
    return view


@pytest.mark.parametrize("layout", ["c_order", "sample_inner"])
@pytest.mark.parametrize("moving", [False, True])
@pytest.mark.parametrize("block", [1, 7, 32768])
def test_circle_pairs_in_either_layout_and_any_block_split(layout, moving, block, monkeypatch):
    """The blocked circle-circle test, in both memory layouts of the poses and with blocks
    that do not divide the poses evenly, against the closed form |p - c| <= r1 + r2."""
    monkeypatch.setattr(geometry, "_ROW_BLOCK", block)
    rng = np.random.default_rng(11)
    n, steps, r1, r2 = 37, 9, 0.3, 0.45
    centres = rng.uniform(-2, 2, (n, steps, 2) if moving else (n, 2))
    near = centres if moving else centres[:, None, :]
    rel = rng.normal(0, r1 + r2, (n, steps, 2))
    poses = np.concatenate([near + rel, rng.uniform(-3, 3, (n, steps, 1))], axis=-1)
    laid = poses if layout == "c_order" else _sample_inner(poses)
    hits = sampled_collisions(PosedRobot(Circle(r1), laid), Circle(r2), centres)
    assert hits.shape == (n, steps) and hits.dtype == bool and hits.flags.c_contiguous
    gap = np.hypot(*(poses[..., :2] - near).transpose(2, 0, 1)) - (r1 + r2)
    clear = np.abs(gap) > 1e-12
    assert clear.mean() > 0.99 and 0.2 < hits.mean() < 0.8
    np.testing.assert_array_equal(hits[clear], gap[clear] <= 0)
    # Both layouts (and any blocking) give the same bits.
    other = poses if layout != "c_order" else _sample_inner(poses)
    np.testing.assert_array_equal(
        hits, sampled_collisions(PosedRobot(Circle(r1), other), Circle(r2), centres)
    )


@pytest.mark.parametrize("layout", ["c_order", "sample_inner"])
def test_touching_circles_collide_exactly_at_the_summed_radius(layout):
    """Dyadic coordinates make every step exact: a 3-4-5 offset of length exactly
    r1 + r2 = 5/8 is a collision, one 2^-20 m further is not."""
    offsets = np.array([[3 / 8, 4 / 8], [3 / 8, 4 / 8 + 2**-20], [-5 / 8, 0.0], [0.0, 0.0]])
    centres = np.array([[1.5, -2.25]] * 4)
    poses = np.concatenate([centres + offsets, np.zeros((4, 1))], axis=1)[:, None, :]
    poses = np.repeat(poses, 3, axis=1)  # (4, 3, 3)
    laid = poses if layout == "c_order" else _sample_inner(poses)
    hits = sampled_collisions(PosedRobot(Circle(0.25), laid), Circle(0.375), centres)
    np.testing.assert_array_equal(hits, np.array([[True] * 3, [False] * 3, [True] * 3, [True] * 3]))
