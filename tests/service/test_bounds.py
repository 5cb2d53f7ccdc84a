"""The trajectory bound a request asks for, grid bounds in responses, and the cost of
the estimators and of Hunter's bound counted before any work."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from occrisk import wire
from occrisk_service.engine import risk as risk_mod
from occrisk_service.engine.errors import LimitExceededError
from occrisk_service.service.evaluate import RiskService

from ..api.conftest import lab_request

EXAMPLES = Path(__file__).parents[2] / "examples"


@pytest.fixture(scope="module")
def service() -> RiskService:
    return RiskService()


def example(name: str) -> dict:
    return json.loads((EXAMPLES / f"{name}.json").read_text())


def test_hunter_is_asked_for_and_never_above_the_union_bound(service):
    body = example("safe_pass")
    union = service.risk(wire.RiskRequest.model_validate(body)).trajectory.p_collision
    body["trajectory_bound"] = "hunter"
    hunter = service.risk(wire.RiskRequest.model_validate(body)).trajectory.p_collision
    assert union.upper_bound_method.startswith("union bound")
    assert hunter.upper_bound_method.startswith("Hunter bound")
    # The pass by the obstacle spans several states: the pairs take a real share off.
    assert hunter.upper_bound < 0.7 * union.upper_bound
    assert hunter.monte_carlo == union.monte_carlo  # nothing else changes


@pytest.mark.parametrize("name", ["lesson_lab", "corridor"])
def test_hunter_with_grids_is_within_one_and_a_half_of_monte_carlo(service, name):
    """The issue's target on the examples with grids. The lab (two obstacles and a map):
    measured 0.70 against 0.49 by Monte Carlo (the union bound: 1.0, its grid alone
    summing to 1.27); the corridor (a turning rectangle between walls, whose per-state
    regions use its bounding disc): 1.0 against 0.83. Both models are nonlinear, so the
    bound is that of the linearized belief; 20,000 samples put the Monte Carlo value
    within 4.5 SE."""
    body = example(name)
    body["trajectory_bound"] = "hunter"
    body["monte_carlo"] = {"samples": 20_000, "seed": 4}
    found = service.risk(wire.RiskRequest.model_validate(body)).trajectory.p_collision
    p = found.monte_carlo
    se = (p * (1.0 - p) / 20_000) ** 0.5
    assert p - 4.5 * se <= found.upper_bound <= 1.5 * (p - 4.5 * se), (found.upper_bound, p)
    if name == "lesson_lab":
        assert found.upper_bound_method.startswith("Hunter bound")
        assert found.upper_bound < 0.75
        # The map's per-state bounds count its blocks of uncertain cells once per state:
        # 0.62 in all (its QMC estimates sum to 0.61), where cell by cell they were 1.27.
        (grid,) = service.risk(wire.RiskRequest.model_validate(body)).grids
        assert sum(grid.p_collision.analytic_upper_bound) < 0.7


def test_hunter_brings_the_pairwise_lower_bound(service):
    """Five obstacles passed in turn: the pairwise lower bound is several times the
    largest single state's, still below the Monte Carlo value (a linear model: the
    Gaussian belief is exact; 4.5 SE), and labelled; the union mode keeps the largest
    term. Measured: 0.041, 0.140 and, with the example's 20,000 samples, 0.200."""
    body = example("slalom")
    body["trajectory_bound"] = "union"
    union = service.risk(wire.RiskRequest.model_validate(body)).trajectory.p_collision
    body["trajectory_bound"] = "hunter"
    found = service.risk(wire.RiskRequest.model_validate(body)).trajectory.p_collision
    assert union.lower_bound_method.startswith("largest single")
    assert found.lower_bound_method.startswith("pairwise lower bound")
    assert union.lower_bound is not None and found.lower_bound is not None
    p = found.monte_carlo
    se = (p * (1.0 - p) / body["monte_carlo"]["samples"]) ** 0.5
    assert 3.0 * union.lower_bound < found.lower_bound <= p + 4.5 * se
    assert p - 4.5 * se <= found.upper_bound < union.upper_bound


def test_the_pairwise_lower_bound_is_skipped_where_it_cannot_win(service, monkeypatch):
    """The lab's map has a state more likely (0.374, a true lower bound) than Hunter's bound
    over its obstacles alone: no pair is integrated there; the slalom integrates them."""
    calls = []
    original = risk_mod.pairwise_lower_bound

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(risk_mod, "pairwise_lower_bound", counted)
    body = example("lesson_lab")
    body["trajectory_bound"] = "hunter"
    body.pop("monte_carlo")
    found = service.risk(wire.RiskRequest.model_validate(body)).trajectory.p_collision
    assert not calls
    assert found.lower_bound_method.startswith("largest single")
    body = example("slalom")
    body.pop("monte_carlo")
    service.risk(wire.RiskRequest.model_validate(body))
    assert calls == [1]


def test_a_batch_candidate_gets_the_hunter_bound_it_gets_alone(service):
    body = example("safe_pass")
    body["trajectory_bound"] = "hunter"
    batch = wire.BatchRequest.model_validate(
        {
            "world": {"obstacles": body["obstacles"], "grids": body.get("grids", [])},
            "robot": body["robot"],
            "monte_carlo": body.get("monte_carlo"),
            "trajectory_bound": "hunter",
            "candidates": [
                {"id": "other", "controls": [[1.0, 0.05]] * len(body["controls"])},
                {"id": "plan", "controls": body["controls"]},
            ],
        }
    )
    found = service.risk_batch(batch).results[1].trajectory.p_collision
    alone_body = copy.deepcopy(body)
    alone_body["sensors"] = []
    alone = service.risk(wire.RiskRequest.model_validate(alone_body)).trajectory.p_collision
    assert found == alone


def test_grids_answer_with_an_interval_and_true_bounds(service):
    answer = service.risk(wire.RiskRequest.model_validate(lab_request()))
    p = answer.grids[0].p_collision
    assert p.analytic_kind == "estimate"
    assert p.analytic_upper_bound is not None and p.analytic_lower_bound is not None
    assert p.analytic_ci95 is not None and p.analytic_bound_method
    for lo, value, hi, (c_lo, c_hi) in zip(
        p.analytic_lower_bound, p.analytic, p.analytic_upper_bound, p.analytic_ci95, strict=True
    ):
        assert lo <= c_lo <= value <= c_hi <= hi


@pytest.mark.parametrize(
    ("change", "term"),
    [
        (
            {"monte_carlo": {"samples": 100_000, "seed": 1, "estimators": ["conditional_qmc"]}},
            "conditional_states",
        ),
        ({"trajectory_bound": "hunter", "controls": [[1.0, 0.0]] * 2000}, "analytic_evaluations"),
    ],
)
def test_the_estimators_and_hunter_are_counted_before_any_work(change, term):
    body = lab_request()
    body.update(change)
    body["grids"] = []
    if "controls" in change:
        body["obstacles"] = [dict(body["obstacles"][0], id=f"o{k}") for k in range(10)]
        body.pop("monte_carlo")
    service = RiskService()
    with pytest.raises(LimitExceededError) as caught:
        service.risk(wire.RiskRequest.model_validate(body))
    assert term in str(caught.value)
    # Without the estimator or the pairs the same request is within the limits.
    body.pop("trajectory_bound", None)
    if "monte_carlo" in body:
        body["monte_carlo"] = {"samples": 1000, "seed": 1}
    assert service.risk(wire.RiskRequest.model_validate(body)).trajectory is not None


def test_a_trajectory_estimate_no_sample_resolved_still_reaches_the_true_lower_bound(service):
    """A point robot (exact Gaussian belief: the analytic bounds are true) whose samples
    all miss the grid: conditional_qmc's trajectory interval is widened by the grid's
    rule-of-three share, so it does not end below the true lower bound."""
    body = {
        "robot": {
            "motion": {"model": "point", "dt": 0.1},
            "belief": {"mean": [0, 0], "cov": [[1e6, 0], [0, 1e6]]},
            "shape": {"type": "circle", "radius": 0.2},
        },
        "controls": [[0, 0]] * 3,
        "obstacles": [
            {
                "id": "o",
                "shape": {"type": "circle", "radius": 0.3},
                "mean": [0, 0],
                "cov": [[1e8, 0], [0, 1e8]],
            }
        ],
        "grids": [
            {
                "id": "g",
                "origin": [-1, -1],
                "resolution": 0.5,
                "width": 4,
                "height": 4,
                "probabilities": [1.0] * 16,
            }
        ],
        "monte_carlo": {"samples": 1000, "seed": 1, "estimators": ["plain", "conditional_qmc"]},
    }
    t = service.risk(wire.RiskRequest.model_validate(body)).trajectory.p_collision
    (estimate,) = t.estimates
    assert t.lower_bound is not None and t.lower_bound > 1e-7
    assert estimate.ci95[1] >= t.lower_bound


def test_the_grid_bounds_stop_at_the_deadline():
    import numpy as np

    from occrisk_service.engine import grid
    from occrisk_service.engine.deadline import Deadline
    from occrisk_service.engine.errors import DeadlineExceededError
    from occrisk_service.engine.shapes import Circle

    g = grid.OccupancyGrid(np.zeros(2), 0.05, 200, 200, np.full(40_000, 0.1))
    mean = np.full((3, 2), 5.0)
    cov = np.broadcast_to(np.eye(2), (3, 2, 2))
    with pytest.raises(DeadlineExceededError):
        grid.gaussian_risk(g, Circle(0.2), mean, cov, deadline=Deadline.after(-1.0))
    assert grid.gaussian_risk(g, Circle(0.2), mean, cov).upper_bound.shape == (3,)


def test_importance_design_points_are_counted_before_any_work():
    body = lab_request()
    body["grids"] = []
    body["controls"] = [[1.0, 0.0]] * 2000
    moving = {
        "type": "constant_velocity",
        "velocity": {"mean": [0.0, 0.5], "cov": [[0.01, 0], [0, 0.01]]},
        "process_noise": [[1e-4, 0], [0, 1e-4]],
    }
    body["obstacles"] = [dict(body["obstacles"][0], id=f"p{k}", motion=moving) for k in range(8)]
    body["monte_carlo"] = {"samples": 10, "seed": 1, "estimators": ["importance"]}
    with pytest.raises(LimitExceededError) as caught:
        RiskService().risk(wire.RiskRequest.model_validate(body))
    assert "importance_setup" in str(caught.value)
