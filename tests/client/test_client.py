"""Configuration, requests (dicts, wire models, numpy) and numpy results, with mock
transports; the sync and async clients side by side."""

from __future__ import annotations

import asyncio
import inspect
import json

import httpx
import numpy as np
import pytest

import occrisk
from occrisk import AsyncRiskClient, RiskClient, wire

from .conftest import Recorder

OK_HEALTH = httpx.Response(200, json={"status": "ok", "version": "0.1.0"})


def recorded(*answers, **options) -> tuple[RiskClient, Recorder]:
    recorder = Recorder(*answers)
    return RiskClient(transport=recorder.transport(), **options), recorder


# ------------------------------------------------------------------------ configuration


def test_base_url_defaults_to_localhost():
    client, recorder = recorded(OK_HEALTH)
    client.health()
    assert client.base_url == occrisk.DEFAULT_URL == "http://127.0.0.1:8000"
    assert str(recorder.requests[0].url) == "http://127.0.0.1:8000/healthz"


def test_base_url_from_the_environment(monkeypatch):
    monkeypatch.setenv("OCCRISK_URL", "http://planner-host:9001/")
    client, recorder = recorded(OK_HEALTH)
    client.health()
    assert str(recorder.requests[0].url) == "http://planner-host:9001/healthz"


def test_an_explicit_base_url_wins_and_keeps_its_path_prefix(monkeypatch):
    monkeypatch.setenv("OCCRISK_URL", "http://elsewhere:1")
    client, recorder = recorded(OK_HEALTH, base_url="https://gateway.example/occrisk/")
    client.health()
    assert str(recorder.requests[0].url) == "https://gateway.example/occrisk/healthz"


@pytest.mark.parametrize("url", ["ftp://host", "127.0.0.1:8000", "http://"])
def test_a_bad_base_url_is_refused_at_construction(url):
    with pytest.raises(ValueError, match="base_url must be an http"):
        RiskClient(base_url=url)


def test_a_bad_environment_url_names_the_variable(monkeypatch):
    monkeypatch.setenv("OCCRISK_URL", "localhost")
    with pytest.raises(ValueError, match="OCCRISK_URL"):
        RiskClient()


def test_headers_api_key_and_user_agent():
    client, recorder = recorded(OK_HEALTH, api_key="s3cret", headers={"x-robot": "r2"}, retries=0)
    client.health()
    headers = recorder.requests[0].headers
    assert headers["authorization"] == "Bearer s3cret"
    assert headers["x-robot"] == "r2"
    assert headers["accept"] == "application/json"
    assert headers["user-agent"].startswith(f"occrisk-python/{occrisk.__version__}")


def test_api_key_from_the_environment_and_none_by_default(monkeypatch):
    client, recorder = recorded(OK_HEALTH)
    client.health()
    assert "authorization" not in recorder.requests[0].headers
    monkeypatch.setenv("OCCRISK_API_KEY", "from-env")
    client, recorder = recorded(OK_HEALTH)
    client.health()
    assert recorder.requests[0].headers["authorization"] == "Bearer from-env"


def test_timeout_is_sent_with_every_request():
    client, recorder = recorded(OK_HEALTH, timeout=3.5)
    client.health()
    assert recorder.requests[0].extensions["timeout"] == httpx.Timeout(3.5).as_dict()
    default, recorder = recorded(OK_HEALTH)
    default.health()
    assert recorder.requests[0].extensions["timeout"]["connect"] == 5.0


def test_an_injected_http_client_is_used_and_not_closed():
    recorder = Recorder(OK_HEALTH)
    http = httpx.Client(transport=recorder.transport(), headers={"x-from": "http-client"})
    with RiskClient(http_client=http) as client:
        client.health()
    assert recorder.requests[0].headers["x-from"] == "http-client"
    assert not http.is_closed
    http.close()


def test_an_owned_http_client_is_closed_by_the_context_manager():
    with RiskClient(transport=Recorder(OK_HEALTH).transport()) as client:
        pass
    assert client._http.is_closed


def test_http_client_and_transport_are_exclusive():
    with pytest.raises(ValueError, match="not both"):
        RiskClient(http_client=httpx.Client(), transport=httpx.MockTransport(lambda r: OK_HEALTH))


def test_repr_shows_the_url():
    assert repr(RiskClient(base_url="http://h:1")) == "RiskClient(base_url='http://h:1')"


def test_sync_and_async_clients_have_the_same_interface():
    def public(cls):
        return {
            name: inspect.signature(getattr(cls, name))
            for name in dir(cls)
            if not name.startswith("_") and callable(getattr(cls, name))
        }

    sync, asynchronous = public(RiskClient), public(AsyncRiskClient)
    assert set(sync) - {"close"} == set(asynchronous) - {"aclose"}
    assert {"risk", "propagate", "models", "health"} <= set(sync)
    for name in ("risk", "propagate", "models", "health"):
        assert inspect.iscoroutinefunction(getattr(AsyncRiskClient, name))
        assert sync[name].parameters.keys() == asynchronous[name].parameters.keys()
    init_sync = inspect.signature(RiskClient.__init__).parameters
    init_async = inspect.signature(AsyncRiskClient.__init__).parameters
    assert init_sync.keys() == init_async.keys()
    assert all(p.kind is p.KEYWORD_ONLY for n, p in init_sync.items() if n != "self")


# ----------------------------------------------------------------------------- requests


def sent_json(recorder: Recorder) -> dict:
    request = recorder.requests[-1]
    assert request.headers["content-type"] == "application/json"
    return json.loads(request.content)


def test_a_dict_request_is_validated_and_sent(scenario, risk_body):
    client, recorder = recorded(httpx.Response(200, content=risk_body))
    client.risk(scenario)
    request = recorder.requests[0]
    assert (request.method, request.url.path) == ("POST", "/v1/risk")
    assert wire.RiskRequest.model_validate(sent_json(recorder)) == wire.RiskRequest(**scenario)


def test_numpy_arrays_and_scalars_anywhere(scenario, risk_body):
    client, recorder = recorded(httpx.Response(200, content=risk_body))
    arrays = dict(scenario)
    arrays["controls"] = np.tile([1.0, 0.2], (5, 1))
    arrays["robot"] = dict(scenario["robot"], belief={"mean": np.zeros(3), "cov": np.eye(3) * 1e-4})
    arrays["robot"]["process_noise"] = np.diag([1e-4, 1e-4, 3e-4])
    grid = dict(scenario["grids"][0], resolution=np.float32(0.2), width=np.int64(10))
    grid["probabilities"] = np.asarray(grid["probabilities"])
    arrays["grids"] = [grid]
    arrays["obstacles"] = [dict(scenario["obstacles"][0], mean=np.array([0.6, 0.3]))]
    arrays["sensors"] = (dict(scenario["sensors"][0], landmarks=np.array([[5, 0], [0, 5]])),)
    client.risk(arrays)
    body = sent_json(recorder)
    assert body["controls"] == [[1.0, 0.2]] * 5
    assert body["robot"]["belief"]["cov"][0] == [1e-4, 0.0, 0.0]
    assert body["grids"][0]["width"] == 10 and body["grids"][0]["resolution"] == pytest.approx(0.2)
    assert body["sensors"][0]["landmarks"] == [[5.0, 0.0], [0.0, 5.0]]


def test_ros_int8_occupancy_from_numpy(scenario, risk_body):
    client, recorder = recorded(httpx.Response(200, content=risk_body))
    grid = scenario["grids"][0]
    del grid["probabilities"]
    grid["occupancy"] = np.full(60, -1, dtype=np.int8)
    client.risk(scenario)
    assert sent_json(recorder)["grids"][0]["occupancy"] == [-1] * 60


def test_a_wire_model_request_is_sent_as_is(scenario, risk_body):
    client, recorder = recorded(httpx.Response(200, content=risk_body))
    request = wire.RiskRequest.model_validate(scenario)
    client.risk(request)
    assert wire.RiskRequest.model_validate(sent_json(recorder)) == request


def test_a_wire_model_with_numpy_assigned_after_construction(scenario, risk_body):
    client, recorder = recorded(httpx.Response(200, content=risk_body))
    request = wire.RiskRequest.model_validate(scenario)
    request.controls = np.tile([1.0, 0.2], (5, 1))  # type: ignore[assignment]
    client.risk(request)
    assert sent_json(recorder)["controls"] == [[1.0, 0.2]] * 5


def test_a_wire_model_inside_a_dict_with_numpy(scenario, risk_body):
    client, recorder = recorded(httpx.Response(200, content=risk_body))
    robot = wire.Robot.model_validate(scenario["robot"])
    client.risk({**scenario, "robot": robot, "controls": np.ones((5, 2))})
    assert sent_json(recorder)["robot"]["shape"] == {"type": "circle", "radius": 0.2}


def test_propagate_takes_a_risk_request_and_leaves_out_the_collision_fields(scenario):
    propagated = {
        "times": [0.0, 0.1],
        "belief": {"mean": [[0, 0, 0]] * 2, "cov": [np.eye(3).tolist()] * 2, "method": "exact"},
        "measurements": [],
    }
    client, recorder = recorded(httpx.Response(200, json=propagated))
    result = client.propagate(wire.RiskRequest.model_validate(scenario))
    client.propagate(scenario)
    assert recorder.requests[0].url.path == "/v1/propagate"
    assert recorder.requests[0].content == recorder.requests[1].content
    assert set(sent_json(recorder)) == {"robot", "controls", "sensors"}
    assert result.belief.cov.shape == (2, 3, 3)
    scenario["sensor"] = scenario.pop("sensors")  # a typo is still an error
    with pytest.raises(occrisk.InvalidRequestError, match=r"body\.sensor"):
        client.propagate(scenario)


def test_an_invalid_request_is_refused_before_sending_with_the_server_loc(scenario):
    scenario["robot"]["belief"]["mean"] = [0.0, float("nan"), 0.0]
    scenario["obstacles"][0]["shape"]["radius"] = -1
    client, recorder = recorded(OK_HEALTH)
    with pytest.raises(occrisk.InvalidRequestError) as info:
        client.risk(scenario)
    assert recorder.requests == []
    exc = info.value
    assert exc.status_code is None and exc.response is None
    assert exc.locs == ["body.robot.belief.mean[1]", "body.obstacles[0].shape.radius"]
    assert "refused by the client" in str(exc)
    assert "body.robot.belief.mean[1]: Input should be a finite number" in str(exc)


def test_unknown_fields_are_refused_like_the_service_does(scenario):
    scenario["obstacle"] = scenario.pop("obstacles")
    with pytest.raises(occrisk.InvalidRequestError) as info:
        RiskClient().risk(scenario)
    assert info.value.locs == ["body.obstacle"]


def test_a_request_that_is_neither_model_nor_mapping_is_a_type_error():
    with pytest.raises(TypeError, match="RiskRequest or a mapping"):
        RiskClient().risk("examples/lesson_lab.json")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------ results


@pytest.fixture
def result(scenario, risk_body) -> occrisk.RiskResult:
    client, _ = recorded(httpx.Response(200, content=risk_body))
    return client.risk(scenario)


def test_results_are_arrays_of_the_documented_shapes(result):
    steps = 6  # T + 1
    assert result.times.shape == (steps,) and result.times.dtype == np.float64
    assert result.belief.mean.shape == (steps, 3) and result.belief.cov.shape == (steps, 3, 3)
    assert result.belief.std.shape == (steps, 3)
    assert result.belief.method == "linearized"
    assert result.belief.monte_carlo is not None
    assert result.belief.monte_carlo.cov.shape == (steps, 3, 3)
    o1 = result.obstacle("o1")
    assert o1.relative.mean.shape == (steps, 2) and o1.relative.cov.shape == (steps, 2, 2)
    p = o1.p_collision
    assert p.analytic.shape == (steps,) and p.analytic_kind == "exact"
    assert p.monte_carlo is not None and p.monte_carlo.shape == (steps,)
    assert p.monte_carlo_ci95 is not None and p.monte_carlo_ci95.shape == (steps, 2)
    assert np.all(p.monte_carlo_ci95[:, 0] <= p.monte_carlo)
    assert result.grid("map").p_collision.analytic_kind == "estimate"
    t = result.trajectory.p_collision
    assert isinstance(t.monte_carlo, float) and isinstance(t.upper_bound, float)
    assert t.monte_carlo_ci95 is not None and t.monte_carlo_ci95[0] <= t.monte_carlo
    assert result.monte_carlo is not None and result.monte_carlo.seed == 7
    m = result.measurement("s1", landmark=1)
    assert m.mean.shape == (steps, 2) and m.cov.shape == (steps, 2, 2)


def test_results_keep_the_wire_model_and_match_it(result, risk_body):
    assert isinstance(result.raw, wire.RiskResponse)
    assert result.raw == wire.RiskResponse.model_validate_json(risk_body)
    np.testing.assert_array_equal(result.belief.mean, result.raw.belief.mean)
    np.testing.assert_array_equal(
        result.obstacle("o1").p_collision.analytic, result.raw.obstacles[0].p_collision.analytic
    )
    assert result.obstacle("o1").raw is result.raw.obstacles[0]


def test_result_arrays_are_read_only(result):
    with pytest.raises(ValueError, match="read-only"):
        result.belief.mean[0, 0] = 1.0


def test_unknown_ids_raise_key_error_listing_the_known_ones(result):
    with pytest.raises(KeyError, match=r"no obstacle 'o9'; the obstacles are \['o1'\]"):
        result.obstacle("o9")
    with pytest.raises(KeyError, match=r"\['map'\]"):
        result.grid("walls")
    with pytest.raises(KeyError, match="s1"):
        result.measurement("s2")


def test_decision_bound_and_is_safe(result):
    t = result.trajectory.p_collision
    assert t.monte_carlo_ci95 is not None and t.monte_carlo_upper_bound is not None
    # A nonlinear model: the analytic bound is not a true bound, the exact one decides.
    assert t.decision_bound() == (t.monte_carlo_upper_bound, "monte_carlo_upper_bound")
    assert t.monte_carlo_upper_bound >= t.monte_carlo
    assert result.is_safe(t.monte_carlo_upper_bound + 1e-9)
    assert not result.is_safe(t.monte_carlo_upper_bound)
    analytic = occrisk.TrajectoryCollision.from_wire(
        wire.TrajectoryPCollision(
            upper_bound=0.02,
            upper_bound_method="u",
            lower_bound=0.01,
            lower_bound_method="l",
            decision=wire.Decision(value=0.02, source="upper_bound", method="m"),
        )
    )
    assert analytic.decision_bound() == (0.02, "upper_bound")


def test_repr_is_short(result):
    text = repr(result)
    assert text.startswith("RiskResult(steps=5, obstacles=['o1'], grids=['map']")
    assert len(text) < 200


def test_models_and_health_parse():
    models = {
        "motion_models": [
            {
                "name": "point",
                "state": ["x", "y"],
                "control": ["vx", "vy"],
                "parameters": {},
                "linear": True,
                "description": "holonomic point",
            }
        ],
        "shapes": ["circle"],
        "sensors": ["range_bearing"],
    }
    client, recorder = recorded(httpx.Response(200, json=models), OK_HEALTH)
    assert client.models().motion_models[0].name == "point"
    assert client.health() == occrisk.Health(status="ok", version="0.1.0")
    assert [(r.method, r.url.path) for r in recorder.requests] == [
        ("GET", "/v1/models"),
        ("GET", "/healthz"),
    ]


def test_the_async_client_sends_and_parses_the_same(scenario, risk_body):
    sync_client, sync_recorder = recorded(httpx.Response(200, content=risk_body))
    expected = sync_client.risk(scenario)
    recorder = Recorder(httpx.Response(200, content=risk_body))

    async def run() -> occrisk.RiskResult:
        async with AsyncRiskClient(transport=recorder.transport(), api_key="k") as client:
            return await client.risk(scenario)

    result = asyncio.run(run())
    assert result.raw == expected.raw
    assert recorder.requests[0].content == sync_recorder.requests[0].content
    assert recorder.requests[0].headers["authorization"] == "Bearer k"
