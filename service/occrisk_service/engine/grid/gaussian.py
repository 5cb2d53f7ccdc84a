"""The Gaussian-belief estimate of the grid collision probability (randomized QMC).

For a pose belief ``x ~ N(mean_t, cov_t)`` the per-step collision probability is

    P_t = E_x[P(collision | x)],   P(collision | x) = 1 - prod_{c in O(x)} (1 - p_c),

with ``O(x)`` the cells the footprint overlaps at ``x``. It is estimated by randomized
quasi-Monte Carlo: ``R`` independent scramblings of an ``n / R``-point Sobol set
(Owen scrambling; scramble ``r`` seeded by child ``r`` of
``SeedSequence(GAUSSIAN_SOBOL_SEED)``, so the result is reproducible), mapped to
``N(0, I)`` by the inverse CDF and to the belief by the symmetric square root of the
covariance. Each scramble gives an unbiased estimate ``P_t^(r)``; their mean is the
estimate and ``sd_r(P_t^(r)) / sqrt(R)`` its standard error (the ``R`` estimates are
independent and identically distributed, so a Student-t interval with ``R - 1`` degrees
of freedom covers ``P_t`` at about its nominal level). Where the covariance is zero
the value is exact: the conditional probability at the mean.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.stats import norm, qmc

from ..errors import InvalidInputError
from ..gaussian import as_covariances
from ..shapes import Shape
from .map import FloatArray, OccupancyGrid, _as_float_array, _check_shape
from .overlap import _boxes_reach, _Footprint, _footprint, _p_given_pose

__all__ = [
    "GAUSSIAN_ABS_ERROR_ALLOWANCE",
    "GAUSSIAN_DEFAULT_POINTS",
    "GAUSSIAN_DEFAULT_SCRAMBLES",
    "GAUSSIAN_ESTIMATE_METHOD",
    "GAUSSIAN_KIND",
    "GAUSSIAN_METHOD",
    "GAUSSIAN_SOBOL_SEED",
    "p_collision_gaussian",
]

#: Name of the analytic-side method of :func:`p_collision_gaussian`.
GAUSSIAN_METHOD = "qmc_expected_conditional_survival"
#: :func:`p_collision_gaussian` returns an estimate (deterministic), not an exact value.
GAUSSIAN_KIND = "estimate"
#: Root seed of the scrambles (fixed: the estimate is deterministic).
GAUSSIAN_SOBOL_SEED = 0x0CC215C
#: Default total number of Sobol points per state (a power of two).
GAUSSIAN_DEFAULT_POINTS = 4096
#: Default number of independent scrambles the points are split into.
GAUSSIAN_DEFAULT_SCRAMBLES = 8
#: Deprecated (kept until risk.py uses :func:`grid.gaussian_risk`): a validated, not
#: proven, allowance on ``|estimate - E[P(collision | x)]|`` at the default point count
#: (standard deviation over 64 scrambles <= 0.0014 and worst error 0.0020 on the
#: validation maps). :func:`grid.gaussian_risk` gives a standard error and true bounds.
GAUSSIAN_ABS_ERROR_ALLOWANCE = 0.005
#: What the estimate of :func:`grid.gaussian_risk` is.
GAUSSIAN_ESTIMATE_METHOD = (
    "randomized QMC estimate of E_x[1 - prod_c (1 - p_c)^{X_c(x)}] over the Gaussian pose "
    "belief x (cells independent Bernoulli, footprint overlap exact per point): mean over "
    "R independent Owen-scrambled Sobol sets (seeds from GAUSSIAN_SOBOL_SEED, "
    "reproducible); std_error = sd over the scrambles / sqrt(R); ci95 = estimate +- "
    "t_{R-1, 0.975} std_error clipped to the true bounds; exact where the covariance is 0"
)

# Sampled poses per chunk of steps.
_GAUSSIAN_CHUNK_POSES = 1 << 18


@lru_cache(maxsize=32)
def _std_normal_points(
    n_points: int, d: int, scrambles: int = 1, seed: int = GAUSSIAN_SOBOL_SEED
) -> FloatArray:
    """Scrambled-Sobol points (scrambles, n_points, d) mapped to N(0, I) by the inverse
    CDF: scramble ``r`` of an ``n_points``-point Sobol set (a power of two) seeded by
    child ``r`` of ``SeedSequence(seed)``. Read-only (cached)."""
    children = np.random.SeedSequence(seed).spawn(scrambles)
    u = np.stack(
        [
            qmc.Sobol(d=d, scramble=True, rng=np.random.default_rng(c)).random_base2(
                int(n_points).bit_length() - 1
            )
            for c in children
        ]
    )
    tiny = np.finfo(float).eps
    z = np.asarray(norm.ppf(np.clip(u, tiny, 1.0 - tiny)), dtype=np.float64)
    z.setflags(write=False)
    return z


def _sqrt_psd(cov: FloatArray) -> FloatArray:
    """Symmetric square roots (T, d, d) of PSD matrices by eigen-decomposition."""
    w, v = np.linalg.eigh(cov)
    w = np.clip(w, 0.0, None)
    return np.einsum("tik,tk,tjk->tij", v, np.sqrt(w), v)


def _gaussian_inputs(
    grid: OccupancyGrid, shape: Shape, mean: ArrayLike, cov: ArrayLike, heading: ArrayLike | None
) -> tuple[_Footprint, FloatArray, FloatArray, int]:
    """Validated ``(footprint, pose mean (T, 3), cov (T, d, d), d)``, both in the grid's
    frame (the mean's heading column from ``heading``, default 0, when d = 2)."""
    _check_shape(shape)
    mu = _as_float_array(mean, ("mean",))
    if mu.ndim != 2 or mu.shape[1] not in (2, 3) or not np.all(np.isfinite(mu)):
        raise InvalidInputError(
            f"mean must be a finite array of shape (T, d) with d = 2 or 3, got {mu.shape}",
            ("mean",),
        )
    t, d = mu.shape
    sigma = _as_float_array(cov, ("cov",))
    if sigma.shape != (t, d, d) or not np.all(np.isfinite(sigma)):
        raise InvalidInputError(
            f"cov must be a finite array of shape (T, d, d) = ({t}, {d}, {d}), got {sigma.shape}",
            ("cov",),
        )
    sigma = as_covariances(sigma, d, "cov")
    if heading is not None:
        if d == 3:
            raise InvalidInputError(
                "heading is only allowed with d = 2 (with d = 3 it is in mean)", ("heading",)
            )
        hd = _as_float_array(heading, ("heading",))
        if hd.shape != (t,) or not np.all(np.isfinite(hd)):
            raise InvalidInputError(
                f"heading must be a finite array of shape (T,) = ({t},), got {hd.shape}",
                ("heading",),
            )
    else:
        hd = np.zeros(t)
    fp = _footprint(shape, grid.resolution)
    pose_mean = grid._grid_frame(np.column_stack([mu, hd]) if d == 2 else mu)
    if grid.yaw != 0.0:
        # The belief in the grid's frame: x' = o + R(-yaw)(x - o), heading' = heading -
        # yaw, so cov' = J cov J^T with J = R(-yaw) on the position block (exact).
        jac = np.eye(d)
        jac[:2, :2] = grid.rotation
        sigma = jac @ sigma @ jac.T
        sigma = 0.5 * (sigma + sigma.transpose(0, 2, 1))
    return fp, pose_mean, sigma, d


def _check_points(n_points: Any, scrambles: Any) -> tuple[int, int]:
    """Validated (points per scramble, scrambles): ``n_points`` a power of two in
    [1, 2**22], split into ``min(scrambles, n_points)`` scrambles."""
    if isinstance(n_points, bool) or not isinstance(n_points, int | np.integer):
        raise InvalidInputError("n_points must be an integer power of two", ("n_points",))
    n = int(n_points)
    if n < 1 or n & (n - 1) or n > 1 << 22:
        raise InvalidInputError("n_points must be a power of two in [1, 2**22]", ("n_points",))
    if isinstance(scrambles, bool) or not isinstance(scrambles, int | np.integer):
        raise InvalidInputError("scrambles must be an integer power of two", ("scrambles",))
    r = int(scrambles)
    if r < 1 or r & (r - 1):
        raise InvalidInputError("scrambles must be a power of two >= 1", ("scrambles",))
    r = min(r, n)
    return n // r, r


def _rqmc(
    grid: OccupancyGrid,
    fp: _Footprint,
    pose_mean: FloatArray,
    sigma: FloatArray,
    d: int,
    per_scramble: int,
    scrambles: int,
    seed: int,
) -> tuple[FloatArray, FloatArray]:
    """``(estimate (T,), std_error (T,))`` for validated grid-frame inputs.

    ``std_error`` is ``sd / sqrt(R)`` over the ``R = scrambles`` per-scramble means
    (NaN when R = 1 and the state is not settled exactly); 0 where the value is exact
    (cov = 0) or every point meets no cell with p > 0 (P = 0 at every point).
    """
    t = pose_mean.shape[0]
    out = _p_given_pose(grid, fp, pose_mean)  # exact where cov_t = 0
    se = np.zeros(t)
    spread = np.flatnonzero(sigma.any(axis=(1, 2)))
    if spread.size == 0:
        return out, se
    z = _std_normal_points(per_scramble, d, scrambles, seed).reshape(-1, d)  # (R n, d)
    n = z.shape[0]
    root = _sqrt_psd(sigma[spread])  # (T', d, d)
    # A step whose whole point cloud (|(S_t z_k)_i| <= sum_j |S_t,ij| max_k |z_kj|),
    # widened by the footprint's reach, meets no cell with p > 0 has P = 0 at every
    # point, as the points would give: they are not built.
    extent = np.abs(root[:, :2, :]) @ np.abs(z).max(axis=0)  # (T', 2)
    centre = pose_mean[spread, :2]
    near = _boxes_reach(grid, fp.reach, centre - extent, centre + extent)
    out[spread[~near]] = 0.0
    spread, root = spread[near], root[near]
    steps_per_chunk = max(1, _GAUSSIAN_CHUNK_POSES // n)
    for start in range(0, spread.size, steps_per_chunk):
        ts = spread[start : start + steps_per_chunk]
        x = pose_mean[ts][:, None, :] + np.zeros((1, n, 3))  # (t', n, 3)
        x[..., :d] += z @ root[start : start + len(ts)].transpose(0, 2, 1)  # S_t z_k
        p = _p_given_pose(grid, fp, x.reshape(len(ts) * n, 3))
        per = p.reshape(len(ts), scrambles, per_scramble).mean(axis=2)  # (t', R)
        out[ts] = per.mean(axis=1)
        if scrambles > 1:
            se[ts] = per.std(axis=1, ddof=1) / np.sqrt(scrambles)
        else:
            se[ts] = np.nan
    return out, se


def p_collision_gaussian(
    grid: OccupancyGrid,
    shape: Shape,
    mean: ArrayLike,
    cov: ArrayLike,
    n_points: int = GAUSSIAN_DEFAULT_POINTS,
    heading: ArrayLike | None = None,
    scrambles: int = GAUSSIAN_DEFAULT_SCRAMBLES,
) -> FloatArray:
    """Per-step collision probability under a Gaussian pose belief (deterministic estimate).

    Parameters
    ----------
    grid : OccupancyGrid
    shape : Shape
    mean : array (T, d)
        Mean pose per step, d = 2 (x, y) or d = 3 (x, y, heading) (m, m, rad).
    cov : array (T, d, d)
        Symmetric positive semi-definite covariances (m^2, m*rad, rad^2), as judged
        by :func:`gaussian.as_covariances`. Singular (including zero) covariances
        are valid.
    n_points : int
        Total number of Sobol points, a power of two in [1, 2**22] (default 4096).
    heading : array (T,), optional
        Known heading (rad) per step when d = 2; default 0. Not allowed with d = 3.
    scrambles : int
        Number R of independent scrambles the points are split into, a power of two
        (default 8; at most ``n_points``).

    Returns
    -------
    array (T,)
        Randomized-QMC estimate of ``E_{x ~ N(mean_t, cov_t)}[P(collision | x)]`` with
        ``P(collision | x) = 1 - prod_{c in O(x)} (1 - p_c)``:

            P_t ~= (1/R) sum_r (R/n) sum_k P(collision | mean_t + S_t z_rk),

        ``z_rk = Phi^{-1}(u_rk)`` for scramble r of a Sobol set of ``n / R`` points
        (seeds from :data:`GAUSSIAN_SOBOL_SEED`: the same numbers on every call),
        ``S_t`` the symmetric square root of ``cov_t`` (eigen-decomposition; negative
        rounding eigenvalues clipped to 0). The same points serve every step. It is an
        *estimate* (:data:`GAUSSIAN_KIND`, method :data:`GAUSSIAN_METHOD`); its standard
        error and true bounds come with :func:`grid.gaussian_risk`. With ``cov_t = 0``
        it equals the conditional probability at the mean exactly. It is a per-step
        marginal: multiplying or summing these over steps does not give the trajectory
        probability (cells are shared between steps).
    """
    fp, pose_mean, sigma, d = _gaussian_inputs(grid, shape, mean, cov, heading)
    per, r = _check_points(n_points, scrambles)
    return _rqmc(grid, fp, pose_mean, sigma, d, per, r, GAUSSIAN_SOBOL_SEED)[0]
