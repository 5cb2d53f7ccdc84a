"""Validation and factorisation of Gaussian parameters (means and covariances).

:func:`as_covariances` is the one covariance check of the engine: the HTTP layer
(through :func:`as_covariance`), :mod:`disc`, :mod:`region` and :mod:`grid` all use
it, so a matrix accepted anywhere is accepted everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._float import det2
from .errors import InvalidInputError

FloatArray = NDArray[np.float64]

_EPS = float(np.finfo(float).eps)

#: Symmetry tolerance, relative to the matrix's largest |entry|.
SYMMETRY_RTOL = 1e-9
#: Smallest eigenvalue allowed, relative to the largest |eigenvalue| (rounding of a PSD matrix).
PSD_RTOL = 1e-9


def as_covariance(value: ArrayLike, size: int, name: str) -> FloatArray:
    """Validate one covariance matrix; :func:`as_covariances` for a single matrix.

    Parameters
    ----------
    value : array_like, shape (size, size)
        The matrix (units of the variables squared).
    size : int
        Required dimension.
    name : str
        Argument name, used as the ``loc`` of the error.

    Returns
    -------
    ndarray, shape (size, size)
        The matrix, symmetrised and projected onto the PSD cone (see
        :func:`as_covariances`).

    Raises
    ------
    InvalidInputError
        If the shape is wrong, an entry is not finite, or the matrix is not
        symmetric positive semi-definite within the tolerances.
    """
    c = np.asarray(value, dtype=float)
    if c.shape != (size, size):
        raise InvalidInputError(f"must have shape ({size}, {size}), got {c.shape}", (name,))
    return as_covariances(c[None], size, name)[0]


def as_covariances(value: ArrayLike, size: int, name: str) -> FloatArray:
    """Validate a batch of covariance matrices, with scale-relative tolerances.

    Each matrix is judged on its own scale, so covariances with entries of 1e8 and
    of 1e-8 are judged alike: asymmetry up to ``SYMMETRY_RTOL`` times its largest
    |entry| is symmetrised away, and eigenvalues down to ``-PSD_RTOL`` times its
    largest eigenvalue are accepted as rounding of a singular matrix. Such a
    matrix is projected onto the PSD cone (negative eigenvalues set to 0), so the
    result is PSD up to rounding and is accepted again (a 2 x 2 one unchanged).
    A matrix with no negative eigenvalue comes back bit for bit (asymmetric pairs
    are averaged). For 2 x 2 matrices that is decided exactly (determinant in
    double-double; the smaller eigenvalue is ``det / lambda_max``, accurate
    however ill-conditioned the matrix); for larger ones by
    ``numpy.linalg.eigvalsh``.

    Parameters
    ----------
    value : array_like, shape (N, size, size)
        The matrices (units of the variables squared).
    size : int
        Required dimension of each matrix.
    name : str
        Argument name, used as the ``loc`` of the error.

    Returns
    -------
    ndarray, shape (N, size, size)
        Symmetric positive semi-definite matrices (float64, a new array).

    Raises
    ------
    InvalidInputError
        If the shape is wrong, an entry is not finite, or a matrix is not
        symmetric positive semi-definite within the tolerances. The message names
        the offending entry of the batch when ``N > 1``.
    """
    c = np.asarray(value, dtype=float)
    if c.ndim != 3 or c.shape[1:] != (size, size):
        raise InvalidInputError(f"must have shape (N, {size}, {size}), got {c.shape}", (name,))
    if not np.all(np.isfinite(c)):
        raise InvalidInputError("must contain only finite numbers", (name,))
    n = c.shape[0]
    if n == 0 or size == 0:
        return c.copy()
    scale = np.abs(c).max(axis=(1, 2))
    live = scale > 0.0
    # Judge each matrix normalised by a power of two (exact): no overflow, and no
    # underflow that matters (entries 1e-308 below the largest are negligible).
    e = np.frexp(np.where(live, scale, 1.0))[1]
    s = np.ldexp(c, -e[:, None, None])
    st = s.transpose(0, 2, 1)
    asym = np.abs(s - st).max(axis=(1, 2))
    bad = np.flatnonzero(asym > SYMMETRY_RTOL * np.abs(s).max(axis=(1, 2)))
    if bad.size:
        raise InvalidInputError(
            f"must be symmetric ({_entry(bad[0], n)}|C - C^T| <= {SYMMETRY_RTOL:g} * max|C|)",
            (name,),
        )
    # Only asymmetric pairs are averaged: the other entries stay bit for bit.
    out = np.where(c == c.transpose(0, 2, 1), c, 0.5 * c + 0.5 * c.transpose(0, 2, 1))
    s = np.ldexp(out, -e[:, None, None])
    if size == 2:
        a, b, d = s[:, 0, 0], s[:, 0, 1], s[:, 1, 1]
        lam_max = 0.5 * (a + d) + np.hypot(0.5 * (a - d), b)
        det = det2(a, b, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam_min = np.where(lam_max > 0.0, det / lam_max, np.minimum(a, d))
        # PSD in exact arithmetic (of the float entries) iff det >= 0 and a, d >= 0.
        project = det < 0.0
    else:
        eig = np.linalg.eigvalsh(s)
        lam_min, lam_max = eig[:, 0], eig[:, -1]
        project = lam_min < 0.0
    # A negative diagonal entry is never PSD (judged unscaled: scaling can underflow it).
    project |= np.diagonal(out, axis1=1, axis2=2).min(axis=1) < 0.0
    bad = np.flatnonzero(live & ((lam_min < -PSD_RTOL * np.maximum(lam_max, 0.0)) | (lam_max <= 0)))
    if bad.size:
        i = bad[0]
        lo, hi = np.ldexp(lam_min[i], e[i]), np.ldexp(lam_max[i], e[i])
        raise InvalidInputError(
            f"must be positive semi-definite ({_entry(i, n)}smallest eigenvalue {lo:.3g}, "
            f"largest {hi:.3g}; allowed down to -{PSD_RTOL:g} * largest)",
            (name,),
        )
    fix = np.flatnonzero(project & live)
    if fix.size:  # project onto the PSD cone: clip the (tiny) negative eigenvalues
        w, v = np.linalg.eigh(s[fix])
        p = np.einsum("nik,nk,njk->nij", v, np.clip(w, 0.0, None), v)
        p = 0.5 * p + 0.5 * p.transpose(0, 2, 1)
        if size == 2:
            p = _exactly_psd_2x2(p)
        back = np.ldexp(p, e[fix, None, None])
        if size == 2:
            # Scaling back can underflow a diagonal entry far below the largest (1e-300
            # relative) while its off-diagonal survives: drop that negligible coupling so
            # the stored matrix stays exactly PSD.
            t = np.ldexp(back, -e[fix, None, None])
            lost = det2(t[:, 0, 0], t[:, 0, 1], t[:, 1, 1]) < 0.0
            back[lost, 0, 1] = back[lost, 1, 0] = 0.0
        out[fix] = back
    return out


def as_planar_gaussians(mean: ArrayLike, cov: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Validate a batch of planar Gaussians.

    Parameters
    ----------
    mean : array_like, shape (N, 2)
        Means (m).
    cov : array_like, shape (N, 2, 2)
        Covariances (m^2), checked by :func:`as_covariances`.

    Returns
    -------
    mean : ndarray (N, 2)
    cov : ndarray (N, 2, 2)

    Raises
    ------
    InvalidInputError
        With ``loc`` ``("mean",)`` or ``("cov",)`` and the expected shape.
    """
    m = np.asarray(mean, dtype=float)
    if m.ndim != 2 or m.shape[1] != 2:
        raise InvalidInputError(f"mean must have shape (N, 2), got {m.shape}", ("mean",))
    n = m.shape[0]
    s = np.asarray(cov, dtype=float)
    if s.shape != (n, 2, 2):
        raise InvalidInputError(
            f"cov must have shape (N, 2, 2) = ({n}, 2, 2), got {s.shape}", ("cov",)
        )
    if not np.all(np.isfinite(m)):
        raise InvalidInputError("mean must be finite", ("mean",))
    if not np.all(np.isfinite(s)):
        raise InvalidInputError("cov must be finite", ("cov",))
    return m, as_covariances(s, 2, "cov")


def _exactly_psd_2x2(p: FloatArray) -> FloatArray:
    """``p`` (M, 2, 2), PSD up to rounding, with ``|p01|`` shrunk by ulps until ``det >= 0``.

    Makes the projection idempotent: the result is PSD as the floats stand, so it
    passes :func:`as_covariances` unchanged.
    """
    a, d = np.maximum(p[:, 0, 0], 0.0), np.maximum(p[:, 1, 1], 0.0)
    b = np.copysign(np.minimum(np.abs(p[:, 0, 1]), np.sqrt(a) * np.sqrt(d)), p[:, 0, 1])
    for _ in range(8):  # sqrt(a) sqrt(d) is within ~2 ulps of sqrt(a d)
        short = det2(a, b, d) < 0.0
        if not np.any(short):
            break
        b = np.where(short, np.nextafter(b, 0.0), b)
    out = np.empty_like(p)
    out[:, 0, 0], out[:, 1, 1], out[:, 0, 1], out[:, 1, 0] = a, d, b, b
    return out


def _entry(i: int, n: int) -> str:
    """Where in a batch of ``n`` the error is, as a message prefix ("" for one matrix)."""
    return f"entry {i}: " if n > 1 else ""


def covariance_factor(cov: FloatArray) -> FloatArray:
    """A factor ``L`` with ``L L^T = cov``, singular ``cov`` allowed.

    Uses the eigen-decomposition (Cholesky fails on singular matrices); negative
    rounding eigenvalues are clipped to zero.

    Parameters
    ----------
    cov : ndarray, shape (..., n, n)
        Symmetric positive semi-definite matrices (units of the variables squared).

    Returns
    -------
    ndarray, shape (..., n, n)
        ``L = V diag(sqrt(max(w, 0)))`` from ``cov = V diag(w) V^T`` (units of the
        variables).
    """
    eig, vec = np.linalg.eigh(cov)
    return vec * np.sqrt(np.clip(eig, 0.0, None))[..., None, :]


def sample_normal(
    mean: FloatArray, cov: FloatArray, size: int, rng: np.random.Generator
) -> FloatArray:
    """Draw samples from a multivariate normal distribution; a singular ``cov`` is fine.

    Parameters
    ----------
    mean : ndarray, shape (n,)
        Mean.
    cov : ndarray, shape (n, n)
        Symmetric positive semi-definite covariance (units of ``mean`` squared).
    size : int
        Number of draws.
    rng : numpy.random.Generator
        Source of randomness (``size * n`` standard normals, drawn row by row).

    Returns
    -------
    ndarray, shape (size, n)
        ``mean + z L^T`` with ``z`` standard normal and ``L`` from
        :func:`covariance_factor` (same units as ``mean``).
    """
    z = rng.standard_normal((size, mean.shape[0]))
    return mean + z @ covariance_factor(cov).T


@dataclass(frozen=True)
class Regression:
    """``r1 = A r0 + w`` with ``w ~ N(wbar, S_w)`` independent of ``r0``, for N pairs of
    jointly Gaussian planar vectors, with the rounding allowances of the computed terms.

    Attributes
    ----------
    amat : array (N, 2, 2)
        ``A = C S0^{-1}`` (0 where ``S0 = 0``: r0 is then constant).
    wbar : array (N, 2)
        ``m1 - A m0`` (m).
    cov : array (N, 2, 2)
        ``S_hat``, the computed ``S_w = S1 - A S0 A^T`` deflated by ``delta``: the true
        residual is ``N(wbar, S_hat) + e`` with ``e`` independent, ``N(0, <= 2 delta I)``,
        so ``|e| <= 12 sqrt(2 delta)`` but with probability ``exp(-72)``.
    eigenvalues, eigenvectors : arrays (N, 2), (N, 2, 2)
        Of ``S_hat`` (``cov = V diag(w) V^T``).
    slack : array (N,)
        Bound on how far rounding of ``A`` and ``wbar`` (plus ``|e|``) moves
        ``A r + wbar`` for ``|r - m0| <= reach`` (m).
    usable : array (N,) of bool
        False where ``cond(S0) > 1e12`` (no regression is attempted: ``A = 0``).
    """

    amat: FloatArray
    wbar: FloatArray
    cov: FloatArray
    eigenvalues: FloatArray
    eigenvectors: FloatArray
    slack: FloatArray
    usable: NDArray[np.bool_]


#: S0 more ill-conditioned than this: no regression (see :func:`regression`).
REGRESSION_COND_MAX = 1e12


def regression(
    m0: FloatArray,
    s0: FloatArray,
    m1: FloatArray,
    s1: FloatArray,
    cross: FloatArray,
    reach: FloatArray,
) -> Regression:
    """Regress ``r1`` on ``r0`` for N pairs of jointly Gaussian planar vectors.

    ``r0 ~ N(m0, S0)``, ``r1 ~ N(m1, S1)``, ``Cov(r1, r0) = cross``: then
    ``r1 = A r0 + w`` with ``A = C S0^{-1}``, ``w ~ N(m1 - A m0, S1 - A S0 A^T)``
    independent of ``r0``.

    Rounding (of ``A`` above all: relative error ~cond(S0) eps) leaves the computed
    ``S_w`` within ``delta I`` of the true residual covariance, ``delta = 64 eps (1 +
    cond(S0) (1 + |A|)^2) max(tr S1, |A|^2 tr S0)``; it is deflated by ``delta`` (see
    :class:`Regression`). ``slack = 64 eps (cond |A| reach + reach + |m1| + |A| |m0|) +
    12 sqrt(2 delta)`` covers the rounding of ``A r + wbar`` for ``|r - m0| <= reach`` and
    the remainder ``e``.

    Parameters
    ----------
    m0, m1 : arrays (N, 2)
    s0, s1, cross : arrays (N, 2, 2)
    reach : array (N,)
        Largest ``|r - m0|`` the caller evaluates ``A r + wbar`` at (m).

    Returns
    -------
    Regression
        The terms and their allowances, rows (N,).

    Raises
    ------
    ValueError
        If the shapes are not (N, 2), (N, 2, 2) and (N,).
    """
    n = m0.shape[0]
    for name, a, shape in (
        ("m0", m0, (n, 2)),
        ("s0", s0, (n, 2, 2)),
        ("m1", m1, (n, 2)),
        ("s1", s1, (n, 2, 2)),
        ("cross", cross, (n, 2, 2)),
        ("reach", reach, (n,)),
    ):
        if np.shape(a) != shape:
            raise ValueError(f"{name} must have shape {shape}, got {np.shape(a)}")
    s0 = 0.5 * (s0 + s0.transpose(0, 2, 1))
    s1 = 0.5 * (s1 + s1.transpose(0, 2, 1))
    a, b, d = s0[:, 0, 0], s0[:, 0, 1], s0[:, 1, 1]
    half = np.hypot(0.5 * (a - d), b)
    lam_max = np.maximum(0.5 * (a + d) + half, 0.0)
    det = a * d - b * b
    lam_min = np.where(lam_max > 0.0, det / np.where(lam_max > 0.0, lam_max, 1.0), 0.0)
    zero = lam_max == 0.0
    well = zero | (lam_min * REGRESSION_COND_MAX > lam_max)
    cond = np.where(zero, 1.0, lam_max / np.where(well & ~zero, lam_min, 1.0))
    # A = C S0^{-1} (2 x 2 adjugate); S0 = 0: r0 is constant, A = 0 exactly.
    inv = np.empty_like(s0)
    safe_det = np.where(well & ~zero, det, 1.0)
    inv[:, 0, 0], inv[:, 1, 1] = d / safe_det, a / safe_det
    inv[:, 0, 1] = inv[:, 1, 0] = -b / safe_det
    amat = np.where((well & ~zero)[:, None, None], cross @ inv, 0.0)
    wbar = m1 - np.einsum("nij,nj->ni", amat, m0)
    sw = s1 - amat @ s0 @ amat.transpose(0, 2, 1)
    sw = 0.5 * (sw + sw.transpose(0, 2, 1))
    norm = np.linalg.norm(amat, ord=2, axis=(1, 2))
    scale = np.maximum(np.trace(s1, axis1=1, axis2=2), norm**2 * np.trace(s0, axis1=1, axis2=2))
    delta = 64.0 * _EPS * (1.0 + cond * (1.0 + norm) ** 2) * np.maximum(scale, 0.0)
    w_val, w_vec = np.linalg.eigh(sw)
    w_val = np.maximum(w_val - delta[:, None], 0.0)
    slack = 64.0 * _EPS * (
        cond * norm * reach + reach + np.hypot(*m1.T) + norm * np.hypot(*m0.T)
    ) + 12.0 * np.sqrt(2.0 * delta)
    cov = (w_vec * w_val[:, None, :]) @ w_vec.transpose(0, 2, 1)
    return Regression(amat, wbar, cov, w_val, w_vec, slack, well)
