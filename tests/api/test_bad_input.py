"""Every class of bad input gets a 4xx naming the field, never a 500."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from occrisk_service.engine import risk
from occrisk_service.service import convert

from .conftest import client_with


def set_path(body: dict, path: tuple, value) -> None:
    target = body
    for key in path[:-1]:
        target = target[key]
    if isinstance(target, list) and path[-1] == len(target):
        target.append(value)
    else:
        target[path[-1]] = value


def delete_path(body: dict, path: tuple) -> None:
    target = body
    for key in path[:-1]:
        target = target[key]
    del target[path[-1]]


NAN = float("nan")
CASES: list[tuple[str, tuple, object, tuple]] = [
    # (case id, path to change, new value, expected loc)
    (
        "asymmetric cov",
        ("robot", "belief", "cov"),
        [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]],
        ("body", "robot", "belief", "cov"),
    ),
    (
        "non-PSD cov",
        ("robot", "process_noise"),
        [[1, 0, 0], [0, -1, 0], [0, 0, 1]],
        ("body", "robot", "process_noise"),
    ),
    (
        "non-PSD big scale",
        ("obstacles", 0, "cov"),
        [[1e8, 2e8], [2e8, 1e8]],
        ("body", "obstacles", 0, "cov"),
    ),
    (
        "cov wrong size",
        ("robot", "belief", "cov"),
        [[1, 0], [0, 1]],
        ("body", "robot", "belief", "cov"),
    ),
    ("ragged cov", ("robot", "control_noise"), [[1, 0], [0]], ("body", "robot", "control_noise")),
    ("mean wrong length", ("robot", "belief", "mean"), [0, 0], ("body", "robot", "belief", "mean")),
    (
        "NaN in mean",
        ("robot", "belief", "mean"),
        [0, NAN, 0],
        ("body", "robot", "belief", "mean", 1),
    ),
    ("Infinity in controls", ("controls", 3), [float("inf"), 0.2], ("body", "controls", 3, 0)),
    (
        "zero radius",
        ("robot", "shape", "radius"),
        0,
        ("body", "robot", "shape", "radius"),
    ),
    (
        "negative radius",
        ("obstacles", 0, "shape", "radius"),
        -0.3,
        ("body", "obstacles", 0, "shape", "radius"),
    ),
    ("zero dt", ("robot", "motion", "dt"), 0.0, ("body", "robot", "motion", "dt")),
    ("zero resolution", ("grids", 0, "resolution"), 0, ("body", "grids", 0, "resolution")),
    (
        "probability above 1",
        ("grids", 0, "probabilities", 5),
        1.5,
        ("body", "grids", 0, "probabilities", 5),
    ),
    ("grid length", ("grids", 0, "width"), 21, ("body", "grids", 0, "probabilities")),
    (
        "unknown model",
        ("robot", "motion", "model"),
        "hovercraft",
        ("body", "robot", "motion", "model"),
    ),
    (
        "unknown shape",
        ("robot", "shape"),
        {"type": "blob", "radius": 1},
        ("body", "robot", "shape"),
    ),
    ("unknown sensor", ("sensors", 0, "type"), "lidar", ("body", "sensors", 0, "type")),
    (
        "unknown parameter",
        ("robot", "parameters", "names"),
        ["wheelbase"],
        ("body", "robot", "parameters", "names", 0),
    ),
    ("controls wrong width", ("controls", 2), [1.0, 0.2, 0.0], ("body", "controls")),
    (
        "self-intersecting polygon",
        ("robot", "shape"),
        {"type": "polygon", "vertices": [[0, 0], [2, 2], [2, 0], [0, 2]]},
        ("body", "robot", "shape", "vertices"),
    ),
    (
        "polygon with too many vertices",
        ("robot", "shape"),
        {"type": "polygon", "vertices": [[np.cos(a), np.sin(a)] for a in np.linspace(0, 6, 65)]},
        ("body", "robot", "shape", "vertices"),
    ),
    (
        "landmark on the robot",
        ("sensors", 0, "landmarks"),
        [[0, 0]],
        ("body", "sensors", 0, "landmarks"),
    ),
    (
        "nominal and uncertain parameter disagree",
        ("robot", "motion", "parameters"),
        {"velocity_scale": 2.0},
        ("body", "robot", "motion", "parameters", "velocity_scale"),
    ),
    (
        "bicycle without wheelbase",
        ("robot", "motion"),
        {"model": "bicycle", "dt": 0.1, "parameters": {}},
        ("body", "robot", "motion", "parameters"),
    ),
    ("negative samples", ("monte_carlo", "samples"), -5, ("body", "monte_carlo", "samples")),
    ("boolean samples", ("monte_carlo", "samples"), True, ("body", "monte_carlo", "samples")),
    (
        "unknown estimator",
        ("monte_carlo", "estimators"),
        ["plain", "magic"],
        ("body", "monte_carlo", "estimators", 1),
    ),
    (
        "repeated estimator",
        ("monte_carlo", "estimators"),
        ["plain", "plain"],
        ("body", "monte_carlo", "estimators"),
    ),
    ("no estimator", ("monte_carlo", "estimators"), [], ("body", "monte_carlo", "estimators")),
    (
        "too few samples for conditional_qmc",
        ("monte_carlo",),
        {"samples": 2, "estimators": ["conditional_qmc"]},
        ("body", "monte_carlo", "samples"),
    ),
    (
        "radius below a nanometre",
        ("robot", "shape", "radius"),
        1e-12,
        ("body", "robot", "shape", "radius"),
    ),
    (
        "duplicate obstacle id",
        ("obstacles", 1),
        {"id": "o1", "shape": {"type": "circle", "radius": 0.1}, "mean": [3, 3]},
        ("body", "obstacles", 1, "id"),
    ),
    (
        "unknown field",
        ("robot", "shape", "colour"),
        "red",
        ("body", "robot", "shape", "colour"),
    ),
]


def _post(client, body) -> tuple[int, dict]:
    # allow_nan: send NaN/Infinity literals the way a careless client would.
    raw = json.dumps(body, allow_nan=True)
    response = client.post("/v1/risk", content=raw, headers={"content-type": "application/json"})
    return response.status_code, response.json()


@pytest.mark.parametrize(
    ("path", "value", "loc"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_input_is_422_naming_the_field(client, request_body, path, value, loc):
    if path == ("robot", "motion"):
        request_body["robot"]["parameters"] = None  # its velocity_scale is a unicycle's
    set_path(request_body, path, value)
    status, body = _post(client, request_body)
    assert status == 422, body
    locs = [tuple(item["loc"]) for item in body["detail"]]
    assert any(item[: len(loc)] == loc for item in locs), locs
    assert all(item["msg"] for item in body["detail"])


BICYCLE = {"model": "bicycle", "dt": 0.1, "parameters": {}}


@pytest.mark.parametrize(
    ("wheelbase_cov", "control_noise", "steering", "loc"),
    [
        ([[0.01]], None, 0.1, ["body", "robot", "parameters", "cov"]),  # sd 0.1 of mean 0.5
        ([[1e-4]], None, 1.6, ["body", "controls", 0, 1]),
        ([[1e-4]], [[0.0, 0.0], [0.0, 0.04]], 1.0, ["body", "controls", 0, 1]),  # 1 + 6 * 0.2
    ],
)
def test_bicycle_samples_must_stay_physical(
    client, request_body, wheelbase_cov, control_noise, steering, loc
):
    robot = request_body["robot"]
    robot["motion"] = BICYCLE
    robot["parameters"] = {"names": ["wheelbase"], "mean": [0.5], "cov": wheelbase_cov}
    robot["control_noise"] = control_noise
    request_body["controls"] = [[1.0, steering]] * 5
    status, body = _post(client, request_body)
    assert status == 422, body
    assert body["detail"][0]["loc"] == loc


def test_an_uncertain_parameter_mean_is_named_where_it_was_given(client, request_body):
    request_body["robot"]["motion"] = BICYCLE
    request_body["robot"]["parameters"] = {"names": ["wheelbase"], "mean": [-1.0], "cov": [[0]]}
    status, body = _post(client, request_body)
    assert status == 422
    assert body["detail"][0]["loc"] == ["body", "robot", "parameters", "mean", 0]


def test_rank_deficient_and_tiny_scale_covariances_are_fine(client, request_body):
    request_body["robot"]["belief"]["cov"] = [[1e-8, 1e-8, 0], [1e-8, 1e-8, 0], [0, 0, 0]]
    request_body["obstacles"][0]["cov"] = [[1e8, 0], [0, 1e-8]]
    status, body = _post(client, request_body)
    assert status == 200, body


def test_malformed_json_is_422(client):
    response = client.post(
        "/v1/risk", content=b"{not json", headers={"content-type": "application/json"}
    )
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"][0] == "body"


def test_missing_field_is_422(client, request_body):
    delete_path(request_body, ("robot", "belief"))
    status, body = _post(client, request_body)
    assert status == 422
    assert ["body", "robot", "belief"] in [item["loc"] for item in body["detail"]]


LIMITS = {
    "max_state_dim": 2,
    "max_samples": 1000,
    "max_steps": 10,
    "max_grid_cells": 100,
    "max_objects": 1,
    "max_landmarks": 0,
}


@pytest.mark.parametrize(("limit", "maximum"), LIMITS.items(), ids=list(LIMITS))
def test_over_limit_is_413_before_any_heavy_work(request_body, monkeypatch, limit, maximum):
    def refuse(*args, **kwargs):
        raise AssertionError("the engine ran although the request is over a limit")

    for name in ("assess", "predict"):
        monkeypatch.setattr(risk, name, refuse)
    monkeypatch.setattr(convert, "robot_of", refuse)
    client = client_with(**{limit: maximum})
    request_body["monte_carlo"]["samples"] = 5000
    status, body = _post(client, request_body)
    assert status == 413, body
    assert body["detail"][0]["loc"] == ["body", limit]
    assert limit in body["detail"][0]["msg"]


def test_convex_polygon_pairs_need_no_fcl(request_body, monkeypatch):
    from occrisk_service.engine import fcl_adapter

    def refuse(*args, **kwargs):
        raise AssertionError("FCL ran although the exact vectorized tests settle convex pairs")

    monkeypatch.setattr(fcl_adapter, "collide_posed", refuse)
    request_body["obstacles"][0]["shape"] = {"type": "rectangle", "length": 0.6, "width": 0.4}
    request_body["robot"]["shape"] = {"type": "rectangle", "length": 0.4, "width": 0.3}
    status, body = _post(client_with(), request_body)
    assert status == 200, body
    assert body["monte_carlo"]["fcl_queries"] == 0


@pytest.mark.parametrize(
    ("change", "term"),
    [
        ({"radius": 5.0}, "grid_cell_tests"),  # a big footprint on a 0.2 m grid
        ({"samples": 100_000}, "sample_states"),
    ],
)
def test_work_over_the_cost_model_is_413_before_the_engine_runs(
    request_body, monkeypatch, change, term
):
    def refuse(*args, **kwargs):
        raise AssertionError("the engine ran although the request is over a limit")

    monkeypatch.setattr(risk, "assess", refuse)
    if "radius" in change:
        request_body["robot"]["shape"]["radius"] = change["radius"]
    else:
        request_body["monte_carlo"]["samples"] = change["samples"]
        request_body["controls"] = request_body["controls"] * 50  # 1000 steps
        request_body["grids"] = []
    status, body = _post(client_with(max_work_seconds=1.0), request_body)
    assert status == 413, body
    item = body["detail"][0]
    assert item["loc"] == ["body", "max_work_seconds"]
    assert f"dominant term {term}" in item["msg"], item["msg"]


def test_body_over_size_limit_is_413():
    client = client_with(max_body_bytes=1000)
    response = client.post("/v1/risk", content=b"[" + b"0," * 2000 + b"0]")
    assert response.status_code == 413
    assert "max_body_bytes" in response.json()["detail"][0]["msg"]


def test_error_bodies_are_valid_json_with_nan_input(client, request_body):
    request_body["obstacles"][0]["mean"] = [NAN, float("-inf")]
    raw = json.dumps(request_body, allow_nan=True)
    response = client.post("/v1/risk", content=raw, headers={"content-type": "application/json"})
    assert response.status_code == 422
    json.loads(response.text)  # strict JSON: no NaN literals echoed back
    assert "NaN" not in response.text and "Infinity" not in response.text


JSON = {"content-type": "application/json"}


@pytest.mark.parametrize(
    "raw",
    [
        b'{"robot": "\xff\xfe"}',  # not UTF-8
        b'{"controls": [[' + b"1" * 5000 + b"]]}",  # a 5000-digit literal
        b"[" * 100_000,  # nesting deeper than any parser allows
        b'{"controls": ' + b"[" * 100_000 + b"]" * 100_000 + b"}",
    ],
    ids=["bad-utf8", "huge-literal", "deep-nesting", "deep-in-controls"],
)
def test_unparseable_bodies_say_so_at_body(client, raw):
    response = client.post("/v1/risk", content=raw, headers=JSON)
    assert response.status_code == 400
    item = response.json()["detail"][0]
    assert item["loc"] == ["body"] and item["type"] == "json_invalid"
    assert not re.search(r"\d{21}", response.text)


@pytest.mark.parametrize("value", [True, "0.1", None])
def test_numbers_are_strict(client, request_body, value):
    request_body["robot"]["motion"]["dt"] = value
    status, body = _post(client, request_body)
    assert status == 422 and body["detail"][0]["loc"] == ["body", "robot", "motion", "dt"]


def test_many_bad_values_give_at_most_fifty_items(client, request_body):
    grid = request_body["grids"][0]
    grid.pop("probabilities")
    grid["occupancy"] = [255] * (grid["width"] * grid["height"])  # uint8 data: 255 = unknown
    status, body = _post(client, request_body)
    assert status == 422 and len(body["detail"]) == 50
    assert f"{grid['width'] * grid['height']} problems in all" in body["detail"][-1]["msg"]


@pytest.mark.parametrize("resolution", [1e-308, 1e-300, 1e-9])
def test_absurdly_fine_grids_are_413_with_short_numbers(client, request_body, resolution):
    request_body["grids"][0]["resolution"] = resolution
    status, body = _post(client, request_body)
    assert status == 413 and body["detail"][0]["loc"] == ["body", "max_work_seconds"]
    assert not re.search(r"\d{21}", body["detail"][0]["msg"])


@pytest.mark.parametrize("method", ["TRACE", "GET", "PUT", "DELETE"])
def test_a_wrong_method_is_405_with_allow(client, method):
    response = client.request(method, "/v1/risk")
    assert response.status_code == 405 and response.headers["allow"] == "POST"
    assert response.json()["detail"][0]["type"] == "http_error"


def test_the_schema_requires_what_the_server_requires(client):
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    for shape in ("Circle", "Rectangle", "Polygon"):
        assert "type" in schemas[shape]["required"], shape
