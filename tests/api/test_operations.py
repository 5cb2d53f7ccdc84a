"""Operations: API keys, request ids and JSON log lines, metrics, readiness, offline
docs, admission control, the deadline and the body timeout."""

from __future__ import annotations

import asyncio
import json
import logging

import httpx
import pytest
from fastapi.testclient import TestClient

from occrisk import InvalidRequestError, RiskClient
from occrisk_service.api.app import create_app
from occrisk_service.service.settings import Settings

from .conftest import client_with, lab_request


@pytest.fixture(scope="module")
def keyed() -> TestClient:
    return client_with(api_keys="k1, k2")


@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("POST", "/v1/risk"),
        ("POST", "/v1/risk/batch"),
        ("POST", "/v1/worlds"),
        ("POST", "/v1/propagate"),
        ("GET", "/v1/models"),
    ],
)
@pytest.mark.parametrize("header", [None, "Bearer nope", "Basic azE6", "Bearer k1x"])
def test_with_keys_no_v1_route_answers_without_one(keyed, method, path, header):
    headers = {} if header is None else {"authorization": header}
    response = keyed.request(method, path, json={}, headers=headers)
    assert response.status_code == 401, response.text
    assert response.headers["www-authenticate"] == "Bearer"
    assert response.json()["detail"][0]["loc"] == ["header", "authorization"]


@pytest.mark.parametrize("key", ["k1", "k2"])
def test_a_configured_key_is_let_in(keyed, key):
    body = lab_request()
    body["monte_carlo"]["samples"] = 200
    response = keyed.post("/v1/risk", json=body, headers={"authorization": f"Bearer {key}"})
    assert response.status_code == 200


@pytest.mark.parametrize(
    "path", ["/healthz", "/readyz", "/metrics", "/docs", "/redoc", "/openapi.json"]
)
def test_operator_routes_stay_open(keyed, path):
    assert keyed.get(path).status_code == 200


def test_keys_from_a_file(tmp_path):
    keys = tmp_path / "keys"
    keys.write_text("# fleet keys\nalpha\n\n  beta  \n")
    client = client_with(api_keys_file=keys)
    ok = {"authorization": "Bearer beta"}
    assert client.get("/v1/models", headers=ok).status_code == 200
    assert client.get("/v1/models", headers={"authorization": "Bearer #"}).status_code == 401


def test_the_client_api_key_works_end_to_end(keyed):
    body = lab_request()
    body["monte_carlo"]["samples"] = 200
    assert RiskClient(api_key="k2", http_client=keyed).risk(body).trajectory is not None
    with pytest.raises(Exception) as info:
        RiskClient(api_key="bad", http_client=keyed).risk(body)
    assert getattr(info.value, "status_code", None) == 401


class Lines(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.lines: list[dict] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(json.loads(record.getMessage()))


@pytest.fixture
def access_log():
    handler = Lines()
    logger = logging.getLogger("occrisk.access")
    logger.addHandler(handler)
    yield handler.lines
    logger.removeHandler(handler)


def test_one_json_log_line_per_request_with_its_id_and_no_secrets(keyed, access_log):
    body = lab_request()
    body["monte_carlo"]["samples"] = 300
    headers = {"authorization": "Bearer k1", "x-request-id": "plan-42"}
    response = keyed.post("/v1/risk", json=body, headers=headers)
    assert response.headers["x-request-id"] == "plan-42"
    line = access_log[-1]
    assert line["request_id"] == "plan-42" and line["route"] == "/v1/risk"
    assert line["status"] == 200 and line["samples"] == 300 and line["seconds"] > 0
    bad = keyed.post("/v1/risk", json={**body, "controls": [[1.0]]}, headers=headers)
    assert bad.status_code == 422
    assert access_log[-1]["reason"] == "value_error at body.controls"
    assert "k1" not in json.dumps(access_log) and "belief" not in json.dumps(access_log)
    fresh = keyed.get("/healthz").headers["x-request-id"]
    assert len(fresh) == 32 and access_log[-1]["request_id"] == fresh


def test_metrics_count_requests_samples_and_latency():
    client = client_with()
    body = lab_request()
    body["monte_carlo"]["samples"] = 250
    assert client.post("/v1/risk", json=body).status_code == 200
    text = client.get("/metrics").text
    assert 'occrisk_requests_total{route="/v1/risk",status="200"} 1.0' in text
    assert "occrisk_monte_carlo_samples_total 250.0" in text
    assert 'occrisk_request_seconds_count{route="/v1/risk"} 1.0' in text
    assert "occrisk_in_flight 0.0" in text


@pytest.mark.parametrize(
    ("page", "asset"),
    [
        ("/docs", "/docs-assets/swagger-ui-bundle.js"),
        ("/redoc", "/docs-assets/redoc.standalone.js"),
    ],
)
def test_the_docs_load_their_assets_from_the_service(client, page, asset):
    html = client.get(page).text
    assert "cdn" not in html.lower() and "googleapis" not in html and asset in html
    answer = client.get(asset)
    assert answer.status_code == 200 and len(answer.content) > 100_000


def test_past_the_deadline_is_503_naming_it_and_not_retried():
    body = lab_request()
    body["monte_carlo"]["samples"] = 100_000
    client = client_with(deadline_s=0.01)
    response = client.post("/v1/risk", json=body)
    assert response.status_code == 503
    item = response.json()["detail"][0]
    assert item["type"] == "deadline_exceeded" and "deadline_s = 0.01" in item["msg"]
    sent: list[httpx.Request] = []
    hooked = client_with(deadline_s=0.01)
    hooked.event_hooks["request"].append(sent.append)
    with pytest.raises(Exception) as info:
        RiskClient(http_client=hooked, retries=3).risk(body)
    assert getattr(info.value, "status_code", None) == 503 and len(sent) == 1


def test_over_the_queue_is_503_with_retry_after_and_healthz_still_answers():
    app = create_app(Settings(max_concurrent=1, max_queue=1))
    body = lab_request()
    body["monte_carlo"]["samples"] = 40_000

    async def run() -> tuple[list[int], list[str | None], int, str]:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as http:
            heavy = [http.post("/v1/risk", json=body, timeout=120) for _ in range(4)]
            tasks = [asyncio.ensure_future(h) for h in heavy]
            await asyncio.sleep(0.05)
            health = await http.get("/healthz")
            answers = await asyncio.gather(*tasks)
            metrics = await http.get("/metrics")
        return (
            [a.status_code for a in answers],
            [a.headers.get("retry-after") for a in answers if a.status_code == 503],
            health.status_code,
            metrics.text,
        )

    statuses, retry_after, health, metrics = asyncio.run(run())
    assert sorted(statuses) == [200, 200, 503, 503]  # one computing, one waiting
    assert retry_after == ["1", "1"] and health == 200
    # Shed before routing, still counted under their route.
    assert 'occrisk_requests_total{route="/v1/risk",status="503"} 2.0' in metrics


def test_a_body_that_stalls_is_408_and_the_connection_closes():
    app = create_app(Settings(body_timeout_s=0.1))
    sent: list[dict] = []
    chunks = [{"type": "http.request", "body": b'{"robot":', "more_body": True}]

    async def receive() -> dict:
        if chunks:
            return chunks.pop()
        await asyncio.sleep(10)  # the client stalls mid-body
        return {"type": "http.disconnect"}

    async def send(message: dict) -> None:
        sent.append(message)

    scope = {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": "POST",
        "scheme": "http",
        "path": "/v1/risk",
        "raw_path": b"/v1/risk",
        "query_string": b"",
        "headers": [(b"content-type", b"application/json")],
        "server": ("t", 80),
        "client": ("c", 1),
        "root_path": "",
    }
    asyncio.run(asyncio.wait_for(app(scope, receive, send), 5))
    start = sent[0]
    assert start["status"] == 408 and (b"connection", b"close") in start["headers"]


def test_client_validation_caps_its_error_items():
    body = lab_request()
    body["grids"][0].pop("probabilities")
    body["grids"][0]["occupancy"] = [255] * 200  # uint8 unknowns: 200 bad values
    with pytest.raises(InvalidRequestError) as info:
        RiskClient().risk(body)
    assert len(info.value.detail) == 50 and "200 problems in all" in info.value.detail[-1].msg
