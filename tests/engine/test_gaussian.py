"""Covariance validation with scale-relative tolerances; singular factorisation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.gaussian import as_covariance, covariance_factor, sample_normal


@pytest.mark.parametrize("scale", [1e-8, 1.0, 1e8])
def test_scale_relative_tolerances(scale):
    c = scale * np.array([[2.0, 1.0], [1.0, 0.5]])  # singular: eigenvalues 2.5, 0
    out = as_covariance(c + scale * 1e-12 * np.array([[0, 1], [0, 0]]), 2, "cov")
    np.testing.assert_allclose(out, out.T)
    with pytest.raises(InvalidInputError, match="symmetric"):
        as_covariance(c + scale * 1e-6 * np.array([[0, 1], [0, 0]]), 2, "cov")
    with pytest.raises(InvalidInputError, match="positive semi-definite"):
        as_covariance(c - scale * 1e-6 * np.eye(2), 2, "cov")


@pytest.mark.parametrize(
    ("value", "reason"),
    [
        ([[1.0, 0.0]], "shape"),
        ([[np.nan, 0.0], [0.0, 1.0]], "finite"),
        ([[np.inf, 0.0], [0.0, 1.0]], "finite"),
        ([[-1.0, 0.0], [0.0, -1.0]], "positive semi-definite"),
    ],
)
def test_invalid_covariances(value, reason):
    with pytest.raises(InvalidInputError, match=reason) as info:
        as_covariance(value, 2, "cov")
    assert info.value.loc == ("cov",)


@given(st.lists(st.floats(-10, 10), min_size=6, max_size=6))
def test_factor_reproduces_psd_matrices_including_singular(entries):
    g = np.array(entries).reshape(3, 2)
    c = g @ g.T  # rank <= 2: always singular
    f = covariance_factor(c)
    np.testing.assert_allclose(f @ f.T, c, atol=1e-9 * max(1.0, np.abs(c).max()))


def test_zero_covariance_samples_are_the_mean():
    x = sample_normal(np.array([1.0, 2.0]), np.zeros((2, 2)), 5, np.random.default_rng(0))
    np.testing.assert_array_equal(x, np.tile([1.0, 2.0], (5, 1)))
