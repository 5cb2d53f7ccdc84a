"""The conditional randomized-QMC estimator against independent references: exact
Gaussian integrals where the belief is exactly Gaussian (linear models), long plain
Monte Carlo (own brute-force sampler, cells and centres drawn per trajectory) for the
unicycle, and the coverage of its intervals over many seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from occrisk_service.engine import conditional_qmc as cq
from occrisk_service.engine import grid as grid_mod
from occrisk_service.engine.disc import p_disc
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.gaussian import covariance_factor
from occrisk_service.engine.geometry import PosedRobot, sampled_collisions
from occrisk_service.engine.motion import PointModel, Unicycle
from occrisk_service.engine.moving import (
    MotionNormals,
    centre_moments,
    constant_velocity,
    sample_centres,
)
from occrisk_service.engine.obstacles import Obstacle
from occrisk_service.engine.propagation import propagate
from occrisk_service.engine.region import minkowski_sum, p_convex_polygon, p_rounded_polygon_bounds
from occrisk_service.engine.sampling import sample_trajectories
from occrisk_service.engine.shapes import Circle, rectangle

from ..conftest import uncertainty

T_Q = stats.t.ppf(0.975, cq.SCRAMBLES - 1)


def _se(estimate: cq.Estimate) -> np.ndarray:
    """Standard error behind a (not clipped) Student-t interval: half-width / t."""
    return (estimate.ci95[..., 1] - estimate.ci95[..., 0]) / (2 * T_Q)


def _point_robot(steps: int = 6):
    model = PointModel(dt=0.2)
    unc = uncertainty(
        2,
        2,
        mean0=np.array([0.0, 0.0]),
        cov0=np.diag([0.01, 0.02]),
        process_noise=np.diag([2e-3, 1e-3]),
        control_noise=np.diag([0.02, 0.01]),
    )
    controls = np.tile([1.0, 0.1], (steps, 1))
    return model, unc, controls


def _exact_disc(model, unc, controls, robot_radius, obstacle):
    belief = propagate(model, unc, controls)
    mean, cov = centre_moments(
        obstacle.mean, obstacle.cov, obstacle.motion, controls.shape[0], model.dt
    )
    radius = robot_radius + obstacle.shape.radius
    t1 = controls.shape[0] + 1
    return p_disc(belief.position_mean - mean, belief.position_cov + cov, np.full(t1, radius))


# --------------------------------------------------------------------------- fixed covariance


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-3.0, 1.0),
    st.floats(-3.0, 2.0),
    st.floats(0.0, 4.0),
    st.floats(0.0, math.pi),
    st.integers(0, 2**32 - 1),
)
def test_fixed_covariance_disc_matches_p_disc(log_r, log_ratio, log_aspect, angle, seed) -> None:
    """The fast rule (and its fallback for narrow covariances) agrees with p_disc."""
    radius = math.exp(log_r)
    sy = radius * math.exp(log_ratio)
    sx = sy * math.exp(log_aspect)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    cov = rot @ np.diag([sx * sx, sy * sy]) @ rot.T
    mean = np.random.default_rng(seed).normal(size=(60, 2)) * (radius + 3 * sx)
    ref = p_disc(mean, np.broadcast_to(cov, (60, 2, 2)), np.full(60, radius))
    got = cq.p_disc_fixed(mean, cov, radius)
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-10)


def test_householder_maps_first_coordinates_onto_the_basis() -> None:
    rng = np.random.default_rng(3)
    basis, _ = np.linalg.qr(rng.normal(size=(9, 3)))
    q = np.eye(9)
    for w in cq._householders(basis):  # Q = H_1 H_2 H_3
        q = q @ (np.eye(9) - 2 * np.outer(w, w))
    np.testing.assert_allclose(q.T @ q, np.eye(9), atol=1e-14)
    np.testing.assert_allclose(np.abs(np.sum(q[:, :3] * basis, axis=0)), 1.0, atol=1e-14)


# --------------------------------------------------------------------------- exact references


@pytest.mark.parametrize(
    ("control_variate", "per_state"), [(True, True), (False, True), (True, False), (False, False)]
)
def test_linear_model_matches_the_exact_disc_integral(
    control_variate: bool, per_state: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With the control variate a linear model's estimate is the exact integral up to
    the fast rule's 1e-10; without it, the plain conditional RQMC within 5 SE; with
    per-state simulations (short horizons) or the paths' own states (long ones)."""
    monkeypatch.setattr(cq, "_CV", control_variate)
    if not per_state:
        monkeypatch.setattr(cq, "_PER_STATE_MAX_STEPS", 0)
    model, unc, controls = _point_robot()
    obstacle = Obstacle("o", Circle(0.25), np.array([0.7, 0.35]), np.diag([0.03, 0.02]))
    exact = _exact_disc(model, unc, controls, 0.2, obstacle)
    res = cq.conditional_qmc(
        model, unc, Circle(0.2), controls, [obstacle], [], samples=2048, seed=5
    )
    est = res.obstacles[0]
    assert est.value.shape == (7,) and est.ci95.shape == (7, 2) and est.samples == 2048
    assert np.all(exact > 1e-4)
    # Within 5 standard errors, which are 10x below plain sampling's at equal samples.
    assert np.all(np.abs(est.value - exact) <= 5 * _se(est) + 1e-10)
    assert np.all(_se(est) <= 0.1 * np.sqrt(exact * (1 - exact) / est.samples))
    assert "exact Gaussian integral" in est.method and "Student t" in est.method


def test_polygon_robot_without_heading_matches_the_exact_polygon_integral(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(cq, "_CV", False)  # with it, a linear model's answer is exact
    model, unc, controls = _point_robot()
    robot, obs_shape = rectangle(0.4, 0.2), rectangle(0.3, 0.3, 0.4)
    obstacle = Obstacle("o", obs_shape, np.array([0.8, 0.25]), np.diag([0.02, 0.03]))
    belief = propagate(model, unc, controls)
    region = minkowski_sum(obs_shape.vertices, -robot.vertices)
    exact = p_convex_polygon(
        belief.position_mean - obstacle.mean, belief.position_cov + obstacle.cov, region
    )
    est = cq.conditional_qmc(
        model, unc, robot, controls, [obstacle], [], samples=1024, seed=2
    ).obstacles[0]
    assert np.all(np.abs(est.value - exact) <= 5 * _se(est) + 1e-15)
    assert np.all(_se(est) <= 0.1 * np.sqrt(exact * (1 - exact) / est.samples))


def test_moving_obstacle_matches_its_per_state_gaussian(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cq, "_CV", False)
    model, unc, controls = _point_robot()
    motion = constant_velocity(
        np.diag([0.02, 0.02]), [-0.5, 0.2], np.diag([0.02, 0.01]), None, np.diag([1e-3, 1e-3])
    )
    obstacle = Obstacle("m", Circle(0.2), np.array([1.4, 0.0]), np.diag([0.02, 0.02]), motion)
    exact = _exact_disc(model, unc, controls, 0.2, obstacle)
    est = cq.conditional_qmc(
        model, unc, Circle(0.2), controls, [obstacle], [], samples=1024, seed=4
    ).obstacles[0]
    assert np.all(np.abs(est.value - exact) <= 5 * _se(est) + 1e-15)


def test_inner_rule_lies_within_the_rounded_polygon_bounds() -> None:
    """A circle robot and a polygon obstacle: the per-state inner rule (no exact integral
    at a pose) lies between the exact lower and upper integrals, within its error."""
    model, unc, controls = _point_robot()
    obs_shape = rectangle(0.4, 0.2, 0.3)
    obstacle = Obstacle("p", obs_shape, np.array([0.8, 0.3]), np.diag([0.02, 0.02]))
    belief = propagate(model, unc, controls)
    lower, upper = p_rounded_polygon_bounds(
        belief.position_mean - obstacle.mean,
        belief.position_cov + obstacle.cov,
        obs_shape.vertices,
        0.15,
    )
    est = cq.conditional_qmc(
        model, unc, Circle(0.15), controls, [obstacle], [], samples=1024, seed=9
    ).obstacles[0]
    assert np.all(est.value >= lower - 5 * _se(est) - 1e-15)
    assert np.all(est.value <= upper + 5 * _se(est) + 1e-15)
    assert "fraction of 16 obstacle centres" in est.method


# --------------------------------------------------------------------------- plain Monte Carlo


def _unicycle_scene():
    model = Unicycle(dt=0.1)
    unc = uncertainty(
        3,
        2,
        cov0=np.diag([0.005, 0.005, 0.002]),
        process_noise=np.diag([1e-4, 1e-4, 2e-4]),
        control_noise=np.diag([0.01, 0.05]),
        parameter_mean=np.ones(2),
        parameter_cov=np.diag([0.002, 0.0]),
    )
    controls = np.column_stack([np.ones(10), np.linspace(0.5, -0.5, 10)])
    obstacles = [
        Obstacle("a", Circle(0.2), np.array([0.6, 0.42]), np.diag([0.02, 0.01])),
        Obstacle("b", Circle(0.1), np.array([0.9, -0.25]), np.diag([0.01, 0.02])),
    ]
    cells = np.zeros((6, 6))
    cells[2:4, 4] = 0.3
    cells[1, 5] = 0.6
    grid = grid_mod.OccupancyGrid(np.array([0.0, -0.6]), 0.2, 6, 6, cells.ravel())
    return model, unc, controls, obstacles, grid


def _plain(model, unc, shape, controls, obstacles, grid, n, seed):
    """Brute force: whole trajectories, each centre and each cell drawn once per
    trajectory. Returns per-object hit fractions (K, T+1) and the trajectory's."""
    rng = np.random.default_rng(seed)
    states, _ = sample_trajectories(model, unc, controls, n, rng)
    poses = np.concatenate([states[:, :, :2], states[:, :, 2:3]], axis=2)
    robot = PosedRobot(shape, poses)
    per, union = [], np.zeros(poses.shape[:2], dtype=bool)
    for o in obstacles:
        centre = o.mean + rng.standard_normal((n, 2)) @ covariance_factor(o.cov).T
        hits = sampled_collisions(robot, o.shape, centre)
        per.append(hits.mean(axis=0))
        union |= hits
    occupied = rng.random((n, grid.n_cells)) < grid.probabilities.ravel()
    cells = grid_mod.overlapped_cells(grid, shape, poses.reshape(-1, 3)).reshape(n, -1)
    taken = np.where(cells >= 0, np.take_along_axis(occupied, np.maximum(cells, 0), 1), False)
    grid_hits = taken.reshape(n, poses.shape[1], -1).any(axis=2)
    per.append(grid_hits.mean(axis=0))
    union |= grid_hits
    return np.array(per), float(union.any(axis=1).mean())


def test_unicycle_matches_long_plain_monte_carlo() -> None:
    model, unc, controls, obstacles, grid = _unicycle_scene()
    shape = Circle(0.15)
    n = 60_000
    per, trajectory = _plain(model, unc, shape, controls, obstacles, grid, n, seed=11)
    res = cq.conditional_qmc(
        model, unc, shape, controls, obstacles, [("g", grid)], samples=2048, seed=1
    )
    found = [*res.obstacles, *res.grids]
    assert max(float(e.value.max()) for e in found) > 0.01  # not a vacuous comparison
    for est, ref in zip(found, per, strict=True):
        se_ref = np.sqrt(np.maximum(ref, 1.0 / n) * (1 - ref) / n)
        assert np.all(np.abs(est.value - ref) <= 5 * np.hypot(_se(est), se_ref))
    se_ref = math.sqrt(trajectory * (1 - trajectory) / n)
    traj = res.trajectory
    assert traj.value.shape == () and traj.ci95.shape == (2,)
    assert 0.05 < trajectory < 0.95
    assert abs(float(traj.value) - trajectory) <= 5 * math.hypot(float(_se(traj)), se_ref)


def test_unicycle_polygon_robot_turns_with_its_heading() -> None:
    """A turning rectangle robot (inner rule per state and for the trajectory)."""
    model, unc, controls, obstacles, grid = _unicycle_scene()
    shape = rectangle(0.4, 0.2)
    n = 40_000
    per, trajectory = _plain(model, unc, shape, controls, obstacles[:1], grid, n, seed=12)
    res = cq.conditional_qmc(
        model, unc, shape, controls, obstacles[:1], [("g", grid)], samples=1024, seed=3
    )
    for est, ref in zip([*res.obstacles, *res.grids], per, strict=True):
        se_ref = np.sqrt(np.maximum(ref, 1.0 / n) * (1 - ref) / n)
        assert np.all(np.abs(est.value - ref) <= 5 * np.hypot(_se(est), se_ref))
    se_ref = math.sqrt(trajectory * (1 - trajectory) / n)
    assert abs(float(res.trajectory.value) - trajectory) <= 5 * math.hypot(
        float(_se(res.trajectory)), se_ref
    )


def test_moving_obstacle_trajectory_matches_plain_monte_carlo() -> None:
    """A walking obstacle (inner rule of dimension 2 + 2 + 2T) over the whole path."""
    model, unc, controls = _point_robot(steps=5)
    motion = constant_velocity(
        np.diag([0.02, 0.02]), [-0.6, 0.1], np.diag([0.02, 0.01]), None, np.diag([2e-3, 1e-3])
    )
    obstacle = Obstacle("m", Circle(0.25), np.array([1.3, 0.1]), np.diag([0.02, 0.02]), motion)
    n = 100_000
    rng = np.random.default_rng(21)
    states, _ = sample_trajectories(model, unc, controls, n, rng)
    normals = MotionNormals(
        rng.standard_normal((n, 2)), rng.standard_normal((n, 2)), rng.standard_normal((5, n, 2))
    )
    centres = sample_centres(obstacle.mean, obstacle.cov, motion, 5, model.dt, normals)
    hit = np.linalg.norm(states[:, :, :2] - centres, axis=2) <= 0.45
    truth = float(hit.any(axis=1).mean())
    res = cq.conditional_qmc(
        model, unc, Circle(0.2), controls, [obstacle], [], samples=1024, seed=6
    )
    se_ref = math.sqrt(truth * (1 - truth) / n)
    assert 0.05 < truth < 0.95
    assert abs(float(res.trajectory.value) - truth) <= 5 * math.hypot(
        float(_se(res.trajectory)), se_ref
    )


def test_control_variates_agree_with_the_plain_conditional_estimate(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """On the unicycle (nonlinear), with and without the control variates (per state and
    trajectory): the same values within their errors, the controlled ones tighter."""
    model, unc, controls, obstacles, _ = _unicycle_scene()

    def run(seed: int) -> cq.EstimatorResult:
        return cq.conditional_qmc(
            model, unc, Circle(0.15), controls, obstacles[:1], [], samples=1024, seed=seed
        )

    with_cv = run(4)
    monkeypatch.setattr(cq, "_CV", False)
    without = run(5)
    a, b = with_cv.obstacles[0], without.obstacles[0]
    assert np.all(np.abs(a.value - b.value) <= 5 * np.hypot(_se(a), _se(b)))
    live = b.value > 1e-4
    assert np.median(_se(a)[live] / _se(b)[live]) < 0.5
    ta, tb = with_cv.trajectory, without.trajectory
    assert abs(float(ta.value - tb.value)) <= 5 * math.hypot(float(_se(ta)), float(_se(tb)))
    assert float(_se(ta)) < float(_se(tb))


def test_swept_union_rule_against_brute_force_centres() -> None:
    """A noise-free robot: the trajectory value is P(c in the union of the path's
    discs) alone. Against 2,000,000 centre draws, and for a robot that does not move
    (every disc the same) against the exact disc integral."""
    model = Unicycle(dt=0.1)
    unc = uncertainty(3, 2, parameter_mean=np.ones(2), parameter_cov=np.zeros((2, 2)))
    controls = np.column_stack([np.ones(12), np.linspace(1.0, -1.0, 12)])
    obstacle = Obstacle(
        "a", Circle(0.2), np.array([0.7, 0.45]), np.array([[0.03, 0.01], [0.01, 0.02]])
    )
    res = cq.conditional_qmc(model, unc, Circle(0.1), controls, [obstacle], [], samples=64, seed=2)
    path, _ = sample_trajectories(model, unc, controls, 1, np.random.default_rng(0))
    n = 2_000_000
    centres = (
        obstacle.mean
        + np.random.default_rng(1).standard_normal((n, 2)) @ covariance_factor(obstacle.cov).T
    )
    hit = np.zeros(n, dtype=bool)
    for p in path[0, :, :2]:
        hit |= np.sum((centres - p) ** 2, axis=1) <= 0.3**2
    truth, se = hit.mean(), math.sqrt(hit.mean() * (1 - hit.mean()) / n)
    assert 0.01 < truth < 0.9
    assert abs(float(res.trajectory.value) - truth) <= 5 * math.hypot(
        se, float(_se(res.trajectory))
    )
    assert float(_se(res.trajectory)) < 1e-3 * truth
    still = cq.conditional_qmc(
        model, unc, Circle(0.1), np.zeros((5, 2)), [obstacle], [], samples=64, seed=2
    ).trajectory
    exact = p_disc([-obstacle.mean], [obstacle.cov], [0.3])[0]
    assert abs(float(still.value) - exact) <= 5 * float(_se(still)) + 1e-12
    assert float(_se(still)) < 1e-3 * exact


# --------------------------------------------------------------------------- coverage


COVERAGE_SEEDS = 60
#: With true coverage 95%, covers ~ Binomial(60, 0.95): P(covers <= 51) = 0.016, so a
#: threshold of 52 (87%) rarely fails a correct interval, while one covering only 80%
#: passes with probability P(Bin(60, 0.8) >= 52) = 0.13 (per state; several are checked).
COVERAGE_MIN = 52


def test_interval_covers_the_exact_value_at_its_nominal_rate(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Without the control variate (with it a linear model's value is exact and the
    interval only measures rounding)."""
    monkeypatch.setattr(cq, "_CV", False)
    model, unc, controls = _point_robot(steps=4)
    obstacle = Obstacle("o", Circle(0.25), np.array([0.5, 0.3]), np.diag([0.03, 0.02]))
    exact = _exact_disc(model, unc, controls, 0.2, obstacle)
    covers = np.zeros(exact.shape[0], dtype=int)
    for seed in range(COVERAGE_SEEDS):
        est = cq.conditional_qmc(
            model, unc, Circle(0.2), controls, [obstacle], [], samples=256, seed=1000 + seed
        ).obstacles[0]
        covers += (est.ci95[:, 0] <= exact) & (exact <= est.ci95[:, 1])
    assert np.all(covers[1:] >= COVERAGE_MIN), covers


def test_coverage_threshold_is_what_the_comment_says() -> None:
    assert stats.binom.cdf(COVERAGE_MIN - 1, COVERAGE_SEEDS, 0.95) < 0.02
    assert stats.binom.sf(COVERAGE_MIN - 1, COVERAGE_SEEDS, 0.8) < 0.15


# --------------------------------------------------------------------------- streams, errors


def test_adding_an_object_leaves_the_others_estimates_unchanged() -> None:
    model, unc, controls, obstacles, grid = _unicycle_scene()
    shape = Circle(0.15)
    one = cq.conditional_qmc(model, unc, shape, controls, obstacles[:1], [], samples=64, seed=8)
    two = cq.conditional_qmc(
        model, unc, shape, controls, obstacles, [("g", grid)], samples=64, seed=8
    )
    again = cq.conditional_qmc(
        model, unc, shape, controls, obstacles, [("g", grid)], samples=64, seed=8
    )
    np.testing.assert_array_equal(one.obstacles[0].value, two.obstacles[0].value)
    np.testing.assert_array_equal(two.trajectory.value, again.trajectory.value)
    assert float(two.trajectory.value) >= float(one.trajectory.value)


def test_rejects_bad_input() -> None:
    model, unc, controls = _point_robot()
    with pytest.raises(InvalidInputError, match="samples"):
        cq.conditional_qmc(model, unc, Circle(0.2), controls, [], [], samples=3, seed=0)
    with pytest.raises(InvalidInputError, match="controls"):
        cq.conditional_qmc(model, unc, Circle(0.2), controls[:, :1], [], [], samples=64, seed=0)
    with pytest.raises(InvalidInputError, match="power of two"):
        cq.conditional_qmc(
            model, unc, Circle(0.2), controls, [], [], samples=64, seed=0, inner_points=12
        )
