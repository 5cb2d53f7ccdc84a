"""Retries with capped exponential backoff, only where they are safe."""

from __future__ import annotations

import asyncio

import httpx
import pytest

import occrisk
from occrisk import AsyncRiskClient, Retry, RiskClient

from .conftest import Recorder, error_response

OK_HEALTH = httpx.Response(200, json={"status": "ok", "version": "0.1.0"})
UNAVAILABLE = httpx.Response(503, text="Service Unavailable")
NO_JITTER = Retry(retries=3, backoff=0.1, max_backoff=0.3, jitter=False)


def sync_client(recorder: Recorder, retry: Retry = NO_JITTER) -> tuple[RiskClient, list[float]]:
    client = RiskClient(transport=recorder.transport(), retries=retry)
    sleeps: list[float] = []
    client._sleep = sleeps.append
    return client, sleeps


def test_backoff_doubles_and_is_capped():
    assert [NO_JITTER.delay(k) for k in (1, 2, 3, 4)] == [0.1, 0.2, 0.3, 0.3]
    jittered = Retry(backoff=1.0, max_backoff=10.0)
    assert all(0.5 * 2 ** (k - 1) <= jittered.delay(k) <= 2 ** (k - 1) for k in (1, 2, 3))


def test_retry_rejects_negative_settings():
    with pytest.raises(ValueError):
        Retry(retries=-1)


def test_connection_failures_are_retried_then_succeed():
    recorder = Recorder(httpx.ConnectError, httpx.ConnectTimeout, OK_HEALTH)
    client, sleeps = sync_client(recorder)
    assert client.health().status == "ok"
    assert len(recorder.requests) == 3 and sleeps == [0.1, 0.2]


def test_a_post_whose_connection_failed_is_retried(scenario, risk_body):
    recorder = Recorder(httpx.ConnectError, httpx.Response(200, content=risk_body))
    client, sleeps = sync_client(recorder)
    assert client.risk(scenario).obstacle("o1").id == "o1"
    assert len(recorder.requests) == 2 and sleeps == [0.1]
    assert recorder.requests[0].content == recorder.requests[1].content


def test_retries_are_capped_and_the_error_says_how_many_attempts():
    recorder = Recorder(httpx.ConnectError)
    client, sleeps = sync_client(recorder)
    with pytest.raises(occrisk.OccriskConnectionError, match="after 4 attempts") as info:
        client.health()
    assert len(recorder.requests) == 4 and sleeps == [0.1, 0.2, 0.3]
    assert info.value.attempts == 4


def test_503_is_retried():
    recorder = Recorder(UNAVAILABLE, UNAVAILABLE, OK_HEALTH)
    client, sleeps = sync_client(recorder)
    assert client.health().status == "ok"
    assert sleeps == [0.1, 0.2]


def test_503_after_the_last_retry_is_a_server_error():
    recorder = Recorder(UNAVAILABLE)
    client, _ = sync_client(recorder)
    with pytest.raises(occrisk.ServerError) as info:
        client.health()
    assert info.value.status_code == 503 and len(recorder.requests) == 4


def test_a_short_retry_after_is_honoured_and_a_long_one_is_not_waited_for():
    short = httpx.Response(503, headers={"retry-after": "0.25"})
    client, sleeps = sync_client(Recorder(short, OK_HEALTH))
    client.health()
    assert sleeps == [0.25]
    for value in ("30", "Wed, 21 Oct 2026 07:28:00 GMT"):
        recorder = Recorder(httpx.Response(503, headers={"retry-after": value}), OK_HEALTH)
        client, sleeps = sync_client(recorder)
        with pytest.raises(occrisk.ServerError):
            client.health()
        assert sleeps == [] and len(recorder.requests) == 1


@pytest.mark.parametrize(
    "answer",
    [
        error_response(422, ["body", "controls"], "bad"),
        error_response(413, ["body", "max_samples"], "too many", "limit_exceeded"),
        error_response(400, [], "bad request", "http_error"),
        error_response(500, [], "internal error", "internal"),
        error_response(502, [], "bad gateway", "x"),
        error_response(504, [], "gateway timeout: the upstream may still compute", "x"),
    ],
    ids=lambda r: str(r.status_code),
)
def test_other_statuses_are_never_retried(scenario, answer):
    recorder = Recorder(answer)
    client, sleeps = sync_client(recorder)
    with pytest.raises(occrisk.StatusError):
        client.risk(scenario)
    assert len(recorder.requests) == 1 and sleeps == []


@pytest.mark.parametrize(
    "error", [httpx.ReadTimeout, httpx.WriteTimeout, httpx.ReadError, httpx.RemoteProtocolError]
)
def test_a_post_that_may_have_reached_the_service_is_not_retried(scenario, error):
    recorder = Recorder(error)
    client, sleeps = sync_client(recorder)
    with pytest.raises(occrisk.TransportError):
        client.risk(scenario)
    assert len(recorder.requests) == 1 and sleeps == []


@pytest.mark.parametrize("error", [httpx.ReadTimeout, httpx.ReadError, httpx.RemoteProtocolError])
def test_a_get_is_retried_after_a_read_failure(error):
    recorder = Recorder(error, OK_HEALTH)
    client, sleeps = sync_client(recorder)
    assert client.health().status == "ok" and sleeps == [0.1]


def test_retries_zero_sends_once():
    recorder = Recorder(httpx.ConnectError)
    client, sleeps = sync_client(recorder, Retry(retries=0))
    with pytest.raises(occrisk.OccriskConnectionError):
        client.health()
    assert len(recorder.requests) == 1 and sleeps == []


def test_an_int_sets_the_number_of_retries():
    assert RiskClient(retries=5).retry == Retry(retries=5)
    assert RiskClient().retry.retries == 2


def test_the_async_client_retries_the_same_way():
    recorder = Recorder(httpx.ConnectError, UNAVAILABLE, OK_HEALTH)
    sleeps: list[float] = []

    async def sleep(seconds: float) -> None:
        sleeps.append(seconds)

    async def run() -> str:
        async with AsyncRiskClient(transport=recorder.transport(), retries=NO_JITTER) as client:
            client._sleep = sleep
            return (await client.health()).status

    assert asyncio.run(run()) == "ok"
    assert len(recorder.requests) == 3 and sleeps == [0.1, 0.2]


def test_the_async_client_does_not_retry_a_post_read_timeout(scenario):
    recorder = Recorder(httpx.ReadTimeout)

    async def run() -> None:
        async with AsyncRiskClient(transport=recorder.transport(), retries=NO_JITTER) as client:
            await client.risk(scenario)

    with pytest.raises(occrisk.OccriskTimeoutError):
        asyncio.run(run())
    assert len(recorder.requests) == 1
