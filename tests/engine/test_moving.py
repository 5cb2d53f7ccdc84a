"""Moving obstacles (engine/moving.py) against independent references.

Closed forms are checked against brute-force samples drawn here with plain numpy
(``Generator.multivariate_normal`` and a loop over steps), never through the module's
own factorisations; tolerances are 4 standard errors of the sample statistic.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from occrisk_service.engine import risk
from occrisk_service.engine.cost import MOVING_UNITS, work_estimate
from occrisk_service.engine.disc import p_disc
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.gaussian import covariance_factor
from occrisk_service.engine.geometry import (
    PosedRobot,
    sampled_collisions_counted,
    sampled_collisions_fcl,
)
from occrisk_service.engine.motion import PointModel
from occrisk_service.engine.moving import (
    Motion,
    MotionNormals,
    centre_moments,
    check_horizon,
    constant_velocity,
    needs_normals,
    sample_centres,
    track,
    velocity_heading,
)
from occrisk_service.engine.obstacles import Obstacle
from occrisk_service.engine.shapes import Circle, Shape, polygon_shape, rectangle

from ..conftest import uncertainty

SC = np.array([[0.04, 0.01], [0.01, 0.09]])
VBAR = np.array([0.5, 1.2])
SV = np.array([[0.04, -0.01], [-0.01, 0.02]])
# Deliberately not symmetric: the marginals see only Scv + Scv^T, the cross-covariances
# Cov(c_0, c_t) see Scv itself.
SCV = np.array([[0.01, 0.0], [0.012, 0.008]])
Q = np.array([[1e-3, 2e-4], [2e-4, 4e-3]])
DT = 0.2
T = 10


def _normals(rng: np.random.Generator, n: int, steps: int) -> MotionNormals:
    return MotionNormals(
        rng.standard_normal((n, 2)),
        rng.standard_normal((n, 2)),
        rng.standard_normal((steps, n, 2)),
    )


def _assert_moments(samples: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> None:
    """Per-state sample mean and covariance of ``samples`` (N, T+1, 2) within 4 SE of
    ``mean`` (T+1, 2) and ``cov`` (T+1, 2, 2) (Gaussian SEs: var/N and
    (C_ii C_jj + C_ij^2)/N)."""
    n = samples.shape[0]
    m = samples.mean(axis=0)
    d = samples - m
    c = np.einsum("nti,ntj->tij", d, d) / (n - 1)
    var = np.diagonal(cov, axis1=1, axis2=2)
    assert np.all(np.abs(m - mean) <= 4 * np.sqrt(var / n) + 1e-12)
    se = np.sqrt((var[:, :, None] * var[:, None, :] + cov**2) / n)
    assert np.all(np.abs(c - cov) <= 4 * se + 1e-12)


def _brute_force_cv(rng: np.random.Generator, n: int) -> np.ndarray:
    """c_t by the definition: (c_0, v) from the joint Gaussian, then a loop over steps."""
    joint = np.block([[SC, SCV], [SCV.T, SV]])
    cv = rng.multivariate_normal(np.r_[1.0, -2.0, VBAR], joint, size=n)
    c, v = cv[:, :2].copy(), cv[:, 2:]
    out = [c.copy()]
    for _ in range(T):
        c = c + DT * v + rng.multivariate_normal(np.zeros(2), Q, size=n)
        out.append(c.copy())
    return np.stack(out, axis=1)


def test_constant_velocity_moments_are_exact_per_state() -> None:
    motion = constant_velocity(SC, VBAR, SV, SCV, Q)
    mean, cov = centre_moments(np.array([1.0, -2.0]), SC, motion, T, DT)
    assert mean.shape == (T + 1, 2) and cov.shape == (T + 1, 2, 2)
    # The closed form is what the brute-force definition samples ...
    _assert_moments(_brute_force_cv(np.random.default_rng(1), 40_000), mean, cov)
    # ... and what the module's sampler draws.
    n = 40_000
    samples = sample_centres(
        np.array([1.0, -2.0]), SC, motion, T, DT, _normals(np.random.default_rng(2), n, T)
    )
    _assert_moments(samples, mean, cov)


def test_constant_velocity_keeps_the_position_velocity_cross_covariance() -> None:
    # Cov(c_0, c_t) = Sigma_c + t dt Sigma_cv: the sampler's joint (c_0, v) is right,
    # not only its symmetrised part.
    motion = constant_velocity(SC, VBAR, SV, SCV, Q)
    n = 60_000
    samples = sample_centres(
        np.zeros(2), SC, motion, T, DT, _normals(np.random.default_rng(3), n, T)
    )
    _, cov = centre_moments(np.zeros(2), SC, motion, T, DT)
    d = samples - samples.mean(axis=0)
    for t in (1, 5, T):
        cross = d[:, 0].T @ d[:, t] / (n - 1)
        expected = SC + t * DT * SCV
        var0, vart = np.diag(cov[0]), np.diag(cov[t])
        se = np.sqrt((var0[:, None] * vart[None, :] + expected**2) / n)
        assert np.all(np.abs(cross - expected) <= 4 * se)
        # The transposed Scv is far off: the test can tell them apart.
        assert np.any(np.abs(cross - (SC + t * DT * SCV.T)) > 8 * se)


def _rotation(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _track_cov(steps: int) -> np.ndarray:
    """Covariances that grow and turn along the track (m^2)."""
    out = []
    for t in range(steps + 1):
        r = _rotation(0.15 * t)
        out.append(r @ np.diag([0.02 + 0.01 * t, 0.005 + 0.002 * t]) @ r.T)
    return np.array(out)


@pytest.mark.parametrize("independent", [False, True])
def test_track_marginals_and_joint_model(independent: bool) -> None:
    steps = 8
    mean = np.column_stack([np.linspace(2, 6, steps + 1), np.linspace(-1, 1, steps + 1)])
    cov = _track_cov(steps)
    motion = track(mean.tolist(), cov.tolist(), independent=independent)
    assert needs_normals(motion) == (False, independent)
    m, c = centre_moments(np.zeros(2), np.zeros((2, 2)), motion, steps, 0.5)
    np.testing.assert_array_equal(m, mean)
    np.testing.assert_allclose(c, cov, rtol=0, atol=1e-15)
    n = 40_000
    samples = sample_centres(
        np.zeros(2), np.zeros((2, 2)), motion, steps, 0.5,
        _normals(np.random.default_rng(4), n, steps),
    )  # fmt: skip
    _assert_moments(samples, mean, cov)
    d = samples - samples.mean(axis=0)
    for s, t in ((0, 1), (2, 7)):
        cross = d[:, s].T @ d[:, t] / (n - 1)
        # Independent reference of the documented joint model: scipy's sqrtm.
        expected = (
            np.zeros((2, 2))
            if independent
            else np.real(scipy.linalg.sqrtm(cov[s]) @ scipy.linalg.sqrtm(cov[t]))
        )
        vs, vt = np.diag(cov[s]), np.diag(cov[t])
        se = np.sqrt((vs[:, None] * vt[None, :] + expected**2) / n)
        assert np.all(np.abs(cross - expected) <= 4 * se)


def test_track_correlation_persists_for_a_singular_state() -> None:
    # A state with a rank-1 (or zero) covariance is normal input: its root is singular.
    cov = np.array([np.diag([0.04, 0.0]), np.zeros((2, 2)), np.diag([0.09, 0.0])])
    motion = track(np.zeros((3, 2)), cov)
    z = np.array([[1.0, 5.0], [-2.0, 0.0]])
    samples = sample_centres(np.zeros(2), np.zeros((2, 2)), motion, 2, 1.0, MotionNormals(z))
    np.testing.assert_allclose(samples[:, 0], [[0.2, 0.0], [-0.4, 0.0]], atol=1e-15)
    np.testing.assert_allclose(samples[:, 1], 0.0, atol=1e-15)
    np.testing.assert_allclose(samples[:, 2], [[0.3, 0.0], [-0.6, 0.0]], atol=1e-15)


# A robot crossing the path of a walking person whose speed is uncertain.
ROBOT_RADIUS = 0.3
PERSON_RADIUS = 0.3
PERSON_START = np.array([4.0, -3.0])
PERSON_COV = 0.01 * np.eye(2)
PERSON_VELOCITY = np.array([0.0, 1.0])
PERSON_VELOCITY_COV = np.diag([0.01, 0.09])
CROSS_DT = 0.25
CROSS_T = 24
ROBOT_COV = np.diag([0.02, 0.02])


def _robot_positions(rng: np.random.Generator, n: int) -> np.ndarray:
    """(N, T+1, 2): 1 m/s along x from the origin with an initial offset drawn once."""
    t = CROSS_DT * np.arange(CROSS_T + 1)
    nominal = np.column_stack([t, np.zeros_like(t)])
    return nominal + rng.multivariate_normal(np.zeros(2), ROBOT_COV, size=n)[:, None, :]


def _hits(robot: np.ndarray, centres: np.ndarray) -> np.ndarray:
    d = robot - centres
    return np.einsum("nti,nti->nt", d, d) <= (ROBOT_RADIUS + PERSON_RADIUS) ** 2


def _brute_force_person(rng: np.random.Generator, n: int, *, redraw: bool) -> np.ndarray:
    """Person centres (N, T+1, 2) by a loop over states: the velocity drawn once per
    trajectory, or (``redraw``) anew at every state, c_t = c_0 + t dt v_t, which has the
    same per-state marginals."""
    c0 = rng.multivariate_normal(PERSON_START, PERSON_COV, size=n)
    v = rng.multivariate_normal(PERSON_VELOCITY, PERSON_VELOCITY_COV, size=n)
    out = np.empty((n, CROSS_T + 1, 2))
    for t in range(CROSS_T + 1):
        if redraw:
            v = rng.multivariate_normal(PERSON_VELOCITY, PERSON_VELOCITY_COV, size=n)
        out[:, t] = c0 + t * CROSS_DT * v
    return out


def _se(p1: float, n1: int, p2: float, n2: int) -> float:
    return float(np.sqrt(p1 * (1 - p1) / n1 + p2 * (1 - p2) / n2))


def test_crossing_pedestrian_velocity_drawn_once_per_trajectory() -> None:
    motion = constant_velocity(PERSON_COV, PERSON_VELOCITY, PERSON_VELOCITY_COV)
    n = 40_000
    rng = np.random.default_rng(5)
    robot = _robot_positions(rng, n)
    centres = sample_centres(
        PERSON_START, PERSON_COV, motion, CROSS_T, CROSS_DT, _normals(rng, n, CROSS_T)
    )
    hits = _hits(robot, centres)
    p_engine, per_state = float(hits.any(axis=1).mean()), hits.mean(axis=0)

    ref_rng = np.random.default_rng(6)
    once = _hits(_robot_positions(ref_rng, n), _brute_force_person(ref_rng, n, redraw=False))
    redrawn = _hits(_robot_positions(ref_rng, n), _brute_force_person(ref_rng, n, redraw=True))
    p_once, p_redrawn = float(once.any(axis=1).mean()), float(redrawn.any(axis=1).mean())

    assert 0.05 < p_engine < 0.95  # a scenario where the difference can show
    assert abs(p_engine - p_once) <= 4 * _se(p_engine, n, p_once, n)
    # Re-rolling the velocity every step: same per-state marginals ...
    for reference in (once, redrawn):
        q = reference.mean(axis=0)
        se = np.sqrt(per_state * (1 - per_state) / n + q * (1 - q) / n)
        assert np.all(np.abs(per_state - q) <= 4 * se + 1e-12)
    # ... but a clearly different trajectory probability.
    assert abs(p_redrawn - p_once) > 10 * _se(p_redrawn, n, p_once, n)

    # The exact per-state probability (disc integral of the relative Gaussian) agrees.
    mean, cov = centre_moments(PERSON_START, PERSON_COV, motion, CROSS_T, CROSS_DT)
    t = CROSS_DT * np.arange(CROSS_T + 1)
    robot_mean = np.column_stack([t, np.zeros_like(t)])
    exact = p_disc(robot_mean - mean, ROBOT_COV + cov, ROBOT_RADIUS + PERSON_RADIUS)
    se = np.sqrt(exact * (1 - exact) / n)
    assert np.max(exact) > 0.05
    assert np.all(np.abs(per_state - exact) <= 4 * se + 1e-12)


def test_static_and_still_motion_sample_the_static_centre_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    normals = _normals(rng, 300, 6)
    mean = np.array([3.0, -1.0])
    static = mean + normals.centre @ covariance_factor(SC).T  # the static obstacle's draw
    for motion in (None, constant_velocity(SC, [0.0, 0.0])):
        centres = sample_centres(mean, SC, motion, 6, 0.1, normals)
        assert centres.shape == (300, 7, 2)
        for t in range(7):
            np.testing.assert_array_equal(centres[:, t], static)
        m, c = centre_moments(mean, SC, motion, 6, 0.1)
        np.testing.assert_array_equal(m, np.broadcast_to(mean, (7, 2)))
        np.testing.assert_array_equal(c, np.broadcast_to(SC, (7, 2, 2)))
    # A moving obstacle's c_0 is that same draw.
    moving = sample_centres(mean, SC, constant_velocity(SC, VBAR, SV, SCV, Q), 6, 0.1, normals)
    np.testing.assert_array_equal(moving[:, 0], static)


def test_normals_needed() -> None:
    assert needs_normals(constant_velocity(SC, VBAR)) == (False, False)
    assert needs_normals(constant_velocity(SC, VBAR, SV)) == (True, False)
    assert needs_normals(constant_velocity(SC, VBAR, process_noise=Q)) == (False, True)
    with pytest.raises(ValueError, match=r"normals\.velocity must have shape \(2, 2\)"):
        sample_centres(
            np.zeros(2), SC, constant_velocity(SC, VBAR, SV), 3, 0.1,
            MotionNormals(np.zeros((2, 2))),
        )  # fmt: skip
    with pytest.raises(ValueError, match=r"normals\.steps must have shape \(3, 2, 2\)"):
        sample_centres(
            np.zeros(2), SC, constant_velocity(SC, VBAR, process_noise=Q), 3, 0.1,
            MotionNormals(np.zeros((2, 2)), steps=np.zeros((2, 2, 2))),
        )  # fmt: skip


def test_velocity_heading() -> None:
    assert velocity_heading(constant_velocity(SC, [0.0, 2.0])) == pytest.approx(np.pi / 2)
    assert velocity_heading(constant_velocity(SC, [-1.0, 0.0])) == pytest.approx(np.pi)
    with pytest.raises(InvalidInputError, match="non-zero mean velocity") as err:
        velocity_heading(constant_velocity(SC, [0.0, 0.0]))
    assert err.value.loc == ("motion", "heading")


NOT_PSD = [[0.01, 0.0], [0.0, -0.01]]


@pytest.mark.parametrize(
    ("kwargs", "loc", "match"),
    [
        ({"velocity_mean": [1.0]}, ("velocity", "mean"), "2 finite numbers"),
        ({"velocity_mean": [1.0, np.nan]}, ("velocity", "mean"), "2 finite numbers"),
        ({"velocity_cov": NOT_PSD}, ("velocity", "cov"), "positive semi-definite"),
        ({"velocity_cov": [[1.0, 0.5], [0.0, 1.0]]}, ("velocity", "cov"), "symmetric"),
        ({"process_noise": NOT_PSD}, ("process_noise",), "positive semi-definite"),
        ({"process_noise": [[1.0]]}, ("process_noise",), r"shape \(2, 2\)"),
        ({"position_velocity_cov": [[1.0]]}, ("position_velocity_cov",), r"shape \(2, 2\)"),
        # Each block is PSD, the joint is not: |Scv| exceeds sqrt(Sc Sv).
        (
            {"velocity_cov": SV, "position_velocity_cov": [[0.1, 0.0], [0.0, 0.0]]},
            ("position_velocity_cov",),
            "joint covariance .* positive semi-definite",
        ),
        # A velocity correlated with a centre that is known exactly is no valid joint.
        (
            {"velocity_cov": SV, "position_velocity_cov": [[0.01, 0.0], [0.0, 0.0]], "sc": 0},
            ("position_velocity_cov",),
            "positive semi-definite",
        ),
    ],
)
def test_constant_velocity_rejects_bad_input(kwargs: dict, loc: tuple, match: str) -> None:
    args = {"velocity_mean": VBAR, **kwargs}
    sc = SC * args.pop("sc", 1)
    with pytest.raises(InvalidInputError, match=match) as err:
        constant_velocity(sc, loc=("obstacles", 2, "motion"), **args)
    assert err.value.loc == ("obstacles", 2, "motion", *loc)


def test_track_rejects_bad_input() -> None:
    cov = _track_cov(3)
    mean = np.zeros((4, 2))
    with pytest.raises(InvalidInputError, match="positive semi-definite") as err:
        track(mean, np.concatenate([cov[:2], [NOT_PSD], cov[3:]]))
    assert err.value.loc == ("motion", "cov") and "entry 2" in err.value.message
    with pytest.raises(InvalidInputError, match=r"shape \(N, 2, 2\) = \(4, 2, 2\)") as err:
        track(mean, cov[:3])
    assert err.value.loc == ("motion", "cov")
    with pytest.raises(InvalidInputError, match=r"shape \(N, 2\)") as err:
        track(np.zeros((4, 3)), cov)
    assert err.value.loc == ("motion", "mean")
    with pytest.raises(InvalidInputError, match="got none") as err:
        track(np.zeros((0, 2)), np.zeros((0, 2, 2)))
    assert err.value.loc == ("motion", "mean")
    motion = track(mean, cov)
    check_horizon(motion, 3)
    check_horizon(None, 5)
    for steps in (2, 4):
        with pytest.raises(InvalidInputError, match=f"T\\+1 = {steps + 1} entries") as err:
            check_horizon(motion, steps, ("obstacles", 0, "motion"))
        assert err.value.loc == ("obstacles", 0, "motion", "mean")
        with pytest.raises(InvalidInputError, match="T\\+1"):
            centre_moments(np.zeros(2), np.zeros((2, 2)), motion, steps, 0.1)


@pytest.mark.parametrize(
    ("robot_shape", "obstacle_shape"),
    [
        (Circle(0.3), Circle(0.4)),
        (rectangle(0.6, 0.4), rectangle(0.8, 0.3, 0.4)),
        # Non-convex: part pairs and FCL decide the ambiguous poses.
        (Circle(0.25), polygon_shape([[0, 0], [1, 0], [1, 1], [0.6, 1], [0.6, 0.3], [0, 0.3]])),
    ],
)
def test_sampled_collisions_with_a_centre_per_state(robot_shape, obstacle_shape) -> None:
    # Per-state centres (N, T+1, 2) answer as one (N, 2) call per state would.
    rng = np.random.default_rng(8)
    n, steps = 400, 6
    poses = np.concatenate(
        [rng.uniform(-1.0, 1.5, (n, steps + 1, 2)), rng.uniform(-np.pi, np.pi, (n, steps + 1, 1))],
        axis=2,
    )
    centres = rng.uniform(-0.5, 1.0, (n, steps + 1, 2))
    moving = sampled_collisions_counted(PosedRobot(robot_shape, poses), obstacle_shape, centres)
    per_state = [
        sampled_collisions_counted(
            PosedRobot(robot_shape, poses[:, t : t + 1]), obstacle_shape, centres[:, t]
        )
        for t in range(steps + 1)
    ]
    np.testing.assert_array_equal(moving.hits, np.hstack([p.hits for p in per_state]))
    assert moving.fcl_queries == sum(p.fcl_queries for p in per_state)
    assert 0 < moving.hits.mean() < 1
    fcl = sampled_collisions_fcl(PosedRobot(robot_shape, poses), obstacle_shape, centres)
    assert np.mean(fcl != moving.hits) < 1e-3  # FCL may differ within ~1e-6 m of contact
    with pytest.raises(ValueError, match=r"\(N, T\+1, 2\) = \(400, 7, 2\)"):
        sampled_collisions_counted(PosedRobot(robot_shape, poses), obstacle_shape, centres[:, 1:])


# ----------------------------------------------------------------- end to end (assess)

ROBOT_Q = np.diag([2e-3, 2e-3])


def _point_robot(shape: Shape | None = None) -> risk.Robot:
    return risk.Robot(
        PointModel(dt=CROSS_DT),
        uncertainty(2, 2, cov0=ROBOT_COV, process_noise=ROBOT_Q),
        Circle(ROBOT_RADIUS) if shape is None else shape,
    )


CONTROLS = np.tile([1.0, 0.0], (CROSS_T, 1))  # 1 m/s along x


def _person(motion: Motion | None = None, obstacle_id: str = "person") -> Obstacle:
    if motion is None:
        motion = constant_velocity(PERSON_COV, PERSON_VELOCITY, PERSON_VELOCITY_COV)
    return Obstacle(obstacle_id, Circle(PERSON_RADIUS), PERSON_START, PERSON_COV, motion)


def _brute_force_robot(rng: np.random.Generator, n: int) -> np.ndarray:
    """The point robot by its definition, a loop over steps: (N, T+1, 2)."""
    x = rng.multivariate_normal(np.zeros(2), ROBOT_COV, size=n)
    out = [x]
    for u in CONTROLS:
        x = x + CROSS_DT * u + rng.multivariate_normal(np.zeros(2), ROBOT_Q, size=n)
        out.append(x)
    return np.stack(out, axis=1)


def _assert_within_4_se(p: float, n: int, q: float, m: int) -> None:
    assert abs(p - q) <= 4 * max(_se(p, n, q, m), 1e-12), (p, q)


def test_assess_moving_pedestrian_against_a_brute_force_reference() -> None:
    n = 20_000
    report = risk.assess(
        _point_robot(),
        CONTROLS,
        risk.World((_person(),)),
        monte_carlo=risk.MonteCarloOptions(n, 3),
    )
    ref = np.random.default_rng(9)
    hits = _hits(_brute_force_robot(ref, n), _brute_force_person(ref, n, redraw=False))
    mc = report.trajectory.monte_carlo
    assert mc is not None and 0.05 < mc < 0.95
    _assert_within_4_se(mc, n, float(hits.any(axis=1).mean()), n)
    # Per state: the relative distribution is exact, and the Monte Carlo agrees with the
    # disc integral over it within 4 SE.
    series = report.obstacles[0]
    belief = report.belief
    mean, cov = centre_moments(PERSON_START, PERSON_COV, _person().motion, CROSS_T, CROSS_DT)
    np.testing.assert_allclose(series.relative_mean, belief.position_mean - mean, atol=1e-12)
    np.testing.assert_allclose(series.relative_cov, belief.position_cov + cov, atol=1e-12)
    p = series.p_collision
    assert p.analytic_kind == "exact" and "the obstacle moves" in p.analytic_method
    assert p.monte_carlo is not None
    se = np.sqrt(p.analytic * (1 - p.analytic) / n)
    assert np.all(np.abs(p.monte_carlo - p.analytic) <= 4 * se + 1e-12)
    # The per-state union bound is a bound; here it is loose (the states are dependent).
    assert report.trajectory.upper_bound >= mc


@pytest.mark.parametrize("independent", [False, True])
def test_assess_track_against_a_brute_force_reference(independent: bool) -> None:
    # The person's constant-velocity moments as a predictor's track.
    mean, cov = centre_moments(PERSON_START, PERSON_COV, _person().motion, CROSS_T, CROSS_DT)
    motion = track(mean, cov, independent=independent)
    n = 20_000
    report = risk.assess(
        _point_robot(),
        CONTROLS,
        risk.World((_person(motion),)),
        monte_carlo=risk.MonteCarloOptions(n, 4),
    )
    ref = np.random.default_rng(10)
    robot = _brute_force_robot(ref, n)
    roots = np.array([np.real(scipy.linalg.sqrtm(c)) for c in cov])
    z = ref.standard_normal((n, 1 if not independent else CROSS_T + 1, 2))
    centres = mean + np.einsum("tij,ntj->nti", roots, np.broadcast_to(z, (n, CROSS_T + 1, 2)))
    hits = _hits(robot, centres)
    mc = report.trajectory.monte_carlo
    assert mc is not None
    _assert_within_4_se(mc, n, float(hits.any(axis=1).mean()), n)
    p = report.obstacles[0].p_collision
    assert p.monte_carlo is not None
    se = np.sqrt(p.analytic * (1 - p.analytic) / n)
    assert np.all(np.abs(p.monte_carlo - p.analytic) <= 4 * se + 1e-12)


def test_static_obstacles_are_unchanged_by_a_moving_one() -> None:
    # Streams are keyed by id: adding a moving obstacle changes no other number, and a
    # still constant-velocity obstacle samples the static centre bit for bit.
    rect = Obstacle("cart", rectangle(0.8, 0.4, 0.3), np.array([3.0, 0.4]), SC)
    options = risk.MonteCarloOptions(3000, 5)
    robot = _point_robot(rectangle(0.5, 0.4))
    alone = risk.assess(robot, CONTROLS, risk.World((rect,)), monte_carlo=options)
    both = risk.assess(robot, CONTROLS, risk.World((rect, _person())), monte_carlo=options)
    still = Obstacle("cart", rect.shape, rect.mean, rect.cov, constant_velocity(SC, [0.0, 0.0]))
    as_moving = risk.assess(robot, CONTROLS, risk.World((still,)), monte_carlo=options)
    for report in (both, as_moving):
        a, b = alone.obstacles[0].p_collision, report.obstacles[0].p_collision
        assert a.monte_carlo is not None and b.monte_carlo is not None
        np.testing.assert_array_equal(a.monte_carlo, b.monte_carlo)
        np.testing.assert_array_equal(a.analytic, b.analytic)
        np.testing.assert_array_equal(
            alone.obstacles[0].relative_cov, report.obstacles[0].relative_cov
        )
    hit = alone.obstacles[0].p_collision.monte_carlo
    assert hit is not None and hit.max() > 0  # the cart is in the way: a test with teeth
    assert both.trajectory.monte_carlo is not None and alone.trajectory.monte_carlo is not None
    assert both.trajectory.monte_carlo > alone.trajectory.monte_carlo


def test_batch_with_a_moving_obstacle_matches_single_runs() -> None:
    world = risk.World((_person(),))
    options = risk.MonteCarloOptions(1000, 6)
    slow = risk.Robot(PointModel(dt=0.5), _point_robot().uncertainty, Circle(ROBOT_RADIUS))
    candidates = [
        risk.Candidate(_point_robot(), CONTROLS),
        risk.Candidate(_point_robot(), 0.5 * CONTROLS),
        risk.Candidate(slow, CONTROLS),  # another dt: the person's centres differ
    ]
    batch = risk.assess_batch(candidates, world, monte_carlo=options)
    for c, report in zip(candidates, batch, strict=True):
        single = risk.assess(c.robot, c.controls, world, monte_carlo=options)
        assert report.trajectory.monte_carlo == single.trajectory.monte_carlo
        np.testing.assert_array_equal(
            report.obstacles[0].p_collision.monte_carlo, single.obstacles[0].p_collision.monte_carlo
        )


def test_assess_refuses_a_track_of_the_wrong_length() -> None:
    motion = track(np.zeros((CROSS_T, 2)), np.zeros((CROSS_T, 2, 2)))
    world = risk.World((_person(), _person(motion, "predicted")))
    with pytest.raises(InvalidInputError, match=f"T\\+1 = {CROSS_T + 1} entries") as err:
        risk.assess(_point_robot(), CONTROLS, world)
    assert err.value.loc == ("obstacles", 1, "motion", "mean")
    candidates = [
        risk.Candidate(_point_robot(), CONTROLS[:-1]),
        risk.Candidate(_point_robot(), CONTROLS),
    ]
    with pytest.raises(InvalidInputError) as err:
        risk.assess_batch(candidates, world)
    assert err.value.loc == ("candidates", 1, "obstacles", 1, "motion", "mean")


def test_the_cost_model_charges_a_moving_obstacle_per_sample_state() -> None:
    kwargs = dict(steps=24, state_dim=2, samples=1000, obstacles=[Circle(0.3)] * 2, grids=[])
    static = work_estimate(Circle(0.3), **kwargs)
    moving = work_estimate(Circle(0.3), moving_obstacles=1, **kwargs)
    extra = moving.terms["collision_tests"] - static.terms["collision_tests"]
    assert extra == 1000 * 25 * MOVING_UNITS
    assert {k: v for k, v in moving.terms.items() if k != "collision_tests"} == {
        k: v for k, v in static.terms.items() if k != "collision_tests"
    }
