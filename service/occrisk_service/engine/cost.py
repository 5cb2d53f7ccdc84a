"""The cost model: how much work a risk evaluation will do, counted before doing it.

Each term counts one kind of work in its own unit, and each unit has a measured cost
in seconds on one core of the reference machine (2-core x86_64, numpy 2; ``make
bench`` prints the measurements behind these constants). The service refuses a
request whose estimated time exceeds its limit and names the dominant term.

Terms, for T controls, N Monte Carlo samples, n state components:

- ``sample_states``: N (T+1) n numbers of sampled states (simulation and moments);
- ``collision_tests``: N (T+1) sum over obstacles of (1 + k_r)(1 + k_o) +
  :data:`PAIR_OVERHEAD`, with k the vertex count of a polygon (0 for a circle): the
  vectorized exact tests, plus the work of a pair that does not grow with the vertices
  (centre draw, distance, counting; a circle pair measures ~3 units, not 1). With a
  non-convex shape k is that of the convex hull, plus f times the units of the
  convex-part pairs tested (:func:`geometry.part_plan`) on the poses whose hulls meet;
  plus :data:`MOVING_UNITS` per moving obstacle (its centre drawn at every state);
- ``fcl_queries``: N (T+1) f per obstacle pair whose part pairs do not all fit the
  budget of :data:`geometry.PART_PAIR_BUDGET` (what they leave goes to FCL); 0 for
  convex pairs. f = :data:`HULL_OVERLAP_FRACTION` = 1/4 is an assumed upper bound on
  the fraction of sampled poses at which the hulls meet: the count is a conservative
  estimate for trajectories that are not in collision most of the time, and may be
  exceeded (up to 4x) by ones that are;
- ``analytic_evaluations``: (T+1) sum over obstacles of the edges of the region
  integrated (the polygon's edges, plus 64 per rounded corner; a disc counts
  :data:`DISC_UNITS`: one disc integral measures ~9-22 us, a region edge 1-4 us);
  twice over (hulls and largest convex parts) with a non-convex shape;
- ``grid_cell_tests``: sum over grids of K (T+1) (4096 + N) e, with K the candidate
  cells per pose and e = 1 + (the edges of the footprint's convex parts) / 4 (1 for a
  circle; measured on all-unknown maps: a rectangle's or an octagon's cell test costs
  2-3x a circle's): footprint-cell overlap tests of the analytic rule and of the Monte
  Carlo. The worst case, every cell possibly occupied; maps with sparse possibly
  occupied cells cost far less (only those cells near a pose are tested);
- ``response_numbers``: numbers in the response (serialisation and its memory);
- ``belief_states``: T+1 per candidate, the per-state work whatever the request holds
  (propagation, per-state series, per-step Monte Carlo overheads);
- ``conditional_states``: the ``conditional_qmc`` estimator, N (T+1) (min(T+1, 101) / 2
  + 2 k) for k objects: each state's own simulation of the path up to it (capped at
  100 steps; beyond, the paths' states) and an exact integral per object and
  sample-state (measured 0.8 s for N = 4096, T = 20, one obstacle; 6.4 s for N = 256,
  T = 500);
- ``importance`` runs the plain sampling's work twice over (its draws and weights):
  the sample terms above count each plain run once and each importance run twice;
  ``importance_setup`` counts its design points, whatever N: the robot's sensitivities
  by 2 D perturbed simulations of T steps (D ~ n + T (n + 2) noise dimensions), and a
  moving obstacle's centre map, (T+1) (2T+4) x 2 per moving obstacle (measured 42-70 ns
  a unit at T = 2000);
- ``conditional_states`` counts 4 units per object and sample-state, 12 more per moving
  obstacle (measured: 8 static obstacles 1.6x, 8 moving 4x the 2 units first assumed),
  and the conditional estimator's exact grid evaluations at every sampled pose enter
  ``grid_cell_tests`` twice (the states, and the path);
- the pairwise (Hunter) trajectory bound adds :data:`PAIR_UNITS` analytic units per
  pair of consecutive states and static obstacle (12 polygon integrals of ~25 edges:
  measured 1-2.6 ms a pair), times the region's edges / 64 when that is above 1 (a
  64-vertex star obstacle measured 1.7x a circle's), and for each grid
  ``trajectory_bound.GRID_CHAIN_PAIRS_PER_STEP`` pairs per step (its chains' cap; their
  per-state upper bounds follow the rectangles near the belief, like the grid bounds,
  and are stopped by the deadline); with it the pairwise lower bound adds
  :data:`LOWER_PAIR_UNITS` per pair of its pool (``trajectory_lower_bound.POOL`` events:
  66 pairs);
- ``filter_states``: closed loop only (robot.feedback), N (T+1) (2 + k + k^2 / 12)
  with k the measurement components of all sensors (2 per landmark): each sampled
  trajectory runs its own EKF (a k x k solve per sample and update). Measured on the
  unicycle (T = 50, N = 8192): 0.9, 2.2, 3.0, 8.6 and 18 us per sample-state with 0,
  1, 2, 4 and 8 landmarks, against 0.1 us for an open-loop sample-state.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from . import grid as grid_mod
from .geometry import part_plan
from .shapes import Circle, Shape
from .trajectory_bound import GRID_CHAIN_PAIRS_PER_STEP
from .trajectory_lower_bound import POOL as LOWER_BOUND_POOL

#: Seconds per unit of each term, from ``bench/cost_model.py`` on the reference machine
#: (CPU time; between the median and the largest measured case, so that the estimate
#: of the benchmark scenarios is 1x-2.5x the measured time).
SECONDS_PER_UNIT: dict[str, float] = {
    "sample_states": 150e-9,  # measured 38-131 ns (per-step overheads included)
    "collision_tests": 12e-9,  # measured 0.5-7.3 ns (circle pairs the most)
    "fcl_queries": 15e-6,
    "analytic_evaluations": 4e-6,  # measured median 1.9 us, a disc 6 units (22 us) at most
    "grid_cell_tests": 12e-9,  # measured 0.4-23 ns (all-unknown maps the most)
    "response_numbers": 500e-9,  # measured 344-461 ns (validation and JSON)
    "belief_states": 75e-6,  # per state and candidate: propagation, series, bookkeeping
    "filter_states": 0.5e-6,  # measured 0.44-0.5 us (0-8 landmarks, see the docstring)
    "conditional_states": 1e-6,  # fitted to the two measurements in the docstring
    "importance_setup": 70e-9,  # measured 42-70 ns (T = 2000, 0-8 moving obstacles)
}
UNITS: dict[str, str] = {
    "sample_states": "sampled state numbers",
    "collision_tests": "pose-vertex collision tests",
    "fcl_queries": "FCL collision queries",
    "analytic_evaluations": "region-edge integrals",
    "grid_cell_tests": "footprint-cell tests",
    "response_numbers": "numbers in the response",
    "belief_states": "states of the candidates",
    "filter_states": "closed-loop filter units (per sample-state)",
    "conditional_states": "conditional-estimator units (per sample-state)",
    "importance_setup": "importance design-point units (perturbed simulation steps)",
}
#: Disc sides of the polygons that bracket a rounded corner (region.p_rounded_polygon_bounds).
_ROUNDED_SIDES = 64
#: Analytic units of one disc integral (circle robot vs circle obstacle).
DISC_UNITS = 6
#: Collision-test units of a (sample, state, obstacle) pair beyond its vertex tests.
PAIR_OVERHEAD = 2
#: Collision-test units of a (sample, state) pair of a moving obstacle on top of a
#: static one's: its centre at every state (velocity, walk or track draws) and the
#: tests against per-state centres. Measured 45-150 ns per sample-state (constant
#: velocity, with a walk, correlated and independent tracks; a circle pair, N = 20000,
#: T = 24), i.e. 4-12 units: the worst case.
MOVING_UNITS = 12
#: A footprint edge adds this fraction of a circle's cell test to the cost of a cell.
CELL_EDGE_WEIGHT = 0.25
#: Assumed upper bound on the fraction of sampled poses at which the convex hulls of the
#: robot and a non-convex obstacle (or of a non-convex robot and an obstacle) meet.
HULL_OVERLAP_FRACTION = 0.25
#: Analytic units of one pair of consecutive states of Hunter's bound (per obstacle).
PAIR_UNITS = 300
#: Analytic units of one pair of the pairwise lower bound (two orders of conditioning,
#: 36 cells each: a 4-edge polygon integral and, for the heavier cells, a disc integral;
#: measured 1.2-1.5 ms a pair).
LOWER_PAIR_UNITS = 400
#: Steps up to which the conditional estimator simulates each state on its own path.
CONDITIONAL_STEPS = 100


def vertex_count(shape: Shape) -> int:
    """Vertices of a polygon, 0 for a circle."""
    return shape.vertex_count


def _region_edges(robot: Shape, obstacle: Shape) -> int:
    if not (robot.is_convex and obstacle.is_convex):
        # An outer region from the hulls, an inner one from the largest convex parts.
        return _region_edges(robot.hull, obstacle.hull) + _region_edges(
            robot.convex_parts[0], obstacle.convex_parts[0]
        )
    if isinstance(robot, Circle) and isinstance(obstacle, Circle):
        return DISC_UNITS
    # At most an inner and an outer polygon, each with 64 sides for a rounded corner.
    return 2 * (vertex_count(robot) + vertex_count(obstacle) + _ROUNDED_SIDES)


def _pair_tests(robot: Shape, obstacle: Shape) -> tuple[float, float]:
    """Per pose: vectorized pose-vertex units and FCL queries for one obstacle."""
    units = float((1 + robot.hull.vertex_count) * (1 + obstacle.hull.vertex_count))
    units += PAIR_OVERHEAD
    plan = part_plan(robot, obstacle)
    units += HULL_OVERLAP_FRACTION * plan.units
    return units, 0.0 if plan.complete else HULL_OVERLAP_FRACTION


def _cell_edges(shape: Shape) -> float:
    """Relative work of one footprint-cell test: 1 for a circle, else 1 +
    :data:`CELL_EDGE_WEIGHT` x the edges of the convex parts (each edge is one more
    separating-axis test of every cell)."""
    return 1.0 + CELL_EDGE_WEIGHT * sum(p.vertex_count for p in shape.convex_parts)


def _candidates(grid: grid_mod.OccupancyGrid, shape: Shape) -> float:
    try:
        return float(grid_mod.candidate_count(grid, shape))
    except OverflowError:  # cells so small that the window side is not a float
        return float("inf")


@dataclass(frozen=True)
class WorkEstimate:
    """Units of work per term; :meth:`seconds` converts with :data:`SECONDS_PER_UNIT`."""

    terms: dict[str, float] = field(default_factory=dict)

    def __add__(self, other: WorkEstimate) -> WorkEstimate:
        names = self.terms.keys() | other.terms.keys()
        return WorkEstimate(
            {k: self.terms.get(k, 0.0) + other.terms.get(k, 0.0) for k in sorted(names)}
        )

    def seconds(self, term: str | None = None) -> float:
        """Estimated single-core seconds of one term, or of all."""
        names = self.terms if term is None else [term]
        return sum(self.terms.get(k, 0.0) * SECONDS_PER_UNIT[k] for k in names)

    def dominant(self) -> str:
        """The term with the largest estimated time."""
        return max(self.terms, key=self.seconds)


def work_estimate(
    robot_shape: Shape,
    *,
    steps: int,
    state_dim: int,
    samples: int,
    obstacles: Iterable[Shape],
    grids: Iterable[grid_mod.OccupancyGrid],
    returned_samples: int = 0,
    filter_size: int | None = None,
    moving_obstacles: int = 0,
    estimators: Sequence[str] = ("plain",),
    pair_bounds: bool = False,
) -> WorkEstimate:
    """The work of one candidate trajectory.

    Parameters
    ----------
    robot_shape : Shape
    steps : int
        T, the number of controls (T+1 states).
    state_dim : int
        n.
    samples : int
        N Monte Carlo trajectories (0: analytic only).
    obstacles : iterable of Shape
        Each obstacle's shape.
    grids : iterable of OccupancyGrid
    returned_samples : int
        K sampled trajectories returned with the answer ((T+1) x n numbers each).
    filter_size : int or None
        Closed loop: k, the measurement components the filter uses (2 per landmark of
        every range-bearing sensor); None for an open-loop robot.
    moving_obstacles : int
        How many of ``obstacles`` move (have a motion model).
    estimators : sequence of str
        The Monte Carlo estimators run (``MonteCarloOptions.estimators``).
    pair_bounds : bool
        Whether the pairwise trajectory bounds (Hunter's upper bound, the pairwise lower
        bound) are computed.

    Returns
    -------
    WorkEstimate
        The terms listed in the module docstring, in their units.
    """
    states = steps + 1
    # Plain sampling's work per sampled run; importance sampling costs two runs.
    runs = ("plain" in estimators) + 2 * ("importance" in estimators)
    conditional = samples if "conditional_qmc" in estimators else 0
    obstacle_shapes = list(obstacles)
    grid_list = list(grids)
    tests = [_pair_tests(robot_shape, o) for o in obstacle_shapes]
    pairs = sum(units for units, _ in tests)
    fcl = sum(queries for _, queries in tests)
    per_cell = _cell_edges(robot_shape)
    cells = sum(_candidates(g, robot_shape) for g in grid_list)
    objects = len(obstacle_shapes) + len(grid_list)
    # Belief mean and cov, Monte Carlo moments; per obstacle relative mean and cov; per
    # object about 8 per-state series.
    response = states * (state_dim + state_dim**2) * (2 if samples else 1)
    response += states * (6 * len(obstacle_shapes) + 8 * objects)
    response += returned_samples * states * (state_dim + 1)
    # Each estimator besides plain: value and interval per object and state.
    response += 3 * states * objects * sum(e != "plain" for e in estimators)
    if filter_size is not None:  # estimator covariance and spectral radius
        response += states * (state_dim**2 + 1)
    sampled = float(samples) * runs
    # Hunter's pairs: static obstacles only (moving ones get none; which are moving is
    # not known here, so the largest are assumed static), weighted by region edges.
    weights = sorted(max(1.0, _region_edges(robot_shape, o) / 64) for o in obstacle_shapes)
    pair_weight = sum(weights[moving_obstacles:])
    # A grid's chains integrate at most GRID_CHAIN_PAIRS_PER_STEP pairs per step.
    grid_pairs = float(GRID_CHAIN_PAIRS_PER_STEP * len(grid_list))
    # The pairwise lower bound: all pairs of its pool of (state, static obstacle) events.
    pool = min(LOWER_BOUND_POOL, states * (len(obstacle_shapes) - moving_obstacles))
    lower_pairs = float(pool * (pool - 1) // 2)
    return WorkEstimate(
        {
            "sample_states": sampled * states * state_dim,
            "collision_tests": sampled * states * (pairs + MOVING_UNITS * moving_obstacles),
            "fcl_queries": sampled * states * fcl,
            "analytic_evaluations": float(states)
            * sum(_region_edges(robot_shape, o) for o in obstacle_shapes)
            + (
                float(steps) * PAIR_UNITS * (pair_weight + grid_pairs)
                + LOWER_PAIR_UNITS * lower_pairs
                if pair_bounds
                else 0.0
            ),
            "grid_cell_tests": float(cells)
            * states
            * (grid_mod.GAUSSIAN_DEFAULT_POINTS + sampled + 2.0 * conditional)
            * per_cell,
            "conditional_states": float(conditional)
            * states
            * (min(states, CONDITIONAL_STEPS + 1) / 2 + 4 * objects + 12 * moving_obstacles),
            "importance_setup": 0.0
            if "importance" not in estimators
            else float(states)
            * (
                2.0 * (state_dim + steps * (state_dim + 2)) * state_dim
                + moving_obstacles * (2 * steps + 4) * 2.0
            ),
            "response_numbers": float(response),
            "belief_states": float(states),
            "filter_states": 0.0
            if filter_size is None
            else float(samples) * states * (2 + filter_size + filter_size**2 / 12),
        }
    )
