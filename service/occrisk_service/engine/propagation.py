"""Analytic (first-order) propagation of a Gaussian belief through a motion model.

With the state augmented by the uncertain parameters, z = (x, theta), one step is

    mu_{t+1}    = f(mu_t, u_t, theta_bar)
    Sigma_{t+1} = F Sigma_t F^T + diag(V M V^T + Q, 0),   F = [[A, P], [0, I]],

where A = df/dx, V = df/du (control noise M enters through the control Jacobian),
P = df/dtheta, and Q is the process noise. The parameter block stays constant
(theta is epistemic: drawn once, not re-rolled per step), and the cross-covariance
between state and parameters is carried along. For linear models this is exact
(lesson, problem 1); otherwise it is the delta method (EKF prediction).

The lag covariance of consecutive states follows from the same recursion: the noise
of step t is independent of z_t, so Cov(z_{t+1}, z_t) = F Sigma_t, whose state block is

    Cov(x_{t+1}, x_t) = A Sigma_xx,t + P Cov(theta, x_t)

(exact for linear models, first order otherwise). Trajectory bounds that use pairs of
consecutive states (:mod:`trajectory_bound`) need it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .motion import MotionModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Uncertainty:
    """All sources of uncertainty of a robot, already validated.

    Attributes
    ----------
    mean0 : array (n,)
        Initial state mean.
    cov0 : array (n, n)
        Initial state covariance (PSD, may be singular).
    process_noise : array (n, n)
        Q, added every step (aleatoric).
    control_noise : array (m, m)
        M, added to the commanded control every step (aleatoric).
    parameter_mean : array (p,)
        theta_bar, all of the model's parameters (nominal where not uncertain).
    parameter_cov : array (p, p)
        Sigma_theta (epistemic; zero rows for parameters known exactly).
    """

    mean0: FloatArray
    cov0: FloatArray
    process_noise: FloatArray
    control_noise: FloatArray
    parameter_mean: FloatArray
    parameter_cov: FloatArray


@dataclass(frozen=True)
class Belief:
    """Gaussian belief at states t = 0..T.

    Attributes
    ----------
    mean : array (T+1, n)
    cov : array (T+1, n, n)
    parameter_cross_cov : array (T+1, n, p)
        Cov(x_t, theta).
    exact : bool
        True when the propagation is exact (linear model).
    lag_cov : array (T, n, n) or None
        Cov(x_{t+1}, x_t) for t = 0..T-1 (state units squared), or None where it is not
        known (then no bound may use pairs of states).
    transition : array (T, n, n + p) or None
        ``[A_t | P_t]``, the state rows of the step Jacobian F_t of the augmented state
        (x, theta), for t = 0..T-1, or None where not known: with it
        :func:`position_cross_covs` gives Cov(p_t, p_s) for any s <= t.
    """

    mean: FloatArray
    cov: FloatArray
    parameter_cross_cov: FloatArray
    exact: bool
    lag_cov: FloatArray | None = None
    transition: FloatArray | None = None

    @property
    def position_mean(self) -> FloatArray:
        """Planar position mean (T+1, 2)."""
        return self.mean[:, :2]

    @property
    def position_cov(self) -> FloatArray:
        """Planar position covariance (T+1, 2, 2)."""
        return self.cov[:, :2, :2]

    @property
    def position_lag_cov(self) -> FloatArray | None:
        """Cov(p_{t+1}, p_t) of the planar positions (T, 2, 2), or None."""
        return None if self.lag_cov is None else self.lag_cov[:, :2, :2]


def propagate(model: MotionModel, uncertainty: Uncertainty, controls: FloatArray) -> Belief:
    """Propagate a Gaussian belief through a control sequence (first order).

    See the module docstring for the recursion; exact for linear models.

    Parameters
    ----------
    model : MotionModel
        Motion model with ``n`` states, ``m`` controls and ``p`` parameters.
    uncertainty : Uncertainty
        Initial belief, noises and parameter distribution (validated).
    controls : ndarray, shape (T, m)
        Commanded control per step (units of the model's controls).

    Returns
    -------
    Belief
        Mean (T+1, n), covariance (T+1, n, n) and state-parameter
        cross-covariance (T+1, n, p) at steps 0..T, lag covariance
        Cov(x_{t+1}, x_t) (T, n, n); ``exact`` is ``model.linear``.

    Raises
    ------
    ValueError
        If ``controls`` does not have shape (T, m).
    """
    u_all = np.asarray(controls, dtype=float)
    if u_all.ndim != 2 or u_all.shape[1] != model.n_control:
        raise ValueError(f"controls must have shape (T, {model.n_control}), got {u_all.shape}")
    return propagate_many(model, uncertainty, u_all[None])[0]


def propagate_many(
    model: MotionModel, uncertainty: Uncertainty, controls: FloatArray
) -> list[Belief]:
    """:func:`propagate` for C control sequences of the same length at once.

    Each belief equals that of :func:`propagate` for its controls alone, bit for bit:
    the (n+p) x (n+p) products are stacked (one product per matrix, as alone), and the
    means of a model that is not ``elementwise`` are stepped one candidate at a time.

    Parameters
    ----------
    model : MotionModel
    uncertainty : Uncertainty
    controls : ndarray, shape (C, T, m)

    Returns
    -------
    list of Belief
        One per candidate, in order.
    """
    u_all = np.asarray(controls, dtype=float)
    if u_all.ndim != 3 or u_all.shape[2] != model.n_control:
        raise ValueError(f"controls must have shape (C, T, {model.n_control}), got {u_all.shape}")
    count, steps = u_all.shape[:2]
    n, p = model.n_state, uncertainty.parameter_mean.shape[0]
    means = np.empty((count, steps + 1, n))
    covs = np.empty((count, steps + 1, n + p, n + p))
    lags = np.empty((count, steps, n, n))
    transitions = np.empty((count, steps, n, n + p))
    means[:, 0] = uncertainty.mean0
    covs[:, 0] = 0.0
    covs[:, 0, :n, :n] = uncertainty.cov0
    covs[:, 0, n:, n:] = uncertainty.parameter_cov
    theta = np.broadcast_to(uncertainty.parameter_mean, (count, p))
    f = np.broadcast_to(np.eye(n + p), (count, n + p, n + p)).copy()
    for t in range(steps):
        x, u = means[:, t], u_all[:, t]
        jac = model.jacobians(x, u, theta)
        f[:, :n, :n] = jac.state
        f[:, :n, n:] = jac.parameters
        transitions[:, t] = f[:, :n]
        v = jac.control
        # Cov(z_{t+1}, z_t) = F Sigma_t: the step's noise is independent of z_t.
        lag = f @ covs[:, t]
        lags[:, t] = lag[:, :n, :n]
        cov = lag @ f.transpose(0, 2, 1)
        cov[:, :n, :n] += (
            v @ uncertainty.control_noise @ v.transpose(0, 2, 1) + uncertainty.process_noise
        )
        covs[:, t + 1] = 0.5 * (cov + cov.transpose(0, 2, 1))
        if model.elementwise:
            means[:, t + 1] = model.step(x, u, theta)
        else:
            for c in range(count):
                means[c, t + 1] = model.step(x[c : c + 1], u[c : c + 1], theta[:1])[0]
    return [
        Belief(
            means[c],
            covs[c, :, :n, :n].copy(),
            covs[c, :, :n, n:].copy(),
            exact=model.linear,
            lag_cov=lags[c],
            transition=transitions[c],
        )
        for c in range(count)
    ]


def position_cross_covs(
    belief: Belief, earlier: IntArray, later: IntArray
) -> tuple[FloatArray, BoolArray]:
    """Cov(p_t, p_s) of the planar positions for pairs of states s <= t.

    From the recursion of :func:`propagate`: with Phi(t, s) = F_{t-1} ... F_s the
    augmented transition, Cov(z_t, z_s) = Phi(t, s) Sigma_s (the noise of steps s..t-1
    is independent of z_s), whose state block is Phi_xx Sigma_xx,s + Phi_xtheta
    Cov(theta, x_s). Exact for linear models, first order otherwise. Without
    ``belief.transition`` only s = t and, with ``lag_cov``, t = s + 1 are known.

    Parameters
    ----------
    belief : Belief
    earlier, later : int arrays (N,)
        States s and t, 0 <= s <= t <= T.

    Returns
    -------
    cross : array (N, 2, 2)
        Cov(p_t, p_s) (m^2); zeros where unknown.
    known : bool array (N,)
    """
    s, t = np.asarray(earlier), np.asarray(later)
    if not (np.issubdtype(s.dtype, np.integer) and np.issubdtype(t.dtype, np.integer)):
        raise ValueError("earlier and later must be integer state indices")
    s, t = s.astype(np.intp), t.astype(np.intp)
    if s.shape != t.shape or s.ndim != 1 or np.any(s > t) or np.any(s < 0):
        raise ValueError("earlier and later must be (N,) state indices with earlier <= later")
    if np.any(t >= belief.mean.shape[0]):
        raise ValueError(f"state indices must be below {belief.mean.shape[0]}")
    n = belief.mean.shape[1]
    cross = np.zeros((s.size, 2, 2))
    known = s == t
    cross[known] = belief.cov[s[known], :2, :2]
    if belief.transition is None:
        if belief.lag_cov is not None:
            lag = t == s + 1
            cross[lag] = belief.lag_cov[s[lag], :2, :2]
            known = known | lag
        return cross, known
    trans = belief.transition
    todo = np.flatnonzero(s < t)
    if todo.size == 0:
        return cross, known
    # One Phi(., s) per distinct s, stepped forward together; read off at each t.
    starts = np.unique(s[todo])
    p = trans.shape[2] - n
    phi = np.zeros((starts.size, n, n + p))
    phi[:, :, :n] = np.eye(n)
    first, last = int(starts[0]), int(t[todo].max())
    # A start stays active from its s to the last t asked of it.
    ends = np.zeros(starts.size, dtype=np.intp)
    np.maximum.at(ends, np.searchsorted(starts, s[todo]), t[todo])
    for step in range(first, last):
        active = (starts <= step) & (ends > step)
        # Phi(step + 1, s) = F_step Phi(step, s): [A Phi_xx, A Phi_xtheta + P].
        a, b = trans[step, :, :n], trans[step, :, n:]
        new_xx = a @ phi[active, :, :n]
        new_xt = a @ phi[active, :, n:] + b
        phi[active, :, :n], phi[active, :, n:] = new_xx, new_xt
        hit = todo[t[todo] == step + 1]
        if hit.size:
            f = phi[np.searchsorted(starts, s[hit])]
            sigma_xx = belief.cov[s[hit]]
            sigma_tx = belief.parameter_cross_cov[s[hit]].transpose(0, 2, 1)
            full = f[:, :, :n] @ sigma_xx + f[:, :, n:] @ sigma_tx
            cross[hit] = full[:, :2, :2]
    known[todo] = True
    return cross, known
