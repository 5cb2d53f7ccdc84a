"""Gaussian probability of convex polygons and rounded polygons (engine.region).

References are independent of the implementation: a 20-digit mpmath quadrature in
the ORIGINAL frame (outer over x between the polygon's x-limits, the density
integrated exactly over the chord in y), scipy ``dblquad`` of the density itself,
closed forms, p_disc, Monte Carlo, and an mpmath quadrature of the exact rounded
rectangle (arcs included) for the safety of the bounds.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import mpmath as mp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats
from scipy.spatial import ConvexHull

from occrisk_service.engine.disc import p_disc
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.region import (
    minkowski_sum,
    p_convex_polygon,
    p_convex_polygons,
    p_rounded_boxes_bound,
    p_rounded_polygon_bound,
    p_rounded_polygon_bounds,
)
from occrisk_service.engine.shapes import rectangle, rotation

ABS_TOL = 1e-10
REL_TOL = 1e-8


def assert_accurate(p: float, ref: float) -> None:
    """The accuracy target: |err| <= 1e-10 and, where P > 1e-12, |err| / P <= 1e-8."""
    err = abs(p - ref)
    assert err <= ABS_TOL, (p, ref, err)
    if ref > 1e-12:
        assert err <= REL_TOL * ref, (p, ref, err / ref)


# --------------------------------------------------------------------------
# Independent references
# --------------------------------------------------------------------------


def _chord_y(verts: list[tuple[mp.mpf, mp.mpf]], x: mp.mpf) -> tuple[mp.mpf, mp.mpf] | None:
    ys = []
    k = len(verts)
    for i in range(k):
        (x0, y0), (x1, y1) = verts[i], verts[(i + 1) % k]
        if x0 == x1:
            if x == x0:
                ys += [y0, y1]
        elif min(x0, x1) <= x <= max(x0, x1):
            ys.append(y0 + (x - x0) * (y1 - y0) / (x1 - x0))
    return (min(ys), max(ys)) if ys else None


def mp_reference(mean, cov, vertices, dps: int = 20) -> float:
    """P by mpmath (20 digits) in the original frame: outer integral over x of the
    density of x times the conditional normal mass of the chord ``[y_lo(x), y_hi(x)]``.

    Breakpoints at the vertices' x, at m_x + k s_x, and where the conditional mean of
    y is j conditional sigmas from an edge line (sharp features of the integrand).
    """
    with mp.workdps(dps):
        verts = [(mp.mpf(float(a)), mp.mpf(float(b))) for a, b in np.asarray(vertices)]
        mx, my = (mp.mpf(float(c)) for c in mean)
        sxx, sxy, syy = (mp.mpf(float(c)) for c in (cov[0][0], cov[0][1], cov[1][1]))
        sx = mp.sqrt(sxx)
        beta = sxy / sxx
        sig = mp.sqrt(syy - sxy**2 / sxx)

        def f(x):
            c = _chord_y(verts, x)
            if c is None:
                return mp.mpf(0)
            mu = my + beta * (x - mx)
            lo, hi = (c[0] - mu) / sig, (c[1] - mu) / sig
            mass = mp.ncdf(-lo) - mp.ncdf(-hi) if lo > 0 else mp.ncdf(hi) - mp.ncdf(lo)
            return mp.npdf(x, mx, sx) * mass

        xs = [v[0] for v in verts]
        pts = set(xs)
        for z in (0, 1, 2, 4, 8, 16):
            pts |= {mx + z * sx, mx - z * sx}
        k = len(verts)
        for i in range(k):
            (x0, y0), (x1, y1) = verts[i], verts[(i + 1) % k]
            if x0 == x1 or (y1 - y0) / (x1 - x0) == beta:
                continue
            g = (y1 - y0) / (x1 - x0)
            for j in (-16, -8, -4, -2, -1, 0, 1, 2, 4, 8, 16):
                pts.add((j * sig - y0 + g * x0 + my - beta * mx) / (g - beta))
        pts = sorted(p for p in pts if min(xs) <= p <= max(xs))
        return float(mp.quad(f, pts, method="gauss-legendre"))


def dblquad_reference(mean, cov, vertices) -> float:
    """scipy dblquad of the bivariate normal density over the polygon: x-limits from
    the polygon, y-limits from its chord at x."""
    v = np.asarray(vertices, dtype=float)
    inv = np.linalg.inv(cov)
    norm = 1.0 / (2.0 * math.pi * math.sqrt(np.linalg.det(cov)))
    verts = [(mp.mpf(a), mp.mpf(b)) for a, b in v]

    def density(y: float, x: float) -> float:
        dx, dy = x - mean[0], y - mean[1]
        q = inv[0, 0] * dx * dx + 2 * inv[0, 1] * dx * dy + inv[1, 1] * dy * dy
        return norm * math.exp(-0.5 * q)

    def chord(x: float, end: int) -> float:
        c = _chord_y(verts, mp.mpf(x))
        return float(c[end]) if c is not None else 0.0

    # One dblquad per slab between consecutive vertex x's: the chord ends are linear
    # there (QUADPACK can miss a kink hidden in a narrow slab).
    xs = np.unique(v[:, 0])
    total = 0.0
    for a, b in itertools.pairwise(xs):
        val, _ = integrate.dblquad(
            density,
            float(a),
            float(b),
            lambda x: chord(x, 0),
            lambda x: chord(x, 1),
            epsabs=1e-14,
            epsrel=1e-12,
        )
        total += val
    return total


def random_convex(rng: np.random.Generator, k: int, scale: float = 1.0) -> np.ndarray:
    """A random convex polygon (CCW) with up to k vertices."""
    ang = np.sort(rng.uniform(0.0, 2.0 * math.pi, k))
    rad = rng.uniform(0.5, 1.5, k)
    pts = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)]) * scale
    pts = pts + rng.normal(size=2) * 0.5 * scale
    return pts[ConvexHull(pts).vertices]


def random_cov(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    a = rng.normal(size=(2, 2))
    return (a @ a.T + 0.05 * np.eye(2)) * scale**2


def p1(mean, cov, vertices) -> float:
    return float(p_convex_polygon(np.asarray(mean)[None], np.asarray(cov)[None], vertices)[0])


# --------------------------------------------------------------------------
# p_convex_polygon against the references
# --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_matches_dblquad_of_the_density_on_random_cases(seed):
    rng = np.random.default_rng(seed)
    v = random_convex(rng, int(rng.integers(3, 7)))
    mean = rng.normal(size=2)
    cov = random_cov(rng, rng.uniform(0.3, 1.0))
    assert_accurate(p1(mean, cov, v), dblquad_reference(mean, cov, v))


SQUARE = rectangle(2.0, 1.0, 0.4).vertices  # 2 x 1, rotated
R07 = rotation(0.7)
ELONG = R07 @ np.diag([1.0, 1e-6]) @ R07.T  # sigmas 1 and 1e-3: 1e3:1, rotated
CORNER = SQUARE[0]
EDGE_MID = 0.5 * (SQUARE[0] + SQUARE[3])
INWARD = -EDGE_MID / np.linalg.norm(EDGE_MID)
LONG = rectangle(100.0, 4.0, 1e-3).vertices  # an edge 1 mrad off the principal axis

EXTREMES = {
    "elongated-inside": ([0.1, 0.2], ELONG),
    "elongated-small-inside": ([0.1, 0.2], 0.01 * ELONG),
    "elongated-near-corner": (0.9 * CORNER, 0.05 * ELONG),
    "elongated-outside": ([0.3, 1.0], 0.04 * ELONG),
    "tiny-sigma-near-edge": (EDGE_MID + 0.5e-4 * INWARD, 1e-8 * np.eye(2)),
    "tiny-sigma-near-vertex": ((1 - 1e-4) * CORNER, 1e-8 * np.eye(2)),
    "tiny-sigma-near-vertex-aniso": ((1 - 1e-4) * CORNER, 1e-8 * np.diag([4.0, 1.0])),
    "tiny-sigma-just-outside-edge": (EDGE_MID - 2e-4 * INWARD, 1e-8 * np.eye(2)),
    "huge-sigma": ([0.3, -0.2], 1e6 * np.eye(2)),
    "huge-sigma-offset": ([30.0, 20.0], R07 @ np.diag([300.0, 100.0]) @ R07.T),
    "far-outside-1e-8": ([0.0, 3.3], np.diag([0.3, 0.25])),
    "far-outside-1e-9-correlated": ([3.5, 3.0], np.array([[0.3, 0.1], [0.1, 0.25]])),
    "far-outside-1e-10": ([0.0, 5.5], np.diag([1.0, 0.64])),
}


@pytest.mark.parametrize("name", list(EXTREMES))
def test_matches_mpmath_reference_at_the_extremes(name):
    mean, cov = (np.asarray(a, dtype=float) for a in EXTREMES[name])
    ref = mp_reference(mean, cov, SQUARE)
    assert_accurate(p1(mean, cov, SQUARE), ref)


@pytest.mark.parametrize("mean_x", [-3.0, 20.0])
@pytest.mark.parametrize("offset", [0.3, -0.5])
def test_edge_nearly_parallel_to_the_principal_axis(mean_x, offset):
    """The chord end Phi(u(t)) is a sharp step in t; cuts at u-levels resolve it
    (t-cuts alone leave a 1e-6 error here)."""
    mean, cov = np.array([mean_x, 2.0 + offset]), np.diag([2.0, 1.0])
    assert_accurate(p1(mean, cov, LONG), mp_reference(mean, cov, LONG))


@pytest.mark.parametrize("seed", range(4))
def test_matches_mpmath_reference_on_random_cases(seed):
    rng = np.random.default_rng(100 + seed)
    v = random_convex(rng, 6, rng.uniform(0.5, 3.0))
    mean = rng.normal(size=2) * 2.0
    cov = random_cov(rng, rng.uniform(0.1, 2.0))
    assert_accurate(p1(mean, cov, v), mp_reference(mean, cov, v))


# --------------------------------------------------------------------------
# Closed forms
# --------------------------------------------------------------------------


def _mp_mass(lo: float, hi: float) -> mp.mpf:
    return mp.ncdf(-lo) - mp.ncdf(-hi) if lo > 0 else mp.ncdf(hi) - mp.ncdf(lo)


def test_axis_aligned_rectangle_with_diagonal_covariance_is_a_product():
    """N = 600 states (several chunks), tails down to 1e-15 and tiny/huge sigmas."""
    rng = np.random.default_rng(7)
    x1, x2, y1, y2 = -1.0, 2.0, -0.5, 1.5
    v = np.array([[x1, y1], [x2, y1], [x2, y2], [x1, y2]])
    n = 600
    sd = np.exp(rng.uniform(np.log(1e-3), np.log(30.0), size=(n, 2)))
    mean = rng.uniform(-4.0, 5.0, size=(n, 2))
    cov = np.zeros((n, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = sd[:, 0] ** 2, sd[:, 1] ** 2
    p = p_convex_polygon(mean, cov, v)
    with mp.workdps(30):
        for i in range(n):
            (mx, my), (sx, sy) = mean[i], sd[i]
            ref = _mp_mass((x1 - mx) / sx, (x2 - mx) / sx) * _mp_mass(
                (y1 - my) / sy, (y2 - my) / sy
            )
            assert_accurate(float(p[i]), float(ref))


@pytest.mark.parametrize("gap", [-6.0, -2.0, 0.0, 0.7, 3.0, 6.3])
@pytest.mark.parametrize("yaw", [0.0, 0.3, 2.0])
def test_huge_polygon_is_a_half_plane(gap, yaw):
    """Only one edge of a 2e4 x 2e4 square is within reach: P = Phi(gap)."""
    rot = rotation(yaw)
    big = np.array([[-1e4, -1e4], [1e4, -1e4], [1e4, 0.0], [-1e4, 0.0]]) @ rot.T
    normal = rot @ np.array([0.0, 1.0])  # outward normal of the edge through 0
    cov = np.array([[0.5, 0.2], [0.2, 0.3]])
    s_n = math.sqrt(normal @ cov @ normal)
    mean = -gap * s_n * normal + 5.0 * (rot @ np.array([1.0, 0.0]))
    with mp.workdps(30):
        ref = float(mp.ncdf(gap))
    assert_accurate(p1(mean, cov, big), ref)


# --------------------------------------------------------------------------
# Singular covariances
# --------------------------------------------------------------------------


def test_zero_covariance_is_the_indicator_of_the_closed_polygon():
    v = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    mean = np.array(
        [[0.5, 0.5], [0.0, 0.0], [1.0, 0.5], [0.5, 1.0], [1.0 + 1e-9, 0.5], [0.5, -1e-12]]
    )
    p = p_convex_polygon(mean, np.zeros((6, 2, 2)), v)
    np.testing.assert_array_equal(p, [1.0, 1.0, 1.0, 1.0, 0.0, 0.0])


def _mp_line_mass(mean, direction, sigma, vertices) -> float:
    """Normal mass of the chord of the line mean + tau direction (half-plane clip)."""
    with mp.workdps(30):
        lo, hi = -mp.inf, mp.inf
        v = np.asarray(vertices)
        for i in range(len(v)):
            a, b = v[i], v[(i + 1) % len(v)]
            n = (mp.mpf(b[1]) - a[1], mp.mpf(a[0]) - b[0])
            num = n[0] * (mp.mpf(a[0]) - mean[0]) + n[1] * (mp.mpf(a[1]) - mean[1])
            den = n[0] * direction[0] + n[1] * direction[1]
            if den > 0:
                hi = min(hi, num / den)
            elif den < 0:
                lo = max(lo, num / den)
            elif num < 0:
                return 0.0
        if not lo < hi:
            return 0.0
        return float(_mp_mass(lo / sigma, hi / sigma))


@pytest.mark.parametrize(
    ("angle", "mean", "sigma"),
    [
        (0.3, [0.1, 0.2], 0.5),
        (1.2, [0.5, -0.1], 2.0),
        (0.4, [0.0, 0.0], 0.01),
        (-0.7, [3.0, 3.0], 1.0),  # the line misses the polygon
        (0.0, [0.2, 0.3], 0.3),
        (math.pi / 2, [0.95, -3.0], 4.0),
        (0.2, [4.0, 1.0], 0.5),  # far along the line: tail
    ],
)
def test_rank_one_covariance_is_the_chord_mass(angle, mean, sigma):
    d = np.array([math.cos(angle), math.sin(angle)])
    mean = np.asarray(mean)
    cov = sigma**2 * np.outer(d, d)
    ref = _mp_line_mass(mean, d, sigma, SQUARE)
    assert_accurate(p1(mean, cov, SQUARE), ref)
    # Nearly singular (minor sigma 1e-7 of the major one) takes the 2-D path and
    # agrees: the limit is regular.
    near = rotation(angle) @ np.diag([sigma**2, (1e-7 * sigma) ** 2]) @ rotation(angle).T
    assert abs(p1(mean, near, SQUARE) - ref) <= 1e-9


def test_rank_one_along_an_edge_counts_the_closed_edge():
    v = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    cov = np.diag([0.25, 0.0])  # y degenerate, x not
    p = p1([1.0, 1.0], cov, v)  # the support line is the top edge
    with mp.workdps(30):
        ref = float(mp.ncdf(2.0) - mp.ncdf(-2.0))
    assert abs(p - ref) <= 1e-15
    assert p1([1.0, 1.0 + 1e-12], cov, v) == 0.0
    # x degenerate, y not (the major axis is y).
    assert (
        abs(p1([1.0, 0.5], np.diag([0.0, 0.04]), v) - float(mp.ncdf(2.5) - mp.ncdf(-2.5))) < 1e-15
    )


# --------------------------------------------------------------------------
# Rounded-polygon bounds
# --------------------------------------------------------------------------


def test_bounds_bracket_p_disc_for_a_point_polygon():
    """A 1e-9 triangle around 0 rounded by R is within [disc(R), disc(R + 1e-9)]; the
    M-gons sit within [disc(R cos(pi/M)), disc(R / cos(pi/M))]."""
    rng = np.random.default_rng(3)
    n, radius, m_seg = 40, 0.8, 64
    delta = 1e-9
    tri = delta * np.array([[1.0, 0.0], [-0.5, 0.8], [-0.5, -0.8]])
    mean = rng.normal(size=(n, 2)) * 1.5
    cov = np.array([random_cov(rng, s) for s in rng.uniform(0.05, 1.0, n)])
    lower, upper = p_rounded_polygon_bounds(mean, cov, tri, radius, m_seg)
    c = math.cos(math.pi / m_seg)
    tol = 1e-12
    assert np.all(lower >= p_disc(mean, cov, radius * c) - tol)
    assert np.all(lower <= p_disc(mean, cov, radius + delta) + tol)
    assert np.all(upper >= p_disc(mean, cov, radius) - tol)
    assert np.all(upper <= p_disc(mean, cov, radius / c + 2 * delta) + tol)
    assert np.max(upper - lower) < 2.5e-3


def _distance_to_rectangle(points, length, width, yaw):
    local = points @ rotation(yaw)  # R^T p, row-wise
    q = np.abs(local) - np.array([0.5 * length, 0.5 * width])
    return np.hypot(np.maximum(q[:, 0], 0.0), np.maximum(q[:, 1], 0.0))


def test_bounds_bracket_monte_carlo_of_circle_vs_rotated_rectangle():
    """Robot disc (radius 0.3) at p ~ N(mu, S), rectangle 1.2 x 0.6 at c, yaw 0.7:
    collision iff dist(p - c, rectangle) <= 0.3."""
    rng = np.random.default_rng(11)
    rho, length, width, yaw = 0.3, 1.2, 0.6, 0.7
    centre = np.array([1.0, -0.5])
    rect = rectangle(length, width, yaw).vertices
    mu = np.array([[1.2, -0.2], [2.0, 0.4], [0.0, -1.5], [1.0, -0.5], [2.6, -0.5]])
    cov = np.array(
        [
            [[0.2, 0.05], [0.05, 0.1]],
            [[0.3, -0.1], [-0.1, 0.2]],
            [[0.5, 0.0], [0.0, 0.05]],
            [[0.01, 0.0], [0.0, 0.01]],
            [[0.4, 0.3], [0.3, 0.4]],
        ]
    )
    lower, upper = p_rounded_polygon_bounds(mu - centre, cov, rect, rho)
    n = 200_000
    for i in range(len(mu)):
        p = rng.multivariate_normal(mu[i], cov[i], size=n)
        hit = _distance_to_rectangle(p - centre, length, width, yaw) <= rho
        est = hit.mean()
        se = math.sqrt(max(est * (1 - est), 1.0 / n) / n)
        assert lower[i] - 4 * se <= est <= upper[i] + 4 * se, (i, lower[i], est, upper[i])
    assert np.max(upper - lower) < 2e-3


def mp_rounded_rectangle(mean, cov, a: float, b: float, rho: float) -> float:
    """P of the axis-aligned [-a, a] x [-b, b] rounded by rho, by mpmath (20 digits)
    in the original frame: chord |y| <= b + rho over the flat part,
    b + sqrt(rho^2 - (|x| - a)^2) over the arcs."""
    with mp.workdps(20):
        a_, b_, r_ = mp.mpf(a), mp.mpf(b), mp.mpf(rho)
        mx, my = (mp.mpf(float(c)) for c in mean)
        sxx, sxy, syy = (mp.mpf(float(c)) for c in (cov[0][0], cov[0][1], cov[1][1]))
        sx, beta = mp.sqrt(sxx), sxy / sxx
        sig = mp.sqrt(syy - sxy**2 / sxx)

        def f(x):
            ax = abs(x)
            h = b_ + r_ if ax <= a_ else b_ + mp.sqrt(max(r_**2 - (ax - a_) ** 2, 0))
            mu = my + beta * (x - mx)
            return mp.npdf(x, mx, sx) * _mp_mass((-h - mu) / sig, (h - mu) / sig)

        pts = {-a_ - r_, -a_, a_, a_ + r_}
        for z in (0, 1, 2, 4, 8, 16):
            pts |= {mx + z * sx, mx - z * sx}
        # Where the conditional mean is j sigma from the boundary (sharp steps when
        # sigma is small): on the flat sides, and on the arcs (a quadratic in x).
        for j, sy, sx_ in itertools.product((-16, -8, -4, -2, 0, 2, 4, 8, 16), (-1, 1), (-1, 1)):
            c0 = my - beta * mx - sy * b_ - j * sig
            if beta != 0:
                pts.add((sy * r_ - c0) / beta)
            qa, qb, qc = beta**2 + 1, 2 * (beta * c0 - sx_ * a_), c0**2 + a_**2 - r_**2
            disc = qb**2 - 4 * qa * qc
            if disc >= 0:
                pts |= {(-qb + sg * mp.sqrt(disc)) / (2 * qa) for sg in (-1, 1)}
        # tanh-sinh: robust to the square-root ends of the arcs at |x| = a + rho.
        return float(mp.quad(f, sorted(p for p in pts if -a_ - r_ <= p <= a_ + r_)))


ARC_45 = np.array([1.0 + 0.4 / math.sqrt(2), 0.5 + 0.4 / math.sqrt(2)])


@pytest.mark.parametrize(
    ("mean", "cov", "yaw"),
    [
        ([0.3, 0.2], [[0.3, 0.1], [0.1, 0.2]], 0.0),
        ([1.8, 0.3], [[0.05, 0.0], [0.0, 0.02]], 0.9),  # beside a flat side
        ([0.0, 3.0], [[0.2, 0.05], [0.05, 0.3]], 0.0),  # far: P ~ 6e-5
        ([-1.6, -1.2], [[0.02, 0.01], [0.01, 0.03]], 2.5),  # near a corner arc
        (ARC_45, [[1e-4, 0.0], [0.0, 1e-4]], 0.9),  # on the arc, sigma 0.01
        (1.001 * ARC_45, [[1e-6, 0.0], [0.0, 1e-6]], 0.0),  # just outside, sigma 1e-3
    ],
)
def test_bounds_bracket_the_exact_rounded_rectangle(mean, cov, yaw):
    """Safety to 1e-12: lower <= P(2 x 1 rectangle rounded by 0.4) <= upper, the
    truth by mpmath in the rectangle's frame (the Gaussian rotated by yaw with it)."""
    a, b, rho = 1.0, 0.5, 0.4
    rot = rotation(yaw)
    mean, cov = np.asarray(mean, dtype=float), np.asarray(cov, dtype=float)
    truth = mp_rounded_rectangle(mean, cov, a, b, rho)
    lower, upper = p_rounded_polygon_bounds(
        (rot @ mean)[None], (rot @ cov @ rot.T)[None], rectangle(2 * a, 2 * b, yaw).vertices, rho
    )
    assert lower[0] <= truth + 1e-12 and truth <= upper[0] + 1e-12, (lower, truth, upper)
    if np.linalg.eigvalsh(cov)[0] >= 0.01:  # sigma >> the 1e-3 band of the M-gons
        assert upper[0] - lower[0] <= 0.02 * truth


def test_bounds_bracket_the_exact_rounded_rectangle_on_random_states():
    """Seeded stress: means near the rounded boundary, sigmas 1e-3..1, random yaw
    and correlation; the bounds bracket the truth to 1e-12."""
    rng = np.random.default_rng(77)
    a, b, rho = 1.0, 0.5, 0.4
    for _ in range(6):
        yaw, th, phi = rng.uniform(0, 2 * math.pi, 3)
        sd = np.exp(rng.uniform(math.log(1e-3), 0.0, 2))
        cov = rotation(th) @ np.diag(sd**2) @ rotation(th).T
        d = np.array([math.cos(phi), math.sin(phi)])
        foot = np.clip(1.5 * d, [-a, -b], [a, b])
        mean = foot + d * (rho + 2 * sd.max() * rng.normal())
        truth = mp_rounded_rectangle(mean, cov, a, b, rho)
        rot = rotation(yaw)
        lower, upper = p_rounded_polygon_bounds(
            (rot @ mean)[None],
            (rot @ cov @ rot.T)[None],
            rectangle(2 * a, 2 * b, yaw).vertices,
            rho,
        )
        assert lower[0] <= truth + 1e-12 and truth <= upper[0] + 1e-12, (lower, truth, upper)


def test_bounds_gap_shrinks_like_one_over_m_squared():
    rng = np.random.default_rng(5)
    mean = rng.normal(size=(20, 2))
    cov = np.array([random_cov(rng, 0.5) for _ in range(20)])
    rect = rectangle(1.5, 0.8, 0.3).vertices
    gaps = []
    for m_seg in (32, 64, 128):
        lo, up = p_rounded_polygon_bounds(mean, cov, rect, 0.4, m_seg)
        assert np.all(up >= lo)
        gaps.append(np.max(up - lo))
    assert gaps[1] < 1e-3
    assert 3.5 < gaps[0] / gaps[1] < 4.5 and 3.5 < gaps[1] / gaps[2] < 4.5


def test_radius_zero_bounds_equal_the_polygon_probability():
    rng = np.random.default_rng(2)
    mean = rng.normal(size=(5, 2))
    cov = np.array([random_cov(rng) for _ in range(5)])
    lo, up = p_rounded_polygon_bounds(mean, cov, SQUARE, 0.0)
    p = p_convex_polygon(mean, cov, SQUARE)
    np.testing.assert_array_equal(lo, p)
    np.testing.assert_array_equal(up, p)


# --------------------------------------------------------------------------
# minkowski_sum
# --------------------------------------------------------------------------


def _canonical(v: np.ndarray) -> np.ndarray:
    start = int(np.lexsort((v[:, 0], v[:, 1]))[0])
    return np.roll(v, -start, axis=0)


@pytest.mark.parametrize("seed", range(8))
def test_minkowski_sum_is_the_hull_of_pairwise_sums(seed):
    rng = np.random.default_rng(seed)
    a = random_convex(rng, int(rng.integers(3, 12)), rng.uniform(0.1, 5.0))
    b = random_convex(rng, int(rng.integers(3, 12)), rng.uniform(0.1, 5.0))
    out = minkowski_sum(a, b)
    sums = (a[:, None, :] + b[None, :, :]).reshape(-1, 2)
    hull = sums[ConvexHull(sums).vertices]  # CCW
    assert out.shape == hull.shape
    np.testing.assert_allclose(_canonical(out), _canonical(hull), rtol=0, atol=1e-12)
    e = np.roll(out, -1, axis=0) - out
    f = np.roll(e, -1, axis=0)
    assert np.all(e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0] > 0)  # strictly convex, CCW


def test_minkowski_sum_merges_parallel_edges_and_accepts_clockwise():
    a = np.array([[0.0, 0.0], [0.0, 1.0], [2.0, 1.0], [2.0, 0.0]])  # clockwise
    b = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    out = minkowski_sum(a, b)
    np.testing.assert_array_equal(out, [[-1.0, -1.0], [3.0, -1.0], [3.0, 2.0], [-1.0, 2.0]])


# --------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------

finite = st.floats(-3.0, 3.0, allow_nan=False)
positive = st.floats(0.05, 2.0)


@st.composite
def cases(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    v = random_convex(rng, draw(st.integers(3, 9)), draw(st.floats(0.2, 3.0)))
    mean = np.array([draw(finite), draw(finite)])
    s1, s2, th = draw(positive), draw(st.floats(0.0, 2.0)), draw(st.floats(0.0, math.pi))
    cov = rotation(th) @ np.diag([s1**2, s2**2]) @ rotation(th).T
    return mean, cov, v


@settings(max_examples=40, deadline=None)
@given(cases(), st.floats(0.0, 2 * math.pi))
def test_rotation_invariance_and_range(case, angle):
    mean, cov, v = case
    p = p1(mean, cov, v)
    assert 0.0 <= p <= 1.0
    r = rotation(angle)
    q = p1(r @ mean, r @ cov @ r.T, v @ r.T)
    assert abs(p - q) <= 1e-10 + 1e-8 * p


@settings(max_examples=40, deadline=None)
@given(cases(), st.floats(1.0, 3.0))
def test_monotone_under_inclusion(case, factor):
    mean, cov, v = case
    v = v - v.mean(axis=0)  # contains the origin, so factor * v contains v
    assert p1(mean, cov, factor * v) >= p1(mean, cov, v) - 1e-13


def test_batch_equals_one_at_a_time_across_chunks():
    rng = np.random.default_rng(9)
    n = 700
    mean = rng.normal(size=(n, 2))
    cov = np.array([random_cov(rng, s) for s in rng.uniform(0.01, 3.0, n)])
    cov[::50] = 0.0
    cov[1::50] = np.outer([0.6, 0.8], [0.6, 0.8])
    v = random_convex(np.random.default_rng(1), 7)
    batch = p_convex_polygon(mean, cov, v)
    single = np.array([p1(mean[i], cov[i], v) for i in range(0, n, 37)])
    np.testing.assert_allclose(batch[::37], single, rtol=1e-14, atol=1e-16)
    assert p_convex_polygon(np.zeros((0, 2)), np.zeros((0, 2, 2)), v).shape == (0,)


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------

GOOD_MEAN, GOOD_COV = np.zeros((1, 2)), np.eye(2)[None]


@pytest.mark.parametrize(
    ("mean", "cov", "vertices", "match"),
    [
        (np.zeros((1, 3)), GOOD_COV, SQUARE, r"mean must have shape \(N, 2\)"),
        (np.zeros(2), GOOD_COV, SQUARE, r"mean must have shape \(N, 2\)"),
        (GOOD_MEAN, np.eye(2), SQUARE, r"cov must have shape \(N, 2, 2\)"),
        (np.zeros((2, 2)), GOOD_COV, SQUARE, r"cov must have shape \(N, 2, 2\) = \(2, 2, 2\)"),
        (GOOD_MEAN, GOOD_COV, np.zeros((4, 3)), r"vertices must have shape \(K, 2\)"),
        (GOOD_MEAN, GOOD_COV, SQUARE[:2], r"vertices must have shape \(K, 2\) with K >= 3"),
        ([[np.nan, 0.0]], GOOD_COV, SQUARE, "mean must be finite"),
        (GOOD_MEAN, [[[1.0, 0.0], [0.0, np.inf]]], SQUARE, "cov must be finite"),
        (GOOD_MEAN, [[[1.0, 0.5], [0.0, 1.0]]], SQUARE, "symmetric"),
        (GOOD_MEAN, [[[1.0, 2.0], [2.0, 1.0]]], SQUARE, "positive semi-definite"),
        (GOOD_MEAN, [[[-1.0, 0.0], [0.0, 0.0]]], SQUARE, "positive semi-definite"),
        (GOOD_MEAN, GOOD_COV, [[0, 0], [1, 0], [0.2, 0.2], [0, 1]], "convex"),  # dart
        (GOOD_MEAN, GOOD_COV, [[0, 0], [1, 1], [2, 2]], "non-zero area"),  # collinear
        (GOOD_MEAN, GOOD_COV, [[0, 0], [0, 0], [0, 0]], "non-zero area"),
        (GOOD_MEAN, GOOD_COV, [[0, 0], [1, np.nan], [0, 1]], "vertices must be finite"),
    ],
)
def test_p_convex_polygon_rejects_bad_input(mean, cov, vertices, match):
    with pytest.raises(InvalidInputError, match=match):
        p_convex_polygon(mean, cov, vertices)


def test_rejects_a_pentagram():
    ang = np.arange(5) * 4 * math.pi / 5  # every second vertex of a pentagon: winds twice
    star = np.column_stack([np.cos(ang), np.sin(ang)])
    with pytest.raises(InvalidInputError, match="convex"):
        p_convex_polygon(GOOD_MEAN, GOOD_COV, star)
    with pytest.raises(InvalidInputError, match="convex"):
        minkowski_sum(star, SQUARE)


@pytest.mark.parametrize(
    ("radius", "segments", "match"),
    [
        (-0.1, 64, "radius"),
        (math.inf, 64, "radius"),
        (math.nan, 64, "radius"),
        (0.5, 7, "segments must be >= 8"),
        (0.5, 16.0, "segments must be an integer"),
        (0.5, True, "segments must be an integer"),
    ],
)
def test_rounded_bounds_reject_bad_radius_and_segments(radius, segments, match):
    with pytest.raises(InvalidInputError, match=match):
        p_rounded_polygon_bounds(GOOD_MEAN, GOOD_COV, SQUARE, radius, segments)


def test_invalid_input_is_a_value_error():
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        p_convex_polygon(np.zeros(3), GOOD_COV, SQUARE)


@pytest.mark.parametrize("radius", [0.0, 1e-300, 0.4, 3.0])
def test_one_rounded_bound_equals_that_of_the_pair(radius):
    rng = np.random.default_rng(7)
    mean = rng.normal(0, 1.5, (30, 2))
    a = rng.normal(size=(30, 2, 2)) * 0.7
    cov = a @ a.transpose(0, 2, 1)
    cov[0] = 0.0  # singular covariances take their own paths
    cov[1] = np.outer([0.3, 0.1], [0.3, 0.1])
    lower, upper = p_rounded_polygon_bounds(mean, cov, SQUARE, radius)
    np.testing.assert_array_equal(
        p_rounded_polygon_bound(mean, cov, SQUARE, radius, "lower"), lower
    )
    alone = p_rounded_polygon_bound(mean, cov, SQUARE, radius, "upper")
    np.testing.assert_array_equal(np.maximum(alone, lower), upper)
    assert np.all(alone >= lower - 1e-15)


def test_one_rounded_bound_names_a_bad_side():
    with pytest.raises(InvalidInputError, match="side") as info:
        p_rounded_polygon_bound(GOOD_MEAN, GOOD_COV, SQUARE, 0.5, "middle")
    assert info.value.loc == ("side",)


# --------------------------------------------------------------------------- one polygon per row


def test_polygon_per_row_equals_one_polygon_at_a_time():
    """p_convex_polygons: each row equals p_convex_polygon of its own polygon (an
    independent call per row), with rows padded by repeated vertices, listed clockwise,
    or starting at any vertex; singular covariances included."""
    rng = np.random.default_rng(8)
    rows, width = 60, 12
    means, covs, polys, expected = [], [], [], []
    for i in range(rows):
        pts = rng.normal(size=(rng.integers(3, 10), 2)) * rng.uniform(0.2, 2.0)
        hull = pts[ConvexHull(pts).vertices]  # counter-clockwise
        m = rng.normal(size=2)
        f = rng.normal(size=(2, 2)) * rng.uniform(0.05, 1.0)
        c = f @ f.T if i % 10 else (np.zeros((2, 2)) if i % 20 == 0 else np.outer(f[0], f[0]))
        expected.append(p_convex_polygon(m[None], c[None], hull)[0])
        v = np.roll(hull, int(rng.integers(hull.shape[0])), axis=0)
        if i % 3 == 1:
            v = v[::-1]  # clockwise
        pad = np.repeat(v[-1:], width - v.shape[0], axis=0)
        means.append(m)
        covs.append(c)
        polys.append(np.concatenate([v, pad]))
    got = p_convex_polygons(np.array(means), np.array(covs), np.array(polys))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)
    assert np.ptp(got) > 0.5  # not all 0 or 1


def test_polygon_per_row_rejects_a_bad_row_by_index():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    bow = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])  # self-crossing
    mean, cov = np.zeros((2, 2)), np.broadcast_to(np.eye(2), (2, 2, 2))
    with pytest.raises(InvalidInputError) as err:
        p_convex_polygons(mean, cov, np.array([square, bow]))
    assert err.value.loc == ("vertices", 1)
    with pytest.raises(InvalidInputError):
        p_convex_polygons(mean, cov, square)  # one polygon for all: wrong shape
    with pytest.raises(InvalidInputError):
        p_convex_polygons(mean, cov, np.array([square, np.full((4, 2), 0.5)]))  # no area


@pytest.mark.parametrize("radius", [5e-324, 1e-300, 1e-20, 1e-15, 1e-12])
def test_a_radius_below_the_rounding_of_the_polygon_still_brackets_it(radius):
    """A disc far smaller than the polygon's ulps: the sums would round onto each other;
    the upper region is the polygon pushed out, never below the polygon's own mass."""
    rng = np.random.default_rng(3)
    mean = rng.normal(0, 0.5, (40, 2))
    a = rng.normal(size=(40, 2, 2)) * 0.3
    cov = a @ a.transpose(0, 2, 1) + 1e-4 * np.eye(2)
    plain = p_convex_polygon(mean, cov, SQUARE)
    lower, upper = p_rounded_polygon_bounds(mean, cov, SQUARE, radius)
    # Q + disc contains Q: the upper bound is at least Q's mass, the lower at most the
    # upper, both within the disc's width of Q's mass.
    assert np.all(upper >= plain) and np.all(lower <= upper)
    np.testing.assert_allclose(upper, plain, rtol=1e-10, atol=1e-11)
    np.testing.assert_allclose(lower, plain, rtol=1e-10, atol=1e-11)


# ------------------------------------------------------------------- rounded boxes, one per row


def _box(half: np.ndarray) -> np.ndarray:
    hx, hy = half
    return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])


def _box_rows(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Means near and far, covariances from 1e-3 to 0.5 (some zero, some rank one), box
    half sides of three sizes."""
    mean = rng.normal(0.0, 0.6, (n, 2))
    a = rng.normal(size=(n, 2, 2)) * rng.choice([1e-3, 0.1, 0.5], (n, 1, 1))
    cov = a @ a.transpose(0, 2, 1)
    cov[::9] = 0.0
    cov[4::9] = np.outer([1.0, 2.0], [1.0, 2.0]) * 0.01
    return mean, cov, rng.choice([0.025, 0.1, 0.4], (n, 2))


@pytest.mark.parametrize("radius", [0.0, 1e-300, 1e-12, 0.05, 0.4])
def test_rounded_boxes_match_the_rounded_polygon_bound_box_by_box(radius):
    """The same regions as p_rounded_polygon_bound (built by a merge there): the numbers
    agree to the integration's rounding; below the rounding slack the outer polygon is
    built differently there (pushed out), within 1e-12."""
    rng = np.random.default_rng(11)
    mean, cov, half = _box_rows(rng, 45)
    for side in ("lower", "upper"):
        got = p_rounded_boxes_bound(mean, cov, half, radius, side, 24)
        ref = [
            p_rounded_polygon_bound(
                mean[i : i + 1], cov[i : i + 1], _box(half[i]), radius, side, 24
            )[0]
            for i in range(mean.shape[0])
        ]
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
    plain = np.array([p1(mean[i], cov[i], _box(half[i])) for i in range(mean.shape[0])])
    # Q ⊕ C contains Q (whatever the radius), Q ⊕ I lies in Q ⊕ disc.
    assert np.all(p_rounded_boxes_bound(mean, cov, half, radius, "upper", 24) >= plain - 1e-16)


@pytest.mark.parametrize(
    ("mean", "cov"),
    [
        ([0.3, 0.2], [[0.3, 0.1], [0.1, 0.2]]),
        ([1.8, 0.3], [[0.05, 0.0], [0.0, 0.02]]),  # beside a flat side
        ([0.0, 3.0], [[0.2, 0.05], [0.05, 0.3]]),  # far: P ~ 6e-5
        ([-1.6, -1.2], [[0.02, 0.01], [0.01, 0.03]]),  # near a corner arc
        (ARC_45, [[1e-4, 0.0], [0.0, 1e-4]]),  # on the arc, sigma 0.01
        (1.001 * ARC_45, [[1e-6, 0.0], [0.0, 1e-6]]),  # just outside, sigma 1e-3
    ],
)
def test_rounded_boxes_bracket_the_exact_rounded_rectangle(mean, cov):
    """Safety to 1e-12 against mpmath (arcs included): both sides of the 2 x 1 box rounded
    by 0.4 in one call, lower <= P <= upper; the gap small where sigma >> the M-gon band."""
    mean, cov = np.asarray(mean, dtype=float), np.asarray(cov, dtype=float)
    truth = mp_rounded_rectangle(mean, cov, 1.0, 0.5, 0.4)
    lower, upper = p_rounded_boxes_bound(
        np.stack([mean, mean]), np.stack([cov, cov]), [[1.0, 0.5]] * 2, 0.4, ["lower", "upper"]
    )
    assert lower <= truth + 1e-12 and truth <= upper + 1e-12, (lower, truth, upper)
    if np.linalg.eigvalsh(cov)[0] >= 0.01:
        assert upper - lower <= 0.02 * truth


def test_rounded_boxes_rows_do_not_depend_on_their_neighbours():
    """Mixed sizes, radii and sides in one call: each row bit for bit as alone, in any
    order (its rounding slack comes from its own mean)."""
    rng = np.random.default_rng(5)
    mean, cov, half = _box_rows(rng, 60)
    mean[::7] *= 1e3  # other binades of |mean|
    radius = rng.choice([0.0, 0.2, 0.35], 60)
    side = rng.choice(["lower", "upper"], 60)
    whole = p_rounded_boxes_bound(mean, cov, half, radius, side, 24)
    alone = [
        p_rounded_boxes_bound(
            mean[i : i + 1], cov[i : i + 1], half[i : i + 1], radius[i], side[i], 24
        )[0]
        for i in range(60)
    ]
    np.testing.assert_array_equal(whole, alone)
    rev = p_rounded_boxes_bound(mean[::-1], cov[::-1], half[::-1], radius[::-1], side[::-1], 24)
    np.testing.assert_array_equal(rev[::-1], whole)
    assert np.ptp(whole) > 0.1


@pytest.mark.parametrize(
    ("kwargs", "loc"),
    [
        ({"half": np.ones((3, 2))}, ("half",)),
        ({"half": [[0.1, 0.0], [0.1, 0.1]]}, ("half",)),
        ({"half": [[0.1, np.nan], [0.1, 0.1]]}, ("half",)),
        ({"radius": -0.1}, ("radius",)),
        ({"radius": [0.1, 0.1, 0.1]}, ("radius",)),
        ({"radius": [0.1, math.inf]}, ("radius",)),
        ({"side": "middle"}, ("side",)),
        ({"side": ["upper", "lower", "upper"]}, ("side",)),
        ({"segments": 7}, ("segments",)),
        ({"segments": True}, ("segments",)),
        ({"cov": np.broadcast_to([[1.0, 2.0], [2.0, 1.0]], (2, 2, 2))}, ("cov",)),
    ],
)
def test_rounded_boxes_reject_bad_input(kwargs, loc):
    args: dict[str, Any] = {
        "mean": np.zeros((2, 2)),
        "cov": np.broadcast_to(np.eye(2), (2, 2, 2)),
        "half": [[0.1, 0.2], [0.3, 0.1]],
        "radius": 0.2,
        "side": "upper",
        "segments": 24,
    }
    args.update(kwargs)
    with pytest.raises(InvalidInputError) as err:
        p_rounded_boxes_bound(**args)
    assert err.value.loc == loc


@pytest.mark.parametrize("shift", range(6))
def test_an_ulp_dent_of_a_minkowski_sum_changes_nothing(shift):
    """A rectangle's Minkowski sum at heading pi/2 comes out with 2-ulp dents (x =
    0.09999999999999998 then 0.1): the integral equals the clean rectangle's closed
    form, whichever vertex comes first (it was 4x it)."""
    dented = np.array(
        [
            [-0.1, -0.19999999999999998],
            [0.09999999999999998, -0.19999999999999998],
            [0.09999999999999998, -0.15],
            [0.1, 0.19999999999999998],
            [-0.09999999999999998, 0.19999999999999998],
            [-0.09999999999999998, 0.15],
        ]
    )
    mean = np.array([[0.11203493502287304, 0.16474507121790435]])
    cov = np.diag([1e-4, 1.0])[None]
    found = p_convex_polygon(mean, cov, np.roll(dented, shift, axis=0))[0]
    px = stats.norm.cdf(0.1, mean[0, 0], 0.01) - stats.norm.cdf(-0.1, mean[0, 0], 0.01)
    py = stats.norm.cdf(0.2, mean[0, 1], 1.0) - stats.norm.cdf(-0.2, mean[0, 1], 1.0)
    assert found == pytest.approx(px * py, rel=1e-9)
    # Beside a row with nothing to drop, each row is what it is alone.
    square = np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.3], [0.0, 0.3], [0.0, 0.3], [0.0, 0.3]])
    rows = p_convex_polygons(
        np.concatenate([mean, mean]), np.concatenate([cov, cov]), np.stack([dented, square])
    )
    assert rows[0] == p_convex_polygon(mean, cov, dented)[0]
    assert rows[1] == p_convex_polygon(mean, cov, square[:4])[0]
