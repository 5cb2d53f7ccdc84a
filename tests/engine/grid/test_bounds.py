"""Tests of the grid bounds and the randomized-QMC estimate (``engine.grid.bounds``).

References, independent of the module's code paths:

* per-cell overlap probabilities: ``scipy.integrate.dblquad`` of the Gaussian density
  over the collision region, its boundary written out by hand (a rounded square; a
  convex polygon from ``scipy.spatial.ConvexHull`` of the pairwise vertex sums);
* collision probabilities: brute-force Monte Carlo that draws the pose from the Gaussian
  (``Generator.multivariate_normal``) and the occupancy of every overlapped cell with a
  numpy Generator (each cell appears once per pose in ``overlapped_cells``, so drawing
  those is drawing the world);
* trajectories: ``sample_grid_collisions`` over random-walk paths (cells drawn once).

Monte Carlo frequencies of N indicators have SE ``sqrt(P (1 - P) / N)``; bounds are
checked against them within 4.5 SE (with P floored at 3 / N so that a zero count does
not make the tolerance zero).
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy import integrate, stats
from scipy.spatial import ConvexHull

from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.grid import (
    GAUSSIAN_ESTIMATE_METHOD,
    GAUSSIAN_TRUNCATION_SIGMAS,
    GRID_LOWER_BOUND_METHOD,
    GRID_UPPER_BOUND_METHOD,
    GridGaussianRisk,
    OccupancyGrid,
    gaussian_risk,
    overlapped_cells,
    p_collision_gaussian,
    p_collision_given_pose,
    sample_grid_collisions,
)
from occrisk_service.engine.grid import bounds as bounds_mod
from occrisk_service.engine.grid.bounds import gaussian_bounds
from occrisk_service.engine.shapes import Circle, Polygon, Shape, polygon, rectangle

Z = 4.5


def mc_tolerance(p: np.ndarray, n: int) -> np.ndarray:
    q = np.maximum(p, 3.0 / n)
    return Z * np.sqrt(q * (1.0 - np.minimum(q, 1.0 - 1.0 / n)) / n)


def gauss_pdf(cov: np.ndarray):
    inv = np.linalg.inv(cov)
    norm = 1.0 / (2 * math.pi * math.sqrt(np.linalg.det(cov)))

    def pdf(y: float, x: float) -> float:
        v = np.array([x, y])
        return float(norm * math.exp(-0.5 * v @ inv @ v))

    return pdf


def dblquad_rounded_square(offset: np.ndarray, cov: np.ndarray, half: float, r: float) -> float:
    """P(x in [-half, half]^2 ⊕ disc(r)) for x ~ N(-offset... ) written as the mass of
    the region about the origin for a density centred at ``offset``."""
    pdf = gauss_pdf(cov)

    def extent(x: float) -> float:
        dx = abs(x) - half
        return r if dx <= 0 else math.sqrt(max(r * r - dx * dx, 0.0))

    val, _ = integrate.dblquad(
        lambda y, x: pdf(y - offset[1], x - offset[0]),
        -half - r,
        half + r,
        lambda x: -half - extent(x),
        lambda x: half + extent(x),
        epsabs=1e-13,
        epsrel=1e-10,
    )
    return val


def dblquad_convex(offset: np.ndarray, cov: np.ndarray, vertices: np.ndarray) -> float:
    """Mass of the convex polygon under N(offset, cov), sliced along x."""
    pdf = gauss_pdf(cov)
    v = vertices[ConvexHull(vertices).vertices]
    w = np.roll(v, -1, axis=0)

    def limits(x: float) -> tuple[float, float]:
        ys = []
        for (x0, y0), (x1, y1) in zip(v, w, strict=True):
            if min(x0, x1) <= x <= max(x0, x1) and x0 != x1:
                ys.append(y0 + (x - x0) * (y1 - y0) / (x1 - x0))
        return (min(ys), max(ys)) if ys else (0.0, 0.0)

    xs = np.unique(v[:, 0])
    total = 0.0
    for a, b in itertools.pairwise(xs):  # split at the vertices: smooth pieces
        val, _ = integrate.dblquad(
            lambda y, x: pdf(y - offset[1], x - offset[0]),
            a,
            b,
            lambda x: limits(x)[0],
            lambda x: limits(x)[1],
            epsabs=1e-13,
            epsrel=1e-10,
        )
        total += val
    return total


def one_cell_grid(p: float, h: float = 0.1, yaw: float = 0.0) -> OccupancyGrid:
    """A 3 x 3 grid with only its centre cell possibly occupied (centre at (0.15, 0.15))."""
    probs = np.zeros((3, 3))
    probs[1, 1] = p
    return OccupancyGrid(np.zeros(2), h, 3, 3, probs.ravel(), yaw=yaw)


# --------------------------------------------------------------------------- per cell


@pytest.mark.parametrize("p", [1.0, 0.3])
@pytest.mark.parametrize(
    ("mean", "cov"),
    [
        ([0.5, 0.2], [[0.02, 0.005], [0.005, 0.01]]),
        ([0.15, 0.4], [[0.001, 0.0], [0.0, 0.003]]),
        ([0.1, 0.1], [[0.0004, 0.0002], [0.0002, 0.0009]]),
        ([0.9, -0.4], [[0.01, 0.0], [0.0, 0.01]]),  # a tail: P ~ 1e-7
    ],
)
def test_circle_cell_term_against_dblquad(mean: list[float], cov: list[list[float]], p: float):
    """One possibly occupied cell: P = p q exactly, q the Gaussian mass of the cell rounded
    by the radius; the bounds bracket it, the upper within 1% (refined by a region
    integral), the lower within 1%."""
    grid = one_cell_grid(p)
    r = 0.12
    m, c = np.array(mean), np.array(cov)
    q = dblquad_rounded_square(m - 0.15, c, 0.05, r)
    up, lo = gaussian_bounds(grid, Circle(r), m[None], c[None])
    truth = p * q
    assert lo[0] <= truth * (1 + 1e-9) + 1e-15
    assert up[0] >= truth * (1 - 1e-9) - 1e-15
    rtol = 0.01 if truth > 1e-6 else 0.1  # the corner gap of the polygons grows in the tail
    assert up[0] <= truth * (1 + rtol) + 1e-12
    assert lo[0] >= truth * (1 - rtol)


@pytest.mark.parametrize("heading", [0.0, 0.7, -2.5])
def test_polygon_cell_term_against_dblquad(heading: float):
    """Known heading: the region is the cell plus the reflected, turned footprint, exact
    (upper = lower = p q up to rounding)."""
    grid = one_cell_grid(0.6)
    shape = polygon([[-0.1, -0.05], [0.2, -0.08], [0.25, 0.06], [-0.05, 0.1]])
    assert isinstance(shape, Polygon)
    m = np.array([0.45, 0.3])
    c = np.array([[0.01, -0.004], [-0.004, 0.006]])
    cs, sn = math.cos(heading), math.sin(heading)
    turned = shape.vertices @ np.array([[cs, sn], [-sn, cs]])
    square = np.array([[-0.05, -0.05], [0.05, -0.05], [0.05, 0.05], [-0.05, 0.05]])
    region = (square[:, None, :] - turned[None, :, :]).reshape(-1, 2)
    q = dblquad_convex(m - 0.15, c, region)
    up, lo = gaussian_bounds(grid, shape, m[None], c[None], heading=[heading])
    np.testing.assert_allclose([up[0], lo[0]], 0.6 * q, rtol=1e-8, atol=1e-14)


@pytest.mark.parametrize("yaw", [0.0, 0.5])
def test_a_wall_of_certain_cells_is_one_term_against_the_half_plane(yaw: float):
    """A long straight wall of certain cells (one block) 4 sigma beyond a disc robot's
    edge: P = Phi(-4) to 1e-40 (the wall reaches 60 sigma along it), and both bounds are
    within 1% of it (a sum over the wall's cells would count ~4 cells per collision)."""
    p = np.zeros((120, 80))
    p[:, 60:63] = 1.0  # x in [3.0, 3.15] (grid frame), y in [0, 6]
    grid = OccupancyGrid(np.array([0.3, -0.2]), 0.05, 80, 120, p.ravel(), yaw=yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    mean = grid.origin + np.array([[2.6 * c - 3.0 * s, 2.6 * s + 3.0 * c]])
    cov = 0.05**2 * np.eye(2)[None]
    up, lo = gaussian_bounds(grid, Circle(0.2), mean, cov)
    truth = stats.norm.sf(4.0)
    assert lo[0] <= truth * (1 + 1e-9) <= up[0] * (1 + 2e-9)
    assert up[0] <= 1.01 * truth
    assert lo[0] >= 0.99 * truth


@settings(max_examples=60, deadline=None)
@given(
    ox=st.floats(-0.6, 0.6),
    oy=st.floats(-0.6, 0.6),
    s1=st.floats(0.005, 0.3),
    s2=st.floats(0.0, 0.3),
    angle=st.floats(0.0, math.pi),
    hx=st.floats(0.02, 0.5),
    hy=st.floats(0.02, 0.5),
    r=st.floats(0.0, 0.3),
)
@example(ox=0.0, oy=2.1592913963615704e-159, s1=0.25, s2=0.25, angle=0.0, hx=0.5, hy=0.5, r=0.0)
def test_cheap_tier_is_an_upper_bound_of_the_region_mass(
    ox: float, oy: float, s1: float, s2: float, angle: float, hx: float, hy: float, r: float
):
    """The product-of-interval-masses bound is never below the region's mass (an
    inscribed-polygon integral, itself below the exact mass). The example: a centre
    1e-159 m from the mean, whose unnormalized Mahalanobis direction had a subnormal
    variance (the bound came out 3.7e-7 below the mass)."""
    v = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    cov = v @ np.diag([s1**2, s2**2]) @ v.T
    kind = bounds_mod._Regions(r, r, None, None)
    off = np.array([[ox, oy]])
    half = np.array([[hx, hy]])
    cheap = bounds_mod._cheap_bound(off, half, cov[None], np.array([0]), np.zeros(1), kind)
    inner = bounds_mod._region_mass(off, half, cov[None], np.zeros(1), kind, "lower")
    outer = bounds_mod._region_mass(off, half, cov[None], np.zeros(1), kind, "upper")
    assert cheap[0] >= inner[0] - 1e-13
    assert outer[0] >= inner[0] - 1e-13


@pytest.mark.parametrize(
    "off", [[2.408429129511692e-09, -5.646704635222868e-10], [-3.58e-10, 1.91e-9]]
)
def test_cheap_tier_holds_when_the_minor_eigenvalue_rounds_to_zero(off):
    """A PSD covariance whose minor eigenvalue (9.9e-18, exactly) comes out of eigh as 0:
    the cheap tier widens each extent by the eigenvalues' rounding, so a nanometre box
    beside the mean keeps a bound above its mass (1.8e-10 by the region integral and
    mpmath; it was 0)."""
    cov = np.array(
        [[0.9126678074548391, 0.28232123669751763], [0.28232123669751763, 0.08733219254516084]]
    )[None]
    kind = bounds_mod._Regions(0.0, 0.0, None, None)
    offset, half = np.array([off]), np.array([[1e-9, 1e-9]])
    cheap = bounds_mod._cheap_bound(offset, half, cov, np.array([0]), np.zeros(1), kind)
    inner = bounds_mod._region_mass(offset, half, cov, np.zeros(1), kind, "lower")
    assert inner[0] > 1e-10
    assert cheap[0] >= inner[0]


# --------------------------------------------------------------------------- vs Monte Carlo


def brute_force(
    grid: OccupancyGrid,
    shape: Shape,
    mean: np.ndarray,
    cov: np.ndarray,
    heading: np.ndarray | None,
    n: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Per-state collision frequency, poses and overlapped cells drawn."""
    p = np.append(grid.probabilities.ravel(), 0.0)  # index -1: no cell
    out = np.empty(len(mean))
    for t in range(len(mean)):
        x = rng.multivariate_normal(mean[t], cov[t], size=n, method="eigh")
        if x.shape[1] == 2:
            x = np.column_stack([x, np.full(n, 0.0 if heading is None else heading[t])])
        cells = overlapped_cells(grid, shape, x)
        out[t] = (rng.random(cells.shape) < p[cells]).any(axis=1).mean()
    return out


# The body origin at the reflex corner (on the boundary: inscribed radius 0).
L_SHAPE = polygon(np.array([[-0.1, -0.1], [0.2, -0.1], [0.2, 0], [0, 0], [0, 0.2], [-0.1, 0.2]]))
SHAPES: dict[str, tuple[Shape, int]] = {
    "circle": (Circle(0.12), 2),
    "circle_d3": (Circle(0.07), 3),
    "rect_known_heading": (rectangle(0.35, 0.15), 2),
    "rect_turning": (rectangle(0.35, 0.15), 3),
    "L_known_heading": (L_SHAPE, 2),
    "L_turning": (L_SHAPE, 3),
}


@pytest.mark.parametrize("yaw", [0.0, 0.8])
@pytest.mark.parametrize("name", sorted(SHAPES))
def test_bounds_hold_against_brute_force_on_random_scenarios(name: str, yaw: float):
    """Random 20 x 20 maps (blocks of certain cells and uncertain cells), random
    covariances (anisotropic, some rank one), random means: lower <= MC <= upper within
    4.5 SE, and the bounds are informative (not 0 and 1 everywhere)."""
    shape, d = SHAPES[name]
    rng = np.random.default_rng(sum(map(ord, name)) + int(10 * yaw))
    n = 12_000
    below_one = above_zero = 0
    for _ in range(3):
        w = 20
        p = np.where(rng.random((w, w)) < 0.05, rng.choice([0.15, 0.5, 0.9], (w, w)), 0.0)
        p[rng.integers(w), :] = 1.0  # a wall (a block)
        p[rng.integers(w - 3) :][:3, rng.integers(w)] = 1.0
        grid = OccupancyGrid(np.array([-0.2, 0.3]), 0.1, w, w, p.ravel(), yaw=yaw)
        steps = 4
        local = rng.uniform(0.2, 1.8, (steps, 2))
        c, s = math.cos(yaw), math.sin(yaw)
        mean = grid.origin + local @ np.array([[c, s], [-s, c]])
        if d == 3:
            mean = np.column_stack([mean, rng.uniform(-math.pi, math.pi, steps)])
        a = rng.normal(size=(steps, d, d)) * rng.uniform(0.01, 0.15, (steps, 1, 1))
        cov = a @ a.transpose(0, 2, 1)
        cov[0] = np.outer(a[0, :, 0], a[0, :, 0])  # rank one
        heading = rng.uniform(-3, 3, steps) if d == 2 else None
        risk = gaussian_risk(grid, shape, mean, cov, heading=heading)
        mc = brute_force(grid, shape, mean, cov, heading, n, rng)
        tol = mc_tolerance(mc, n)
        assert np.all(risk.upper_bound >= mc - tol), (risk.upper_bound, mc)
        assert np.all(risk.lower_bound <= mc + tol), (risk.lower_bound, mc)
        assert np.all(risk.upper_bound <= 1.0)
        assert np.all(risk.lower_bound <= risk.upper_bound)
        below_one += int(np.sum(risk.upper_bound < 0.9))
        above_zero += int(np.sum(risk.lower_bound > 1e-6))
    assert below_one >= 3 and above_zero >= 3


@pytest.mark.parametrize("heading_sd", [0.01, 0.05, 0.1])
def test_turning_rectangle_beside_a_wall_heading_window_bound(heading_sd: float):
    """A 0.5 x 0.2 m rectangle driving along a wall 15 cm from its side: its bounding disc
    (0.27 m) reaches into the wall, so that region alone gives ~0.7; the heading-window
    bounds stay above the Monte Carlo truth, below 0.1 and within 100x of it (measured
    2.4x, ~18x, ~64x)."""
    p = np.zeros((60, 100))
    p[40:43, :] = 1.0  # a wall at y in [2.0, 2.15]
    grid = OccupancyGrid(np.zeros(2), 0.05, 100, 60, p.ravel())
    shape = rectangle(0.5, 0.2)
    mean = np.array([[2.5, 1.75, 0.0]])
    cov = np.diag([0.04**2, 0.04**2, heading_sd**2])[None]
    up, lo = gaussian_bounds(grid, shape, mean, cov)
    rng = np.random.default_rng(int(1000 * heading_sd))
    n = 40_000
    mc = brute_force(grid, shape, mean, cov, None, n, rng)
    tol = mc_tolerance(mc, n)
    assert mc[0] > 5e-5
    assert lo[0] <= mc[0] + tol[0] and up[0] >= mc[0] - tol[0]
    assert up[0] < min(0.1, 100 * mc[0])


def test_truncation_term_is_included_where_the_ellipse_cuts_a_wall(monkeypatch):
    """With k = 0.5 the box of the 0.5-sigma ellipse meets only the middle of a long wall:
    the kept terms alone fall below the truth, the added exp(-k^2/2) restores a bound;
    with the default k the term is exp(-24.5) and only added when some possibly occupied
    cell is left out."""
    p = np.zeros((60, 60))
    p[:, 30] = 0.4  # a wall of uncertain cells along y at x = 3.0 .. 3.1
    grid = OccupancyGrid(np.zeros(2), 0.1, 60, 60, p.ravel())
    shape = Circle(0.01)  # small: it seldom meets two cells at once
    mean = np.array([[2.8, 3.0]])
    cov = np.diag([0.04, 1.0])[None]  # 20 cm across the wall, 1 m along it
    rng = np.random.default_rng(3)
    n = 40_000
    mc = brute_force(grid, shape, mean, cov, None, n, rng)
    tol = mc_tolerance(mc, n)
    assert mc[0] > 0.03
    monkeypatch.setattr(bounds_mod, "GAUSSIAN_TRUNCATION_SIGMAS", 0.5)
    up, _ = gaussian_bounds(grid, shape, mean, cov)
    tail = math.exp(-0.5 * 0.5**2)
    assert up[0] >= mc[0] - tol[0]
    assert up[0] - tail < mc[0] - tol[0]  # the term matters here
    monkeypatch.undo()
    up, _ = gaussian_bounds(grid, shape, mean, cov)
    assert mc[0] - tol[0] <= up[0] < 1.3 * mc[0]
    # Far from the wall with every possibly occupied cell out of reach: exactly the tail.
    far = gaussian_bounds(grid, shape, np.array([[0.5, 3.0]]), np.diag([0.001, 0.001])[None])
    assert far[0][0] == math.exp(-0.5 * GAUSSIAN_TRUNCATION_SIGMAS**2)
    assert far[1][0] == 0.0
    # The only cell in the box (9 sigma beyond the radius, inside the box's one-cell
    # margin): nothing left out, no tail term, the bound ~1e-19.
    near = gaussian_bounds(
        one_cell_grid(0.5), shape, np.array([[0.30, 0.15]]), np.diag([1e-4, 1e-4])[None]
    )
    assert 0.0 < near[0][0] < 1e-15


# --------------------------------------------------------------------------- estimate


def test_risk_fields_exact_states_and_consistency():
    grid = one_cell_grid(0.5)
    shape = rectangle(0.2, 0.1)
    mean = np.array([[0.25, 0.15, 0.2], [0.3, 0.15, 0.2], [0.5, 0.3, 1.0]])
    cov = np.zeros((3, 3, 3))
    cov[1] = np.diag([0.002, 0.003, 0.05])
    cov[2] = np.diag([0.01, 0.01, 0.0])  # known heading: the exact polygon region
    risk = gaussian_risk(grid, shape, mean, cov)
    assert isinstance(risk, GridGaussianRisk)
    assert risk.points == 4096
    assert risk.ci95.shape == (3, 2)
    exact = p_collision_given_pose(grid, shape, mean[:1])[0]
    assert exact == 0.5  # the rectangle at the first mean overlaps the cell
    for f in (risk.estimate, risk.upper_bound, risk.lower_bound, *risk.ci95.T):
        assert f[0] == exact
    assert risk.std_error[0] == 0.0
    np.testing.assert_array_equal(risk.estimate, p_collision_gaussian(grid, shape, mean, cov))
    assert np.all(risk.ci95[:, 0] >= risk.lower_bound)
    assert np.all(risk.ci95[:, 1] <= risk.upper_bound)
    assert np.all(risk.ci95[:, 0] <= risk.ci95[:, 1])
    assert np.all(risk.std_error[1:] > 0)
    # Deterministic.
    again = gaussian_risk(grid, shape, mean, cov)
    np.testing.assert_array_equal(again.upper_bound, risk.upper_bound)
    np.testing.assert_array_equal(again.std_error, risk.std_error)
    for text in (GAUSSIAN_ESTIMATE_METHOD, GRID_UPPER_BOUND_METHOD, GRID_LOWER_BOUND_METHOD):
        assert "independent" in text and "Gaussian" in text


def test_rqmc_interval_covers_at_its_nominal_rate():
    """Over 100 root seeds of the scrambles the 95% interval covers a 2**19-point
    reference at >= 95% within 3 binomial SE, and the mean reported variance matches the
    variance of the estimates over seeds (ratio inside the chi-square 99.9% range)."""
    p = np.zeros((12, 12))
    p[:, 6] = 0.7
    p[3, 2:5] = 1.0
    grid = OccupancyGrid(np.zeros(2), 0.1, 12, 12, p.ravel())
    shape = Circle(0.15)
    mean = np.array([[0.45, 0.5]])
    cov = np.array([[[0.01, 0.004], [0.004, 0.02]]])
    ref = gaussian_risk(grid, shape, mean, cov, n_points=1 << 19, scrambles=16, seed=12345)
    seeds = 100
    est = np.empty(seeds)
    var = np.empty(seeds)
    covered = 0
    for k in range(seeds):
        r = gaussian_risk(grid, shape, mean, cov, seed=k)
        est[k], var[k] = r.estimate[0], r.std_error[0] ** 2
        covered += int(r.ci95[0, 0] <= ref.estimate[0] <= r.ci95[0, 1])
    assert ref.std_error[0] < 0.1 * math.sqrt(var.mean())
    assert 0.05 < ref.estimate[0] < 0.95
    assert covered >= seeds * 0.95 - 3 * math.sqrt(seeds * 0.95 * 0.05)
    ratio = est.var(ddof=1) / var.mean()
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], seeds - 1) / (seeds - 1)
    assert lo / 1.5 < ratio < hi * 1.5  # slack: var.mean() is itself estimated (R = 8)


# --------------------------------------------------------------------------- target


def room_map(side: int = 384, h: float = 0.05) -> OccupancyGrid:
    """A 19.2 m x 19.2 m map at 5 cm: outer walls, a wall with a doorway, a corridor,
    furniture, an unknown region (0.5) and 1% noise cells (0.2..0.8)."""
    rng = np.random.default_rng(0)
    occ = np.zeros((side, side))
    occ[:3, :] = occ[-3:, :] = occ[:, :3] = occ[:, -3:] = 1.0
    occ[:, 190:193] = 1.0
    occ[170:200, 190:193] = 0.0
    occ[150:153, 40:190] = 1.0  # corridor walls, the corridor y in [7.65, 10.3] m
    occ[206:209, 40:190] = 1.0
    occ[60:90, 250:300] = 1.0
    occ[300:, :80] = 0.5
    noise = (rng.random((side, side)) < 0.01) & (occ == 0)
    occ[noise] = rng.uniform(0.2, 0.8, int(noise.sum()))
    corridor = occ[153:206, 40:190]
    corridor[corridor < 1.0] = 0.0
    return OccupancyGrid(np.zeros(2), h, side, side, occ.ravel())


def test_target_free_space_path_on_a_real_map_sized_grid():
    """A circle robot drives 4 m along a corridor 35 cm from a wall, sigma growing from
    3 to 9.5 cm (a random walk): the trajectory Monte Carlo (cells drawn once) is below
    1e-3 and the sum of the 21 per-state upper bounds is below 0.01 (measured 3.4e-4)."""
    grid = room_map()
    shape = Circle(0.2)
    steps = 21
    t = np.arange(steps)
    mean = np.array([3.0, 8.2]) + 0.2 * t[:, None] * np.array([1.0, 0.0])
    q0, q = 1e-3, 4e-4
    cov = (q0 + q * t)[:, None, None] * np.eye(2)
    risk = gaussian_risk(grid, shape, mean, cov)
    assert risk.upper_bound.sum() < 0.01
    rng = np.random.default_rng(5)
    n = 20_000
    walk = np.cumsum(rng.normal(size=(n, steps - 1, 2)) * math.sqrt(q), axis=1)
    start = rng.normal(size=(n, 1, 2)) * math.sqrt(q0)
    poses = mean[None] + np.concatenate([start, start + walk], axis=1)
    hits = sample_grid_collisions(grid, shape, poses, seed=1)
    k = int(hits.any(axis=1).sum())
    # One-sided 99.9% Clopper-Pearson upper limit of the trajectory probability.
    assert stats.beta.ppf(0.999, k + 1, n - k) < 1e-3
    per_state = hits.mean(axis=0)
    assert np.all(risk.upper_bound >= per_state - mc_tolerance(per_state, n))


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "loc"),
    [
        ({"mean": np.zeros((2, 4))}, "mean"),
        ({"cov": np.zeros((2, 3, 3))}, "cov"),
        ({"n_points": 1000}, "n_points"),
        ({"scrambles": 3}, "scrambles"),
        ({"shape": "disc"}, "shape"),
    ],
)
def test_validation_names_the_field(kwargs: dict[str, Any], loc: str):
    args: dict[str, Any] = {
        "grid": one_cell_grid(0.5),
        "shape": Circle(0.1),
        "mean": np.zeros((2, 2)),
        "cov": np.zeros((2, 2, 2)),
    }
    args.update(kwargs)
    with pytest.raises(InvalidInputError) as info:
        gaussian_risk(**args)
    assert info.value.loc == (loc,)


# --------------------------------------------------------------------------- batching


def _patchy_grid(rng: np.random.Generator, p_uncertain: float | None = None) -> OccupancyGrid:
    """A 40 x 30 grid (h = 0.1, offset origin): certain rectangles of several sizes and
    scattered uncertain cells (p random, or all ``p_uncertain``)."""
    p = np.zeros((30, 40))
    for _ in range(6):
        j, i = rng.integers(0, 27), rng.integers(0, 36)
        p[j : j + rng.integers(1, 4), i : i + rng.integers(1, 5)] = 1.0
    cells = rng.random((30, 40)) < 0.05
    p[cells & (p < 1.0)] = rng.uniform(0.05, 0.9, cells.sum())[: (cells & (p < 1.0)).sum()]
    if p_uncertain is not None:
        p = np.where(cells, p_uncertain, 0.0)
    return OccupancyGrid(np.array([-1.3, 0.4]), 0.1, 40, 30, p.ravel())


def test_nearby_items_are_those_of_the_truncation_box_by_brute_force():
    """The (state, item) pairs found through the summed-area table equal a brute-force
    enumeration of the cells of each state's box (every column and row of it), each
    certain cell replaced by its block."""
    rng = np.random.default_rng(21)
    grid = _patchy_grid(rng)
    n = 40
    mean = np.column_stack([rng.uniform(-2.0, 3.5, n), rng.uniform(0.0, 3.8, n), np.zeros(n)])
    sd = rng.uniform(0.0, 0.2, (n, 2))
    cov = np.zeros((n, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = sd[:, 0] ** 2, sd[:, 1] ** 2
    reach = 0.25
    state, centre, half, p, dropped, _ = bounds_mod._nearby_items(grid, mean, cov, reach)
    got = {
        (int(s), *np.round(c, 9), *np.round(hf, 9), float(q))
        for s, c, hf, q in zip(state, centre, half, p, strict=True)
    }
    blocks, block_of = grid._certain_blocks
    listed = {int(c): k for k, c in enumerate(grid._occupied)}
    expected = set()
    kept = np.zeros(n, dtype=int)
    k, h = GAUSSIAN_TRUNCATION_SIGMAS, grid.resolution
    for s in range(n):
        r = k * sd[s] + reach
        lo = (mean[s, :2] - r - grid.origin) / h
        hi = (mean[s, :2] + r - grid.origin) / h
        for j in range(max(0, math.floor(lo[1]) - 1), min(grid.height, math.floor(hi[1]) + 2)):
            for i in range(max(0, math.floor(lo[0]) - 1), min(grid.width, math.floor(hi[0]) + 2)):
                if grid.probabilities[j, i] == 0.0:
                    continue
                kept[s] += 1
                b = block_of[listed[j * grid.width + i]]
                i0, j0, i1, j1 = blocks[b] if b >= 0 else (i, j, i + 1, j + 1)
                c = grid.origin + 0.5 * h * np.array([i0 + i1, j0 + j1])
                hf = 0.5 * h * np.array([i1 - i0, j1 - j0])
                q = 1.0 if b >= 0 else float(grid.probabilities[j, i])
                expected.add((s, *np.round(c, 9), *np.round(hf, 9), q))
    assert got == expected
    assert len(state) == len(got)  # one pair per (state, item)
    np.testing.assert_array_equal(dropped, kept < grid._occupied.size)
    assert 0 < len(got) and np.any(kept == 0)


def test_refinement_and_lower_bookkeeping_against_direct_region_integrals(monkeypatch):
    """With the cheap tier replaced by the (valid, useless) bound 1, every item of a state
    with equal p is refined, so upper = sum_i p q_i^up + tail and lower = p q^lo of the
    item with the largest q^up (or of a runner-up within a factor 2 of it): checked
    against p_rounded_polygon_bound item by item. The lower of a state is first guessed
    on its first cheap item and redone where the largest moved: that path is taken
    here."""
    from occrisk_service.engine import region

    rng = np.random.default_rng(8)
    grid = _patchy_grid(rng, p_uncertain=0.4)
    n = 30
    mean = np.column_stack([rng.uniform(-1.0, 2.5, n), rng.uniform(0.6, 3.2, n), np.zeros(n)])
    a = rng.normal(size=(n, 2, 2)) * 0.06
    cov = a @ a.transpose(0, 2, 1) + 1e-4 * np.eye(2)
    shape = Circle(0.15)
    monkeypatch.setattr(
        bounds_mod, "_cheap_bound", lambda offset, *args, **kw: np.ones(offset.shape[0])
    )
    upper, lower = gaussian_bounds(grid, shape, mean[:, :2], cov)
    state, centre, half, p, dropped, _ = bounds_mod._nearby_items(grid, mean, cov, 0.15)
    tail = math.exp(-0.5 * GAUSSIAN_TRUNCATION_SIGMAS**2)
    moved = 0
    for s in range(n):
        items = np.flatnonzero(state == s)
        assert items.size <= bounds_mod._MAX_REFINED
        if items.size == 0:
            assert lower[s] == 0.0
            continue
        off = mean[s, :2] - centre[items]
        q_up, q_lo = (
            np.array(
                [
                    region.p_rounded_polygon_bound(
                        off[k : k + 1], cov[s : s + 1], _corners(half[i]), 0.15, side, 24
                    )[0]
                    for k, i in enumerate(items)
                ]
            )
            for side in ("upper", "lower")
        )
        expected = np.sum(p[items] * q_up) + (tail if dropped[s] else 0.0)
        np.testing.assert_allclose(upper[s], min(expected, 1.0), rtol=1e-9, atol=1e-15)
        value = p[items] * q_up
        ranked = np.argsort(-value, kind="stable")
        top = int(ranked[0])
        moved += top != 0
        # The largest term's inner integral, or a runner-up's (the next 3, within 2x).
        tried = [k for k in ranked[: bounds_mod._LOWER_TRIES] if value[k] >= 0.5 * value[top]]
        expected_lower = max(p[items[k]] * q_lo[k] for k in tried)
        np.testing.assert_allclose(lower[s], expected_lower, rtol=1e-9, atol=1e-15)
    assert moved > 0


def _corners(half: np.ndarray) -> np.ndarray:
    hx, hy = half
    return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])


def test_region_integrals_of_all_item_sizes_and_both_sides_share_one_call(monkeypatch):
    """The cost of a region integral is mostly per call: items of every size, and the
    lower bound's items, go to p_rounded_boxes_bound together (at most one call per
    refinement round plus one), and each row's value is what it gets alone."""
    from occrisk_service.engine import region

    calls: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    inner = region.p_rounded_boxes_bound

    def spy(mean, cov, half, radius, side, segments):
        out = inner(mean, cov, half, radius, side, segments)
        calls.append((np.asarray(half), np.broadcast_to(side, (len(mean),)), out))
        alone = [
            inner(mean[i : i + 1], cov[i : i + 1], half[i : i + 1], radius[i], side[i], segments)[0]
            for i in range(len(mean))
        ]
        np.testing.assert_array_equal(out, alone)
        return out

    monkeypatch.setattr(region, "p_rounded_boxes_bound", spy)
    rng = np.random.default_rng(4)
    grid = _patchy_grid(rng)
    n = 60
    mean = np.column_stack([rng.uniform(-1.3, 2.7, n), rng.uniform(0.4, 3.4, n)])
    a = rng.normal(size=(n, 2, 2)) * 0.08
    cov = a @ a.transpose(0, 2, 1)
    upper, lower = gaussian_bounds(grid, Circle(0.2), mean, cov)
    assert 1 <= len(calls) <= bounds_mod._PASSES + 1
    half, side, _ = calls[0]
    assert len(np.unique(half, axis=0)) >= 2 and set(side) == {"lower", "upper"}
    assert np.all(lower <= upper) and np.any(lower > 1e-3)


def _random_poses(
    rng: np.random.Generator, positions: np.ndarray, d: int, scale: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Pose means at ``positions`` (with a random heading when d = 3), random
    covariances of standard deviations about ``scale``, and a known heading when d = 2."""
    steps = positions.shape[0]
    mean = positions
    if d == 3:
        mean = np.column_stack([positions, rng.uniform(-math.pi, math.pi, steps)])
    a = rng.normal(size=(steps, d, d)) * rng.uniform(*scale, (steps, 1, 1))
    heading = rng.uniform(-3, 3, steps) if d == 2 else None
    return mean, a @ a.transpose(0, 2, 1), heading


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_blocks_of_uncertain_cells_count_once_against_brute_force(name: str, monkeypatch):
    """A band and a square of uncertain cells beside the poses: each block may count as
    P(some cell occupied) times the footprint meeting it, which is still above the brute
    force (4.5 SE), never above the sum of its cells' terms, and below it somewhere (by
    up to ~20% here; the lesson lab's map: 0.62 summed over its states against 1.27)."""
    shape, d = SHAPES[name]
    rng = np.random.default_rng(sum(map(ord, name)) + 7)
    w = 20
    p = np.zeros((w, w))
    p[11:13, :] = 0.5  # a band of unknown cells
    p[4:7, 12:15] = 0.8
    p[rng.random((w, w)) < 0.03] = 0.3
    grid = OccupancyGrid(np.array([-0.2, 0.3]), 0.1, w, w, p.ravel(), yaw=0.3)
    steps = 5
    local = np.column_stack([rng.uniform(0.3, 1.7, steps), rng.uniform(0.85, 1.05, steps)])
    c, s = math.cos(0.3), math.sin(0.3)
    positions = grid.origin + local @ np.array([[c, s], [-s, c]])
    mean, cov, heading = _random_poses(rng, positions, d, (0.02, 0.08))
    risk = gaussian_risk(grid, shape, mean, cov, heading=heading)
    n = 12_000
    mc = brute_force(grid, shape, mean, cov, heading, n, rng)
    assert np.all(risk.upper_bound >= mc - mc_tolerance(mc, n)), (risk.upper_bound, mc)
    monkeypatch.setattr(bounds_mod, "_by_blocks", lambda *args: args[-1])
    cell_wise = gaussian_risk(grid, shape, mean, cov, heading=heading).upper_bound
    assert np.all(risk.upper_bound <= cell_wise)
    assert np.any(risk.upper_bound < cell_wise - 1e-3), (risk.upper_bound, cell_wise)


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_a_state_in_a_batch_gets_the_bounds_it_gets_alone_on_a_rotated_grid(name: str):
    """Bit for bit: the rotation into the grid's frame is elementwise (a matrix product's
    rounding depends on how many rows it gets, and a 2-ulp shift could change which of
    tied items gives the lower bound: 0.498 in a batch, 3.5e-33 alone, before)."""
    shape, d = SHAPES[name]
    rng = np.random.default_rng(sum(map(ord, name)) + 11)
    p = np.where(rng.random((20, 20)) < 0.2, rng.choice([0.3, 0.7, 1.0], (20, 20)), 0.0)
    grid = OccupancyGrid(np.array([-1.0, 0.5]), 0.08, 20, 20, p.ravel(), yaw=1.443)
    steps = 7
    positions = grid.origin + rng.uniform(-1.5, 1.5, (steps, 2))
    mean, cov, heading = _random_poses(rng, positions, d, (0.005, 0.2))
    together = gaussian_risk(grid, shape, mean, cov, heading=heading)
    for t in range(steps):
        alone = gaussian_risk(
            grid,
            shape,
            mean[t : t + 1],
            cov[t : t + 1],
            heading=None if heading is None else heading[t : t + 1],
        )
        for field in ("estimate", "upper_bound", "lower_bound", "ci95"):
            assert np.array_equal(getattr(alone, field)[0], getattr(together, field)[t]), (t, field)


def test_lower_bound_tries_the_runners_up_of_a_near_tie():
    """A turning rectangle (bounding radius 0.19 m, inscribed 0.075 m) at a certain cell
    0.15 m away (its upper term ~1, its inner region empty) and on an uncertain cell
    (p = 0.6, inside the inscribed disc): the lower bound comes from the second, ~0.6,
    not ~0 from the first; both bounds hold against brute force."""
    shape = rectangle(0.35, 0.15)
    p = np.zeros((10, 10))
    p[5, 6] = 1.0  # cell [0.6, 0.7] x [0.5, 0.6]
    p[5, 4] = 0.6  # cell [0.4, 0.5] x [0.5, 0.6]: under the pose
    grid = OccupancyGrid(np.zeros(2), 0.1, 10, 10, p.ravel())
    mean = np.array([[0.45, 0.55, 0.3]])
    cov = np.diag([1e-6, 1e-6, 0.5])[None]
    risk = gaussian_risk(grid, shape, mean, cov)
    n = 20_000
    mc = brute_force(grid, shape, mean, cov, None, n, np.random.default_rng(2))
    tol = mc_tolerance(mc, n)
    assert risk.lower_bound[0] > 0.55, risk.lower_bound
    assert risk.lower_bound[0] <= mc[0] + tol[0] and risk.upper_bound[0] >= mc[0] - tol[0]
