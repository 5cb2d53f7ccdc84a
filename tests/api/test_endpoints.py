"""The HTTP API end to end: shapes of the answers, labels, reproducibility."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from occrisk import wire


def test_risk_lab_request(client, request_body):
    response = client.post("/v1/risk", json=request_body)
    assert response.status_code == 200, response.text
    body = wire.RiskResponse.model_validate(response.json())
    steps = len(request_body["controls"]) + 1
    assert len(body.times) == steps and body.times[1] == 0.1
    assert np.asarray(body.belief.mean).shape == (steps, 3)
    assert np.asarray(body.belief.cov).shape == (steps, 3, 3)
    assert body.belief.method == "linearized"
    assert body.belief.monte_carlo is not None
    assert np.asarray(body.belief.monte_carlo.mean).shape == (steps, 3)
    (obstacle,) = body.obstacles
    assert obstacle.id == "o1"
    assert np.asarray(obstacle.relative.mean).shape == (steps, 2)
    p = obstacle.p_collision
    assert p.analytic_kind == "exact" and len(p.analytic) == steps
    assert p.monte_carlo is not None and p.monte_carlo_ci95 is not None
    assert all(
        lo <= mc <= hi for mc, (lo, hi) in zip(p.monte_carlo, p.monte_carlo_ci95, strict=True)
    )
    (grid,) = body.grids
    assert grid.p_collision.analytic_kind == "estimate"
    (measurement,) = body.measurements
    assert (measurement.sensor, measurement.landmark) == ("s1", 0)
    assert np.asarray(measurement.cov).shape == (steps, 2, 2)
    t = body.trajectory.p_collision
    assert t.lower_bound is not None and t.monte_carlo is not None
    assert t.lower_bound <= t.upper_bound
    assert (
        t.monte_carlo_ci95 is not None
        and t.monte_carlo_ci95[0] <= t.monte_carlo <= t.monte_carlo_ci95[1]
    )
    assert body.monte_carlo is not None and body.monte_carlo.seed == 42


def test_same_seed_same_numbers_and_seed_reported(client, request_body):
    first = client.post("/v1/risk", json=request_body).json()
    second = client.post("/v1/risk", json=request_body).json()
    assert first == second
    del request_body["monte_carlo"]["seed"]
    drawn = client.post("/v1/risk", json=request_body).json()
    assert isinstance(drawn["monte_carlo"]["seed"], int)
    request_body["monte_carlo"]["seed"] = drawn["monte_carlo"]["seed"]
    assert client.post("/v1/risk", json=request_body).json() == drawn


def test_analytic_only_without_monte_carlo(client, request_body):
    del request_body["monte_carlo"]
    body = client.post("/v1/risk", json=request_body).json()
    assert body["monte_carlo"] is None
    assert body["obstacles"][0]["p_collision"]["monte_carlo"] is None
    assert body["trajectory"]["p_collision"]["monte_carlo"] is None
    assert body["belief"]["monte_carlo"] is None


def test_ros_int8_grid(client, request_body):
    grid = request_body["grids"][0]
    probabilities = grid.pop("probabilities")
    grid["occupancy"] = [-1 if p == 0.9 else 0 for p in probabilities]
    grid["unknown_probability"] = 0.9
    via_ros = client.post("/v1/risk", json=request_body).json()
    grid.pop("occupancy")
    grid["probabilities"] = probabilities
    direct = client.post("/v1/risk", json=request_body).json()
    assert via_ros["grids"] == direct["grids"]


def test_propagate_endpoint_matches_risk_belief(client, request_body):
    risk = client.post("/v1/risk", json=request_body).json()
    body = {k: request_body[k] for k in ("robot", "controls", "sensors")}
    response = client.post("/v1/propagate", json=body)
    assert response.status_code == 200
    out = response.json()
    assert out["belief"]["mean"] == risk["belief"]["mean"]
    assert out["measurements"] == risk["measurements"]


def test_models_health_and_docs(client):
    models = client.get("/v1/models").json()
    by_name = {m["name"]: m for m in models["motion_models"]}
    assert set(by_name) == {"unicycle", "bicycle", "point", "linear"}
    assert by_name["unicycle"]["state"] == ["x", "y", "heading"]
    assert by_name["unicycle"]["parameters"] == {"velocity_scale": 1.0, "yaw_rate_scale": 1.0}
    assert by_name["bicycle"]["parameters"] == {"wheelbase": None}
    assert set(models["shapes"]) == {"circle", "rectangle", "polygon"}
    assert client.get("/healthz").json()["status"] == "ok"
    spec = client.get("/openapi.json").json()
    assert {"/v1/risk", "/v1/propagate", "/v1/models", "/healthz"} <= set(spec["paths"])
    assert client.get("/docs").status_code == 200


def test_every_model_and_shape_runs(client, request_body):
    request_body["robot"]["shape"] = {"type": "rectangle", "length": 0.5, "width": 0.3}
    request_body["obstacles"].append(
        {
            "id": "box",
            "shape": {"type": "rectangle", "length": 0.4, "width": 0.2, "yaw": 0.5},
            "mean": [1.0, 0.3],
            "cov": [[0.02, 0], [0, 0.01]],
        }
    )
    request_body["obstacles"].append(
        {
            "id": "tri",
            "shape": {"type": "polygon", "vertices": [[0, 0], [0.3, 0], [0, 0.3]]},
            "mean": [2.0, 0.2],
        }
    )
    # o1 is a circle, box and tri polygons; the robot is a rectangle.
    turning = ["upper_bound"] * 3
    fixed = ["upper_bound", "exact", "exact"]
    for motion, mean, cov, controls, params, expected in [
        (
            {"model": "bicycle", "dt": 0.1, "parameters": {"wheelbase": 0.5}},
            [0, 0, 0],
            np.zeros((3, 3)),
            [[1.0, 0.1]],
            {"names": ["wheelbase"], "mean": [0.5], "cov": [[1e-4]]},
            turning,
        ),
        ({"model": "point", "dt": 0.1}, [0, 0], np.zeros((2, 2)), [[1.0, 0.2]], None, fixed),
        (
            {"model": "linear", "dt": 0.1, "A": np.eye(4).tolist(), "B": np.eye(4)[:, :2].tolist()},
            [0, 0, 0, 0],
            0.01 * np.eye(4),
            [[0.1, 0.02]],
            None,
            fixed,
        ),
    ]:
        robot = request_body["robot"]
        robot["motion"] = motion
        robot["belief"] = {"mean": mean, "cov": cov.tolist()}
        robot["process_noise"] = (1e-4 * np.eye(len(mean))).tolist()
        robot["parameters"] = params
        request_body["controls"] = controls * 15
        response = client.post("/v1/risk", json=request_body)
        assert response.status_code == 200, (motion["model"], response.text)
        kinds = [o["p_collision"]["analytic_kind"] for o in response.json()["obstacles"]]
        assert kinds == expected, motion["model"]


def test_an_in_process_app_reports_monte_carlo_progress(request_body):
    from fastapi.testclient import TestClient

    from occrisk_service.api.app import create_app
    from occrisk_service.engine.risk import chunk_samples

    seen: list[float] = []
    client = TestClient(create_app(progress=seen.append))
    request_body["monte_carlo"]["samples"] = samples = 20_000
    assert client.post("/v1/risk", json=request_body).status_code == 200
    # One report per chunk of samples, the last at 1.
    size = chunk_samples(len(request_body["controls"]))
    expected = [min(samples, stop) / samples for stop in range(size, samples + size, size)]
    assert seen == pytest.approx(expected)
    assert len(seen) > 1


def _examples(client):
    spec = client.get("/openapi.json").json()
    for path, item in spec["paths"].items():
        body = item.get("post", {}).get("requestBody", {})
        for name, example in (
            body.get("content", {}).get("application/json", {}).get("examples", {}).items()
        ):
            yield path, name, example["value"]


def test_every_schema_example_answers_200(client):
    seen = 0
    for path, name, value in _examples(client):
        if "monte_carlo" in value:
            value = {**value, "monte_carlo": {"samples": 500, "seed": 1}}  # quick
        response = client.post(path, json=value)
        assert response.status_code == 200, (path, name, response.text[:300])
        seen += 1
    assert seen >= 5  # risk x2, batch, worlds, propagate


def test_the_repository_examples_are_the_schema_examples():
    from occrisk_service.api import examples

    for name in ("lesson_lab", "corridor"):
        path = Path(__file__).resolve().parents[2] / "examples" / f"{name}.json"
        assert json.loads(path.read_text()) == examples.scenario(name)
