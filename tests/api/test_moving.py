"""Moving obstacles over HTTP: ``obstacles[k].motion`` accepted, reported per state, and
every bad motion a 422 naming its field."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from occrisk import wire

from .conftest import lab_request

T = 20  # the lab request's controls
DT = 0.1


def _moving(body: dict, **motion) -> dict:
    body["obstacles"][0]["motion"] = {
        "type": "constant_velocity",
        "velocity": {"mean": [0.0, -0.5], "cov": [[0.01, 0], [0, 0.04]]},
        **motion,
    }
    return body


def _track(length: int = T + 1) -> dict:
    return {
        "type": "track",
        "mean": [[1.5, 0.6 - 0.05 * t] for t in range(length)],
        "cov": [[[0.01 + 0.001 * t, 0], [0, 0.01]] for t in range(length)],
    }


def _post(client, body: dict) -> tuple[int, dict]:
    response = client.post("/v1/risk", json=body)
    return response.status_code, response.json()


def test_a_constant_velocity_obstacle_is_reported_per_state(client):
    body = _moving(
        lab_request(),
        position_velocity_cov=[[0.001, 0], [0, 0.002]],
        process_noise=[[1e-4, 0], [0, 1e-4]],
    )
    status, out = _post(client, body)
    assert status == 200, out
    rel = out["obstacles"][0]["relative"]
    belief = out["belief"]
    t = DT * np.arange(T + 1)
    # E[c_t] = c_0 + t dt v, Cov(c_t) = Sc + t dt (P + P^T) + t^2 dt^2 Sv + t Q.
    centre = np.array([1.5, 0.6]) + t[:, None] * np.array([0.0, -0.5])
    np.testing.assert_allclose(
        np.array(rel["mean"]), np.array(belief["mean"])[:, :2] - centre, atol=1e-12
    )
    steps = np.arange(T + 1)[:, None, None]
    cov_c = (
        np.diag([0.01, 0.01])
        + t[:, None, None] * np.diag([0.002, 0.004])
        + t[:, None, None] ** 2 * np.diag([0.01, 0.04])
        + steps * np.diag([1e-4, 1e-4])
    )
    np.testing.assert_allclose(
        np.array(rel["cov"]), np.array(belief["cov"])[:, :2, :2] + cov_c, atol=1e-12
    )
    p = out["obstacles"][0]["p_collision"]
    assert "the obstacle moves" in p["analytic_method"]
    static = _post(client, lab_request())[1]["obstacles"][0]["p_collision"]
    assert p["analytic"] != static["analytic"]


def test_a_track_may_omit_mean_and_cov(client):
    body = lab_request()
    spelled = copy.deepcopy(body)
    del body["obstacles"][0]["mean"], body["obstacles"][0]["cov"]
    body["obstacles"][0]["motion"] = _track()
    spelled["obstacles"][0]["motion"] = _track()
    spelled["obstacles"][0]["cov"] = _track()["cov"][0]
    status, out = _post(client, body)
    assert status == 200, out
    assert _post(client, spelled)[1] == out
    rel = np.array(out["obstacles"][0]["relative"]["mean"])
    np.testing.assert_allclose(
        rel, np.array(out["belief"]["mean"])[:, :2] - np.array(_track()["mean"]), atol=1e-12
    )
    # The wire model fills the omitted fields from the track's first entry.
    parsed = wire.RiskRequest.model_validate(body).obstacles[0]
    assert parsed.mean == [1.5, 0.6] and parsed.cov == [[0.01, 0], [0, 0.01]]


def test_heading_along_the_velocity_turns_the_shape(client):
    body = lab_request()
    body["robot"]["shape"] = {"type": "rectangle", "length": 0.4, "width": 0.3}
    body["obstacles"][0]["shape"] = {"type": "rectangle", "length": 1.2, "width": 0.1}
    fixed = _post(client, _moving(copy.deepcopy(body)))[1]
    turned = _post(client, _moving(copy.deepcopy(body), heading="velocity"))[1]
    # A rectangle turned by -pi/2 (along the velocity (0, -0.5)) equals one given that yaw.
    body["obstacles"][0]["shape"]["yaw"] = -np.pi / 2
    given = _post(client, _moving(body))[1]
    key = "obstacles"
    assert turned[key][0]["p_collision"]["analytic"] != fixed[key][0]["p_collision"]["analytic"]
    np.testing.assert_allclose(
        turned[key][0]["p_collision"]["analytic"],
        given[key][0]["p_collision"]["analytic"],
        rtol=1e-12,
        atol=1e-15,
    )


NOT_PSD = [[0.01, 0], [0, -0.01]]
OBSTACLE = ("body", "obstacles", 0)
MOTION = (*OBSTACLE, "motion")


def _track_cov_at(index: int, value: list) -> dict:
    cov = _track()["cov"]
    cov[index] = value
    return {**_track(), "cov": cov}


def _cv(**fields) -> dict:
    return {"type": "constant_velocity", "velocity": {"mean": [0, 1]}, **fields}


@pytest.mark.parametrize(
    ("motion", "loc", "message"),
    [
        (_track(T), (*MOTION, "mean"), f"T+1 = {T + 1} entries"),
        (_track(T + 2), (*MOTION, "mean"), f"T+1 = {T + 1} entries"),
        (_track_cov_at(5, NOT_PSD), (*MOTION, "cov"), "entry 5"),
        (_track_cov_at(3, [[1.0, 0.0]]), (*MOTION, "cov", 3), "shape"),
        ({**_track(), "correlation": "sometimes"}, (*MOTION, "correlation"), ""),
        (_cv(velocity={"mean": [0, 1], "cov": NOT_PSD}), (*MOTION, "velocity", "cov"), "semi"),
        (_cv(velocity={"mean": [0, 1], "cov": [[1.0]]}), (*MOTION, "velocity", "cov"), "shape"),
        (_cv(process_noise=NOT_PSD), (*MOTION, "process_noise"), "semi-definite"),
        (
            # Each block PSD, the joint [[Sc, P], [P^T, Sv]] not.
            _cv(
                velocity={"mean": [0, 1], "cov": [[0.01, 0], [0, 0.01]]},
                position_velocity_cov=[[0.05, 0], [0, 0]],
            ),
            (*MOTION, "position_velocity_cov"),
            "joint covariance",
        ),
        (_cv(velocity={"mean": [0, 0]}, heading="velocity"), (*MOTION, "heading"), "non-zero"),
        (_cv(velocity={"mean": [0]}), (*MOTION, "velocity", "mean"), ""),
        ({"type": "teleport"}, MOTION, ""),
    ],
    ids=[
        "track too short",
        "track too long",
        "track cov not PSD",
        "track cov wrong shape",
        "unknown correlation",
        "velocity cov not PSD",
        "velocity cov wrong shape",
        "process noise not PSD",
        "joint not PSD",
        "heading without velocity",
        "velocity mean wrong length",
        "unknown type",
    ],
)
def test_bad_motion_is_422_naming_the_field(client, motion, loc, message):
    body = lab_request()
    body["obstacles"][0]["shape"] = {"type": "rectangle", "length": 0.5, "width": 0.3}
    body["obstacles"][0]["motion"] = motion
    status, out = _post(client, body)
    assert status == 422, out
    items = [item for item in out["detail"] if tuple(item["loc"][: len(loc)]) == loc]
    assert items, out["detail"]
    assert all(item["msg"] for item in out["detail"])
    assert any(message in item["msg"] for item in items), items


def test_a_missing_or_contradicting_centre_is_422_naming_it(client):
    body = lab_request()
    del body["obstacles"][0]["mean"]
    status, out = _post(client, body)
    assert status == 422 and out["detail"][0]["loc"] == [*OBSTACLE, "mean"], out
    body = lab_request()
    body["obstacles"][0]["motion"] = _track()
    body["obstacles"][0]["mean"] = [1.0, 0.0]  # the track starts at (1.5, 0.6)
    status, out = _post(client, body)
    assert status == 422 and out["detail"][0]["loc"] == [*OBSTACLE, "mean"], out
    assert "first entry" in out["detail"][0]["msg"]
    body["obstacles"][0]["mean"] = [1.5, 0.6]
    body["obstacles"][0]["cov"] = [[0.02, 0], [0, 0.01]]
    status, out = _post(client, body)
    assert status == 422 and out["detail"][0]["loc"] == [*OBSTACLE, "cov"], out


def test_a_stored_track_is_checked_against_each_candidate(client):
    body = lab_request()
    body["obstacles"][0]["motion"] = _track()
    stored = client.post("/v1/worlds", json={"obstacles": body["obstacles"], "grids": []})
    assert stored.status_code == 200
    batch = {
        "world": {"ref": stored.json()["ref"]},
        "robot": body["robot"],
        "candidates": [
            {"id": "fits", "controls": body["controls"]},
            {"id": "short", "controls": body["controls"][:-1]},
        ],
    }
    response = client.post("/v1/risk/batch", json=batch)
    assert response.status_code == 422, response.json()
    item = response.json()["detail"][0]
    assert item["loc"][-4:] == ["obstacles", 0, "motion", "mean"], item
    assert f"T+1 = {T} entries" in item["msg"]
    batch["candidates"] = batch["candidates"][:1]
    assert client.post("/v1/risk/batch", json=batch).status_code == 200
