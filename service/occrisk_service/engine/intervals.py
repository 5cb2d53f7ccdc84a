"""Confidence intervals for Monte Carlo proportions."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Two-sided 95% standard normal quantile.
Z95 = 1.959963984540054


def wilson_interval(successes: ArrayLike, n: int, z: float = Z95) -> NDArray[np.float64]:
    """Wilson score interval for binomial proportions.

    Parameters
    ----------
    successes : array (...)
        Counts k in [0, n].
    n : int
        Number of trials, > 0.
    z : float
        Normal quantile (1.96 for 95%).

    Returns
    -------
    array (..., 2)
        ``[lo, hi]`` with centre (p + z^2/2n)/(1 + z^2/n) and half-width
        z sqrt(p(1-p)/n + z^2/4n^2)/(1 + z^2/n), p = k/n. Unlike the Wald
        interval it is not degenerate at p = 0 or p = 1.
    """
    if n <= 0:
        raise ValueError("n must be > 0")
    k = np.asarray(successes, dtype=float)
    p = k / n
    z2n = z * z / n
    centre = (p + 0.5 * z2n) / (1 + z2n)
    half = z * np.sqrt(p * (1 - p) / n + 0.25 * z2n / n) / (1 + z2n)
    lo = np.where(k <= 0, 0.0, np.clip(centre - half, 0.0, 1.0))
    hi = np.where(k >= n, 1.0, np.clip(centre + half, 0.0, 1.0))
    return np.stack([lo, hi], axis=-1)
