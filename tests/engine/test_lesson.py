"""The lesson's lab and problems 1, 2, 4 and 5, against independent references."""

from __future__ import annotations

import numpy as np

from occrisk_service.engine.motion import LinearModel, PointModel
from occrisk_service.engine.obstacles import Obstacle, relative_position
from occrisk_service.engine.propagation import propagate
from occrisk_service.engine.sampling import sample_moments, sample_trajectories
from occrisk_service.engine.sensors import RangeBearingSensor, range_bearing
from occrisk_service.engine.shapes import Circle

from ..conftest import LAB_DT, LAB_Q, LAB_STEPS, LAB_U, assert_within_se, uncertainty


def lesson_f(x, u):
    """The lesson's f (section 7.1), written again here, vectorized over particles."""
    px, py, phi = x[:, 0], x[:, 1], x[:, 2]
    v, omega = u
    return np.column_stack(
        [px + v * np.cos(phi) * LAB_DT, py + v * np.sin(phi) * LAB_DT, phi + omega * LAB_DT]
    )


def lesson_particles(n: int, seed: int) -> np.ndarray:
    """The lesson's particle model: x0 = 0, x <- f(x, u) + w, w ~ N(0, Q), 20 steps."""
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 3))
    for _ in range(LAB_STEPS):
        x = lesson_f(x, LAB_U) + rng.multivariate_normal(np.zeros(3), LAB_Q, size=n)
    return x


def hand_ekf():
    """The EKF prediction of the lesson's section 7.5, written out by hand."""
    mu, sigma = np.zeros(3), np.zeros((3, 3))
    v, omega = LAB_U
    for _ in range(LAB_STEPS):
        phi = mu[2]
        f = np.array(
            [
                [1.0, 0.0, -v * np.sin(phi) * LAB_DT],
                [0.0, 1.0, v * np.cos(phi) * LAB_DT],
                [0.0, 0.0, 1.0],
            ]
        )
        mu = np.array(
            [
                mu[0] + v * np.cos(phi) * LAB_DT,
                mu[1] + v * np.sin(phi) * LAB_DT,
                phi + omega * LAB_DT,
            ]
        )
        sigma = f @ sigma @ f.T + LAB_Q
    return mu, sigma


def exact_lab_mean() -> np.ndarray:
    """Exact E[x_T] of the lab. The heading is a Gaussian random walk,
    phi_t ~ N(omega dt t, t q_phi), so E[cos phi_t] = cos(omega dt t) exp(-t q_phi / 2)."""
    t = np.arange(LAB_STEPS)
    v, omega = LAB_U
    shrink = np.exp(-0.5 * t * LAB_Q[2, 2])
    return np.array(
        [
            np.sum(v * LAB_DT * np.cos(omega * LAB_DT * t) * shrink),
            np.sum(v * LAB_DT * np.sin(omega * LAB_DT * t) * shrink),
            omega * LAB_DT * LAB_STEPS,
        ]
    )


def test_lab_analytic_equals_hand_written_ekf(lab):
    model, unc, controls = lab
    belief = propagate(model, unc, controls)
    mu, sigma = hand_ekf()
    assert belief.mean.shape == (LAB_STEPS + 1, 3)
    np.testing.assert_allclose(belief.mean[-1], mu, rtol=0, atol=1e-12)
    np.testing.assert_allclose(belief.cov[-1], sigma, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(belief.cov[0], np.zeros((3, 3)))
    assert not belief.exact


def test_lab_monte_carlo_matches_lesson_particles_and_bounds_linearization(lab):
    model, unc, controls = lab
    n = 10_000
    states, _ = sample_trajectories(model, unc, controls, n, np.random.default_rng(7))
    final = states[:, -1]
    reference = lesson_particles(200_000, seed=11)

    # Means: SE of the difference of two independent sample means.
    se_mean = np.sqrt(final.var(axis=0, ddof=1) / n + reference.var(axis=0, ddof=1) / 200_000)
    assert_within_se(final.mean(axis=0), reference.mean(axis=0), se_mean)

    # Covariances: SE of each entry from the sample variance of the centred products.
    def products(x):
        c = x - x.mean(axis=0)
        return np.einsum("si,sj->sij", c, c)

    p_mc, p_ref = products(final), products(reference)
    se_cov = np.sqrt(p_mc.var(axis=0, ddof=1) / n + p_ref.var(axis=0, ddof=1) / 200_000)
    _, cov_mc = sample_moments(states)
    assert_within_se(cov_mc[-1], p_ref.mean(axis=0) * 200_000 / 199_999, se_cov)

    # Linearization error of the mean, in closed form: the EKF ignores E[cos phi] < cos E[phi].
    ekf = propagate(model, unc, controls).mean[-1]
    exact = exact_lab_mean()
    linearization_error = np.abs(exact - ekf)
    se_x = np.sqrt(final.var(axis=0, ddof=1) / n)
    assert linearization_error[0] > 4 * se_x[0], "the heading-noise shrinkage should be visible"
    assert_within_se(final.mean(axis=0), exact, se_x)
    assert np.all(np.abs(final.mean(axis=0) - ekf) <= linearization_error + 4 * se_x)


def test_problem1_linear_propagation_closed_form():
    """Sigma_T = A^T Sigma_0 A^T' + sum_k A^k Q A^k' and mu_T = A^T mu_0 + sum A^(T-1-t) B u_t."""
    rng = np.random.default_rng(3)
    a = np.eye(3) + 0.1 * rng.standard_normal((3, 3))
    b = rng.standard_normal((3, 2))
    g = rng.standard_normal((3, 3))
    q = g @ g.T * 0.01
    cov0 = np.diag([0.2, 0.1, 0.05])
    mean0 = np.array([1.0, -1.0, 0.5])
    controls = rng.standard_normal((12, 2))
    model = LinearModel(dt=0.1, a=a, b=b)
    belief = propagate(model, uncertainty(3, 2, mean0=mean0, cov0=cov0, process_noise=q), controls)
    steps = controls.shape[0]
    powers = [np.linalg.matrix_power(a, k) for k in range(steps + 1)]
    mean = powers[steps] @ mean0 + sum(
        powers[steps - 1 - t] @ b @ controls[t] for t in range(steps)
    )
    cov = powers[steps] @ cov0 @ powers[steps].T + sum(p @ q @ p.T for p in powers[:steps])
    np.testing.assert_allclose(belief.mean[-1], mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(belief.cov[-1], cov, rtol=1e-11, atol=1e-13)
    assert belief.exact


def test_problem2_one_dimensional_motion_and_sensing():
    """x' = x + u + w: N(mu + u, s^2 + s_w^2); y = x + v: N(mu, s^2 + s_v^2)."""
    mu, s2, sw2, sv2, u = 2.0, 0.3, 0.05, 0.02, 0.7
    model = PointModel(dt=1.0)
    unc = uncertainty(
        2, 2, mean0=np.array([mu, 0.0]), cov0=np.diag([s2, 1.0]), process_noise=np.diag([sw2, 1.0])
    )
    belief = propagate(model, unc, np.array([[u, 0.0]]))
    assert belief.mean[1, 0] == mu + u
    assert belief.cov[1, 0, 0] == s2 + sw2
    # A range sensor to a landmark on the x axis behind the robot measures y = x - l (+ v).
    sensor = RangeBearingSensor(np.array([[-10.0, 0.0]]), np.diag([sv2, 1e-4]))
    mean, cov = range_bearing(sensor, belief.mean[:1], belief.cov[:1], heading_index=None)
    assert mean[0, 0, 0] == mu + 10.0
    np.testing.assert_allclose(cov[0, 0, 0, 0], s2 + sv2, rtol=1e-15)


def test_problem4_range_variance_by_delta_method():
    """Var(r) ~ H Sigma H^T with H = (mu - c)^T / |mu - c|; sampling agrees within the
    standard error once the delta method's second-order term is accounted for."""
    mu, c = np.array([1.0, 2.0]), np.array([4.0, -2.0])
    sigma = np.array([[0.04, 0.01], [0.01, 0.02]])
    sensor = RangeBearingSensor(c[None, :], np.zeros((2, 2)))
    _, cov = range_bearing(sensor, mu[None, :], sigma[None, :, :], heading_index=None)
    h = (mu - c) / np.linalg.norm(mu - c)
    np.testing.assert_allclose(cov[0, 0, 0, 0], h @ sigma @ h, rtol=1e-14)
    rng = np.random.default_rng(5)
    n = 400_000
    x = rng.multivariate_normal(mu, sigma, size=n)
    r = np.linalg.norm(x - c, axis=1)
    # The delta method drops the second-order term 1/2 tr(G Sigma G Sigma), G = d2h/dx2 =
    # (I - u u^T) / |mu - c|; for a Gaussian x that term is the leading correction.
    g = (np.eye(2) - np.outer(h, h)) / np.linalg.norm(mu - c)
    second_order = 0.5 * np.trace(g @ sigma @ g @ sigma)
    se = np.sqrt(2.0 / (n - 1)) * r.var()  # SE of a sample variance (near-Gaussian r)
    assert_within_se(r.var(ddof=1), h @ sigma @ h + second_order, se)
    assert abs(r.var(ddof=1) - h @ sigma @ h) <= second_order + 4 * se


def test_problem5_relative_position_moments():
    rng = np.random.default_rng(9)
    mu_x, cov_x = np.array([[0.5, 1.0]]), np.array([[[0.1, 0.02], [0.02, 0.05]]])
    obstacle = Obstacle(
        "o", Circle(0.3), np.array([2.0, 1.5]), np.array([[0.03, 0.0], [0.0, 0.08]])
    )
    mean, cov = relative_position(mu_x, cov_x, obstacle)
    np.testing.assert_array_equal(mean[0], mu_x[0] - obstacle.mean)
    np.testing.assert_array_equal(cov[0], cov_x[0] + obstacle.cov)
    n = 200_000
    r = rng.multivariate_normal(mu_x[0], cov_x[0], n) - rng.multivariate_normal(
        obstacle.mean, obstacle.cov, n
    )
    assert_within_se(r.mean(axis=0), mean[0], np.sqrt(np.diag(cov[0]) / n))
    var_se = np.sqrt(2 / (n - 1)) * np.diag(cov[0])
    assert_within_se(r.var(axis=0, ddof=1), np.diag(cov[0]), var_se)
