"""The clients against the real service: a uvicorn server on a free port (started by
``occrisk serve``) and the app in process through ``httpx.ASGITransport``."""

from __future__ import annotations

import asyncio
import json

import httpx
import numpy as np
import pytest

import occrisk
from occrisk import AsyncRiskClient, RiskClient

from .conftest import ROOT


def test_health_models_risk_and_propagate_over_http(live_server, scenario):
    with RiskClient(base_url=live_server, timeout=30) as client:
        assert client.health().status == "ok"
        names = [m.name for m in client.models().motion_models]
        assert {"unicycle", "bicycle", "point", "linear"} <= set(names)
        result = client.risk(scenario)
        propagated = client.propagate(scenario)
    assert result.belief.mean.shape == (6, 3)
    assert result.obstacle("o1").p_collision.monte_carlo is not None
    assert result.monte_carlo is not None and result.monte_carlo.samples == 500
    # propagate's belief is the analytic belief of risk
    np.testing.assert_array_equal(propagated.belief.cov, result.belief.cov)
    assert propagated.measurement("s1", 1).mean.shape == (6, 2)


def test_the_lesson_lab_example_over_http(live_server):
    scenario = json.loads((ROOT / "examples" / "lesson_lab.json").read_text())
    scenario["monte_carlo"] = {"samples": 1000, "seed": 1}
    with RiskClient(base_url=live_server) as client:
        result = client.risk(scenario)
    assert [o.id for o in result.obstacles] == ["person", "cart"]
    assert result.obstacle("cart").p_collision.analytic_kind == "upper_bound"
    t = result.trajectory.p_collision
    assert t.lower_bound is not None and t.lower_bound <= t.upper_bound


def test_a_server_side_422_names_the_field(live_server, scenario):
    scenario["robot"]["belief"]["cov"] = np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]])
    with RiskClient(base_url=live_server) as client:
        with pytest.raises(occrisk.InvalidRequestError) as info:
            client.risk(scenario)
    assert info.value.status_code == 422
    assert info.value.locs == ["body.robot.belief.cov"]
    assert "symmetric" in str(info.value)


def test_a_server_side_413_names_the_limit(live_server, scenario):
    scenario["monte_carlo"]["samples"] = 10**9
    with RiskClient(base_url=live_server) as client:
        with pytest.raises(occrisk.RequestTooLargeError) as info:
            client.risk(scenario)
    assert info.value.limit == "max_samples"


def test_client_validation_gives_the_same_loc_as_the_server(live_server, scenario):
    scenario["controls"][2] = [1.0, "fast"]
    with pytest.raises(occrisk.InvalidRequestError) as client_side:
        RiskClient(base_url=live_server).risk(scenario)
    server = httpx.post(f"{live_server}/v1/risk", json=scenario, timeout=10).json()
    assert client_side.value.status_code is None
    assert [d.model_dump() for d in client_side.value.detail] == server["detail"]


def test_a_stopped_server_is_a_connection_error_quickly():
    from .conftest import free_port

    url = f"http://127.0.0.1:{free_port()}"
    with RiskClient(base_url=url, retries=occrisk.Retry(retries=1, backoff=0.01)) as client:
        with pytest.raises(occrisk.OccriskConnectionError, match="after 2 attempts"):
            client.health()


def test_async_client_in_process_equals_the_server(live_server, app, scenario):
    async def run() -> tuple[occrisk.RiskResult, occrisk.RiskResult]:
        transport = httpx.ASGITransport(app=app)
        async with (
            AsyncRiskClient(base_url="http://in-process", transport=transport) as local,
            AsyncRiskClient(base_url=live_server) as remote,
        ):
            return await asyncio.gather(local.risk(scenario), remote.risk(scenario))

    local, remote = asyncio.run(run())
    assert local.raw == remote.raw  # same seed, same numbers


def test_sync_client_through_the_fastapi_test_client(app, scenario):
    from fastapi.testclient import TestClient

    with TestClient(app) as http, RiskClient(http_client=http) as client:
        result = client.risk(scenario)
        assert client.health().version == occrisk.__version__
    assert result.grid("map").p_collision.analytic.shape == (6,)
