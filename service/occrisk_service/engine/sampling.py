"""Monte Carlo sampling of whole trajectories, vectorized over samples.

Epistemic quantities (the initial state, uncertain parameters) are drawn once per
trajectory; aleatoric noise (control noise M, process noise Q) anew at every step:

    x_0 ~ N(mu_0, Sigma_0),  theta ~ N(theta_bar, Sigma_theta),
    x_{t+1} = f(x_t, u_t + n_t, theta) + w_t,  n_t ~ N(0, M),  w_t ~ N(0, Q).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from .gaussian import covariance_factor
from .motion import MotionModel
from .propagation import Uncertainty
from .streams import CONTROL_NOISE, INITIAL_STATE, PARAMETERS, PROCESS_NOISE, StepNoise, Streams

FloatArray = NDArray[np.float64]


class Draws(Protocol):
    """Standard normals for ``n`` trajectories: once per trajectory, or per step."""

    @property
    def n(self) -> int: ...

    def once(self, role: int, width: int) -> FloatArray: ...

    def per_step(self, role: int) -> Callable[[int], FloatArray]: ...


@dataclass(frozen=True)
class GeneratorDraws:
    """Every draw from one generator, in a fixed order (tests, the lesson's lab)."""

    n: int
    rng: np.random.Generator

    def once(self, role: int, width: int) -> FloatArray:
        return self.rng.standard_normal((self.n, width))

    def per_step(self, role: int) -> Callable[[int], FloatArray]:
        return lambda width: self.rng.standard_normal((self.n, width))


@dataclass(frozen=True)
class StreamDraws:
    """Samples [start, stop) of a run, each role from its own stream (:mod:`streams`)."""

    streams: Streams
    start: int
    stop: int

    @property
    def n(self) -> int:
        return self.stop - self.start

    def once(self, role: int, width: int) -> FloatArray:
        return self.streams.standard_normal(role, self.start, self.stop, width)

    def per_step(self, role: int) -> Callable[[int], FloatArray]:
        return StepNoise.of(self.streams, role, self.start, self.stop).next


def sample_trajectories(
    model: MotionModel,
    uncertainty: Uncertainty,
    controls: FloatArray,
    n_samples: int,
    rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray]:
    """Draw ``n_samples`` trajectories from one generator.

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
    if n_samples < 1:
        raise ValueError("n_samples must be >= 1")
    return simulate(model, uncertainty, controls, GeneratorDraws(n_samples, rng))


def simulate(
    model: MotionModel, uncertainty: Uncertainty, controls: FloatArray, draws: Draws
) -> tuple[FloatArray, FloatArray]:
    """Simulate ``draws.n`` trajectories with the standard normals of ``draws``.

    Returns ``states`` (N, T+1, n) and ``parameters`` (N, p) as
    :func:`sample_trajectories`.
    """
    u_all = np.asarray(controls, dtype=float)
    if u_all.ndim != 2 or u_all.shape[1] != model.n_control:
        raise ValueError(f"controls must have shape (T, {model.n_control}), got {u_all.shape}")
    steps, n, m = u_all.shape[0], model.n_state, model.n_control
    n_samples = draws.n
    states = np.empty((n_samples, steps + 1, n))
    states[:, 0] = (
        uncertainty.mean0 + draws.once(INITIAL_STATE, n) @ covariance_factor(uncertainty.cov0).T
    )
    p = uncertainty.parameter_mean.shape[0]
    parameters = (
        uncertainty.parameter_mean
        + draws.once(PARAMETERS, p) @ covariance_factor(uncertainty.parameter_cov).T
    )
    control_factor = covariance_factor(uncertainty.control_noise)
    process_factor = covariance_factor(uncertainty.process_noise)
    # Noise-free roles draw nothing, so adding noise elsewhere leaves their streams alone.
    control_noise = draws.per_step(CONTROL_NOISE) if np.any(control_factor) else None
    process_noise = draws.per_step(PROCESS_NOISE) if np.any(process_factor) else None
    for t in range(steps):
        u = np.broadcast_to(u_all[t], (n_samples, m))
        if control_noise is not None:
            u = u + control_noise(m) @ control_factor.T
        x = model.step(states[:, t], u, parameters)
        if process_noise is not None:
            x += process_noise(n) @ process_factor.T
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


class MomentAccumulator:
    """Sample mean and covariance per step of trajectories added chunk by chunk.

    Chunks combine exactly (Chan et al.'s pairwise update of mean and centred scatter),
    so memory does not grow with the number of samples and the result equals
    :func:`sample_moments` of all chunks stacked, up to rounding.
    """

    def __init__(self) -> None:
        self.count = 0
        self.mean: FloatArray | None = None
        self.scatter: FloatArray | None = None

    def add(self, states: FloatArray) -> None:
        """Add trajectories ``states`` (N, T+1, n)."""
        k = states.shape[0]
        mean = states.mean(axis=0)
        centred = states - mean
        per_step = centred.transpose(1, 0, 2)  # (T+1, N, n): matmul beats einsum here
        scatter = per_step.transpose(0, 2, 1) @ per_step
        if self.mean is None or self.scatter is None:
            self.count, self.mean, self.scatter = k, mean, scatter
            return
        total = self.count + k
        delta = mean - self.mean
        self.scatter = (
            self.scatter
            + scatter
            + np.einsum("ti,tj->tij", delta, delta) * (self.count * k / total)
        )
        self.mean = self.mean + delta * (k / total)
        self.count = total

    def result(self) -> tuple[FloatArray, FloatArray]:
        """Mean (T+1, n) and unbiased covariance (T+1, n, n), as :func:`sample_moments`."""
        if self.mean is None or self.scatter is None:
            raise ValueError("no samples were added")
        return self.mean, self.scatter / max(self.count - 1, 1)
