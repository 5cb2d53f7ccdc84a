"""The cost model: terms grow as the work does, and the dominant one is named."""

from __future__ import annotations

import numpy as np
import pytest

from occrisk_service.engine.cost import (
    CELL_EDGE_WEIGHT,
    DISC_UNITS,
    LOWER_PAIR_UNITS,
    PAIR_OVERHEAD,
    PAIR_UNITS,
    SECONDS_PER_UNIT,
    WorkEstimate,
    work_estimate,
)
from occrisk_service.engine.grid import GAUSSIAN_DEFAULT_POINTS, OccupancyGrid, candidate_count
from occrisk_service.engine.shapes import Circle, rectangle

CIRCLE, ROBOT = Circle(0.3), Circle(0.2)


def estimate(samples=1000, steps=20, obstacles=(CIRCLE,), grids=(), shape=ROBOT):
    return work_estimate(
        shape, steps=steps, state_dim=3, samples=samples, obstacles=obstacles, grids=grids
    )


def grid(resolution: float) -> OccupancyGrid:
    return OccupancyGrid(np.zeros(2), resolution, 4, 4, np.zeros(16))


@pytest.mark.parametrize(
    ("change", "term", "factor"),
    [
        ({"samples": 2000}, "sample_states", 2.0),
        ({"samples": 2000}, "collision_tests", 2.0),
        ({"steps": 41}, "sample_states", 2.0),
        ({"steps": 41}, "analytic_evaluations", 2.0),
        ({"obstacles": (Circle(0.3),) * 2}, "collision_tests", 2.0),
        ({"obstacles": (Circle(0.3),) * 2}, "analytic_evaluations", 2.0),
    ],
)
def test_terms_are_linear_in_samples_states_and_objects(change, term, factor):
    assert estimate(**change).terms[term] == pytest.approx(factor * estimate().terms[term])


def test_polygons_cost_more_than_circles():
    circles = estimate()
    boxes = estimate(shape=rectangle(0.5, 0.3), obstacles=(rectangle(0.4, 0.4),))
    assert boxes.terms["collision_tests"] > 5 * circles.terms["collision_tests"]
    assert boxes.terms["analytic_evaluations"] > 10 * circles.terms["analytic_evaluations"]


def test_units_follow_the_documented_counts():
    """Pairs: (1 + k_r)(1 + k_o) + PAIR_OVERHEAD; a disc DISC_UNITS; a polygon cell test
    1 + CELL_EDGE_WEIGHT x its edges (1 for a circle)."""
    samples, states = 1000, 21
    circles = estimate()
    assert circles.terms["collision_tests"] == samples * states * (1 + PAIR_OVERHEAD)
    assert circles.terms["analytic_evaluations"] == states * DISC_UNITS
    rect = rectangle(0.5, 0.3)
    boxes = estimate(shape=rect, obstacles=(rectangle(0.4, 0.4),))
    assert boxes.terms["collision_tests"] == samples * states * (5 * 5 + PAIR_OVERHEAD)
    g = grid(0.05)
    per_pose = {
        shape: estimate(shape=shape, grids=(g,)).terms["grid_cell_tests"]
        / (candidate_count(g, shape) * states * (GAUSSIAN_DEFAULT_POINTS + samples))
        for shape in (ROBOT, rect)
    }
    assert per_pose[ROBOT] == 1.0
    assert per_pose[rect] == 1.0 + 4 * CELL_EDGE_WEIGHT


@pytest.mark.parametrize(("obstacles", "moving", "pool"), [(1, 0, 12), (3, 0, 12), (1, 1, 0)])
def test_pair_bounds_count_hunter_pairs_and_the_lower_bound_pool(obstacles, moving, pool):
    """With the pairwise bounds: PAIR_UNITS per consecutive pair and static obstacle, and
    LOWER_PAIR_UNITS per pair of the lower bound's pool (min(12, states x static
    obstacles) events; a moving obstacle takes part in neither)."""
    steps, shapes = 20, (CIRCLE,) * obstacles
    plain, paired = (
        work_estimate(
            ROBOT,
            steps=steps,
            state_dim=3,
            samples=0,
            obstacles=shapes,
            grids=(),
            moving_obstacles=moving,
            pair_bounds=flag,
        ).terms["analytic_evaluations"]
        for flag in (False, True)
    )
    hunter = steps * PAIR_UNITS * (obstacles - moving)
    assert paired - plain == hunter + LOWER_PAIR_UNITS * (pool * (pool - 1) // 2)


def test_fine_grids_dominate_and_tiny_cells_are_infinite_work():
    fine = estimate(grids=(grid(0.005),))
    assert fine.dominant() == "grid_cell_tests"
    assert fine.seconds() > estimate(grids=(grid(0.05),)).seconds()
    assert estimate(grids=(grid(1e-308),)).seconds() == float("inf")


def test_estimates_add_term_by_term():
    a, b = estimate(), estimate(samples=0)
    total = a + b
    assert total.terms["sample_states"] == a.terms["sample_states"]
    assert total.seconds() == pytest.approx(a.seconds() + b.seconds())
    assert (WorkEstimate() + a).terms == a.terms
    assert set(a.terms) == set(SECONDS_PER_UNIT)


def test_returned_samples_count_as_response_numbers():
    from occrisk_service.engine.cost import work_estimate
    from occrisk_service.engine.shapes import Circle

    kw = dict(steps=20, state_dim=3, samples=1000, obstacles=[Circle(0.3)], grids=[])
    plain = work_estimate(Circle(0.2), **kw).terms["response_numbers"]
    more = work_estimate(Circle(0.2), returned_samples=50, **kw).terms["response_numbers"]
    assert more - plain == 50 * 21 * (3 + 1)  # states and a first collision per trajectory
