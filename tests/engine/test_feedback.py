"""Closed-loop (LQG) propagation against independent references.

- LQR gains against the batch least-squares solution of the same finite-horizon problem;
- the analytic LQG-MP covariance on a linear model against the exact covariance of a
  plain single-trajectory simulation written here (a linear map of all the standard
  normals, built column by column);
- the vectorized Monte Carlo against that exact covariance (within its standard error)
  and, on the unicycle, against a plain per-sample loop with the same normals (equal)
  and an independent sampled truth (within its standard error);
- the linearization error on the unicycle, measured and bounded;
- edge cases: no sensors, out-of-range and behind landmarks, bearings across +-pi,
  bad costs and gains, a destabilising gain.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from occrisk_service.engine import risk
from occrisk_service.engine.cost import work_estimate
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.feedback import (
    ClosedLoopNormals,
    LinearMeasurement,
    RangeBearingMeasurement,
    as_gains,
    closed_loop_belief,
    feedback_of,
    lqr_gains,
    measurement_schedule,
    nominal_states,
    simulate_closed_loop,
    wrap_angle,
)
from occrisk_service.engine.gaussian import covariance_factor
from occrisk_service.engine.motion import LinearModel, Unicycle
from occrisk_service.engine.propagation import propagate
from occrisk_service.engine.sampling import StreamDraws, sample_moments, simulate_feedback
from occrisk_service.engine.sensors import RangeBearingSensor
from occrisk_service.engine.shapes import Circle
from occrisk_service.engine.streams import Streams

from ..conftest import assert_within_se, uncertainty

# A damped double integrator in the plane, sampled at 0.2 s: (px, py, vx, vy).
DT = 0.2
A_LIN = np.block([[np.eye(2), DT * np.eye(2)], [np.zeros((2, 2)), 0.95 * np.eye(2)]])
B_LIN = np.vstack([0.5 * DT**2 * np.eye(2), DT * np.eye(2)])
C_POS = np.hstack([np.eye(2), np.zeros((2, 2))])  # a position fix
R_POS = np.array([[0.04, 0.01], [0.01, 0.09]])


def _linear_case(steps: int = 12):
    model = LinearModel(dt=DT, a=A_LIN, b=B_LIN)
    unc = uncertainty(
        4,
        2,
        mean0=np.array([0.0, 1.0, 0.5, 0.0]),
        cov0=np.diag([0.05, 0.02, 0.01, 0.01]) + 0.005,
        process_noise=np.diag([1e-3, 1e-3, 4e-3, 2e-3]),
        control_noise=np.array([[0.02, 0.005], [0.005, 0.01]]),
    )
    t = np.arange(steps)
    controls = np.column_stack([np.sin(0.3 * t), np.cos(0.2 * t)])
    return model, unc, controls


def _normals(rng, count, steps, n, m, p, sizes):
    return ClosedLoopNormals(
        initial=rng.standard_normal((count, n)),
        parameters=rng.standard_normal((count, p)),
        control=rng.standard_normal((steps, count, m)),
        process=rng.standard_normal((steps, count, n)),
        measurement=tuple(rng.standard_normal((steps, count, k)) for k in sizes),
    )


def _cov_se(cov):
    """SE of the entries of a Gaussian sample covariance (T+1, n, n) for one sample, plus
    a rounding floor (a deterministic state's samples agree to ~1e-13, not exactly)."""
    var = np.diagonal(cov, axis1=-2, axis2=-1)
    return np.sqrt(var[..., :, None] * var[..., None, :] + cov**2) + 1e-10


# --------------------------------------------------------------------------- LQR


@pytest.mark.parametrize("kind", ["linear", "unicycle"])
def test_lqr_gains_are_the_batch_least_squares_optimum(kind):
    """From every t, the optimal first deviation control of the finite-horizon problem,
    solved as one least-squares problem over all remaining controls, is L_t e_t."""
    if kind == "linear":
        model, unc, controls = _linear_case(8)
    else:
        model = Unicycle(dt=0.1)
        unc = uncertainty(
            3,
            2,
            mean0=np.array([0.0, 0.0, 0.3]),
            parameter_mean=np.ones(2),
            parameter_cov=np.zeros((2, 2)),
        )
        controls = np.column_stack([np.full(8, 1.0), np.linspace(-0.5, 0.5, 8)])
    n, m, steps = model.n_state, model.n_control, controls.shape[0]
    w = np.diag(np.arange(1.0, n + 1))
    w_end = 3.0 * np.eye(n)
    u_cost = np.array([[0.5, 0.1], [0.1, 0.3]])
    gains = lqr_gains(model, unc, controls, w, u_cost, w_end)
    nominal = nominal_states(model, unc, controls)
    theta = np.tile(unc.parameter_mean, (steps, 1))
    jac = model.jacobians(nominal[:-1], controls, theta)
    a, b = np.asarray(jac.state), np.asarray(jac.control)
    rng = np.random.default_rng(3)
    for start in range(steps):
        rest = steps - start
        # e_{start+j} = Phi_j e_0 + sum_{i<j} G_{j,i} v_i: stack and minimise the cost.
        phi = [np.eye(n)]
        g = [np.zeros((n, m * rest))]
        for j in range(rest):
            t = start + j
            nxt_g = a[t] @ g[-1]
            nxt_g[:, j * m : (j + 1) * m] += b[t]
            phi.append(a[t] @ phi[-1])
            g.append(nxt_g)
        weights = [w] * rest + [w_end]
        rows_g = np.vstack(
            [np.linalg.cholesky(wt).T @ gj for wt, gj in zip(weights, g, strict=True)]
        )
        rows_phi = np.vstack(
            [np.linalg.cholesky(wt).T @ pj for wt, pj in zip(weights, phi, strict=True)]
        )
        ru = np.linalg.cholesky(u_cost).T
        big_g = np.vstack([rows_g, np.kron(np.eye(rest), ru)])
        big_phi = np.vstack([rows_phi, np.zeros((m * rest, n))])
        e0 = rng.standard_normal(n)
        v, *_ = np.linalg.lstsq(big_g, -big_phi @ e0, rcond=None)
        np.testing.assert_allclose(gains[start] @ e0, v[:m], rtol=1e-9, atol=1e-12)


def test_bad_costs_and_gains_name_the_field():
    model, unc, controls = _linear_case(5)
    good_w, good_u = np.eye(4), np.eye(2)
    with pytest.raises(InvalidInputError) as exc:
        lqr_gains(model, unc, controls, good_w, np.diag([1.0, 0.0]))
    assert exc.value.loc == ("control_cost",) and "positive definite" in exc.value.message
    with pytest.raises(InvalidInputError) as exc:
        lqr_gains(model, unc, controls, np.diag([1.0, -1.0, 1.0, 1.0]), good_u)
    assert exc.value.loc == ("state_cost",)
    with pytest.raises(InvalidInputError) as exc:
        lqr_gains(model, unc, controls, good_w, good_u, np.eye(3))
    assert exc.value.loc == ("terminal_cost",)
    with pytest.raises(InvalidInputError) as exc:
        lqr_gains(model, unc, controls, good_w, np.array([[1.0, np.nan], [np.nan, 1.0]]))
    assert exc.value.loc == ("control_cost",)
    with pytest.raises(InvalidInputError) as exc:
        as_gains(np.zeros((4, 2, 4)), 5, 2, 4)
    assert exc.value.loc == ("gain",) and "(5, 2, 4)" in exc.value.message
    with pytest.raises(InvalidInputError) as exc:
        as_gains(np.full((5, 2, 4), np.inf), 5, 2, 4)
    assert exc.value.loc == ("gain",)
    with pytest.raises(InvalidInputError) as exc:
        closed_loop_belief(model, unc, controls, np.zeros((5, 2, 4)), (), update_every=0)
    assert exc.value.loc == ("update_every",)
    # A singular (PSD) state cost is fine: only deviations it weighs are corrected.
    gains = lqr_gains(model, unc, controls, np.diag([1.0, 0.0, 0.0, 0.0]), good_u)
    assert np.all(np.isfinite(gains)) and np.allclose(gains[:, 1, 1], 0.0)


# --------------------------------------------------------------------------- linear, exact


def _reference_closed_loop(model, unc, controls, gains, z, update_every, c_meas, r_meas):
    """One trajectory of the linear closed loop, written plainly: a textbook Kalman
    filter and the controller, all noise from the flat standard normal vector z
    (Cholesky factors, not the module's). Returns the states and estimates (T+1, n)."""
    a, b = model.a, model.b
    n, m = b.shape
    k_meas = c_meas.shape[0]
    steps = controls.shape[0]
    chol = lambda s: np.linalg.cholesky(s + 0.0 * np.eye(s.shape[0]))  # noqa: E731
    take = iter(range(z.size))
    draw = lambda k: np.array([z[next(take)] for _ in range(k)])  # noqa: E731
    x = unc.mean0 + chol(unc.cov0) @ draw(n)
    x_hat, p_cov = unc.mean0.copy(), unc.cov0.copy()
    x_bar = unc.mean0.copy()
    xs, hats = [x], [x_hat]
    for t in range(steps):
        u = controls[t] + gains[t] @ (x_hat - x_bar)
        x = a @ x + b @ (u + chol(unc.control_noise) @ draw(m)) + chol(unc.process_noise) @ draw(n)
        x_bar = a @ x_bar + b @ controls[t]
        x_hat = a @ x_hat + b @ u
        p_cov = a @ p_cov @ a.T + b @ unc.control_noise @ b.T + unc.process_noise
        y = c_meas @ x + chol(r_meas) @ draw(k_meas)
        if (t + 1) % update_every == 0:
            s = c_meas @ p_cov @ c_meas.T + r_meas
            k = p_cov @ c_meas.T @ np.linalg.inv(s)
            x_hat = x_hat + k @ (y - c_meas @ x_hat)
            p_cov = (np.eye(n) - k @ c_meas) @ p_cov
        xs.append(x)
        hats.append(x_hat)
    return np.array(xs), np.array(hats)


@pytest.mark.parametrize("update_every", [1, 3])
def test_linear_lqg_mp_is_exact(update_every):
    """The analytic joint covariance equals the exact covariance of the reference loop
    (an affine map of z: its columns by unit impulses) to 1e-9."""
    model, unc, controls = _linear_case(12)
    steps, n, m = controls.shape[0], 4, 2
    gains = lqr_gains(model, unc, controls, np.diag([4.0, 4.0, 0.5, 0.5]), 0.2 * np.eye(2))
    sensor = LinearMeasurement(C_POS, R_POS)
    found = closed_loop_belief(model, unc, controls, gains, (sensor,), update_every)
    width = n + steps * (m + n + 2)
    base_x, base_h = _reference_closed_loop(
        model, unc, controls, gains, np.zeros(width), update_every, C_POS, R_POS
    )
    jx = np.empty((steps + 1, n, width))
    jh = np.empty((steps + 1, n, width))
    for i in range(width):
        x, h = _reference_closed_loop(
            model, unc, controls, gains, np.eye(width)[i], update_every, C_POS, R_POS
        )
        jx[..., i], jh[..., i] = x - base_x, h - base_h
    np.testing.assert_allclose(found.nominal, base_x, rtol=0, atol=1e-12)
    scale = np.max(np.abs(found.cov))
    np.testing.assert_allclose(found.cov, jx @ jx.transpose(0, 2, 1), rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(
        found.estimate_cov, jh @ jh.transpose(0, 2, 1), rtol=0, atol=1e-9 * scale
    )
    err = jx - jh
    np.testing.assert_allclose(
        found.estimator_cov, err @ err.transpose(0, 2, 1), rtol=0, atol=1e-9 * scale
    )
    assert found.exact and found.warnings == []
    assert found.measured[0].sum() == 0
    assert all(found.measured[t].all() == (t % update_every == 0) for t in range(1, steps + 1))


def test_linear_monte_carlo_matches_the_exact_covariance():
    """Vectorized closed-loop samples: covariance of states, estimates and estimation
    errors within 4 SE of the exact ones at every state."""
    model, unc, controls = _linear_case(12)
    gains = lqr_gains(model, unc, controls, np.diag([4.0, 4.0, 0.5, 0.5]), 0.2 * np.eye(2))
    sensor = LinearMeasurement(C_POS, R_POS)
    exact = closed_loop_belief(model, unc, controls, gains, (sensor,), 2)
    count = 20_000
    normals = _normals(np.random.default_rng(11), count, 12, 4, 2, 0, [2])
    out = simulate_closed_loop(model, unc, controls, gains, normals, (sensor,), 2)
    mean, cov = sample_moments(out.states)
    assert_within_se(mean, exact.nominal, np.sqrt(np.diagonal(exact.cov, axis1=1, axis2=2) / count))
    assert_within_se(cov, exact.cov, _cov_se(exact.cov) / np.sqrt(count - 1))
    _, cov_hat = sample_moments(out.estimates)
    assert_within_se(cov_hat, exact.estimate_cov, _cov_se(exact.estimate_cov) / np.sqrt(count - 1))
    _, cov_err = sample_moments(out.states - out.estimates)
    assert_within_se(
        cov_err, exact.estimator_cov, _cov_se(exact.estimator_cov) / np.sqrt(count - 1)
    )
    # The loop is not the open loop: feedback through the filter shrinks the spread.
    open_loop = propagate(model, unc, controls)
    assert np.trace(exact.cov[-1]) < 0.7 * np.trace(open_loop.cov[-1])


# --------------------------------------------------------------------------- unicycle


def _unicycle_case(steps: int = 30, parameter_sd: float = 0.05):
    model = Unicycle(dt=0.1)
    unc = uncertainty(
        3,
        2,
        mean0=np.array([0.0, 0.0, 0.2]),
        cov0=np.diag([0.02, 0.02, 0.01]),
        process_noise=np.diag([4e-4, 4e-4, 1e-4]),
        control_noise=np.diag([0.01, 0.005]),
        parameter_mean=np.ones(2),
        parameter_cov=np.diag([parameter_sd**2, (parameter_sd / 2) ** 2]),
    )
    controls = np.column_stack([np.full(steps, 1.0), 0.4 * np.sin(np.linspace(0, 3, steps))])
    sensor = RangeBearingMeasurement(
        np.array([[2.0, 2.0], [3.0, -1.5]]), np.diag([0.01, 0.002]), heading_index=2
    )
    gains = lqr_gains(model, unc, controls, np.diag([5.0, 5.0, 1.0]), np.diag([0.5, 0.5]))
    return model, unc, controls, sensor, gains


def _reference_unicycle_sample(model, unc, controls, gains, sensor, zs):
    """One unicycle trajectory with its EKF, in scalar Python (math, small matrices)."""
    z0, zp, zc, zw, zv = zs
    steps = controls.shape[0]
    f0 = covariance_factor(unc.cov0)
    x = unc.mean0 + f0 @ z0
    theta = unc.parameter_mean + covariance_factor(unc.parameter_cov) @ zp
    fc, fw = covariance_factor(unc.control_noise), covariance_factor(unc.process_noise)
    fv = covariance_factor(sensor.noise)  # (2L, 2L), as the sampler factors it
    x_hat = unc.mean0.copy()
    pa = np.zeros((5, 5))
    pa[:3, :3], pa[3:, 3:] = unc.cov0, unc.parameter_cov
    x_bar = unc.mean0.copy()
    xs, hats = [x], [x_hat]
    dt = model.dt

    def step(s, u, th):
        return np.array(
            [
                s[0] + th[0] * u[0] * dt * math.cos(s[2]),
                s[1] + th[0] * u[0] * dt * math.sin(s[2]),
                s[2] + th[1] * u[1] * dt,
            ]
        )

    def wrap(a):
        return math.pi - (math.pi - a) % (2 * math.pi)

    for t in range(steps):
        dev = x_hat - x_bar
        dev[2] = wrap(dev[2])
        u = controls[t] + gains[t] @ dev
        x = step(x, u + fc @ zc[t], theta) + fw @ zw[t]
        x_bar = step(x_bar, controls[t], unc.parameter_mean)
        # Schmidt-EKF prediction at the estimate with the commanded control.
        c, s = math.cos(x_hat[2]), math.sin(x_hat[2])
        fa = np.eye(5)
        fa[0, 2], fa[1, 2] = -u[0] * dt * s, u[0] * dt * c
        fa[0, 3], fa[1, 3], fa[2, 4] = u[0] * dt * c, u[0] * dt * s, u[1] * dt
        bb = np.array([[dt * c, 0.0], [dt * s, 0.0], [0.0, dt]])
        x_hat = step(x_hat, u, unc.parameter_mean)
        pa = fa @ pa @ fa.T
        pa[:3, :3] += bb @ unc.control_noise @ bb.T + unc.process_noise
        rows, innov = [], []
        noises = fv @ zv[t]
        for j, (lx, ly) in enumerate(sensor.landmarks):
            noise = noises[2 * j : 2 * j + 2]
            dx, dy = lx - x[0], ly - x[1]
            y = (math.hypot(dx, dy) + noise[0], math.atan2(dy, dx) - x[2] + noise[1])
            dx, dy = lx - x_hat[0], ly - x_hat[1]
            r2 = dx * dx + dy * dy
            rows += [[-dx / math.sqrt(r2), -dy / math.sqrt(r2), 0.0], [dy / r2, -dx / r2, -1.0]]
            innov += [y[0] - math.sqrt(r2), wrap(y[1] - (math.atan2(dy, dx) - x_hat[2]))]
        h = np.array(rows)
        r = np.kron(np.eye(len(sensor.landmarks)), sensor.landmark_noise)
        pxx = pa[:3, :3]
        k = pxx @ h.T @ np.linalg.inv(h @ pxx @ h.T + r)
        x_hat = x_hat + k @ np.array(innov)
        ha = np.hstack([h, np.zeros((h.shape[0], 2))])
        pa[:3, :] -= k @ ha @ pa
        pa[:, :3] = pa[:3, :].T
        xs.append(x)
        hats.append(x_hat)
    return np.array(xs), np.array(hats)


def test_unicycle_vectorized_sampler_equals_a_plain_loop():
    """Same standard normals: the vectorized sampler's states and estimates equal those
    of a per-sample scalar implementation of the true robot, its sensors, the EKF and the
    controller."""
    model, unc, controls, sensor, gains = _unicycle_case(25)
    count, steps = 200, 25
    normals = _normals(np.random.default_rng(5), count, steps, 3, 2, 2, [4])
    out = simulate_closed_loop(model, unc, controls, gains, normals, (sensor,))
    for i in range(count):
        zs = (
            normals.initial[i],
            normals.parameters[i],
            normals.control[:, i],
            normals.process[:, i],
            normals.measurement[0][:, i],
        )
        xs, hats = _reference_unicycle_sample(model, unc, controls, gains, sensor, zs)
        np.testing.assert_allclose(out.states[i], xs, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(out.estimates[i], hats, rtol=1e-9, atol=1e-9)


def test_unicycle_monte_carlo_matches_an_independent_sampled_truth():
    """Vectorized Monte Carlo (20,000 samples) against the plain loop run on 400
    independent samples: covariances within 4 combined SE at every state."""
    model, unc, controls, sensor, gains = _unicycle_case(25)
    steps = 25
    big = simulate_closed_loop(
        model,
        unc,
        controls,
        gains,
        _normals(np.random.default_rng(21), 20_000, steps, 3, 2, 2, [4]),
        (sensor,),
    )
    _, cov_big = sample_moments(big.states)
    rng = np.random.default_rng(22)
    truth = []
    for _ in range(400):
        zs = (
            rng.standard_normal(3),
            rng.standard_normal(2),
            rng.standard_normal((steps, 2)),
            rng.standard_normal((steps, 3)),
            rng.standard_normal((steps, 4)),
        )
        truth.append(_reference_unicycle_sample(model, unc, controls, gains, sensor, zs)[0])
    _, cov_truth = sample_moments(np.array(truth))
    se = _cov_se(cov_big) * np.sqrt(1 / 399 + 1 / 19_999)
    assert_within_se(cov_truth, cov_big, se)


@pytest.mark.parametrize(("heading_var", "low", "high"), [(0.01, 0.0, None), (0.3, 0.025, 0.08)])
def test_unicycle_linearization_error_is_stated(heading_var, low, high):
    """The analytic LQG-MP position covariance against 40,000 closed-loop samples.

    Measured (seed 8): with a heading sd of 0.1 rad the relative Frobenius error is at
    the sampling level (0.7%, 0.3%, 0.9% at t = 5, 10, 30; SE about 0.8%); with a sd of
    0.55 rad it is the linearization error, 4.5%, 3.0%, 1.3% (feedback pulls the samples
    back to where the linearization holds). Bounds: within 3 relative SE in the first
    case; in [2.5%, 8%] at t = 5 in the second (clearly above the SE)."""
    model, unc, controls, sensor, gains = _unicycle_case(30)
    unc = dataclasses.replace(unc, cov0=np.diag([0.02, 0.02, heading_var]))
    analytic = closed_loop_belief(model, unc, controls, gains, (sensor,))
    assert not analytic.exact
    count = 40_000
    normals = _normals(np.random.default_rng(8), count, 30, 3, 2, 2, [4])
    out = simulate_closed_loop(model, unc, controls, gains, normals, (sensor,))
    _, cov = sample_moments(out.states)
    for t in (5, 10, 30):
        p_mc, p_an = cov[t, :2, :2], analytic.cov[t, :2, :2]
        rel = np.linalg.norm(p_mc - p_an) / np.linalg.norm(p_an)
        se = np.linalg.norm(_cov_se(p_an) / np.sqrt(count - 1)) / np.linalg.norm(p_an)
        if high is None:
            assert rel < 3 * se, f"t = {t}: error {rel:.4f}, SE {se:.4f}"
        elif t == 5:
            assert low < rel < high and rel > 3 * se, f"t = {t}: error {rel:.4f}"
    # The filter covariance tracks the actual estimation error.
    _, cov_err = sample_moments(out.states - out.estimates)
    rel_err = np.linalg.norm(cov_err[-1] - analytic.estimator_cov[-1]) / np.linalg.norm(
        analytic.estimator_cov[-1]
    )
    assert rel_err < 0.05, f"estimator covariance error {rel_err:.3f}"
    assert analytic.spectral_radius.max() <= 1 + 1e-9 and analytic.warnings == []


def test_feedback_bounds_the_covariance_of_a_ten_second_plan():
    """10 s at 1 m/s past four beacons: the open-loop position covariance keeps growing,
    the closed-loop one settles (Monte Carlo confirms the analytic numbers)."""
    model = Unicycle(dt=0.1)
    steps = 100
    unc = uncertainty(
        3,
        2,
        cov0=np.diag([0.01, 0.01, 0.005]),
        process_noise=np.diag([1e-3, 1e-3, 5e-4]),
        control_noise=np.diag([0.02, 0.01]),
        parameter_mean=np.ones(2),
        parameter_cov=np.zeros((2, 2)),
    )
    controls = np.column_stack([np.ones(steps), np.zeros(steps)])
    beacons = RangeBearingMeasurement(
        np.array([[2.0, 3.0], [5.0, -3.0], [8.0, 3.0], [11.0, -3.0]]),
        np.diag([0.02, 0.003]),
        heading_index=2,
    )
    gains = lqr_gains(model, unc, controls, np.diag([2.0, 2.0, 1.0]), np.eye(2))
    closed = closed_loop_belief(model, unc, controls, gains, (beacons,))
    open_loop = propagate(model, unc, controls)
    tr_open = np.trace(open_loop.position_cov, axis1=1, axis2=2)
    tr_closed = np.trace(closed.cov[:, :2, :2], axis1=1, axis2=2)
    # Open loop: the trace grows about linearly (heading error makes it faster).
    assert tr_open[-1] > 1.8 * tr_open[50] and tr_open[-1] > 1.5
    # Closed loop: it settles near 0.022 m^2 and ends below twice its start; the last
    # second rises a little because finite-horizon LQR gains fade before the end.
    assert tr_closed.max() < 2 * tr_closed[0] and tr_closed[-1] < 0.05 * tr_open[-1]
    half = closed_loop_belief(
        model,
        unc,
        controls[:50],
        lqr_gains(model, unc, controls[:50], np.diag([2.0, 2.0, 1.0]), np.eye(2)),
        (beacons,),
    )
    # Doubling the horizon doubles the open-loop spread, not the closed-loop one.
    tr_half = np.trace(half.cov[-1, :2, :2])
    assert abs(tr_closed[-1] - tr_half) < 0.1 * tr_half
    normals = _normals(np.random.default_rng(4), 4000, steps, 3, 2, 2, [8])
    out = simulate_closed_loop(model, unc, controls, gains, normals, (beacons,))
    _, cov = sample_moments(out.states)
    tr_mc = np.trace(cov[:, :2, :2], axis1=1, axis2=2)
    # SE of a Gaussian sample covariance's trace: sqrt(2 tr(S^2) / (N - 1)), about 2.5%
    # here; the rest of the allowance is the linearization error.
    se = np.sqrt(2 * np.trace(closed.cov[-1, :2, :2] @ closed.cov[-1, :2, :2]) / 3999)
    assert abs(tr_mc[-1] - tr_closed[-1]) < 4 * se + 0.05 * tr_closed[-1]
    assert tr_mc.max() < 2 * tr_closed[0]


# --------------------------------------------------------------------------- edge cases


def test_no_sensors_is_the_open_loop():
    """Without measurements the estimate follows the model, the feedback corrects
    nothing: the analytic belief is the open-loop one, the samples are open-loop
    samples, and a warning says so."""
    model, unc, controls, _, gains = _unicycle_case(20)
    closed = closed_loop_belief(model, unc, controls, gains, ())
    open_loop = propagate(model, unc, controls)
    np.testing.assert_allclose(closed.nominal, open_loop.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(closed.cov, open_loop.cov, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(
        closed.parameter_cross_cov, open_loop.parameter_cross_cov, rtol=1e-10, atol=1e-14
    )
    np.testing.assert_allclose(closed.estimate_cov, 0.0, atol=1e-14)
    assert [c for c, _ in closed.warnings] == ["feedback_without_measurements"]
    normals = _normals(np.random.default_rng(1), 50, 20, 3, 2, 2, [])
    out = simulate_closed_loop(model, unc, controls, gains, normals, ())
    np.testing.assert_array_equal(
        out.estimates, np.broadcast_to(closed.nominal, out.estimates.shape)
    )


def test_out_of_range_and_behind_landmarks_are_not_measured():
    """The schedule is decided on the nominal: a landmark beyond max_range or outside the
    field of view gives no measurement; with none visible the loop is the open loop."""
    model = Unicycle(dt=0.5)
    unc = uncertainty(
        3, 2, cov0=0.01 * np.eye(3), parameter_mean=np.ones(2), parameter_cov=np.zeros((2, 2))
    )
    controls = np.column_stack([np.ones(6), np.zeros(6)])  # x = 0, 0.5, ..., 3 along y = 0
    marks = np.array([[1.0, 0.0], [10.0, 0.0], [-1.0, 0.0]])
    sensor = RangeBearingMeasurement(
        marks, 0.01 * np.eye(2), heading_index=2, max_range=5.0, field_of_view=np.pi / 2
    )
    nominal = nominal_states(model, unc, controls)
    schedule = measurement_schedule((sensor,), nominal, 1)
    x = nominal[:, 0]
    ahead = (x < 1.0) & (x > 1.0 - 5.0)  # landmark 0 is ahead until the robot reaches it
    expected0 = ahead.copy()
    expected0[0] = False
    np.testing.assert_array_equal(schedule[:, 0], expected0)
    np.testing.assert_array_equal(schedule[:, 1], schedule[:, 0])  # range and bearing
    assert not schedule[:, 2:4].any()  # 10 m away: beyond max_range
    assert not schedule[:, 4:6].any()  # behind: outside the field of view
    gains = lqr_gains(model, unc, controls, np.eye(3), np.eye(2))
    blind = RangeBearingMeasurement(marks[1:], 0.01 * np.eye(2), 2, 5.0, np.pi / 2)
    closed = closed_loop_belief(model, unc, controls, gains, (blind,))
    np.testing.assert_allclose(closed.cov, propagate(model, unc, controls).cov, rtol=1e-10)
    assert [c for c, _ in closed.warnings] == ["feedback_without_measurements"]
    assert wrap_angle(np.array(np.pi)) == np.pi and wrap_angle(np.array(-np.pi)) == np.pi
    np.testing.assert_allclose(
        wrap_angle(np.array([1.5 * np.pi, -1.5 * np.pi])), [-0.5 * np.pi, 0.5 * np.pi]
    )


def test_bearing_innovations_wrap_across_pi():
    """A beacon straight behind the robot (bearing +-pi): noisy bearings fall on both
    sides of the cut, and wrapped innovations keep the filter consistent: the sampled
    estimation error covariance matches the analytic one."""
    model, unc, controls, _, _ = _unicycle_case(15, parameter_sd=0.0)
    behind = RangeBearingMeasurement(
        np.array([[-3.0, -0.6]]), np.diag([0.01, 0.01]), heading_index=2
    )
    gains = lqr_gains(model, unc, controls, np.diag([5.0, 5.0, 1.0]), np.diag([0.5, 0.5]))
    analytic = closed_loop_belief(model, unc, controls, gains, (behind,))
    count = 20_000
    normals = _normals(np.random.default_rng(9), count, 15, 3, 2, 2, [2])
    out = simulate_closed_loop(model, unc, controls, gains, normals, (behind,))
    truth, _ = behind.measure(out.states[:, 1])
    assert np.mean(truth[:, 1] > 0) > 0.05 and np.mean(truth[:, 1] < 0) > 0.05
    _, cov_err = sample_moments(out.states - out.estimates)
    rel = np.linalg.norm(cov_err[-1] - analytic.estimator_cov[-1]) / np.linalg.norm(
        analytic.estimator_cov[-1]
    )
    assert rel < 0.1


def test_a_destabilising_gain_is_reported():
    """Positive feedback: rho(A + B L) > 1 at every step, a warning names it, and the
    covariance grows faster than open loop instead of being clipped."""
    model, unc, controls = _linear_case(10)
    gains = np.tile(np.hstack([2.0 * np.eye(2), np.eye(2)]), (10, 1, 1))
    sensor = LinearMeasurement(C_POS, R_POS)
    closed = closed_loop_belief(model, unc, controls, gains, (sensor,))
    assert np.all(closed.spectral_radius > 1)
    assert [c for c, _ in closed.warnings] == ["feedback_unstable"]
    assert "10 of 10" in closed.warnings[0][1]
    assert np.trace(closed.cov[-1]) > 10 * np.trace(propagate(model, unc, controls).cov[-1])
    stable = closed_loop_belief(
        model, unc, controls, lqr_gains(model, unc, controls, np.eye(4), np.eye(2)), (sensor,)
    )
    assert np.all(stable.spectral_radius < 1) and stable.warnings == []


def test_singular_measurement_noise_and_singular_prior_are_handled():
    """An exact position fix (R = 0) of an exactly known start: a singular innovation
    covariance, handled by the pseudo-inverse; the estimator error stays PSD."""
    model, unc, controls = _linear_case(6)
    unc = uncertainty(4, 2, mean0=unc.mean0, process_noise=np.diag([0.0, 0.0, 1e-3, 1e-3]))
    sensor = LinearMeasurement(C_POS, np.zeros((2, 2)))
    gains = lqr_gains(model, unc, controls, np.eye(4), np.eye(2))
    closed = closed_loop_belief(model, unc, controls, gains, (sensor,))
    assert np.all(np.isfinite(closed.joint_cov))
    assert np.linalg.eigvalsh(closed.estimator_cov).min() > -1e-15
    np.testing.assert_allclose(closed.estimator_cov[1:, :2, :2], 0.0, atol=1e-15)


def test_the_consider_filter_is_consistent_with_uncertain_parameters():
    """The filter does not estimate theta but carries Cov(x, theta): along the plan its
    covariance is exactly the error covariance of the linearized loop, including the
    error's correlation with the parameters."""
    model, unc, controls, sensor, gains = _unicycle_case(20, parameter_sd=0.1)
    found = closed_loop_belief(model, unc, controls, gains, (sensor,))
    n = 3
    j = found.joint_cov
    error = j[:, :n, :n] - j[:, :n, n : 2 * n] - j[:, n : 2 * n, :n] + j[:, n : 2 * n, n : 2 * n]
    np.testing.assert_allclose(found.estimator_cov, error, rtol=1e-9, atol=1e-14)
    assert np.abs(found.parameter_cross_cov[-1]).max() > 1e-4  # theta does matter here


def test_feedback_specifications_are_validated():
    model, unc, controls = _linear_case(5)
    spec = feedback_of(4, 2, state_cost=np.eye(4), control_cost=np.eye(2), update_every=2)
    np.testing.assert_array_equal(
        spec.gains(model, unc, controls), lqr_gains(model, unc, controls, np.eye(4), np.eye(2))
    )
    given = feedback_of(4, 2, gain=np.zeros((5, 2, 4)))
    assert given.gains(model, unc, controls).shape == (5, 2, 4)
    cases = [
        (dict(gain=np.zeros((5, 2, 4)), state_cost=np.eye(4)), "state_cost", "not both"),
        (dict(control_cost=np.eye(2)), "state_cost", "needs state_cost"),
        (dict(state_cost=np.eye(4)), "control_cost", "needs control_cost"),
        (dict(gain=np.zeros((5, 4, 2))), "gain", "(T, 2, 4)"),
        (dict(state_cost=np.eye(4), control_cost=np.zeros((2, 2))), "control_cost", "definite"),
        (
            dict(state_cost=np.eye(4), control_cost=np.eye(2), update_every=0),
            "update_every",
            ">= 1",
        ),
    ]
    for kwargs, field, words in cases:
        with pytest.raises(InvalidInputError) as exc:
            feedback_of(4, 2, **kwargs)
        assert exc.value.loc == (field,) and words in exc.value.message, kwargs
    with pytest.raises(InvalidInputError) as exc:
        feedback_of(4, 2, gain=np.zeros((6, 2, 4))).gains(model, unc, controls)
    assert exc.value.loc == ("gain",) and "(5, 2, 4)" in exc.value.message


def test_the_cost_model_counts_the_filter_of_every_sample():
    """Closed loop adds N (T+1) (2 + k + k^2 / 12) filter units (k measurement
    components); with eight landmarks they dominate a plain Monte Carlo run."""
    common = dict(steps=50, state_dim=3, samples=1000, obstacles=[Circle(0.3)], grids=[])
    open_loop = work_estimate(Circle(0.2), **common)
    closed = work_estimate(Circle(0.2), **common, filter_size=16)
    assert open_loop.terms["filter_states"] == 0.0
    assert closed.terms["filter_states"] == 1000 * 51 * (2 + 16 + 16**2 / 12)
    assert closed.dominant() == "filter_states"
    assert closed.terms["response_numbers"] == open_loop.terms["response_numbers"] + 51 * 10


def test_closed_loop_monte_carlo_streams():
    """Open and closed loop with one seed share initial states (common random numbers);
    each sensor's measurement noise has its own stream keyed by its id, so renaming a
    sensor changes the closed-loop samples and re-running does not."""
    model, unc, controls, sensor, _ = _unicycle_case(20)
    feedback = feedback_of(3, 2, state_cost=np.diag([5.0, 5.0, 1.0]), control_cost=np.eye(2))
    beacons = risk.Sensor("b1", RangeBearingSensor(sensor.landmarks, sensor.landmark_noise))
    options = risk.MonteCarloOptions(600, 3, return_samples=600)
    open_loop = risk.assess(risk.Robot(model, unc, Circle(0.2)), controls, monte_carlo=options)
    robot = risk.Robot(model, unc, Circle(0.2), feedback)
    closed = risk.assess(robot, controls, sensors=[beacons], monte_carlo=options)
    again = risk.assess(robot, controls, sensors=[beacons], monte_carlo=options)
    renamed = risk.Sensor("b2", beacons.sensor)
    other = risk.assess(robot, controls, sensors=[renamed], monte_carlo=options)
    kept = [r.monte_carlo.trajectories for r in (open_loop, closed, again, other)]
    np.testing.assert_array_equal(kept[0][:, :2], kept[1][:, :2])  # no update before t = 1
    assert not np.array_equal(kept[0][:, -1], kept[1][:, -1])
    np.testing.assert_array_equal(kept[1], kept[2])
    np.testing.assert_array_equal(kept[3][:, 1], kept[1][:, 1])
    assert not np.array_equal(kept[3][:, -1], kept[1][:, -1])
    # The sampled closed loop is the one simulate_closed_loop gives for the same normals.
    draws = StreamDraws(Streams(3), 0, 600, 20)
    direct = simulate_feedback(
        model,
        unc,
        controls,
        feedback.gains(model, unc, controls),
        draws,
        risk.measurement_models(robot, [beacons]),
        ["b1"],
    )
    np.testing.assert_array_equal(direct.states, kept[1])
    assert closed.closed_loop is not None and open_loop.closed_loop is None


# --------------------------------------------------------------------------- lag covariance


def test_closed_loop_lag_covariance_matches_sampled_trajectories():
    """Cov(x_{t+1}, x_t) of the linear loop (exact there) within 4 SE of the sample
    cross-covariance of simulated closed-loop trajectories, and passed on by belief()."""
    model, unc, controls = _linear_case(12)
    gains = lqr_gains(model, unc, controls, np.diag([4.0, 4.0, 0.5, 0.5]), 0.2 * np.eye(2))
    sensor = LinearMeasurement(C_POS, R_POS)
    exact = closed_loop_belief(model, unc, controls, gains, (sensor,), 2)
    assert exact.lag_cov is not None and exact.lag_cov.shape == (12, 4, 4)
    assert exact.belief().lag_cov is exact.lag_cov
    count = 20_000
    normals = _normals(np.random.default_rng(12), count, 12, 4, 2, 0, [2])
    x = simulate_closed_loop(model, unc, controls, gains, normals, (sensor,), 2).states
    d = x - x.mean(axis=0)
    lag = np.einsum("nti,ntj->tij", d[:, 1:], d[:, :-1]) / (count - 1)
    var = np.diagonal(exact.cov, axis1=1, axis2=2)
    se = np.sqrt(var[1:, :, None] * var[:-1, None, :] + exact.lag_cov**2) / np.sqrt(count - 1)
    assert_within_se(lag, exact.lag_cov, se + 1e-10)
    # Not the trivial answer: consecutive states are strongly correlated.
    assert np.all(np.diagonal(exact.lag_cov, axis1=1, axis2=2)[:, :2] > 0.3 * var[:-1, :2])
