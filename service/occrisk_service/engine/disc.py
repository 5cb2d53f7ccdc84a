"""Probability that a Gaussian relative position falls inside a disc.

A circular robot collides with a circular obstacle when the relative position
``r = p_robot - c_obstacle`` satisfies ``|r| <= R``, with ``R`` the sum of the radii.
For ``r ~ N(m, Sigma)`` this module computes the exact probability

.. math::

    P = \\int_{|r| \\le R} \\mathcal{N}(r; m, \\Sigma)\\, dr

to a relative accuracy of ~1e-13 (1e-9 is the tested requirement) for any
symmetric positive semi-definite ``Sigma`` and any ``P`` above 1e-300, and
``log P`` far beyond float underflow.

Method
------
In the principal axes of ``Sigma`` (``x`` along the larger standard deviation
``s_x``), integrate over the narrow axis ``y`` the normal density times the
normal mass of the chord ``|x| <= c(y) = sqrt(R^2 - y^2)``:

.. math::

    P = \\int_{-R}^{R} \\frac{1}{s_y}\\,\\varphi\\!\\left(\\frac{y-m_y}{s_y}\\right)
        \\left[\\Phi\\!\\left(\\frac{c(y)-\\mu(y)}{\\sigma}\\right)
        - \\Phi\\!\\left(\\frac{-c(y)-\\mu(y)}{\\sigma}\\right)\\right] dy,

where ``mu(y) = m_x + k (y - m_y)`` and ``sigma^2 = det(Sigma) / s_y^2`` describe
``x`` given ``y``. (``k`` is the rounding-level correlation left by a floating-point
rotation, ~1e-16 * s_x / s_y; carrying it makes the change of frame exact.)

The integrand is log-concave in ``y`` (Prekopa), hence unimodal. Its mode is found
by a vectorized golden-section search, the interval is clipped by bisection where
the integrand is ``exp(-60)`` below the mode, and the rest is composite
Gauss–Legendre, either in ``y`` (intervals well inside the chord) or in ``psi``
with ``y = R cos(psi)`` (near an end of the chord, where ``c(y)`` has a
square-root singularity that the substitution removes). Panels are doubled until
two successive estimates agree to 1e-12; the few entries that do not converge
are redone with adaptive ``scipy.integrate.quad``. Everything is done in log
space, so far tails come back as themselves, not as 0.

A disc small next to ``Sigma`` (``R^2 tr(Sigma^-1) <= 2e-6``, i.e. ``R`` below ~1e-3
of the smaller standard deviation) is not integrated: there the offsets from
the mean cannot resolve the chord once ``R`` nears ``ulp(m_y)``. Instead, with
``g = Sigma^-1 m``, ``x = R |g|`` and ``I_n`` the modified Bessel functions,

.. math::

    \\log P = \\log(\\pi R^2) + \\log \\mathcal{N}(0; m, \\Sigma)
        + \\log\\frac{2 I_1(x)}{x} + \\log(1 + C),

where ``C = -E[r^T Sigma^-1 r] / 2`` over the disc weighted by ``exp(g . r)``, in
closed form; the neglected terms are below ``(R^2 tr Sigma^-1)^2 / 8 = 5e-13``
relative (:func:`_log_p_small`).

No difference of nearly equal lengths is formed in plain floating point:
``R^2 - |m|^2``, the ends ``R -+ m_y`` of the chord, ``det(Sigma)``, the rotated mean
and the rotated covariance use error-free (double-double) arithmetic;
``c^2 = (R - y)(R + y)`` takes each factor from its end of the chord; chord gaps
``c - |mu|`` come from ``(c^2 - mu^2) / (c + |mu|)`` with ``c^2 - mu^2`` expanded about
the mean. This matters: with ``s = 1e-6 R`` one ulp of ``R`` moves a 1e-200 tail by
~4e-9 relative, so geometry accurate only to an ulp would miss 1e-9.

Singular covariances are normal input. ``Sigma = 0`` gives the indicator
``|m| <= R``; an exactly singular one (determinant 0 in exact arithmetic of the
float entries, e.g. after :func:`gaussian.as_covariances` projected a rounding-level
negative eigenvalue away) gives the normal mass of the chord along the
non-degenerate direction. Any positive determinant, however small next to the
largest eigenvalue, takes the full two-dimensional path: a minor standard deviation
1e-11 of the major one can still be large next to the radius.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import integrate, special

from ._float import dd as _dd
from ._float import dd_add as _dd_add
from ._float import dd_mul as _dd_mul
from ._float import dd_neg as _dd_neg
from ._float import two_prod as _two_prod
from ._float import two_sum as _two_sum
from .errors import InvalidInputError
from .gaussian import as_planar_gaussians

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

__all__ = ["log_p_disc", "p_disc"]

# Determinant (relative to lam_max^2) at or below which the matrix is taken as rank one:
# only an exactly singular one.
_RANK_TOL = 0.0
# Minor standard deviation, relative to max(R, |m|), below which it is taken as 0.
_MINOR_RTOL = 1e-20
# Lengths are scaled so that R is in [0.5, 1); supported range in those units.
_MAX_LENGTH = 1e100
_MIN_VARIANCE = 1e-280  # all |Sigma_ij| below this (R = 1 units): Sigma treated as 0
# Mean further than this many standard deviations outside the strip |y| <= R or
# |x| <= R: log P < -5e5 by a 1-D bound; reported as P = 0, log P = -inf.
_SCREEN_Z = 1e3
_LOG_DROP = 60.0  # clip where the integrand is exp(-60) below its mode
_GOLDEN_ITERS = 48  # bracket shrinks by 0.618**48 ~ 1e-10
_CLIP_ITERS = 36
_END_SNAP = 0.01  # clip points this close to an end (in interval lengths) snap to it
_GL_NODES = 24
_PANELS = (2, 4, 8, 16)  # panels per entry, doubled until two estimates agree
_CONVERGED_RTOL = 1e-12
_QUAD_EPSREL = 1e-13
# R^2 tr(Sigma^-1) at most this (R below ~1e-3 of the smaller standard deviation):
# the small-disc expansion, relative error below this squared / 8 = 5e-13.
_SMALL_TRACE = 2e-6

_GL_X, _GL_W = np.polynomial.legendre.leggauss(_GL_NODES)
_GL8_X, _GL8_W = np.polynomial.legendre.leggauss(8)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_INV_SQRT2 = 1.0 / math.sqrt(2.0)
_GOLD = 0.5 * (math.sqrt(5.0) - 1.0)
_EPS = float(np.finfo(float).eps)


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------


def p_disc(mean: ArrayLike, cov: ArrayLike, radius: ArrayLike) -> FloatArray:
    """Probability that a planar Gaussian falls inside a disc centred at the origin.

    ``P(|r| <= radius)`` for ``r ~ N(mean, cov)``: the collision probability of a
    circular robot and a circular obstacle when ``r = p_robot - c_obstacle`` and
    ``radius`` is the sum of their radii. The value is exact up to rounding (not a
    bound or an estimate).

    Parameters
    ----------
    mean : array_like, shape (N, 2)
        Mean of the relative position (m).
    cov : array_like, shape (N, 2, 2)
        Covariance of the relative position (m^2), symmetric positive
        semi-definite as judged by :func:`gaussian.as_covariances` (rounding-level
        negative eigenvalues are clipped). Singular matrices (zero, rank one) are
        valid.
    radius : float or array_like, shape (N,)
        Disc radius (m), finite and > 0.

    Returns
    -------
    ndarray, shape (N,)
        ``P = int_{|r| <= R} N(r; mean, cov) dr`` in [0, 1]. Relative error below
        1e-9 (typically 1e-13) whenever ``P > 1e-300``; ``cov = 0`` gives the
        indicator ``|mean| <= radius``.

    Raises
    ------
    InvalidInputError
        (a ``ValueError``) if a shape is wrong, a value is not finite, ``cov`` is
        not symmetric positive semi-definite, ``radius <= 0``, or ``mean`` or the
        standard deviations exceed 1e100 radii.

    See Also
    --------
    log_p_disc : the same probability as a logarithm, for far tails.

    Examples
    --------
    >>> float(p_disc([[0.0, 0.0]], [np.eye(2)], 1.0)[0])  # 1 - exp(-1/2)
    0.3934693402873666
    """
    return np.exp(log_p_disc(mean, cov, radius))


def log_p_disc(mean: ArrayLike, cov: ArrayLike, radius: ArrayLike) -> FloatArray:
    """Natural logarithm of :func:`p_disc`, accurate far beyond float underflow.

    Parameters
    ----------
    mean : array_like, shape (N, 2)
        Mean of the relative position (m).
    cov : array_like, shape (N, 2, 2)
        Covariance of the relative position (m^2), symmetric PSD, may be singular.
    radius : float or array_like, shape (N,)
        Disc radius (m), finite and > 0.

    Returns
    -------
    ndarray, shape (N,)
        ``log P``, with absolute error ~1e-13 * max(1, |log P|). ``0`` for a
        certain collision; ``-inf`` when the support misses the disc (singular
        ``cov``) or when a one-dimensional bound gives ``log P < -5e5``.

    Raises
    ------
    InvalidInputError
        As :func:`p_disc`.
    """
    m, s, r = _validate(mean, cov, radius)
    return _log_p(m, s, r)


# --------------------------------------------------------------------------
# Validation (public edge)
# --------------------------------------------------------------------------


def _validate(
    mean: ArrayLike, cov: ArrayLike, radius: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    m, s = as_planar_gaussians(mean, cov)
    n = m.shape[0]
    r = np.asarray(radius, dtype=float)
    if r.ndim == 0:
        r = np.full(n, float(r))
    elif r.shape != (n,):
        raise InvalidInputError(
            f"radius must be a scalar or have shape (N,) = ({n},), got {r.shape}", ("radius",)
        )
    if not np.all(np.isfinite(r) & (r > 0)):
        raise InvalidInputError("radius must be finite and > 0", ("radius",))
    return m, s, r


# --------------------------------------------------------------------------
# log of the normal mass of a chord
# --------------------------------------------------------------------------


def _log_chord_mass(alpha: FloatArray, beta: FloatArray, width: FloatArray) -> FloatArray:
    """``log(Phi(alpha) - Phi(-beta))`` elementwise, for ``beta >= 0``, ``alpha <= beta``.

    ``width = alpha + beta`` is passed separately because callers know it more
    accurately than the sum (it is ``2 c / sigma``).
    """
    out = np.empty(alpha.shape)
    inner = alpha > 0.0  # the interval straddles 0
    if np.any(inner):
        a, b = alpha[inner], beta[inner]
        tails = special.ndtr(-a) + special.ndtr(-b)
        # Near 1: log1p of the two tails. Otherwise a sum of two positive erf values,
        # which has no cancellation even for a tiny chord.
        with np.errstate(divide="ignore"):
            near_one = np.log1p(-np.minimum(tails, 0.5))
            central = np.log(0.5 * (special.erf(a * _INV_SQRT2) + special.erf(b * _INV_SQRT2)))
        out[inner] = np.where(tails < 0.5, near_one, central)
    lower = ~inner  # both limits <= 0: Phi(alpha) - Phi(alpha - width), lower tail
    if np.any(lower):
        a, b, w = alpha[lower], beta[lower], width[lower]
        la = special.log_ndtr(a)
        x = special.log_ndtr(-b) - la  # <= 0
        res = np.empty_like(a)
        wide = x < -0.5
        with np.errstate(divide="ignore"):
            res[wide] = la[wide] + np.log(-np.expm1(x[wide]))
        narrow = ~wide
        if np.any(narrow):
            # Phi(a) - Phi(a - w) = phi(a) * int_0^w exp(-v |a| - v^2 / 2) dv. As the
            # inverse Mills ratio exceeds -t, w |a| + w^2 / 2 <= -x <= 0.5: the
            # integrand is positive and nearly flat and 8-point Gauss-Legendre is
            # exact to rounding, where the difference of two logs would cancel.
            an, wn = -a[narrow, None], w[narrow, None]
            v = 0.5 * wn * (_GL8_X + 1.0)
            integral = 0.5 * wn[:, 0] * (np.exp(-v * an - 0.5 * v * v) @ _GL8_W)
            with np.errstate(divide="ignore"):
                res[narrow] = -0.5 * a[narrow] ** 2 - _LOG_SQRT_2PI + np.log(integral)
        out[lower] = res
    return out


# --------------------------------------------------------------------------
# Rank-2 entries: the integrand in the principal frame
# --------------------------------------------------------------------------


@dataclass
class _Frame:
    """Rank-2 entries in the principal frame, each field shape (M,), lengths / R-scale.

    The integration variable is ``d = y - m_y`` (offset from the mean along the
    minor axis), after reflecting ``y`` so that ``m_y >= 0``.
    """

    radius: FloatArray
    s_y: FloatArray  # minor-axis standard deviation
    sigma: FloatArray  # standard deviation of x given y
    k: FloatArray  # slope of E[x | y]
    m_x: FloatArray
    m_y: FloatArray
    big_m: FloatArray  # m_y + k m_x
    q: FloatArray  # 1 + k^2
    g_hi: FloatArray  # R^2 - |m|^2, double-double
    g_lo: FloatArray
    d_lo: FloatArray  # -(R + m_y): bottom end of the chord
    d_hi: FloatArray  # R - m_y: top end of the chord

    def take(self, idx: IntArray) -> _Frame:
        return _Frame(**{fl.name: getattr(self, fl.name)[idx] for fl in fields(self)})

    def col(self, name: str) -> FloatArray:
        return np.asarray(getattr(self, name))[:, None]


def _log_integrand(d: FloatArray, f: _Frame, chord: FloatArray | None = None) -> FloatArray:
    """log of the y-integrand at offsets ``d`` of shape (M, K).

    ``chord``, if given, is ``c(y)`` computed from the end of the disc (accurate
    when the mean is far from the disc); otherwise ``c`` is computed from ``d``.
    """
    if chord is None:
        c2 = _chord2(d, f)
        inside = c2 > 0.0
        c = np.sqrt(np.where(inside, c2, 1.0))
    else:
        inside = chord > 0.0
        c = np.where(inside, chord, 1.0)
    sigma = f.col("sigma")
    mu = np.abs(f.col("m_x") + f.col("k") * d)
    den = c + mu
    # c^2 - mu^2 = R^2 - |(mu, y)|^2, either about the mean (R^2 - |m|^2 is exact)
    # or directly, whichever has the smaller rounding error.
    lin = (2.0 * f.col("big_m") + f.col("q") * d) * d
    about_mean = (f.col("g_hi") - lin) + f.col("g_lo")
    d2 = np.where(np.abs(lin) < den * den, about_mean, (c - mu) * den)
    alpha, beta, width = d2 / (den * sigma), den / sigma, 2.0 * c / sigma
    mass = _log_chord_mass(alpha.ravel(), beta.ravel(), width.ravel()).reshape(d.shape)
    z = d / f.col("s_y")
    out = -0.5 * z * z - np.log(f.col("s_y")) - _LOG_SQRT_2PI + mass
    return np.where(inside, out, -np.inf)


def _chord2(d: FloatArray, f: _Frame) -> FloatArray:
    """``c^2 = R^2 - y^2 = (R - y)(R + y)`` at offsets ``d`` (M, K).

    Each factor is a difference with the nearer end of the chord, exact (Sterbenz)
    near that end, so the chord keeps its relative precision there.
    """
    return (f.col("d_hi") - d) * (d - f.col("d_lo"))


def _log_integrand_1d(d: FloatArray, f: _Frame) -> FloatArray:
    return _log_integrand(d[:, None], f)[:, 0]


def _psi_of_d(d: FloatArray, f: _Frame) -> FloatArray:
    """Angle from the top end, ``y = R cos(psi)``, of offsets ``d`` (shape (M,))."""
    t = np.clip(f.d_hi - d, 0.0, 2.0 * f.radius)
    return 2.0 * np.arcsin(np.sqrt(t / (2.0 * f.radius)))


def _nodes(
    f: _Frame, interior: BoolArray, v: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Offsets ``d``, Jacobians ``|dd/dv|`` and chords ``c`` at values ``v`` (M, K).

    ``v`` is ``d`` itself for interior entries and ``psi`` otherwise.
    """
    radius, inner = f.col("radius"), interior[:, None]
    half = np.sin(0.5 * v)
    d_psi = f.col("d_hi") - 2.0 * radius * half * half  # R - y = 2 R sin^2(psi/2)
    c_psi = radius * np.sin(v)  # also |dy/dpsi|
    d = np.where(inner, v, d_psi)
    chord = np.where(inner, np.sqrt(np.maximum(_chord2(d, f), 0.0)), c_psi)
    return d, np.where(inner, 1.0, c_psi), chord


# --------------------------------------------------------------------------
# Core
# --------------------------------------------------------------------------


def _log_p(mean: FloatArray, cov: FloatArray, radius: FloatArray) -> FloatArray:
    n = mean.shape[0]
    out = np.full(n, -np.inf)
    if n == 0:
        return out
    # Scale all lengths by a power of two (exact) so that R is in [0.5, 1).
    e_r = np.frexp(radius)[1]
    r = np.ldexp(radius, -e_r)
    m0, m1 = np.ldexp(mean[:, 0], -e_r), np.ldexp(mean[:, 1], -e_r)
    a = np.ldexp(cov[:, 0, 0], -2 * e_r)
    d = np.ldexp(cov[:, 1, 1], -2 * e_r)
    b = 0.5 * (np.ldexp(cov[:, 0, 1], -2 * e_r) + np.ldexp(cov[:, 1, 0], -2 * e_r))
    big = np.maximum(np.maximum(np.abs(a), np.abs(d)), np.abs(b))
    if np.any(np.maximum(np.abs(m0), np.abs(m1)) > _MAX_LENGTH) or np.any(big > _MAX_LENGTH**2):
        raise InvalidInputError(
            "mean and the standard deviations must be below 1e100 * radius", ("mean",)
        )

    rr = _two_prod(r, r)
    # R^2 - |m|^2 as a double-double: sign and size of the gap to the boundary.
    g = _dd_add(rr, _dd_neg(_dd_add(_two_prod(m0, m0), _two_prod(m1, m1))))

    # Eigen-structure on the covariance normalised by a power of two.
    zero = big <= _MIN_VARIANCE
    e_c = np.frexp(np.where(zero, 1.0, big))[1]
    an, bn, dn = (np.ldexp(v, -e_c) for v in (a, b, d))
    lam1 = 0.5 * (an + dn) + np.hypot(0.5 * (an - dn), bn)
    dt = _dd_add(_two_prod(an, dn), _dd_neg(_two_prod(bn, bn)))
    det = dt[0] + dt[1]
    # Rank one: exactly singular, or a minor standard deviation below 1e-20 of the
    # lengths in play (radius, |mean|), where no float input resolves it.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        minor = np.ldexp(det / lam1, e_c)
    length = np.maximum(r, np.hypot(m0, m1))
    rank1 = ~zero & ((det <= _RANK_TOL * lam1 * lam1) | (minor <= (_MINOR_RTOL * length) ** 2))
    full = ~zero & ~rank1

    # Sigma = 0: indicator of |m| <= R, boundary included.
    out[zero] = np.where(g[0][zero] + g[1][zero] >= 0.0, 0.0, -np.inf)

    # Principal frame: x along the major axis (cos t, sin t). The float rotation
    # (c, s) is made exactly orthonormal by dividing by sqrt(c^2 + s^2).
    theta = 0.5 * np.arctan2(2.0 * bn, an - dn)
    cs, sn = np.cos(theta), np.sin(theta)
    rho = _dd_add(_two_prod(cs, cs), _two_prod(sn, sn))
    delta = (rho[0] - 1.0) + rho[1]  # c^2 + s^2 = 1 + delta, |delta| ~ 1e-16
    mx = _dd_add(_two_prod(cs, m0), _two_prod(sn, m1))
    my = _dd_add(_two_prod(-sn, m0), _two_prod(cs, m1))
    mx = _two_sum(mx[0], mx[1] - 0.5 * delta * mx[0])
    my = _two_sum(my[0], my[1] - 0.5 * delta * my[0])

    if np.any(rank1):
        i = rank1
        # All mass on the line y = m_y: the normal mass of its chord along x.
        myi = (my[0][i], my[1][i])
        gy = _dd_add((rr[0][i], rr[1][i]), _dd_neg(_dd_mul(myi, myi)))
        c2 = gy[0] + gy[1]
        sigma = np.sqrt(np.ldexp(lam1[i], e_c[i]))
        c = np.sqrt(np.maximum(c2, 0.0))
        den = c + np.abs(mx[0][i])
        with np.errstate(divide="ignore", invalid="ignore"):
            alpha = (g[0][i] + g[1][i]) / (den * sigma)  # (c^2 - m_x^2) / (c + |m_x|)
            res = _log_chord_mass(alpha, den / sigma, 2.0 * c / sigma)
        out[i] = np.where(c2 > 0.0, res, -np.inf)

    if np.any(full):
        i = full
        c, s = cs[i], sn[i]
        cc, ss, sc = _two_prod(c, c), _two_prod(s, s), _two_prod(s, c)
        ai, bi, di = _dd(an[i]), _dd(bn[i]), _dd(dn[i])
        # Rotated covariance in double-double: the minor variance is a small
        # difference of O(lam1) terms, the cross term is at rounding level.
        syy = _dd_add(_dd_add(_dd_mul(ss, ai), _dd_mul(sc, _dd(-2.0 * bn[i]))), _dd_mul(cc, di))
        sxy = _dd_add(_dd_mul(sc, _two_sum(dn[i], -an[i])), _dd_mul(_dd_add(cc, _dd_neg(ss)), bi))
        inv_rho = 1.0 - delta[i]
        syy_n = (syy[0] + syy[1]) * inv_rho
        k = (sxy[0] + sxy[1]) * inv_rho / syy_n
        ec = e_c[i]
        mxi, myi = (mx[0][i], mx[1][i]), (my[0][i], my[1][i])
        # Reflect y so that m_y >= 0: the mass then sits in the top half.
        flip = myi[0] < 0.0
        myi = (np.where(flip, -myi[0], myi[0]), np.where(flip, -myi[1], myi[1]))
        k = np.where(flip, -k, k)
        d_hi = _dd_add(_dd(r[i]), _dd_neg(myi))
        d_lo = _dd_neg(_dd_add(_dd(r[i]), myi))
        m_x, m_y = mxi[0] + mxi[1], myi[0] + myi[1]
        frame = _Frame(
            radius=r[i],
            s_y=np.sqrt(np.ldexp(syy_n, ec)),
            sigma=np.sqrt(np.ldexp(det[i] / syy_n, ec)),
            k=k,
            m_x=m_x,
            m_y=m_y,
            big_m=m_y + k * m_x,
            q=1.0 + k * k,
            g_hi=g[0][i],
            g_lo=g[1][i],
            d_lo=d_lo[0] + d_lo[1],
            d_hi=d_hi[0] + d_hi[1],
        )
        s_x = np.sqrt(np.ldexp(lam1[i], ec))
        # One-dimensional bounds: P <= P(|y| <= R) and P <= P(|x| <= R).
        far = ((m_y - r[i]) > _SCREEN_Z * frame.s_y) | ((np.abs(m_x) - r[i]) > _SCREEN_Z * s_x)
        # A disc small next to Sigma: the expansion, exact to 1e-12 and free of the
        # chord ends, which an offset d from the mean cannot resolve once ulp(m_y)
        # approaches R.
        r2_tr = (frame.radius / frame.sigma) ** 2 * frame.q + (frame.radius / frame.s_y) ** 2
        small = r2_tr <= _SMALL_TRACE  # R^2 tr(Sigma^-1)
        res = np.full(frame.s_y.shape, -np.inf)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            idx = np.flatnonzero(~far & small)
            if idx.size:
                res[idx] = _log_p_small(frame.take(idx))
            idx = np.flatnonzero(~far & ~small)
            if idx.size:
                res[idx] = _integrate(frame.take(idx))
        out[i] = res
    # A probability cannot exceed 1; rounding in l_max + log(integral) could.
    return np.minimum(out, 0.0)


def _log_p_small(f: _Frame) -> FloatArray:
    """log P for rank-2 entries with a disc small next to Sigma (``R^2 tr Sigma^-1 <= 2e-6``).

    With ``g = Sigma^-1 m`` and ``H = Sigma^-1``, ``N(r; m, Sigma) = N(0; m, Sigma)
    exp(g.r - r^T H r / 2)``; with ``r = R u``, ``u`` uniform on the unit disc,

        P = pi R^2 N(0; m, Sigma) E[exp(x u_1 - q(u))],   x = R |g|,  q = R^2 u^T H u / 2

    in a frame with ``u_1`` along ``g``. ``E[exp(x u_1)] = 2 I_1(x) / x`` and, under
    the measure tilted by ``exp(x u_1)``, ``E[u_1^2] = 1 - 3 t`` and ``E[u_2^2] = t``
    with ``t = I_2(x) / (x I_1(x))``. Since ``0 <= q <= R^2 tr(H) / 2``,
    ``exp(-q) = 1 - q + O(q^2 / 2)`` leaves a relative error below
    ``(R^2 tr H)^2 / 8 = 5e-13``. Everything is computed from the principal frame
    (``y ~ N(m_y, s_y^2)``, ``x | y ~ N(m_x + k (y - m_y), sigma^2)``), where
    ``u^T H u = ((u_x - k u_y) / sigma)^2 + (u_y / s_y)^2``.
    """
    r, s_y, sigma, k = f.radius, f.s_y, f.sigma, f.k
    w = (f.m_x - k * f.m_y) / sigma  # Mahalanobis coordinates of the mean
    v = f.m_y / s_y
    gx, gy = r * w / sigma, r * (v / s_y - k * w / sigma)  # R Sigma^-1 m
    x = np.hypot(gx, gy)
    pos = x > 0.0
    ux = np.where(pos, gx / np.where(pos, x, 1.0), 1.0)
    uy = np.where(pos, gy / np.where(pos, x, 1.0), 0.0)
    h_g = (r * (ux - k * uy) / sigma) ** 2 + (r * uy / s_y) ** 2  # R^2 u^T H u along g
    h_tr = (r / sigma) ** 2 * f.q + (r / s_y) ** 2  # R^2 tr H
    tiny = x < 1e-4  # series: errors O(x^6)
    xs = np.where(tiny, 1.0, x)
    t = np.where(tiny, 0.25 - x * x / 96.0, special.ive(2, xs) / (xs * special.ive(1, xs)))
    log_a = np.where(tiny, x * x / 8.0 - x**4 / 384.0, np.log(2.0 * special.ive(1, xs) / xs) + xs)
    corr = -0.5 * (h_g * (1.0 - 3.0 * t) + (h_tr - h_g) * t)
    # log(pi R^2) + log N(0; m, Sigma), N(0) = exp(-(v^2 + w^2) / 2) / (2 pi s_y sigma).
    log_n = 2.0 * np.log(r) - math.log(2.0) - np.log(s_y) - np.log(sigma) - 0.5 * (v * v + w * w)
    return log_n + log_a + np.log1p(corr)


def _integrate(f: _Frame) -> FloatArray:
    """log P for rank-2 entries: mode, clip, then Gauss-Legendre (or quad)."""
    m = f.s_y.shape[0]
    # ---- Bracket. log h(d) = -d^2 / (2 s_y^2) + g(d) - log(s_y sqrt(2 pi)) with
    # g = log(chord mass) <= 0, so wherever log h >= log h(d_ref) - drop we have
    # d^2 <= d_ref^2 + 2 s_y^2 (drop - g(d_ref)). d_ref: the Gaussian peak, or a
    # point a spike-width inside the top end when the mean is beyond it.
    tau = np.minimum(f.radius, f.s_y * f.s_y / np.maximum(np.abs(f.d_hi), f.s_y))
    d_ref = np.minimum(0.0, f.d_hi - tau)
    g_ref = _log_integrand_1d(d_ref, f) + 0.5 * (d_ref / f.s_y) ** 2
    g_ref += np.log(f.s_y) + _LOG_SQRT_2PI
    bound = np.sqrt(d_ref * d_ref + 2.0 * f.s_y**2 * (_LOG_DROP + np.maximum(-g_ref, 0.0)))
    bound = np.where(np.isfinite(bound), bound, np.inf)
    lo, hi = np.maximum(f.d_lo, -bound), np.minimum(f.d_hi, bound)

    # ---- Mode: golden-section search (log h is concave, hence unimodal).
    a, b = lo, hi
    x1, x2 = b - _GOLD * (b - a), a + _GOLD * (b - a)
    f1, f2 = _log_integrand_1d(x1, f), _log_integrand_1d(x2, f)
    for _ in range(_GOLDEN_ITERS):
        right = f1 < f2  # the mode is in [x1, b]
        a, b = np.where(right, x1, a), np.where(right, b, x2)
        nx1 = np.where(right, x2, b - _GOLD * (b - a))
        nx2 = np.where(right, a + _GOLD * (b - a), x1)
        fe = _log_integrand_1d(np.where(right, nx2, nx1), f)
        f1, f2 = np.where(right, f2, fe), np.where(right, fe, f1)
        x1, x2 = nx1, nx2
    mode = np.where(f1 >= f2, x1, x2)
    l_max = np.maximum(f1, f2)
    if np.any(np.isnan(l_max)):
        raise FloatingPointError("p_disc: integrand is NaN at its mode (internal error)")
    dead = ~np.isfinite(l_max)  # underflowed everywhere: P = 0

    # ---- Clip points where log h = l_max - drop, both sides in one bisection.
    both = f.take(np.concatenate([np.arange(m), np.arange(m)]))
    target = np.concatenate([l_max, l_max]) - _LOG_DROP
    ends = np.concatenate([lo, hi])
    keep_end = _log_integrand_1d(ends, both) >= target
    below, above = ends, np.concatenate([mode, mode])
    for _ in range(_CLIP_ITERS):
        mid = 0.5 * (below + above)
        up = _log_integrand_1d(mid, both) >= target
        below, above = np.where(up, below, mid), np.where(up, mid, above)
    clip = np.where(keep_end, ends, below)
    d_a, d_b = clip[:m], clip[m:]

    # ---- Variable: d for intervals well inside the chord (exact offsets from the
    # mean); psi otherwise. In psi the integrand is analytic through the ends of the
    # chord; in d, c(y) has square-root branch points there, harmless only if they
    # are at least an interval length away.
    # A clip point (nearly) at an end of the chord is moved onto it: in d the end
    # may be unresolvable (ulp(m_y) >> R), in psi it is a regular point.
    length = d_b - d_a
    gap_a, gap_b = d_a - f.d_lo, f.d_hi - d_b
    interior = (gap_b >= length) & (gap_a >= length)
    psi_a = np.where(gap_a <= _END_SNAP * length, np.pi, _psi_of_d(d_a, f))
    psi_b = np.where(gap_b <= _END_SNAP * length, 0.0, _psi_of_d(d_b, f))
    psi_m = np.clip(_psi_of_d(mode, f), psi_b, psi_a)
    lo_v = np.where(interior, d_a, psi_b)
    mid_v = np.where(interior, mode, psi_m)
    hi_v = np.where(interior, d_b, psi_a)

    # ---- Composite Gauss-Legendre, panels doubled until two estimates agree.
    # Noise floor: log h carries an absolute rounding error ~eps * |log h|, so in a
    # far tail two estimates cannot agree better than that.
    tol = _CONVERGED_RTOL + 4.0 * _EPS * (np.abs(l_max) + _LOG_DROP)
    integral = np.full(m, np.nan)
    integral[dead] = 0.0
    todo = np.flatnonzero(~dead)
    if todo.size == 0:  # everything underflowed: no quadrature left to do
        return np.full(m, -np.inf)
    prev = _gl(f.take(todo), interior[todo], l_max[todo], lo_v[todo], mid_v[todo], hi_v[todo], 2)
    for panels in _PANELS[1:]:
        if todo.size == 0:
            break
        cur = _gl(
            f.take(todo), interior[todo], l_max[todo], lo_v[todo], mid_v[todo], hi_v[todo], panels
        )
        done = np.abs(cur - prev) <= tol[todo] * cur
        integral[todo[done]] = cur[done]
        todo, prev = todo[~done], cur[~done]
    for j in todo:  # rare: adaptive quadrature, one entry at a time
        integral[j] = _quad_one(
            f.take(np.array([j])), bool(interior[j]), lo_v[j], mid_v[j], hi_v[j], l_max[j], tol[j]
        )
    with np.errstate(divide="ignore"):
        result = np.where(dead, -np.inf, l_max + np.log(integral))
    if np.any(np.isnan(result)):
        raise FloatingPointError("p_disc: quadrature produced NaN (internal error)")
    return result


def _gl(
    f: _Frame,
    interior: BoolArray,
    l_max: FloatArray,
    lo: FloatArray,
    mid: FloatArray,
    hi: FloatArray,
    panels: int,
) -> FloatArray:
    """Gauss-Legendre of exp(log h - l_max), ``panels / 2`` equal panels each side of mid."""
    half = panels // 2
    frac = np.arange(half + 1) / half
    left = lo[:, None] + (mid - lo)[:, None] * frac
    right = mid[:, None] + (hi - mid)[:, None] * frac
    edges = np.concatenate([left, right[:, 1:]], axis=1)  # (M, panels + 1)
    p_lo, p_hi = edges[:, :-1, None], edges[:, 1:, None]
    scale = 0.5 * (p_hi - p_lo)
    v = (0.5 * (p_lo + p_hi) + scale * _GL_X).reshape(lo.shape[0], -1)
    w = (scale * _GL_W).reshape(lo.shape[0], -1)
    d, jac, chord = _nodes(f, interior, v)
    vals = np.exp(_log_integrand(d, f, chord) - l_max[:, None]) * jac
    return np.sum(np.where(w != 0.0, vals * w, 0.0), axis=1)


def _quad_one(
    f: _Frame, interior: bool, lo: float, mid: float, hi: float, l_max: float, rtol: float
) -> float:
    """Adaptive quadrature of exp(log h - l_max) for one entry (``f`` has length 1)."""
    lmax = np.array([l_max])
    inner = np.array([interior])

    def integrand(x: float) -> float:
        d, jac, chord = _nodes(f, inner, np.array([[x]]))
        return float(np.exp(_log_integrand(d, f, chord) - lmax[:, None])[0, 0] * jac[0, 0])

    total, error = 0.0, 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        for p, q in ((lo, mid), (mid, hi)):
            if q > p:
                val, err = integrate.quad(
                    integrand, p, q, epsabs=0.0, epsrel=max(_QUAD_EPSREL, 0.1 * rtol), limit=500
                )[:2]
                total, error = total + val, error + err
    if not error <= max(1e-9, rtol) * total:  # never seen in testing; say so if it happens
        warnings.warn(
            f"p_disc: adaptive quadrature reached only {error / total:.1e} relative accuracy",
            RuntimeWarning,
            stacklevel=2,
        )
    return total
