"""Collision risk of one candidate trajectory: analytic and Monte Carlo, end to end.

This module wires the pieces together; the mathematics lives in ``propagation``,
``sampling``, ``obstacles``, ``grid`` and ``sensors``.

Trajectory level. Let A_{t,k} be "collision at state t with object k". Then

    max_{t,k} P(A_{t,k})  <=  P(any collision)  <=  min(1, sum_{t,k} P(A_{t,k})).

The right-hand side (union bound) is reported as ``upper_bound``; the left-hand
side, from exact per-step terms or per-step lower bounds only, as ``lower_bound``.
Both are bounds on the Gaussian belief's probability; grid terms are estimates,
so a bound involving grids inherits their (small, stated) estimation error. The
Monte Carlo estimate over whole sampled trajectories, with every static quantity
drawn once per trajectory, is the estimate of record.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import grid as grid_mod
from .deadline import Deadline
from .deadline import check as check_deadline
from .errors import InvalidInputError
from .gaussian import covariance_factor
from .geometry import PosedRobot, sampled_collisions_counted
from .intervals import clopper_pearson_upper, wilson_interval
from .motion import MotionModel
from .obstacles import Obstacle, analytic_collisions, relative_position
from .propagation import Belief, Uncertainty, propagate
from .sampling import MomentAccumulator, StreamDraws, simulate
from .sensors import RangeBearingSensor, range_bearing
from .shapes import Circle, Shape
from .streams import BLOCK_SAMPLES, OBSTACLE, Streams

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

UNION_BOUND_METHOD = (
    "union bound: min(1, sum over states and objects of the per-step analytic "
    "probabilities or upper bounds; each grid estimate enters raised by its error "
    f"allowance {grid_mod.GAUSSIAN_ABS_ERROR_ALLOWANCE:g} unless the grid has no "
    "occupied cell)"
)
#: Appended to every analytic method when the belief is a first-order approximation.
LINEARIZED_NOTE = (
    "; for the linearized (first-order) Gaussian belief of a nonlinear model, not for the "
    "true state distribution, which the Monte Carlo samples"
)
GRID_METHOD = (
    f"{grid_mod.GAUSSIAN_METHOD}: expectation over the Gaussian pose belief of "
    "P(collision | pose) = 1 - prod over cells under the footprint of (1 - p_i), by a fixed "
    f"{grid_mod.GAUSSIAN_DEFAULT_POINTS}-point scrambled Sobol rule (deterministic; "
    f"validated absolute error below {grid_mod.GAUSSIAN_ABS_ERROR_ALLOWANCE:g})"
)
MAX_LOWER_BOUND_METHOD = (
    "largest single exact per-step probability or per-step lower bound over states and objects"
)


@dataclass(frozen=True, eq=False)
class Robot:
    """Motion model, uncertainty and body-frame footprint of the robot."""

    model: MotionModel
    uncertainty: Uncertainty
    shape: Shape


@dataclass(frozen=True, eq=False)
class Grid:
    """An occupancy grid with the id the caller gave it."""

    id: str
    grid: grid_mod.OccupancyGrid


@dataclass(frozen=True, eq=False)
class Sensor:
    """A sensor with the id the caller gave it."""

    id: str
    sensor: RangeBearingSensor


@dataclass(frozen=True)
class MonteCarloOptions:
    """``samples`` trajectories, every random stream derived from ``seed``
    (:class:`streams.Streams`)."""

    samples: int
    seed: int


@dataclass(frozen=True)
class CollisionSeries:
    """Per-step collision probabilities of one object, states t = 0..T.

    Attributes
    ----------
    analytic : array (T+1,)
    analytic_kind : str
        ``"exact"``, ``"upper_bound"`` or ``"estimate"``.
    analytic_method : str
    analytic_lower_bound : array (T+1,) or None
    monte_carlo : array (T+1,) or None
        Fraction of sampled trajectories in collision at state t.
    monte_carlo_ci95 : array (T+1, 2) or None
        Wilson 95% interval of each.
    """

    analytic: FloatArray
    analytic_kind: str
    analytic_method: str
    analytic_lower_bound: FloatArray | None = None
    monte_carlo: FloatArray | None = None
    monte_carlo_ci95: FloatArray | None = None


@dataclass(frozen=True)
class ObstacleRisk:
    id: str
    relative_mean: FloatArray
    relative_cov: FloatArray
    p_collision: CollisionSeries


@dataclass(frozen=True)
class GridRisk:
    id: str
    p_collision: CollisionSeries


@dataclass(frozen=True)
class Measurement:
    """Predicted measurement of ``landmark`` by ``sensor``: mean (T+1, 2), cov (T+1, 2, 2)."""

    sensor: str
    landmark: int
    mean: FloatArray
    cov: FloatArray


@dataclass(frozen=True)
class Decision:
    """The number a safety decision holds against its risk budget, and where it came from:
    ``source`` is ``"monte_carlo_upper_bound"`` or ``"upper_bound"``."""

    value: float
    source: str
    method: str


@dataclass(frozen=True)
class TrajectoryRisk:
    """Probability that the trajectory collides at any state with anything.

    ``monte_carlo_upper_bound`` is the one-sided exact (Clopper-Pearson) 95% upper
    confidence bound of the Monte Carlo estimate; ``decision`` the smaller of it and
    the analytic ``upper_bound`` where that is a true bound (see :func:`decide`).
    """

    upper_bound: float
    upper_bound_method: str
    lower_bound: float | None
    lower_bound_method: str
    decision: Decision
    monte_carlo: float | None = None
    monte_carlo_ci95: tuple[float, float] | None = None
    monte_carlo_upper_bound: float | None = None


#: Confidence level of the one-sided Monte Carlo upper bound behind decisions.
DECISION_LEVEL = 0.95
MONTE_CARLO_DECISION_METHOD = (
    f"one-sided exact (Clopper-Pearson) {DECISION_LEVEL:.0%} upper confidence bound of the "
    "Monte Carlo trajectory probability: covers the truth with at least that probability"
)
TRUE_BOUND_NOTE = (
    "the analytic union bound, a true bound here (linear model: the Gaussian belief is "
    "exact; no grid estimate enters)"
)
NOT_TRUE_BOUND_NOTE = (
    "the analytic union bound, a bound for the Gaussian belief only (a linearized belief "
    "or grid estimates enter it): sample with monte_carlo to decide on the true risk"
)


def decide(upper: float, upper_is_true: bool, monte_carlo_upper: float | None) -> Decision:
    """The decision bound: the Monte Carlo one-sided bound, or the analytic upper bound
    when it is a true bound and lower; without sampling, the analytic upper bound."""
    if monte_carlo_upper is None:
        return Decision(
            upper, "upper_bound", TRUE_BOUND_NOTE if upper_is_true else NOT_TRUE_BOUND_NOTE
        )
    if upper_is_true and upper < monte_carlo_upper:
        return Decision(upper, "upper_bound", TRUE_BOUND_NOTE)
    return Decision(monte_carlo_upper, "monte_carlo_upper_bound", MONTE_CARLO_DECISION_METHOD)


@dataclass(frozen=True)
class MonteCarloSummary:
    samples: int
    seed: int
    mean: FloatArray
    cov: FloatArray
    fcl_queries: int


@dataclass(frozen=True)
class PropagationReport:
    times: FloatArray
    belief: Belief
    measurements: list[Measurement]


@dataclass(frozen=True)
class RiskReport:
    times: FloatArray
    belief: Belief
    obstacles: list[ObstacleRisk]
    grids: list[GridRisk]
    measurements: list[Measurement]
    trajectory: TrajectoryRisk
    monte_carlo: MonteCarloSummary | None


def predict(robot: Robot, controls: FloatArray, sensors: Sequence[Sensor]) -> PropagationReport:
    """Analytic belief at every state and the predicted measurements of every sensor.

    Parameters
    ----------
    robot : Robot
    controls : array (T, m)
    sensors : sequence of Sensor

    Returns
    -------
    PropagationReport
        ``times`` (T+1,) in s, the belief at t = 0..T and one Measurement per sensor
        and landmark.

    Raises
    ------
    InvalidInputError
        If the belief overflows, or a landmark sits on a mean position (``loc``
        ``("sensors", i, "landmarks")``).
    """
    belief = propagate(robot.model, robot.uncertainty, controls)
    if not (np.all(np.isfinite(belief.mean)) and np.all(np.isfinite(belief.cov))):
        raise InvalidInputError(
            "the belief overflowed to a non-finite value; check the magnitudes of the "
            "controls, dt, noise and parameters",
            ("controls",),
        )
    times = robot.model.dt * np.arange(belief.mean.shape[0], dtype=np.float64)
    measurements = []
    for i, s in enumerate(sensors):
        try:
            mean, cov = range_bearing(s.sensor, belief.mean, belief.cov, robot.model.heading_index)
        except InvalidInputError as exc:
            raise InvalidInputError(exc.message, ("sensors", i, *exc.loc)) from None
        measurements += [Measurement(s.id, k, mean[:, k], cov[:, k]) for k in range(mean.shape[1])]
    return PropagationReport(times, belief, measurements)


def pose_moments(robot: Robot, belief: Belief) -> tuple[FloatArray, FloatArray]:
    """Gaussian belief over what the footprint depends on.

    Returns
    -------
    mean : array (T+1, d)
    cov : array (T+1, d, d)
        d = 2, the position, for a circle (heading is irrelevant) or a model without a
        heading; otherwise d = 3, (x, y, heading).
    """
    h = robot.model.heading_index
    if isinstance(robot.shape, Circle) or h is None:
        return belief.position_mean, belief.position_cov
    idx = [0, 1, h]
    return belief.mean[:, idx], belief.cov[:, idx][:, :, idx]


def poses_of(robot: Robot, states: FloatArray) -> FloatArray:
    """Poses of sampled states.

    Parameters
    ----------
    states : array (N, T+1, n)

    Returns
    -------
    array (N, T+1, 3)
        (x, y, heading) in m, m, rad; heading 0 for models without one.
    """
    h = robot.model.heading_index
    heading = states[..., h] if h is not None else np.zeros(states.shape[:-1])
    return np.concatenate([states[..., :2], heading[..., None]], axis=-1)


@dataclass(frozen=True, eq=False)
class World:
    """What the robot may collide with: Gaussian obstacles and occupancy grids."""

    obstacles: tuple[Obstacle, ...] = ()
    grids: tuple[Grid, ...] = ()


#: Sample-states per Monte Carlo chunk: peak memory is set by this, not by the samples.
CHUNK_STATES = 1 << 17


def chunk_samples(steps: int) -> int:
    """Trajectories per chunk for ``steps`` controls: a whole number of generator
    blocks, about :data:`CHUNK_STATES` sample-states."""
    blocks = max(1, CHUNK_STATES // ((steps + 1) * BLOCK_SAMPLES))
    return blocks * BLOCK_SAMPLES


@dataclass
class _Counts:
    """Collision counts of a Monte Carlo run, per object and state and per trajectory."""

    obstacles: list[IntArray]
    grids: list[IntArray]
    any_hit: int = 0


def _monte_carlo_series(counts: IntArray, n: int) -> tuple[FloatArray, FloatArray]:
    return counts / n, wilson_interval(counts, n)


def _overflowed(what: str) -> InvalidInputError:
    return InvalidInputError(
        f"{what} overflowed to non-finite values; check the magnitudes of the controls, dt, "
        "noise and parameters",
        ("controls",),
    )


def monte_carlo_run(
    robot: Robot,
    controls: FloatArray,
    world: World,
    options: MonteCarloOptions,
    progress: Callable[[float], None] | None = None,
    deadline: Deadline | None = None,
) -> tuple[_Counts, MonteCarloSummary]:
    """Sample whole trajectories in chunks and count collisions.

    Every static quantity (initial state, parameters, each obstacle's centre, each
    grid's cells) is drawn once per trajectory from its own stream
    (:class:`streams.Streams`); control and process noise anew at every step. Peak
    memory is set by :func:`chunk_samples`, whatever ``options.samples``.
    """
    n, steps = options.samples, controls.shape[0]
    streams = Streams(options.seed)
    counts = _Counts(
        [np.zeros(steps + 1, dtype=np.int64) for _ in world.obstacles],
        [np.zeros(steps + 1, dtype=np.int64) for _ in world.grids],
    )
    centre_factors = [covariance_factor(o.cov) for o in world.obstacles]
    grid_seeds = [streams.grid_seed(g.id) for g in world.grids]
    moments = MomentAccumulator()
    fcl_queries = 0
    size = chunk_samples(steps)
    for start in range(0, n, size):
        check_deadline(deadline)
        stop = min(n, start + size)
        states, _ = simulate(
            robot.model, robot.uncertainty, controls, StreamDraws(streams, start, stop)
        )
        if not np.all(np.isfinite(states)):
            raise _overflowed("sampled states")
        moments.add(states)
        poses = poses_of(robot, states)
        posed = PosedRobot(robot.shape, poses)
        any_hit = np.zeros(stop - start, dtype=bool)
        for obstacle, factor, total in zip(
            world.obstacles, centre_factors, counts.obstacles, strict=True
        ):
            z = streams.standard_normal(OBSTACLE, start, stop, 2, obstacle.id)
            found = sampled_collisions_counted(posed, obstacle.shape, obstacle.mean + z @ factor.T)
            hits = found.hits
            fcl_queries += found.fcl_queries
            total += hits.sum(axis=0)
            any_hit |= hits.any(axis=1)
        for g, seed, total in zip(world.grids, grid_seeds, counts.grids, strict=True):
            hits = grid_mod.sample_grid_collisions(g.grid, robot.shape, poses, seed, start)
            total += hits.sum(axis=0)
            any_hit |= hits.any(axis=1)
        counts.any_hit += int(any_hit.sum())
        if progress:
            progress(stop / n)
    mean, cov = moments.result()
    if not np.all(np.isfinite(cov)):
        raise _overflowed("the sample covariance")
    return counts, MonteCarloSummary(n, options.seed, mean, cov, fcl_queries)


def assess(
    robot: Robot,
    controls: FloatArray,
    world: World = World(),
    *,
    sensors: Sequence[Sensor] = (),
    monte_carlo: MonteCarloOptions | None = None,
    progress: Callable[[float], None] | None = None,
    deadline: Deadline | None = None,
) -> RiskReport:
    """Per-step and whole-trajectory collision risk of one candidate trajectory.

    Parameters
    ----------
    robot : Robot
    controls : array (T, m)
    world : World
        Obstacles and grids.
    sensors : sequence of Sensor
    monte_carlo : MonteCarloOptions or None
        None computes the analytic answers only.
    progress : callable, optional
        Called with the completed fraction in [0, 1] during Monte Carlo.
    deadline : Deadline, optional
        Checked between objects and Monte Carlo chunks (DeadlineExceededError).
    """
    obstacles, grids = world.obstacles, world.grids
    prediction = predict(robot, controls, sensors)
    belief = prediction.belief
    turns = robot.model.heading_index is not None
    relative = [relative_position(belief.position_mean, belief.position_cov, o) for o in obstacles]
    try:
        analytic = analytic_collisions(
            robot.shape,
            [mean for mean, _ in relative],
            [cov for _, cov in relative],
            list(obstacles),
            robot_turns=turns,
        )
    except InvalidInputError as exc:
        raise InvalidInputError(
            f"relative position to this obstacle: {exc.message}", ("obstacles", *exc.loc)
        ) from None
    obstacle_analytic = [(m, c, a) for (m, c), a in zip(relative, analytic, strict=True)]
    pose_mean, pose_cov = pose_moments(robot, belief)
    grid_analytic = []
    for g in grids:
        check_deadline(deadline)
        grid_analytic.append(
            grid_mod.p_collision_gaussian(g.grid, robot.shape, pose_mean, pose_cov)
        )

    # A grid term is an estimate: raised by its error allowance it bounds the true value.
    # A grid with no possibly occupied cell is exactly 0 and needs none.
    terms = [a.value for _, _, a in obstacle_analytic]
    terms += [
        np.minimum(1.0, value + grid_mod.GAUSSIAN_ABS_ERROR_ALLOWANCE)
        if np.any(g.grid.probabilities > 0)
        else value
        for g, value in zip(grids, grid_analytic, strict=True)
    ]
    upper = float(min(1.0, sum(float(np.sum(t)) for t in terms))) if terms else 0.0
    lower_terms = [a.value for _, _, a in obstacle_analytic if a.kind == "exact"]
    lower_terms += [a.lower_bound for _, _, a in obstacle_analytic if a.lower_bound is not None]
    lower = max((float(np.max(t)) for t in lower_terms), default=0.0) if terms else 0.0

    obstacle_mc: list[tuple[FloatArray, FloatArray] | None] = [None] * len(obstacles)
    grid_mc: list[tuple[FloatArray, FloatArray] | None] = [None] * len(grids)
    summary = None
    trajectory_mc: tuple[float, tuple[float, float]] | None = None
    mc_upper: float | None = None
    if monte_carlo is not None:
        n = monte_carlo.samples
        counts, summary = monte_carlo_run(robot, controls, world, monte_carlo, progress, deadline)
        obstacle_mc = [_monte_carlo_series(c, n) for c in counts.obstacles]
        grid_mc = [_monte_carlo_series(c, n) for c in counts.grids]
        lo, hi = wilson_interval(counts.any_hit, n)
        trajectory_mc = (counts.any_hit / n, (float(lo), float(hi)))
        mc_upper = float(clopper_pearson_upper(counts.any_hit, n, DECISION_LEVEL))

    note = "" if belief.exact else LINEARIZED_NOTE
    obstacle_risks = []
    for obstacle, (rel_mean, rel_cov, a), mc in zip(
        obstacles, obstacle_analytic, obstacle_mc, strict=True
    ):
        series = CollisionSeries(
            a.value,
            a.kind,
            a.method + note,
            a.lower_bound,
            *(mc if mc is not None else (None, None)),
        )
        obstacle_risks.append(ObstacleRisk(obstacle.id, rel_mean, rel_cov, series))
    grid_risks = [
        GridRisk(
            g.id,
            CollisionSeries(
                value,
                grid_mod.GAUSSIAN_KIND,
                GRID_METHOD + note,
                None,
                *(mc if mc is not None else (None, None)),
            ),
        )
        for g, value, mc in zip(grids, grid_analytic, grid_mc, strict=True)
    ]
    estimated_grids = any(np.any(g.grid.probabilities > 0) for g in grids)
    trajectory = TrajectoryRisk(
        upper,
        UNION_BOUND_METHOD + note,
        lower if lower_terms else None,
        MAX_LOWER_BOUND_METHOD + note,
        decide(upper, belief.exact and not estimated_grids, mc_upper),
        monte_carlo=None if trajectory_mc is None else trajectory_mc[0],
        monte_carlo_ci95=None if trajectory_mc is None else trajectory_mc[1],
        monte_carlo_upper_bound=mc_upper,
    )
    return RiskReport(
        prediction.times,
        belief,
        obstacle_risks,
        grid_risks,
        prediction.measurements,
        trajectory,
        summary,
    )
