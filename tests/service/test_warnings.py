"""Warnings that catch a wrong scenario: each fires on the mistake it names, names the
field, and stays silent on a sound scenario (the numbers never change)."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from occrisk import wire
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.intervals import clopper_pearson_upper
from occrisk_service.service.evaluate import RiskService
from occrisk_service.service.warnings import samples_needed

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def service() -> RiskService:
    return RiskService()


def circle_robot(**extra) -> dict:
    robot = {
        "motion": {"model": "unicycle", "dt": 0.1},
        "belief": {"mean": [0.0, 0.0, 0.0], "cov": np.diag([1e-4, 1e-4, 1e-4]).tolist()},
        "process_noise": np.diag([1e-5, 1e-5, 1e-5]).tolist(),
        "shape": {"type": "circle", "radius": 0.2},
    }
    robot.update(extra)
    return robot


def request(**fields) -> wire.RiskRequest:
    body = {"robot": circle_robot(), "controls": [[1.0, 0.0]] * 20, **fields}
    return wire.RiskRequest.model_validate(body)


def codes(response) -> list[str]:
    return [w.code for w in response.warnings]


def obstacle(mean, radius=0.3, cov=None, id="o") -> dict:
    return {
        "id": id,
        "shape": {"type": "circle", "radius": radius},
        "mean": list(mean),
        "cov": cov or [[0.01, 0.0], [0.0, 0.01]],
    }


def test_a_sound_scenario_has_no_warnings(service):
    response = service.risk(
        request(obstacles=[obstacle([1.0, 1.5])], monte_carlo={"samples": 2000, "seed": 1})
    )
    assert response.trajectory.p_collision.monte_carlo_upper_bound < 0.01
    assert response.warnings == []


def test_the_safe_example_is_safe_and_has_no_warnings(service):
    body = json.loads((EXAMPLES / "safe_pass.json").read_text())
    response = service.risk(wire.RiskRequest.model_validate(body))
    assert response.warnings == []
    assert response.trajectory.p_collision.decision.value < body["threshold"]


def test_start_inside_an_obstacle(service):
    response = service.risk(request(obstacles=[obstacle([0.05, 0.0], id="pillar")]))
    (w,) = response.warnings
    assert w.code == "start_in_collision"
    assert "pillar" in w.msg
    assert w.loc == ["body", "robot", "belief", "mean"]
    assert response.obstacles[0].p_collision.analytic[0] > 0.5  # the number is unchanged


@pytest.mark.parametrize(
    ("field", "cov", "loc"),
    [
        ("belief", np.diag([1e-4, 1e-4, 16.0]), ["body", "robot", "belief", "cov"]),
        ("process_noise", np.diag([1e-6, 1e-6, 10.0]), ["body", "robot", "process_noise"]),
        ("belief", np.diag([25.0, 1e-4, 1e-4]), ["body", "robot", "belief", "cov"]),
    ],
)
def test_implausible_variances(service, field, cov, loc):
    robot = circle_robot()
    if field == "belief":
        robot["belief"]["cov"] = cov.tolist()
    else:
        robot[field] = cov.tolist()
    response = service.risk(
        wire.RiskRequest.model_validate({"robot": robot, "controls": [[1.0, 0.0]] * 10})
    )
    assert codes(response) == ["implausible_variance"]
    assert response.warnings[0].loc == loc


def test_a_heading_variance_just_below_pi_squared_passes(service):
    robot = circle_robot()
    robot["belief"]["cov"] = np.diag([1e-4, 1e-4, 0.99 * math.pi**2]).tolist()
    body = {"robot": robot, "controls": [[1.0, 0.0]] * 10}
    assert service.risk(wire.RiskRequest.model_validate(body)).warnings == []


def test_an_obstacle_spread_over_more_than_the_scene(service):
    response = service.risk(
        request(obstacles=[obstacle([1.0, 2.0], cov=[[400.0, 0.0], [0.0, 1.0]])])
    )
    assert codes(response) == ["implausible_variance"]
    assert response.warnings[0].loc == ["body", "obstacles", 0, "cov"]


def corridor_grid(unknown_on_path: bool) -> dict:
    """A 4 x 2 m map at 0.1 m: walls at y = +-0.8, free inside, and (optionally) a
    block of unknown cells across the path at x in [1.0, 1.4]."""
    width, height = 40, 20
    occupancy = np.zeros((height, width), dtype=int)
    occupancy[0, :] = occupancy[-1, :] = 100
    if unknown_on_path:
        occupancy[5:15, 10:14] = -1
    return {
        "id": "map",
        "origin": [0.0, -1.0],
        "resolution": 0.1,
        "width": width,
        "height": height,
        "occupancy": occupancy.ravel().tolist(),
    }


def test_unknown_cells_that_carry_the_risk(service):
    response = service.risk(request(grids=[corridor_grid(True)]))
    assert codes(response) == ["unknown_cells_dominate"]
    assert response.warnings[0].loc == ["body", "grids", 0, "unknown_probability"]
    assert max(response.grids[0].p_collision.analytic) > 0.4
    assert service.risk(request(grids=[corridor_grid(False)])).warnings == []


def test_too_few_samples_to_decide(service):
    response = service.risk(
        request(obstacles=[obstacle([1.0, 1.5])], monte_carlo={"samples": 100, "seed": 3})
    )
    assert response.trajectory.p_collision.monte_carlo == 0
    (w,) = response.warnings
    assert w.code == "monte_carlo_inconclusive"
    assert w.loc == ["body", "monte_carlo", "samples"]
    # 0 hits in n: the one-sided 95% bound 1 - 0.05^(1/n) falls below 0.01 at n >= 299.
    assert "299" in w.msg or "300" in w.msg or "301" in w.msg or "302" in w.msg


@pytest.mark.parametrize("p_hat", [0.0, 0.002, 0.009])
def test_samples_needed_is_where_the_exact_bound_crosses(p_hat):
    n = samples_needed(p_hat, 0.01, 0.95)
    assert n is not None

    def upper(m: float) -> float:
        return float(clopper_pearson_upper(p_hat * m, m, 0.95))

    assert upper(n) < 0.01 <= upper(0.98 * n)
    if p_hat == 0:  # closed form: 1 - 0.05^(1/n) < 0.01
        assert n >= math.log(0.05) / math.log(0.99) > 0.98 * n


def test_no_sample_count_settles_an_estimate_above_the_threshold():
    assert samples_needed(0.02, 0.01, 0.95) is None


def test_linearization_breaking_down(service):
    # Heading sd 1 rad over a 3 m run: the sampled positions lie on an arc of radius 3,
    # the linearized Gaussian on the line x = 3; an obstacle at (0, 3) is reached only by
    # the arc (P ~ 0.02), never by the linearized belief.
    robot = circle_robot()
    robot["belief"]["cov"] = np.diag([1e-6, 1e-6, 1.0]).tolist()
    body = {
        "robot": robot,
        "controls": [[1.0, 0.0]] * 30,
        "obstacles": [obstacle([0.0, 3.0], radius=0.1, cov=[[1e-4, 0], [0, 1e-4]])],
        "monte_carlo": {"samples": 20000, "seed": 5},
    }
    response = service.risk(wire.RiskRequest.model_validate(body))
    assert response.belief.method == "linearized"
    assert codes(response) == ["analytic_disagrees"]
    assert response.warnings[0].loc == ["body", "obstacles", 0]
    assert "linearized" in response.warnings[0].msg


def test_warnings_name_batch_paths(service):
    body = {
        "world": {"obstacles": [obstacle([0.05, 0.0], id="pillar")]},
        "robot": circle_robot(),
        "candidates": [{"id": "a", "controls": [[1.0, 0.0]] * 5}],
        "detail": "summary",
    }
    (result,) = service.risk_batch(wire.BatchRequest.model_validate(body)).results
    assert [w.code for w in result.warnings] == ["start_in_collision"]
    assert result.warnings[0].loc == ["body", "robot", "belief", "mean"]
    body["candidates"][0]["robot"] = copy.deepcopy(body["robot"])
    body["world"]["obstacles"][0]["cov"] = [[400.0, 0.0], [0.0, 1.0]]
    body["world"]["obstacles"][0]["mean"] = [3.0, 3.0]
    (result,) = service.risk_batch(wire.BatchRequest.model_validate(body)).results
    assert result.warnings[0].loc == ["body", "world", "obstacles", 0, "cov"]


def test_propagate_warns_about_variances_too(service):
    robot = circle_robot()
    robot["belief"]["cov"] = np.diag([1e-4, 1e-4, 16.0]).tolist()
    response = service.propagate(
        wire.PropagateRequest.model_validate({"robot": robot, "controls": [[1.0, 0.0]] * 5})
    )
    assert [w.code for w in response.warnings] == ["implausible_variance"]


def test_process_noise_rate_is_per_second(service):
    dt = 0.05
    rate = np.diag([0.02, 0.01, 0.004])
    base = circle_robot(motion={"model": "unicycle", "dt": dt})
    by_rate = {**base, "process_noise": None, "process_noise_rate": rate.tolist()}
    by_step = {**base, "process_noise": (rate * dt).tolist()}
    answers = [
        service.risk(
            wire.RiskRequest.model_validate(
                {
                    "robot": r,
                    "controls": [[1.0, 0.1]] * 8,
                    "monte_carlo": {"samples": 256, "seed": 2},
                }
            )
        )
        for r in (by_rate, by_step)
    ]
    assert answers[0].belief.cov == answers[1].belief.cov
    assert answers[0].belief.monte_carlo == answers[1].belief.monte_carlo


def test_process_noise_given_both_ways_is_refused(service):
    robot = circle_robot(process_noise_rate=np.eye(3).tolist())
    with pytest.raises(InvalidInputError) as info:
        service.risk(wire.RiskRequest.model_validate({"robot": robot, "controls": [[1.0, 0.0]]}))
    assert info.value.loc == ("body", "robot", "process_noise_rate")


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
def test_the_crop_of_the_unknown_cells_check_changes_no_probability(yaw):
    from occrisk_service.engine import grid as grid_mod
    from occrisk_service.engine.shapes import rectangle
    from occrisk_service.service.warnings import _crop, _window

    rng = np.random.default_rng(4)
    p = np.where(rng.random((150, 200)) < 0.2, rng.random((150, 200)), 0.0)
    full = grid_mod.OccupancyGrid(np.array([1.0, -2.0]), 0.1, 200, 150, p, yaw=yaw)
    mean = full.origin + np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]) @ [
        9.0,
        7.0,
    ]
    pose_mean = np.array([[*mean, 0.4]])
    pose_cov = np.diag([0.04, 0.02, 0.05])[None]
    shape = rectangle(0.5, 0.3, 0.0)
    reach = 8 * 0.2 + 0.3 + 0.1
    window = _window(full, mean, reach)
    cropped = _crop(full, p[window[0]], window)
    assert cropped.n_cells < full.n_cells / 4
    np.testing.assert_allclose(
        grid_mod.p_collision_gaussian(cropped, shape, pose_mean, pose_cov),
        grid_mod.p_collision_gaussian(full, shape, pose_mean, pose_cov),
        rtol=1e-12,
        atol=1e-15,
    )


def test_a_process_noise_rate_warning_names_the_rate(service):
    robot = circle_robot(process_noise=None, process_noise_rate=np.diag([1e4, 1e4, 1.0]).tolist())
    response = service.risk(
        wire.RiskRequest.model_validate({"robot": robot, "controls": [[1.0, 0.0]] * 10})
    )
    (w,) = response.warnings
    assert w.code == "implausible_variance"
    assert w.loc == ["body", "robot", "process_noise_rate"]
    assert "process_noise_rate x dt" in w.msg
