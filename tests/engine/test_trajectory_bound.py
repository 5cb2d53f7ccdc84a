"""Hunter's trajectory bound and its consecutive-state pair lower bounds, and the lag
covariance they need, against independent references: Monte Carlo of the jointly
Gaussian relative positions (fixed seeds, 4.5 SE), polar Gauss-Legendre quadrature of
the pair probability, brute-force simulation of linear models and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import roots_legendre

from occrisk_service.engine import trajectory_bound as tb
from occrisk_service.engine.disc import p_disc
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.grid import OccupancyGrid, gaussian_bounds, p_collision_given_path
from occrisk_service.engine.motion import PointModel
from occrisk_service.engine.moving import constant_velocity
from occrisk_service.engine.obstacles import Obstacle
from occrisk_service.engine.propagation import Belief, propagate
from occrisk_service.engine.region import minkowski_sum
from occrisk_service.engine.shapes import Circle, Polygon, polygon, rectangle

from ..conftest import assert_within_se, uncertainty
from .trajectories import (
    point_scenario,
    point_trajectory_mc,
    simulated_linear_model,
    uncertain_unicycle,
)

# --------------------------------------------------------------------------- helpers


def _region_distance(points: np.ndarray, poly: np.ndarray | None) -> np.ndarray:
    """Distance of points (N, 2) to a convex CCW polygon (0 inside), or to 0 if None."""
    if poly is None:
        return np.hypot(points[:, 0], points[:, 1])
    e = np.roll(poly, -1, axis=0) - poly
    w = points[:, None, :] - poly[None]
    inside = np.all(e[None, :, 0] * w[..., 1] - e[None, :, 1] * w[..., 0] >= 0.0, axis=1)
    f = np.clip(np.einsum("nkj,kj->nk", w, e) / np.einsum("kj,kj->k", e, e), 0.0, 1.0)
    d = np.hypot(*np.moveaxis(w - f[..., None] * e[None], -1, 0)).min(axis=1)
    return np.where(inside, 0.0, d)


def _sure_region(robot, obstacle, turns):
    """The exact sure-collision region {dist(r, P) <= rho} the bound claims to use: P the
    obstacle's convex part + (-robot's) (None: the point 0), rho the summed radii of the
    circles (a turning robot: its inscribed radius). For convex shapes of a robot that
    does not turn this is the whole collision region."""
    parts, rho = [], 0.0
    if isinstance(robot, Circle):
        rho += robot.radius
    elif turns:
        rho += robot.inscribed_radius
    else:
        parts.append(-robot.convex_parts[0].vertices)
    if isinstance(obstacle, Circle):
        rho += obstacle.radius
    else:
        parts.append(obstacle.convex_parts[0].vertices)
    poly = None
    for p in parts:
        poly = p if poly is None else minkowski_sum(poly, p)
    return poly, rho


def _shapes(rng, kind):
    def convex():
        pts = rng.uniform(-0.5, 0.5, size=(7, 2))
        ang = np.arctan2(*(pts - pts.mean(0)).T[::-1])
        return (
            Polygon(pts[np.argsort(ang)])
            if _is_convex(pts[np.argsort(ang)])
            else rectangle(rng.uniform(0.3, 1.0), rng.uniform(0.2, 0.6), rng.uniform(0, 3))
        )

    circle = lambda: Circle(rng.uniform(0.1, 0.5))  # noqa: E731
    ell = polygon([[-0.4, -0.3], [0.4, -0.3], [0.4, 0.0], [0.0, 0.0], [0.0, 0.3], [-0.4, 0.3]])
    return {
        "circle-circle": (circle(), circle(), False),
        "circle-polygon": (circle(), convex(), False),
        "polygon-circle": (convex(), circle(), False),
        "polygon-polygon": (convex(), convex(), False),
        "turning-circle": (rectangle(0.6, 0.4), circle(), True),
        "turning-polygon": (rectangle(0.6, 0.4), convex(), True),
        "nonconvex": (ell, convex(), False),
    }[kind]


def _is_convex(v):
    e = np.roll(v, -1, axis=0) - v
    f = np.roll(e, -1, axis=0)
    return bool(np.all(e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0] > 1e-3))


def _random_pairs(rng, states):
    """Moments of a random jointly Gaussian sequence r_0..r_T: r_{t+1} = A r_t + w."""
    s0 = rng.normal(size=(2, 2)) * rng.uniform(0.05, 0.4)
    cov = [s0 @ s0.T + 1e-4 * np.eye(2)]
    mean = [rng.uniform(-1.0, 1.0, size=2)]
    lag = []
    drift = rng.normal(size=2) * rng.uniform(0.0, 0.2)
    for _ in range(states - 1):
        a = np.eye(2) + 0.15 * rng.normal(size=(2, 2))
        q = rng.normal(size=(2, 2)) * rng.uniform(0.005, 0.1)
        s = cov[-1]
        lag.append(a @ s)
        cov.append(a @ s @ a.T + q @ q.T)
        mean.append(a @ mean[-1] + drift)
    return np.array(mean), np.array(cov), np.array(lag)


def _pair_mc(m, s, c, poly, rho, count, rng):
    """P(r_t and r_{t+1} both in {dist(., poly) <= rho}) by sampling the 4-D Gaussian."""
    out = []
    for t in range(c.shape[0]):
        joint = np.block([[s[t], c[t].T], [c[t], s[t + 1]]])
        x = rng.multivariate_normal(np.r_[m[t], m[t + 1]], joint, size=count, method="eigh")
        both = (_region_distance(x[:, :2], poly) <= rho) & (_region_distance(x[:, 2:], poly) <= rho)
        out.append(both.mean())
    return np.array(out)


# --------------------------------------------------------------------------- pair bounds


KINDS = [
    "circle-circle",
    "circle-polygon",
    "polygon-circle",
    "polygon-polygon",
    "turning-circle",
    "turning-polygon",
    "nonconvex",
]


@pytest.mark.parametrize("kind", KINDS)
def test_pair_lower_bound_is_below_a_monte_carlo_of_the_joint_gaussian(kind):
    """On random shapes and jointly Gaussian (r_t, r_t+1), L never exceeds the sampled
    probability that both states lie in the sure-collision region (the collision region
    itself for convex shapes that do not turn) by more than 4.5 SE; and it is not vacuous."""
    rng = np.random.default_rng(20 + KINDS.index(kind))
    count = 40_000
    total_l, total_p = 0.0, 0.0
    for _ in range(4):
        robot, obstacle, turns = _shapes(rng, kind)
        m, s, c = _random_pairs(rng, 4)
        case = tb.PairCase(robot, turns, [obstacle], [m], [s], [c])
        lower = tb.pair_lower_bounds([case])[0][0]
        poly, rho = _sure_region(robot, obstacle, turns)
        p = _pair_mc(m, s, c, poly, rho, count, rng)
        se = np.sqrt(np.maximum(p, 1.0 / count) * (1.0 - p) / count)
        assert np.all(lower <= p + 4.5 * se + 1e-12), (kind, lower, p)
        assert np.all((lower >= 0.0) & (lower <= 1.0))
        total_l, total_p = total_l + lower.sum(), total_p + p.sum()
    assert total_l >= 0.3 * total_p, (kind, total_l, total_p)


def _pair_quadrature(m0, s0, m1, s1, c, radius, nodes=(160, 320)):
    """P(|r_t| <= R and |r_{t+1}| <= R): polar Gauss-Legendre over the first disc of the
    density times the conditional disc probability (disc.p_disc)."""
    a = c @ np.linalg.inv(s0)
    cond = s1 - a @ s0 @ a.T
    x_r, w_r = roots_legendre(nodes[0])
    x_a, w_a = roots_legendre(nodes[1])
    rho = 0.5 * radius * (x_r + 1.0)
    ang = np.pi * (x_a + 1.0)
    rr, aa = np.meshgrid(rho, ang, indexing="ij")
    pts = np.column_stack([(rr * np.cos(aa)).ravel(), (rr * np.sin(aa)).ravel()])
    d = pts - m0
    dens = np.exp(-0.5 * np.einsum("ni,ij,nj->n", d, np.linalg.inv(s0), d)) / (
        2 * np.pi * np.sqrt(np.linalg.det(s0))
    )
    inner = p_disc(pts @ a.T + (m1 - a @ m0), np.broadcast_to(cond, (pts.shape[0], 2, 2)), radius)
    weights = np.outer(w_r * 0.5 * radius * rho, w_a * np.pi).ravel()
    return float(np.sum(weights * dens * inner))


@pytest.mark.parametrize(
    "m0, s0, step, a, q",
    [
        ([0.45, 0.1], [[0.01, 0.002], [0.002, 0.012]], [0.1, 0.0], np.eye(2), 1e-4),
        ([0.0, 0.55], [[0.02, 0.0], [0.0, 0.005]], [0.08, -0.05], [[1.0, 0.05], [0.0, 1.0]], 4e-4),
        ([0.2, -0.1], [[0.05, 0.01], [0.01, 0.03]], [0.0, 0.15], [[0.95, 0.0], [0.1, 1.0]], 2e-3),
    ],
)
def test_pair_lower_bound_is_below_a_quadrature_and_close_to_it(m0, s0, step, a, q):
    """Circle vs circle: L <= the pair probability by an independent 2-D quadrature of
    the conditional disc probability (accurate to ~1e-9 here), and within 15% of it."""
    m0, s0, a = np.array(m0), np.array(s0), np.array(a)
    s1 = a @ s0 @ a.T + q * np.eye(2)
    m1 = a @ m0 + np.array(step)
    c = a @ s0
    radius = 0.5
    ref = _pair_quadrature(m0, s0, m1, s1, c, radius)
    coarse = _pair_quadrature(m0, s0, m1, s1, c, radius, nodes=(120, 240))
    assert abs(ref - coarse) < 1e-8
    case = tb.PairCase(
        Circle(0.2), False, [Circle(0.3)], [np.array([m0, m1])], [np.array([s0, s1])], [c[None]]
    )
    lower = [float(tb.pair_lower_bounds([case], **kw)[0][0][0]) for kw in ({}, tb.FAST, tb.TIGHT)]
    assert max(lower) <= ref + 1e-9
    # Measured (default, FAST, TIGHT) / ref: (0.87, 0.78, 0.90), (0.91, 0.82, 0.93),
    # (0.95, 0.91, 0.96).
    assert lower[0] >= 0.85 * ref and lower[1] < lower[0] < lower[2], (lower, ref)


def test_no_pair_terms_where_none_is_available():
    """Moving obstacles, a belief without lag covariance, a turning robot that does not
    contain its origin and a rank-deficient relative covariance give L = 0; so do
    pairs skipped by the budget."""
    model = PointModel(dt=0.1)
    unc = uncertainty(2, 2, cov0=0.01 * np.eye(2), process_noise=1e-4 * np.eye(2))
    belief = propagate(model, unc, np.tile([1.0, 0.0], (10, 1)))
    static = Obstacle("s", Circle(0.3), np.array([0.5, 0.1]), 0.01 * np.eye(2))
    moving = Obstacle(
        "m",
        Circle(0.3),
        np.array([0.5, 0.1]),
        0.01 * np.eye(2),
        constant_velocity(0.01 * np.eye(2), [0.0, 0.0]),
    )
    m, s = belief.position_mean - static.mean, belief.position_cov + static.cov
    case = tb.pair_case(
        Circle(0.2),
        belief,
        [static, moving],
        robot_turns=False,
        relative_means=[m, m],
        relative_covs=[s, s],
    )
    lower = tb.pair_lower_bounds([case])[0]
    assert lower[0].max() > 0.05 and np.all(lower[1] == 0.0)
    no_lag = Belief(belief.mean, belief.cov, belief.parameter_cross_cov, exact=True)
    assert np.all(
        tb.pair_lower_bounds([tb.pair_case(Circle(0.2), no_lag, [static], robot_turns=False)])[0][0]
        == 0
    )
    hollow = polygon([[0.1, 0.1], [0.5, 0.1], [0.5, 0.5], [0.1, 0.5]])  # origin outside
    assert tb.inner_collision_polygon(hollow, Circle(0.3), robot_turns=True) is None
    flat = tb.PairCase(
        Circle(0.2),
        False,
        [Circle(0.3)],
        [m[:2]],
        [np.array([np.diag([0.01, 0.0])] * 2)],
        [np.array([np.diag([0.01, 0.0])])],
    )
    assert tb.pair_lower_bounds([flat])[0][0][0] == 0.0
    upper = [np.ones(11)]
    skipped = tb.pair_lower_bounds([case], upper_terms=[upper * 2], skip_fraction=0.99)[0]
    assert np.all(skipped[0] == 0.0)
    with pytest.raises(InvalidInputError):
        tb.pair_lower_bounds([case], eps=[])


# --------------------------------------------------------------------------- Hunter


def test_hunter_upper_bound_arithmetic():
    u = [np.array([0.1, 0.3, 0.2]), np.array([0.05, 0.05])]
    pairs = [np.array([0.2, 0.5]), None]  # each capped by min(U_t, U_t+1): 0.1, 0.2
    assert tb.hunter_upper_bound(u, pairs) == pytest.approx(0.7 - 0.1 - 0.2)
    assert tb.hunter_upper_bound(u, []) == pytest.approx(0.7)
    assert tb.hunter_upper_bound([np.array([0.9, 0.9])], [np.array([0.1])]) == 1.0
    assert tb.hunter_upper_bound([], []) == 0.0
    with pytest.raises(InvalidInputError):
        tb.hunter_upper_bound(u, [np.array([0.1])])


def _hunter(model, unc, controls, obs, robot):
    belief = propagate(model, unc, controls)
    case = tb.pair_case(robot, belief, obs, robot_turns=False)
    upper = [
        p_disc(m, s, robot.radius + o.shape.radius)
        for m, s, o in zip(case.relative_means, case.relative_covs, obs, strict=True)
    ]
    lower = tb.pair_lower_bounds([case])[0]
    return tb.hunter_upper_bound(upper, lower), min(1.0, sum(u.sum() for u in upper))


@pytest.mark.parametrize("seed", range(4))
def test_hunter_bound_is_above_whole_trajectory_monte_carlo(seed):
    """Linear model (the Gaussian belief is exact): Hunter's bound >= the probability of
    any collision from simulated whole trajectories (4.5 SE), and <= the union bound."""
    rng = np.random.default_rng(100 + seed)
    model, unc, controls, obs = point_scenario(rng, 1 + seed % 3)
    robot = Circle(0.2)
    bound, union = _hunter(model, unc, controls, obs, robot)
    count = 100_000
    p = point_trajectory_mc(model, unc, controls, obs, robot.radius, count, rng)
    se = np.sqrt(max(p, 1.0 / count) * (1.0 - p) / count)
    assert bound >= p - 4.5 * se, (bound, p)
    assert bound <= union


def test_straight_pass_by_a_static_gaussian_obstacle_is_within_one_and_a_half():
    """The target: a straight pass by one Gaussian circle, bound within 1.5x of the
    Monte Carlo value (the union bound is several times it)."""
    model = PointModel(dt=0.1)
    unc = uncertainty(
        2, 2, mean0=np.array([-2.0, 0.0]), cov0=0.01 * np.eye(2), process_noise=2e-4 * np.eye(2)
    )
    controls = np.tile([1.0, 0.0], (40, 1))
    obs = [Obstacle("o", Circle(0.3), np.array([0.0, 0.7]), 0.02 * np.eye(2))]
    robot = Circle(0.2)
    bound, union = _hunter(model, unc, controls, obs, robot)
    count = 100_000
    p = point_trajectory_mc(
        model, unc, controls, obs, robot.radius, count, np.random.default_rng(5)
    )
    se = np.sqrt(p * (1.0 - p) / count)
    assert p - 4.5 * se <= bound <= 1.5 * (p - 4.5 * se), (bound, p, union)
    assert union > 4.0 * p  # measured: bound 0.183, union 0.718, Monte Carlo 0.144


# --------------------------------------------------------------------------- lag covariance


def test_lag_covariance_of_a_linear_model_matches_simulation():
    """Belief.lag_cov (exact for a linear model) within 4 SE of the sample
    cross-covariance Cov(x_t+1, x_t) of simulated trajectories."""
    steps, count = 10, 40_000
    belief, d = simulated_linear_model(steps, seed=3, count=count)
    assert belief.lag_cov is not None and belief.lag_cov.shape == (steps, 4, 4)
    lag = np.einsum("nti,ntj->tij", d[:, 1:], d[:, :-1]) / (count - 1)
    var = np.diagonal(belief.cov, axis1=1, axis2=2)
    se = np.sqrt(var[1:, :, None] * var[:-1, None, :] + belief.lag_cov**2) / np.sqrt(count - 1)
    assert_within_se(lag, belief.lag_cov, se)
    position_lag = belief.position_lag_cov
    assert position_lag is not None
    np.testing.assert_allclose(position_lag, belief.lag_cov[:, :2, :2])


def test_lag_covariance_of_the_unicycle_is_the_linearized_product():
    """Unicycle with uncertain parameters: lag_cov_t = A_t Sigma_t + P_t Cov(theta, x_t)
    with A, P from central finite differences of the step at the mean."""
    model, unc = uncertain_unicycle()
    controls = np.column_stack([np.ones(12), 0.5 * np.sin(np.arange(12))])
    belief = propagate(model, unc, controls)
    lag = belief.lag_cov
    assert lag is not None
    h = 1e-6
    for t in range(12):
        x, u, th = belief.mean[t], controls[t], unc.parameter_mean

        def f(xx, tt, u=u):
            return model.step(xx[None], u[None], tt[None])[0]

        jac_x = np.column_stack(
            [(f(x + h * e, th) - f(x - h * e, th)) / (2 * h) for e in np.eye(3)]
        )
        jac_p = np.column_stack(
            [(f(x, th + h * e) - f(x, th - h * e)) / (2 * h) for e in np.eye(2)]
        )
        expected = jac_x @ belief.cov[t] + jac_p @ belief.parameter_cross_cov[t].T
        np.testing.assert_allclose(lag[t], expected, rtol=1e-6, atol=1e-10)


# --------------------------------------------------------------------------- clipping


def _reference_clip(poly, normal, limit):
    """Textbook Sutherland-Hodgman, one polygon, plain Python."""
    out = []
    for j in range(len(poly)):
        p, q = poly[j], poly[(j + 1) % len(poly)]
        sp, sq = normal @ p - limit, normal @ q - limit
        if sp <= 0:
            out.append(p)
        if (sp <= 0) != (sq <= 0):
            out.append(p + sp / (sp - sq) * (q - p))
    return np.array(out)


def _shoelace(v):
    return 0.5 * abs(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - v[:, 1] * np.roll(v[:, 0], -1)))


def test_vectorized_clip_equals_the_textbook_clip():
    """Random convex polygons (padded) and half-planes, clipped several times in a row:
    the areas agree with plain Sutherland-Hodgman and the vertices obey every cut."""
    rng = np.random.default_rng(4)
    rows = 200
    theta = np.sort(rng.uniform(0, 2 * np.pi, size=(rows, 9)), axis=1)
    theta[:, -3:] = theta[:, -4:-3]  # padding: repeated vertices
    v = np.stack([np.cos(theta), np.sin(theta)], axis=-1) * rng.uniform(0.5, 2.0, (rows, 1, 1))
    ref = [row[:7] for row in v]
    ok = np.ones(rows, dtype=bool)
    for _ in range(5):
        ang = rng.uniform(0, 2 * np.pi, rows)
        normal = np.column_stack([np.cos(ang), np.sin(ang)])
        limit = rng.uniform(-0.8, 1.5, rows)
        v, now = tb._clip(v, normal, limit)
        ok &= now
        ref = [
            _reference_clip(r, n, c) if len(r) else r
            for r, n, c in zip(ref, normal, limit, strict=True)
        ]
        assert np.all(np.einsum("nwj,nj->nw", v[ok], normal[ok]) <= limit[ok, None] + 1e-12)
    areas = np.array([_shoelace(r) if len(r) >= 3 else 0.0 for r in ref])
    got = np.where(ok, np.abs(tb._area(v)), 0.0)
    np.testing.assert_allclose(got, areas, atol=1e-12)
    assert np.count_nonzero(areas > 0.1) > rows // 4 and np.count_nonzero(~ok) > 5


# --------------------------------------------------------------------------- grid chains


def _grid_world(rng, yaw):
    """A 16 x 12 grid at 0.1 m: a shelf of uncertain cells, a certain block, a few
    scattered cells; rotated by ``yaw`` about its origin."""
    p = np.zeros((12, 16))
    p[9:11, 2:14] = rng.uniform(0.3, 0.9)
    p[3:5, 6:9] = 1.0
    scatter = rng.random(p.shape) < 0.01
    p[scatter] = rng.uniform(0.05, 0.3, int(scatter.sum()))
    return OccupancyGrid(np.array([-0.8, -0.6]), 0.1, 16, 12, p, yaw)


def _grid_pass(rng, steps=16):
    """A point robot crossing the grid's area left to right (linear: the belief is
    exact)."""
    model = PointModel(dt=0.1)
    unc = uncertainty(
        2,
        2,
        mean0=np.array([-0.9, rng.uniform(0.05, 0.15)]),
        cov0=np.diag(rng.uniform(0.001, 0.01, 2)),
        process_noise=np.diag(rng.uniform(1e-4, 1e-3, 2)),
    )
    controls = np.column_stack([np.full(steps, 1.2), rng.normal(0.0, 0.15, steps)])
    return model, unc, controls


def _gridpoint_trajectory_mc(model, unc, controls, grid, shape, count, rng):
    """Mean and standard error of P(collision | path) (exact per path, cells drawn
    once: ``p_collision_given_path``) over simulated whole trajectories."""
    x = rng.multivariate_normal(unc.mean0, unc.cov0, size=count)
    path = [x]
    for u in controls:
        x = x + model.dt * u + rng.multivariate_normal(np.zeros(2), unc.process_noise, size=count)
        path.append(x)
    p = p_collision_given_path(grid, shape, np.stack(path, axis=1))
    return float(p.mean()), float(p.std() / np.sqrt(count))


ROBOTS = {"circle": Circle(0.08), "rectangle": rectangle(0.2, 0.1, 0.4)}


@pytest.mark.parametrize("robot", list(ROBOTS))
@pytest.mark.parametrize("seed", range(3))
def test_grid_chain_bound_is_above_whole_trajectory_monte_carlo(seed, robot):
    """Linear model: the grid's chain bound >= the exact-per-path Monte Carlo of the
    whole trajectory (4.5 SE), for a circle and a (non-turning) rectangle robot on a
    rotated grid."""
    rng = np.random.default_rng(300 + seed)
    grid = _grid_world(rng, yaw=rng.uniform(-0.15, 0.15))
    model, unc, controls = _grid_pass(rng)
    shape = ROBOTS[robot]
    belief = propagate(model, unc, controls)
    (bound,) = tb.grid_chain_bounds(grid, shape, [belief], robot_turns=False)
    p, se = _gridpoint_trajectory_mc(model, unc, controls, grid, shape, 20_000, rng)
    assert bound >= p - 4.5 * se, (bound, p, se)
    assert 0.0 <= bound <= 1.0


def test_grid_chain_bound_of_a_pass_along_a_wall_counts_the_wall_once():
    """A straight pass 0.35 m beside a wall of certain cells, touching it now and then
    (Monte Carlo 0.15): the chain counts the wall as one rectangle, its bound 0.48
    (3.2x: the trajectories touch the wall in several runs of states, each a term of
    Hunter's bound, 1.87x with exact pairs; the pair lower bounds miss the thin band
    of a grazing robot), against 1.92 for the sum of the per-state bounds."""
    p = np.zeros((10, 60))
    p[6:8, :] = 1.0  # y in [0.3, 0.5]
    grid = OccupancyGrid(np.array([-3.0, -0.3]), 0.1, 60, 10, p)
    model = PointModel(dt=0.1)
    unc = uncertainty(
        2, 2, mean0=np.array([-2.5, 0.0]), cov0=0.004 * np.eye(2), process_noise=2e-4 * np.eye(2)
    )
    controls = np.tile([1.0, 0.0], (40, 1))
    shape = Circle(0.15)
    belief = propagate(model, unc, controls)
    (bound,) = tb.grid_chain_bounds(grid, shape, [belief], robot_turns=False)
    p_mc, se = _gridpoint_trajectory_mc(
        model, unc, controls, grid, shape, 40_000, np.random.default_rng(9)
    )
    per_state = gaussian_bounds(grid, shape, belief.position_mean, belief.position_cov)[0]
    assert p_mc - 4.5 * se <= bound <= 3.5 * (p_mc + 4.5 * se), (bound, p_mc, se)
    assert per_state.sum() > 3.5 * bound, (per_state.sum(), bound)


@settings(max_examples=6, deadline=None)
@given(st.integers(0, 3), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))
def test_grid_chain_bound_is_invariant_under_translations_and_quarter_turns(quarter, dx, dy):
    """Moving the grid and the robot's belief by the same translation and quarter turn
    leaves the bound unchanged (to rounding). Other rotations change it a little, and
    validly: the pair bounds' angular sectors and the 8-sigma boxes are laid out along
    the world's axes (measured up to 11% on random scenes, both values bounds)."""
    angle = 0.5 * math.pi * quarter
    rng = np.random.default_rng(7)
    grid = _grid_world(rng, yaw=0.2)
    model, unc, controls = _grid_pass(rng)
    shape = Circle(0.12)
    r = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    shift = np.array([dx, dy])
    moved_grid = OccupancyGrid(
        r @ grid.origin + shift,
        grid.resolution,
        grid.width,
        grid.height,
        grid.probabilities,
        grid.yaw + angle,
    )
    moved_unc = uncertainty(
        2,
        2,
        mean0=r @ unc.mean0 + shift,
        cov0=r @ unc.cov0 @ r.T,
        process_noise=r @ unc.process_noise @ r.T,
    )
    before = tb.grid_chain_bounds(grid, shape, [propagate(model, unc, controls)], robot_turns=False)
    after = tb.grid_chain_bounds(
        moved_grid, shape, [propagate(model, moved_unc, controls @ r.T)], robot_turns=False
    )
    assert after[0] == pytest.approx(before[0], rel=1e-6, abs=1e-12)


def test_grid_chain_bounds_of_a_batch_equal_each_alone():
    rng = np.random.default_rng(11)
    grid = _grid_world(rng, yaw=0.3)
    beliefs = [propagate(*_grid_pass(rng)) for _ in range(3)]
    together = tb.grid_chain_bounds(grid, Circle(0.12), beliefs, robot_turns=False)
    alone = [tb.grid_chain_bounds(grid, Circle(0.12), [b], robot_turns=False)[0] for b in beliefs]
    assert together == alone
    empty = OccupancyGrid(np.zeros(2), 0.1, 4, 4, np.zeros(16))
    assert tb.grid_chain_bounds(empty, Circle(0.12), beliefs, robot_turns=False) == [0.0] * 3
    assert tb.grid_chain_bounds(grid, Circle(0.12), [], robot_turns=False) == []


@pytest.mark.parametrize("shape", [Circle(0.2), rectangle(0.3, 0.2)], ids=["circle", "polygon"])
def test_grid_chain_bound_of_a_robot_far_from_the_grid_is_its_tail(shape):
    """No rectangle near any state: only the position's mass outside the boxes, 2
    erfc(8 / sqrt 2) per state."""
    rng = np.random.default_rng(3)
    grid = _grid_world(rng, yaw=0.0)
    model, unc, controls = _grid_pass(rng, steps=5)
    far = uncertainty(2, 2, mean0=unc.mean0 + 50.0, cov0=unc.cov0, process_noise=unc.process_noise)
    (bound,) = tb.grid_chain_bounds(
        grid, shape, [propagate(model, far, controls)], robot_turns=False
    )
    assert bound == pytest.approx(6 * 2.0 * math.erfc(tb.GRID_CHAIN_SIGMAS / math.sqrt(2.0)))
