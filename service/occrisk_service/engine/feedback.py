"""Closed-loop (LQG) belief propagation: a plan tracked by feedback on a filtered estimate.

The controls of a request become the nominal plan u_bar_t (t = 0..T-1) and the nominal
states x_bar_t follow from the noise-free model with the mean parameters theta_bar,
x_bar_0 = mu_0. The robot runs

    u_t = u_bar_t + L_t wrap(x_hat_t - x_bar_t),

with the heading component of the difference wrapped to (-pi, pi]. The LQR convention
is L_t = -K_t, K_t the usual LQR gain (so a state to the left of the plan is steered to
the right). The estimate x_hat_t comes from an extended Kalman filter:

- at t = 0 it is the request's belief: x_hat_0 = mu_0 with covariance Sigma_0 (the true
  x_0 ~ N(mu_0, Sigma_0)); no measurement update at t = 0;
- prediction with the commanded control and the mean parameters,
  x_hat^- = f(x_hat, u, theta_bar), P^- = F P F^T + diag(B M B^T + Q, 0);
- at every state t = k, 2k, ... <= T (k = ``update_every``) an update with the
  measurements of every sensor component that is *active* at t (see below).

Uncertain parameters are not estimated: the filter is a Schmidt ("consider") Kalman
filter over (x, theta) that carries Cov(x, theta) and Cov(theta) but never changes
theta's estimate, so its covariance stays honest about parameter uncertainty it cannot
remove. Without parameter uncertainty it is the plain EKF.

Active measurements. Whether a landmark is measured at state t is decided on the
nominal state x_bar_t, once, for the analytic and the Monte Carlo alike: a landmark
is measured when its nominal range is at most ``max_range`` (no limit when None) and,
if a ``field_of_view`` is given, its nominal bearing is within +-field_of_view / 2 (a
landmark behind the robot gives no measurement). A landmark at the nominal position is
never measured (bearing undefined). The schedule is deterministic, so the closed loop
stays linear-Gaussian to first order.

Analytic propagation (LQG-MP, van den Berg, Abbeel and Goldberg 2011). With the
deviations e_t = x_t - x_bar_t, e_hat_t = x_hat_t - x_bar_t and d = theta - theta_bar,
linearized along the nominal (A_t, B_t, P_t the Jacobians of f at (x_bar_t, u_bar_t,
theta_bar); H_t, R_t the active measurement Jacobian and noise at x_bar_t; K_t the
filter's gain along the nominal, from its a-priori covariance),

    e_{t+1}     = A e + B L e_hat + P d + B n + w
    e_hat_{t+1} = K H A e + (A + B L - K H A) e_hat + K H P d + K H (B n + w) + K v

with n ~ N(0, M), w ~ N(0, Q), v ~ N(0, R) and K = 0 when no update is due. The
covariance of z = (e, e_hat, d) is propagated exactly for this linear recursion; its
(e, e) block is the true-state covariance P_t, so the robot's belief is N(x_bar_t, P_t)
and every collision method uses it unchanged. The mean deviation is zero to first
order. For a linear model with linear measurements all of this is exact.

Without sensors (or no active measurement) K = 0, e_hat stays 0 and u_t = u_bar_t: the
loop corrects nothing and the belief equals the open-loop one.

Stability. ``spectral_radius[t]`` is that of A_t + B_t L_t, the transition of a
perfectly known state; above 1 the gain amplifies deviations at that step, and
:attr:`ClosedLoopBelief.warnings` says so (nothing is hidden or clipped).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInputError
from .gaussian import as_covariance, covariance_factor
from .motion import MotionModel
from .propagation import Belief, Uncertainty
from .sensors import range_bearing_jacobian

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: A gain destabilises the loop at a step when rho(A + B L) exceeds 1 by more than this.
STABILITY_TOLERANCE = 1e-9
#: Relative eigenvalue floor for a positive definite control cost.
DEFINITE_RTOL = 1e-12


def wrap_angle(angle: FloatArray) -> FloatArray:
    """Angles wrapped to (-pi, pi] (rad), any shape."""
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


# --------------------------------------------------------------------------- measurements


class MeasurementModel(Protocol):
    """A sensor as the filter sees it: ``size`` components, noise (size, size)."""

    @property
    def size(self) -> int: ...

    @property
    def noise(self) -> FloatArray: ...

    @property
    def angular(self) -> BoolArray:
        """(size,) True for components that are angles (innovations are wrapped)."""
        ...

    def measure(self, states: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Noise-free measurements (N, size) and Jacobians (N, size, n) at states (N, n)."""
        ...

    def active(self, nominal: FloatArray) -> BoolArray:
        """(T+1, size) which components are measured at each nominal state (T+1, n)."""
        ...


@dataclass(frozen=True, eq=False)
class LinearMeasurement:
    """y = C x + v, v ~ N(0, noise): e.g. a position fix; always active.

    Attributes
    ----------
    matrix : array (k, n)
        C.
    noise : array (k, k)
        Measurement noise covariance (units of y squared).
    """

    matrix: FloatArray
    noise: FloatArray

    @property
    def size(self) -> int:
        return int(self.matrix.shape[0])

    @property
    def angular(self) -> BoolArray:
        return np.zeros(self.size, dtype=bool)

    def measure(self, states: FloatArray) -> tuple[FloatArray, FloatArray]:
        jac = np.broadcast_to(self.matrix, (states.shape[0], *self.matrix.shape))
        return states @ self.matrix.T, jac

    def active(self, nominal: FloatArray) -> BoolArray:
        return np.ones((nominal.shape[0], self.size), dtype=bool)


@dataclass(frozen=True, eq=False)
class RangeBearingMeasurement:
    """Range (m) and bearing (rad) to each of ``landmarks`` (L, 2), components ordered
    (range_0, bearing_0, range_1, ...), each pair with noise ``landmark_noise`` (2, 2).

    The bearing is relative to the heading (state ``heading_index``), world-frame for a
    model without one. ``max_range`` (m) and ``field_of_view`` (rad, full width centred
    on the heading) limit which landmarks are measured, judged on the nominal state
    (module docstring); None is no limit.
    """

    landmarks: FloatArray
    landmark_noise: FloatArray
    heading_index: int | None
    max_range: float | None = None
    field_of_view: float | None = None

    @property
    def size(self) -> int:
        return 2 * int(self.landmarks.shape[0])

    @property
    def angular(self) -> BoolArray:
        return np.tile([False, True], self.landmarks.shape[0])

    @property
    def noise(self) -> FloatArray:
        """(2L, 2L): ``landmark_noise`` per landmark, landmarks independent."""
        return np.asarray(np.kron(np.eye(self.landmarks.shape[0]), self.landmark_noise), float)

    def measure(self, states: FloatArray) -> tuple[FloatArray, FloatArray]:
        values, jac, _ = range_bearing_jacobian(self.landmarks, states, self.heading_index)
        count, n = states.shape
        return values.reshape(count, self.size), jac.reshape(count, self.size, n)

    def active(self, nominal: FloatArray) -> BoolArray:
        values, _, r2 = range_bearing_jacobian(self.landmarks, nominal, self.heading_index)
        seen = r2 > 0
        if self.max_range is not None:
            seen &= r2 <= self.max_range**2
        if self.field_of_view is not None:
            seen &= np.abs(values[..., 1]) <= 0.5 * self.field_of_view
        return np.repeat(seen, 2, axis=1)


@dataclass(frozen=True, eq=False)
class _Stacked:
    """All sensors as one measurement vector; noise block-diagonal (sensors independent)."""

    parts: tuple[MeasurementModel, ...]
    size: int
    noise: FloatArray
    angular: BoolArray

    @classmethod
    def of(cls, parts: tuple[MeasurementModel, ...]) -> _Stacked:
        sizes = [p.size for p in parts]
        noise = np.zeros((sum(sizes), sum(sizes)))
        at = 0
        for p, k in zip(parts, sizes, strict=True):
            noise[at : at + k, at : at + k] = p.noise
            at += k
        angular = np.concatenate([p.angular for p in parts]) if parts else np.zeros(0, bool)
        return cls(parts, sum(sizes), noise, angular)

    def measure(self, states: FloatArray) -> tuple[FloatArray, FloatArray]:
        if not self.parts:
            return np.zeros((states.shape[0], 0)), np.zeros((states.shape[0], 0, states.shape[1]))
        found = [p.measure(states) for p in self.parts]
        return np.concatenate([v for v, _ in found], axis=1), np.concatenate(
            [j for _, j in found], axis=1
        )

    def active(self, nominal: FloatArray) -> BoolArray:
        if not self.parts:
            return np.zeros((nominal.shape[0], 0), dtype=bool)
        return np.concatenate([p.active(nominal) for p in self.parts], axis=1)


def measurement_schedule(
    measurements: tuple[MeasurementModel, ...], nominal: FloatArray, update_every: int
) -> BoolArray:
    """Which stacked measurement components update the filter at each state.

    Parameters
    ----------
    measurements : tuple of MeasurementModel
    nominal : array (T+1, n)
        Nominal states.
    update_every : int
        k >= 1: updates at t = k, 2k, ... <= T; never at t = 0.

    Returns
    -------
    array (T+1, K) of bool
        K the total number of components, in sensor order.
    """
    mask = _Stacked.of(measurements).active(nominal).copy()
    due = np.arange(nominal.shape[0]) % update_every == 0
    due[0] = False
    mask[~due] = False
    return mask


# --------------------------------------------------------------------------- the filter


def _filter_predict(
    model: MotionModel,
    uncertainty: Uncertainty,
    estimate: FloatArray,
    cov: FloatArray,
    control: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """EKF (Schmidt) prediction of estimates (N, n) and covariances (N, n+q, n+q) with
    the commanded controls (N, m) and the mean parameters; q = p carries the parameter
    blocks, q = 0 (covariances (N, n, n)) drops them when they are zero throughout."""
    n, p = model.n_state, uncertainty.parameter_mean.shape[0]
    theta = np.broadcast_to(uncertainty.parameter_mean, (estimate.shape[0], p))
    jac = model.jacobians(estimate, control, theta)
    f = np.broadcast_to(np.eye(cov.shape[-1]), cov.shape).copy()
    f[:, :n, :n] = jac.state
    if cov.shape[-1] > n:
        f[:, :n, n:] = jac.parameters
    predicted = f @ cov @ f.transpose(0, 2, 1)
    b = jac.control
    predicted[:, :n, :n] += b @ uncertainty.control_noise @ b.transpose(0, 2, 1)
    predicted[:, :n, :n] += uncertainty.process_noise
    return model.step(estimate, control, theta), 0.5 * (predicted + predicted.transpose(0, 2, 1))


def _filter_gain(cov: FloatArray, jac: FloatArray, noise: FloatArray, n: int) -> FloatArray:
    """Kalman gains (N, n, k) of the state for a-priori covariances (N, n+p, n+p),
    measurement Jacobians (N, k, n) and noise (k, k).

    The innovation covariance S is solved by Cholesky when every S is positive definite
    (the usual case, 3x faster than a pseudo-inverse); otherwise (exact measurements of a
    known state make S singular) by the pseudo-inverse, which is no error."""
    pxx = cov[:, :n, :n]
    hp = jac @ pxx  # (N, k, n) = (P H^T)^T
    s = hp @ jac.transpose(0, 2, 1) + noise
    s = 0.5 * (s + s.transpose(0, 2, 1))
    if not np.all(np.isfinite(s)):
        # An overflowed belief: its non-finite result is refused where it is reported.
        return np.full(hp.transpose(0, 2, 1).shape, np.nan)
    try:
        np.linalg.cholesky(s)
    except np.linalg.LinAlgError:
        gain: FloatArray = hp.transpose(0, 2, 1) @ np.linalg.pinv(s, hermitian=True)
        return gain
    return np.asarray(np.linalg.solve(s, hp).transpose(0, 2, 1), dtype=np.float64)


def _filter_update_cov(cov: FloatArray, gain: FloatArray, jac: FloatArray, n: int) -> FloatArray:
    """Schmidt update: rows of x change by -K H [Pxx Pxt]; the parameter block does not."""
    out = cov.copy()
    out[:, :n, :] -= gain @ (jac @ cov[:, :n, :])
    out[:, :, :n] = out[:, :n, :].transpose(0, 2, 1)
    return 0.5 * (out + out.transpose(0, 2, 1))


def _initial_filter_cov(uncertainty: Uncertainty, count: int, consider: bool = True) -> FloatArray:
    """Filter covariances (count, n+p, n+p) at t = 0, or (count, n, n) without
    ``consider`` (valid when the parameters are known: their blocks stay 0)."""
    n, p = uncertainty.mean0.shape[0], uncertainty.parameter_mean.shape[0]
    cov = np.zeros((count, n + p, n + p) if consider else (count, n, n))
    cov[:, :n, :n] = uncertainty.cov0
    if consider:
        cov[:, n:, n:] = uncertainty.parameter_cov
    return cov


# --------------------------------------------------------------------------- gains


def nominal_states(
    model: MotionModel, uncertainty: Uncertainty, controls: FloatArray
) -> FloatArray:
    """Noise-free states (T+1, n) from mu_0 under ``controls`` (T, m) and theta_bar."""
    steps = controls.shape[0]
    out = np.empty((steps + 1, model.n_state))
    out[0] = uncertainty.mean0
    theta = uncertainty.parameter_mean[None]
    for t in range(steps):
        out[t + 1] = model.step(out[t : t + 1], controls[t : t + 1], theta)[0]
    return out


def _nominal_jacobians(
    model: MotionModel, uncertainty: Uncertainty, nominal: FloatArray, controls: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A (T, n, n), B (T, n, m), P (T, n, p) along the nominal."""
    theta = np.broadcast_to(
        uncertainty.parameter_mean, (controls.shape[0], _n_parameters(uncertainty))
    )
    jac = model.jacobians(nominal[:-1], controls, theta)
    return np.asarray(jac.state), np.asarray(jac.control), np.asarray(jac.parameters)


def _n_parameters(uncertainty: Uncertainty) -> int:
    """Number of model parameters p."""
    return int(uncertainty.parameter_mean.shape[0])


def _positive_definite(value: FloatArray, size: int, name: str) -> FloatArray:
    matrix = as_covariance(value, size, name)
    eig = np.linalg.eigvalsh(matrix)
    if not eig[0] > DEFINITE_RTOL * max(abs(eig[-1]), np.finfo(float).tiny):
        raise InvalidInputError(
            f"must be positive definite (LQR divides by it); smallest eigenvalue {eig[0]:.3g}",
            (name,),
        )
    return matrix


def lqr_gains(
    model: MotionModel,
    uncertainty: Uncertainty,
    controls: FloatArray,
    state_cost: FloatArray,
    control_cost: FloatArray,
    terminal_cost: FloatArray | None = None,
) -> FloatArray:
    """Finite-horizon, time-varying LQR gains along the nominal (backward Riccati).

    Minimises sum_{t<T} (e_t^T W e_t + v_t^T U v_t) + e_T^T W_T e_T for the linearized
    deviation dynamics e_{t+1} = A_t e_t + B_t v_t along the nominal trajectory:

        S_T = W_T,  K_t = (U + B^T S_{t+1} B)^{-1} B^T S_{t+1} A,
        S_t = W + A^T S_{t+1} (A - B K_t),  L_t = -K_t.

    Parameters
    ----------
    model : MotionModel
    uncertainty : Uncertainty
        Its mean0 and parameter_mean define the nominal.
    controls : array (T, m)
        Nominal controls.
    state_cost : array (n, n)
        W, symmetric PSD (``loc`` ``("feedback", "state_cost")``).
    control_cost : array (m, m)
        U, symmetric positive definite (``("feedback", "control_cost")``).
    terminal_cost : array (n, n), optional
        W_T (PSD); ``state_cost`` when None.

    Returns
    -------
    array (T, m, n)
        L_t, with u_t = u_bar_t + L_t (x_hat_t - x_bar_t) (units control / state).

    Raises
    ------
    InvalidInputError
        For a cost of the wrong shape, not finite, not symmetric PSD, or a control cost
        that is not positive definite.
    """
    n, m = model.n_state, model.n_control
    w = as_covariance(state_cost, n, "state_cost")
    u_cost = _positive_definite(control_cost, m, "control_cost")
    w_end = w if terminal_cost is None else as_covariance(terminal_cost, n, "terminal_cost")
    nominal = nominal_states(model, uncertainty, controls)
    a, b, _ = _nominal_jacobians(model, uncertainty, nominal, controls)
    steps = controls.shape[0]
    gains = np.empty((steps, m, n))
    s = w_end
    for t in range(steps - 1, -1, -1):
        bs = b[t].T @ s
        k = np.linalg.solve(u_cost + bs @ b[t], bs @ a[t])
        s = w + a[t].T @ s @ (a[t] - b[t] @ k)
        s = 0.5 * (s + s.T)
        gains[t] = -k
    return gains


def as_gains(value: FloatArray, steps: int, n_control: int, n_state: int) -> FloatArray:
    """Validate given gains: shape (T, m, n), finite (``loc`` ``("feedback", "gain")``)."""
    gains = np.asarray(value, dtype=float)
    if gains.shape != (steps, n_control, n_state):
        raise InvalidInputError(
            f"must have shape (T, m, n) = ({steps}, {n_control}, {n_state}) (one m x n gain "
            f"per control), got {gains.shape}",
            ("gain",),
        )
    if not np.all(np.isfinite(gains)):
        raise InvalidInputError("must contain only finite numbers", ("gain",))
    return gains


@dataclass(frozen=True, eq=False)
class Feedback:
    """How the robot closes the loop: given gains, or LQR costs (gains computed along
    the nominal of each plan), and the filter's update period.

    Build with :func:`feedback_of` (validated). Exactly one of ``gain`` and
    ``control_cost`` is set.

    Attributes
    ----------
    gain : array (T, m, n) or None
        L_t as given (its T is checked against the controls by :meth:`gains`).
    state_cost, control_cost, terminal_cost : array or None
        LQR weights W (n, n), U (m, m), W_T (n, n; None: W).
    update_every : int
        Filter updates at t = k, 2k, ...
    """

    gain: FloatArray | None
    state_cost: FloatArray | None
    control_cost: FloatArray | None
    terminal_cost: FloatArray | None
    update_every: int = 1

    def gains(
        self, model: MotionModel, uncertainty: Uncertainty, controls: FloatArray
    ) -> FloatArray:
        """L_t (T, m, n) for the plan ``controls`` (T, m).

        Raises
        ------
        InvalidInputError
            Given gains whose T differs from the plan's (``loc`` ``("gain",)``).
        """
        if self.gain is not None:
            return as_gains(self.gain, controls.shape[0], model.n_control, model.n_state)
        assert self.state_cost is not None and self.control_cost is not None
        return lqr_gains(
            model, uncertainty, controls, self.state_cost, self.control_cost, self.terminal_cost
        )


def feedback_of(
    n_state: int,
    n_control: int,
    *,
    gain: FloatArray | None = None,
    state_cost: FloatArray | None = None,
    control_cost: FloatArray | None = None,
    terminal_cost: FloatArray | None = None,
    update_every: int = 1,
) -> Feedback:
    """Validate a feedback specification (``loc`` is the offending argument's name).

    Given gains must be (T, m, n) and finite (T is checked with the controls); LQR needs
    ``state_cost`` (n, n) symmetric PSD and ``control_cost`` (m, m) symmetric positive
    definite; ``terminal_cost`` (n, n) PSD is optional.
    """
    if update_every < 1:
        raise InvalidInputError(f"must be >= 1, got {update_every}", ("update_every",))
    if gain is not None:
        if state_cost is not None or control_cost is not None or terminal_cost is not None:
            raise InvalidInputError("give either gains or LQR costs, not both", ("state_cost",))
        g = np.asarray(gain, dtype=float)
        if g.ndim != 3 or g.shape[1:] != (n_control, n_state):
            raise InvalidInputError(
                f"must have shape (T, m, n) = (T, {n_control}, {n_state}), got {g.shape}",
                ("gain",),
            )
        return Feedback(as_gains(g, g.shape[0], n_control, n_state), None, None, None, update_every)
    if state_cost is None:
        raise InvalidInputError("LQR needs state_cost (n x n)", ("state_cost",))
    if control_cost is None:
        raise InvalidInputError("LQR needs control_cost (m x m)", ("control_cost",))
    w = as_covariance(state_cost, n_state, "state_cost")
    u = _positive_definite(control_cost, n_control, "control_cost")
    w_end = (
        None if terminal_cost is None else as_covariance(terminal_cost, n_state, "terminal_cost")
    )
    return Feedback(None, w, u, w_end, update_every)


# --------------------------------------------------------------------------- analytic


@dataclass(frozen=True)
class ClosedLoopBelief:
    """The LQG-MP distribution along the plan, states t = 0..T.

    Attributes
    ----------
    nominal : array (T+1, n)
        x_bar_t, the first-order mean of both the true state and the estimate.
    cov : array (T+1, n, n)
        Covariance of the true state (state units squared).
    parameter_cross_cov : array (T+1, n, p)
        Cov(x_t, theta).
    estimate_cov : array (T+1, n, n)
        Cov(x_hat_t): how far the estimate itself wanders from the plan.
    estimator_cov : array (T+1, n, n)
        The filter's own (a-posteriori) error covariance of the state along the
        nominal; equals Cov(x_t - x_hat_t) of the linearized loop.
    joint_cov : array (T+1, 2n+p, 2n+p)
        Covariance of (x - x_bar, x_hat - x_bar, theta - theta_bar).
    gains : array (T, m, n)
        L_t.
    spectral_radius : array (T,)
        rho(A_t + B_t L_t).
    warnings : list of (code, message)
        ``feedback_unstable`` (some rho > 1) and ``feedback_without_measurements`` (no
        filter update along the plan: closed loop = open loop).
    measured : array (T+1, K) of bool
        Measurement components used at each state.
    exact : bool
        True when the model and every measurement are linear.
    lag_cov : array (T, n, n) or None
        Cov(x_{t+1}, x_t) of the true state: the state block of F_t joint_t (the noises
        of step t are independent of the joint state at t), exact for a linear loop.
    """

    nominal: FloatArray
    cov: FloatArray
    parameter_cross_cov: FloatArray
    estimate_cov: FloatArray
    estimator_cov: FloatArray
    joint_cov: FloatArray
    gains: FloatArray
    spectral_radius: FloatArray
    measured: BoolArray
    exact: bool
    warnings: list[tuple[str, str]] = field(default_factory=list)
    lag_cov: FloatArray | None = None

    def belief(self) -> Belief:
        """The true-state belief N(x_bar_t, cov_t) for the collision methods."""
        return Belief(
            self.nominal,
            self.cov,
            self.parameter_cross_cov,
            exact=self.exact,
            lag_cov=self.lag_cov,
        )


def closed_loop_belief(
    model: MotionModel,
    uncertainty: Uncertainty,
    controls: FloatArray,
    gains: FloatArray,
    measurements: tuple[MeasurementModel, ...] = (),
    update_every: int = 1,
) -> ClosedLoopBelief:
    """LQG-MP propagation of the joint Gaussian of true state and estimate.

    Parameters
    ----------
    model : MotionModel
    uncertainty : Uncertainty
        Initial belief (the estimate at t = 0), noises, parameter distribution.
    controls : array (T, m)
        Nominal controls u_bar.
    gains : array (T, m, n)
        L_t (e.g. from :func:`lqr_gains`).
    measurements : tuple of MeasurementModel
        The sensors the filter uses.
    update_every : int
        Update the filter at t = k, 2k, ... (k >= 1).

    Returns
    -------
    ClosedLoopBelief
    """
    if update_every < 1:
        raise InvalidInputError(f"must be >= 1, got {update_every}", ("update_every",))
    n, p = model.n_state, _n_parameters(uncertainty)
    steps = controls.shape[0]
    nominal = nominal_states(model, uncertainty, controls)
    a, b, par = _nominal_jacobians(model, uncertainty, nominal, controls)
    stacked = _Stacked.of(measurements)
    schedule = measurement_schedule(measurements, nominal, update_every)
    noise_w = b @ uncertainty.control_noise @ b.transpose(0, 2, 1) + uncertainty.process_noise
    d = 2 * n + p
    joint = np.zeros((steps + 1, d, d))
    joint[0, :n, :n] = uncertainty.cov0
    joint[0, 2 * n :, 2 * n :] = uncertainty.parameter_cov
    filt = np.empty((steps + 1, n + p, n + p))
    filt[0] = _initial_filter_cov(uncertainty, 1)[0]
    radius = np.empty(steps)
    lags = np.empty((steps, n, n))
    eye = np.eye(n)
    for t in range(steps):
        x_bar, u_bar = nominal[t : t + 1], controls[t : t + 1]
        _, prior = _filter_predict(model, uncertainty, x_bar, filt[t : t + 1], u_bar)
        closed = a[t] + b[t] @ gains[t]
        finite = np.all(np.isfinite(closed))
        radius[t] = float(np.max(np.abs(np.linalg.eigvals(closed)))) if finite else np.inf
        used = np.flatnonzero(schedule[t + 1])
        if used.size:
            _, h_all = stacked.measure(nominal[t + 1 : t + 2])
            h = h_all[:, used]
            r = stacked.noise[np.ix_(used, used)]
            k_gain = _filter_gain(prior, h, r, n)
            filt[t + 1] = _filter_update_cov(prior, k_gain, h, n)[0]
            kh, k0 = k_gain[0] @ h[0], k_gain[0]
        else:
            filt[t + 1] = prior[0]
            kh, k0, r = np.zeros((n, n)), np.zeros((n, 0)), np.zeros((0, 0))
        f = np.eye(d)
        f[:n, :n] = a[t]
        f[:n, n : 2 * n] = b[t] @ gains[t]
        f[:n, 2 * n :] = par[t]
        f[n : 2 * n, :n] = kh @ a[t]
        f[n : 2 * n, n : 2 * n] = closed - kh @ a[t]
        f[n : 2 * n, 2 * n :] = kh @ par[t]
        g = np.zeros((d, n))
        g[:n] = eye
        g[n : 2 * n] = kh
        gk = np.zeros((d, k0.shape[1]))
        gk[n : 2 * n] = k0
        # Cov(z_{t+1}, z_t) = F joint_t: the noises of step t are independent of z_t.
        lag = f @ joint[t]
        lags[t] = lag[:n, :n]
        nxt = lag @ f.T + g @ noise_w[t] @ g.T + gk @ r @ gk.T
        joint[t + 1] = 0.5 * (nxt + nxt.T)
    warnings: list[tuple[str, str]] = []
    unstable = np.flatnonzero(radius > 1 + STABILITY_TOLERANCE)
    if unstable.size:
        warnings.append(
            (
                "feedback_unstable",
                f"the feedback gain destabilises the loop at {unstable.size} of {steps} steps "
                f"(spectral radius of A + B L up to {radius.max():.4g} > 1, first at t = "
                f"{int(unstable[0])}): deviations from the plan grow there",
            )
        )
    if stacked.size == 0 or not schedule.any():
        warnings.append(
            (
                "feedback_without_measurements",
                "no measurement updates the filter along the plan: the estimate follows the "
                "model, the feedback corrects nothing and the belief equals the open-loop one",
            )
        )
    return ClosedLoopBelief(
        nominal=nominal,
        cov=joint[:, :n, :n].copy(),
        parameter_cross_cov=joint[:, :n, 2 * n :].copy(),
        estimate_cov=joint[:, n : 2 * n, n : 2 * n].copy(),
        estimator_cov=filt[:, :n, :n].copy(),
        joint_cov=joint,
        gains=gains,
        spectral_radius=radius,
        measured=schedule,
        exact=model.linear and all(isinstance(m, LinearMeasurement) for m in measurements),
        warnings=warnings,
        lag_cov=lags,
    )


# --------------------------------------------------------------------------- Monte Carlo


@dataclass(frozen=True)
class ClosedLoopNormals:
    """Standard normals of N closed-loop trajectories with T steps.

    Attributes
    ----------
    initial : array (N, n)
        Of the true initial state.
    parameters : array (N, p)
        Of the parameters (drawn once per trajectory).
    control : array (T, N, m) or None
        Of the control noise at each step (None: M = 0, nothing drawn).
    process : array (T, N, n) or None
        Of the process noise.
    measurement : tuple of array (T, N, k_j) or None
        Of sensor j's noise at states t = 1..T (``[t - 1]`` for state t), every
        component whether or not it is active, so a number depends only on the sensor,
        sample and state; None for a noise-free sensor.
    """

    initial: FloatArray
    parameters: FloatArray
    control: FloatArray | None
    process: FloatArray | None
    measurement: tuple[FloatArray | None, ...]


@dataclass(frozen=True)
class ClosedLoopSamples:
    """Sampled closed-loop trajectories: ``states`` and ``estimates`` (N, T+1, n),
    ``parameters`` (N, p)."""

    states: FloatArray
    estimates: FloatArray
    parameters: FloatArray


def simulate_closed_loop(
    model: MotionModel,
    uncertainty: Uncertainty,
    controls: FloatArray,
    gains: FloatArray,
    normals: ClosedLoopNormals,
    measurements: tuple[MeasurementModel, ...] = (),
    update_every: int = 1,
) -> ClosedLoopSamples:
    """Simulate true state, measurements, filter and controller for N trajectories.

    Vectorized over samples (one loop over steps). Each trajectory runs its own EKF,
    linearized at its own estimate (the analytic propagation linearizes at the nominal
    instead: the difference is its linearization error):

        x_0 = mu_0 + F_0 z,  theta = theta_bar + F_theta z,  x_hat_0 = mu_0,
        u_t = u_bar_t + L_t wrap(x_hat_t - x_bar_t),
        x_{t+1} = f(x_t, u_t + n_t, theta) + w_t,
        y_{t+1} = h(x_{t+1}) + v_{t+1}  (active components, :func:`measurement_schedule`),
        x_hat_{t+1} = EKF(x_hat_t, u_t, y_{t+1}) with theta_bar,

    F the symmetric PSD factors of the covariances (:func:`gaussian.covariance_factor`).

    Parameters
    ----------
    model, uncertainty, controls, gains, measurements, update_every
        As :func:`closed_loop_belief`.
    normals : ClosedLoopNormals
        The standard normals; N is ``normals.initial.shape[0]``.

    Returns
    -------
    ClosedLoopSamples
    """
    n = model.n_state
    steps, count = controls.shape[0], normals.initial.shape[0]
    nominal = nominal_states(model, uncertainty, controls)
    stacked = _Stacked.of(measurements)
    schedule = measurement_schedule(measurements, nominal, update_every)
    factors = [covariance_factor(s.noise) for s in measurements]
    control_factor = covariance_factor(uncertainty.control_noise)
    process_factor = covariance_factor(uncertainty.process_noise)
    states = np.empty((count, steps + 1, n))
    estimates = np.empty((count, steps + 1, n))
    states[:, 0] = uncertainty.mean0 + normals.initial @ covariance_factor(uncertainty.cov0).T
    parameters = (
        uncertainty.parameter_mean
        + normals.parameters @ covariance_factor(uncertainty.parameter_cov).T
    )
    estimates[:, 0] = uncertainty.mean0
    # Known parameters: the filter's parameter blocks stay 0, so carry n x n only.
    filt = _initial_filter_cov(uncertainty, count, bool(np.any(uncertainty.parameter_cov)))
    h_index = model.heading_index
    for t in range(steps):
        deviation = estimates[:, t] - nominal[t]
        if h_index is not None:
            deviation[:, h_index] = wrap_angle(deviation[:, h_index])
        command = controls[t] + deviation @ gains[t].T
        actual = command
        if normals.control is not None:
            actual = command + normals.control[t] @ control_factor.T
        x = model.step(states[:, t], actual, parameters)
        if normals.process is not None:
            x = x + normals.process[t] @ process_factor.T
        states[:, t + 1] = x
        prior_mean, prior = _filter_predict(model, uncertainty, estimates[:, t], filt, command)
        used = np.flatnonzero(schedule[t + 1])
        if not used.size:
            estimates[:, t + 1], filt = prior_mean, prior
            continue
        truth, _ = stacked.measure(x)
        noise = np.zeros((count, stacked.size))
        at = 0
        for s, factor, z in zip(measurements, factors, normals.measurement, strict=True):
            if z is not None:
                noise[:, at : at + s.size] = z[t] @ factor.T
            at += s.size
        predicted, h_all = stacked.measure(prior_mean)
        innovation = (truth + noise - predicted)[:, used]
        angles = stacked.angular[used]
        innovation[:, angles] = wrap_angle(innovation[:, angles])
        h = h_all[:, used]
        gain = _filter_gain(prior, h, stacked.noise[np.ix_(used, used)], n)
        estimates[:, t + 1] = prior_mean + np.einsum("snk,sk->sn", gain, innovation)
        filt = _filter_update_cov(prior, gain, h, n)
    return ClosedLoopSamples(states, estimates, parameters)
