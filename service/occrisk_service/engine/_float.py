"""Error-free transformations and double-double arithmetic, elementwise on arrays.

Private helpers shared by :mod:`disc`, :mod:`region` and :mod:`gaussian`. A
double-double ``(hi, lo)`` represents the unevaluated sum ``hi + lo`` with
``|lo| <= ulp(hi) / 2``, about 106 bits. numpy never fuses multiply-adds, so
Dekker's product below is exact (barring overflow and underflow).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
DD = tuple[FloatArray, FloatArray]

SPLITTER = 134217729.0  # 2**27 + 1, Veltkamp splitting constant


def split(a: FloatArray) -> DD:
    """``a = hi + lo`` exactly, each half with at most 26 significant bits (Veltkamp)."""
    t = SPLITTER * a
    hi = t - (t - a)
    return hi, a - hi


def two_sum(a: FloatArray, b: FloatArray) -> DD:
    """``a + b = s + e`` exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def two_prod(a: FloatArray, b: FloatArray) -> DD:
    """``a * b = p + e`` exactly (Dekker)."""
    p = a * b
    ah, al = split(a)
    bh, bl = split(b)
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def dd(x: FloatArray) -> DD:
    """``x`` as a double-double."""
    return x, np.zeros_like(x)


def dd_add(x: DD, y: DD) -> DD:
    """Sum of two double-doubles."""
    s, e = two_sum(x[0], y[0])
    return two_sum(s, e + (x[1] + y[1]))


def dd_mul(x: DD, y: DD) -> DD:
    """Product of two double-doubles."""
    p, e = two_prod(x[0], y[0])
    return two_sum(p, e + (x[0] * y[1] + x[1] * y[0]))


def dd_neg(x: DD) -> DD:
    """Negation of a double-double (exact)."""
    return -x[0], -x[1]


def det2(a: FloatArray, b: FloatArray, d: FloatArray) -> FloatArray:
    """``a d - b^2`` to ~1 ulp, even when it nearly cancels (error below ~eps^2 |a d|).

    The determinant of the symmetric 2 x 2 matrices ``[[a, b], [b, d]]``, so its
    sign is right unless it is below ~1e-31 |a d|. Callers scale the entries by a
    power of two to keep the products clear of underflow and overflow.
    """
    p, pe = two_prod(a, d)
    q, qe = two_prod(b, b)
    return (p - q) + (pe - qe)  # p - q is exact when it cancels (Sterbenz)
