"""The request examples of the OpenAPI schema: the scenarios in ``api/examples/``
(the repository's ``examples/*.json`` are links to them), and requests made from them."""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

RISK_ONLY = ("obstacles", "grids", "monte_carlo")


@cache
def scenario(name: str) -> dict[str, Any]:
    """The example scenario ``name`` (a /v1/risk body)."""
    text = resources.files(__package__).joinpath("examples", f"{name}.json").read_text()
    body: dict[str, Any] = json.loads(text)
    return body


def _example(summary: str, value: dict[str, Any]) -> dict[str, Any]:
    return {"summary": summary, "value": value}


def risk() -> dict[str, Any]:
    return {
        "lesson_lab": _example(
            "The lesson's unicycle lab: two obstacles, a grid, a beacon",
            scenario("lesson_lab"),
        ),
        "corridor": _example(
            "A bicycle with an uncertain wheelbase down a ROS-map corridor",
            scenario("corridor"),
        ),
        "safe_pass": _example(
            "A safe plan: a unicycle down a warehouse aisle past a picker and a trolley",
            scenario("safe_pass"),
        ),
        "crossing": _example(
            "A unicycle down a corridor while a person walks out of a side door across its "
            "path (a moving obstacle, velocity drawn once per trajectory), open loop",
            scenario("crossing"),
        ),
        "crossing_closed_loop": _example(
            "The crossing in closed loop: LQR tracking of the plan with an EKF on the beacon "
            "(robot.feedback)",
            scenario("crossing_closed_loop"),
        ),
    }


def world() -> dict[str, Any]:
    lab = scenario("lesson_lab")
    return {"lesson_lab": _example("The lab's obstacles and grid", _world_of(lab))}


def batch() -> dict[str, Any]:
    lab = scenario("lesson_lab")
    candidates = [
        {"id": f"omega={w}", "controls": [[1.0, w]] * len(lab["controls"])}
        for w in (-0.3, 0.0, 0.2)
    ]
    value = {
        "world": _world_of(lab),
        "robot": lab["robot"],
        "candidates": candidates,
        "monte_carlo": {"samples": 2000, "seed": 1},
        "detail": "summary",
    }
    return {"fan": _example("Three turn rates in the lab's world", value)}


def propagate() -> dict[str, Any]:
    lab = {k: v for k, v in scenario("lesson_lab").items() if k not in RISK_ONLY}
    return {"lesson_lab": _example("The lab's belief and beacon", lab)}


def _world_of(body: dict[str, Any]) -> dict[str, Any]:
    return {"obstacles": body.get("obstacles", []), "grids": body.get("grids", [])}
