"""risk_batch and put_world through the HTTP clients and LocalRiskClient, which must
answer alike: same results, same exceptions."""

from __future__ import annotations

import asyncio
import copy
import importlib

import httpx
import pytest
from fastapi.testclient import TestClient

import occrisk
from occrisk import (
    AsyncRiskClient,
    BatchResult,
    InvalidRequestError,
    LocalRiskClient,
    RequestTooLargeError,
    RiskClient,
    WorldNotFoundError,
)
from occrisk_service.api.app import create_app
from occrisk_service.service.settings import Settings

from .conftest import small_scenario


def world_of(scenario: dict) -> dict:
    return {"obstacles": scenario["obstacles"], "grids": scenario["grids"]}


def batch(scenario: dict, world: dict) -> dict:
    return {
        "world": world,
        "robot": scenario["robot"],
        "candidates": [{"id": f"w{w}", "controls": [[1.0, w]] * 5} for w in (0.0, 0.3, -0.3)],
        "monte_carlo": scenario["monte_carlo"],
    }


def http_client(**settings) -> RiskClient:
    app = create_app(Settings(**settings))
    return RiskClient(http_client=TestClient(app, raise_server_exceptions=False))


def test_a_batch_gives_one_result_per_candidate_in_order():
    scenario = small_scenario()
    with http_client() as client:
        result = client.risk_batch(batch(scenario, world_of(scenario)))
    assert isinstance(result, BatchResult) and len(result) == 3
    assert [c.id for c in result] == ["w0.0", "w0.3", "w-0.3"]
    first = result.candidate("w0.0")
    assert first.risk is not None and first.risk.times.shape == (6,)
    assert first.peak("o1").analytic == first.risk.obstacle("o1").p_collision.analytic.max()
    assert first.is_safe(1.0) and not first.is_safe(0.0)
    with pytest.raises(KeyError, match=r"w0\.0"):
        result.candidate("nope")


def test_an_evicted_world_is_stored_again_by_the_client_that_holds_it():
    scenario = small_scenario()
    other = copy.deepcopy(world_of(scenario))
    other["obstacles"][0]["mean"] = [5.0, 5.0]
    # Room for one world: storing the second evicts the first.
    with http_client(world_cache_bytes=10_000) as client:
        ref = client.put_world(world_of(scenario))
        assert ref == occrisk.wire.world_ref(occrisk.wire.World.model_validate(world_of(scenario)))
        client.put_world(other)
        result = client.risk_batch(batch(scenario, {"ref": ref}))
        assert len(result) == 3
        inline = client.risk_batch(batch(scenario, world_of(scenario)))
    assert result.raw == inline.raw
    with http_client() as stranger, pytest.raises(WorldNotFoundError) as info:
        stranger.risk_batch(batch(scenario, {"ref": ref}))
    assert info.value.status_code == 404 and info.value.locs == ["body.world.ref"]


def test_the_async_client_stores_and_batches_the_same():
    scenario = small_scenario()

    async def run() -> BatchResult:
        transport = httpx.ASGITransport(app=create_app())
        async with AsyncRiskClient(base_url="http://local", transport=transport) as client:
            ref = await client.put_world(world_of(scenario))
            return await client.risk_batch(batch(scenario, {"ref": ref}))

    with http_client() as client:
        expected = client.risk_batch(batch(scenario, world_of(scenario)))
    assert asyncio.run(run()).raw == expected.raw


def test_the_local_client_answers_as_the_http_one():
    scenario = small_scenario()
    with http_client() as remote, LocalRiskClient() as local:
        assert local.risk(scenario).raw == remote.risk(scenario).raw
        assert local.propagate(scenario).raw == remote.propagate(scenario).raw
        ref = local.put_world(world_of(scenario))
        assert (
            local.risk_batch(batch(scenario, {"ref": ref})).raw
            == remote.risk_batch(batch(scenario, world_of(scenario))).raw
        )
        assert local.models() == remote.models()
        assert local.health().status == "ok"


@pytest.mark.parametrize("door", ["http", "local"])
def test_both_doors_raise_the_same_exceptions(door):
    scenario = small_scenario()
    client = (
        http_client(max_samples=10)
        if door == "http"
        else LocalRiskClient(settings=Settings(max_samples=10))
    )
    bad = copy.deepcopy(scenario)
    bad["robot"]["belief"]["cov"] = [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]
    bad["monte_carlo"]["samples"] = 5  # limits are checked first: keep this one within
    with pytest.raises(InvalidRequestError) as invalid:
        client.risk(bad)
    assert invalid.value.status_code == 422 and invalid.value.locs == ["body.robot.belief.cov"]
    with pytest.raises(RequestTooLargeError) as large:
        client.risk(scenario)
    assert large.value.status_code == 413 and large.value.limit == "max_samples"
    lost = batch(scenario, {"ref": "sha256:0"})
    lost["monte_carlo"] = {"samples": 5}
    with pytest.raises(WorldNotFoundError):
        client.risk_batch(lost)


def test_the_local_client_without_the_service_says_what_to_install(monkeypatch):
    real = importlib.import_module

    def no_service(name: str, *args):
        if name.startswith("occrisk_service"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", no_service)
    with pytest.raises(ImportError, match="LocalRiskClient runs the occrisk service"):
        LocalRiskClient()
