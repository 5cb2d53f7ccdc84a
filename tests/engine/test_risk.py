"""Collision probabilities end to end in the engine: Monte Carlo against exact
analytic values, static-world semantics (the sampled-pose collision tests themselves,
against FCL: test_geometry.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from occrisk_service.engine import risk
from occrisk_service.engine.motion import PointModel, Unicycle
from occrisk_service.engine.obstacles import Obstacle
from occrisk_service.engine.shapes import Circle, Polygon, rectangle

from ..conftest import assert_within_se, uncertainty


def binomial_se(p: np.ndarray, n: int) -> np.ndarray:
    # Floor at 1/n so that p = 0 against a tiny exact value is not a false alarm.
    return np.sqrt(np.maximum(p * (1 - p), 1.0 / n) / n)


def point_robot(**kw) -> risk.Robot:
    return risk.Robot(PointModel(dt=0.1), uncertainty(2, 2, **kw), Circle(0.25))


def test_monte_carlo_matches_exact_analytic_for_a_linear_model():
    robot = point_robot(
        cov0=np.diag([0.01, 0.02]),
        process_noise=np.diag([2e-3, 1e-3]),
        control_noise=np.diag([0.05, 0.02]),
    )
    obstacle = Obstacle("o", Circle(0.3), np.array([1.0, 0.1]), np.diag([0.02, 0.01]))
    controls = np.tile([1.0, 0.0], (20, 1))
    n = 20_000
    report = risk.assess(
        robot, controls, world=risk.World((obstacle,)), monte_carlo=risk.MonteCarloOptions(n, 3)
    )
    p = report.obstacles[0].p_collision
    assert p.analytic_kind == "exact" and report.belief.exact
    assert p.monte_carlo is not None
    assert p.analytic.max() > 0.3  # the test passes through the obstacle
    assert_within_se(p.monte_carlo, p.analytic, binomial_se(p.analytic, n))
    t = report.trajectory
    assert t.lower_bound == pytest.approx(p.analytic.max())
    assert t.monte_carlo_ci95 is not None and t.monte_carlo is not None
    assert t.monte_carlo_ci95[1] >= t.lower_bound
    assert t.monte_carlo <= t.upper_bound


def test_static_obstacle_and_still_robot_trajectory_equals_single_state_probability():
    """The obstacle centre is drawn once per trajectory: a robot that does not move
    collides over the whole trajectory exactly when it collides at t = 0."""
    robot = point_robot()
    obstacle = Obstacle("o", Circle(0.3), np.array([0.6, 0.0]), np.diag([0.04, 0.04]))
    controls = np.zeros((30, 2))
    n = 20_000
    report = risk.assess(
        robot, controls, world=risk.World((obstacle,)), monte_carlo=risk.MonteCarloOptions(n, 5)
    )
    p = report.obstacles[0].p_collision
    single = float(p.analytic[0])
    assert np.allclose(p.analytic, single)
    assert p.monte_carlo is not None and np.all(p.monte_carlo == p.monte_carlo[0])
    traj = report.trajectory.monte_carlo
    assert traj is not None
    assert traj == p.monte_carlo[0]
    assert_within_se(traj, single, binomial_se(np.array(single), n))
    rerolled = 1 - (1 - single) ** 31
    assert abs(traj - rerolled) > 20 * binomial_se(np.array(single), n)


SHAPES = {
    "circle": Circle(0.3),
    "rectangle": rectangle(0.6, 0.25, yaw=0.4),
    "triangle": Polygon(np.array([[0.3, 0.0], [-0.2, 0.25], [-0.1, -0.3]])),
    "offset square": Polygon(np.array([[0.1, 0.1], [0.5, 0.1], [0.5, 0.5], [0.1, 0.5]])),
}


@pytest.mark.parametrize("obstacle_shape", ["rectangle", "triangle"])
def test_bounding_circle_bounds_contain_the_monte_carlo_estimate(obstacle_shape):
    model = Unicycle(dt=0.1)
    unc = uncertainty(
        3,
        2,
        cov0=np.diag([0.02, 0.02, 0.05]),
        process_noise=np.diag([1e-3, 1e-3, 1e-3]),
        parameter_mean=np.ones(2),
        parameter_cov=np.zeros((2, 2)),
    )
    robot = risk.Robot(model, unc, rectangle(0.5, 0.3))
    obstacle = Obstacle("o", SHAPES[obstacle_shape], np.array([1.2, 0.3]), np.diag([0.01, 0.01]))
    n = 5_000
    report = risk.assess(
        robot,
        np.tile([1.0, 0.3], (20, 1)),
        world=risk.World((obstacle,)),
        monte_carlo=risk.MonteCarloOptions(n, 6),
    )
    p = report.obstacles[0].p_collision
    assert p.analytic_kind == "upper_bound"
    assert p.monte_carlo is not None and p.analytic_lower_bound is not None
    se = binomial_se(p.monte_carlo, n)
    assert p.monte_carlo.max() > 0.1  # the bounds are tested where they matter
    assert np.all(p.analytic >= p.monte_carlo - 4 * se)
    assert np.all(p.analytic_lower_bound <= p.monte_carlo + 4 * se)
    assert np.all(p.analytic_lower_bound <= p.analytic)


@pytest.mark.parametrize(
    ("robot_shape", "obstacle_shape", "kind"),
    [
        ("rectangle", "triangle", "exact"),
        ("triangle", "rectangle", "exact"),
        ("circle", "rectangle", "upper_bound"),
        ("rectangle", "circle", "upper_bound"),
    ],
)
def test_non_turning_robot_region_integrals_match_monte_carlo(robot_shape, obstacle_shape, kind):
    """A point-model robot does not turn: the collision region is the Minkowski sum,
    integrated exactly (polygons) or bracketed within ~1e-3 (a disc involved)."""
    robot = risk.Robot(
        PointModel(dt=0.1),
        uncertainty(2, 2, cov0=np.diag([0.02, 0.01]), process_noise=np.diag([1e-3, 2e-3])),
        SHAPES[robot_shape],
    )
    obstacle = Obstacle("o", SHAPES[obstacle_shape], np.array([1.0, 0.15]), np.diag([0.01, 0.02]))
    n = 20_000
    report = risk.assess(
        robot,
        np.tile([1.0, 0.0], (20, 1)),
        world=risk.World((obstacle,)),
        monte_carlo=risk.MonteCarloOptions(n, 8),
    )
    p = report.obstacles[0].p_collision
    assert p.analytic_kind == kind
    assert p.monte_carlo is not None and p.analytic.max() > 0.2
    se = binomial_se(p.analytic, n)
    if kind == "exact":
        assert_within_se(p.monte_carlo, p.analytic, se)
    else:
        assert p.analytic_lower_bound is not None
        assert np.all(p.analytic - p.analytic_lower_bound < 5e-3)
        assert np.all(p.monte_carlo <= p.analytic + 4 * se)
        assert np.all(p.monte_carlo >= p.analytic_lower_bound - 4 * se)


def test_trajectory_bounds_bracket_monte_carlo_with_grids_and_label_linearization():
    """The trajectory upper bound takes each grid by its true per-state upper bound, so it
    stays a bound; for a nonlinear model every method says the belief is linearized."""
    from occrisk_service.engine.grid import OccupancyGrid

    probabilities = np.zeros((20, 20))
    probabilities[13:15, 10:14] = 0.9  # a block beside the path (y 0.3..0.5)
    grid = risk.Grid("map", OccupancyGrid(np.array([-1.0, -1.0]), 0.1, 20, 20, probabilities))
    model = Unicycle(dt=0.1)
    unc = uncertainty(
        3,
        2,
        cov0=np.diag([0.01, 0.01, 0.01]),
        process_noise=np.diag([1e-4, 1e-4, 1e-3]),
        parameter_mean=np.ones(2),
        parameter_cov=np.zeros((2, 2)),
    )
    robot = risk.Robot(model, unc, Circle(0.15))
    obstacle = Obstacle("o", Circle(0.2), np.array([0.9, -0.5]), np.diag([0.01, 0.01]))
    n = 10_000
    report = risk.assess(
        robot,
        np.tile([0.8, 0.0], (5, 1)),
        world=risk.World((obstacle,), (grid,)),
        monte_carlo=risk.MonteCarloOptions(n, 9),
    )
    t = report.trajectory
    assert t.monte_carlo is not None and 0.05 < t.monte_carlo < 0.9
    se = np.sqrt(t.monte_carlo * (1 - t.monte_carlo) / n)
    assert t.upper_bound < 1.0  # informative
    assert t.monte_carlo <= t.upper_bound + 4 * se
    assert t.lower_bound is not None and t.lower_bound <= t.monte_carlo + 4 * se
    methods = [report.obstacles[0].p_collision.analytic_method]
    methods += [report.grids[0].p_collision.analytic_method, t.upper_bound_method]
    assert all("linearized" in m for m in methods)
    grid_p = report.grids[0].p_collision
    assert grid_p.analytic_upper_bound is not None and grid_p.analytic_lower_bound is not None
    assert np.all(grid_p.analytic_lower_bound <= grid_p.analytic)
    assert np.all(grid_p.analytic <= grid_p.analytic_upper_bound)
    assert t.upper_bound >= float(np.max(grid_p.analytic_upper_bound))


def _sampled_world() -> risk.World:
    """Two overlapping circles (one with an uncertain centre) across the path, so that
    some trajectories meet both at the same first state, and a wall of certainly
    occupied cells further on."""
    from occrisk_service.engine.grid import OccupancyGrid

    p = np.zeros((10, 30))
    p[:, 19:22] = 1.0  # x in [0.9, 1.2), every y of the grid (y in [-0.5, 0.5))
    grid = OccupancyGrid(np.array([-0.5, -0.5]), 0.1, 30, 10, p)
    return risk.World(
        (
            Obstacle("a", Circle(0.15), np.array([0.5, 0.12]), np.zeros((2, 2))),
            Obstacle("b", Circle(0.15), np.array([0.5, -0.05]), np.diag([0.004, 0.004])),
        ),
        (risk.Grid("wall", grid),),
    )


def _brute_force_hits(states, world, radius, seed):
    """hit[s, t, k] of trajectory s at state t with object k (world order), by direct
    geometry: distances to each obstacle's centre, drawn once per trajectory from its own
    stream, and to each certainly occupied cell (closed sets: touching counts)."""
    from occrisk_service.engine.gaussian import covariance_factor
    from occrisk_service.engine.streams import OBSTACLE, Streams

    n = states.shape[0]
    xy = states[..., :2]
    columns = []
    for o in world.obstacles:
        z = Streams(seed).standard_normal(OBSTACLE, 0, n, 2, o.id)
        centre = o.mean + z @ covariance_factor(o.cov).T
        gap = np.linalg.norm(xy - centre[:, None, :], axis=-1)
        columns.append(gap <= radius + o.shape.radius)
    for g in world.grids:
        grid = g.grid
        hit = np.zeros(xy.shape[:2], dtype=bool)
        for j, i in zip(*np.nonzero(grid.probabilities == 1.0), strict=True):
            lo = grid.origin + grid.resolution * np.array([i, j])
            nearest = np.clip(xy, lo, lo + grid.resolution)
            hit |= np.linalg.norm(xy - nearest, axis=-1) <= radius
        columns.append(hit)
    return np.stack(columns, axis=-1)


def test_returned_trajectories_and_first_collisions_match_a_brute_force_check():
    robot = risk.Robot(
        PointModel(dt=0.1),
        uncertainty(2, 2, cov0=np.diag([0.002, 0.03]), process_noise=np.diag([1e-4, 4e-4])),
        Circle(0.05),
    )
    world = _sampled_world()
    n = 700
    report = risk.assess(
        robot,
        np.tile([1.0, 0.0], (15, 1)),
        world=world,
        monte_carlo=risk.MonteCarloOptions(n, 21, return_samples=n),
    )
    mc = report.monte_carlo
    assert mc is not None and mc.trajectories is not None
    assert mc.trajectories.shape == (n, 16, 2) and len(mc.first_collisions) == n
    hits = _brute_force_hits(mc.trajectories, world, 0.05, 21)
    ids = ["a", "b", "wall"]
    expected = []
    for h in hits:
        states = np.flatnonzero(h.any(axis=1))
        if states.size == 0:
            expected.append(None)
        else:
            t = int(states[0])
            expected.append((t, ids[int(np.flatnonzero(h[t])[0])]))  # first in world order
    assert mc.first_collisions == expected
    # Every case occurs: no collision, each object first, and ties at the first state.
    firsts = {f[1] for f in expected if f is not None}
    ties = sum(h[f[0]].sum() > 1 for h, f in zip(hits, expected, strict=True) if f is not None)
    assert None in expected and firsts == set(ids) and ties > 0
    # The trajectories are those the counts came from: the same counts by brute force.
    series = [o.p_collision.monte_carlo for o in report.obstacles]
    series += [g.p_collision.monte_carlo for g in report.grids]
    for k, fraction in enumerate(series):
        assert fraction is not None
        np.testing.assert_array_equal(np.rint(fraction * n), hits[..., k].sum(axis=0))
    assert report.trajectory.monte_carlo == sum(f is not None for f in expected) / n


def test_returning_samples_changes_no_other_number(monkeypatch):
    from .test_batch import assert_same

    model = Unicycle(dt=0.1)
    robot = risk.Robot(
        model,
        uncertainty(
            3,
            2,
            cov0=np.diag([0.002, 0.03, 0.01]),
            process_noise=np.diag([1e-4, 4e-4, 1e-3]),
            parameter_mean=np.ones(2),
            parameter_cov=np.diag([0.01, 0.0]),
        ),
        Circle(0.05),
    )
    monkeypatch.setattr(risk, "CHUNK_STATES", 1)  # 256 samples per chunk: K spans three
    controls = np.tile([1.0, 0.1], (12, 1))

    def run(k: int) -> risk.RiskReport:
        options = risk.MonteCarloOptions(800, 4, return_samples=k)
        return risk.assess(robot, controls, _sampled_world(), monte_carlo=options)

    plain, few, many = run(0), run(5), run(600)
    assert plain.monte_carlo is not None and plain.monte_carlo.trajectories is None
    assert plain.monte_carlo.first_collisions == []
    for report in (few, many):
        mc = report.monte_carlo
        assert mc is not None and mc.trajectories is not None
        stripped = dataclasses.replace(mc, trajectories=None, first_collisions=[])
        assert_same(dataclasses.replace(report, monte_carlo=stripped), plain)
    assert few.monte_carlo is not None and many.monte_carlo is not None
    assert few.monte_carlo.trajectories is not None and many.monte_carlo.trajectories is not None
    # The first K trajectories, whatever K: a prefix of the run.
    np.testing.assert_array_equal(few.monte_carlo.trajectories, many.monte_carlo.trajectories[:5])
    assert few.monte_carlo.first_collisions == many.monte_carlo.first_collisions[:5]


@pytest.mark.parametrize(
    ("samples", "keep", "field"),
    [(10, 11, "return_samples"), (10, -1, "return_samples"), (0, 0, "samples")],
)
def test_monte_carlo_options_name_the_bad_field(samples, keep, field):
    from occrisk_service.engine.errors import InvalidInputError

    with pytest.raises(InvalidInputError) as info:
        risk.MonteCarloOptions(samples, 1, return_samples=keep)
    assert info.value.loc == ("monte_carlo", field)
