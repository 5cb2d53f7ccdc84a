"""A test client of the app and a valid request to mutate."""

from __future__ import annotations

import copy

import pytest
from fastapi.testclient import TestClient

from occrisk_service.api.app import create_app
from occrisk_service.service.settings import Settings


def lab_request() -> dict:
    """The lesson's lab as a /v1/risk request, with an obstacle, a grid and a sensor."""
    q = [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 3.0461741978670857e-4]]
    width, height = 20, 10
    probabilities = [0.0] * (width * height)
    for i in range(width):
        probabilities[8 * width + i] = 0.9  # a wall along row 8
    return {
        "robot": {
            "motion": {"model": "unicycle", "dt": 0.1},
            "belief": {"mean": [0, 0, 0], "cov": [[0, 0, 0], [0, 0, 0], [0, 0, 0]]},
            "process_noise": q,
            "control_noise": [[0.01, 0], [0, 0.001]],
            "parameters": {"names": ["velocity_scale"], "mean": [1.0], "cov": [[0.0025]]},
            "shape": {"type": "circle", "radius": 0.2},
        },
        "controls": [[1.0, 0.2]] * 20,
        "obstacles": [
            {
                "id": "o1",
                "shape": {"type": "circle", "radius": 0.3},
                "mean": [1.5, 0.6],
                "cov": [[0.01, 0], [0, 0.01]],
            }
        ],
        "grids": [
            {
                "id": "map",
                "origin": [-1.0, -1.0],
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
                "landmarks": [[5, 0]],
                "noise": [[0.0025, 0], [0, 0.0012]],
            }
        ],
        "monte_carlo": {"samples": 2000, "seed": 42},
    }


@pytest.fixture
def request_body() -> dict:
    return copy.deepcopy(lab_request())


@pytest.fixture(scope="session")
def client() -> TestClient:
    return TestClient(create_app(Settings()), raise_server_exceptions=False)


def client_with(**settings: float) -> TestClient:
    """A test client of an app with these settings (the rest default)."""
    return TestClient(create_app(Settings(**settings)), raise_server_exceptions=False)
