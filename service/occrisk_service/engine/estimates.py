"""What the estimators beyond plain sampling return, and the noise they are driven by.

Every estimator of :mod:`conditional_qmc` and :mod:`importance` answers with one
:class:`Estimate` per object (per state t = 0..T) and one for the trajectory, as an
:class:`EstimatorResult`.

The robot's randomness is a vector of standard normals per trajectory, laid out by
:class:`NoiseLayout`: the initial state (n), the parameters (p), then per step the
control noise (m, if any) and the process noise (n, if any). :meth:`NoiseLayout.draws`
turns an array of such vectors (N, D) into the :class:`sampling.Draws` that
:func:`sampling.simulate_many` consumes, so a quasi-random or shifted point set
simulates the same nonlinear model as the plain Monte Carlo.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError
from .motion import MotionModel
from .propagation import Uncertainty
from .streams import CONTROL_NOISE, INITIAL_STATE, PARAMETERS, PROCESS_NOISE

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Estimate:
    """One estimator's answer for one object (per state) or the trajectory (scalar).

    Attributes
    ----------
    name : str
        The estimator: ``"conditional_qmc"`` or ``"importance"``.
    value : array (T+1,) or ()
        The estimate of P(collision at state t) or P(any collision).
    ci95 : array (T+1, 2) or (2,)
        Its 95% interval, within [0, 1].
    samples : int
        Robot trajectories used.
    method : str
        How it was obtained and what its interval assumes.
    effective_samples : float or None
        Effective sample size (importance sampling), None otherwise.
    """

    name: str
    value: FloatArray
    ci95: FloatArray
    samples: int
    method: str
    effective_samples: float | None = None


@dataclass(frozen=True)
class EstimatorResult:
    """An estimator's answers: one :class:`Estimate` per obstacle and per grid (world
    order) and one for the whole trajectory."""

    obstacles: list[Estimate]
    grids: list[Estimate]
    trajectory: Estimate


def estimator_inputs(
    model: MotionModel, controls: ArrayLike, samples: object, least: int, seed: object
) -> FloatArray:
    """An estimator's controls (T, m) as floats, after checking them, ``samples`` (an
    integer >= ``least``) and ``seed`` (an integer in [0, 2**63), as :class:`streams.
    Streams` takes it).

    Raises
    ------
    InvalidInputError
        ``("controls",)``, ``("samples",)`` or ``("seed",)``.
    """
    u_all = np.asarray(controls, dtype=float)
    if u_all.ndim != 2 or u_all.shape[1] != model.n_control:
        raise InvalidInputError(
            f"controls must have shape (T, {model.n_control}), got {u_all.shape}", ("controls",)
        )
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < least:
        raise InvalidInputError(f"samples must be an integer >= {least}", ("samples",))
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < 2**63:
        raise InvalidInputError("seed must be an integer in [0, 2**63)", ("seed",))
    return u_all


@dataclass(frozen=True)
class NoiseLayout:
    """Where each role's standard normals sit in a robot noise vector of length
    :attr:`dim`: ``[x_0 (n) | theta (p) | step 0: control (m), process (n) | step 1 ...]``,
    the control (process) part present only when that noise is not zero, as
    :func:`sampling.simulate_many` draws nothing for a noise-free role."""

    n_state: int
    n_param: int
    n_control: int
    steps: int
    control_noisy: bool
    process_noisy: bool

    @classmethod
    def of(cls, uncertainty: Uncertainty, steps: int) -> NoiseLayout:
        """The layout of a robot with ``uncertainty`` and ``steps`` controls."""
        return cls(
            uncertainty.mean0.shape[0],
            uncertainty.parameter_mean.shape[0],
            uncertainty.control_noise.shape[0],
            steps,
            bool(np.any(uncertainty.control_noise)),
            bool(np.any(uncertainty.process_noise)),
        )

    @property
    def per_step(self) -> int:
        """Normals per step."""
        return self.n_control * self.control_noisy + self.n_state * self.process_noisy

    @property
    def dim(self) -> int:
        """D, normals per trajectory."""
        return self.n_state + self.n_param + self.steps * self.per_step

    def draws(self, z: FloatArray) -> ArrayDraws:
        """The :class:`sampling.Draws` of the noise vectors ``z`` (N, D)."""
        z = np.asarray(z, dtype=float)
        if z.ndim != 2 or z.shape[1] != self.dim:
            raise ValueError(f"z must have shape (N, {self.dim}), got {z.shape}")
        n, p = self.n_state, self.n_param
        steps = z[:, n + p :].reshape(z.shape[0], self.steps, self.per_step).transpose(1, 0, 2)
        m = self.n_control if self.control_noisy else 0
        per_step = {
            CONTROL_NOISE: steps[:, :, :m],
            PROCESS_NOISE: steps[:, :, m:],
        }
        return ArrayDraws(z[:, :n], z[:, n : n + p], per_step)


@dataclass(frozen=True, eq=False)
class ArrayDraws:
    """:class:`sampling.Draws` that hand out given standard normals: ``initial`` (N, n),
    ``parameters`` (N, p) and per-step roles (T, N, width)."""

    initial: FloatArray
    parameters: FloatArray
    steps: dict[int, FloatArray]

    @property
    def n(self) -> int:
        return int(self.initial.shape[0])

    def once(self, role: int, width: int) -> FloatArray:
        out = {INITIAL_STATE: self.initial, PARAMETERS: self.parameters}[role]
        if out.shape[1] != width:
            raise ValueError(f"role {role} has {out.shape[1]} normals, asked for {width}")
        return out

    def per_step(self, role: int) -> Callable[[int], FloatArray]:
        normals = self.steps[role]
        taken = 0

        def next_step(width: int) -> FloatArray:
            nonlocal taken
            if normals.shape[2] != width:
                raise ValueError(f"role {role} has {normals.shape[2]} normals, asked for {width}")
            taken += 1
            return normals[taken - 1]

        return next_step
