"""Moving obstacles: the centre's distribution at every state, and sampled centres.

A static obstacle's centre c ~ N(c_hat, Sigma_c) is the same at every state. A moving
obstacle's centre c_t at state t = 0..T (time t dt, dt the robot's time step) follows
one of two motion models.

Constant velocity (:class:`ConstantVelocity`)::

    c_t = c_0 + t dt v + w_0 + ... + w_{t-1},    w_k ~ N(0, Q) independent,

with (c_0, v) jointly Gaussian: c_0 ~ N(c_hat, Sigma_c) (the obstacle's own mean and
cov), v ~ N(v_bar, Sigma_v), Cov(c_0, v) = Sigma_cv. The velocity, like c_0, is
epistemic: drawn ONCE per sampled trajectory; the walk w_k anew at every step. So

    E[c_t]   = c_hat + t dt v_bar,
    Cov(c_t) = Sigma_c + t dt (Sigma_cv + Sigma_cv^T) + t^2 dt^2 Sigma_v + t Q.

Track (:class:`Track`): a predictor's Gaussian per state, c_t ~ N(m_t, S_t), t = 0..T
(exactly T+1 of them). The per-state marginals are all the analytic methods use. The
Monte Carlo needs a joint model, and consecutive states of a track are not
independent (a pedestrian that is ahead of its prediction at t is still ahead at
t + dt). Default ``correlated``: one standard normal z per sampled trajectory,

    c_t = m_t + S_t^{1/2} z        (S_t^{1/2} the symmetric PSD square root),

so the deviation from the prediction persists along the trajectory
(Cov(c_s, c_t) = S_s^{1/2} S_t^{1/2}; for a track whose covariances are multiples of
one matrix that is perfect correlation). ``independent``, only if the caller says
so: a fresh z_t at every state (Cov(c_s, c_t) = 0 for s != t). Both have the same
per-state marginals, hence the same analytic numbers; the trajectory probability of
record differs (usually the independent one is larger: it re-rolls the obstacle's
deviation at every state).

With the robot's position p_t ~ N(mu_t, Sigma_t) independent of the obstacle, the
relative position at state t is exactly r_t = p_t - c_t ~ N(mu_t - E[c_t],
Sigma_t + Cov(c_t)) (lesson, problem 5): every per-state method (disc integral,
polygon integrals, bounds) applies unchanged.

Orientation: the obstacle's shape keeps a fixed yaw along the trajectory (it
translates, it does not turn). For constant velocity the caller may ask for the
shape's body x axis to point along the MEAN velocity (:func:`velocity_heading`),
a fixed yaw too: a sampled velocity does not turn the shape.

Randomness: :func:`sample_centres` turns given standard normals into centres; the
caller draws them from the obstacle's own streams, c_0's from the same stream and
with the same factor (:func:`gaussian.covariance_factor`) as a static obstacle's
centre, so a constant-velocity obstacle with zero velocity and no walk samples the
very centres of the static one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError
from .gaussian import as_covariance, as_planar_gaussians, covariance_factor

FloatArray = NDArray[np.float64]
Loc = tuple[str | int, ...]

#: Relative eigenvalue cut-off of the pseudo-inverse of Sigma_c in the velocity's
#: regression on c_0 (directions of Sigma_c below it carry no information about v).
PINV_RTOL = 1e-12

MOVING_NOTE = (
    "; the obstacle moves: its centre at each state is the Gaussian of its motion model "
    "(E[c_t], Cov(c_t)), independent of the robot, so the relative position is "
    "N(mu_t - E[c_t], Sigma_t + Cov(c_t)) exactly"
)


@dataclass(frozen=True, eq=False)
class ConstantVelocity:
    """Constant-velocity motion c_t = c_0 + t dt v + sum_{k<t} w_k; build it with
    :func:`constant_velocity` (which validates and factorises).

    Attributes
    ----------
    velocity_mean : array (2,)
        v_bar (m/s).
    velocity_cov : array (2, 2)
        Sigma_v (m^2/s^2).
    position_velocity_cov : array (2, 2)
        Sigma_cv = Cov(c_0, v), rows for c_0 (m^2/s).
    process_noise : array (2, 2)
        Q, covariance of the walk w_k per step (m^2).
    gain : array (2, 2)
        K = Sigma_cv^T Sigma_c^+: E[v | c_0] = v_bar + K (c_0 - c_hat) (1/s).
    velocity_factor : array (2, 2)
        A factor of the conditional covariance Sigma_v - K Sigma_cv (m/s).
    noise_factor : array (2, 2)
        A factor of Q (m).
    """

    velocity_mean: FloatArray
    velocity_cov: FloatArray
    position_velocity_cov: FloatArray
    process_noise: FloatArray
    gain: FloatArray
    velocity_factor: FloatArray
    noise_factor: FloatArray

    @property
    def random_velocity(self) -> bool:
        """Whether v is random (Sigma_v != 0): then it needs its own normals."""
        return bool(np.any(self.velocity_cov != 0.0))

    @property
    def walks(self) -> bool:
        """Whether the walk w_k is present (Q != 0): then it needs per-step normals."""
        return bool(np.any(self.process_noise != 0.0))


@dataclass(frozen=True, eq=False)
class Track:
    """A predicted track c_t ~ N(mean[t], cov[t]); build it with :func:`track`.

    Attributes
    ----------
    mean : array (L, 2)
        Centre means (m), one per state t = 0..L-1 (L must be T+1 when used).
    cov : array (L, 2, 2)
        Centre covariances (m^2).
    independent : bool
        False (default): one standard normal per trajectory drives every state;
        True: a fresh one at every state.
    roots : array (L, 2, 2)
        Symmetric PSD square roots of ``cov`` (m).
    """

    mean: FloatArray
    cov: FloatArray
    independent: bool
    roots: FloatArray


Motion = ConstantVelocity | Track


@dataclass(frozen=True)
class MotionNormals:
    """Standard normals of one moving obstacle for N sampled trajectories.

    Attributes
    ----------
    centre : array (N, 2)
        Drawn once per trajectory: c_0 (constant velocity) or the track's z.
    velocity : array (N, 2) or None
        Drawn once per trajectory: v given c_0. Needed when
        :attr:`ConstantVelocity.random_velocity`.
    steps : array (T, N, 2) or None
        Drawn anew at every step: the walk w_0..w_{T-1} (constant velocity with Q) or
        the track's z_1..z_T (an independent track; z_0 is ``centre``).
    """

    centre: FloatArray
    velocity: FloatArray | None = None
    steps: FloatArray | None = None


def needs_normals(motion: Motion) -> tuple[bool, bool]:
    """Which optional normals of :class:`MotionNormals` ``motion`` uses.

    Returns
    -------
    velocity, steps : bool
    """
    if isinstance(motion, Track):
        return False, motion.independent
    return motion.random_velocity, motion.walks


def _matrix(value: ArrayLike, loc: Loc) -> FloatArray:
    """A finite 2 x 2 matrix (not necessarily symmetric)."""
    m = np.asarray(value, dtype=float)
    if m.shape != (2, 2):
        raise InvalidInputError(f"must have shape (2, 2), got {m.shape}", loc)
    if not np.all(np.isfinite(m)):
        raise InvalidInputError("must contain only finite numbers", loc)
    return m


def _covariance(value: ArrayLike, loc: Loc) -> FloatArray:
    """:func:`gaussian.as_covariance` with the error at ``loc``."""
    try:
        return as_covariance(value, 2, "cov")
    except InvalidInputError as exc:
        raise InvalidInputError(exc.message, loc) from None


def constant_velocity(
    centre_cov: FloatArray,
    velocity_mean: ArrayLike,
    velocity_cov: ArrayLike | None = None,
    position_velocity_cov: ArrayLike | None = None,
    process_noise: ArrayLike | None = None,
    loc: Loc = ("motion",),
) -> ConstantVelocity:
    """Validate and factorise a constant-velocity motion.

    Parameters
    ----------
    centre_cov : array (2, 2)
        Sigma_c, the obstacle centre's covariance at t = 0 (m^2), already validated.
    velocity_mean : array_like (2,)
        v_bar (m/s).
    velocity_cov : array_like (2, 2), optional
        Sigma_v (m^2/s^2); default 0 (a known velocity).
    position_velocity_cov : array_like (2, 2), optional
        Sigma_cv = Cov(c_0, v) (m^2/s), rows for c_0; default 0. The joint covariance
        [[Sigma_c, Sigma_cv], [Sigma_cv^T, Sigma_v]] must be PSD.
    process_noise : array_like (2, 2), optional
        Q per step (m^2); default 0.
    loc : tuple
        Where the motion lives, prefixed to every error's ``loc``.

    Raises
    ------
    InvalidInputError
        ``loc + ("velocity", "mean")``, ``("velocity", "cov")``,
        ``("position_velocity_cov",)`` or ``("process_noise",)``: a wrong shape, a
        non-finite entry, a matrix that is not symmetric PSD (the joint one for
        ``position_velocity_cov``).
    """
    v = np.asarray(velocity_mean, dtype=float)
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        raise InvalidInputError(
            f"must be 2 finite numbers (m/s), got shape {v.shape}", (*loc, "velocity", "mean")
        )
    zero = np.zeros((2, 2))
    sv = zero if velocity_cov is None else _covariance(velocity_cov, (*loc, "velocity", "cov"))
    q = zero if process_noise is None else _covariance(process_noise, (*loc, "process_noise"))
    scv = zero
    if position_velocity_cov is not None:
        where = (*loc, "position_velocity_cov")
        scv = _matrix(position_velocity_cov, where)
        joint = np.block([[centre_cov, scv], [scv.T, sv]])
        try:
            as_covariance(joint, 4, "cov")
        except InvalidInputError as exc:
            raise InvalidInputError(
                "the joint covariance [[cov, position_velocity_cov], "
                f"[position_velocity_cov^T, velocity.cov]] {exc.message}",
                where,
            ) from None
    # v | c_0 ~ N(v_bar + K (c_0 - c_hat), Sigma_v - K Sigma_cv), K = Sigma_cv^T Sigma_c^+.
    gain = scv.T @ np.linalg.pinv(centre_cov, rcond=PINV_RTOL, hermitian=True)
    schur = sv - gain @ scv
    schur = 0.5 * (schur + schur.T)
    return ConstantVelocity(v, sv, scv, q, gain, covariance_factor(schur), covariance_factor(q))


def track(
    mean: ArrayLike, cov: ArrayLike, *, independent: bool = False, loc: Loc = ("motion",)
) -> Track:
    """Validate a predicted track and take the square roots of its covariances.

    Parameters
    ----------
    mean : array_like (L, 2)
        Centre means (m), L >= 1.
    cov : array_like (L, 2, 2)
        Centre covariances (m^2), each symmetric PSD.
    independent : bool
        See :class:`Track`.
    loc : tuple
        Prefixed to every error's ``loc``.

    Raises
    ------
    InvalidInputError
        ``loc + ("mean",)`` or ``loc + ("cov",)`` (the message names the state).
    """
    try:
        m, s = as_planar_gaussians(mean, cov)
    except InvalidInputError as exc:
        raise InvalidInputError(exc.message, (*loc, *exc.loc)) from None
    if m.shape[0] == 0:
        raise InvalidInputError("must have one entry per state t = 0..T, got none", (*loc, "mean"))
    return Track(m, s, independent, symmetric_sqrt(s))


def symmetric_sqrt(cov: FloatArray) -> FloatArray:
    """The symmetric PSD square root S^{1/2} (S^{1/2} S^{1/2} = S), continuous in S
    (an eigenvector basis is not: its order and signs may jump between states).

    Parameters
    ----------
    cov : array (..., n, n)
        Symmetric PSD matrices (units squared); rounding-level negative eigenvalues
        are clipped.

    Returns
    -------
    array (..., n, n)
    """
    eig, vec = np.linalg.eigh(cov)
    root = (vec * np.sqrt(np.clip(eig, 0.0, None))[..., None, :]) @ np.swapaxes(vec, -1, -2)
    return 0.5 * (root + np.swapaxes(root, -1, -2))


def check_horizon(motion: Motion | None, steps: int, loc: Loc = ("motion",)) -> None:
    """Raise unless a track has exactly one Gaussian per state t = 0..``steps``.

    Raises
    ------
    InvalidInputError
        ``loc + ("mean",)``: the track's length is not T+1.
    """
    if isinstance(motion, Track) and motion.mean.shape[0] != steps + 1:
        raise InvalidInputError(
            f"must have T+1 = {steps + 1} entries, one per state t = 0..T of the "
            f"{steps} controls, got {motion.mean.shape[0]}",
            (*loc, "mean"),
        )


def velocity_heading(motion: ConstantVelocity, loc: Loc = ("motion",)) -> float:
    """The yaw (rad) that points a shape's body x axis along the mean velocity.

    Raises
    ------
    InvalidInputError
        ``loc + ("heading",)`` if the mean velocity is zero (no direction).
    """
    vx, vy = motion.velocity_mean
    if vx == 0.0 and vy == 0.0:
        raise InvalidInputError(
            "'velocity' needs a non-zero mean velocity to point along", (*loc, "heading")
        )
    return float(np.arctan2(vy, vx))


def centre_moments(
    mean: FloatArray, cov: FloatArray, motion: Motion | None, steps: int, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Mean and covariance of the centre at every state t = 0..``steps``.

    Parameters
    ----------
    mean : array (2,)
        c_hat, the centre's mean at t = 0 (m).
    cov : array (2, 2)
        Sigma_c (m^2).
    motion : Motion or None
        None: static (a read-only broadcast of ``mean`` and ``cov``).
    steps : int
        T, the number of controls.
    dt : float
        The robot's time step (s).

    Returns
    -------
    mean : array (T+1, 2)
        E[c_t] (m).
    cov : array (T+1, 2, 2)
        Cov(c_t) (m^2), see the module docstring.

    Raises
    ------
    InvalidInputError
        For a track whose length is not T+1 (:func:`check_horizon`).
    """
    if motion is None:
        return np.broadcast_to(mean, (steps + 1, 2)), np.broadcast_to(cov, (steps + 1, 2, 2))
    check_horizon(motion, steps)
    if isinstance(motion, Track):
        return motion.mean, motion.cov
    t = np.arange(steps + 1, dtype=np.float64)
    tau = (t * dt)[:, None, None]
    scv = motion.position_velocity_cov
    c = (
        cov
        + tau * (scv + scv.T)
        + tau * tau * motion.velocity_cov
        + t[:, None, None] * motion.process_noise
    )
    return mean + tau[:, :, 0] * motion.velocity_mean, 0.5 * (c + np.swapaxes(c, 1, 2))


def sample_centres(
    mean: FloatArray,
    cov: FloatArray,
    motion: Motion | None,
    steps: int,
    dt: float,
    normals: MotionNormals,
) -> FloatArray:
    """Sampled centres of N trajectories at every state, from given standard normals.

    Parameters
    ----------
    mean, cov : arrays (2,), (2, 2)
        c_hat and Sigma_c (m, m^2).
    motion : Motion or None
        None: static, c_t = c_0 at every state.
    steps : int
        T.
    dt : float
        Time step (s).
    normals : MotionNormals
        ``centre`` (N, 2), and ``velocity`` (N, 2) / ``steps`` (T, N, 2) where
        :func:`needs_normals` says so (others are ignored).

    Returns
    -------
    array (N, T+1, 2)
        c_t of sample s at ``[s, t]`` (m). For constant velocity c_0 is
        ``mean + centre @ covariance_factor(cov).T``, a static obstacle's centre.

    Raises
    ------
    InvalidInputError
        For a track whose length is not T+1.
    ValueError
        If a needed normal is missing or has the wrong shape.
    """
    z = normals.centre
    n = z.shape[0]
    need_velocity, need_steps = (False, False) if motion is None else needs_normals(motion)
    _expect(z, (n, 2), "centre")
    if need_velocity:
        _expect(normals.velocity, (n, 2), "velocity")
    if need_steps:
        _expect(normals.steps, (steps, n, 2), "steps")
    if isinstance(motion, Track):
        check_horizon(motion, steps)
        zs = z[:, None, :]
        if need_steps:
            assert normals.steps is not None
            zs = np.concatenate([zs, normals.steps.transpose(1, 0, 2)], axis=1)
        # (N, T+1, 2): m_t + S_t^{1/2} z (z the same at every state unless independent).
        return motion.mean + np.einsum("tij,ntj->nti", motion.roots, zs)
    # The static obstacle's expression, so that c_0 is the static centre bit for bit.
    c0 = mean + z @ covariance_factor(cov).T
    out = np.empty((n, steps + 1, 2))
    out[:] = c0[:, None, :]
    if motion is None:
        return out
    v = motion.velocity_mean + (c0 - mean) @ motion.gain.T
    if need_velocity:
        assert normals.velocity is not None
        v = v + normals.velocity @ motion.velocity_factor.T
    tau = dt * np.arange(steps + 1, dtype=np.float64)
    out += tau[None, :, None] * v[:, None, :]
    if need_steps:
        assert normals.steps is not None
        walk = np.cumsum(normals.steps @ motion.noise_factor.T, axis=0)  # (T, N, 2)
        out[:, 1:] += walk.transpose(1, 0, 2)
    return out


def _expect(a: FloatArray | None, shape: tuple[int, ...], name: str) -> None:
    if a is None or a.shape != shape:
        got = None if a is None else a.shape
        raise ValueError(f"normals.{name} must have shape {shape}, got {got}")
