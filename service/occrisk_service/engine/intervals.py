"""Confidence intervals for Monte Carlo proportions."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import beta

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


def clopper_pearson_upper(successes: ArrayLike, n: int, level: float = 0.95) -> NDArray[np.float64]:
    """One-sided exact (Clopper-Pearson) upper confidence bound of binomial proportions.

    Parameters
    ----------
    successes : array (...)
        Counts k in [0, n].
    n : int
        Number of trials, > 0.
    level : float
        Confidence level in (0, 1).

    Returns
    -------
    array (...)
        The p_u with P(Binomial(n, p_u) <= k) = 1 - level, i.e. the ``level`` quantile of
        Beta(k + 1, n - k); 1 when k = n. For every true p, P(p <= p_u) >= level: the
        coverage is guaranteed, never below the level (unlike the Wilson interval's end).
        At k = 0 it is 1 - (1 - level)^(1/n), about 3/n at 95%.
    """
    if n <= 0:
        raise ValueError("n must be > 0")
    if not 0.0 < level < 1.0:
        raise ValueError("level must lie in (0, 1)")
    k = np.asarray(successes, dtype=float)
    upper = beta.ppf(level, k + 1.0, np.maximum(n - k, 1.0))
    return np.where(k >= n, 1.0, upper)
