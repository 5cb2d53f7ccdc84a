"""Error mapping: every failure becomes one exception of the documented tree."""

from __future__ import annotations

import inspect
import re

import httpx
import pytest

import occrisk
from occrisk import RiskClient, errors

from .conftest import Recorder, error_response


def client_for(*answers, **options) -> RiskClient:
    options.setdefault("retries", 0)
    return RiskClient(transport=Recorder(*answers).transport(), **options)


def test_the_tree_in_the_docstring_is_the_class_hierarchy():
    """Each line of the drawn tree names a class whose parent is the line it hangs from."""
    doc = errors.__doc__ or ""
    block = doc.split("::\n\n", 1)[1].split("\n\n", 1)[0]  # the first literal block
    parents: dict[int, str] = {}
    seen = set()
    for line in block.splitlines():
        match = re.match(r"^([\s│├└─]*)(\w+Error)\b", line)
        assert match, line
        depth, name = len(match.group(1)), match.group(2)
        cls = getattr(errors, name)
        parent = max((d for d in parents if d < depth), default=None)
        if parent is not None:
            assert cls.__bases__ == (getattr(errors, parents[parent]),), name
        parents = {d: n for d, n in parents.items() if d < depth}
        parents[depth] = name
        seen.add(name)
    public = {n for n, o in vars(errors).items() if inspect.isclass(o) and n.endswith("Error")}
    assert seen == public


def test_builtins_are_not_shadowed():
    assert occrisk.OccriskConnectionError is not ConnectionError
    assert not issubclass(occrisk.OccriskTimeoutError, TimeoutError)
    assert issubclass(occrisk.OccriskTimeoutError, occrisk.TransportError)


def test_422_names_the_field_and_why():
    loc = ["body", "robot", "belief", "cov"]
    answer = error_response(422, loc, "must be symmetric (|C - C^T| <= 1e-09 * max|C|)")
    with client_for(answer) as client, pytest.raises(occrisk.InvalidRequestError) as info:
        client.models()
    exc = info.value
    assert exc.status_code == 422
    assert exc.detail[0].loc == loc and exc.locs == ["body.robot.belief.cov"]
    assert str(exc) == (
        "HTTP 422 Unprocessable Entity: body.robot.belief.cov: "
        "must be symmetric (|C - C^T| <= 1e-09 * max|C|)"
    )
    assert exc.response is not None and exc.text == exc.response.text


def test_422_with_several_problems_lists_each_with_indices():
    body = {
        "detail": [
            {"loc": ["body", "controls", 3, 0], "msg": "Input should be finite", "type": "f"},
            {"loc": ["body", "obstacles", 0, "cov"], "msg": "not PSD", "type": "value_error"},
        ]
    }
    with client_for(httpx.Response(422, json=body)) as client:
        with pytest.raises(occrisk.InvalidRequestError) as info:
            client.models()
    text = str(info.value)
    assert "2 problems" in text
    assert "body.controls[3][0]: Input should be finite" in text
    assert "body.obstacles[0].cov: not PSD" in text


def test_413_names_the_limit():
    answer = error_response(
        413,
        ["body", "max_samples"],
        "max_samples = 200000 exceeds the configured maximum 100000",
        "limit_exceeded",
    )
    with client_for(answer) as client, pytest.raises(occrisk.RequestTooLargeError) as info:
        client.models()
    assert info.value.status_code == 413 and info.value.limit == "max_samples"
    assert "max_samples = 200000" in str(info.value)


def test_413_of_the_body_size_limit():
    answer = error_response(
        413, ["body"], "request body exceeds max_body_bytes = 100", "limit_exceeded"
    )
    with client_for(answer) as client, pytest.raises(occrisk.RequestTooLargeError) as info:
        client.models()
    assert info.value.limit == "max_body_bytes"


@pytest.mark.parametrize("status", [500, 502, 503, 504])
def test_5xx_is_a_server_error(status):
    answer = error_response(status, [], "internal error; the server log has the details", "x")
    with client_for(answer) as client, pytest.raises(occrisk.ServerError) as info:
        client.health()
    assert info.value.status_code == status
    assert str(info.value).startswith(f"HTTP {status} ")


@pytest.mark.parametrize("status", [400, 401, 403, 404, 405, 429])
def test_other_4xx_is_a_plain_status_error(status):
    with client_for(error_response(status, [], "Not Found", "http_error")) as client:
        with pytest.raises(occrisk.StatusError) as info:
            client.health()
    assert type(info.value) is occrisk.StatusError and info.value.status_code == status


def test_an_error_page_that_is_not_the_service_format_keeps_its_text():
    page = httpx.Response(502, text="<html><body>Bad gateway from the proxy</body></html>")
    with client_for(page) as client, pytest.raises(occrisk.ServerError) as info:
        client.health()
    assert info.value.detail == []
    assert "Bad gateway from the proxy" in str(info.value)


def test_a_2xx_body_the_wire_models_reject_is_an_unexpected_response():
    with client_for(httpx.Response(200, json={"motion_models": "?"})) as client:
        with pytest.raises(occrisk.UnexpectedResponseError) as info:
            client.models()
    assert "ModelsResponse" in str(info.value) and info.value.response.status_code == 200
    with client_for(httpx.Response(200, text="pong")) as client:
        with pytest.raises(occrisk.UnexpectedResponseError):
            client.health()


def test_connection_refused_is_a_connection_error_naming_the_url():
    with client_for(httpx.ConnectError, base_url="http://robot-box:9000") as client:
        with pytest.raises(occrisk.OccriskConnectionError) as info:
            client.health()
    assert "http://robot-box:9000" in str(info.value)
    assert isinstance(info.value.__cause__, httpx.ConnectError)
    assert info.value.attempts == 1


@pytest.mark.parametrize(
    ("error", "phase"),
    [
        (httpx.ConnectTimeout, "connect"),
        (httpx.ReadTimeout, "read"),
        (httpx.WriteTimeout, "write"),
        (httpx.PoolTimeout, "pool"),
    ],
)
def test_timeouts_say_which(error, phase):
    with client_for(error, timeout=httpx.Timeout(7.0, connect=2.0)) as client:
        with pytest.raises(occrisk.OccriskTimeoutError) as info:
            client.models()
    assert info.value.phase == phase
    seconds = "2 s" if phase == "connect" else "7 s"
    assert f"{phase} timeout of {seconds}" in str(info.value)


def test_a_read_timeout_of_risk_says_the_service_may_still_be_computing(scenario):
    with client_for(httpx.ReadTimeout) as client, pytest.raises(occrisk.OccriskTimeoutError) as e:
        client.risk(scenario)
    assert "still be computing" in str(e.value)


def test_a_broken_connection_is_a_connection_error():
    with client_for(httpx.RemoteProtocolError) as client:
        with pytest.raises(occrisk.OccriskConnectionError, match="connection broke"):
            client.models()


def test_other_transport_failures_are_transport_errors():
    with client_for(httpx.UnsupportedProtocol) as client:
        with pytest.raises(occrisk.TransportError) as info:
            client.models()
    assert type(info.value) is occrisk.TransportError
