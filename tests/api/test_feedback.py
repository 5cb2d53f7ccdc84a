"""robot.feedback over HTTP: the closed-loop belief, its Monte Carlo, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from occrisk import wire
from occrisk_service.engine.feedback import (
    RangeBearingMeasurement,
    closed_loop_belief,
    lqr_gains,
)
from occrisk_service.service import convert

from .conftest import lab_request

LQR = {
    "gain": "lqr",
    "state_cost": [[2, 0, 0], [0, 2, 0], [0, 0, 1]],
    "control_cost": [[1, 0], [0, 1]],
}


def _closed_loop_body(samples: int = 2000) -> dict:
    body = lab_request()
    body["robot"]["feedback"] = dict(LQR)
    body["sensors"][0]["landmarks"] = [[1.0, 1.5], [2.5, -1.0]]
    body["monte_carlo"] = {"samples": samples, "seed": 7}
    return body


def test_closed_loop_risk_response(client):
    body = _closed_loop_body()
    r = client.post("/v1/risk", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    steps = len(body["controls"])
    belief = out["belief"]
    assert belief["method"] == "linearized"
    assert np.shape(belief["estimator_cov"]) == (steps + 1, 3, 3)
    assert len(belief["feedback_spectral_radius"]) == steps
    assert max(belief["feedback_spectral_radius"]) <= 1 + 1e-9
    # The wire belief is the engine's LQG-MP belief of the converted request.
    robot = convert.robot_of(convert_wire(body))
    controls = np.asarray(body["controls"], float)
    sensor = body["sensors"][0]
    expected = closed_loop_belief(
        robot.model,
        robot.uncertainty,
        controls,
        lqr_gains(robot.model, robot.uncertainty, controls, np.diag([2.0, 2, 1]), np.eye(2)),
        (
            RangeBearingMeasurement(
                np.asarray(sensor["landmarks"], float), np.asarray(sensor["noise"], float), 2
            ),
        ),
    )
    np.testing.assert_allclose(belief["cov"], expected.cov, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(belief["estimator_cov"], expected.estimator_cov, rtol=1e-12)
    # The Monte Carlo samples the closed loop: its covariance is the closed-loop one (to
    # linearization and sampling error), well below the open loop's at the end.
    mc = np.asarray(belief["monte_carlo"]["cov"])
    open_body = lab_request()
    open_body["monte_carlo"] = body["monte_carlo"]
    open_out = client.post("/v1/risk", json=open_body).json()
    assert open_out["belief"]["estimator_cov"] is None
    assert np.trace(mc[-1][:2, :2]) < np.trace(np.asarray(open_out["belief"]["cov"][-1])[:2, :2])
    assert abs(np.trace(mc[-1]) - np.trace(expected.cov[-1])) < 0.2 * np.trace(expected.cov[-1])


def convert_wire(body: dict) -> wire.Robot:
    return wire.RiskRequest.model_validate(body).robot


def test_propagate_with_feedback(client):
    body = _closed_loop_body()
    for key in ("obstacles", "grids", "monte_carlo"):
        body.pop(key)
    r = client.post("/v1/propagate", json=body)
    assert r.status_code == 200, r.text
    assert np.shape(r.json()["belief"]["estimator_cov"]) == (21, 3, 3)


def test_given_gains_and_update_every(client):
    body = _closed_loop_body(500)
    steps = len(body["controls"])
    gain = [[[0, 0, 0], [0, -1.0, -0.5]]] * steps
    body["robot"]["feedback"] = {"gain": gain, "update_every": 4}
    r = client.post("/v1/risk", json=body)
    assert r.status_code == 200, r.text
    est = np.asarray(r.json()["belief"]["estimator_cov"])
    # Updates only at t = 4, 8, ...: the filter's variance grows in between.
    assert np.trace(est[3]) > np.trace(est[2]) > np.trace(est[1])
    assert np.trace(est[4]) < np.trace(est[3])


def test_a_destabilising_gain_is_reported_in_the_response(client):
    body = _closed_loop_body(500)
    steps = len(body["controls"])
    body["robot"]["feedback"] = {"gain": [[[0, 0, 0], [0, 3.0, 0]]] * steps}
    r = client.post("/v1/risk", json=body)
    assert r.status_code == 200, r.text
    assert max(r.json()["belief"]["feedback_spectral_radius"]) > 1
    codes = [(w["code"], w["loc"]) for w in r.json()["warnings"]]
    assert ("feedback_unstable", ["body", "robot", "feedback"]) in codes


@pytest.mark.parametrize(
    ("sensor", "measured"),
    [
        ({}, True),
        ({"max_range": 0.5}, False),  # both landmarks are more than 0.5 m from the path
        ({"field_of_view": 0.2}, False),  # and outside a 0.2 rad cone about the heading
    ],
)
def test_sensor_limits_decide_what_the_loop_measures(client, sensor, measured):
    body = _closed_loop_body(300)
    body["sensors"][0].update(sensor)
    r = client.post("/v1/propagate", json={k: body[k] for k in ("robot", "controls", "sensors")})
    assert r.status_code == 200, r.text
    codes = [w["code"] for w in r.json()["warnings"]]
    assert ("feedback_without_measurements" in codes) is not measured


@pytest.mark.parametrize(
    ("field", "value"), [("max_range", 0), ("max_range", -1.0), ("field_of_view", 7.0)]
)
def test_bad_sensor_limits_are_422(client, field, value):
    body = _closed_loop_body(300)
    body["sensors"][0][field] = value
    r = client.post("/v1/risk", json=body)
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "sensors", 0, field]


@pytest.mark.parametrize(
    ("feedback", "loc"),
    [
        ({**LQR, "control_cost": [[1, 0], [0, 0]]}, ["control_cost"]),
        ({**LQR, "control_cost": [[1, 0], [0, -1]]}, ["control_cost"]),
        ({**LQR, "state_cost": [[1, 0, 0], [0, -1, 0], [0, 0, 1]]}, ["state_cost"]),
        ({**LQR, "state_cost": [[1, 0], [0, 1]]}, ["state_cost"]),
        ({**LQR, "terminal_cost": [[1, 2, 0], [0, 1, 0], [0, 0, 1]]}, ["terminal_cost"]),
        ({"gain": "lqr", "control_cost": [[1, 0], [0, 1]]}, ["state_cost"]),
        ({"gain": "lqr", "state_cost": LQR["state_cost"]}, ["control_cost"]),
        ({"gain": "pid"}, ["gain"]),
        ({"gain": [[[0, 0, 0], [0, 0, 0]]] * 3}, ["gain"]),
        ({"gain": [[[0, 0], [0, 0]]] * 20}, ["gain", 0]),
        ({"gain": [[[0, 0, 0], [0, 0, 0]]] * 20, "state_cost": LQR["state_cost"]}, ["state_cost"]),
        ({**LQR, "update_every": 0}, ["update_every"]),
        ({**LQR, "extra": 1}, ["extra"]),
    ],
)
def test_bad_feedback_is_422_naming_the_field(client, feedback, loc):
    body = _closed_loop_body(100)
    body["robot"]["feedback"] = feedback
    r = client.post("/v1/risk", json=body)
    assert r.status_code == 422, r.text
    locs = [item["loc"] for item in r.json()["detail"]]
    want = ["body", "robot", "feedback", *loc]
    assert any(item[: len(want)] == want for item in locs), locs


def test_batch_candidates_with_feedback_match_singles(client):
    """Each candidate gets the gains of its own plan; results equal single requests."""
    body = _closed_loop_body(300)
    plans = [[[1.0, w]] * 20 for w in (0.0, 0.2)]
    batch = {
        "world": {"obstacles": body["obstacles"], "grids": body["grids"]},
        "robot": body["robot"],
        "sensors": body["sensors"],
        "candidates": [{"id": f"c{k}", "controls": c} for k, c in enumerate(plans)],
        "monte_carlo": body["monte_carlo"],
    }
    r = client.post("/v1/risk/batch", json=batch)
    assert r.status_code == 200, r.text
    for got, controls in zip(r.json()["results"], plans, strict=True):
        single = client.post("/v1/risk", json={**body, "controls": controls}).json()
        assert got["belief"] == single["belief"]
        assert got["trajectory"] == single["trajectory"]


def test_an_overflowing_gain_is_422_naming_the_feedback(client):
    body = _closed_loop_body(100)
    body["robot"]["feedback"] = {"gain": [[[1e10, 0, 0], [0, 1e10, 0]]] * 20}
    r = client.post("/v1/risk", json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"][0]
    assert detail["loc"] == ["body", "robot", "feedback"] and "spectral radius" in detail["msg"]
