"""Wilson score interval and the one-sided Clopper-Pearson bound: closed-form values,
coverage and the edges p = 0 and p = 1."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.stats import binom

from occrisk_service.engine.intervals import clopper_pearson_upper, wilson_interval


def test_known_value():
    # k = 8, n = 10: centre (0.8 + 1.92/10)/(1 + 0.384) = 0.7167..., from the formula by hand.
    lo, hi = wilson_interval(8, 10)
    z = stats.norm.ppf(0.975)
    centre = (0.8 + z**2 / 20) / (1 + z**2 / 10)
    half = z * np.sqrt(0.8 * 0.2 / 10 + z**2 / 400) / (1 + z**2 / 10)
    assert (lo, hi) == pytest.approx((centre - half, centre + half), rel=1e-14)


@pytest.mark.parametrize("n", [1, 10, 10_000])
def test_edges_include_the_observed_proportion(n):
    lo0, hi0 = wilson_interval(0, n)
    lo1, hi1 = wilson_interval(n, n)
    assert lo0 == 0.0 and 0 < hi0 < 1
    assert hi1 == 1.0 and 0 < lo1 < 1
    # At k = 0 the upper end is z^2 / (n + z^2).
    z2 = stats.norm.ppf(0.975) ** 2
    assert hi0 == pytest.approx(z2 / (n + z2), rel=1e-12)


def test_coverage_is_close_to_95_percent():
    """Exact coverage over the binomial distribution, for a few (n, p)."""
    for n, p in [(50, 0.1), (200, 0.5), (1000, 0.01)]:
        k = np.arange(n + 1)
        ci = wilson_interval(k, n)
        covered = (ci[:, 0] <= p) & (p <= ci[:, 1])
        coverage = stats.binom.pmf(k, n, p)[covered].sum()
        assert 0.92 <= coverage <= 0.98, (n, p, coverage)


@pytest.mark.parametrize(("k", "n"), [(0, 10), (0, 1000), (3, 50), (49, 50), (500, 1000)])
def test_clopper_pearson_solves_its_defining_equation(k, n):
    upper = float(clopper_pearson_upper(k, n))
    # P(Binomial(n, p_u) <= k) = 1 - level
    assert binom.cdf(k, n, upper) == pytest.approx(0.05, rel=1e-9)


def test_clopper_pearson_at_the_ends():
    assert float(clopper_pearson_upper(10, 10)) == 1.0
    assert float(clopper_pearson_upper(0, 100)) == pytest.approx(1 - 0.05 ** (1 / 100))


@pytest.mark.parametrize("p", [1e-3, 0.01, 0.05, 0.3])
def test_clopper_pearson_covers_at_least_its_level(p):
    """Over many binomial draws the bound is above the truth at least 95% of the time
    (within 4 binomial standard errors of the coverage estimate)."""
    n, trials = 400, 200_000
    k = np.random.default_rng(11).binomial(n, p, size=trials)
    coverage = float(np.mean(p <= clopper_pearson_upper(k, n)))
    se = np.sqrt(0.95 * 0.05 / trials)
    assert coverage >= 0.95 - 4 * se
