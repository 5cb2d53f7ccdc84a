"""Tests of the occupancy-grid collision engine (``occrisk_service.engine.grid``).

Reference computations used here, independent of the module's code paths:

* geometry: an exact polygon-box intersection test (vertex containment both ways plus
  closed segment-segment intersection) and a clamp-distance circle test over *every*
  cell of the grid, plus dense point sampling of the footprint;
* probabilities: hand products on a tiny grid, and a brute-force Monte Carlo that draws
  the pose from the Gaussian (``Generator.multivariate_normal``, SVD-based) and the
  occupancy of every cell explicitly with a numpy Generator.

Standard error of a Monte Carlo frequency of N Bernoulli(P) indicators:
``SE = sqrt(P (1 - P) / N)``; agreement is asserted within 4 SE.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import ArrayLike

from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.grid import (
    GAUSSIAN_ABS_ERROR_ALLOWANCE,
    GAUSSIAN_DEFAULT_POINTS,
    GAUSSIAN_KIND,
    GAUSSIAN_METHOD,
    OccupancyGrid,
    candidate_count,
    cell_uniforms,
    overlapped_cells,
    p_collision_gaussian,
    p_collision_given_path,
    p_collision_given_pose,
    probabilities_from_ros,
    sample_grid_collisions,
)
from occrisk_service.engine.shapes import (
    Circle,
    Polygon,
    Shape,
    polygon,
    posed_vertices,
    rectangle,
)

# --------------------------------------------------------------------------- helpers


def unit_grid(probs: ArrayLike) -> OccupancyGrid:
    """Grid with origin (0, 0) and h = 1 from a (height, width) array."""
    p = np.asarray(probs, dtype=float)
    return OccupancyGrid(np.zeros(2), 1.0, p.shape[1], p.shape[0], p.ravel())


def cell_set(row: np.ndarray) -> set[int]:
    return {int(c) for c in row if c >= 0}


def all_cell_boxes(grid: OccupancyGrid) -> np.ndarray:
    return grid.cell_bounds(np.arange(grid.n_cells))


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
        b[..., 0] - o[..., 0]
    )


def brute_polygon_cells(grid: OccupancyGrid, verts: np.ndarray) -> set[int]:
    """Exact closed polygon-box intersection over all cells, without separating axes.

    Closed convex sets intersect iff a vertex of one lies in the other or two edges
    intersect (closed segments).
    """
    boxes = all_cell_boxes(grid)  # (M, 4)
    x0, y0, x1, y1 = boxes.T
    corners = np.stack([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], axis=0).transpose(2, 0, 1)
    # Polygon vertex inside box.
    vx, vy = verts[:, 0], verts[:, 1]
    v_in = np.any(
        (vx[None] >= x0[:, None])
        & (vx[None] <= x1[:, None])
        & (vy[None] >= y0[:, None])
        & (vy[None] <= y1[:, None]),
        axis=1,
    )
    # Box corner inside polygon (counter-clockwise vertices: all crosses >= 0).
    a, b = verts, np.roll(verts, -1, axis=0)
    cr = _cross(a[None, None], b[None, None], corners[:, :, None, :])  # (M, 4, V)
    c_in = np.any(np.all(cr >= 0, axis=2), axis=1)
    # Closed segment intersection, polygon edges x box edges.
    p1, p2 = a[None, :, None, :], b[None, :, None, :]  # (1, V, 1, 2)
    q1 = corners[:, None, :, :]  # (M, 1, 4, 2)
    q2 = np.roll(corners, -1, axis=1)[:, None, :, :]
    d1, d2 = _cross(q1, q2, p1), _cross(q1, q2, p2)
    d3, d4 = _cross(p1, p2, q1), _cross(p1, p2, q2)
    seg = ((d1 * d2) <= 0) & ((d3 * d4) <= 0)
    # Exclude collinear-disjoint false positives by bounding boxes (measure zero anyway).
    lo_p, hi_p = np.minimum(p1, p2), np.maximum(p1, p2)
    lo_q, hi_q = np.minimum(q1, q2), np.maximum(q1, q2)
    seg &= ((lo_p <= hi_q) & (lo_q <= hi_p)).all(axis=-1)
    e_in = seg.any(axis=(1, 2))
    return {int(c) for c in np.flatnonzero(v_in | c_in | e_in)}


def brute_circle_cells(grid: OccupancyGrid, centre: np.ndarray, r: float) -> set[int]:
    boxes = all_cell_boxes(grid)
    qx = np.clip(centre[0], boxes[:, 0], boxes[:, 2])
    qy = np.clip(centre[1], boxes[:, 1], boxes[:, 3])
    return {int(c) for c in np.flatnonzero(np.hypot(qx - centre[0], qy - centre[1]) <= r)}


def brute_cells(grid: OccupancyGrid, shape: Shape, pose: np.ndarray, scale: float) -> set[int]:
    """Cells the footprint, scaled by ``scale`` about an interior point, overlaps."""
    if isinstance(shape, Circle):
        return brute_circle_cells(grid, pose[:2], shape.radius * scale)
    verts = posed_vertices(shape, pose[None, :2], pose[None, 2])[0]
    centre = verts.mean(axis=0)
    return brute_polygon_cells(grid, centre + (verts - centre) * scale)


# Touching is decided in floating point; away from the explicit touching tests, compare
# with the footprint shrunk and grown by a relative 1e-9 (a sandwich that is exact except
# within rounding distance of a touch).
SLACK = 1e-9


def assert_sandwiched(got: set[int], shape: Shape, pose: np.ndarray) -> None:
    inner = brute_cells(GEOM_GRID, shape, pose, 1.0 - SLACK)
    outer = brute_cells(GEOM_GRID, shape, pose, 1.0 + SLACK)
    assert inner <= got <= outer, (inner - got, got - outer)


def sampled_footprint_cells(
    grid: OccupancyGrid, shape: Shape, pose: np.ndarray, rng: np.random.Generator
) -> set[int]:
    """Cells containing points drawn inside the footprint (a subset of the overlap)."""
    if isinstance(shape, Circle):
        rad = shape.radius * np.sqrt(rng.random(4000))
        ang = rng.uniform(0, 2 * np.pi, 4000)
        pts = pose[:2] + np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
    else:
        v = shape.vertices
        w = rng.dirichlet(np.ones(len(v)), 4000)
        body = w @ v  # convex combinations lie inside
        c, s = np.cos(pose[2]), np.sin(pose[2])
        pts = pose[:2] + body @ np.array([[c, s], [-s, c]])
    i = np.floor((pts[:, 0] - grid.origin[0]) / grid.resolution).astype(int)
    j = np.floor((pts[:, 1] - grid.origin[1]) / grid.resolution).astype(int)
    ok = (i >= 0) & (i < grid.width) & (j >= 0) & (j < grid.height)
    return {int(c) for c in (j * grid.width + i)[ok]}


GEOM_GRID = OccupancyGrid(np.array([-0.35, 0.2]), 0.25, 12, 9, np.zeros(108))
HEXAGON = Polygon(
    np.array([[0.45, 0.1], [0.2, 0.4], [-0.15, 0.35], [-0.3, 0.0], [-0.1, -0.25], [0.3, -0.2]])
)
GEOM_SHAPES = {
    "circle_small": Circle(0.07),
    "circle": Circle(0.31),
    "circle_big": Circle(0.9),
    "rect": rectangle(0.7, 0.3),
    "rect_yawed_small": rectangle(0.12, 0.05, yaw=0.4),
    "hexagon_offcentre": HEXAGON,
}

# --------------------------------------------------------------------------- grid data


def test_flat_row_major_and_2d_agree_and_index_convention() -> None:
    flat = np.arange(6) / 10.0  # width 3, height 2: row j = 0 is flat[0:3]
    g = OccupancyGrid(np.array([1.0, -2.0]), 0.5, 3, 2, flat)
    g2 = OccupancyGrid(np.array([1.0, -2.0]), 0.5, 3, 2, flat.reshape(2, 3))
    np.testing.assert_array_equal(g.probabilities, g2.probabilities)
    assert g.probabilities.shape == (2, 3)
    # Cell i = 2, j = 1 is flat index 1 * 3 + 2 = 5: [2.0, 2.5] x [-1.5, -1.0].
    np.testing.assert_array_equal(g.cell_bounds([5]), [[2.0, -1.5, 2.5, -1.0]])
    pose = np.array([[2.25, -1.25, 0.0]])
    np.testing.assert_array_equal(cell_set(overlapped_cells(g, Circle(0.1), pose)[0]), {5})
    assert p_collision_given_pose(g, Circle(0.1), pose)[0] == pytest.approx(0.5)


def test_log_survival_and_read_only() -> None:
    g = unit_grid([[0.0, 0.25, 1.0]])
    np.testing.assert_array_equal(g.log_survival, [[0.0, np.log1p(-0.25), -np.inf]])
    with pytest.raises(ValueError):
        g.probabilities[0, 0] = 0.5


def test_probabilities_from_ros() -> None:
    p = probabilities_from_ros(np.array([-1, 0, 50, 100], dtype=np.int8), unknown_prior=0.3)
    np.testing.assert_allclose(p, [0.3, 0.0, 0.5, 1.0])
    g = OccupancyGrid.from_ros([0, 0], 0.1, 2, 2, [-1, 0, 100, 7], unknown_prior=0.5)
    np.testing.assert_allclose(g.probabilities, [[0.5, 0.0], [1.0, 0.07]])


# --------------------------------------------------------------------------- validation

GOOD = {
    "origin": np.zeros(2),
    "resolution": 0.1,
    "width": 3,
    "height": 2,
    "p": np.zeros(6),
    "yaw": 0.0,
}


@pytest.mark.parametrize(
    ("field", "value", "loc", "words"),
    [
        ("p", np.zeros(5), "probabilities", "(width*height,) = (6,)"),
        ("p", np.zeros((3, 2)), "probabilities", "(height, width) = (2, 3)"),
        ("p", np.array([0, 0, 0, 0, 0, 1.5]), "probabilities", "[0, 1]"),
        ("p", np.array([0, 0, 0, 0, 0, -0.1]), "probabilities", "[0, 1]"),
        ("p", np.array([0, 0, 0, 0, 0, np.nan]), "probabilities", "NaN"),
        ("origin", np.zeros(3), "origin", "(2,)"),
        ("origin", np.array([0.0, np.inf]), "origin", "finite"),
        ("resolution", 0.0, "resolution", "> 0"),
        ("resolution", np.nan, "resolution", "finite"),
        ("width", 0, "width", ">= 1"),
        ("height", 2.0, "height", "integer"),
        ("yaw", np.nan, "yaw", "finite"),
        ("yaw", np.inf, "yaw", "finite"),
        ("yaw", "north", "yaw", "number"),
        ("yaw", True, "yaw", "number"),
    ],
)
def test_grid_validation_names_field(field: str, value: object, loc: str, words: str) -> None:
    kw: dict[str, Any] = {**GOOD, field: value}
    with pytest.raises(InvalidInputError) as info:
        OccupancyGrid(kw["origin"], kw["resolution"], kw["width"], kw["height"], kw["p"], kw["yaw"])
    assert info.value.loc == (loc,)
    assert isinstance(info.value, ValueError)
    assert words in str(info.value)


@pytest.mark.parametrize(
    ("data", "prior", "loc"),
    [
        ([0, 101], 0.5, "data"),
        ([-2, 0], 0.5, "data"),
        ([0.5], 0.5, "data"),
        ([0], 1.5, "unknown_prior"),
    ],
)
def test_ros_validation_names_field(data: list[float], prior: float, loc: str) -> None:
    with pytest.raises(InvalidInputError) as info:
        probabilities_from_ros(data, prior)
    assert info.value.loc == (loc,)


TINY = unit_grid(np.full((2, 2), 0.5))
C1 = Circle(1.0)


def _gauss(mean_shape: tuple[int, ...], cov: ArrayLike, **kw: Any) -> object:
    return p_collision_gaussian(TINY, C1, np.zeros(mean_shape), cov, **kw)


@pytest.mark.parametrize(
    ("call", "loc", "words"),
    [
        (lambda: overlapped_cells(TINY, C1, np.zeros((4, 4))), "poses", "(N, 3)"),
        (lambda: p_collision_given_pose(TINY, C1, np.zeros(3)), "poses", "(N, 3)"),
        (lambda: p_collision_given_pose(TINY, C1, [[0, np.nan, 0]]), "poses", "finite"),
        (lambda: p_collision_given_pose(TINY, "disc", np.zeros((1, 3))), "shape", "Circle"),
        (lambda: p_collision_given_path(TINY, C1, np.zeros((2, 3))), "poses", "(N, T+1"),
        (lambda: sample_grid_collisions(TINY, C1, np.zeros((2, 3)), 0), "poses", "(N, T+1"),
        (lambda: sample_grid_collisions(TINY, C1, np.zeros((2, 2, 3)), -1), "seed", "2**64"),
        (lambda: sample_grid_collisions(TINY, C1, np.zeros((2, 2, 3)), 0.5), "seed", "int"),
        (lambda: _gauss((2, 4), np.zeros((2, 4, 4))), "mean", "(T, d)"),
        (lambda: _gauss((2, 2), np.zeros((2, 3, 3))), "cov", "(T, d, d) = (2, 2, 2)"),
        (lambda: _gauss((1, 2), np.array([[[1.0, 0.5], [0.0, 1.0]]])), "cov", "symmetric"),
        (lambda: _gauss((1, 2), np.diag([1.0, -1.0])[None]), "cov", "semi-definite"),
        (lambda: _gauss((1, 2), np.diag([np.inf, 1.0])[None]), "cov", "finite"),
        (lambda: _gauss((1, 2), np.zeros((1, 2, 2)), n_points=1000), "n_points", "power of two"),
        (lambda: _gauss((1, 3), np.zeros((1, 3, 3)), heading=[0.0]), "heading", "d = 2"),
        (lambda: _gauss((2, 2), np.zeros((2, 2, 2)), heading=[0.0]), "heading", "(T,) = (2,)"),
    ],
)
def test_function_validation_names_field(call: object, loc: str, words: str) -> None:
    with pytest.raises(InvalidInputError) as info:
        call()  # type: ignore[operator]
    assert info.value.loc == (loc,)
    assert words in info.value.message


# --------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("name", list(GEOM_SHAPES))
def test_overlap_matches_brute_force_on_random_poses(name: str) -> None:
    shape = GEOM_SHAPES[name]
    rng = np.random.default_rng(sum(map(ord, name)))
    n = 150
    # Poses over the grid and beyond its edges (origin (-0.35, 0.2), extent 3 x 2.25).
    poses = np.column_stack(
        [rng.uniform(-1.2, 3.5, n), rng.uniform(-0.6, 3.3, n), rng.uniform(-7, 7, n)]
    )
    cells = overlapped_cells(GEOM_GRID, shape, poses)
    assert cells.shape == (n, candidate_count(GEOM_GRID, shape))
    for pose, row in zip(poses, cells, strict=True):
        got = cell_set(row)
        assert len(got) == int((row >= 0).sum())  # no duplicates
        assert_sandwiched(got, shape, pose)
        assert sampled_footprint_cells(GEOM_GRID, shape, pose, rng) <= got


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-1.0, 3.0),
    y=st.floats(-0.5, 3.0),
    heading=st.floats(-10.0, 10.0),
    length=st.floats(0.01, 1.5),
    width=st.floats(0.01, 1.5),
)
def test_rectangle_overlap_property(
    x: float, y: float, heading: float, length: float, width: float
) -> None:
    shape = rectangle(length, width)
    pose = np.array([x, y, heading])
    got = cell_set(overlapped_cells(GEOM_GRID, shape, pose[None])[0])
    assert_sandwiched(got, shape, pose)


@settings(max_examples=60, deadline=None)
@given(x=st.floats(-1.0, 3.0), y=st.floats(-0.5, 3.0), radius=st.floats(0.01, 1.2))
def test_circle_overlap_property(x: float, y: float, radius: float) -> None:
    pose = np.array([x, y, 0.3])
    got = cell_set(overlapped_cells(GEOM_GRID, Circle(radius), pose[None])[0])
    assert_sandwiched(got, Circle(radius), pose)


def test_rectangle_rotated_90_equals_swapped_rectangle() -> None:
    rng = np.random.default_rng(3)
    pos = np.column_stack([rng.uniform(-0.5, 3, 300), rng.uniform(0, 2.5, 300)])
    turned = overlapped_cells(
        GEOM_GRID, rectangle(0.7, 0.3), np.column_stack([pos, np.full(300, np.pi / 2)])
    )
    swapped = overlapped_cells(GEOM_GRID, rectangle(0.3, 0.7), pos)  # heading 0
    for a, b in zip(turned, swapped, strict=True):
        assert cell_set(a) == cell_set(b)
    # p_collision agrees too (on a non-trivial map).
    g = OccupancyGrid(GEOM_GRID.origin, 0.25, 12, 9, rng.random(108))
    turned_poses = np.column_stack([pos, np.full(300, np.pi / 2)])
    np.testing.assert_allclose(
        p_collision_given_pose(g, rectangle(0.7, 0.3), turned_poses),
        p_collision_given_pose(g, rectangle(0.3, 0.7), pos),
        rtol=1e-12,
    )


@pytest.mark.parametrize(
    "shape",
    [Circle(0.2), rectangle(0.5, 0.3), rectangle(0.5, 0.3, yaw=0.7)],
    ids=["circle", "rect", "rect_yawed"],
)
@pytest.mark.parametrize("heading", [0.0, 0.4, -2.0])
def test_footprint_fully_inside_one_cell(shape: Shape, heading: float) -> None:
    g = unit_grid(np.arange(16).reshape(4, 4) / 20.0)
    pose = np.array([[1.5, 2.5, heading]])  # centre of cell i=1, j=2 -> flat 9
    assert cell_set(overlapped_cells(g, shape, pose)[0]) == {9}
    assert p_collision_given_pose(g, shape, pose)[0] == pytest.approx(9 / 20.0, rel=1e-14)


# Touching counts: the closed footprint and closed cells share a boundary point.
DIAMOND = Polygon(np.array([[0.5, 0.0], [0.0, 0.5], [-0.5, 0.0], [0.0, -0.5]]))
PLUS = {5, 4, 6, 1, 9}  # cell (1,1) and its four edge neighbours on a 4 x 4 grid


@pytest.mark.parametrize(
    ("shape", "pose", "expected"),
    [
        (Circle(0.5), (1.5, 1.5, 0.0), PLUS),  # touches four sides, no corner
        (Circle(0.5), (1.5 + 2**-30, 1.5, 0.0), PLUS - {4}),  # moved off the left side
        (Circle(0.5 * math.sqrt(2.0)), (1.5, 1.5, 0.0), {0, 1, 2, 4, 5, 6, 8, 9, 10}),
        (rectangle(1.0, 1.0), (1.5, 1.5, 0.0), {0, 1, 2, 4, 5, 6, 8, 9, 10}),  # edges + corners
        (rectangle(0.5, 0.5), (1.25, 1.25, 0.0), {0, 1, 4, 5}),  # one corner on a grid node
        (DIAMOND, (1.5, 1.5, 0.0), PLUS),  # vertices on the cell sides
        (DIAMOND, (1.5, 1.5 + 2**-30, 0.0), PLUS - {1}),
    ],
)
def test_touching_counts(
    shape: Shape, pose: tuple[float, float, float], expected: set[int]
) -> None:
    g = unit_grid(np.full((4, 4), 0.5))
    assert cell_set(overlapped_cells(g, shape, np.array([pose]))[0]) == expected


def test_outside_the_grid_is_free() -> None:
    g = unit_grid(np.ones((3, 3)))  # every cell certainly occupied
    poses = np.array([[-10.0, -10.0, 0.0], [1e30, 0.0, 0.0], [0.0, 0.0, 0.0], [-0.6, 1.5, 0.0]])
    cells = overlapped_cells(g, Circle(0.5), poses)
    assert [cell_set(r) for r in cells] == [set(), set(), {0}, set()]
    np.testing.assert_array_equal(p_collision_given_pose(g, Circle(0.5), poses), [0, 0, 1, 0])


def test_large_batches_are_chunked_consistently() -> None:
    rng = np.random.default_rng(5)
    g = OccupancyGrid(GEOM_GRID.origin, 0.25, 12, 9, rng.random(108))
    poses = np.column_stack(
        [rng.uniform(-1, 3.5, 30_000), rng.uniform(-0.5, 3, 30_000), rng.uniform(-4, 4, 30_000)]
    )
    full = p_collision_given_pose(g, HEXAGON, poses)
    np.testing.assert_array_equal(full[-7:], p_collision_given_pose(g, HEXAGON, poses[-7:]))
    one = overlapped_cells(g, HEXAGON, poses[12345:12346])[0]
    np.testing.assert_array_equal(overlapped_cells(g, HEXAGON, poses)[12345], one)


@pytest.mark.parametrize("name", sorted(GEOM_SHAPES))
def test_occupied_cells_only_path_equals_every_overlapped_cell(name: str) -> None:
    """P(collision | x) and the Monte Carlo read only the cells with p > 0 (rows found
    by the summed-area table): the same numbers as every overlapped cell of the
    window, on a sparse map with certain cells, inside and beyond the grid."""
    shape = GEOM_SHAPES[name]
    rng = np.random.default_rng(sum(map(ord, name)) + 1)
    p = np.where(rng.random(108) < 0.3, rng.choice([0.2, 0.7, 1.0], 108), 0.0)
    g = OccupancyGrid(GEOM_GRID.origin, 0.25, 12, 9, p)
    n = 3000
    poses = np.column_stack(
        [rng.uniform(-1.2, 3.5, n), rng.uniform(-0.6, 3.3, n), rng.uniform(-7, 7, n)]
    )
    cells = overlapped_cells(g, shape, poses)
    pc = np.where(cells >= 0, p[np.maximum(cells, 0)], 0.0)
    np.testing.assert_allclose(
        p_collision_given_pose(g, shape, poses), 1.0 - np.prod(1.0 - pc, axis=1), atol=1e-15
    )
    u = cell_uniforms(3, np.arange(n)[:, None], np.maximum(cells, 0))
    np.testing.assert_array_equal(
        sample_grid_collisions(g, shape, poses[:, None, :], seed=3)[:, 0], (u < pc).any(axis=1)
    )
    assert 0.1 < np.mean(pc.max(axis=1) > 0) < 0.95  # poses near and away from cells


# --------------------------------------------------------------------------- conditional


HAND = [[0.0, 0.1, 0.0], [0.2, 0.5, 0.3], [0.0, 0.4, 0.0]]  # row j = 0 first


@pytest.mark.parametrize(
    ("probs", "shape", "pose", "expected"),
    [
        # Plus of 5 cells: 1 - (1-.5)(1-.2)(1-.3)(1-.1)(1-.4) = 1 - 0.1512.
        (HAND, Circle(0.5), (1.5, 1.5, 0.0), 0.8488),
        (HAND, Circle(0.2), (1.5, 1.5, 0.0), 0.5),
        # 1 x 0.5 rectangle turned 90°: x in [1.25, 1.75], y in [1.5, 2.5] -> rows 1 and 2.
        (HAND, rectangle(1.0, 0.5), (1.5, 2.0, np.pi / 2), 1 - 0.5 * 0.6),
        (HAND, rectangle(0.4, 0.4), (0.5, 0.5, 0.3), 0.0),  # a p = 0 cell
        ([[0.3, 1.0], [0.0, 0.0]], Circle(0.6), (0.5, 0.5, 0.0), 1.0),  # a p = 1 cell
    ],
)
def test_conditional_probability_hand(
    probs: list[list[float]], shape: Shape, pose: tuple[float, float, float], expected: float
) -> None:
    p = p_collision_given_pose(unit_grid(np.array(probs)), shape, np.array([pose]))
    assert p[0] == pytest.approx(expected, abs=1e-15)


def test_given_path_counts_each_cell_once() -> None:
    g = unit_grid(np.array(HAND))
    still = np.tile([1.5, 1.5, 0.0], (1, 21, 1))
    assert p_collision_given_path(g, Circle(0.2), still)[0] == pytest.approx(0.5)
    # From cell (1,1) (p .5) to (2,1) (p .3): two cells -> 1 - .5 * .7; never 1 - .5**a * .7**b.
    path = np.array([[[1.5, 1.5, 0.0], [1.6, 1.5, 0.0], [2.5, 1.5, 0.0], [2.4, 1.5, 0.0]]])
    assert p_collision_given_path(g, Circle(0.2), path)[0] == pytest.approx(1 - 0.5 * 0.7)


# --------------------------------------------------------------------------- Gaussian

H, W = 0.1, 20


def wall_map() -> tuple[OccupancyGrid, np.ndarray]:
    """A certain wall at x in [1.0, 1.1] with a 0.6 m doorway, a few faint cells."""
    p = np.zeros((W, W))
    p[:, 10] = 1.0
    p[7:13, 10] = 0.0
    p[::3, 4] = 0.05
    # Near the wall, partly inside it, in the doorway, and 0.5 mm (1/200 cell) from it.
    means = np.array([[0.8, 1.0], [1.05, 0.45], [1.05, 1.02], [0.7995, 0.4]])
    return OccupancyGrid(np.zeros(2), H, W, W, p.ravel()), means


def clutter_map() -> tuple[OccupancyGrid, np.ndarray]:
    rng = np.random.default_rng(7)
    p = rng.choice([0, 0.05, 0.5, 0.9, 1.0], W * W, p=[0.85, 0.07, 0.03, 0.025, 0.025])
    means = np.array([[0.02, 0.03], [0.33, -0.41], [-0.5, 0.6]])
    return OccupancyGrid(np.array([-1.0, -1.0]), H, W, W, p), means


def unknown_map() -> tuple[OccupancyGrid, np.ndarray]:
    """ROS data: free space, an unknown block (prior 0.5), a wall, a 30 % patch."""
    d = np.zeros((W, W), dtype=np.int8)
    d[6:16, 12:] = -1
    d[:2, :] = 100
    d[10:13, 4:7] = 30
    means = np.array([[1.1, 1.1], [0.5, 0.27], [0.55, 0.8]])
    return OccupancyGrid.from_ros([0, 0], H, W, W, d.ravel(), unknown_prior=0.5), means


MAPS = {"wall": wall_map, "clutter": clutter_map, "unknown": unknown_map}
ROBOT_CIRCLE = Circle(0.2)
ROBOT_RECT = rectangle(0.4, 0.25)
HEADINGS = np.array([0.3, 1.0, -0.5, 0.2])  # mean headings (rad), first len(means)
_XH = 0.3 * 0.05 * 0.6  # correlation 0.3 between x (sigma 5 cm) and heading (0.6 rad)
COV_HEADING = np.array([[0.05**2, 0.0, _XH], [0.0, 0.05**2, 0.0], [_XH, 0.0, 0.6**2]])
GAUSS_CASES = {
    # name: (shape, covariance (d, d)); d = 2 rectangles get a fixed known heading per step
    "circle_sigma_cell/100": (ROBOT_CIRCLE, 0.001**2 * np.eye(2)),
    "circle_sigma_1cell": (ROBOT_CIRCLE, 0.1**2 * np.eye(2)),
    "circle_aniso_3cells": (ROBOT_CIRCLE, np.array([[0.09, 0.03], [0.03, 0.04]])),
    "circle_rank1": (ROBOT_CIRCLE, np.outer([0.15, 0.1], [0.15, 0.1])),
    "rect_sigma_1cell_fixed_heading": (ROBOT_RECT, 0.1**2 * np.eye(2)),
    "rect_heading_uncertain": (ROBOT_RECT, COV_HEADING),
}
BRUTE_N = 200_000


def brute_force(
    grid: OccupancyGrid,
    shape: Shape,
    mean: np.ndarray,
    cov: np.ndarray,
    heading: np.ndarray | None,
    seed: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step frequency and its standard error with poses and every cell drawn."""
    rng = np.random.default_rng(seed)
    steps, d = mean.shape
    hits = np.zeros(steps)
    chunk = 25_000
    p_flat = grid.probabilities.ravel()
    for start in range(0, BRUTE_N, chunk):
        m = min(chunk, BRUTE_N - start)
        occ = np.zeros((m, grid.n_cells + 1), dtype=bool)  # last column: outside -> free
        # float32 uniforms: P(u < p) is off by < 6e-8 (24-bit grid), far below the SE.
        occ[:, :-1] = rng.random((m, grid.n_cells), dtype=np.float32) < p_flat
        for t in range(steps):
            x = rng.multivariate_normal(mean[t], cov[t], size=m)
            if d == 2:
                x = np.column_stack([x, np.full(m, 0.0 if heading is None else heading[t])])
            cells = overlapped_cells(grid, shape, x)
            hits[t] += occ[np.arange(m)[:, None], cells].any(axis=1).sum()
    est = hits / BRUTE_N
    return est, np.sqrt(est * (1 - est) / BRUTE_N)


def test_gaussian_constants() -> None:
    assert GAUSSIAN_METHOD == "qmc_expected_conditional_survival"
    assert GAUSSIAN_KIND == "estimate"
    assert GAUSSIAN_DEFAULT_POINTS == 4096
    assert 0 < GAUSSIAN_ABS_ERROR_ALLOWANCE <= 0.005


@pytest.mark.parametrize("case", list(GAUSS_CASES))
@pytest.mark.parametrize("map_name", list(MAPS))
def test_gaussian_estimate_matches_brute_force_mc(map_name: str, case: str) -> None:
    grid, means = MAPS[map_name]()
    shape, cov = GAUSS_CASES[case]
    steps = len(means)
    heading = None
    if cov.shape == (3, 3):
        means = np.column_stack([means, HEADINGS[:steps]])
    elif isinstance(shape, Polygon):
        heading = np.array([0.4, -1.2, 2.0, 0.0])[:steps]
    covs = np.broadcast_to(cov, (steps, *cov.shape))
    q = p_collision_gaussian(grid, shape, means, covs, heading=heading)
    seed = sum(map(ord, map_name + case))
    mc, se = brute_force(grid, shape, means, covs, heading, seed)
    diff = np.abs(q - mc)
    assert np.all(diff <= 0.01), (q, mc)
    assert np.all(diff <= 4 * se + GAUSSIAN_ABS_ERROR_ALLOWANCE), (q, mc, se)
    # Deterministic: a second call gives the identical numbers.
    np.testing.assert_array_equal(
        q, p_collision_gaussian(grid, shape, means, covs, heading=heading)
    )


@pytest.mark.parametrize("map_name", list(MAPS))
@pytest.mark.parametrize("shape", [ROBOT_CIRCLE, ROBOT_RECT], ids=["circle", "rect"])
def test_gaussian_zero_covariance_is_conditional_at_mean(map_name: str, shape: Shape) -> None:
    grid, means = MAPS[map_name]()
    steps = len(means)
    poses = np.column_stack([means, HEADINGS[:steps]])
    q2 = p_collision_gaussian(grid, shape, means, np.zeros((steps, 2, 2)), heading=poses[:, 2])
    q3 = p_collision_gaussian(grid, shape, poses, np.zeros((steps, 3, 3)))
    exact = p_collision_given_pose(grid, shape, poses)
    np.testing.assert_array_equal(q2, exact)
    np.testing.assert_array_equal(q3, exact)


def test_gaussian_singular_heading_only_and_tiny_negative_eigenvalue() -> None:
    grid, means = wall_map()
    poses = np.column_stack([means, HEADINGS[: len(means)]])
    # Heading-only uncertainty for a circle changes nothing: exact conditional values.
    cov = np.zeros((len(means), 3, 3))
    cov[:, 2, 2] = 0.5
    q = p_collision_gaussian(grid, ROBOT_CIRCLE, poses, cov)
    np.testing.assert_allclose(q, p_collision_given_pose(grid, ROBOT_CIRCLE, poses), atol=1e-15)
    # A rank-1 covariance with a rounding-level negative eigenvalue is accepted.
    v = np.array([0.1, 0.2])
    c = np.outer(v, v) - 1e-18 * np.eye(2)
    assert np.isfinite(p_collision_gaussian(grid, ROBOT_CIRCLE, means[:1], c[None])).all()


# --------------------------------------------------------------------------- Monte Carlo


def test_mc_cells_drawn_once_per_sample_for_a_robot_standing_still() -> None:
    grid = unit_grid(np.array(HAND))
    steps, n = 21, 20_000
    poses = np.tile([1.5, 1.5, 0.0], (n, steps, 1))
    hit = sample_grid_collisions(grid, Circle(0.5), poses, seed=11)
    assert hit.shape == (n, steps)
    # Occupancy is consistent across the steps of a sample: every column is identical.
    assert (hit == hit[:, :1]).all()
    p = 0.8488
    traj = hit.any(axis=1).mean()
    se = math.sqrt(p * (1 - p) / n)
    assert abs(traj - p) <= 4 * se
    assert 1 - (1 - p) ** steps - traj > 0.1  # far from the re-rolling answer (0.99...)


def _random_paths(n: int, steps: int, rng: np.random.Generator) -> np.ndarray:
    start = np.array([0.9, 0.6, 0.0])
    vel = np.array([0.0, 0.03, 0.05])  # north, alongside the unknown block
    noise = rng.normal(0, [0.03, 0.03, 0.1], (n, steps, 3))
    return start + np.cumsum(vel + noise, axis=1)


@pytest.mark.parametrize("shape", [ROBOT_CIRCLE, ROBOT_RECT], ids=["circle", "rect"])
def test_mc_matches_exact_within_4_standard_errors(shape: Shape) -> None:
    grid, _ = unknown_map()
    rng = np.random.default_rng(2)
    n, steps = 20_000, 11
    paths = _random_paths(n, steps, rng)
    hit = sample_grid_collisions(grid, shape, paths, seed=123)
    # Per step: E[hit] = mean of the exact conditional probabilities at the sampled poses.
    exact_step = p_collision_given_pose(grid, shape, paths.reshape(-1, 3)).reshape(n, steps)
    p_step = exact_step.mean(axis=0)
    se_step = np.sqrt(p_step * (1 - p_step) / n)
    assert np.all(np.abs(hit.mean(axis=0) - p_step) <= 4 * se_step + 1e-12)
    # Whole trajectory: union of the cells swept by each sampled path, cells drawn once.
    p_traj = p_collision_given_path(grid, shape, paths).mean()
    se_traj = math.sqrt(p_traj * (1 - p_traj) / n)
    assert abs(hit.any(axis=1).mean() - p_traj) <= 4 * se_traj
    assert 0.05 < p_traj < 0.95  # a non-trivial check


def test_mc_indicators_follow_the_stated_hash() -> None:
    grid, _ = clutter_map()
    rng = np.random.default_rng(4)
    poses = rng.uniform(-1.0, 1.0, (50, 3, 3))
    hit = sample_grid_collisions(grid, ROBOT_RECT, poses, seed=99)
    cells = overlapped_cells(grid, ROBOT_RECT, poses.reshape(-1, 3)).reshape(50, 3, -1)
    sample = np.broadcast_to(np.arange(50)[:, None, None], cells.shape)
    u = cell_uniforms(99, sample, np.maximum(cells, 0))
    p = grid.probabilities.ravel()[np.maximum(cells, 0)]
    np.testing.assert_array_equal(hit, ((u < p) & (cells >= 0)).any(axis=2))


def test_cell_uniforms_look_uniform() -> None:
    u = cell_uniforms(7, np.arange(200)[:, None], np.arange(500)[None, :]).ravel()
    assert u.min() >= 0 and u.max() < 1
    counts = np.histogram(u, bins=20, range=(0, 1))[0]
    expected = u.size / 20
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 50  # 19 degrees of freedom; P(chi2 > 50) < 1e-4
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 0.01


def test_mc_seed_determinism_and_prefix_stability() -> None:
    grid, _ = clutter_map()
    paths = _random_paths(2000, 6, np.random.default_rng(8)) - [1.0, 1.0, 0.0]
    a = sample_grid_collisions(grid, ROBOT_CIRCLE, paths, seed=2024)
    b = sample_grid_collisions(grid, ROBOT_CIRCLE, paths, seed=2024)
    c = sample_grid_collisions(grid, ROBOT_CIRCLE, paths, seed=2025)
    np.testing.assert_array_equal(a, b)
    assert (a != c).any()
    # The world of row s depends only on (seed, s).
    np.testing.assert_array_equal(
        a[:700], sample_grid_collisions(grid, ROBOT_CIRCLE, paths[:700], 2024)
    )


def test_mc_certain_and_free_cells() -> None:
    grid = unit_grid(np.array([[1.0, 0.0]]))
    poses = np.array([[[0.5, 0.5, 0.0], [1.5, 0.5, 0.0]]] * 10)
    hit = sample_grid_collisions(grid, Circle(0.2), poses, seed=0)
    assert hit[:, 0].all() and not hit[:, 1].any()


# --------------------------------------------------------------------------- rotated grids

# Footprints for the rotated-grid tests: a circle, a rectangle, an off-centre hexagon and
# a non-convex L (its convex parts).
ROTATED_SHAPES = {
    "circle": Circle(0.3),
    "rect": rectangle(0.7, 0.3),
    "hexagon": HEXAGON,
    "L": polygon(0.3 * np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]]) - 0.2),
}


def turn(v: np.ndarray, angle: float) -> np.ndarray:
    """Row vectors (..., 2) rotated counter-clockwise by ``angle``."""
    c, s = math.cos(angle), math.sin(angle)
    return v @ np.array([[c, s], [-s, c]])


def to_world(grid_frame: np.ndarray, origin: np.ndarray, yaw: float) -> np.ndarray:
    """Poses (..., 3) given in a grid's frame (origin ``origin``, axes turned by ``yaw``)
    expressed in the world: positions turned by yaw about the origin, headings + yaw."""
    out = np.empty_like(grid_frame)
    out[..., :2] = origin + turn(grid_frame[..., :2] - origin, yaw)
    out[..., 2] = grid_frame[..., 2] + yaw
    return out


def random_grid_world(
    seed: int, yaw: float, origin: tuple[float, float], resolution: float
) -> tuple[OccupancyGrid, OccupancyGrid, np.random.Generator]:
    """The same cells twice: rotated by ``yaw`` and axis-aligned (the world described in
    the rotated grid's frame); p = 0, 1 and in between."""
    rng = np.random.default_rng(seed)
    width, height = 9, 7
    p = rng.choice([0.0, 0.0, 0.3, 0.7, 1.0], width * height)
    o = np.array(origin)
    return (
        OccupancyGrid(o, resolution, width, height, p, yaw=yaw),
        OccupancyGrid(o, resolution, width, height, p),
        rng,
    )


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    yaw=st.floats(-7.0, 7.0),
    ox=st.floats(-50.0, 50.0),
    oy=st.floats(-50.0, 50.0),
    resolution=st.floats(0.1, 0.6),
    name=st.sampled_from(sorted(ROTATED_SHAPES)),
)
def test_rotated_grid_equals_the_world_described_in_its_frame(
    seed: int, yaw: float, ox: float, oy: float, resolution: float, name: str
) -> None:
    """Rigid-motion invariance: a rotated grid and poses in the world give the numbers of
    the axis-aligned grid and the same poses described in the grid's frame."""
    shape = ROTATED_SHAPES[name]
    rotated, aligned, rng = random_grid_world(seed, yaw, (ox, oy), resolution)
    extent = np.array([9, 7]) * resolution
    # Grid-frame poses over the grid and beyond its edges (drawn, so no exact touching).
    n, steps = 40, 4
    local = np.concatenate(
        [
            np.array([ox, oy]) + rng.uniform(-0.3, 1.3, (n, steps, 2)) * extent,
            rng.uniform(-4, 4, (n, steps, 1)),
        ],
        axis=-1,
    )
    world = to_world(local, np.array([ox, oy]), yaw)
    flat_local, flat_world = local.reshape(-1, 3), world.reshape(-1, 3)
    got = overlapped_cells(rotated, shape, flat_world)
    want = overlapped_cells(aligned, shape, flat_local)
    assert [cell_set(r) for r in got] == [cell_set(r) for r in want]
    np.testing.assert_allclose(
        p_collision_given_pose(rotated, shape, flat_world),
        p_collision_given_pose(aligned, shape, flat_local),
        rtol=1e-13,
        atol=0,
    )
    np.testing.assert_allclose(
        p_collision_given_path(rotated, shape, world),
        p_collision_given_path(aligned, shape, local),
        rtol=1e-13,
        atol=0,
    )
    np.testing.assert_array_equal(
        sample_grid_collisions(rotated, shape, world, seed=seed),
        sample_grid_collisions(aligned, shape, local, seed=seed),
    )
    # The Gaussian rule: the belief in the world is the grid-frame belief turned by yaw.
    t = 3
    mean_local = np.column_stack(
        [np.array([ox, oy]) + rng.uniform(0, 1, (t, 2)) * extent, rng.uniform(-3, 3, t)]
    )
    a = rng.normal(size=(t, 3, 3)) * [0.6 * resolution, 0.6 * resolution, 0.5]
    cov_local = a @ a.transpose(0, 2, 1)
    jac = np.eye(3)
    jac[:2, :2] = turn(np.eye(2), yaw).T  # R(yaw): grid frame to world
    np.testing.assert_allclose(
        p_collision_gaussian(
            rotated, shape, to_world(mean_local, np.array([ox, oy]), yaw), jac @ cov_local @ jac.T
        ),
        p_collision_gaussian(aligned, shape, mean_local, cov_local),
        rtol=0,
        atol=1e-12,
    )


def world_cell_hits(grid: OccupancyGrid, shape: Shape, pose: np.ndarray, scale: float) -> set[int]:
    """Cells of a (rotated) grid meeting the footprint scaled by ``scale`` about an
    interior point, decided in world coordinates from the cells' corners built here:
    a circle by its distance to each closed quadrilateral, a polygon part by vertex
    containment both ways or crossing edges (closed convex sets)."""
    i, j = np.meshgrid(np.arange(grid.width), np.arange(grid.height))
    h = grid.resolution
    local = np.stack(
        [
            np.stack([i * h, j * h], -1),
            np.stack([(i + 1) * h, j * h], -1),
            np.stack([(i + 1) * h, (j + 1) * h], -1),
            np.stack([i * h, (j + 1) * h], -1),
        ],
        axis=2,
    ).reshape(-1, 4, 2)  # (cells, 4, 2), CCW, row-major like the flat index
    quads = grid.origin + turn(local, grid.yaw)
    edges_a, edges_b = quads, np.roll(quads, -1, axis=1)
    if isinstance(shape, Circle):
        centre, r = pose[:2], shape.radius * scale
        inside = np.all(_cross(edges_a, edges_b, centre[None, None]) >= 0, axis=1)
        d = centre - edges_a
        e = edges_b - edges_a
        tt = np.clip(np.sum(d * e, -1) / np.sum(e * e, -1), 0, 1)
        gap = np.linalg.norm(d - tt[..., None] * e, axis=-1).min(axis=1)
        return {int(c) for c in np.flatnonzero(inside | (gap <= r))}
    hull_verts = posed_vertices(shape.hull, pose[None, :2], pose[None, 2])[0]
    kernel = hull_verts.mean(axis=0) if shape.is_convex else None
    out: set[int] = set()
    for part in shape.convex_parts:
        verts = posed_vertices(part, pose[None, :2], pose[None, 2])[0]
        about = kernel if kernel is not None else pose[:2]
        verts = about + (verts - about) * scale
        v_in = np.all(_cross(edges_a[:, None], edges_b[:, None], verts[None, :, None]) >= 0, axis=2)
        pa, pb = verts, np.roll(verts, -1, axis=0)
        c_in = np.all(_cross(pa[None, None], pb[None, None], quads[:, :, None]) >= 0, axis=2)
        p1, p2 = pa[None, :, None], pb[None, :, None]
        q1, q2 = edges_a[:, None], edges_b[:, None]
        seg = (_cross(q1, q2, p1) * _cross(q1, q2, p2) <= 0) & (
            _cross(p1, p2, q1) * _cross(p1, p2, q2) <= 0
        )
        hit = v_in.any(axis=1) | c_in.any(axis=1) | seg.any(axis=(1, 2))
        out |= {int(c) for c in np.flatnonzero(hit)}
    return out


@pytest.mark.parametrize("name", sorted(ROTATED_SHAPES))
@pytest.mark.parametrize("yaw", [0.3, -2.2, math.pi / 2])
def test_rotated_grid_matches_direct_geometry(name: str, yaw: float) -> None:
    """Overlapped cells, P(collision | x) and the Monte Carlo indicators of a rotated
    grid against the cells' world corners, without the module's frame change."""
    shape = ROTATED_SHAPES[name]
    rng = np.random.default_rng(int(1000 * yaw) % 2**32 + len(name))
    p = rng.choice([0.0, 0.2, 0.6, 1.0], 12 * 9)
    grid = OccupancyGrid(np.array([-0.35, 0.2]), 0.25, 12, 9, p, yaw=yaw)
    corners = grid.cell_corners(np.arange(grid.n_cells))
    i, j = np.arange(grid.n_cells) % 12, np.arange(grid.n_cells) // 12
    np.testing.assert_allclose(
        corners[:, 0], grid.origin + turn(np.column_stack([i, j]) * 0.25, yaw), atol=1e-15
    )
    # World poses around the rotated grid (centre, half-diagonal ~1.9 m).
    centre = grid.origin + turn(np.array([1.5, 1.125]), yaw)
    n = 120
    poses = np.column_stack([centre + rng.uniform(-2.3, 2.3, (n, 2)), rng.uniform(-7, 7, n)])
    cells = overlapped_cells(grid, shape, poses)
    exact = p_collision_given_pose(grid, shape, poses)
    hits = sample_grid_collisions(grid, shape, poses[:, None, :], seed=5)
    u = cell_uniforms(5, np.arange(n)[:, None], np.arange(grid.n_cells)[None, :])
    met = 0
    for k, pose in enumerate(poses):
        got = cell_set(cells[k])
        inner = world_cell_hits(grid, shape, pose, 1.0 - SLACK)
        outer = world_cell_hits(grid, shape, pose, 1.0 + SLACK)
        assert inner <= got <= outer, (pose, inner - got, got - outer)
        if inner != outer:
            continue  # within rounding of a touch
        met += bool(got)
        expected = 1.0 - np.prod([1.0 - p[c] for c in got])
        assert exact[k] == pytest.approx(expected, abs=1e-14)
        assert hits[k, 0] == any(u[k, c] < p[c] for c in got)
    assert met > n // 3  # many poses meet the grid


def test_rotated_grid_gaussian_rule_matches_world_frame_sampling() -> None:
    """The analytic rule of a rotated grid (mean and covariance turned into the grid's
    frame) against the average of P(collision | x) over poses drawn in the world."""
    yaw = 0.9
    p = np.zeros((20, 20))
    p[:, 10] = 1.0  # a certain wall along the grid's y axis ...
    p[8:12, 10] = 0.0  # ... with a doorway
    p[::3, 4] = 0.3
    grid = OccupancyGrid(np.array([2.0, -1.0]), 0.1, 20, 20, p.ravel(), yaw=yaw)
    # A belief stretched along the wall's direction in the world, 28 cm in front of it:
    # a wrongly turned covariance would put it across the wall.
    along = np.array([-math.sin(yaw), math.cos(yaw)])
    across = np.array([math.cos(yaw), math.sin(yaw)])
    mean = np.concatenate([grid.origin + 0.72 * across + 0.6 * along, [0.4]])
    cov = np.zeros((3, 3))
    cov[:2, :2] = 0.25**2 * np.outer(along, along) + 0.03**2 * np.outer(across, across)
    cov[2, 2] = 0.3**2
    shape = ROBOT_RECT
    got = p_collision_gaussian(grid, shape, mean[None], cov[None])[0]
    rng = np.random.default_rng(12)
    x = rng.multivariate_normal(mean, cov, size=100_000)
    cond = p_collision_given_pose(grid, shape, x)
    est, se = cond.mean(), cond.std() / math.sqrt(len(cond))
    assert 0.05 < est < 0.95
    assert abs(got - est) <= 4 * se + GAUSSIAN_ABS_ERROR_ALLOWANCE
    # The same belief with its covariance turned across the wall gives a clearly different
    # answer, so the check above can tell the two apart.
    wrong = np.array(cov)
    wrong[:2, :2] = 0.25**2 * np.outer(across, across) + 0.03**2 * np.outer(along, along)
    assert abs(p_collision_gaussian(grid, shape, mean[None], wrong[None])[0] - est) > 0.05


def test_from_ros_takes_the_origin_yaw() -> None:
    g = OccupancyGrid.from_ros([1.0, 2.0], 0.5, 2, 1, [0, 100], unknown_prior=0.5, yaw=0.25)
    assert g.yaw == 0.25 and g.possibly_occupied
    assert not OccupancyGrid(np.zeros(2), 1.0, 2, 1, np.zeros(2)).possibly_occupied


# --------------------------------------------------------------------------- occupied blocks


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 9),
    st.integers(1, 9),
    st.lists(st.sampled_from([0.0, 0.0, 0.0, 0.2, 0.5, 0.97, 1.0]), min_size=81, max_size=81),
)
def test_occupied_blocks_tile_the_possibly_occupied_cells(
    width: int, height: int, values: list[float]
) -> None:
    """The blocks are disjoint, cover exactly the cells with p > 0, and each block's
    p_any is 1 - prod (1 - p) over its cells (never below it)."""
    p = np.array(values[: width * height]).reshape(height, width)
    grid = OccupancyGrid(np.zeros(2), 0.1, width, height, p)
    blocks, p_any = grid.occupied_blocks
    count = np.zeros((height, width), dtype=int)
    for (i0, j0, i1, j1), value in zip(blocks, p_any, strict=True):
        assert i0 < i1 and j0 < j1
        count[j0:j1, i0:i1] += 1
        exact = 1.0 - np.prod(1.0 - p[j0:j1, i0:i1])
        assert exact <= value <= exact + 1e-10
    np.testing.assert_array_equal(count, (p > 0).astype(int))
