"""Errors raised while the engine assesses a request name the field the client sent:
inside an inline world, inside a candidate's own robot, inside a track standing in for
an omitted covariance."""

from __future__ import annotations

import copy

import pytest

from occrisk import wire
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.service.evaluate import RiskService

from ..api.conftest import lab_request

TRACK = {"type": "track", "mean": [[1.5, 0.6]] * 5, "cov": [[[0.01, 0], [0, 0.01]]] * 5}


def refused(call, body, model) -> tuple:
    with pytest.raises(InvalidInputError) as info:
        call(model.model_validate(body))
    return info.value.loc


def test_an_engine_error_inside_an_inline_world_names_the_world():
    body = lab_request()
    body["world"] = {"obstacles": body.pop("obstacles"), "grids": body.pop("grids")}
    body["world"]["obstacles"][0]["motion"] = TRACK  # 5 entries for 21 states
    loc = refused(RiskService().risk, body, wire.RiskRequest)
    assert loc == ("body", "world", "obstacles", 0, "motion", "mean")


def test_an_engine_error_in_a_candidates_own_robot_names_that_robot():
    body = lab_request()
    own = copy.deepcopy(body["robot"])
    own["feedback"] = {"gain": [[[0, 0, 0], [0, 0, 0]]] * 3}  # 3 gains for 20 controls
    batch = {
        "world": {"obstacles": body["obstacles"]},
        "robot": body["robot"],
        "candidates": [
            {"id": "a", "controls": body["controls"]},
            {"id": "b", "controls": body["controls"], "robot": own},
        ],
    }
    loc = refused(RiskService().risk_batch, batch, wire.BatchRequest)
    assert loc[:4] == ("body", "candidates", 1, "robot")
    assert "feedback" in loc


def test_a_world_error_in_a_batch_says_which_candidate_met_it():
    body = lab_request()
    obstacles = copy.deepcopy(body["obstacles"])
    track = copy.deepcopy(TRACK)
    track["mean"], track["cov"] = (
        track["mean"] * 2 + [[1.5, 0.6]],
        track["cov"] * 2 + [[[0.01, 0], [0, 0.01]]],
    )  # 11 entries: right for 10 controls, not for 20
    obstacles[0]["motion"] = track
    obstacles[0]["mean"], obstacles[0]["cov"] = [1.5, 0.6], [[0.01, 0], [0, 0.01]]
    batch = {
        "world": {"obstacles": obstacles},
        "robot": body["robot"],
        "candidates": [
            {"id": "short", "controls": body["controls"][:10]},
            {"id": "long", "controls": body["controls"]},
        ],
    }
    with pytest.raises(InvalidInputError) as info:
        RiskService().risk_batch(wire.BatchRequest.model_validate(batch))
    assert info.value.loc == ("body", "world", "obstacles", 0, "motion", "mean")
    assert "'long'" in info.value.message


def test_a_bad_first_track_covariance_is_the_tracks():
    body = lab_request()
    obstacle = body["obstacles"][0]
    del obstacle["mean"], obstacle["cov"]
    obstacle["motion"] = {
        "type": "track",
        "mean": [[1.5, 0.6]] * 21,
        "cov": [[[0.01, 0.02], [0.02, 0.01]]] * 21,  # not positive semi-definite
    }
    loc = refused(RiskService().risk, body, wire.RiskRequest)
    assert loc == ("body", "obstacles", 0, "motion", "cov", 0)
