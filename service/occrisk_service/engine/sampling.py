"""Monte Carlo sampling of whole trajectories, vectorized over samples.

Epistemic quantities (the initial state, uncertain parameters) are drawn once per
trajectory; aleatoric noise (control noise M, process noise Q) anew at every step:

    x_0 ~ N(mu_0, Sigma_0),  theta ~ N(theta_bar, Sigma_theta),
    x_{t+1} = f(x_t, u_t + n_t, theta) + w_t,  n_t ~ N(0, M),  w_t ~ N(0, Q).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from .feedback import ClosedLoopNormals, ClosedLoopSamples, MeasurementModel, simulate_closed_loop
from .gaussian import covariance_factor
from .motion import MotionModel
from .propagation import Uncertainty
from .streams import (
    CONTROL_NOISE,
    INITIAL_STATE,
    MEASUREMENT_NOISE,
    PARAMETERS,
    PROCESS_NOISE,
    Streams,
)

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


@dataclass(eq=False)
class StreamDraws:
    """Samples [start, stop) of a run with ``steps`` controls, each role from its own
    stream (:mod:`streams`).

    Every draw is made once and kept: a batch of candidates (same seed, samples and
    steps) shares one object per chunk, so its common random numbers are drawn once, not
    once per candidate. Each block's per-step noise is drawn for all steps in one call
    (:meth:`streams.Streams.step_normals`), the same numbers as step by step.
    """

    streams: Streams
    start: int
    stop: int
    steps: int
    _kept: dict[tuple[int, int, str | None, bool], FloatArray] = field(
        default_factory=dict, repr=False
    )

    @property
    def n(self) -> int:
        return self.stop - self.start

    def once(self, role: int, width: int, object_id: str | None = None) -> FloatArray:
        """Standard normals (n, width) of ``role`` (and object), one row per sample."""
        key = (role, width, object_id, False)
        if key not in self._kept:
            self._kept[key] = self.streams.standard_normal(
                role, self.start, self.stop, width, object_id
            )
        return self._kept[key]

    def all_steps(self, role: int, width: int, object_id: str | None = None) -> FloatArray:
        """Standard normals (steps, n, width) of a per-step role (and object, e.g. a
        sensor's measurement noise); ``[t]`` is step t's."""
        key = (role, width, object_id, True)
        if key not in self._kept:
            self._kept[key] = self.streams.step_normals(
                role, self.start, self.stop, self.steps, width, object_id
            )
        return self._kept[key]

    def per_step(self, role: int) -> Callable[[int], FloatArray]:
        taken = 0

        def next_step(width: int) -> FloatArray:
            nonlocal taken
            taken += 1
            return self.all_steps(role, width)[taken - 1]

        return next_step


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
    if u_all.ndim != 2:
        raise ValueError(f"controls must have shape (T, {model.n_control}), got {u_all.shape}")
    states, parameters = simulate_many(model, uncertainty, u_all[None], draws)
    return np.ascontiguousarray(states[0]), parameters


def simulate_many(
    model: MotionModel, uncertainty: Uncertainty, controls: FloatArray, draws: Draws
) -> tuple[FloatArray, FloatArray]:
    """Simulate ``draws.n`` trajectories for each of C control sequences, all with the
    same standard normals (common random numbers).

    Candidate c's states are those :func:`simulate` gives for ``controls[c]`` alone,
    bit for bit: the noise terms (draws times covariance factors) are computed once,
    with the shapes of a single run, and shared; the model steps every candidate in
    one call only when its step is elementwise (``model.elementwise``), otherwise one
    candidate at a time (a matrix product's rounding may depend on its row count).

    Parameters
    ----------
    model : MotionModel
    uncertainty : Uncertainty
    controls : array (C, T, m)
        Commanded controls of each candidate.
    draws : Draws
        Standard normals for N trajectories.

    Returns
    -------
    states : array (C, N, T+1, n)
        A view of an array laid out (T+1, n, C, N).
    parameters : array (N, p)
        The parameter vector of each trajectory, the same for every candidate.
    """
    u_all = np.asarray(controls, dtype=float)
    if u_all.ndim != 3 or u_all.shape[2] != model.n_control:
        raise ValueError(f"controls must have shape (C, T, {model.n_control}), got {u_all.shape}")
    count, steps, n, m = u_all.shape[0], u_all.shape[1], model.n_state, model.n_control
    n_samples = draws.n
    rows = count * n_samples
    # Step-major and component-major within a step: each step reads and writes whole
    # contiguous columns, and a candidate's states of one component at one step are a
    # contiguous row (its sample moments reduce along it).
    history = np.empty((steps + 1, n, count, n_samples))
    history[0] = (
        uncertainty.mean0 + draws.once(INITIAL_STATE, n) @ covariance_factor(uncertainty.cov0).T
    ).T[:, None, :]
    flat = history.reshape(steps + 1, n, rows)  # flat[t].T: the (C N, n) states at step t
    p = uncertainty.parameter_mean.shape[0]
    parameters = (
        uncertainty.parameter_mean
        + draws.once(PARAMETERS, p) @ covariance_factor(uncertainty.parameter_cov).T
    )
    together = model.elementwise or count == 1
    tiled = np.tile(parameters, (count, 1)) if together and count > 1 else parameters
    control_factor = covariance_factor(uncertainty.control_noise)
    process_factor = covariance_factor(uncertainty.process_noise)
    # Noise-free roles draw nothing, so adding noise elsewhere leaves their streams alone.
    control_noise = draws.per_step(CONTROL_NOISE) if np.any(control_factor) else None
    process_noise = draws.per_step(PROCESS_NOISE) if np.any(process_factor) else None
    if together and model.has_step_rows:
        # Component-major throughout: every operand is a contiguous (C, N) row block and
        # the model writes straight into the history (the same operations, so the same
        # bits, as the row-major step below).
        theta = np.ascontiguousarray(parameters.T)[:, None, :]  # (p, 1, N)
        for t in range(steps):
            u_t = u_all[:, t, :].T[:, :, None]  # (m, C, 1)
            # The noise terms as contiguous rows (m, N) first: broadcasting a strided
            # transpose against (C, N) blocks is ~4x slower than the copy and the sum.
            if control_noise is not None:
                noise = np.ascontiguousarray((control_noise(m) @ control_factor.T).T)
                u_t = u_t + noise[:, None, :]
            model.step_rows(history[t], u_t, theta, history[t + 1])
            if process_noise is not None:
                noise = np.ascontiguousarray((process_noise(n) @ process_factor.T).T)
                history[t + 1] += noise[:, None, :]
        return history.transpose(2, 3, 0, 1), parameters
    for t in range(steps):
        u = u_all[:, t, None, :]  # (C, 1, m)
        if control_noise is not None:
            u = u + control_noise(m) @ control_factor.T
        else:
            u = np.broadcast_to(u, (count, n_samples, m))
        if together:
            x = model.step(flat[t].T, u.reshape(rows, m), tiled)
        else:
            x = np.empty((rows, n))
            for c in range(count):
                block = slice(c * n_samples, (c + 1) * n_samples)
                x[block] = model.step(flat[t, :, block].T, u[c], parameters)
        x_t = x.T.reshape(n, count, n_samples)
        if process_noise is not None:
            np.add(x_t, (process_noise(n) @ process_factor.T).T[:, None, :], out=history[t + 1])
        else:
            history[t + 1] = x_t
    return history.transpose(2, 3, 0, 1), parameters


def simulate_feedback(
    model: MotionModel,
    uncertainty: Uncertainty,
    controls: FloatArray,
    gains: FloatArray,
    draws: StreamDraws,
    measurements: tuple[MeasurementModel, ...],
    sensor_ids: list[str],
    update_every: int = 1,
) -> ClosedLoopSamples:
    """Closed-loop trajectories (:func:`feedback.simulate_closed_loop`) of the samples
    of ``draws``.

    The initial state, parameters, control and process noise come from the same
    streams as in :func:`simulate_many` (an open- and a closed-loop run with one seed
    share them); each sensor's measurement noise from its own per-step stream keyed by
    its id (:data:`streams.MEASUREMENT_NOISE`). Noise-free roles draw nothing.

    Parameters
    ----------
    model, uncertainty
    controls : array (T, m)
        The nominal plan.
    gains : array (T, m, n)
    draws : StreamDraws
    measurements : tuple of MeasurementModel
        One per sensor, in the order of ``sensor_ids``.
    sensor_ids : list of str
    update_every : int

    Returns
    -------
    ClosedLoopSamples
        States and estimates (N, T+1, n), parameters (N, p).
    """
    n, m = model.n_state, model.n_control
    p = uncertainty.parameter_mean.shape[0]
    normals = ClosedLoopNormals(
        initial=draws.once(INITIAL_STATE, n),
        parameters=draws.once(PARAMETERS, p),
        control=draws.all_steps(CONTROL_NOISE, m) if np.any(uncertainty.control_noise) else None,
        process=draws.all_steps(PROCESS_NOISE, n) if np.any(uncertainty.process_noise) else None,
        measurement=tuple(
            draws.all_steps(MEASUREMENT_NOISE, s.size, sid) if np.any(s.noise) else None
            for s, sid in zip(measurements, sensor_ids, strict=True)
        ),
    )
    return simulate_closed_loop(
        model, uncertainty, controls, gains, normals, measurements, update_every
    )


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


def chunk_moments(states: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Sample means and centred scatter matrices, per candidate and step, of one chunk.

    Parameters
    ----------
    states : array (C, N, T+1, n)
        Trajectories of C candidates, any memory layout.

    Returns
    -------
    mean : array (C, T+1, n)
        Not finite for a candidate with a state that is not (or whose sum overflowed).
    scatter : array (C, T+1, n, n)
        Sum over samples of the outer products of the centred states.

    Notes
    -----
    A candidate's numbers do not depend on the other candidates: each sum runs along a
    contiguous row of its own samples and each scatter is its own matrix product.
    """
    # (C, T+1, n, N): samples last, a copy (centred in place below).
    x = np.array(states.transpose(0, 2, 3, 1), order="C")
    mean = x.mean(axis=-1)
    x -= mean[..., None]
    return mean, x @ x.transpose(0, 1, 3, 2)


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
        mean, scatter = chunk_moments(states[None])
        self.add_moments(states.shape[0], mean[0], scatter[0])

    def add_moments(self, k: int, mean: FloatArray, scatter: FloatArray) -> None:
        """Add ``k`` trajectories by their mean (T+1, n) and centred scatter
        (T+1, n, n), e.g. from :func:`chunk_moments`."""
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
