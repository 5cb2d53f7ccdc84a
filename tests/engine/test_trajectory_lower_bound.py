"""The pairwise trajectory lower bound and what it is built from, against independent
references: exact event probabilities on random finite probability spaces, Monte Carlo
of jointly Gaussian pairs and of whole linear-model trajectories (fixed seeds, 4.5 SE),
and simulated cross-covariances of a linear model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from occrisk_service.engine import trajectory_lower_bound as tl
from occrisk_service.engine.disc import p_disc
from occrisk_service.engine.motion import LinearModel, PointModel
from occrisk_service.engine.moving import constant_velocity
from occrisk_service.engine.obstacles import Obstacle
from occrisk_service.engine.propagation import Belief, position_cross_covs, propagate
from occrisk_service.engine.shapes import Circle

from ..conftest import assert_within_se, uncertainty
from .trajectories import (
    point_scenario,
    point_trajectory_mc,
    simulated_linear_model,
    uncertain_unicycle,
)

# --------------------------------------------------------------------------- union bounds


def _finite_space(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """Random events on a finite probability space: P(A_i), P(A_i and A_j), P(union)."""
    n, atoms = int(rng.integers(1, 7)), int(rng.integers(2, 12))
    weight = rng.dirichlet(np.ones(atoms))
    member = rng.random((n, atoms)) < rng.random()
    p = member @ weight
    pair = (member[:, None, :] & member[None, :, :]) @ weight
    return p, pair, float(weight[member.any(axis=0)].sum())


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=300, deadline=None)
def test_union_lower_bound_is_below_the_union_on_finite_spaces(seed):
    """With exact probabilities, and with lower P(A_i) and higher pair probabilities in
    their place, the bound is at most P(union) and at least the largest lower term."""
    rng = np.random.default_rng(seed)
    p, pair, union = _finite_space(rng)
    exact = tl.union_lower_bound(p, pair)
    assert exact.value <= union + 1e-12
    assert exact.value >= p.max() - 1e-15
    loose = tl.union_lower_bound(p * rng.uniform(0.5, 1.0, p.size), pair + rng.random(pair.shape))
    assert loose.value <= union + 1e-12


def test_union_lower_bound_on_known_cases():
    # Disjoint events: the union is the sum (de Caen and Dawson-Sankoff are exact).
    p = np.array([0.1, 0.2, 0.3])
    found = tl.union_lower_bound(p, np.zeros((3, 3)))
    assert found.value == pytest.approx(0.6)
    assert sorted(found.events) == [0, 1, 2]
    # The same event three times: exactly its probability.
    same = np.full((3, 3), 0.2)
    assert tl.union_lower_bound(np.full(3, 0.2), same).value == pytest.approx(0.2)
    # Independent events: the bound is between the largest one and the union.
    q = np.array([0.3, 0.3])
    found = tl.union_lower_bound(q, np.outer(q, q))
    assert 0.3 < found.value <= 1 - 0.7**2
    assert tl.union_lower_bound(np.zeros(0), np.zeros((0, 0))).value == 0.0
    with pytest.raises(ValueError, match="shape"):
        tl.union_lower_bound(q, np.zeros((3, 3)))


# --------------------------------------------------------------------------- pair upper bounds


def _joint_cases(rng: np.random.Generator, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    cases = []
    for _ in range(count):
        a = rng.normal(size=(4, 4)) * rng.uniform(0.05, 1.0)
        cases.append((rng.normal(size=4), a @ a.T + rng.uniform(1e-4, 0.02) * np.eye(4)))
    return cases


def test_pair_upper_bounds_are_above_monte_carlo_and_below_the_single_probabilities():
    """Random 4-D Gaussians: the bound >= P(both in their discs) by 200,000 draws (4.5
    SE) and, where that probability is not negligible, mostly well below the smaller of
    the two single probabilities (what the pair is worth to the lower bound)."""
    rng = np.random.default_rng(11)
    cases = _joint_cases(rng, 30)
    m = np.array([c[0] for c in cases])
    s = np.array([c[1] for c in cases])
    rho_i, rho_j = rng.uniform(0.3, 1.0, len(cases)), rng.uniform(0.3, 1.0, len(cases))
    bound = tl.pair_upper_bounds(
        m[:, :2], s[:, :2, :2], m[:, 2:], s[:, 2:, 2:], s[:, 2:, :2], rho_i, rho_j
    )
    single = np.minimum(
        p_disc(m[:, :2], s[:, :2, :2], rho_i), p_disc(m[:, 2:], s[:, 2:, 2:], rho_j)
    )
    count, tighter = 200_000, 0
    for k, (mean, cov) in enumerate(cases):
        x = rng.multivariate_normal(mean, cov, size=count)
        both = (np.hypot(x[:, 0], x[:, 1]) <= rho_i[k]) & (np.hypot(x[:, 2], x[:, 3]) <= rho_j[k])
        p = both.mean()
        se = np.sqrt(max(p, 1.0 / count) * (1.0 - p) / count)
        assert bound[k] >= p - 4.5 * se, (k, bound[k], p)
        tighter += bool(bound[k] < 0.5 * single[k])
    assert np.all((bound >= 0.0) & (bound <= 1.0))
    assert tighter >= len(cases) // 2  # measured: 26 of 30


def test_pair_upper_bounds_of_independent_vectors_are_near_the_product():
    """Independent r_i and r_j (Cov = 0): P(both) = P_i P_j; the cells' worst points
    only widen the second disc, by at most a cell."""
    mean_i, mean_j = np.array([[0.6, 0.0]]), np.array([[0.0, -0.8]])
    cov = np.array([[[0.04, 0.01], [0.01, 0.03]]])
    bound = tl.pair_upper_bounds(mean_i, cov, mean_j, cov, np.zeros((1, 2, 2)), [0.5], [0.5])
    product = p_disc(mean_i, cov, 0.5) * p_disc(mean_j, cov, 0.5)
    assert product[0] <= bound[0] <= 1.07 * product[0]


@pytest.mark.parametrize("sd", [1e-9, 1e-10, 1e-12])
def test_pair_upper_bounds_hold_for_a_concentrated_mass_at_the_tangent(sd):
    """r_j = r_i exactly, a tiny covariance, the mean 2.5 sd outside the disc: the pair
    probability is P(|r_i| <= 1) itself, and its mass sits where the cover's outer edge
    touches the disc. Found by a fuzzing review: the rounded cover cut a 3e-16 sliver off
    the disc there, and the bound fell 3e-7 (sd = 1e-9) to 2e-2 (1e-12) below the truth;
    the cover is now grown by 16 ulps."""
    mean = np.array([[-(1.0 + 2.5 * sd), 0.0]])
    cov = np.array([[[sd**2, 0.0], [0.0, sd**2]]])
    bound = tl.pair_upper_bounds(mean, cov, mean, cov, cov, [1.0], [1.0])[0]
    truth = p_disc(mean, cov, [1.0])[0]
    assert truth <= bound <= 1.05 * truth


def test_pair_upper_bounds_hold_for_a_certain_position_on_the_circle():
    """cov_i = 0 with r_i on its circle (|m_i| = 1 in floats): P(both) = P(|r_j| <= 1)."""
    m_i = np.array([[0.7904761313542533, 0.6124928454759396]])
    m_j = np.array([[-2.4502804893865626, 0.4741224606665683]])
    s_j = np.array(
        [[[1.4559202238136397, -0.14497102439076218], [-0.14497102439076218, 0.0728318]]]
    )
    zero = np.zeros((1, 2, 2))
    bound = tl.pair_upper_bounds(m_i, zero, m_j, s_j, zero, [1.0], [1.0])[0]
    assert p_disc(m_j, s_j, [1.0])[0] <= bound


def test_pair_upper_bounds_reject_wrong_shapes():
    z2, z22 = np.zeros((1, 2)), np.eye(2)[None]
    with pytest.raises(ValueError, match="shapes"):
        tl.pair_upper_bounds(z2, z22, z2, z22, np.eye(3)[None], [1.0], [1.0])
    with pytest.raises(ValueError, match="radii"):
        tl.pair_upper_bounds(z2, z22, z2, z22, z22, [0.0], [1.0])


# --------------------------------------------------------------------------- cross-covariances


def test_cross_covariances_of_a_linear_model_match_simulation():
    """Cov(p_t, p_s) for pairs of any distance, within 4 SE of simulated trajectories."""
    count = 40_000
    belief, d = simulated_linear_model(12, seed=8, count=count)
    d = d[:, :, :2]
    s, t = np.array([0, 0, 2, 3, 5, 7, 12]), np.array([0, 12, 3, 9, 6, 11, 12])
    cross, known = position_cross_covs(belief, s, t)
    assert known.all()
    for k in range(s.size):
        emp = np.einsum("ni,nj->ij", d[:, t[k]], d[:, s[k]]) / (count - 1)
        var_t = np.diag(belief.cov[t[k]])[:2]
        var_s = np.diag(belief.cov[s[k]])[:2]
        se = np.sqrt(var_t[:, None] * var_s[None, :] + cross[k] ** 2) / np.sqrt(count - 1)
        assert_within_se(emp, cross[k], se)


def test_cross_covariances_of_the_unicycle_compose_its_steps():
    """Unicycle with uncertain parameters: Cov(x_t, x_s) from the joint covariance of
    (z_t, z_s), propagated with a frozen copy of z_s (an independent route to the same
    first-order recursion), for s < t far apart; the consecutive ones equal lag_cov."""
    model, unc = uncertain_unicycle()
    theta_cov = unc.parameter_cov
    steps = 15
    controls = np.column_stack([np.ones(steps), 0.5 * np.sin(np.arange(steps))])
    belief = propagate(model, unc, controls)
    assert belief.transition is not None and belief.lag_cov is not None
    s0 = 3
    z = np.zeros((5, 5))
    z[:3, :3], z[:3, 3:] = belief.cov[s0], belief.parameter_cross_cov[s0]
    z[3:, :3], z[3:, 3:] = belief.parameter_cross_cov[s0].T, theta_cov
    joint = np.block([[z, z], [z, z]])  # (z_t, z_s) at t = s
    for t in range(s0, steps):
        f = np.eye(5)
        jac = model.jacobians(belief.mean[t : t + 1], controls[t : t + 1], unc.parameter_mean[None])
        f[:3, :3], f[:3, 3:] = jac.state[0], jac.parameters[0]
        g = np.block([[f, np.zeros((5, 5))], [np.zeros((5, 5)), np.eye(5)]])
        noise = np.zeros((10, 10))
        v = jac.control[0]
        noise[:3, :3] = v @ unc.control_noise @ v.T + unc.process_noise
        joint = g @ joint @ g.T + noise
        cross, known = position_cross_covs(belief, np.array([s0]), np.array([t + 1]))
        assert known.all()
        np.testing.assert_allclose(cross[0], joint[:2, 5:7], rtol=1e-9, atol=1e-15)
    cross, _ = position_cross_covs(belief, np.arange(steps), np.arange(1, steps + 1))
    np.testing.assert_allclose(cross, belief.lag_cov[:, :2, :2], rtol=1e-12, atol=1e-18)


def test_cross_covariances_of_any_index_pattern_match_a_pair_by_pair_product():
    """Repeated, unsorted and equal indices, up to T, at once: each pair equals its own
    product Phi(t, s) Sigma_s of the belief's transitions, formed pair by pair."""
    model, unc = uncertain_unicycle()
    steps = 30
    controls = np.column_stack([np.ones(steps), 0.4 * np.cos(np.arange(steps))])
    belief = propagate(model, unc, controls)
    assert belief.transition is not None
    n, p = 3, unc.parameter_mean.size
    rng = np.random.default_rng(2)
    t = rng.integers(0, steps + 1, 40)
    s = np.minimum(t, rng.integers(0, steps + 1, 40))
    s[:3], t[:3] = [5, 5, 30], [5, 9, 30]
    cross, known = position_cross_covs(belief, s, t)
    assert known.all()
    for k in range(s.size):
        phi = np.eye(n + p)[:n]
        for step in range(s[k], t[k]):
            f = np.eye(n + p)
            f[:n] = belief.transition[step]
            phi = f[:n] @ np.vstack([phi, np.eye(n + p)[n:]])
        sigma = np.vstack([belief.cov[s[k]], belief.parameter_cross_cov[s[k]].T])
        np.testing.assert_allclose(cross[k], (phi @ sigma)[:2, :2], rtol=1e-10, atol=1e-15)
    with pytest.raises(ValueError, match="integer"):
        position_cross_covs(belief, np.array([1.0]), np.array([2.0]))


def test_cross_covariances_without_transitions_are_known_only_for_neighbours():
    belief = propagate(PointModel(dt=0.1), uncertainty(2, 2), np.ones((4, 2)))
    bare = Belief(belief.mean, belief.cov, belief.parameter_cross_cov, True, lag_cov=belief.lag_cov)
    cross, known = position_cross_covs(bare, np.array([0, 1, 1]), np.array([0, 2, 4]))
    assert known.tolist() == [True, True, False]
    np.testing.assert_array_equal(cross[2], 0.0)
    with pytest.raises(ValueError, match="earlier <= later"):
        position_cross_covs(bare, np.array([2]), np.array([1]))


# --------------------------------------------------------------------------- whole trajectories


def _pairwise(model, unc, controls, obs, robot):
    belief = propagate(model, unc, controls)
    means = [belief.position_mean - o.mean for o in obs]
    covs = [belief.position_cov + o.cov for o in obs]
    exact = [
        p_disc(m, s, robot.radius + o.shape.radius)
        for m, s, o in zip(means, covs, obs, strict=True)
    ]
    found = tl.pairwise_lower_bound(robot, belief, obs, means, covs, exact, exact)
    return found, max(float(e.max()) for e in exact)


@pytest.mark.parametrize("seed", range(5))
def test_pairwise_lower_bound_is_below_whole_trajectory_monte_carlo(seed):
    """Linear model (the Gaussian belief is exact): the bound <= the probability of any
    collision from simulated whole trajectories (4.5 SE), and >= the largest state's."""
    rng = np.random.default_rng(300 + seed)
    model, unc, controls, obs = point_scenario(rng, 2 + seed % 3, steps=20)
    robot = Circle(0.2)
    found, single = _pairwise(model, unc, controls, obs, robot)
    count = 100_000
    p = point_trajectory_mc(model, unc, controls, obs, robot.radius, count, rng)
    se = np.sqrt(max(p, 1.0 / count) * (1.0 - p) / count)
    assert single <= found.value <= p + 4.5 * se, (single, found.value, p)


@pytest.mark.parametrize("dt", [0.1, 0.01])
def test_a_slalom_past_five_people_gets_a_lower_bound_far_above_any_single_state(dt):
    """Five Gaussian obstacles passed one after the other: P(any) is far above any single
    state's probability. Measured: 0.041 for the largest state and 0.140 by the bound at
    every dt from 0.1 to 0.01 s, 0.203 to 0.218 by Monte Carlo (before the pool took each
    obstacle's peak first, one finely sampled pass filled it: 0.077 at 0.02 s, 0.041 at
    0.01 s)."""
    steps = round(6.5 / dt)
    model = PointModel(dt=dt)
    unc = uncertainty(
        2, 2, mean0=np.zeros(2), cov0=0.004 * np.eye(2), process_noise=2e-3 * dt * np.eye(2)
    )
    controls = np.tile([1.0, 0.0], (steps, 1))
    obs = [
        Obstacle(
            f"p{k}",
            Circle(0.25),
            np.array([1.0 + 1.2 * k, 0.8 * (-1) ** (k + 1)]),
            0.02 * np.eye(2),
        )
        for k in range(5)
    ]
    robot = Circle(0.25)
    found, single = _pairwise(model, unc, controls, obs, robot)
    count = 100_000
    p = point_trajectory_mc(
        model, unc, controls, obs, robot.radius, count, np.random.default_rng(9)
    )
    se = np.sqrt(p * (1.0 - p) / count)
    assert found.value <= p + 4.5 * se
    assert found.value > 2.5 * single
    assert found.value > 0.5 * p
    assert len({int(e) // (steps + 1) for e in found.events}) == 5  # every obstacle


def test_an_uncertain_obstacle_passed_closely_counts_its_centre_once():
    """One obstacle whose centre is far less certain (0.3 m) than the robot: its states'
    relative positions share the centre's draw, Cov(r_t, r_s) = Cov(p_t, p_s) + Sigma_c.
    Measured: 0.044 by the bound, 0.033 for the largest state, 0.0863 by Monte Carlo.
    (Without Sigma_c, and with the pool's events two states apart, a review's mutant gave
    0.124, 60 SE above; with events a quarter of the pass apart it stays below, and the
    next test catches that mutant.)"""
    model = PointModel(dt=0.1)
    unc = uncertainty(
        2, 2, mean0=np.zeros(2), cov0=1e-4 * np.eye(2), process_noise=1e-5 * np.eye(2)
    )
    controls = np.tile([1.0, 0.0], (40, 1))
    obs = [Obstacle("o", Circle(0.1), np.array([2.0, 0.6]), 0.09 * np.eye(2))]
    robot = Circle(0.1)
    found, single = _pairwise(model, unc, controls, obs, robot)
    count = 200_000
    p = point_trajectory_mc(
        model, unc, controls, obs, robot.radius, count, np.random.default_rng(1)
    )
    se = np.sqrt(p * (1.0 - p) / count)
    assert single <= found.value <= p + 4.5 * se, (single, found.value, p)


def test_the_bound_is_de_caen_or_dawson_sankoff_of_its_events_joint_gaussians():
    """A damped, coupled 4-state linear model (Cov(p_t, p_s) is not symmetric) past three
    obstacles: the value equals the union bound of its own events with pair bounds built
    here from the joint Gaussians (position_cross_covs oriented Cov(later, earlier), plus
    Sigma_c for the same obstacle), bit for bit."""
    dt = 0.1
    a = np.block(
        [[np.eye(2), dt * np.eye(2)], [np.zeros((2, 2)), np.array([[0.9, 0.3], [-0.2, 0.95]])]]
    )
    model = LinearModel(dt=dt, a=a, b=np.vstack([np.zeros((2, 2)), dt * np.eye(2)]))
    unc = uncertainty(
        4,
        2,
        mean0=np.array([0.0, 0.0, 1.0, 0.0]),
        cov0=np.diag([0.003, 0.003, 0.02, 0.01]),
        process_noise=np.diag([1e-5, 1e-5, 4e-3, 1e-3]),
    )
    steps = 60
    controls = np.column_stack([np.full(steps, 0.1), 0.3 * np.sin(0.2 * np.arange(steps))])
    belief = propagate(model, unc, controls)
    obs = [
        Obstacle(
            f"o{k}",
            Circle(0.2),
            belief.position_mean[10 + 18 * k] + np.array([0.0, 0.9 * (-1) ** k]),
            0.01 * (k + 1) * np.eye(2),
        )
        for k in range(3)
    ]
    means = [belief.position_mean - o.mean for o in obs]
    covs = [belief.position_cov + o.cov for o in obs]
    exact = [p_disc(m, s, 0.4) for m, s in zip(means, covs, strict=True)]
    found = tl.pairwise_lower_bound(Circle(0.2), belief, obs, means, covs, exact, exact)
    assert found.events.size >= 3
    k, t = np.divmod(found.events, steps + 1)
    low = np.maximum(
        (1.0 - 1e-9) * np.array([exact[i][j] for i, j in zip(k, t, strict=True)]) - 1e-12, 0.0
    )
    up = np.minimum(
        (1.0 + 1e-9) * np.array([exact[i][j] for i, j in zip(k, t, strict=True)]) + 1e-12, 1.0
    )
    v = np.zeros((k.size, k.size))
    for x in range(k.size):
        for y in range(x + 1, k.size):
            (e, f) = (x, y) if t[x] <= t[y] else (y, x)
            cross, known = position_cross_covs(belief, t[[e]], t[[f]])
            assert known.all()
            if k[e] == k[f]:
                cross = cross + obs[k[e]].cov
            bound = tl.pair_upper_bounds(
                means[k[e]][t[[e]]],
                covs[k[e]][t[[e]]],
                means[k[f]][t[[f]]],
                covs[k[f]][t[[f]]],
                cross,
                [0.4],
                [0.4],
            )[0]
            cap = min(up[e], up[f])
            v[x, y] = v[y, x] = min(cap, bound) if cap > 1e-3 * low.max() else cap
    assert tl.union_lower_bound(low, v).value == found.value


def test_moving_obstacles_and_missing_lower_terms_take_no_part():
    model = PointModel(dt=0.1)
    belief = propagate(model, uncertainty(2, 2), np.ones((5, 2)))
    walker = Obstacle(
        "w",
        Circle(0.3),
        np.zeros(2),
        0.01 * np.eye(2),
        constant_velocity(0.01 * np.eye(2), [1.0, 0.0]),
    )
    means, covs = [belief.position_mean], [belief.position_cov + walker.cov]
    ones = [np.full(6, 0.5)]
    found = tl.pairwise_lower_bound(Circle(0.2), belief, [walker], means, covs, ones, ones)
    assert found.value == 0.0 and found.events.size == 0
    still = Obstacle("s", Circle(0.3), np.zeros(2), 0.01 * np.eye(2))
    found = tl.pairwise_lower_bound(Circle(0.2), belief, [still], means, covs, [None], ones)
    assert found.value == 0.0 and found.events.size == 0
