"""Monte Carlo sampling of whole trajectories, vectorized over samples.

Epistemic quantities (the initial state, uncertain parameters) are drawn once per
trajectory; aleatoric noise (control noise M, process noise Q) anew at every step:

    x_0 ~ N(mu_0, Sigma_0),  theta ~ N(theta_bar, Sigma_theta),
    x_{t+1} = f(x_t, u_t + n_t, theta) + w_t,  n_t ~ N(0, M),  w_t ~ N(0, Q).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .gaussian import covariance_factor, sample_normal
from .motion import MotionModel
from .propagation import Uncertainty

FloatArray = NDArray[np.float64]


def sample_trajectories(
    model: MotionModel,
    uncertainty: Uncertainty,
    controls: FloatArray,
    n_samples: int,
    rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray]:
    """Draw ``n_samples`` trajectories.

    Parameters
    ----------
    model : MotionModel
    uncertainty : Uncertainty
    controls : array (T, m)
        Commanded controls.
    n_samples : int
        N, number of trajectories.
    rng : numpy.random.Generator
        Source of randomness; the draw order is fixed, so a seeded generator
        reproduces the same trajectories.

    Returns
    -------
    states : array (N, T+1, n)
        Sampled states, sample axis first.
    parameters : array (N, p)
        The parameter vector of each trajectory (constant along it).
    """
    u_all = np.asarray(controls, dtype=float)
    if u_all.ndim != 2 or u_all.shape[1] != model.n_control:
        raise ValueError(f"controls must have shape (T, {model.n_control}), got {u_all.shape}")
    if n_samples < 1:
        raise ValueError("n_samples must be >= 1")
    steps, n, m = u_all.shape[0], model.n_state, model.n_control
    states = np.empty((n_samples, steps + 1, n))
    states[:, 0] = sample_normal(uncertainty.mean0, uncertainty.cov0, n_samples, rng)
    parameters = sample_normal(
        uncertainty.parameter_mean, uncertainty.parameter_cov, n_samples, rng
    )
    control_factor = covariance_factor(uncertainty.control_noise)
    process_factor = covariance_factor(uncertainty.process_noise)
    has_control_noise = bool(np.any(control_factor))
    has_process_noise = bool(np.any(process_factor))
    for t in range(steps):
        u = np.broadcast_to(u_all[t], (n_samples, m))
        if has_control_noise:
            u = u + rng.standard_normal((n_samples, m)) @ control_factor.T
        x = model.step(states[:, t], u, parameters)
        if has_process_noise:
            x += rng.standard_normal((n_samples, n)) @ process_factor.T
        states[:, t + 1] = x
    return states, parameters


def sample_moments(states: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Sample mean and unbiased sample covariance of trajectories, per step.

    Parameters
    ----------
    states : ndarray, shape (N, T+1, n)
        Sampled states, sample axis first (as from :func:`sample_trajectories`).

    Returns
    -------
    mean : ndarray, shape (T+1, n)
        Sample mean per step (state units).
    cov : ndarray, shape (T+1, n, n)
        Sample covariance per step, divided by ``N - 1`` (by 1 when ``N = 1``)
        (state units squared).
    """
    mean = states.mean(axis=0)
    centred = states - mean
    ddof = max(states.shape[0] - 1, 1)
    cov = np.einsum("sti,stj->tij", centred, centred) / ddof
    return mean, cov
