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
by Newton steps on the analytic first and second derivatives of ``log h``, from the
better of two guesses (almost always within half a peak width already) and
safeguarded by bisection; the interval is clipped where the integrand is
``exp(-36)`` below the mode, by tangent steps from outside (a tangent of a concave
function lies above it, so a clip point never cuts into the mass); the rest is
Gauss–Kronrod, one panel each side of the mode, either in ``y`` (intervals well
inside the chord) or in ``psi`` with ``y = R cos(psi)`` (near an end of the chord,
where ``c(y)`` has a square-root singularity that the substitution removes). The
31-point Kronrod rule embeds the 15-point Gauss rule; their difference is the
error of the Gauss rule, far above that of the Kronrod rule (exact to degree 47
against 29). Where the two differ by more than 1e-7, the side(s) of the mode whose
own difference exceeds half that get 2 panels (the other side keeps its estimate);
entries still not converged are redone with 4, then 8 panels a side; the few that
still do not converge are redone with adaptive ``scipy.integrate.quad``. Each step
treats all entries at once with array operations (a loop runs over a few fixed
steps, or over blocks of entries, never one entry at a time, except for that last
resort), entries never interact, and everything is done in log space, so far tails
come back as themselves, not as 0.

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
# Clip where the integrand is exp(-36) below its mode. By log-concavity the mass cut
# off each side is below exp(-36) = 2.3e-16 of the mass kept on that side.
_LOG_DROP = 36.0
# The mode is taken as found when a Newton step from the point is below this many
# peak widths (log h then within 0.125 of its maximum: it only scales the integrand
# and splits the interval). Entries not there at the start take up to _NEWTON_ITERS
# safeguarded steps, on their own.
_MODE_TOL = 0.5
_NEWTON_ITERS = 80
_CLIP_STEPS = 1  # evaluations per clip point (each a tangent step from the last)
_END_SNAP = 0.01  # clip points this close to an end (in interval lengths) snap to it
_PANELS = (1, 2, 4, 8)  # Gauss-Kronrod panels each side of the mode, until converged
# (2: only on a side that carries the excess error, see _refine_sides)
_BLOCK_NODES = 16384  # quadrature nodes evaluated at once (temporaries stay in cache)
# Accept the Kronrod estimate when it is within this of the embedded Gauss one. For an
# analytic integrand the Gauss error goes as rho^-30 and the Kronrod one as rho^-48.
# Measured on 5,000 random entries against the previous, independently validated
# implementation: with |K - G| below 3e-7 the Kronrod estimate was within 3e-15 of it
# (beyond rounding in far tails), up to 1e-6 within 3e-14.
_CONVERGED_RTOL = 1e-7
_QUAD_EPSREL = 1e-13
# R^2 tr(Sigma^-1) at most this (R below ~1e-3 of the smaller standard deviation):
# the small-disc expansion, relative error below this squared / 8 = 5e-13.
_SMALL_TRACE = 2e-6

# QUADPACK's 31-point Kronrod rule (qk31, computed in 80-digit arithmetic by L. W.
# Fullerton): the positive nodes, of which 2, 4, ..., 16 are those of the 15-point
# Gauss rule, with weights _WG15.
_XK31 = (
    0.998002298693397060285172840152271, 0.987992518020485428489565718586613,
    0.967739075679139134257347978784337, 0.937273392400705904307758947710209,
    0.897264532344081900882509656454496, 0.848206583410427216200648320774217,
    0.790418501442465932967649294817947, 0.724417731360170047416186054613938,
    0.650996741297416970533735895313275, 0.570972172608538847537226737253911,
    0.485081863640239680693655740232351, 0.394151347077563369897207370981045,
    0.299180007153168812166780024266389, 0.201194093997434522300628303394596,
    0.101142066918717499027074231447392, 0.0,
)  # fmt: skip
_WK31 = (
    0.005377479872923348987792051430128, 0.015007947329316122538374763075807,
    0.025460847326715320186874001019653, 0.035346360791375846222037948478360,
    0.044589751324764876608227299373280, 0.053481524690928087265343147239430,
    0.062009567800670640285139230960803, 0.069854121318728258709520077099147,
    0.076849680757720378894432777482659, 0.083080502823133021038289247286104,
    0.088564443056211770647275443693774, 0.093126598170825321225486872747346,
    0.096642726983623678505179907627589, 0.099173598721791959332393173484603,
    0.100769845523875595044946662617570, 0.101330007014791549017374792767493,
)  # fmt: skip
_WG15 = (
    0.030753241996117268354628393577204, 0.070366047488108124709267416450667,
    0.107159220467171935011869546685869, 0.139570677926154314447804794511028,
    0.166269205816993933553200860481209, 0.186161000015562211026800561866423,
    0.198431485327111576456118326443839, 0.202578241925561272880620199967519,
)  # fmt: skip


def _kronrod() -> tuple[FloatArray, FloatArray]:
    """The 31 nodes on [-1, 1] and a (31, 2) matrix of weights: Kronrod, Kronrod - Gauss."""
    half, wk = np.array(_XK31), np.array(_WK31)
    wg = np.zeros(half.size)
    wg[1::2] = _WG15
    x = np.concatenate([-half, half[-2::-1]])
    w = np.stack([wk, wk - wg], axis=1)
    return x, np.concatenate([w, w[-2::-1]])


_GK_X, _GK_W = _kronrod()
# The 8-point Gauss-Legendre rule with nodes on [0, 1], for a narrow chord's mass
# (see _log_chord_mass).
_GL8_X, _GL8_W = np.polynomial.legendre.leggauss(8)
_FLAT_RULE = (0.5 * (_GL8_X + 1.0), _GL8_W)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_INV_SQRT2 = 1.0 / math.sqrt(2.0)
_EXP_FLOOR = -690.0  # see _exp_floored
# Chord masses Phi(a) - Phi(-b) with a >= -20 sqrt(2) (Phi(a) > 1e-176) come from erfc
# directly (see _log_chord_mass); its argument is capped at 26 (erfc(26) ~ 6e-296).
_ERFC_REACH = 20.0 * math.sqrt(2.0)
_ERFC_CAP = 26.0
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
    # Infinities and NaN are handled where they arise (0 * inf at the chord ends,
    # exp underflow in far tails, ...); floating-point warnings would only be noise.
    with np.errstate(all="ignore"):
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


def _exp_floored(x: FloatArray) -> FloatArray:
    """``exp(x)`` in place, with ``x`` raised to at least -690 first.

    Results below ~1e-308 are subnormal, and numpy's exp and the products that
    follow take ~100 times longer on them. Every use here ends up adding such a value
    (times modest factors) to something far larger, so 1e-300 instead of a smaller
    number changes no result.
    """
    np.maximum(x, _EXP_FLOOR, out=x)
    return np.exp(x, out=x)


def _flat_integral(a: FloatArray, w: FloatArray) -> FloatArray:
    """``int_0^w exp(-v a - v^2 / 2) dv`` by 8-point Gauss-Legendre, shapes (n,).

    Node by node into one accumulator (no (8, n) temporaries), in a fixed order.
    """
    total = np.zeros_like(a)
    v, e = np.empty_like(a), np.empty_like(a)
    for t, weight in zip(*_FLAT_RULE, strict=True):
        np.multiply(w, t, out=v)
        np.multiply(v, -0.5, out=e)
        e -= a
        e *= v  # -v (a + v / 2)
        np.exp(e, out=e)
        e *= weight
        total += e
    total *= 0.5 * w
    return total


def _log_chord_mass(alpha: FloatArray, beta: FloatArray, width: FloatArray) -> FloatArray:
    """``log(Phi(alpha) - Phi(-beta))`` elementwise, for ``beta >= 0``, ``alpha <= beta``.

    ``width = alpha + beta`` is passed separately because callers know it more
    accurately than the sum (it is ``2 c / sigma``). Any shape. Like every helper
    below, it runs with floating-point warnings off (:func:`log_p_disc` sets that).

    What matters is the absolute error of the logarithm (it is the relative error of
    the integrand): each of the four cases below keeps it to a few ulps of
    ``max(1, |log|)`` (checked against mpmath).
    """
    shape = alpha.shape
    alpha, beta, width = alpha.ravel(), beta.ravel(), width.ravel()
    out = np.empty_like(alpha)
    inner = alpha > 0.0
    # Both limits <= 0 and w |a| + w^2 / 2 <= 0.5: a narrow chord in the lower tail.
    narrow = ~inner & (width * (width - 2.0 * alpha) <= 1.0)
    idx = np.flatnonzero(inner)
    if idx.size:
        # The interval straddles 0: a sum of two positive erf values, with no
        # cancellation even for a tiny chord, and within an ulp of 1 for a wide one.
        a, b = alpha[idx], beta[idx]
        out[idx] = np.log(0.5 * (special.erf(a * _INV_SQRT2) + special.erf(b * _INV_SQRT2)))
    idx = np.flatnonzero(narrow)
    if idx.size:
        # Phi(a) - Phi(a - w) = phi(a) * int_0^w exp(-v |a| - v^2 / 2) dv. With
        # w |a| + w^2 / 2 <= 0.5 the integrand is positive and nearly flat and 8-point
        # Gauss-Legendre is exact to rounding, where a difference would cancel
        # (checked against mpmath). One rule for every entry: choosing fewer points
        # where they suffice cost more in gathering the groups than it saved.
        a, w = -alpha[idx], width[idx]
        res = np.log(_flat_integral(a, w))
        res -= 0.5 * a * a + _LOG_SQRT_2PI
        out[idx] = res
    outer = ~inner & ~narrow
    near = outer & (alpha >= -_ERFC_REACH)
    idx = np.flatnonzero(near)
    if idx.size:
        # Both limits <= 0, the chord wider, not far in the tail: Phi(-b) / Phi(a) <
        # exp(-1/2), so the difference of the complementary error functions loses at
        # most 2 bits, and each is as accurate as the scaled ones below there (both
        # ~x^2 ulps at x; checked against mpmath), at half their cost. The upper
        # argument is capped where erfc stays normal (its value then is below 1e-120
        # of the other's: no effect, and no slow subnormals).
        ea = special.erfc(alpha[idx] * -_INV_SQRT2)
        eb = beta[idx] * _INV_SQRT2
        np.minimum(eb, _ERFC_CAP, out=eb)
        ea -= special.erfc(eb, out=eb)
        ea *= 0.5
        out[idx] = np.log(ea, out=ea)
    idx = np.flatnonzero(outer & ~near)
    if idx.size:
        # Both limits <= 0, the chord wider: log Phi(a) + log(1 - ratio) with
        # ratio = Phi(-b) / Phi(a) = (erfcx(b / sqrt 2) / erfcx(-a / sqrt 2))
        # exp(-(b^2 - a^2) / 2) < exp(-1/2), b^2 - a^2 = w (b - a) free of cancellation.
        # Scaled complementary error functions do not underflow however far the tail.
        a, b, w = alpha[idx], beta[idx], width[idx]
        ea = special.erfcx(a * -_INV_SQRT2)
        ratio = b - a
        ratio *= w
        ratio *= -0.5
        _exp_floored(ratio)
        ratio *= special.erfcx(b * _INV_SQRT2)
        ratio /= ea
        np.negative(ratio, out=ratio)
        res = np.log1p(ratio, out=ratio)
        ea *= 0.5
        res += np.log(ea, out=ea)
        res -= 0.5 * a * a
        out[idx] = res
    return out.reshape(shape)


# --------------------------------------------------------------------------
# Rank-2 entries: the integrand in the principal frame
# --------------------------------------------------------------------------


@dataclass
class _Frame:
    """Rank-2 entries in the principal frame, each field shape (M,), lengths / R-scale.

    The integration variable is ``d = y - m_y`` (offset from the mean along the
    minor axis), after reflecting ``y`` so that ``m_y >= 0``. Arrays of nodes have
    shape (K, M), entries last: the fields broadcast against them, and numpy's inner
    loops run along the long axis.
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

    def take(self, idx: IntArray | slice) -> _Frame:
        """The entries ``idx`` (a slice gives views, not copies)."""
        return _Frame(*(getattr(self, name)[idx] for name in _FRAME_FIELDS))


_FRAME_FIELDS = tuple(fl.name for fl in fields(_Frame))


def _chord_limits(
    d: FloatArray, f: _Frame, chord: FloatArray | None = None
) -> tuple[BoolArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """``inside, c, alpha, beta, width`` at offsets ``d`` of shape (M,) or (K, M).

    ``x | y`` has the normal mass ``Phi(alpha) - Phi(-beta)`` on the chord ``|x| <= c``,
    ``width = alpha + beta = 2 c / sigma``. ``chord``, if given, is ``c(y)`` computed
    from the end of the disc (accurate when the mean is far from the disc), and is
    overwritten; otherwise ``c`` is computed from ``d``.
    """
    c = _chord2(d, f) if chord is None else chord
    inside = c > 0.0
    if chord is None:
        np.sqrt(c, out=c)
    np.copyto(c, 1.0, where=~inside)
    mu = f.k * d
    mu += f.m_x
    np.abs(mu, out=mu)
    den = c + mu
    # c^2 - mu^2 = R^2 - |(mu, y)|^2, either about the mean (R^2 - |m|^2 is exact)
    # or directly, whichever has the smaller rounding error.
    lin = f.q * d
    lin += 2.0 * f.big_m
    lin *= d
    d2 = f.g_hi - lin
    d2 += f.g_lo
    direct = c - mu
    direct *= den
    np.abs(lin, out=lin)
    np.copyto(d2, direct, where=lin >= den * den)
    alpha = d2
    alpha /= den
    alpha /= f.sigma
    beta = den
    beta /= f.sigma
    width = c * 2.0
    width /= f.sigma
    return inside, c, alpha, beta, width


def _log_integrand(d: FloatArray, f: _Frame, chord: FloatArray | None = None) -> FloatArray:
    """log of the y-integrand at offsets ``d`` (M,) or (K, M); ``chord`` as in _chord_limits."""
    inside, _, alpha, beta, width = _chord_limits(d, f, chord)
    out = _log_chord_mass(alpha, beta, width)
    z = d / f.s_y
    z *= z
    z *= 0.5
    out -= z
    out -= np.log(f.s_y) + _LOG_SQRT_2PI
    np.copyto(out, -np.inf, where=~inside)
    return out


def _log_integrand_slopes(
    d: FloatArray, f: _Frame, second: bool
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """log h at offsets ``d`` (shape (M,)), its derivative and, if ``second``, the second.

    For the mode search and the clip points only, which need a few correct digits.
    With ``u = alpha`` and ``l = -beta`` the limits and ``M = Phi(u) - Phi(l)``,
    ``(log M)' = (phi(u) u' - phi(l) l') / M`` and ``(log M)'' = M'' / M - (M' / M)^2``,
    where ``c' = -y / c``, ``c'' = -R^2 / c^3`` and ``mu' = +-k``. Outside the chord the
    slope is infinite, pointing back inside.
    """
    inside, c, alpha, beta, width = _chord_limits(d, f)
    mass = _log_chord_mass(alpha, beta, width)
    z = d / f.s_y
    log_h = np.where(inside, -0.5 * z * z - np.log(f.s_y) - _LOG_SQRT_2PI + mass, -np.inf)
    inv_sigma = 1.0 / f.sigma
    dc = -(f.m_y + d) / c
    dmu = f.k * np.sign(f.m_x + f.k * d)
    du, dl = (dc - dmu) * inv_sigma, -(dc + dmu) * inv_sigma
    pa = _exp_floored(-0.5 * alpha * alpha - _LOG_SQRT_2PI - mass)  # phi(u) / M
    pb = _exp_floored(-0.5 * beta * beta - _LOG_SQRT_2PI - mass)  # phi(l) / M
    m1 = pa * du - pb * dl
    inv_var = 1.0 / f.s_y**2
    slope = np.where(inside, m1 - d * inv_var, np.where(d > -f.m_y, -np.inf, np.inf))
    if not second:
        return log_h, slope, np.full_like(slope, np.nan)
    ddc = -(f.radius**2) / (c * c * c) * inv_sigma  # u'' = -l''
    m2 = pa * (ddc - alpha * du * du) + pb * (ddc - beta * dl * dl)
    return log_h, slope, np.where(inside, m2 - m1 * m1 - inv_var, np.nan)


def _chord2(d: FloatArray, f: _Frame) -> FloatArray:
    """``c^2 = R^2 - y^2 = (R - y)(R + y)`` at offsets ``d`` (M,) or (K, M).

    Each factor is a difference with the nearer end of the chord, exact (Sterbenz)
    near that end, so the chord keeps its relative precision there.
    """
    return (f.d_hi - d) * (d - f.d_lo)


def _psi_of_d(d: FloatArray, f: _Frame) -> FloatArray:
    """Angle from the top end, ``y = R cos(psi)``, of offsets ``d`` (shape (M,))."""
    t = np.clip(f.d_hi - d, 0.0, 2.0 * f.radius)
    return 2.0 * np.arcsin(np.sqrt(t / (2.0 * f.radius)))


def _nodes(
    f: _Frame, interior: BoolArray, v: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Offsets ``d``, chords ``c`` and psi Jacobians at values ``v`` (K, M).

    ``v`` is ``d`` itself for interior entries and ``psi`` otherwise. The interior
    entries must come first (:func:`_integrate` sorts them so): the others are then a
    slice, not a gather, and the Jacobian ``|dy/dpsi|`` (K, number of psi entries)
    is that of those last columns (1 for the interior ones).
    """
    k = int(np.count_nonzero(interior))
    if not interior[:k].all():
        raise AssertionError("p_disc: interior entries must come first (internal error)")
    if k == 0:  # psi only (the common case): the same operations, without the halves
        half = np.multiply(v, 0.5)
        np.sin(half, out=half)
        d = np.multiply(half, 2.0 * f.radius)
        d *= half
        np.subtract(f.d_hi, d, out=d)  # R - y = 2 R sin^2(psi/2)
        jac = np.sin(v)
        jac *= f.radius  # |dy/dpsi|, also the chord (a copy: _chord_limits overwrites it)
        return d, jac.copy(), jac
    d, chord = np.empty_like(v), np.empty_like(v)
    d[:, :k] = inner = v[:, :k]
    chord[:, :k] = np.sqrt(np.maximum((f.d_hi[:k] - inner) * (inner - f.d_lo[:k]), 0.0))
    psi, radius = v[:, k:], f.radius[k:]
    half = np.sin(0.5 * psi)
    d[:, k:] = f.d_hi[k:] - 2.0 * radius * half * half  # R - y = 2 R sin^2(psi/2)
    chord[:, k:] = jac = radius * np.sin(psi)  # also |dy/dpsi|
    return d, chord, jac


# --------------------------------------------------------------------------
# Core
# --------------------------------------------------------------------------


def _rows(*arrays: FloatArray) -> FloatArray:
    """Arrays of shape (N,) as the rows of one (K, N) array (np.stack, but faster)."""
    return np.concatenate(arrays).reshape(len(arrays), -1)


def _stack(*pairs: tuple[FloatArray, FloatArray]) -> tuple[FloatArray, FloatArray]:
    """Double-doubles (hi, lo) stacked into one, to batch an operation over them."""
    return _rows(*(hi for hi, _ in pairs)), _rows(*(lo for _, lo in pairs))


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

    # Eigen-structure on the covariance normalised by a power of two.
    zero = big <= _MIN_VARIANCE
    e_c = np.frexp(np.where(zero, 1.0, big))[1]
    an, bn, dn = (np.ldexp(v, -e_c) for v in (a, b, d))
    lam1 = 0.5 * (an + dn) + np.hypot(0.5 * (an - dn), bn)
    # Principal frame: x along the major axis (cos t, sin t).
    theta = 0.5 * np.arctan2(2.0 * bn, an - dn)
    cs, sn = np.cos(theta), np.sin(theta)

    # Error-free products and sums, each kind batched over all the pairs that need it
    # (for small N the count of numpy calls, not of elements, sets the time).
    p = _two_prod(
        _rows(r, m0, m1, an, bn, cs, sn, cs, sn, -sn, cs, sn),
        _rows(r, m0, m1, dn, bn, cs, sn, m0, m1, m0, m1, cs),
    )
    rr, m00, m11, adn, bbn, cc, ss, cm0, sm1, sm0, cm1, sc = ((p[0][j], p[1][j]) for j in range(12))
    q = _dd_add(_stack(m00, adn, cc, cm0, sm0), _stack(m11, _dd_neg(bbn), ss, sm1, cm1))
    mm, dt, rho, mx, my = ((q[0][j], q[1][j]) for j in range(5))
    # R^2 - |m|^2 as a double-double: sign and size of the gap to the boundary.
    g = _dd_add(rr, _dd_neg(mm))
    det = dt[0] + dt[1]
    # Rank one: exactly singular, or a minor standard deviation below 1e-20 of the
    # lengths in play (radius, |mean|), where no float input resolves it.
    minor = np.ldexp(det / lam1, e_c)
    length = np.maximum(r, np.hypot(m0, m1))
    rank1 = ~zero & ((det <= _RANK_TOL * lam1 * lam1) | (minor <= (_MINOR_RTOL * length) ** 2))
    full = ~zero & ~rank1

    # Sigma = 0: indicator of |m| <= R, boundary included.
    out[zero] = np.where(g[0][zero] + g[1][zero] >= 0.0, 0.0, -np.inf)

    # The float rotation (c, s) is made exactly orthonormal by dividing by
    # sqrt(c^2 + s^2): the rotated mean.
    delta = (rho[0] - 1.0) + rho[1]  # c^2 + s^2 = 1 + delta, |delta| ~ 1e-16
    hi, lo = q[0][3:], q[1][3:]  # m_x and m_y
    t = _two_sum(hi, lo - 0.5 * delta * hi)
    mx, my = (t[0][0], t[1][0]), (t[0][1], t[1][1])

    if rank1.any():
        i = rank1
        # All mass on the line y = m_y: the normal mass of its chord along x.
        myi = (my[0][i], my[1][i])
        gy = _dd_add((rr[0][i], rr[1][i]), _dd_neg(_dd_mul(myi, myi)))
        c2 = gy[0] + gy[1]
        sigma = np.sqrt(np.ldexp(lam1[i], e_c[i]))
        c = np.sqrt(np.maximum(c2, 0.0))
        den = c + np.abs(mx[0][i])
        alpha = (g[0][i] + g[1][i]) / (den * sigma)  # (c^2 - m_x^2) / (c + |m_x|)
        res = _log_chord_mass(alpha, den / sigma, 2.0 * c / sigma)
        out[i] = np.where(c2 > 0.0, res, -np.inf)

    if full.any():
        i = np.flatnonzero(full)
        # Rotated covariance in double-double: the minor variance is a small
        # difference of O(lam1) terms, the cross term is at rounding level.
        ai, bi, di = _dd(an), _dd(bn), _dd(dn)
        u = _dd_mul(
            _stack(ss, sc, cc, sc, _dd_add(cc, _dd_neg(ss))),
            _stack(ai, _dd(-2.0 * bn), di, _two_sum(dn, -an), bi),
        )
        ss_a, sc_b, cc_d, sc_da, cs_b = ((u[0][j], u[1][j]) for j in range(5))
        v = _dd_add(_stack(ss_a, sc_da), _stack(sc_b, cs_b))
        syy = _dd_add((v[0][0], v[1][0]), cc_d)
        sxy = (v[0][1], v[1][1])
        inv_rho = 1.0 - delta
        syy_n = (syy[0] + syy[1]) * inv_rho
        k = (sxy[0] + sxy[1]) * inv_rho / syy_n
        # Reflect y so that m_y >= 0: the mass then sits in the top half.
        flip = my[0] < 0.0
        my = (np.where(flip, -my[0], my[0]), np.where(flip, -my[1], my[1]))
        k = np.where(flip, -k, k)
        ends = _dd_add(_dd(_rows(r, r)), _stack(_dd_neg(my), my))
        m_x, m_y = mx[0] + mx[1], my[0] + my[1]
        frame = _Frame(
            radius=r,
            s_y=np.sqrt(np.ldexp(syy_n, e_c)),
            sigma=np.sqrt(np.ldexp(det / syy_n, e_c)),
            k=k,
            m_x=m_x,
            m_y=m_y,
            big_m=m_y + k * m_x,
            q=1.0 + k * k,
            g_hi=g[0],
            g_lo=g[1],
            d_lo=-(ends[0][1] + ends[1][1]),  # -(R + m_y)
            d_hi=ends[0][0] + ends[1][0],  # R - m_y
        ).take(i)
        s_x = np.sqrt(np.ldexp(lam1[i], e_c[i]))
        # One-dimensional bounds: P <= P(|y| <= R) and P <= P(|x| <= R); and the radial
        # one, for a mean outside the disc by h = |m| - R: the disc lies beyond h of the
        # mean, so P <= P(|r - m| >= h) <= exp(-h^2 / (2 lam1)) (chi-square, 2 dof).
        # Without it a mean far outside, but inside both strips, reached the quadrature
        # with every node in a tail beyond float range (it answered 1 for 0).
        outside = -(frame.g_hi + frame.g_lo) / (np.hypot(frame.m_x, frame.m_y) + frame.radius)
        far = (
            ((frame.m_y - frame.radius) > _SCREEN_Z * frame.s_y)
            | ((np.abs(frame.m_x) - frame.radius) > _SCREEN_Z * s_x)
            | (outside > _SCREEN_Z * s_x)
        )
        # A disc small next to Sigma: the expansion, exact to 1e-12 and free of the
        # chord ends, which an offset d from the mean cannot resolve once ulp(m_y)
        # approaches R.
        r2_tr = (frame.radius / frame.sigma) ** 2 * frame.q + (frame.radius / frame.s_y) ** 2
        small = r2_tr <= _SMALL_TRACE  # R^2 tr(Sigma^-1)
        res = np.full(frame.s_y.shape, -np.inf)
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
    """log P for rank-2 entries: mode, clip, then Gauss-Kronrod (or quad)."""
    m = f.s_y.shape[0]
    # ---- Start and bracket. Two candidates for the mode: the Gaussian peak d = 0 (or,
    # with the mean beyond the top end, a spike-width inside that end), and the point
    # of the circle nearest the mean in the metric of Sigma; the higher one starts the
    # search. log h(d) = -d^2 / (2 s_y^2) + g(d) - log(s_y sqrt(2 pi)) with g = log(chord
    # mass) <= 0, so wherever log h >= log h(d_ref) - drop, for either candidate d_ref,
    # d^2 / (2 s_y^2) <= drop - log h(d_ref) - log(s_y sqrt(2 pi)).
    tau = np.minimum(f.radius, f.s_y * f.s_y / np.maximum(np.abs(f.d_hi), f.s_y))
    cand = np.concatenate([np.minimum(0.0, f.d_hi - 0.5 * tau), _nearest_on_circle(f)])
    both = f.take(np.concatenate([np.arange(m), np.arange(m)]))
    fc, g1c, g2c = (t.reshape(2, m) for t in _log_integrand_slopes(cand, both, second=True))
    cand = cand.reshape(2, m)
    pick = fc[1] > fc[0]  # NaN loses
    x, fx, g1, g2 = (np.where(pick, t[1], t[0]) for t in (cand, fc, g1c, g2c))
    excess = np.maximum(-(fx + np.log(f.s_y) + _LOG_SQRT_2PI), 0.0)
    bound = f.s_y * np.sqrt(2.0 * (_LOG_DROP + excess))
    bound = np.where(np.isfinite(bound), bound, np.inf)
    lo, hi = np.maximum(f.d_lo, -bound), np.minimum(f.d_hi, bound)
    # The signs of the slopes at both candidates narrow the bracket of the mode.
    a = np.maximum(lo, np.where(g1c > 0.0, cand, -np.inf).max(axis=0))
    b = np.minimum(hi, np.where(g1c < 0.0, cand, np.inf).min(axis=0))
    ok = a <= b  # (only rounding could make them cross)
    a, b = np.where(ok, a, lo), np.where(ok, b, hi)

    # ---- Mode: the start is judged; the few entries not yet at the mode take Newton
    # steps on the slope (log h is concave, hence unimodal), safeguarded by that
    # bracket, on their own.
    state, done = _newton(f, 0, (a, b, x, fx, g1, g2, x, fx, g2))
    late = np.flatnonzero(~done)
    if late.size:
        steps, _ = _newton(f.take(late), _NEWTON_ITERS, tuple(s[late] for s in state))
        for s, t in zip(state, steps, strict=True):
            s[late] = t
    mode, l_max, curv = state[6:9]
    if np.isnan(l_max).any():
        raise FloatingPointError("p_disc: integrand is NaN at its mode (internal error)")
    dead = ~np.isfinite(l_max)  # underflowed everywhere: P = 0

    # ---- Clip points where log h = l_max - drop, both sides in one pass: a first
    # guess from the curvature at the mode, then tangents from outside.
    reach = np.sqrt(2.0 * _LOG_DROP / -curv)
    reach = np.where(reach > 0.0, reach, np.inf)  # NaN (no curvature) too
    clip = _clip(
        both,
        np.concatenate([mode, mode]),
        np.concatenate([l_max, l_max]) - _LOG_DROP,
        np.concatenate([lo, hi]),
        np.concatenate([-reach, reach]),
    )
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
    # Interior entries first: the nodes of the others are then a slice (see _nodes).
    order = np.argsort(~interior, kind="stable")
    f = f.take(order)
    interior, dead = interior[order], dead[order]
    l_max, lo_v, mid_v, hi_v = l_max[order], lo_v[order], mid_v[order], hi_v[order]

    # ---- Gauss-Kronrod, panels doubled until the Kronrod and Gauss estimates agree.
    # Noise floor: log h carries an absolute rounding error ~eps * |log h|, so in a
    # far tail two estimates cannot agree better than that.
    noise = 4.0 * _EPS * (np.abs(l_max) + _LOG_DROP)
    tol = _CONVERGED_RTOL + noise
    integral = np.full(m, np.nan)
    integral[dead] = 0.0
    todo = np.flatnonzero(~dead)
    if todo.size:
        sub = f if todo.size == m else f.take(todo)
        est, err = _gk(sub, interior[todo], l_max[todo], lo_v[todo], mid_v[todo], hi_v[todo], 1)
        todo, est, err = _accept(integral, todo, est, err, tol)
        if todo.size:
            # Only the side(s) of the mode that carry the excess get 2 panels; the other
            # keeps its estimate. (If each side's error is within half the tolerance,
            # so is their sum.)
            todo, est, err = _refine_sides(
                integral, todo, est, err, tol, f, interior, l_max, lo_v, mid_v, hi_v
            )
    for panels in _PANELS[2:]:
        if todo.size == 0:
            break
        sub = f if todo.size == m else f.take(todo)
        est, err = _gk(
            sub, interior[todo], l_max[todo], lo_v[todo], mid_v[todo], hi_v[todo], panels
        )
        todo = _accept(integral, todo, est, err, tol)[0]
    for j in todo:  # rare: adaptive quadrature, one entry at a time
        integral[j] = _quad_one(
            f.take(np.array([j])),
            bool(interior[j]),
            lo_v[j],
            mid_v[j],
            hi_v[j],
            l_max[j],
            max(_QUAD_EPSREL, noise[j]),
        )
    result = np.empty(m)
    result[order] = np.where(dead, -np.inf, l_max + np.log(integral))
    if np.isnan(result).any():
        raise FloatingPointError("p_disc: quadrature produced NaN (internal error)")
    return result


def _accept(
    integral: FloatArray, todo: IntArray, est: FloatArray, err: FloatArray, tol: FloatArray
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Store the entries ``todo`` whose summed error (both sides, (2, M) each) is within
    ``tol`` of their estimate; the rest, with their per-side estimates and errors."""
    total = est[0] + est[1]
    done = err[0] + err[1] <= tol[todo] * total
    integral[todo[done]] = total[done]
    return todo[~done], est[:, ~done], err[:, ~done]


def _refine_sides(
    integral: FloatArray,
    todo: IntArray,
    est: FloatArray,
    err: FloatArray,
    tol: FloatArray,
    f: _Frame,
    interior: BoolArray,
    l_max: FloatArray,
    lo: FloatArray,
    mid: FloatArray,
    hi: FloatArray,
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Redo with 2 panels each side (lo, mid) or (mid, hi) of the entries ``todo`` whose
    error exceeds half the tolerance; store those that then converge (see _accept)."""
    half = 0.5 * tol[todo] * (est[0] + est[1])
    bad = err > half  # (2, M): NaN stays good here, and fails in _accept
    side, col = np.nonzero(bad)
    # A side as a segment (a, centre, b) of 1 panel each side of its centre, entries in
    # ascending order (interior ones first, as _nodes needs).
    seg = np.argsort(col, kind="stable")
    side, col = side[seg], col[seg]
    rows = todo[col]
    a = np.where(side == 0, lo[rows], mid[rows])
    b = np.where(side == 0, mid[rows], hi[rows])
    new_est, new_err = _gk(f.take(rows), interior[rows], l_max[rows], a, a + 0.5 * (b - a), b, 1)
    est, err = est.copy(), err.copy()
    est[side, col] = new_est[0] + new_est[1]
    err[side, col] = new_err[0] + new_err[1]
    return _accept(integral, todo, est, err, tol)


def _nearest_on_circle(f: _Frame) -> FloatArray:
    """Offset ``d`` of the point of the circle ``|r| = R`` nearest the mean in the metric
    ``x^2 / sigma^2 + y^2 / s_y^2`` (a few Newton steps in its angle from the radial one).

    For a mean well outside the disc the mass of the integrand sits near it. Only a
    starting guess: the search compares it with the other and keeps the higher.
    """
    wx, wy = 1.0 / f.sigma**2, 1.0 / f.s_y**2
    # Half the derivatives of (R cos t - m_x)^2 wx + (R sin t - m_y)^2 wy, over R.
    c1, c2, c3 = f.radius * (wy - wx), f.m_x * wx, f.m_y * wy
    theta = np.arctan2(f.m_y, f.m_x)
    for _ in range(3):
        cos, sin = np.cos(theta), np.sin(theta)
        grad = sin * (c1 * cos + c2) - c3 * cos
        hess = c1 * (cos * cos - sin * sin) + c2 * cos + c3 * sin
        theta -= np.where(hess > 0.0, grad / hess, 0.0)
    return f.radius * np.sin(theta) - f.m_y


def _newton(
    f: _Frame, iters: int, start: tuple[FloatArray, ...]
) -> tuple[tuple[FloatArray, ...], BoolArray]:
    """``iters`` safeguarded Newton steps towards the mode of log h, all entries at once.

    ``start`` is ``(a, b, x, log h(x), slope(x), curvature(x), best, log h(best),
    curvature(best))``: the mode is in ``[a, b]``, ``best`` is the highest point seen.
    A step that leaves the bracket or meets a non-negative curvature (only from
    rounding) is replaced by bisection. Returns that state after the steps, and
    whether ``best`` has converged (a Newton step from it below _MODE_TOL peak widths).
    """
    a, b, x, fx, g1, g2, best, l_best, c_best = start
    done = np.zeros(x.shape, dtype=bool)
    for it in range(iters + 1):
        step = -g1 / g2
        small = np.abs(step) * np.sqrt(-g2) <= _MODE_TOL  # False for NaN
        better = (fx > l_best) & ~done
        best, l_best, c_best = (
            np.where(better, u, v) for u, v in ((x, best), (fx, l_best), (g2, c_best))
        )
        done |= (g2 < 0.0) & small & (fx >= l_best)
        if it == iters or done.all():
            break
        # An entry stops where it converged, whatever the others still do: its result
        # does not depend on the entries it is evaluated with.
        # The slope's sign tells on which side of x the mode lies.
        a, b = np.where(~done & (g1 > 0.0), x, a), np.where(~done & (g1 < 0.0), x, b)
        xn = x + step
        x = np.where(done, x, np.where((g2 < 0.0) & (xn > a) & (xn < b), xn, 0.5 * (a + b)))
        fx, g1, g2 = _log_integrand_slopes(x, f, second=True)
    return (a, b, x, fx, g1, g2, best, l_best, c_best), done


def _clip(
    f: _Frame, mode: FloatArray, target: FloatArray, end: FloatArray, reach: FloatArray
) -> FloatArray:
    """Points between ``mode`` and ``end`` beyond which log h < ``target`` (or ``end``).

    Never inside the true point: a tangent of the concave log h lies above it, so
    where a tangent meets ``target``, log h is at most ``target``. The first guess is
    ``reach`` from the mode; then Newton steps from outside, or bisection between the
    innermost points known outside and inside when the tangent is of no use (beyond
    the support, or an infinite slope at an end of the chord).
    """
    toward = np.sign(end - mode)
    out, inn = end, mode  # known outside (or the end), known inside
    x = np.where(np.abs(reach) < np.abs(end - mode), mode + reach, 0.5 * (mode + end))
    for _ in range(_CLIP_STEPS):
        fx, g1, _ = _log_integrand_slopes(x, f, second=False)
        below = fx < target
        out, inn = np.where(below, x, out), np.where(below, inn, x)
        t = x + (target - fx) / g1
        # usable: downhill away from the mode and strictly between inn and out
        ok = (g1 * toward < 0.0) & ((t - inn) * toward > 0.0) & ((out - t) * toward > 0.0)
        out = np.where(ok, t, out)
        x = np.where(ok, t, 0.5 * (inn + out))
    return out


def _gk(
    f: _Frame,
    interior: BoolArray,
    l_max: FloatArray,
    lo: FloatArray,
    mid: FloatArray,
    hi: FloatArray,
    panels: int,
) -> tuple[FloatArray, FloatArray]:
    """Kronrod estimates of the integral of exp(log h - l_max), and |Kronrod - Gauss|,
    each (2, M): over (lo, mid) and over (mid, hi).

    ``panels`` equal panels each side of ``mid``; the error is summed over panels.
    Rows go in blocks of about _BLOCK_NODES nodes: the temporaries then stay in cache,
    which more than halves the time per node against one pass over every row.
    """
    m = lo.shape[0]
    est, err = np.empty((2, m)), np.empty((2, m))
    step = max(1, _BLOCK_NODES // (2 * panels * _GK_X.size))
    frac = (np.arange(panels + 1) / panels)[:, None]
    for start in range(0, m, step):
        rows = slice(start, start + step)
        sub = f if step >= m else f.take(rows)
        a, c, b = lo[rows], mid[rows], hi[rows]
        edges = np.concatenate([a + (c - a) * frac, (c + (b - c) * frac)[1:]])  # (2p + 1, M)
        scale = 0.5 * (edges[1:] - edges[:-1])  # (2p, M)
        centre = 0.5 * (edges[1:] + edges[:-1])
        v = centre[:, None] + scale[:, None] * _GK_X[:, None]  # (2p, K, M)
        d, chord, jac = _nodes(sub, interior[rows], v.reshape(-1, v.shape[-1]))
        vals = _log_integrand(d, sub, chord)
        vals -= l_max[rows]
        _exp_floored(vals)
        vals[:, vals.shape[1] - jac.shape[1] :] *= jac
        vals = vals.reshape(v.shape)
        sums = _kronrod_sums(vals.transpose(1, 0, 2))  # (2, 2p, M)
        sums = np.where(scale != 0.0, sums * scale, 0.0)  # empty: 0, not NaN
        for j, part in enumerate((slice(0, panels), slice(panels, 2 * panels))):
            est[j, rows] = _in_order_sum(sums[0, part])
            err[j, rows] = _in_order_sum(np.abs(sums[1, part]))
    return est, err


def _kronrod_sums(values: FloatArray) -> FloatArray:
    """(2, ...): ``sum_k _GK_W[k, j] * values[k]`` for j = 0, 1 (Kronrod, Kronrod - Gauss),
    term by term in order: all products in one call, then one in-place addition per
    node (a GK block's products, (31, 2, ...), stay in cache; fewer numpy calls than a
    product and a sum per node, which was ~2x slower at every block size).

    Elementwise passes, not a BLAS product: a BLAS kernel's rounding depends on where
    an entry falls in its blocks, so an entry's value would depend on the other
    entries of the call, and a batch would not reproduce its candidates bit for bit.
    """
    terms = values[:, None] * _GK_W.reshape(_GK_W.shape + (1,) * (values.ndim - 1))
    total = terms[0].copy()
    for term in terms[1:]:
        total += term
    return total


def _in_order_sum(values: FloatArray) -> FloatArray:
    """Sum over the first axis, one term after the other (numpy's ``sum`` switches to
    pairwise summation when the other axes have length 1, changing the rounding)."""
    total = values[0].copy()
    for v in values[1:]:
        total += v
    return total


def _quad_one(
    f: _Frame, interior: bool, lo: float, mid: float, hi: float, l_max: float, rtol: float
) -> float:
    """Adaptive quadrature of exp(log h - l_max) for one entry (``f`` has length 1)."""
    lmax = np.array([l_max])
    inner = np.array([interior])

    def integrand(x: float) -> float:
        d, chord, jac = _nodes(f, inner, np.array([[x]]))
        value = float(np.exp(_log_integrand(d, f, chord) - lmax)[0, 0])
        return value if interior else value * float(jac[0, 0])

    total, error = 0.0, 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        for p, q in ((lo, mid), (mid, hi)):
            if q > p:
                val, err = integrate.quad(integrand, p, q, epsabs=0.0, epsrel=rtol, limit=500)[:2]
                total, error = total + val, error + err
    if not error <= max(1e-9, rtol) * total:  # never seen in testing; say so if it happens
        warnings.warn(
            f"p_disc: adaptive quadrature reached only {error / total:.1e} relative accuracy",
            RuntimeWarning,
            stacklevel=2,
        )
    return total
