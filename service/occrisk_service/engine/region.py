"""Probability that a Gaussian relative position falls inside a convex region.

A circular robot of radius ``rho`` collides with a convex polygonal obstacle ``A``
(both in the same frame, the obstacle not rotating relative to the robot's disc)
exactly when the relative position ``r = p_robot - c_obstacle`` lies in the
Minkowski sum ``A ⊕ disc(rho)``; two non-rotating convex polygons ``A`` and ``B``
collide when ``r`` lies in ``A ⊕ (-B)``. For ``r ~ N(m, Sigma)`` this module computes

.. math::

    P = \\int_{Q} \\mathcal{N}(r; m, \\Sigma)\\, dr

for a convex polygon ``Q`` (:func:`p_convex_polygon`), and guaranteed lower and
upper bounds for the rounded polygon ``Q ⊕ disc(rho)`` from polygons inscribed in
and circumscribed about the disc (:func:`p_rounded_polygon_bounds`).

Method
------
Let ``Sigma = s_x^2 e_x e_x^T + s_y^2 e_y e_y^T`` with ``s_y <= s_x``. In the whitened
principal coordinates ``u = e_x . (r - m) / s_x`` and ``t = e_y . (r - m) / s_y`` the
density is the standard normal and the polygon is another convex polygon, so

.. math::

    P = \\int_{t_{min}}^{t_{max}} \\varphi(t)
        \\left[\\Phi(u_{hi}(t)) - \\Phi(u_{lo}(t))\\right] dt,

with ``[u_lo(t), u_hi(t)]`` the polygon's chord at height ``t`` (piecewise linear in
``t``, kinks at the vertex heights). The integrand is non-negative, so no
cancellation can occur between pieces; each chord mass is formed without
cancellation in the tails (:func:`_normal_mass`).

The ``t``-range is cut at every vertex height, at ``t = ±{0.5, 1, 2, 4, 8, 12, 16}``
(to resolve ``phi``), at the heights where either chord end crosses
``u = ±{0.5, 1, 2, 4, 8, 12, 16}`` (to resolve ``Phi``), and clipped to
``|t| <= 40`` (the rest is below ``1e-340``). The ``u``-cuts matter: an edge nearly
parallel to the ``u`` axis makes ``Phi(u_hi(t))`` a step in ``t`` far narrower than
``phi`` (with ``t``-cuts alone a 1 mrad edge gives errors of 1e-6); by convexity
the line ``u = level`` meets the boundary at most twice, so there are at most two
such cuts per level. Every piece then spans a bounded range of both ``t`` and
``u``, where the integrand is analytic and slowly varying, and fixed Gauss–Legendre
rules are exact to rounding: 20 nodes, or 12 or 8 on pieces over which every
factor varies slowly (typically the short slabs of a many-sided polygon).
The states are processed in chunks, all pieces of a chunk at once.

Integrating along the smaller standard deviation keeps the limit ``s_y -> 0``
regular. Singular covariances are normal input: ``s_y <= 1e-10 s_x`` (rank one)
gives the normal mass of the chord through the mean along ``e_x``; ``Sigma = 0``
gives the indicator of the mean in the closed polygon.

Accuracy
--------
Against an independent 20-digit mpmath quadrature (167 cases: random polygons and
covariances, 1e3:1 elongation, sigma 1e-4 of the polygon near edges and vertices,
sigma 1e4 times the polygon, means far outside down to P ~ 1e-298): worst absolute
error 4e-13, worst relative error 4e-12 where ``P > 1e-12`` (typically 1e-15).
The quadrature itself is exact to ~1e-14 relative; what remains is the
conditioning of the problem: the edge lines are known to ``~1e-16 |v - m|``, which
moves ``P`` by up to ``~1e-16 |v - m| / s_y`` when the mean sits on the boundary of
a polygon much larger than ``s_y`` (the result is the exact probability for inputs
perturbed by a few ulps).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from ._float import det2 as _det
from .errors import InvalidInputError
from .gaussian import as_planar_gaussians

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

__all__ = [
    "minkowski_sum",
    "p_convex_polygon",
    "p_convex_polygons",
    "p_rounded_boxes_bound",
    "p_rounded_polygon_bound",
    "p_rounded_polygon_bounds",
]

# Polygon checks (scale-relative: lengths have arbitrary units).
_DENT_TOL = 1e-12  # a vertex may lie this far (x polygon size) outside its neighbours' chord
_AREA_TOL = 1e-12  # area <= tol * size^2 is degenerate
# Smaller eigenvalue below this fraction of the larger one: rank one (as in disc.py).
_RANK_TOL = 1e-20
# After scaling the polygon to size ~1: a standard deviation below this is zero.
_ZERO_SIGMA = 1e-150

# Cut levels for t and u (in standard deviations). Between consecutive levels the
# Gaussian factor changes by at most ~exp(-56) ([12, 16]), which 20 Gauss-Legendre
# nodes integrate to ~1e-14 relative.
_LEVEL_ABS = np.array([0.5, 1.0, 2.0, 4.0, 8.0, 12.0, 16.0])
_LEVELS = np.concatenate([-_LEVEL_ABS[::-1], _LEVEL_ABS])
_T_CUT = 40.0  # |t| beyond this carries < phi(40) ~ 1e-348
# Crossings of the levels kept per state: two per level for a convex polygon, plus
# slack for dents within _DENT_TOL.
_CROSS_CAP = 2 * _LEVELS.size + 4
# Gauss-Legendre rules (4, 6, 8, 12, 20 nodes) and the largest variation rate of the
# integrand over a piece that each takes (see _integrate).
_GL_RULES = [np.polynomial.legendre.leggauss(n) for n in (4, 6, 8, 12, 20)]
_GL_TIER_RATE = np.array([0.05, 0.3, 1.0, 4.0])
_GL_MAX_NODES = 20
_CHUNK_NODES = 1 << 18  # quadrature nodes per chunk of states (bounds memory)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_INV_SQRT2 = 1.0 / math.sqrt(2.0)
_EPS = float(np.finfo(float).eps)


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------


def minkowski_sum(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Minkowski sum ``A ⊕ B = {p + q : p in A, q in B}`` of two convex polygons.

    Both polygons are walked counter-clockwise from their bottom-most (then
    left-most) vertex; their edge vectors, each sequence already sorted by polar
    angle in ``[0, 2 pi)``, are merged by angle (an O(K + L) run merge), and the
    vertices are the sums ``a_i + b_j`` reached along the merged sequence. A vertex
    between two exactly parallel edges is dropped (it lies on the segment).

    Parameters
    ----------
    a : array_like, shape (K, 2)
        Vertices of a convex polygon (m), counter-clockwise (clockwise is
        accepted and reversed).
    b : array_like, shape (L, 2)
        Vertices of a second convex polygon (m), same convention.

    Returns
    -------
    ndarray, shape (M, 2)
        Vertices of ``A ⊕ B``, convex, counter-clockwise, starting at the
        bottom-most (then left-most) vertex; ``M <= K + L``.

    Raises
    ------
    InvalidInputError
        If either input is not a finite (K, 2) array with K >= 3 forming a convex
        polygon of non-zero area.
    """
    pa = _as_polygon(a, "a")
    pb = _as_polygon(b, "b")
    return _minkowski(pa, pb)


def p_convex_polygon(mean: ArrayLike, cov: ArrayLike, vertices: ArrayLike) -> FloatArray:
    """Probability that planar Gaussians fall inside one convex polygon.

    ``P_i = P(r in Q)`` for ``r ~ N(mean_i, cov_i)`` and the closed convex polygon
    ``Q`` (see the module docstring for the method).

    Parameters
    ----------
    mean : array_like, shape (N, 2)
        Means of the relative position (m).
    cov : array_like, shape (N, 2, 2)
        Covariances (m^2), symmetric positive semi-definite as judged by
        :func:`gaussian.as_covariances` (rounding-level negative eigenvalues are
        clipped); singular matrices (zero, rank one) are valid.
    vertices : array_like, shape (K, 2)
        Vertices of ``Q`` (m), convex, counter-clockwise (clockwise is accepted and
        reversed); the same polygon for all ``N`` states. Collinear vertices are
        allowed.

    Returns
    -------
    ndarray, shape (N,)
        ``P = int_Q N(r; mean, cov) dr`` in [0, 1]. Absolute error typically
        1e-16, growing to ~``1e-16 |v - m| / s_y`` when the polygon is much larger
        than ``s_y`` (4e-13 measured at ``s_y`` = 1e-4 of the polygon; see Accuracy
        in the module docstring); relative error typically 1e-15 and at most
        4e-12 measured where ``P > 1e-12`` (tested: 1e-10 absolute, 1e-8
        relative).
        For ``cov = 0`` the indicator of ``mean`` in ``Q`` (boundary included);
        for rank one, ``Phi(u_hi / s) - Phi(u_lo / s)`` over the chord of ``Q``
        through ``mean`` along the non-degenerate direction.

    Raises
    ------
    InvalidInputError
        (a ``ValueError``) if a shape is wrong, a value is not finite, ``cov`` is
        not symmetric positive semi-definite, or ``vertices`` is not a convex
        polygon of non-zero area.
    """
    m, s = as_planar_gaussians(mean, cov)
    v = _as_polygon(vertices, "vertices")
    return _p_polygon(m, s, v)


def p_convex_polygons(mean: ArrayLike, cov: ArrayLike, vertices: ArrayLike) -> FloatArray:
    """Probability that each planar Gaussian falls inside its own convex polygon.

    ``P_i = P(r_i in Q_i)`` for ``r_i ~ N(mean_i, cov_i)`` and the closed convex polygon
    ``Q_i``, by the method of :func:`p_convex_polygon` (same accuracy), all rows at once.
    Polygons with fewer vertices are padded by repeating a vertex.

    Parameters
    ----------
    mean : array_like, shape (N, 2)
        Means (m).
    cov : array_like, shape (N, 2, 2)
        Covariances (m^2), symmetric PSD, may be singular.
    vertices : array_like, shape (N, K, 2)
        ``Q_i`` (m): K >= 3 vertices, counter-clockwise; repeated (padding) and collinear
        vertices are allowed; a clockwise row is reversed.

    Returns
    -------
    ndarray, shape (N,)
        ``int_{Q_i} N(r; mean_i, cov_i) dr`` in [0, 1]; equal to :func:`p_convex_polygon`
        of row i alone up to rounding (to the bit when ``Q_i`` has the same vertices).

    Raises
    ------
    InvalidInputError
        If a shape is wrong, a value is not finite, a covariance is not PSD, or a row of
        ``vertices`` is not a convex polygon of non-zero area (``loc`` ``("vertices", i)``).
    """
    m, s = as_planar_gaussians(mean, cov)
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 3 or v.shape[0] != m.shape[0] or v.shape[2] != 2 or v.shape[1] < 3:
        raise InvalidInputError(
            f"vertices must have shape ({m.shape[0]}, K, 2) with K >= 3, got {v.shape}",
            ("vertices",),
        )
    if not np.all(np.isfinite(v)):
        raise InvalidInputError("vertices must be finite", ("vertices",))
    v = np.ascontiguousarray(v)
    if v.shape[0]:
        lo, hi = v.min(axis=1, keepdims=True), v.max(axis=1, keepdims=True)
        size = np.max(hi - lo, axis=2)[:, 0]
        u = (v - 0.5 * (lo + hi)) / np.where(size > 0.0, size, 1.0)[:, None, None]
        nxt = np.roll(u, -1, axis=1)
        area2 = np.sum(u[..., 0] * nxt[..., 1] - u[..., 1] * nxt[..., 0], axis=1)
        flip = area2 < 0.0
        v[flip], u[flip] = v[flip, ::-1], u[flip, ::-1]
        e = np.roll(u, -1, axis=1) - u
        # Convex and counter-clockwise: every vertex on the left of (or on) every edge.
        w = u[:, None, :, :] - u[:, :, None, :]  # w[i, j, l] = u_l - u_j
        left = e[:, :, None, 0] * w[..., 1] - e[:, :, None, 1] * w[..., 0]
        tol = _DENT_TOL + 64.0 * _EPS * np.max(np.abs(v), axis=(1, 2)) / np.where(
            size > 0.0, size, 1.0
        )
        bad = (size == 0.0) | (np.abs(area2) <= 2.0 * _AREA_TOL)
        bad |= np.any(
            left < -(tol[:, None, None] * np.hypot(*np.moveaxis(e, 2, 0))[..., None]), axis=(1, 2)
        )
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise InvalidInputError(
                f"vertices[{i}] must form a convex polygon with non-zero area, listed in order "
                "(counter-clockwise, or clockwise)",
                ("vertices", i),
            )
    return _p_polygon_rows(m, s, v)


def p_rounded_polygon_bounds(
    mean: ArrayLike,
    cov: ArrayLike,
    vertices: ArrayLike,
    radius: float,
    segments: int = 64,
) -> tuple[FloatArray, FloatArray]:
    """Guaranteed bounds on the probability of a rounded convex polygon.

    The region is ``Q ⊕ disc(radius)`` (a convex polygon with rounded corners: the
    collision region of a disc robot and a polygon obstacle). With ``I`` a polygon
    inscribed in the disc (vertices on the circle) and ``C`` one circumscribed about
    it (edges tangent to the circle),

    .. math::

        Q \\oplus I \\subseteq Q \\oplus \\mathrm{disc}(\\rho) \\subseteq Q \\oplus C,

    so integrating ``Q ⊕ I`` with :func:`p_convex_polygon` gives a lower bound and
    ``Q ⊕ C`` an upper bound. ``I`` and ``C`` are the regular ``M``-gons
    (``M = segments``, directions ``(2 j + 1) pi / M``: vertices of ``I``, tangent
    points of ``C``, whose circumradius is ``radius / cos(pi / M)``) refined with the
    outward edge normals of ``Q`` as extra directions: then both sums reproduce the
    flat sides of the rounded polygon exactly and the gap is confined to the
    rounded corners. The radii are narrowed (``I``) and widened (``C``) by
    ``32 eps (radius + max |v| + max |mean|)``, more than rounding moves any
    boundary, so that the inclusions also hold for the floating-point polygons
    and their integration.

    Parameters
    ----------
    mean : array_like, shape (N, 2)
        Means of the relative position (m).
    cov : array_like, shape (N, 2, 2)
        Covariances (m^2), symmetric PSD, may be singular.
    vertices : array_like, shape (K, 2)
        Convex polygon ``Q`` (m), counter-clockwise.
    radius : float
        Rounding radius (m), finite and >= 0 (the robot's radius).
    segments : int, optional
        Number ``M >= 8`` of uniformly spaced directions of the approximating
        polygons (each gets up to ``M + K`` sides). The gap ``upper - lower`` is the
        mass of a band around the rounded corners only, of width at most
        ``radius (1 / cos(pi / M) - cos(pi / M)) ~ radius pi^2 / M^2``
        (``2.4e-3 radius`` for ``M = 64``), shrinking like ``1 / M^2``; measured for
        ``M = 64`` with a 2 x 1 m rectangle, radius 0.5 m and sigmas 0.05-1 m: at
        most 2.5e-3, median 1e-8.

    Returns
    -------
    lower, upper : ndarray, shape (N,)
        ``lower <= P(r in Q ⊕ disc(radius)) <= upper``, up to the absolute error
        of :func:`p_convex_polygon` (typically 1e-16, below 1e-12 unless ``s_y`` is
        below ~1e-4 of the coordinates' magnitude). For ``radius = 0`` both equal
        ``p_convex_polygon(mean, cov, vertices)``.

    Raises
    ------
    InvalidInputError
        As :func:`p_convex_polygon`, and if ``radius`` is negative or not finite,
        or ``segments`` is not an integer >= 8.
    """
    m, s, v, r, n_seg = _rounded_inputs(mean, cov, vertices, radius, segments)
    if r == 0.0:
        p = _p_polygon(m, s, v)
        return p, p.copy()
    lower = _rounded_side(m, s, v, r, n_seg, "lower")
    upper = _rounded_side(m, s, v, r, n_seg, "upper")
    # Both carry rounding errors of ~1e-16; keep the pair ordered.
    return lower, np.maximum(upper, lower)


def p_rounded_polygon_bound(
    mean: ArrayLike,
    cov: ArrayLike,
    vertices: ArrayLike,
    radius: float,
    side: str,
    segments: int = 64,
) -> FloatArray:
    """One of the two bounds of :func:`p_rounded_polygon_bounds`, at half the work.

    Parameters
    ----------
    mean, cov, vertices, radius, segments
        As :func:`p_rounded_polygon_bounds`.
    side : {"lower", "upper"}
        Which bound: the integral over ``Q ⊕ I`` (inscribed polygon) or over ``Q ⊕ C``
        (circumscribed).

    Returns
    -------
    ndarray, shape (N,)
        That bound, equal to the corresponding array of
        :func:`p_rounded_polygon_bounds` (bit for bit, except that the latter raises
        its upper bound to the lower where rounding puts it ~1e-16 below).

    Raises
    ------
    InvalidInputError
        As :func:`p_rounded_polygon_bounds`, and ``("side",)`` if ``side`` is not
        "lower" or "upper".
    """
    if side not in ("lower", "upper"):
        raise InvalidInputError(f"side must be 'lower' or 'upper', got {side!r}", ("side",))
    m, s, v, r, n_seg = _rounded_inputs(mean, cov, vertices, radius, segments)
    if r == 0.0:
        return _p_polygon(m, s, v)
    return _rounded_side(m, s, v, r, n_seg, side)


def p_rounded_boxes_bound(
    mean: ArrayLike,
    cov: ArrayLike,
    half: ArrayLike,
    radius: ArrayLike,
    side: str | ArrayLike,
    segments: int = 64,
) -> FloatArray:
    """One bound per row of the probability of a rounded axis-aligned box, all rows at once.

    Row ``i`` bounds ``P(r_i in B_i ⊕ disc(rho_i))`` for ``r_i ~ N(mean_i, cov_i)`` and the
    centred box ``B_i = [-h_x, h_x] x [-h_y, h_y]`` (``half_i = (h_x, h_y)``), from below
    (``side_i = "lower"``: ``B_i ⊕ I``) or above (``"upper"``: ``B_i ⊕ C``), with ``I`` and
    ``C`` the inscribed and circumscribed polygons of :func:`p_rounded_polygon_bounds` (the
    regular ``M``-gon's directions plus the box's normals) and the same per-row rounding
    slack ``32 eps (rho + max(h) + 2^b)``, ``2^b`` the binade top of the row's largest
    ``|mean|`` coordinate (at least 2^-30): a row's bound depends on its own inputs only.

    The sums are built without a merge: with the box's normals among the directions
    ``theta_j`` of ``C``, each vertex of ``B ⊕ C`` is ``(sgn(cos m_j) h_x, sgn(sin m_j) h_y)
    + rho_out_j (cos m_j, sin m_j)`` at the mid-angles ``m_j`` (``rho_out_j = rho / cos(
    step_j / 2) + slack``); ``B ⊕ I`` has the vertex ``corner + (rho - slack)(cos theta_j,
    sin theta_j)`` per direction, two (the face's ends) at the box's normals. All rows are
    integrated in one :func:`p_convex_polygons` pass (padding by repeated vertices, which
    changes no bit).

    Parameters
    ----------
    mean : array_like, shape (N, 2)
        Means of the position relative to the box centre (m).
    cov : array_like, shape (N, 2, 2)
        Covariances (m^2), symmetric PSD, may be singular.
    half : array_like, shape (N, 2)
        Half sides ``(h_x, h_y)`` of each box (m), finite and > 0.
    radius : float or array_like, shape (N,)
        Rounding radius ``rho`` per row (m), finite and >= 0.
    side : {"lower", "upper"} or array_like of them, shape (N,)
        Which bound per row.
    segments : int, optional
        Number ``M >= 8`` of uniform directions, as :func:`p_rounded_polygon_bounds`.

    Returns
    -------
    ndarray, shape (N,)
        ``lower_i <= P(r_i in B_i ⊕ disc(rho_i))`` or ``upper_i >=`` it, up to the
        absolute error of :func:`p_convex_polygon` (typically 1e-16); for ``rho = 0`` the
        box's probability. Equal to :func:`p_rounded_polygon_bound` of the row's box up
        to that error (the same region; the vertices are computed differently).

    Raises
    ------
    InvalidInputError
        If a shape is wrong, a value is not finite, a covariance is not PSD, a half side
        is not > 0, a radius is negative, ``segments`` is not an integer >= 8, or a side
        is not "lower" or "upper" (``loc`` names the argument).
    """
    m, s = as_planar_gaussians(mean, cov)
    n = m.shape[0]
    h = np.asarray(half, dtype=float)
    if h.shape != (n, 2):
        raise InvalidInputError(f"half must have shape ({n}, 2), got {h.shape}", ("half",))
    if not (np.all(np.isfinite(h)) and np.all(h > 0.0)):
        raise InvalidInputError("half sides must be finite and > 0", ("half",))
    r = np.asarray(radius, dtype=float)
    if r.ndim > 1 or (r.ndim == 1 and r.shape[0] != n):
        raise InvalidInputError(f"radius must be a number or shape ({n},)", ("radius",))
    r = np.broadcast_to(r, (n,))
    if not (np.all(np.isfinite(r)) and np.all(r >= 0.0)):
        raise InvalidInputError("radius must be finite numbers >= 0", ("radius",))
    sd = np.asarray(side)
    if sd.ndim > 1 or (sd.ndim == 1 and sd.shape[0] != n):
        raise InvalidInputError(f"side must be a string or shape ({n},)", ("side",))
    sd = np.broadcast_to(sd, (n,))
    upper = sd == "upper"
    if not np.all(upper | (sd == "lower")):
        raise InvalidInputError("side must be 'lower' or 'upper'", ("side",))
    if isinstance(segments, bool) or not isinstance(segments, int | np.integer):
        raise InvalidInputError("segments must be an integer >= 8", ("segments",))
    if int(segments) < 8:
        raise InvalidInputError(f"segments must be >= 8, got {int(segments)}", ("segments",))
    return _p_polygon_rows(m, s, _rounded_boxes(m, h, r, upper, int(segments)))


# The box's outward normals (0, pi/2, pi, 3 pi/2) and, for B ⊕ I, the corner sign pairs
# of the face's two ends at each (counter-clockwise).
_BOX_NORMALS = np.array([0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi])
_FACE_ENDS = np.array(
    [[[1, -1], [1, 1]], [[1, 1], [-1, 1]], [[-1, 1], [-1, -1]], [[-1, -1], [1, -1]]]
)


@functools.lru_cache(maxsize=16)
def _box_geometry(n_seg: int) -> tuple[FloatArray, ...]:
    """The row-independent parts of :func:`_rounded_boxes` for ``n_seg`` directions
    (read-only): the directions ``theta`` of :func:`_disc_polygons` for an axis-aligned box
    (the uniform ones and the box's normals), the outer vertices' corner signs, unit
    directions (mid-angles) and ``1 / cos(step / 2)``; the inner vertices' corner signs
    and unit directions (two vertices, the face's ends, at each normal)."""
    uniform = (2.0 * np.arange(n_seg) + 1.0) * (math.pi / n_seg)
    gap = np.abs(np.angle(np.exp(1j * (uniform[:, None] - _BOX_NORMALS[None, :]))))
    theta = np.unique(np.concatenate([uniform[np.all(gap > 1e-6, axis=1)], _BOX_NORMALS]))
    step = np.diff(np.concatenate([theta, theta[:1] + 2.0 * math.pi]))
    # Outer: one vertex per mid-angle, the box corner of its quadrant plus C's vertex.
    mid = theta + 0.5 * step
    out_dir = np.column_stack([np.cos(mid), np.sin(mid)])
    out_sign = np.sign(out_dir)
    out_cos = np.cos(0.5 * step)
    # Inner: I's vertex per direction plus the corner (both face ends at a normal, where
    # the sign of the other coordinate is 0 or rounding).
    is_normal = np.isin(theta, _BOX_NORMALS)
    repeat = np.where(is_normal, 2, 1)
    which = np.repeat(np.arange(theta.size), repeat)
    in_dir = np.column_stack([np.cos(theta), np.sin(theta)])[which]
    in_sign = np.sign(in_dir)
    in_sign[np.repeat(is_normal, repeat)] = _FACE_ENDS.reshape(-1, 2)
    parts = (out_sign, out_dir, out_cos, in_sign, in_dir)
    for x in parts:
        x.setflags(write=False)
    return parts


def _rounded_boxes(
    m: FloatArray, half: FloatArray, r: FloatArray, upper: NDArray[np.bool_], n_seg: int
) -> FloatArray:
    """Vertices (N, K, 2), counter-clockwise, of ``B_i ⊕ C`` (``upper``) or ``B_i ⊕ I``
    per row (see :func:`p_rounded_boxes_bound`); ``K`` = directions + 4, the outer ones
    padded by repeating their last vertex."""
    n = m.shape[0]
    out_sign, out_dir, out_cos, in_sign, in_dir = _box_geometry(n_seg)
    n_out = out_dir.shape[0]
    magnitude = np.max(np.abs(m), axis=1) if n else np.zeros(0)
    reach = np.max(half, axis=1) + np.exp2(np.ceil(np.log2(np.maximum(magnitude, 2.0**-30))))
    # As _disc_polygons: rounding moves no boundary by more than this (per row).
    slack = 32.0 * _EPS * (r + reach)
    out = np.empty((n, in_dir.shape[0], 2))
    up = np.flatnonzero(upper)
    # C's circumradius per direction, r / cos(step / 2) + slack (none for r = 0: the box).
    rad_out = np.where(r[up] > 0.0, 1.0, 0.0)[:, None] * (r[up, None] / out_cos + slack[up, None])
    out[up, :n_out] = out_sign * half[up, None, :] + rad_out[:, :, None] * out_dir
    out[up, n_out:] = out[up, n_out - 1 : n_out]  # padding
    lo = np.flatnonzero(~upper)
    # I's radius r - slack; 0 below the slack (the box itself).
    rad_in = np.where(r[lo] > slack[lo], r[lo] - slack[lo], 0.0)
    out[lo] = in_sign * half[lo, None, :] + rad_in[:, None, None] * in_dir
    return out


def _rounded_inputs(
    mean: ArrayLike, cov: ArrayLike, vertices: ArrayLike, radius: float, segments: int
) -> tuple[FloatArray, FloatArray, FloatArray, float, int]:
    """Validated (mean, cov, vertices, radius, segments) of the rounded-polygon bounds."""
    m, s = as_planar_gaussians(mean, cov)
    v = _as_polygon(vertices, "vertices")
    r = float(radius)
    if not (math.isfinite(r) and r >= 0.0):
        raise InvalidInputError("radius must be a finite number >= 0", ("radius",))
    if isinstance(segments, bool) or not isinstance(segments, int | np.integer):
        raise InvalidInputError("segments must be an integer >= 8", ("segments",))
    n_seg = int(segments)
    if n_seg < 8:
        raise InvalidInputError(f"segments must be >= 8, got {n_seg}", ("segments",))
    return m, s, v, r, n_seg


def _rounded_side(
    m: FloatArray, s: FloatArray, v: FloatArray, r: float, n_seg: int, side: str
) -> FloatArray:
    """The lower or upper bound for validated inputs with ``r > 0``. The rounding slack
    grows with the largest |mean| of the call: a row's last bits may depend on the rows
    beside it (batches call this per candidate; :func:`p_rounded_boxes_bound` has a slack
    per row)."""
    reach = float(np.max(np.abs(v))) + (float(np.max(np.abs(m))) if m.size else 0.0)
    inner, outer = _disc_polygons(v, r, n_seg, reach)
    if side == "upper":
        return _p_polygon(m, s, _minkowski(v, outer))
    return _p_polygon(m, s, _minkowski(v, inner) if inner is not None else v)


def _disc_polygons(
    v: FloatArray, r: float, n_seg: int, reach: float
) -> tuple[FloatArray | None, FloatArray]:
    """Polygons inscribed in and circumscribed about ``disc(r)`` for bounding ``Q ⊕ disc``.

    The directions are those of the regular ``n_seg``-gon, ``(2 j + 1) pi / n_seg``,
    plus the outward edge normals of ``Q``: the inscribed polygon has a vertex and
    the circumscribed one a tangent edge in each direction, so the flat sides of
    ``Q ⊕ disc`` are reproduced exactly by both and the gap is confined to the
    rounded corners (angular step still <= 2 pi / n_seg). Returns ``(inner,
    outer)``; ``inner`` is None when ``r`` is below the rounding slack. ``reach``
    bounds ``|v| + |m|`` (m).
    """
    uniform = (2.0 * np.arange(n_seg) + 1.0) * (math.pi / n_seg)
    e = np.roll(v, -1, axis=0) - v
    normals = np.mod(np.arctan2(-e[:, 0], e[:, 1]), 2.0 * math.pi)  # of (e_y, -e_x)
    # A uniform direction within 1e-6 rad of a normal would make a needle-thin
    # sliver; the normal takes its place.
    gap = np.abs(np.angle(np.exp(1j * (uniform[:, None] - normals[None, :]))))
    uniform = uniform[np.all(gap > 1e-6, axis=1)]
    theta = np.unique(np.concatenate([uniform, normals]))
    step = np.diff(np.concatenate([theta, theta[:1] + 2.0 * math.pi]))
    # Vertex coordinates and sums are rounded by a few ulps of (r + |v|), and the
    # integration works with v - m, rounded by a few ulps of |v| + |m| (``reach``):
    # rounding moves the boundary by less than this slack, which keeps both float
    # polygons on the safe side.
    slack = 32.0 * _EPS * (r + reach)
    # Tangent lines at theta_i and theta_i+1 meet at the mid-angle, r / cos(step / 2) out.
    mid = theta + 0.5 * step
    rad_out = r / np.cos(0.5 * step) + slack
    outer = np.column_stack([rad_out * np.cos(mid), rad_out * np.sin(mid)])
    if r <= slack:
        return None, outer
    inner = (r - slack) * np.column_stack([np.cos(theta), np.sin(theta)])
    return inner, outer


# --------------------------------------------------------------------------
# Validation (public edge)
# --------------------------------------------------------------------------


def _as_polygon(vertices: ArrayLike, name: str) -> FloatArray:
    """Validated vertices (K, 2), counter-clockwise, without repeated vertices."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise InvalidInputError(
            f"{name} must have shape (K, 2) with K >= 3, got {v.shape}", (name,)
        )
    if not np.all(np.isfinite(v)):
        raise InvalidInputError(f"{name} must be finite", (name,))
    # Exact repeats of the next vertex are harmless: drop them.
    v = v[np.any(v != np.roll(v, -1, axis=0), axis=1)]
    degenerate = InvalidInputError(
        f"{name} must form a convex polygon with non-zero area, listed in order "
        "(counter-clockwise, or clockwise)",
        (name,),
    )
    if v.shape[0] < 3:
        raise degenerate
    # Judge the shape on a copy centred and scaled to unit size (no overflow,
    # scale-free), with vertices closer than the tolerance to their predecessor
    # merged: rounding can point a tiny edge anywhere.
    lo, hi = v.min(axis=0), v.max(axis=0)
    size = float(np.max(hi - lo))
    if size == 0.0:
        raise degenerate
    u = (v - 0.5 * (lo + hi)) / size
    # Coordinates far from the origin carry rounding of a few ulps of |v|.
    tol = _DENT_TOL + 64.0 * _EPS * float(np.max(np.abs(v))) / size
    u = u[np.hypot(*(u - np.roll(u, 1, axis=0)).T) > tol]
    if u.shape[0] < 3:
        raise degenerate
    nxt = np.roll(u, -1, axis=0)
    area2 = float(np.sum(u[:, 0] * nxt[:, 1] - u[:, 1] * nxt[:, 0]))
    if area2 < 0.0:
        v, u = v[::-1].copy(), u[::-1]
        area2 = -area2
    if area2 <= 2.0 * _AREA_TOL:
        raise degenerate
    e = np.roll(u, -1, axis=0) - u
    f = np.roll(e, -1, axis=0)
    cross = e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0]
    dot = np.einsum("kj,kj->k", e, f)
    # Height of each vertex above the chord of its neighbours (negative: a dent).
    height = cross / np.maximum(np.hypot(*(e + f).T), tol)
    turn = np.arctan2(cross, dot)
    reverses = (dot < 0.0) & (np.abs(cross) <= tol * np.hypot(*e.T) * np.hypot(*f.T))
    # A convex simple polygon turns left (or goes straight) at every vertex and
    # winds exactly once: the total turn is 2 pi (a pentagram turns 4 pi).
    if np.any(height < -tol) or np.any(reverses) or abs(turn.sum() - 2 * math.pi) > 1e-6:
        raise InvalidInputError(
            f"{name} must form a convex polygon (counter-clockwise or clockwise)", (name,)
        )
    return np.ascontiguousarray(v)


# --------------------------------------------------------------------------
# Minkowski sum
# --------------------------------------------------------------------------


def _from_bottom(v: FloatArray) -> FloatArray:
    """The CCW vertices rolled to start at the bottom-most, then left-most, vertex."""
    start = int(np.lexsort((v[:, 0], v[:, 1]))[0])
    return np.roll(v, -start, axis=0)


def _edge_angles(v: FloatArray) -> FloatArray:
    """Polar angles in [0, 2 pi) of the edges of a polygon started at its bottom."""
    e = np.roll(v, -1, axis=0) - v
    ang = np.arctan2(e[:, 1], e[:, 0])
    return np.where(ang < 0.0, ang + 2.0 * math.pi, ang)


def _minkowski(a: FloatArray, b: FloatArray) -> FloatArray:
    reach_b = float(np.max(np.hypot(b[:, 0], b[:, 1])))
    if reach_b <= _NEGLIGIBLE * float(np.max(np.abs(a))):
        # b is within rounding of a's coordinates: the sums would round into clusters
        # of tiny edges pointing anywhere. a with its edges pushed out by b's reach
        # contains a + b.
        return _pushed_out(a, reach_b)
    a, b = _from_bottom(a), _from_bottom(b)
    k, n_b = a.shape[0], b.shape[0]
    keys = np.concatenate([_edge_angles(a), _edge_angles(b)])
    # Stable sort of two sorted runs is a linear merge (timsort); ties keep a first.
    order = np.argsort(keys, kind="stable")
    from_a = order < k
    ia = np.concatenate([[0], np.cumsum(from_a)[:-1]])
    ib = np.arange(k + n_b) - ia
    out = a[ia % k] + b[ib % n_b]
    # Drop vertices between exactly parallel edges (they lie on the segment).
    e = np.roll(out, -1, axis=0) - out
    p = np.roll(e, 1, axis=0)
    straight = (p[:, 0] * e[:, 1] - p[:, 1] * e[:, 0] == 0.0) & (np.einsum("kj,kj->k", p, e) > 0)
    return np.ascontiguousarray(out[~straight])


#: b is negligible next to a in :func:`_minkowski` below this ratio of their sizes.
_NEGLIGIBLE = 2.0**20 * _EPS


def _pushed_out(a: FloatArray, distance: float) -> FloatArray:
    """The convex polygon ``a`` (K, 2) with every edge moved outward by ``distance``
    (plus a relative 1e-9 and 64 ulps of ``a``, for the rounding of the vertices):
    each vertex moves along its corner's bisector, by ``distance (n1 + n2) / (1 + n1.n2)``
    with n1, n2 the unit outward normals of its edges."""
    v = _from_bottom(a)
    e = np.roll(v, -1, axis=0) - v
    n_out = np.column_stack([e[:, 1], -e[:, 0]]) / np.hypot(e[:, 0], e[:, 1])[:, None]
    n_in = np.roll(n_out, 1, axis=0)  # the edge ending at each vertex
    d = distance * (1.0 + 1e-9) + 64.0 * _EPS * float(np.max(np.abs(v)))
    return v + d * (n_in + n_out) / (1.0 + np.sum(n_in * n_out, axis=1))[:, None]


# --------------------------------------------------------------------------
# Core
# --------------------------------------------------------------------------


def _normal_mass(lo: FloatArray, hi: FloatArray) -> FloatArray:
    """``Phi(hi) - Phi(lo)`` elementwise, without cancellation in the tails.

    The upper tail is mirrored into the lower one (``Phi(hi) - Phi(lo) =
    Phi(-lo) - Phi(-hi)``), where ``ndtr`` is relatively accurate; intervals
    reaching above ``-0.5`` use ``erf``, which is relatively accurate near 0, so
    that a narrow chord near the mean (huge sigma) does not cancel either.
    """
    hi = np.maximum(hi, lo)
    flip = lo > 0.0
    a = np.where(flip, -hi, lo)
    b = np.where(flip, -lo, hi)
    out = np.empty_like(a)
    central = b > -0.5
    ac, bc = a[central], b[central]
    out[central] = 0.5 * (special.erf(bc * _INV_SQRT2) - special.erf(ac * _INV_SQRT2))
    tail = ~central
    out[tail] = special.ndtr(b[tail]) - special.ndtr(a[tail])
    return np.maximum(out, 0.0)


def _p_polygon(mean: FloatArray, cov: FloatArray, vertices: FloatArray) -> FloatArray:
    """P(r in polygon) for validated inputs; see :func:`p_convex_polygon`."""
    return _p_polygon_rows(mean, cov, np.broadcast_to(vertices, (mean.shape[0], *vertices.shape)))


def _p_polygon_rows(mean: FloatArray, cov: FloatArray, vertices: FloatArray) -> FloatArray:
    """P(r_i in polygon_i) for validated inputs, ``vertices`` (N, K, 2) CCW per row
    (repeated and collinear vertices allowed); see :func:`p_convex_polygons`."""
    n = mean.shape[0]
    out = np.zeros(n)
    if n == 0:
        return out
    # Scale lengths by a power of two (exact) so that each polygon has size ~1.
    _, e = np.frexp(np.max(np.ptp(vertices, axis=1), axis=1))
    v = _without_flat_vertices(np.ldexp(vertices, e[:, None, None] * -1))
    m = np.ldexp(mean, -e[:, None])
    a = np.ldexp(cov[:, 0, 0], -2 * e)
    d = np.ldexp(cov[:, 1, 1], -2 * e)
    b = 0.5 * (np.ldexp(cov[:, 0, 1], -2 * e) + np.ldexp(cov[:, 1, 0], -2 * e))

    lam1 = 0.5 * (a + d) + np.hypot(0.5 * (a - d), b)
    det = _det(a, b, d)  # >= 0 up to rounding: as_covariances projected onto PSD
    zero = lam1 <= _ZERO_SIGMA**2
    with np.errstate(divide="ignore", invalid="ignore"):
        lam2 = np.where(zero, 0.0, np.maximum(det, 0.0) / lam1)
    rank1 = ~zero & ((lam2 <= _RANK_TOL * lam1) | (lam2 <= _ZERO_SIGMA**2))
    full = ~zero & ~rank1

    # Major axis e_x = (c, s), minor axis e_y = (-s, c).
    theta = 0.5 * np.arctan2(2.0 * b, a - d)
    cs, sn = np.cos(theta), np.sin(theta)

    if np.any(zero):
        out[zero] = _indicator(m[zero], v[zero])
    if np.any(rank1):
        i = np.flatnonzero(rank1)
        dx, dy = v[i, :, 0] - m[i, 0, None], v[i, :, 1] - m[i, 1, None]
        out[i] = _rank1_mass(dx, dy, cs[i], sn[i], np.sqrt(lam1[i]))
    if np.any(full):
        i = np.flatnonzero(full)
        per_state = (v.shape[1] + _LEVELS.size + _CROSS_CAP) * _GL_MAX_NODES
        chunk = max(1, _CHUNK_NODES // per_state)
        for j in range(0, i.size, chunk):
            ii = i[j : j + chunk]
            dx, dy = v[ii, :, 0] - m[ii, 0, None], v[ii, :, 1] - m[ii, 1, None]
            c, s = cs[ii, None], sn[ii, None]
            u = (c * dx + s * dy) / np.sqrt(lam1[ii, None])
            t = (c * dy - s * dx) / np.sqrt(lam2[ii, None])
            if not (np.all(np.isfinite(u)) and np.all(np.isfinite(t))):
                raise InvalidInputError(
                    "mean and vertices are more than ~1e300 standard deviations apart",
                    ("mean",),
                )
            out[ii] = _integrate(u, t)
    return np.clip(out, 0.0, 1.0)


def _without_flat_vertices(v: FloatArray) -> FloatArray:
    """Polygons (N, K, 2) with every vertex whose turn is within rounding of straight
    (|e_in x e_out| <= 64 eps |e_in| |e_out|, the edges to the neighbouring distinct
    vertices: collinear, or an ulp-sized dent of a Minkowski sum), and its repeats,
    replaced by the last vertex kept before it (a repeat, which the integration
    allows). A dent of 2 ulps at a corner of a rectangle made the chord construction
    take the wrong edges: 4x the mass. The polygon moves by a sliver of relative width
    ~1e-14."""
    # Most polygons have no such vertex: one look at each vertex's own turn first.
    if not np.any(_straight(v - np.roll(v, 1, axis=1), np.roll(v, -1, axis=1) - v)):
        return v
    n, k = v.shape[:2]
    rows = np.arange(n)[:, None]
    distinct = np.any(v != np.roll(v, 1, axis=1), axis=2)  # not a repeat of the previous
    point = ~distinct.any(axis=1)  # a single point (an empty clip): left alone
    distinct[point] = True
    head = _last_at_or_before(distinct)  # the distinct vertex whose repeats j is among
    before = head[rows, (head - 1) % k]
    after = _first_at_or_after(distinct)[rows, (head + 1) % k]
    keep = distinct & ~_straight(v[rows, head] - v[rows, before], v[rows, after] - v[rows, head])
    # Row by row (a row's polygon must not depend on the others): rows with nothing
    # to drop, single points and rows that would keep no vertex stay as they are.
    keep[point | ~keep.any(axis=1)] = True
    return v[rows, _last_at_or_before(keep)]


def _straight(e0: FloatArray, e1: FloatArray) -> BoolArray:
    """Whether the turn from edge ``e0`` to ``e1`` (..., 2) is within rounding of none:
    ``|e0 x e1| <= 64 eps |e0| |e1|`` (a zero-length edge included)."""
    cross = e0[..., 0] * e1[..., 1] - e0[..., 1] * e1[..., 0]
    size = np.hypot(e0[..., 0], e0[..., 1]) * np.hypot(e1[..., 0], e1[..., 1])
    return np.abs(cross) <= 64.0 * _EPS * size


def _last_at_or_before(mask: BoolArray) -> IntArray:
    """Per row (N, K), the index of the last True at or before each position,
    cyclically (the row's last True before its first); every row must hold one."""
    k = mask.shape[1]
    filled = np.maximum.accumulate(np.where(mask, np.arange(k), -1), axis=1)
    return np.where(filled < 0, filled[:, -1:], filled)


def _first_at_or_after(mask: BoolArray) -> IntArray:
    """Per row (N, K), the index of the first True at or after each position,
    cyclically (the row's first True after its last); every row must hold one."""
    k = mask.shape[1]
    index = np.where(mask, np.arange(k), k)[:, ::-1]
    filled = np.minimum.accumulate(index, axis=1)[:, ::-1]
    return np.where(filled >= k, filled[:, :1], filled)


def _indicator(mean: FloatArray, v: FloatArray) -> FloatArray:
    """1.0 where the mean is in the closed CCW polygon, else 0.0 (Sigma = 0);
    ``mean`` (M, 2), ``v`` (M, K, 2) or (K, 2)."""
    e = np.roll(v, -1, axis=-2) - v
    w = mean[:, None, :] - v
    left = e[..., 0] * w[..., 1] - e[..., 1] * w[..., 0]
    return np.all(left >= 0.0, axis=1).astype(float)


def _rank1_mass(
    dx: FloatArray, dy: FloatArray, c: FloatArray, s: FloatArray, s_x: FloatArray
) -> FloatArray:
    """Normal mass of the chord through the mean along e_x (rank-one covariance).

    ``dx, dy`` (M, K) are the vertex offsets from the mean; ``c, s, s_x`` (M,).
    """
    x = c[:, None] * dx + s[:, None] * dy
    y = c[:, None] * dy - s[:, None] * dx
    x1, y1 = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    # Edges meeting the line y = 0 (closed polygon); a horizontal edge on the line
    # is covered by its neighbours, which meet it at its end points.
    hit = (np.minimum(y, y1) <= 0.0) & (np.maximum(y, y1) >= 0.0) & (y != y1)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.clip(-y / (y1 - y), 0.0, 1.0)
    xc = x + frac * (x1 - x)
    x_lo = np.where(hit, xc, np.inf).min(axis=1)
    x_hi = np.where(hit, xc, -np.inf).max(axis=1)
    ok = x_lo <= x_hi
    res = np.zeros(x.shape[0])
    res[ok] = _normal_mass(x_lo[ok] / s_x[ok], x_hi[ok] / s_x[ok])
    return res


def _integrate(u: FloatArray, t: FloatArray) -> FloatArray:
    """P for rank-two states from whitened principal vertex coordinates.

    ``u, t`` (M, K): vertices in the frame where the density is standard normal,
    ``t`` along the minor axis. Returns (M,).
    """
    n, k = u.shape
    out = np.zeros(n)
    t_lo = np.maximum(t.min(axis=1), -_T_CUT)
    t_hi = np.minimum(t.max(axis=1), _T_CUT)
    # The whole polygon beyond 40 sigma along either axis: P < 1e-340.
    live = (t_lo < t_hi) & (u.max(axis=1) > -_T_CUT) & (u.min(axis=1) < _T_CUT)
    if not np.any(live):
        return out
    idx = np.flatnonzero(live)
    u, t, t_lo, t_hi = u[idx], t[idx], t_lo[idx], t_hi[idx]
    m = idx.size
    u1, t1 = np.roll(u, -1, axis=1), np.roll(t, -1, axis=1)

    # Heights where an edge crosses u = level (at most two per level: the line
    # u = level meets a convex boundary twice).
    lev = _LEVELS
    crosses = (u[:, :, None] < lev) != (u1[:, :, None] < lev)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        dt_du = (t1 - t) / (u1 - u)
        tc = t[:, :, None] + (lev - u[:, :, None]) * dt_du[:, :, None]
    tc = np.where(crosses, tc, np.inf).reshape(m, k * lev.size)
    if tc.shape[1] > _CROSS_CAP:
        tc = np.partition(tc, _CROSS_CAP - 1, axis=1)[:, :_CROSS_CAP]
    cuts = np.concatenate([t, np.broadcast_to(lev, (m, lev.size)), tc], axis=1)
    cuts = np.clip(cuts, t_lo[:, None], t_hi[:, None])
    order = np.argsort(cuts, axis=1)
    cuts = np.take_along_axis(cuts, order, axis=1)
    # Slab of each piece: its index among the vertex heights sorted (the count of
    # vertex heights <= the piece's lower end, minus one; exact for ties, since
    # only pieces of positive length are kept).
    slab = np.cumsum(order < k, axis=1)[:, :-1] - 1

    # Pieces of positive length, flattened over states.
    lo_all, hi_all = cuts[:, :-1], cuts[:, 1:]
    keep = hi_all > lo_all
    row = np.nonzero(keep)[0]
    lo, hi = lo_all[keep], hi_all[keep]
    mid = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)

    # The chord's right end lies on the up-going edge spanning the slab (CCW order),
    # the one starting at the highest up-going start at or below the slab; the
    # left end on the down-going edge ending at the highest down-going end at or
    # below it. Forward-fill both along the vertices sorted by height.
    by_height = np.argsort(t, axis=1)
    pos = np.arange(k)
    up_start = np.take_along_axis(t1 > t, by_height, axis=1)
    down_end = np.take_along_axis(np.roll(t, 1, axis=1) > t, by_height, axis=1)
    last_up = np.maximum.accumulate(np.where(up_start, pos, -1), axis=1)
    last_down = np.maximum.accumulate(np.where(down_end, pos, -1), axis=1)
    right = np.take_along_axis(by_height, np.maximum(last_up, 0), axis=1)
    left = (np.take_along_axis(by_height, np.maximum(last_down, 0), axis=1) - 1) % k
    s_piece = slab[keep]
    found = (last_up[row, s_piece] >= 0) & (last_down[row, s_piece] >= 0)
    kr = right[row, s_piece]
    kl = left[row, s_piece]

    def chord_end(edge: IntArray) -> tuple[FloatArray, FloatArray]:
        """u at the piece midpoint and its change per unit of the GL variable."""
        ua, ub = u[row, edge], u1[row, edge]
        ta, tb = t[row, edge], t1[row, edge]
        slope = (ub - ua) / (tb - ta)
        return ua + slope * (mid - ta), slope * half

    ul_mid, ul_step = chord_end(kl)
    uh_mid, uh_step = chord_end(kr)

    # Each factor, as a function of the GL variable x in [-1, 1], is ~exp(-(c + d x)^2
    # / 2) (phi, or Phi in its tail) or smoother (Phi near 0): it varies like
    # exp(a x) with |a| <= |d| (max(1, |c|) + |d| / 2). Pieces with a small total
    # rate (e.g. the short slabs of a many-sided polygon) need fewer nodes: on one
    # factor, 4 nodes for rate <= 0.05, 6 for rate <= 0.3 and 8 for rate <= 1 are
    # within ~2e-14 relative (measured against 60 nodes for |c| <= 16), 12 for rate
    # <= 4, 20 to 1e-14 up to rate ~30 (the widest level gap).
    def rate(c: FloatArray, d: FloatArray, saturates: bool) -> FloatArray:
        r = np.abs(d) * (np.maximum(1.0, np.abs(c)) + 0.5 * np.abs(d))
        if saturates:  # Phi is constant (0 or 1 to 1e-340) beyond 40
            r = np.where(np.abs(c) - np.abs(d) < _T_CUT, r, 0.0)
        return r

    total = rate(mid, half, False) + rate(ul_mid, ul_step, True) + rate(uh_mid, uh_step, True)
    tier = np.searchsorted(_GL_TIER_RATE, total)  # an index into _GL_RULES
    piece = np.zeros(row.size)
    for j, (gx, gw) in enumerate(_GL_RULES):
        sel = tier == j
        if not np.any(sel):
            continue
        nodes = mid[sel, None] + half[sel, None] * gx
        u_lo = ul_mid[sel, None] + ul_step[sel, None] * gx
        u_hi = uh_mid[sel, None] + uh_step[sel, None] * gx
        dens = np.exp(-0.5 * nodes * nodes) * _INV_SQRT_2PI
        # A row-wise sum, not a matrix product: BLAS may round a row differently
        # with other rows beside it, and a state's P must not depend on its neighbours.
        piece[sel] = half[sel] * np.sum(dens * _normal_mass(u_lo, u_hi) * gw, axis=1)
    piece[~found] = 0.0
    out[idx] = np.bincount(row, weights=piece, minlength=m)
    return out
