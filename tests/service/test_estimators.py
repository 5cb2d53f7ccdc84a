"""The estimators beyond plain sampling through the service: chosen by
``monte_carlo.estimators``, listed under every object and the trajectory in request
order, the same in a batch as alone, and without "plain" no plain run."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from occrisk import wire
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.service.evaluate import RiskService

from ..api.conftest import lab_request

OTHERS = ["conditional_qmc", "importance"]


@pytest.fixture(scope="module")
def service() -> RiskService:
    return RiskService()


def request_with(estimators: list[str], samples: int = 1024) -> dict:
    body = lab_request()
    body["monte_carlo"] = {"samples": samples, "seed": 5, "estimators": estimators}
    return body


@pytest.fixture(scope="module")
def answer(service: RiskService) -> wire.RiskResponse:
    return service.risk(wire.RiskRequest.model_validate(request_with(["plain", *OTHERS])))


def test_every_object_and_the_trajectory_list_the_estimates_in_request_order(answer):
    series = [o.p_collision for o in answer.obstacles] + [g.p_collision for g in answer.grids]
    for p in series:
        assert [e.name for e in p.estimates] == OTHERS
        for e in p.estimates:
            value, ci = np.array(e.value), np.array(e.ci95)
            assert value.shape == (len(answer.times),) and ci.shape == (len(answer.times), 2)
            assert np.all((0 <= ci[:, 0]) & (ci[:, 0] <= value) & (value <= ci[:, 1]))
            assert np.all(ci[:, 1] <= 1) and e.samples == 1024 and e.method
    trajectory = answer.trajectory.p_collision
    assert [e.name for e in trajectory.estimates] == OTHERS
    for e in trajectory.estimates:
        assert 0 <= e.ci95[0] <= e.value <= e.ci95[1] <= 1
    # The plain estimator keeps its fields.
    assert trajectory.monte_carlo is not None and answer.obstacles[0].p_collision.monte_carlo


def test_estimates_agree_with_plain_sampling_where_both_are_precise(answer):
    """The lab's trajectory probability is ~0.5: every estimator sees the same truth
    (intervals overlap, widened to 4 sigma: the 95% intervals are ~2 sigma)."""
    t = answer.trajectory.p_collision
    assert t.monte_carlo is not None and t.monte_carlo_ci95 is not None
    plain_half = (t.monte_carlo_ci95[1] - t.monte_carlo_ci95[0]) / 2
    for e in t.estimates:
        half = (e.ci95[1] - e.ci95[0]) / 2
        assert abs(e.value - t.monte_carlo) <= 2 * (half + plain_half), e.name


def test_a_batch_candidate_gets_the_estimates_it_gets_alone(service):
    body = request_with(OTHERS, samples=512)
    batch = wire.BatchRequest.model_validate(
        {
            "world": {"obstacles": body["obstacles"], "grids": body["grids"]},
            "robot": body["robot"],
            "monte_carlo": body["monte_carlo"],
            "candidates": [
                {"id": "a", "controls": [[1.0, -0.2]] * 20},
                {"id": "b", "controls": body["controls"]},
            ],
        }
    )
    found = service.risk_batch(batch).results[1]
    alone_body = copy.deepcopy(body)
    alone_body["sensors"] = []
    alone = service.risk(wire.RiskRequest.model_validate(alone_body))
    assert isinstance(found, wire.CandidateRisk)
    assert found.trajectory.p_collision.estimates == alone.trajectory.p_collision.estimates
    assert found.obstacles[0].p_collision.estimates == alone.obstacles[0].p_collision.estimates


def test_without_plain_no_plain_run_and_the_analytic_bound_decides(service):
    answer = service.risk(wire.RiskRequest.model_validate(request_with(["conditional_qmc"], 256)))
    t = answer.trajectory.p_collision
    assert t.monte_carlo is None and t.monte_carlo_upper_bound is None
    assert answer.obstacles[0].p_collision.monte_carlo is None
    assert [e.name for e in t.estimates] == ["conditional_qmc"]
    assert t.decision.source == "upper_bound"
    assert answer.monte_carlo is not None and answer.monte_carlo.samples == 256
    assert answer.belief.monte_carlo is None


def test_a_closed_loop_robot_is_refused_by_the_other_estimators(service):
    body = request_with(["plain", "importance"], 256)
    body["robot"]["feedback"] = {
        "gain": "lqr",
        "state_cost": [[4, 0, 0], [0, 4, 0], [0, 0, 1]],
        "control_cost": [[1, 0], [0, 1]],
    }
    with pytest.raises(InvalidInputError) as caught:
        service.risk(wire.RiskRequest.model_validate(body))
    assert caught.value.loc == ("body", "monte_carlo", "estimators")
    assert "open-loop" in caught.value.message
