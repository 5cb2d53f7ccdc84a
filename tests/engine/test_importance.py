"""The importance-sampling estimator against exact values and long plain runs.

References, all independent of the estimator: the exact disc integral per state
(:func:`disc.p_disc` of the exact relative Gaussian of a linear robot); for the whole
trajectory of a point robot with only an uncertain initial state, a 1-D quadrature of
the Gaussian over the union of the discs swept along the straight pass (checked against
brute force in :func:`test_swept_reference_matches_brute_force`); plain Monte Carlo
with fixed seeds for the unicycle and the grid. Tolerances are 4.5 reported standard
errors (the interval's half-width / 1.96), combined with the reference's own.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, optimize
from scipy.special import ndtr

from occrisk_service.engine.deadline import Deadline
from occrisk_service.engine.disc import p_disc
from occrisk_service.engine.errors import DeadlineExceededError, InvalidInputError
from occrisk_service.engine.geometry import PosedRobot, sampled_collisions_counted
from occrisk_service.engine.importance import (
    Proposal,
    design_point,
    importance,
    proposal,
    sample_proposal,
)
from occrisk_service.engine.motion import LinearModel, PointModel, Unicycle
from occrisk_service.engine.moving import constant_velocity, track
from occrisk_service.engine.obstacles import Obstacle, relative_position
from occrisk_service.engine.propagation import propagate
from occrisk_service.engine.sampling import GeneratorDraws, simulate
from occrisk_service.engine.shapes import Circle, rectangle

from ..conftest import uncertainty

Z = 1.959963984540054
K_SE = 4.5
T = 20
DT = 0.1
RADIUS = 0.8  # robot 0.3 + obstacle 0.5


def se_of(ci: np.ndarray) -> np.ndarray:
    """The standard error behind a normal-approximation 95% interval (unclipped)."""
    return (ci[..., 1] - ci[..., 0]) / (2 * Z)


def straight_pass(offset: float, control_noise: float = 0.0):
    """A point robot (radius 0.3) driving along x at 1 m/s past a Gaussian circle
    obstacle (radius 0.5) at (1, offset)."""
    model = PointModel(dt=DT)
    unc = uncertainty(
        2,
        2,
        cov0=np.array([[0.02, 0.005], [0.005, 0.01]]),
        control_noise=control_noise * np.eye(2),
    )
    controls = np.tile([1.0, 0.0], (T, 1))
    obstacle = Obstacle(
        "o", Circle(0.5), np.array([1.0, offset]), np.array([[0.01, -0.002], [-0.002, 0.015]])
    )
    return model, unc, Circle(0.3), controls, obstacle


def exact_per_state(model, unc, controls, obstacle) -> np.ndarray:
    belief = propagate(model, unc, controls)
    mean, cov = relative_position(belief.position_mean, belief.position_cov, obstacle, model.dt)
    return p_disc(mean, cov, np.full(mean.shape[0], RADIUS))


def _mass(a: float, b: float) -> float:
    """Standard normal mass of [a, b], without cancellation in either tail."""
    return float(ndtr(-a) - ndtr(-b)) if a > 0 else float(ndtr(b) - ndtr(a))


def p_swept(mean: np.ndarray, cov: np.ndarray, step: float, steps: int) -> float:
    """P(some t in 0..steps has |r + (t step, 0)| <= RADIUS), r ~ N(mean, cov).

    Condition on r_y = R sin(theta): r_x | r_y is normal and the union of the chords
    [-t step - h, -t step + h], h = R cos(theta), is one interval when 2h >= step and
    disjoint chords otherwise; integrate over theta (kinks at 2h = step) with quad.
    """
    sxx, sxy, syy = cov[0, 0], cov[0, 1], cov[1, 1]
    sy, csd = math.sqrt(syy), math.sqrt(sxx - sxy * sxy / syy)

    def f(theta: float) -> float:
        y, h = RADIUS * math.sin(theta), RADIUS * math.cos(theta)
        mx = mean[0] + sxy / syy * (y - mean[1])
        density = math.exp(-0.5 * ((y - mean[1]) / sy) ** 2) / (sy * math.sqrt(2 * math.pi))
        if 2 * h >= step:
            m = _mass((-steps * step - h - mx) / csd, (h - mx) / csd)
        else:
            m = sum(
                _mass((-t * step - h - mx) / csd, (-t * step + h - mx) / csd)
                for t in range(steps + 1)
            )
        return density * m * h  # dy = R cos(theta) dtheta = h dtheta

    kink = math.acos(min(1.0, step / (2 * RADIUS)))
    value, _ = integrate.quad(
        f, -math.pi / 2, math.pi / 2, points=[-kink, kink], epsabs=0.0, epsrel=1e-11, limit=500
    )
    return value


def exact_trajectory(unc, obstacle) -> float:
    """The straight pass's trajectory probability (no control noise): r_t = r_0 + t dt v."""
    return p_swept(unc.mean0 - obstacle.mean, unc.cov0 + obstacle.cov, DT * 1.0, T)


def plain_run(model, unc, shape, controls, obstacles, n, seed, chunk=8192):
    """Plain Monte Carlo: per-state fractions (K, T+1), trajectory fraction."""
    rng = np.random.default_rng(seed)
    steps = controls.shape[0]
    counts, any_hit = np.zeros((len(obstacles), steps + 1)), 0
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        states, _ = simulate(model, unc, controls, GeneratorDraws(m, rng))
        heading = states[..., 2:3] if states.shape[-1] == 3 else np.zeros((m, steps + 1, 1))
        posed = PosedRobot(shape, np.concatenate([states[..., :2], heading], axis=-1))
        union = np.zeros((m, steps + 1), dtype=bool)
        for k, o in enumerate(obstacles):
            centres = o.mean + rng.standard_normal((m, 2)) @ np.linalg.cholesky(o.cov).T
            hits = sampled_collisions_counted(posed, o.shape, centres).hits
            counts[k] += hits.sum(axis=0)
            union |= hits
        any_hit += int(union.any(axis=1).sum())
    return counts / n, any_hit / n


# --- the pieces --------------------------------------------------------------------


def test_swept_reference_matches_brute_force() -> None:
    _, unc, _, _, obstacle = straight_pass(0.9)
    exact = exact_trajectory(unc, obstacle)
    rng = np.random.default_rng(0)
    n = 400_000
    r = (
        unc.mean0
        - obstacle.mean
        + rng.standard_normal((n, 2)) @ np.linalg.cholesky(unc.cov0 + obstacle.cov).T
    )
    t = DT * np.arange(T + 1)
    hit = ((r[:, None, 0] + t) ** 2 + r[:, None, 1] ** 2 <= RADIUS**2).any(axis=1)
    p = hit.mean()
    assert abs(p - exact) <= K_SE * math.sqrt(exact * (1 - exact) / n)
    assert 0.2 < exact < 0.35


@settings(max_examples=60, deadline=None)
@given(
    r0=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    sd=st.tuples(st.floats(0.05, 2.0), st.one_of(st.just(0.0), st.floats(0.05, 2.0))),
    angle=st.floats(0, math.pi),
    radius=st.floats(0.1, 1.5),
)
def test_design_point_is_the_nearest_point_of_the_disc(r0, sd, angle, radius) -> None:
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    cov = rot @ np.diag(np.square(sd)) @ rot.T
    r0 = np.array(r0)
    r_star, lam, feasible = design_point(r0[None], cov[None], np.array([radius]))
    if r0 @ r0 <= radius**2:
        assert feasible[0] and lam[0] == 0.0
        np.testing.assert_array_equal(r_star[0], r0)
        return
    # Brute force: minimize the S-metric distance over the circle |r| = R.
    if sd[1] == 0.0:  # rank one: r - r0 must lie along the range direction u
        u = rot[:, 0]
        # r0 + a u meets the disc iff the distance of the line from 0 is < R
        perp = r0 - (r0 @ u) * u
        if perp @ perp >= radius**2 * (1 - 1e-9):
            assert not feasible[0] or perp @ perp < radius**2 * (1 + 1e-9)
            return
        disc = (r0 @ u) ** 2 - (r0 @ r0 - radius**2)
        a = min(-(r0 @ u) + math.sqrt(disc), -(r0 @ u) - math.sqrt(disc), key=abs)
        expected = r0 + a * u
        assert feasible[0]
        np.testing.assert_allclose(r_star[0], expected, atol=1e-6 * (1 + abs(a)))
        return
    inv = np.linalg.inv(cov)

    def dist(phi):
        d = radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1) - r0
        return np.einsum("...i,ij,...j->...", d, inv, d)

    grid = np.linspace(-math.pi, math.pi, 4001)
    best = grid[np.argmin(dist(grid))]
    found = optimize.minimize_scalar(dist, bounds=(best - 0.01, best + 0.01), method="bounded")
    d = r_star[0] - r0
    assert feasible[0] and lam[0] > 0
    assert abs(np.linalg.norm(r_star[0]) - radius) <= 1e-9 * (1 + radius)
    assert d @ inv @ d <= found.fun * (1 + 1e-7) + 1e-12
    # The stationarity condition S^-1 (r* - r0) = -lambda r*.
    np.testing.assert_allclose(inv @ d, -lam[0] * r_star[0], rtol=1e-6, atol=1e-9)


def test_weights_have_mean_one_and_stay_bounded() -> None:
    model, unc, shape, controls, obstacle = straight_pass(1.55, control_noise=0.04)
    prop = proposal(model, unc, shape, controls, [obstacle])
    assert isinstance(prop, Proposal) and prop.shares.shape[0] > 2
    assert prop.shares[0] >= 0.1 and abs(prop.shares.sum() - 1) < 1e-12
    x = sample_proposal(prop, [obstacle], T, DT, seed=5, start=0, stop=20_000)
    w = np.exp(prop.log_weights(x))
    se = w.std(ddof=1) / math.sqrt(w.size)
    assert abs(w.mean() - 1.0) <= K_SE * se
    assert w.max() <= 1.0 / prop.shares[0] * (1 + 1e-12)
    # The samples did move: most are far from the nominal (weights well below 1).
    assert np.median(w) < 0.5


def test_linearized_probabilities_are_exact_for_circles_on_a_linear_model() -> None:
    model, unc, shape, controls, obstacle = straight_pass(1.2, control_noise=0.04)
    prop = proposal(model, unc, shape, controls, [obstacle])
    np.testing.assert_allclose(
        prop.linearized[:, 0], exact_per_state(model, unc, controls, obstacle), rtol=1e-6
    )


# --- unbiasedness and the rare-event targets ----------------------------------------


@pytest.mark.parametrize("offset", [1.2, 1.35])
def test_per_state_estimates_match_exact_values(offset: float) -> None:
    model, unc, shape, controls, obstacle = straight_pass(offset, control_noise=0.04)
    exact = exact_per_state(model, unc, controls, obstacle)
    assert 1e-4 < exact.max() < 2e-2
    res = importance(model, unc, shape, controls, [obstacle], [], samples=4000, seed=11)
    e = res.obstacles[0]
    assert e.value.shape == (T + 1,) and e.ci95.shape == (T + 1, 2)
    assert e.name == "importance" and e.samples == 4000 and "importance" in e.method
    big = exact > 1e-6  # enough weighted hits at N = 4000 for the normal approximation
    err = np.abs(e.value - exact)[big]
    assert np.all(err <= K_SE * se_of(e.ci95)[big]), np.max(err / se_of(e.ci95)[big])
    assert e.effective_samples is not None and 0 < e.effective_samples <= 4000


def test_double_integrator_with_process_noise_matches_exact_values() -> None:
    # x = (px, py, vx, vy): positions integrate the velocities, which take the controls;
    # process noise on every component, so the robot has 4 + 20 x (2 + 4) normals.
    dt = 0.1
    a = np.eye(4)
    a[0, 2] = a[1, 3] = dt
    b = np.vstack([0.5 * dt * dt * np.eye(2), dt * np.eye(2)])
    model = LinearModel(dt=dt, a=a, b=b)
    unc = uncertainty(
        4,
        2,
        mean0=np.array([0.0, 0.0, 1.0, 0.0]),
        cov0=np.diag([0.01, 0.01, 0.01, 0.01]),
        process_noise=np.diag([1e-4, 1e-4, 1e-3, 1e-3]),
        control_noise=0.01 * np.eye(2),
    )
    controls = np.tile([0.5, 0.0], (T, 1))
    obstacle = Obstacle("o", Circle(0.5), np.array([2.0, 1.9]), 0.01 * np.eye(2))
    exact = exact_per_state(model, unc, controls, obstacle)
    assert 1e-7 < exact.max() < 1e-4
    res = importance(model, unc, Circle(0.3), controls, [obstacle], [], samples=6000, seed=8)
    e = res.obstacles[0]
    big = exact > 1e-3 * exact.max()  # states with a share of the samples worth the name
    err = np.abs(e.value - exact)[big]
    assert np.all(err <= K_SE * se_of(e.ci95)[big]), np.max(err / se_of(e.ci95)[big])
    t = int(np.argmax(exact))
    assert (e.ci95[t, 1] - e.ci95[t, 0]) / 2 / e.value[t] < 0.2


def test_trajectory_estimate_matches_the_swept_integral() -> None:
    model, unc, shape, controls, obstacle = straight_pass(1.2)
    exact = exact_trajectory(unc, obstacle)
    assert 1e-4 < exact < 1e-2
    res = importance(model, unc, shape, controls, [obstacle], [], samples=4000, seed=3)
    tr = res.trajectory
    assert tr.value.shape == () and tr.ci95.shape == (2,)
    assert abs(tr.value - exact) <= K_SE * se_of(tr.ci95)


def test_rare_straight_pass_reaches_ten_percent_at_one_in_a_million() -> None:
    model, unc, shape, controls, obstacle = straight_pass(1.55)
    per_state = exact_per_state(model, unc, controls, obstacle)
    traj = exact_trajectory(unc, obstacle)
    t_star = int(np.argmax(per_state))
    assert 2e-7 < per_state[t_star] < 5e-6 and 5e-7 < traj < 5e-6
    n = 30_000  # the issue allows 100,000
    covered = np.zeros(2, dtype=int)
    for seed in range(5):
        res = importance(model, unc, shape, controls, [obstacle], [], samples=n, seed=seed)
        e, tr = res.obstacles[0], res.trajectory
        cases = ((e.value[t_star], e.ci95[t_star], per_state[t_star]), (tr.value, tr.ci95, traj))
        for j, (value, ci, truth) in enumerate(cases):
            assert (ci[1] - ci[0]) / 2 / value <= 0.1
            assert abs(value - truth) <= K_SE * se_of(ci)
            covered[j] += ci[0] <= truth <= ci[1]
    # Each interval covers with probability ~0.95: 3 misses of 5 have odds ~1e-3.
    assert np.all(covered >= 3), covered


def test_intervals_cover_at_their_nominal_rate() -> None:
    model, unc, shape, controls, obstacle = straight_pass(1.4)
    per_state = exact_per_state(model, unc, controls, obstacle)
    t_star = int(np.argmax(per_state))
    traj = exact_trajectory(unc, obstacle)
    runs, covered_state, covered_traj = 150, 0, 0
    for seed in range(runs):
        res = importance(model, unc, shape, controls, [obstacle], [], samples=600, seed=seed)
        ci = res.obstacles[0].ci95[t_star]
        covered_state += ci[0] <= per_state[t_star] <= ci[1]
        covered_traj += res.trajectory.ci95[0] <= traj <= res.trajectory.ci95[1]
    # At the nominal 0.95 the count has SD sqrt(0.95 0.05 / 150) = 0.018: allow 3 SD.
    floor = 0.95 - 3 * math.sqrt(0.95 * 0.05 / runs)
    assert covered_state / runs >= floor
    assert covered_traj / runs >= floor


def test_moving_obstacles_match_their_exact_marginals() -> None:
    model, unc, shape, controls, _ = straight_pass(0.0, control_noise=0.04)
    cov = np.array([[0.01, 0.0], [0.0, 0.02]])
    walker = Obstacle(
        "walker",
        Circle(0.5),
        np.array([2.0, 2.45]),
        cov,
        constant_velocity(
            cov,
            [0.0, -0.5],
            velocity_cov=np.diag([0.01, 0.02]),
            position_velocity_cov=np.array([[0.002, 0.0], [0.0, -0.003]]),
            process_noise=1e-4 * np.eye(2),
        ),
    )
    means = np.column_stack([np.linspace(1.0, 1.5, T + 1), np.full(T + 1, -1.45)])
    covs = np.array([np.eye(2) * (0.01 + 0.001 * t) for t in range(T + 1)])
    tracked = Obstacle("track", Circle(0.5), means[0], covs[0], track(means, covs))
    fresh = Obstacle(
        "fresh",
        Circle(0.5),
        means[0] + np.array([1.0, 0.1]),
        covs[0],
        track(means + np.array([1.0, 0.1]), covs, independent=True),
    )
    obstacles = [walker, tracked, fresh]
    res = importance(model, unc, shape, controls, obstacles, [], samples=20_000, seed=4)
    for o, e in zip(obstacles, res.obstacles, strict=True):
        exact = exact_per_state(model, unc, controls, o)
        assert exact.max() > 5e-4
        # The walker takes most of the shifted share: the others' less likely states get
        # few samples (an independent track's state t only its own component's).
        big = exact > 1e-4
        err = np.abs(e.value - exact)[big]
        assert np.all(err <= K_SE * se_of(e.ci95)[big]), (o.id, np.max(err / se_of(e.ci95)[big]))


@pytest.fixture(scope="module")
def unicycle_case():
    model = Unicycle(dt=DT)
    unc = uncertainty(
        3,
        2,
        cov0=np.diag([0.01, 0.01, 0.003]),
        process_noise=np.diag([1e-4, 1e-4, 1e-3]),
        control_noise=np.diag([0.01, 0.01]),
        parameter_mean=np.ones(2),
        parameter_cov=np.diag([0.01, 0.0]),
    )
    controls = np.column_stack([np.ones(T), np.full(T, 0.2)])
    obstacles = [
        Obstacle("a", Circle(0.3), np.array([1.2, 1.35]), 0.01 * np.eye(2)),
        Obstacle("b", rectangle(0.4, 0.4, 0.3), np.array([1.8, 1.55]), 0.02 * np.eye(2)),
    ]
    return model, unc, controls, obstacles


@pytest.mark.parametrize("shape", [Circle(0.3), rectangle(0.6, 0.3)], ids=["circle", "rect"])
def test_unicycle_matches_a_long_plain_run(unicycle_case, shape) -> None:
    model, unc, controls, obstacles = unicycle_case
    n_plain = 250_000
    plain_states, plain_any = plain_run(model, unc, shape, controls, obstacles, n_plain, 9)
    res = importance(model, unc, shape, controls, obstacles, [], samples=20_000, seed=2)
    assert 1e-3 < plain_any < 2e-2
    se = math.hypot(se_of(res.trajectory.ci95), math.sqrt(plain_any / n_plain))
    assert abs(res.trajectory.value - plain_any) <= K_SE * se
    for k, e in enumerate(res.obstacles):
        t = int(np.argmax(plain_states[k]))
        p = plain_states[k, t]
        se = math.hypot(se_of(e.ci95)[t], math.sqrt(p / n_plain))
        assert abs(e.value[t] - p) <= K_SE * se


# --- grids, bookkeeping, errors ------------------------------------------------------


def test_grid_estimate_matches_plain_grid_draws() -> None:
    grid_mod = pytest.importorskip("occrisk_service.engine.grid")
    model, unc, shape, controls, obstacle = straight_pass(1.2, control_noise=0.04)
    probs = np.zeros((30, 40))
    probs[22:24, 5:30] = 0.3  # a faint wall beside the path, 0.6 to 0.7 m from it
    grid = grid_mod.OccupancyGrid(np.array([-0.5, -0.5]), 0.05, 40, 30, probs)
    n_plain = 40_000
    states, _ = simulate(model, unc, controls, GeneratorDraws(n_plain, np.random.default_rng(8)))
    poses = np.concatenate([states, np.zeros((*states.shape[:2], 1))], axis=-1)
    plain = grid_mod.sample_grid_collisions(grid, shape, poses, 12345).mean(axis=0)
    res = importance(model, unc, shape, controls, [obstacle], [("g", grid)], samples=8000, seed=6)
    g = res.grids[0]
    assert g.value.shape == (T + 1,) and plain.max() > 1e-3
    se = np.hypot(se_of(g.ci95), np.sqrt(plain * (1 - plain) / n_plain))
    big = plain > 1e-3
    assert np.all(np.abs(g.value - plain)[big] <= K_SE * se[big])


def test_no_hit_interval_is_the_defensive_bound() -> None:
    model, unc, shape, controls, near = straight_pass(1.3)
    far = Obstacle("far", Circle(0.5), np.array([100.0, 100.0]), np.zeros((2, 2)))
    # Nothing to shift: plain sampling (a_0 = 1, weights 1), the rule of three.
    alone = importance(model, unc, shape, controls, [far], [], samples=1000, seed=0)
    np.testing.assert_array_equal(alone.obstacles[0].value, 0.0)
    np.testing.assert_allclose(alone.obstacles[0].ci95[:, 1], -math.log(0.05) / 1000)
    assert alone.obstacles[0].effective_samples == pytest.approx(1000)
    assert alone.trajectory.value == 0.0
    # Shifted toward `near`: P(no hit) <= (1 - a_0 p)^N gives the bound -log(0.05)/(a_0 N).
    a0 = proposal(model, unc, shape, controls, [near, far]).shares[0]
    assert 0.1 <= a0 < 0.11
    both = importance(model, unc, shape, controls, [near, far], [], samples=1000, seed=0)
    np.testing.assert_array_equal(both.obstacles[1].value, 0.0)
    np.testing.assert_allclose(both.obstacles[1].ci95[:, 1], -math.log(0.05) / (a0 * 1000))
    assert both.obstacles[0].value.max() > 0


def test_reproducible_and_unchanged_by_an_unrelated_obstacle() -> None:
    model, unc, shape, controls, obstacle = straight_pass(1.3, control_noise=0.04)
    a = importance(model, unc, shape, controls, [obstacle], [], samples=3000, seed=21)
    b = importance(model, unc, shape, controls, [obstacle], [], samples=3000, seed=21)
    np.testing.assert_array_equal(a.obstacles[0].value, b.obstacles[0].value)
    far = Obstacle("far", Circle(0.5), np.array([100.0, 100.0]), 0.01 * np.eye(2))
    c = importance(model, unc, shape, controls, [obstacle, far], [], samples=3000, seed=21)
    np.testing.assert_allclose(c.obstacles[0].value, a.obstacles[0].value, rtol=1e-12)
    np.testing.assert_allclose(c.obstacles[0].ci95, a.obstacles[0].ci95, rtol=1e-12)
    d = importance(model, unc, shape, controls, [obstacle], [], samples=3000, seed=22)
    assert not np.array_equal(d.obstacles[0].value, a.obstacles[0].value)


def test_invalid_inputs_and_deadline() -> None:
    model, unc, shape, controls, obstacle = straight_pass(1.3)
    with pytest.raises(InvalidInputError, match=r"\(T, 2\)"):
        importance(model, unc, shape, controls[:, :1], [obstacle], [], samples=10, seed=0)
    with pytest.raises(InvalidInputError, match="samples"):
        importance(model, unc, shape, controls, [obstacle], [], samples=0, seed=0)
    with pytest.raises(InvalidInputError, match="seed"):
        importance(model, unc, shape, controls, [obstacle], [], samples=10, seed=-1)
    with pytest.raises(DeadlineExceededError):
        importance(
            model,
            unc,
            shape,
            controls,
            [obstacle],
            [],
            samples=10,
            seed=0,
            deadline=Deadline(0.0, 0.0),
        )
