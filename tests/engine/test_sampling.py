"""Monte Carlo trajectories against exact moments, and the static/noise semantics."""

from __future__ import annotations

import numpy as np

from occrisk_service.engine.motion import PointModel, Unicycle
from occrisk_service.engine.propagation import propagate
from occrisk_service.engine.sampling import sample_moments, sample_trajectories

from ..conftest import assert_within_se, uncertainty


def test_linear_model_monte_carlo_matches_exact_moments():
    model = PointModel(dt=0.1)
    unc = uncertainty(
        2,
        2,
        mean0=np.array([0.5, -0.5]),
        cov0=np.array([[0.02, 0.01], [0.01, 0.03]]),
        process_noise=np.diag([1e-3, 2e-3]),
        control_noise=np.array([[0.04, 0.0], [0.0, 0.01]]),
    )
    controls = np.column_stack([np.linspace(0, 1, 15), np.ones(15)])
    belief = propagate(model, unc, controls)
    n = 20_000
    states, _ = sample_trajectories(model, unc, controls, n, np.random.default_rng(1))
    mean, cov = sample_moments(states)
    variances = np.diagonal(belief.cov, axis1=1, axis2=2)
    assert_within_se(mean, belief.mean, np.sqrt(variances / n))
    # SE of a Gaussian sample covariance entry: sqrt((S_ii S_jj + S_ij^2) / (n - 1)).
    se = np.sqrt((variances[:, :, None] * variances[:, None, :] + belief.cov**2) / (n - 1))
    assert_within_se(cov, belief.cov, se)


def test_parameters_are_drawn_once_per_trajectory():
    """With only velocity_scale uncertain and no noise, every trajectory is a straight
    line at constant speed: x_T = s_v * v * T * dt exactly, one s_v per trajectory."""
    model = Unicycle(dt=0.1)
    unc = uncertainty(3, 2, parameter_mean=np.ones(2), parameter_cov=np.diag([0.01, 0.0]))
    controls = np.tile([2.0, 0.0], (10, 1))
    states, params = sample_trajectories(model, unc, controls, 500, np.random.default_rng(2))
    steps = np.arange(11) * 0.1 * 2.0
    np.testing.assert_allclose(states[..., 0], params[:, :1] * steps[None, :], atol=1e-12)
    assert np.std(params[:, 0]) > 0.05
    np.testing.assert_array_equal(params[:, 1], 1.0)
    # Analytic: the parameter enters through the augmented state, exactly here (linear in s_v).
    belief = propagate(model, unc, controls)
    np.testing.assert_allclose(belief.cov[:, 0, 0], 0.01 * steps**2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(belief.parameter_cross_cov[:, 0, 0], 0.01 * steps, atol=1e-15)


def test_same_seed_same_samples_and_singular_initial_covariance():
    model = Unicycle(dt=0.1)
    unc = uncertainty(
        3,
        2,
        cov0=np.diag([0.0, 0.1, 0.0]),
        process_noise=np.diag([0, 0, 1e-4]),
        parameter_mean=np.ones(2),
        parameter_cov=np.zeros((2, 2)),
    )
    controls = np.tile([1.0, 0.1], (5, 1))
    a, _ = sample_trajectories(model, unc, controls, 100, np.random.default_rng(3))
    b, _ = sample_trajectories(model, unc, controls, 100, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[:, 0, 0], 0.0)
    np.testing.assert_array_equal(a[:, 0, 2], 0.0)
    assert np.std(a[:, 0, 1]) > 0.2


def test_component_major_steps_give_the_same_trajectories_bit_for_bit(monkeypatch):
    """simulate_many's component-major loop (models with step_rows) against its row-major
    loop (model.step), with every kind of noise, several candidates and one generator
    (so the draws must also be made in the same order)."""
    from occrisk_service.engine.motion import Bicycle, MotionModel
    from occrisk_service.engine.sampling import GeneratorDraws, simulate_many

    rng = np.random.default_rng(8)
    controls = np.stack(
        [np.column_stack([np.full(12, 1.0 + c), rng.normal(0, 0.3, 12)]) for c in range(3)]
    )
    for model, p in ((Unicycle(dt=0.1), 2), (Bicycle(dt=0.1, wheelbase=2.0), 1)):
        for noisy in (True, False):
            unc = uncertainty(
                3,
                2,
                mean0=np.array([0.5, -0.2, 0.1]),
                cov0=np.diag([0.01, 0.02, 0.003]),
                process_noise=np.diag([1e-4, 2e-4, 3e-4]) * noisy,
                control_noise=np.array([[0.01, 0.002], [0.002, 0.001]]) * noisy,
                parameter_mean=model.nominal_parameters,
                parameter_cov=np.eye(p) * 0.01,
            )
            fast = simulate_many(
                model, unc, controls, GeneratorDraws(250, np.random.default_rng(9))
            )
            with monkeypatch.context() as patch:
                patch.setattr(MotionModel, "has_step_rows", property(lambda self: False))
                slow = simulate_many(
                    model, unc, controls, GeneratorDraws(250, np.random.default_rng(9))
                )
            assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1])
            assert fast[0].shape == (3, 250, 13, 3) and np.all(np.isfinite(fast[0]))
            assert np.std(fast[0][:, :, -1, 0]) > 0.01
