"""Fixtures of the client tests: a small scenario, a clean environment, mock services
and a real uvicorn server (started by ``occrisk serve`` on a free port)."""

from __future__ import annotations

import copy
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
SERVER_START_TIMEOUT = 30.0


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "network: needs PyPI (pip install into a fresh virtual environment)"
    )


def small_scenario() -> dict:
    """A quick /v1/risk body: unicycle, 5 steps, one obstacle, one small grid, a sensor."""
    width, height = 10, 6
    probabilities = [0.0] * (width * height)
    for i in range(width):
        probabilities[5 * width + i] = 0.8  # a wall along the top row
    return {
        "robot": {
            "motion": {"model": "unicycle", "dt": 0.1},
            "belief": {"mean": [0, 0, 0], "cov": [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 1e-4]]},
            "process_noise": [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 3e-4]],
            "shape": {"type": "circle", "radius": 0.2},
        },
        "controls": [[1.0, 0.2]] * 5,
        "obstacles": [
            {
                "id": "o1",
                "shape": {"type": "circle", "radius": 0.3},
                "mean": [0.6, 0.3],
                "cov": [[0.01, 0], [0, 0.01]],
            }
        ],
        "grids": [
            {
                "id": "map",
                "origin": [-0.5, -0.5],
                "resolution": 0.2,
                "width": width,
                "height": height,
                "probabilities": probabilities,
            }
        ],
        "sensors": [
            {
                "id": "s1",
                "type": "range_bearing",
                "landmarks": [[5, 0], [0, 5]],
                "noise": [[0.0025, 0], [0, 0.0012]],
            }
        ],
        "monte_carlo": {"samples": 500, "seed": 7},
    }


@pytest.fixture
def scenario() -> dict:
    return copy.deepcopy(small_scenario())


@pytest.fixture(autouse=True)
def clean_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """No OCCRISK_URL / OCCRISK_API_KEY from the developer's shell leaks into a test."""
    monkeypatch.delenv("OCCRISK_URL", raising=False)
    monkeypatch.delenv("OCCRISK_API_KEY", raising=False)


@pytest.fixture(scope="session")
def app():
    from occrisk_service.api.app import create_app

    return create_app()


@pytest.fixture(scope="session")
def risk_body(app) -> bytes:
    """A real /v1/risk answer to ``small_scenario()``, for mock transports to replay."""
    from fastapi.testclient import TestClient

    with TestClient(app) as http:
        response = http.post("/v1/risk", json=small_scenario())
    assert response.status_code == 200, response.text
    return response.content


Handler = Callable[[httpx.Request], httpx.Response]


class Recorder:
    """A MockTransport handler answering from a list (the last answer repeats) and
    recording every request. An answer is a response, an ``httpx.TransportError``
    subclass to raise, or a handler."""

    def __init__(self, *answers: httpx.Response | type[httpx.TransportError] | Handler) -> None:
        self.answers = list(answers)
        self.requests: list[httpx.Request] = []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        answer = self.answers[min(len(self.requests), len(self.answers)) - 1]
        if isinstance(answer, type):
            raise answer(f"simulated {answer.__name__}", request=request)
        if callable(answer):
            return answer(request)
        # A fresh copy: a response object is consumed by the client that reads it.
        return httpx.Response(answer.status_code, headers=answer.headers, content=answer.content)

    def transport(self) -> httpx.MockTransport:
        return httpx.MockTransport(self)


def error_response(status: int, loc: list, msg: str, kind: str = "value_error") -> httpx.Response:
    return httpx.Response(status, json={"detail": [{"loc": loc, "msg": msg, "type": kind}]})


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real service: ``python -m occrisk serve`` on a free port, stopped at teardown."""
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    log = tmp_path_factory.mktemp("server") / "serve.log"
    command = [sys.executable, "-m", "occrisk", "serve", "--port", str(port)]
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [*command, "--log-level", "warning"],
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        deadline = time.monotonic() + SERVER_START_TIMEOUT
        while True:
            if proc.poll() is not None:
                pytest.fail(f"occrisk serve exited with {proc.returncode}:\n{log.read_text()}")
            try:
                if httpx.get(f"{url}/healthz", timeout=1.0).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"occrisk serve gave no /healthz within {SERVER_START_TIMEOUT} s")
            time.sleep(0.1)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
