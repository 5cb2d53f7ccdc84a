"""Covariance validation with scale-relative tolerances; singular factorisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from occrisk_service.engine.disc import p_disc
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.gaussian import (
    PSD_RTOL,
    as_covariance,
    as_covariances,
    covariance_factor,
    regression,
    sample_normal,
)
from occrisk_service.engine.grid import OccupancyGrid, p_collision_gaussian
from occrisk_service.engine.region import p_convex_polygon
from occrisk_service.engine.shapes import Circle, rectangle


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


# --------------------------------------------------------------------------
# One validation for the whole engine
# --------------------------------------------------------------------------


def _with_eigenvalues(largest: float, smallest: float, deg: float = 30.0) -> np.ndarray:
    t = math.radians(deg)
    r = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return r @ np.diag([largest, smallest]) @ r.T


_GRID = OccupancyGrid(np.array([-2.0, -2.0]), 0.5, 8, 8, np.full(64, 0.1))
_SQUARE = rectangle(1.0, 1.0).vertices


def _engine_calls(cov: np.ndarray) -> dict[str, object]:
    """Every engine entry point that validates a planar covariance, on ``cov``."""
    mean = np.array([[0.3, -0.2]])
    return {
        "as_covariance": lambda: as_covariance(cov, 2, "cov"),
        "p_disc": lambda: p_disc(mean, cov[None], 0.5),
        "p_convex_polygon": lambda: p_convex_polygon(mean, cov[None], _SQUARE),
        "p_collision_gaussian": lambda: p_collision_gaussian(_GRID, Circle(0.3), mean, cov[None]),
    }


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_edge_of_tolerance_is_accepted_everywhere(scale):
    """Smallest eigenvalue -5e-10 * largest: accepted (projected), and usable downstream."""
    cov = _with_eigenvalues(scale, -5e-10 * scale)
    assert np.linalg.eigvalsh(cov)[0] < -4e-10 * scale  # the float matrix is indefinite
    fixed = as_covariance(cov, 2, "cov")
    eig = np.linalg.eigvalsh(fixed)
    assert eig[0] >= -1e-15 * eig[1]  # projected onto the PSD cone, up to rounding
    assert np.abs(fixed - cov).max() <= 1e-9 * scale  # and moved by no more than needed
    np.testing.assert_array_equal(as_covariance(fixed, 2, "cov"), fixed)  # passes again
    results = {name: call() for name, call in _engine_calls(cov).items()}  # none raises
    # Downstream sees the projected matrix: the same results as for it.
    for name, call in _engine_calls(fixed).items():
        np.testing.assert_array_equal(call(), results[name], err_msg=name)
    for name in ("p_disc", "p_convex_polygon", "p_collision_gaussian"):
        p = np.asarray(results[name])
        assert p.shape == (1,) and 0.0 < p[0] <= 1.0, name


def test_beyond_tolerance_is_rejected_everywhere_alike():
    cov = _with_eigenvalues(2.0, -2e-6)  # -1e-6 * largest
    messages = {}
    for name, call in _engine_calls(cov).items():
        with pytest.raises(InvalidInputError, match="positive semi-definite") as info:
            call()
        assert info.value.loc == ("cov",), name
        messages[name] = str(info.value)
    assert len(set(messages.values())) == 1, messages
    assert f"-{PSD_RTOL:g} * largest" in messages["as_covariance"]


def test_psd_matrices_come_back_bit_for_bit():
    """No projection (or rounding) of a matrix that is PSD, however ill-conditioned."""
    covs = np.array(
        [
            _with_eigenvalues(1.0, 1e-14, 30.0),  # 1e7:1 in sigma, rotated
            np.diag([1e20, 1e-20]),
            np.outer([3.0, 4.0], [3.0, 4.0]),  # exactly singular
            np.zeros((2, 2)),
            [[1e-300, 0.0], [0.0, 1e-300]],
        ]
    )
    out = as_covariances(covs, 2, "cov")
    np.testing.assert_array_equal(out, covs)
    assert out is not covs


def test_batch_validation():
    ok = np.stack([np.eye(3), np.diag([1.0, 0.0, 4.0])])
    np.testing.assert_array_equal(as_covariances(ok, 3, "cov"), ok)
    assert as_covariances(np.zeros((0, 2, 2)), 2, "cov").shape == (0, 2, 2)
    bad = np.stack([np.eye(3), np.diag([1.0, -1e-3, 1.0])])
    with pytest.raises(InvalidInputError, match=r"entry 1: smallest eigenvalue -0\.001") as info:
        as_covariances(bad, 3, "cov")
    assert info.value.loc == ("cov",)
    asym = np.stack([np.eye(2), [[1.0, 0.1], [0.0, 1.0]]])
    with pytest.raises(InvalidInputError, match="symmetric"):
        as_covariances(asym, 2, "cov")
    with pytest.raises(InvalidInputError, match=r"shape \(N, 2, 2\)"):
        as_covariances(np.eye(2), 2, "cov")
    # A negative diagonal entry that the internal rescaling would flush to -0.
    fixed = as_covariance([[1.0, 0.0], [0.0, -5e-324]], 2, "cov")
    assert fixed[1, 1] == 0.0 and fixed[0, 0] == 1.0
    # 3 x 3 at the edge of the tolerance: projected, PSD up to rounding.
    edge = np.diag([1.0, 2.0, -1e-9])
    fixed = as_covariances(edge[None], 3, "cov")[0]
    assert np.linalg.eigvalsh(fixed)[0] >= -1e-15


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-250.0, 250.0),
    st.floats(-1.2e-9, 1e-6),
    st.floats(0.0, 180.0),
)
# Found by hypothesis: scaling the projection back underflowed the small diagonal entry.
@example(exp10=-206.0, ratio=0.0, deg=3.003791949148701e-80)
def test_accepted_matrices_are_psd_and_stay_accepted(exp10, ratio, deg):
    """Whatever is accepted is PSD as the floats stand and passes again unchanged."""
    largest = 10.0**exp10
    cov = _with_eigenvalues(largest, ratio * largest, deg)
    try:
        fixed = as_covariance(cov, 2, "cov")
    except InvalidInputError:
        assert ratio < -0.9 * PSD_RTOL
        return
    assert ratio > -1.1 * PSD_RTOL
    np.testing.assert_array_equal(as_covariance(fixed, 2, "cov"), fixed)
    assert fixed[0, 0] >= 0.0 and fixed[1, 1] >= 0.0
    assert fixed[0, 1] == fixed[1, 0]
    assert np.abs(fixed - cov).max() <= 2e-9 * largest


def test_regression_recovers_the_linear_map_and_residual_of_a_known_joint():
    """r1 = A r0 + w built from A, S0 and S_w: the regression gives them back (S_w less
    its rounding deflation delta, ~1e-10 here), and a slack dominated by the deflated
    remainder's 12 sqrt(2 delta) (measured at most 3.6e-4 for lengths of order 1)."""
    rng = np.random.default_rng(4)
    n = 50
    a = rng.normal(size=(n, 2, 2))
    f0, fw = rng.normal(size=(n, 2, 2)), 0.3 * rng.normal(size=(n, 2, 2))
    s0 = f0 @ f0.transpose(0, 2, 1) + 0.1 * np.eye(2)
    sw = fw @ fw.transpose(0, 2, 1) + 0.01 * np.eye(2)
    m0, wbar = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    m1 = np.einsum("nij,nj->ni", a, m0) + wbar
    s1 = a @ s0 @ a.transpose(0, 2, 1) + sw
    cross = a @ s0  # Cov(r1, r0)
    reg = regression(m0, s0, m1, s1, cross, np.ones(n))
    assert reg.usable.all()
    np.testing.assert_allclose(reg.amat, a, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(reg.wbar, wbar, rtol=1e-10, atol=1e-11)
    np.testing.assert_allclose(reg.cov, sw, rtol=1e-8, atol=1e-10)
    assert np.all(reg.cov[:, 0, 0] <= sw[:, 0, 0] + 1e-12)  # deflated, not inflated
    assert np.all((reg.slack > 0.0) & (reg.slack < 1e-3))


def test_regression_of_a_constant_and_of_a_singular_first_vector():
    """S0 = 0 (r0 known): A = 0 and the residual is r1 itself; S0 of rank one: not
    usable (no regression is attempted)."""
    one = np.ones(1)
    s1 = np.array([[[0.2, 0.05], [0.05, 0.1]]])
    reg = regression(np.zeros((1, 2)), np.zeros((1, 2, 2)), np.ones((1, 2)), s1, 0 * s1, one)
    assert reg.usable.all() and np.all(reg.amat == 0.0)
    np.testing.assert_array_equal(reg.wbar, np.ones((1, 2)))
    rank_one = np.array([[[1.0, 1.0], [1.0, 1.0]]])
    assert not regression(np.zeros((1, 2)), rank_one, np.ones((1, 2)), s1, 0 * s1, one).usable[0]
    with pytest.raises(ValueError, match="cross must have shape"):
        regression(np.zeros((1, 2)), s1, np.ones((1, 2)), s1, np.zeros((2, 2, 2)), one)
