"""Motion models: Jacobians against central differences, and known steps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.motion import Bicycle, LinearModel, MotionModel, PointModel, Unicycle

MODELS = [
    Unicycle(dt=0.1),
    Unicycle(dt=0.05, velocity_scale=1.1, yaw_rate_scale=0.9),
    Bicycle(dt=0.1, wheelbase=2.5),
    PointModel(dt=0.2),
    LinearModel(dt=0.1, a=np.array([[1.0, 0.1, 0], [0, 1, 0.1], [0, 0, 0.9]]), b=np.eye(3)[:, :2]),
]


def numeric_jacobian(fun, x, eps=1e-6):
    cols = []
    for k in range(x.shape[1]):
        e = np.zeros_like(x)
        e[:, k] = eps
        cols.append((fun(x + e) - fun(x - e)) / (2 * eps))
    return np.stack(cols, axis=-1)


finite = st.floats(-2.0, 2.0, allow_nan=False)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_jacobians_match_central_differences(model: MotionModel, data):
    n, m, p = model.n_state, model.n_control, model.nominal_parameters.size
    x = np.array([data.draw(st.lists(finite, min_size=n, max_size=n))])
    u = np.array([data.draw(st.lists(finite, min_size=m, max_size=m))])
    if model.name == "bicycle":
        u[:, 1] = np.clip(u[:, 1], -1.0, 1.0)  # steering well inside (-pi/2, pi/2)
    theta = model.nominal_parameters[None, :] * (1 + 0.1 * np.arange(p))
    jac = model.jacobians(x, u, theta)
    np.testing.assert_allclose(
        jac.state, numeric_jacobian(lambda z: model.step(z, u, theta), x), atol=1e-7
    )
    np.testing.assert_allclose(
        jac.control, numeric_jacobian(lambda z: model.step(x, z, theta), u), atol=1e-7
    )
    if p:
        np.testing.assert_allclose(
            jac.parameters, numeric_jacobian(lambda z: model.step(x, u, z), theta), atol=1e-7
        )
    assert jac.parameters.shape == (1, n, p)


def test_unicycle_is_the_lesson_model():
    x = np.array([[1.0, 2.0, 0.3]])
    out = Unicycle(dt=0.1).step(x, np.array([[1.0, 0.2]]), np.ones((1, 2)))
    expected = [1.0 + np.cos(0.3) * 0.1, 2.0 + np.sin(0.3) * 0.1, 0.3 + 0.02]
    np.testing.assert_allclose(out[0], expected, rtol=0, atol=1e-15)


def test_bicycle_turns_on_a_circle_of_radius_wheelbase_over_tan_steering():
    model = Bicycle(dt=0.001, wheelbase=2.0)
    x = np.zeros((1, 3))
    delta = 0.3
    for _ in range(2000):
        x = model.step(x, np.array([[1.0, delta]]), np.array([[2.0]]))
    radius = 2.0 / np.tan(delta)
    centre = np.array([0.0, radius])
    np.testing.assert_allclose(np.linalg.norm(x[0, :2] - centre), radius, rtol=1e-3)


@pytest.mark.parametrize(
    ("build", "loc"),
    [
        (lambda: Unicycle(dt=0.0), ("dt",)),
        (lambda: Unicycle(dt=float("nan")), ("dt",)),
        (lambda: Bicycle(dt=0.1, wheelbase=-1.0), ("wheelbase",)),
        (lambda: LinearModel(dt=0.1, a=np.eye(3), b=np.ones((2, 1))), ("B",)),
        (lambda: LinearModel(dt=0.1, a=np.ones((2, 3)), b=np.ones((2, 1))), ("A",)),
    ],
)
def test_invalid_models_name_the_field(build, loc):
    with pytest.raises(InvalidInputError) as info:
        build()
    assert info.value.loc == loc


@pytest.mark.parametrize("model", [m for m in MODELS if m.elementwise], ids=lambda m: m.name)
def test_elementwise_models_step_each_row_as_alone(model: MotionModel):
    """``elementwise`` promises that a row's step and Jacobians do not depend on the other
    rows of the call (a batch steps all candidates at once); check it bit for bit."""
    rng = np.random.default_rng(4)
    n, m, p = model.n_state, model.n_control, model.nominal_parameters.size
    rows = 3001
    x, u = rng.normal(size=(rows, n)), 0.5 * rng.normal(size=(rows, m))
    theta = model.nominal_parameters + 0.01 * rng.normal(size=(rows, p))
    whole, jac = model.step(x, u, theta), model.jacobians(x, u, theta)
    for part in (slice(0, 1), slice(17, 1040), slice(2999, 3001)):
        assert np.array_equal(whole[part], model.step(x[part], u[part], theta[part]))
        alone = model.jacobians(x[part], u[part], theta[part])
        assert np.array_equal(jac.state[part], alone.state)
        assert np.array_equal(jac.control[part], alone.control)
        assert np.array_equal(jac.parameters[part], alone.parameters)


def test_models_with_matrix_products_do_not_claim_elementwise():
    # A BLAS product's rounding depends on the row count: linear models step alone.
    assert {m.name for m in MODELS if m.elementwise} == {"unicycle", "bicycle"}


@pytest.mark.parametrize("model", [m for m in MODELS if m.elementwise], ids=lambda m: m.name)
def test_step_rows_is_step_bit_for_bit(model: MotionModel):
    """The component-major step the Monte Carlo uses computes every state exactly as
    ``step`` does, with controls and parameters broadcast as simulate_many passes them
    ((m, C, 1) or (m, C, N) controls, (p, 1, N) parameters)."""
    rng = np.random.default_rng(5)
    n, m, p = model.n_state, model.n_control, model.nominal_parameters.size
    count, samples = 3, 401
    x = rng.normal(size=(n, count, samples))
    theta = model.nominal_parameters[:, None, None] + 0.01 * rng.normal(size=(p, 1, samples))
    for u in (0.5 * rng.normal(size=(m, count, samples)), rng.normal(size=(m, count, 1))):
        out = np.empty_like(x)
        model.step_rows(x, u, theta, out)
        rows = lambda a: np.broadcast_to(a, (a.shape[0], count, samples)).reshape(a.shape[0], -1).T  # noqa: E731
        expected = model.step(rows(x), rows(u), rows(theta))
        assert np.array_equal(out.reshape(n, -1).T, expected)
    assert model.has_step_rows


def test_models_with_matrix_products_have_no_step_rows():
    assert {m.name for m in MODELS if m.has_step_rows} == {"unicycle", "bicycle"}
    with pytest.raises(NotImplementedError):
        PointModel(dt=0.1).step_rows(
            np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((0, 1)), np.zeros((2, 1))
        )
