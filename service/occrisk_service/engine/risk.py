"""Collision risk of one candidate trajectory: analytic and Monte Carlo, end to end.

This module wires the pieces together; the mathematics lives in ``propagation``,
``sampling``, ``obstacles``, ``grid`` and ``sensors``.

Trajectory level. Let A_{t,k} be "collision at state t with object k". Then

    max_{t,k} P(A_{t,k})  <=  P(any collision)  <=  min(1, sum_{t,k} P(A_{t,k})).

The right-hand side (union bound) is reported as ``upper_bound``; the left-hand
side, from exact per-step terms or per-step lower bounds only, as ``lower_bound``.
With ``trajectory_bound="hunter"`` the upper bound is Hunter's (:mod:`trajectory_bound`)
and the lower bound also the pairwise one (:mod:`trajectory_lower_bound`) where larger.
Both are bounds on the Gaussian belief's probability; grid terms are estimates,
so a bound involving grids inherits their (small, stated) estimation error. The
Monte Carlo estimate over whole sampled trajectories, with every static quantity
drawn once per trajectory, is the estimate of record.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from . import grid as grid_mod
from .conditional_qmc import MIN_SAMPLES as CONDITIONAL_MIN_SAMPLES
from .conditional_qmc import conditional_qmc
from .deadline import Deadline
from .deadline import check as check_deadline
from .errors import InvalidInputError
from .estimates import Estimate, EstimatorResult
from .feedback import ClosedLoopBelief, Feedback, RangeBearingMeasurement, closed_loop_belief
from .gaussian import covariance_factor
from .geometry import PosedRobot, sampled_collisions_counted
from .importance import importance
from .intervals import clopper_pearson_upper, wilson_interval
from .motion import MotionModel
from .moving import MOVING_NOTE, MotionNormals, check_horizon, needs_normals, sample_centres
from .obstacles import (
    AnalyticCase,
    AnalyticCollision,
    Obstacle,
    analytic_collisions_many,
    relative_position,
)
from .propagation import Belief, Uncertainty, propagate, propagate_many
from .sampling import (
    MomentAccumulator,
    StreamDraws,
    chunk_moments,
    simulate_feedback,
    simulate_many,
)
from .sensors import RangeBearingSensor, range_bearing
from .shapes import Circle, Shape
from .streams import BLOCK_SAMPLES, OBSTACLE, OBSTACLE_STEPS, OBSTACLE_VELOCITY, Streams
from .trajectory_bound import (
    HUNTER_METHOD,
    grid_chain_bounds,
    hunter_upper_bound,
    pair_case,
    pair_lower_bounds,
)
from .trajectory_lower_bound import PAIRWISE_LOWER_METHOD, pairwise_lower_bound

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

UNION_BOUND_METHOD = (
    "union bound: min(1, sum over states and objects of the per-step analytic "
    "probabilities or upper bounds, a grid's by its true upper bound)"
)
#: Appended to every analytic method when the belief is a first-order approximation.
LINEARIZED_NOTE = (
    "; for the linearized (first-order) Gaussian belief of a nonlinear model, not for the "
    "true state distribution, which the Monte Carlo samples"
)
GRID_METHOD = (
    f"{grid_mod.GAUSSIAN_METHOD}: {grid_mod.GAUSSIAN_ESTIMATE_METHOD}; analytic_ci95 is its "
    "interval, analytic_upper_bound and analytic_lower_bound true bounds"
)
GRID_BOUND_METHOD = f"{grid_mod.GRID_UPPER_BOUND_METHOD}; {grid_mod.GRID_LOWER_BOUND_METHOD}"
MAX_LOWER_BOUND_METHOD = (
    "largest single term: the largest exact per-step probability or per-step lower bound "
    "over states and objects (a grid's by its true lower bound)"
)
#: The estimators besides plain sampling, by name (each open loop, per candidate).
_OTHER_ESTIMATORS: dict[str, Callable[..., EstimatorResult]] = {
    "conditional_qmc": conditional_qmc,
    "importance": importance,
}
#: The analytic trajectory upper bounds: the union bound, Hunter's bound.
TRAJECTORY_BOUNDS = ("union", "hunter")
#: Pairs of consecutive states whose smallest per-state terms add up to at most this
#: fraction of a candidate's union bound get no pair term: Hunter's bound rises by at
#: most that fraction of the union bound, and the work goes to the pairs that matter.
PAIR_SKIP_FRACTION = 0.01


@dataclass(frozen=True, eq=False)
class Robot:
    """Motion model, uncertainty and body-frame footprint of the robot; with
    ``feedback``, the controls are a nominal plan tracked in closed loop
    (:mod:`feedback`), the sensors feeding its filter."""

    model: MotionModel
    uncertainty: Uncertainty
    shape: Shape
    feedback: Feedback | None = None


@dataclass(frozen=True, eq=False)
class Grid:
    """An occupancy grid with the id the caller gave it and, if known, which of its cells
    were unknown to the mapper (ROS -1; array (height, width) of bool), for warnings."""

    id: str
    grid: grid_mod.OccupancyGrid
    unknown: NDArray[np.bool_] | None = None


@dataclass(frozen=True, eq=False)
class Sensor:
    """A sensor with the id the caller gave it."""

    id: str
    sensor: RangeBearingSensor


#: Monte Carlo estimators: plain sampling (the estimate of record) and the variance
#: reduced ones of :mod:`conditional_qmc` and :mod:`importance`.
ESTIMATORS = ("plain", *_OTHER_ESTIMATORS)


@dataclass(frozen=True)
class MonteCarloOptions:
    """``samples`` trajectories, every random stream derived from ``seed``
    (:class:`streams.Streams`); the first ``return_samples`` of them (K, 0 <= K <=
    samples) are returned whole with their first collisions
    (:attr:`MonteCarloSummary.trajectories`). K changes no other number. With
    ``moments`` False the sample mean and covariance of the states are not formed
    (:attr:`MonteCarloSummary.mean` and ``cov`` are None): a caller that shows only
    probabilities saves their work; no other number changes.

    Raises
    ------
    InvalidInputError
        If ``samples`` < 1 or ``return_samples`` is not in [0, samples] (``loc``
        ``("monte_carlo", field)``).
    """

    samples: int
    seed: int
    return_samples: int = 0
    moments: bool = True
    #: Which estimators run (:data:`ESTIMATORS`), each with ``samples`` trajectories;
    #: without "plain" no plain run is made (the summary then holds no moments).
    estimators: tuple[str, ...] = ("plain",)

    def __post_init__(self) -> None:
        if self.samples < 1:
            raise InvalidInputError(f"must be >= 1, got {self.samples}", ("monte_carlo", "samples"))
        unknown = [e for e in self.estimators if e not in ESTIMATORS]
        if unknown or not self.estimators or len(set(self.estimators)) != len(self.estimators):
            raise InvalidInputError(
                f"must be distinct names among {list(ESTIMATORS)}, got {list(self.estimators)}",
                ("monte_carlo", "estimators"),
            )
        if "conditional_qmc" in self.estimators and self.samples < CONDITIONAL_MIN_SAMPLES:
            raise InvalidInputError(
                f"conditional_qmc needs at least {CONDITIONAL_MIN_SAMPLES} samples (two "
                f"independent scrambles of two points for its interval), got {self.samples}",
                ("monte_carlo", "samples"),
            )
        if not 0 <= self.return_samples <= self.samples:
            raise InvalidInputError(
                f"must be in [0, samples = {self.samples}], got {self.return_samples}",
                ("monte_carlo", "return_samples"),
            )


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
    estimates : tuple of Estimate
        The other estimators' answers (value (T+1,), ci95 (T+1, 2)), in request order.
    analytic_upper_bound : array (T+1,) or None
        A true upper bound where ``analytic`` is an estimate (grids).
    analytic_ci95 : array (T+1, 2) or None
        The 95% interval of an analytic estimate (grids).
    analytic_bound_method : str or None
        How the analytic bounds of an estimate were obtained.
    """

    analytic: FloatArray
    analytic_kind: str
    analytic_method: str
    analytic_lower_bound: FloatArray | None = None
    monte_carlo: FloatArray | None = None
    monte_carlo_ci95: FloatArray | None = None
    estimates: tuple[Estimate, ...] = ()
    analytic_upper_bound: FloatArray | None = None
    analytic_ci95: FloatArray | None = None
    analytic_bound_method: str | None = None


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
    #: The other estimators' answers (scalar value, ci95 (2,)), in request order.
    estimates: tuple[Estimate, ...] = ()


#: Confidence level of the one-sided Monte Carlo upper bound behind decisions.
DECISION_LEVEL = 0.95
MONTE_CARLO_DECISION_METHOD = (
    f"one-sided exact (Clopper-Pearson) {DECISION_LEVEL:.0%} upper confidence bound of the "
    "Monte Carlo trajectory probability: covers the truth with at least that probability"
)
TRUE_BOUND_NOTE = (
    "the analytic trajectory upper bound, a true bound here (linear model: the Gaussian "
    "belief is exact)"
)
NOT_TRUE_BOUND_NOTE = (
    "the analytic trajectory upper bound, a bound for the linearized Gaussian belief only: "
    "sample with monte_carlo to decide on the true risk"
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
    """What the Monte Carlo run of one candidate saw, besides its collision counts.

    Attributes
    ----------
    samples, seed : int
        As asked (:class:`MonteCarloOptions`).
    mean : array (T+1, n) or None
        Sample mean of the states at t = 0..T (None unless ``MonteCarloOptions.moments``).
    cov : array (T+1, n, n) or None
        Unbiased sample covariance of the states (None as ``mean``).
    fcl_queries : int
        Sampled pairs that FCL decided (0 unless a shape is non-convex).
    trajectories : array (K, T+1, n) or None
        The first K = ``return_samples`` sampled trajectories (states in the model's
        units), None when K = 0.
    first_collisions : list of (int, str) or None
        For each of those K trajectories, its first collision as (state index t in
        0..T, object id), or None if it never collides. Objects are obstacles and grids
        by id; when several are hit at that first state, the first in world order
        (obstacles, then grids) is named.
    """

    samples: int
    seed: int
    mean: FloatArray | None
    cov: FloatArray | None
    fcl_queries: int
    trajectories: FloatArray | None = None
    first_collisions: list[tuple[int, str] | None] = field(default_factory=list)


@dataclass(frozen=True)
class PropagationReport:
    """``closed_loop`` is the LQG-MP propagation behind ``belief`` when the robot has
    feedback (estimator covariance, gains, stability), None in open loop."""

    times: FloatArray
    belief: Belief
    measurements: list[Measurement]
    closed_loop: ClosedLoopBelief | None = None


@dataclass(frozen=True)
class RiskReport:
    times: FloatArray
    belief: Belief
    obstacles: list[ObstacleRisk]
    grids: list[GridRisk]
    measurements: list[Measurement]
    trajectory: TrajectoryRisk
    monte_carlo: MonteCarloSummary | None
    #: The LQG-MP propagation behind ``belief`` for a robot with feedback, else None.
    closed_loop: ClosedLoopBelief | None = None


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
    if robot.feedback is not None:
        closed = _closed_loop(robot, controls, sensors)
        return _report_of(robot, closed.belief(), sensors, closed)
    return _report_of(robot, propagate(robot.model, robot.uncertainty, controls), sensors)


def measurement_models(
    robot: Robot, sensors: Sequence[Sensor]
) -> tuple[RangeBearingMeasurement, ...]:
    """The sensors as the closed-loop filter uses them (landmarks measured by the rule
    of :mod:`feedback`: within ``max_range`` and the field of view of the nominal)."""
    return tuple(
        RangeBearingMeasurement(
            s.sensor.landmarks,
            s.sensor.noise,
            robot.model.heading_index,
            s.sensor.max_range,
            s.sensor.field_of_view,
        )
        for s in sensors
    )


def _closed_loop(robot: Robot, controls: FloatArray, sensors: Sequence[Sensor]) -> ClosedLoopBelief:
    """LQG-MP belief of a robot with feedback; errors located under ``robot.feedback``."""
    assert robot.feedback is not None
    u = np.asarray(controls, dtype=float)
    try:
        gains = robot.feedback.gains(robot.model, robot.uncertainty, u)
    except InvalidInputError as exc:
        raise InvalidInputError(exc.message, ("robot", "feedback", *exc.loc)) from None
    with np.errstate(over="ignore", invalid="ignore"):
        closed = closed_loop_belief(
            robot.model,
            robot.uncertainty,
            u,
            gains,
            measurement_models(robot, sensors),
            robot.feedback.update_every,
        )
    if not np.all(np.isfinite(closed.joint_cov)):
        raise InvalidInputError(
            "the closed-loop belief overflowed to a non-finite value; the feedback gain "
            f"amplifies deviations (spectral radius of A + B L up to "
            f"{np.max(closed.spectral_radius):.4g}): check its magnitude and sign",
            ("robot", "feedback"),
        )
    return closed


def _report_of(
    robot: Robot,
    belief: Belief,
    sensors: Sequence[Sensor],
    closed_loop: ClosedLoopBelief | None = None,
) -> PropagationReport:
    """:func:`predict`'s checks and measurements for a propagated belief."""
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
    return PropagationReport(times, belief, measurements, closed_loop)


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
        (x, y, heading) in m, m, rad; heading 0 for models without one. ``states``
        itself when its states are (x, y, heading) already (no copy).
    """
    h = robot.model.heading_index
    if h == 2 and states.shape[-1] == 3:
        return states
    heading = states[..., h] if h is not None else np.zeros(states.shape[:-1])
    return np.concatenate([states[..., :2], heading[..., None]], axis=-1)


@dataclass(frozen=True, eq=False)
class World:
    """What the robot may collide with: Gaussian obstacles and occupancy grids."""

    obstacles: tuple[Obstacle, ...] = ()
    grids: tuple[Grid, ...] = ()


@dataclass(frozen=True, eq=False)
class Candidate:
    """One candidate trajectory of a batch: a robot and its controls (T, m)."""

    robot: Robot
    controls: FloatArray


#: Sample-states per Monte Carlo chunk: peak memory is set by this, not by the samples.
CHUNK_STATES = 1 << 17
#: A batch simulates and tests the same chunk of several candidates at once, up to this
#: many times :data:`CHUNK_STATES` sample-states in all (its peak memory is that many
#: times a single run's).
BATCH_CHUNK_FACTOR = 2


def chunk_samples(steps: int) -> int:
    """Trajectories per chunk for ``steps`` controls: a whole number of generator
    blocks, about :data:`CHUNK_STATES` sample-states."""
    blocks = max(1, CHUNK_STATES // ((steps + 1) * BLOCK_SAMPLES))
    return blocks * BLOCK_SAMPLES


def assess(
    robot: Robot,
    controls: FloatArray,
    world: World = World(),
    *,
    sensors: Sequence[Sensor] = (),
    monte_carlo: MonteCarloOptions | None = None,
    progress: Callable[[float], None] | None = None,
    deadline: Deadline | None = None,
    trajectory_bound: str = "union",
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
    trajectory_bound : {"union", "hunter"}
        The analytic trajectory upper bound: the union bound, or Hunter's bound over
        consecutive states (:mod:`trajectory_bound`; tighter where an obstacle is near
        for several states, and about 1-3 ms per pair of consecutive states that
        matters).
    """
    try:
        return _assess_all(
            [Candidate(robot, controls)],
            world,
            sensors,
            monte_carlo,
            progress,
            deadline,
            trajectory_bound,
        )[0]
    except _CandidateError as exc:
        raise exc.error from None


def assess_batch(
    candidates: Sequence[Candidate],
    world: World = World(),
    *,
    sensors: Sequence[Sensor] = (),
    monte_carlo: MonteCarloOptions | None = None,
    progress: Callable[[float], None] | None = None,
    deadline: Deadline | None = None,
    trajectory_bound: str = "union",
) -> list[RiskReport]:
    """:func:`assess` for many candidates against one world, evaluated together.

    Every candidate's report is identical, bit for bit, to :func:`assess` of that
    candidate alone with the same world and options: the candidates share their common
    random numbers (drawn once per chunk of samples: the same seed gives every
    candidate the same initial states, parameters, noise and world draws) and are
    vectorized together only where each one's numbers come out as alone (elementwise
    work; the analytic disc integrals, whose rows are independent; the same Monte
    Carlo chunks, each candidate's sample moments and counts reduced on its own).

    Parameters
    ----------
    candidates : sequence of Candidate
    world, sensors, monte_carlo, progress, deadline, trajectory_bound
        As :func:`assess`; ``progress`` reports the batch's completed fraction.

    Returns
    -------
    list of RiskReport
        In the order of ``candidates``.

    Raises
    ------
    InvalidInputError
        For candidate k, with ``loc`` ``("candidates", k, *loc)``, ``loc`` as
        :func:`assess` would give.
    """
    try:
        return _assess_all(
            candidates, world, sensors, monte_carlo, progress, deadline, trajectory_bound
        )
    except _CandidateError as exc:
        loc = ("candidates", exc.index, *exc.error.loc)
        raise InvalidInputError(exc.error.message, loc) from None


class _CandidateError(Exception):
    """An InvalidInputError of candidate ``index`` (unwrapped at the public edge)."""

    def __init__(self, index: int, error: InvalidInputError) -> None:
        super().__init__(error.message)
        self.index = index
        self.error = error


@contextmanager
def _of_candidate(index: int) -> Iterator[None]:
    try:
        yield
    except InvalidInputError as exc:
        raise _CandidateError(index, exc) from None


def _groups(keys: Sequence[Hashable]) -> list[list[int]]:
    """Indices grouped by equal key, groups in order of first appearance."""
    out: dict[Hashable, list[int]] = {}
    for i, key in enumerate(keys):
        out.setdefault(key, []).append(i)
    return list(out.values())


def _assess_all(
    candidates: Sequence[Candidate],
    world: World,
    sensors: Sequence[Sensor],
    monte_carlo: MonteCarloOptions | None,
    progress: Callable[[float], None] | None,
    deadline: Deadline | None,
    trajectory_bound: str = "union",
) -> list[RiskReport]:
    if trajectory_bound not in TRAJECTORY_BOUNDS:
        raise InvalidInputError(
            f"must be one of {list(TRAJECTORY_BOUNDS)}, got {trajectory_bound!r}",
            ("trajectory_bound",),
        )
    predictions = _predict_all(candidates, sensors)
    obstacle_analytic = _obstacle_analytic(candidates, predictions, world.obstacles)
    grid_analytic = _grid_analytic(candidates, predictions, world.grids, deadline)
    check_deadline(deadline)
    pairs: list[list[FloatArray]] = [[] for _ in candidates]
    grid_chains: list[list[float]] = [[] for _ in candidates]
    lowers: list[float | None] = [None] * len(candidates)
    if trajectory_bound == "hunter":
        pairs = _pair_terms(candidates, predictions, world, obstacle_analytic)
        grid_chains = _grid_chain_terms(candidates, predictions, world.grids, deadline)
        lowers = _pairwise_lowers(
            candidates, predictions, world, obstacle_analytic, grid_analytic, pairs, deadline
        )
    sampled: list[_Sampled | None] = [None] * len(candidates)
    if monte_carlo is not None and "plain" in monte_carlo.estimators:
        sampled = list(
            _monte_carlo_all(candidates, world, monte_carlo, progress, deadline, sensors)
        )
    others = _other_estimators(candidates, world, monte_carlo, deadline)
    return [
        _report(world, monte_carlo, *parts)
        for parts in zip(
            predictions,
            obstacle_analytic,
            grid_analytic,
            pairs,
            grid_chains,
            lowers,
            sampled,
            others,
            strict=True,
        )
    ]


def _other_estimators(
    candidates: Sequence[Candidate],
    world: World,
    options: MonteCarloOptions | None,
    deadline: Deadline | None,
) -> list[list[EstimatorResult]]:
    """The estimators besides plain sampling, per candidate in request order; each
    derives its streams from the seed, so candidates share their draws."""
    names = [] if options is None else [e for e in options.estimators if e != "plain"]
    out: list[list[EstimatorResult]] = [[] for _ in candidates]
    if not names:
        return out
    assert options is not None
    grids = [(g.id, g.grid) for g in world.grids]
    for k, c in enumerate(candidates):
        with _of_candidate(k):
            if c.robot.feedback is not None:
                raise InvalidInputError(
                    f"{', '.join(names)} need an open-loop robot (no feedback): the closed "
                    "loop is sampled by the plain estimator only",
                    ("monte_carlo", "estimators"),
                )
            for name in names:
                check_deadline(deadline)
                try:
                    found = _OTHER_ESTIMATORS[name](
                        c.robot.model,
                        c.robot.uncertainty,
                        c.robot.shape,
                        c.controls,
                        world.obstacles,
                        grids,
                        samples=options.samples,
                        seed=options.seed,
                        deadline=deadline,
                    )
                except InvalidInputError as exc:
                    # The estimators name their own options; they are the request's.
                    if exc.loc[:1] in (("samples",), ("seed",)):
                        raise InvalidInputError(exc.message, ("monte_carlo", *exc.loc)) from None
                    raise
                out[k].append(found)
    return out


def _grid_analytic(
    candidates: Sequence[Candidate],
    predictions: Sequence[PropagationReport],
    grids: Sequence[Grid],
    deadline: Deadline | None,
) -> list[list[grid_mod.GridGaussianRisk]]:
    """Each grid's estimate, interval and bounds (:func:`grid.gaussian_risk`) for every
    candidate: one call per grid and robot shape, with the steps of all its candidates
    stacked (a step's numbers depend only on its own mean and covariance)."""
    moments = [
        pose_moments(c.robot, p.belief) for c, p in zip(candidates, predictions, strict=True)
    ]
    out: list[list[grid_mod.GridGaussianRisk]] = [[] for _ in candidates]
    keys = [(id(c.robot.shape), m[0].shape[1]) for c, m in zip(candidates, moments, strict=True)]
    for group in _groups(keys):
        shape = candidates[group[0]].robot.shape
        means = np.concatenate([moments[k][0] for k in group])
        covs = np.concatenate([moments[k][1] for k in group])
        ends = np.cumsum([moments[k][0].shape[0] for k in group])[:-1]
        for g in grids:
            check_deadline(deadline)
            try:
                found = grid_mod.gaussian_risk(g.grid, shape, means, covs, deadline=deadline)
            except InvalidInputError:
                # Find the candidate at fault, one by one.
                for k in group:
                    with _of_candidate(k):
                        grid_mod.gaussian_risk(g.grid, shape, *moments[k])
                raise
            parts = zip(
                *(
                    np.split(a, ends)
                    for a in (
                        found.estimate,
                        found.std_error,
                        found.ci95,
                        found.upper_bound,
                        found.lower_bound,
                    )
                ),
                strict=True,
            )
            for k, (estimate, se, ci, upper, lower) in zip(group, parts, strict=True):
                out[k].append(
                    grid_mod.GridGaussianRisk(estimate, se, ci, upper, lower, found.points)
                )
    return out


def _pair_terms(
    candidates: Sequence[Candidate],
    predictions: Sequence[PropagationReport],
    world: World,
    obstacle_analytic: Sequence[Sequence[_ObstacleAnalytic]],
) -> list[list[FloatArray]]:
    """Lower bounds on P(collision with obstacle k at t and at t+1) for every candidate
    (:func:`trajectory_bound.pair_lower_bounds`, all candidates in one call), for
    Hunter's bound; zeros where there is none (moving obstacles, skipped pairs)."""
    if not world.obstacles:
        return [[] for _ in candidates]
    cases = [
        pair_case(
            c.robot.shape,
            p.belief,
            world.obstacles,
            robot_turns=c.robot.model.heading_index is not None,
            relative_means=[m for m, _, _ in analytic],
            relative_covs=[cov for _, cov, _ in analytic],
        )
        for c, p, analytic in zip(candidates, predictions, obstacle_analytic, strict=True)
    ]
    uppers = [[a.value for _, _, a in analytic] for analytic in obstacle_analytic]
    return pair_lower_bounds(cases, upper_terms=uppers, skip_fraction=PAIR_SKIP_FRACTION)


def _pairwise_lowers(
    candidates: Sequence[Candidate],
    predictions: Sequence[PropagationReport],
    world: World,
    obstacle_analytic: Sequence[Sequence[_ObstacleAnalytic]],
    grid_analytic: Sequence[Sequence[grid_mod.GridGaussianRisk]],
    pairs: Sequence[Sequence[FloatArray]],
    deadline: Deadline | None,
) -> list[float | None]:
    """The pairwise lower bound on P(any collision) over the static Gaussian obstacles of
    every candidate (:func:`trajectory_lower_bound.pairwise_lower_bound`); None where it
    cannot beat a grid's largest lower bound (Hunter's bound over the obstacles alone is
    no higher: the pairwise bound is below it) or uses a single event."""
    out: list[float | None] = []
    for c, p, analytic, grids, pair in zip(
        candidates, predictions, obstacle_analytic, grid_analytic, pairs, strict=True
    ):
        check_deadline(deadline)
        floor = max((float(np.max(g.lower_bound)) for g in grids), default=0.0)
        if hunter_upper_bound([a.value for _, _, a in analytic], pair) <= floor:
            out.append(None)
            continue
        found = pairwise_lower_bound(
            c.robot.shape,
            p.belief,
            world.obstacles,
            [m for m, _, _ in analytic],
            [cov for _, cov, _ in analytic],
            [a.value if a.kind == "exact" else a.lower_bound for _, _, a in analytic],
            [a.value for _, _, a in analytic],
            floor=floor,
        )
        out.append(found.value if found.events.size > 1 else None)
    return out


def _grid_chain_terms(
    candidates: Sequence[Candidate],
    predictions: Sequence[PropagationReport],
    grids: Sequence[Grid],
    deadline: Deadline | None,
) -> list[list[float]]:
    """Each grid's chain bound on P(collision with it at some state) for every candidate
    (:func:`trajectory_bound.grid_chain_bounds`, one call per grid and robot shape)."""
    out: list[list[float]] = [[0.0] * len(grids) for _ in candidates]
    keys = [(id(c.robot.shape), c.robot.model.heading_index is not None) for c in candidates]
    for group in _groups(keys):
        robot = candidates[group[0]].robot
        beliefs = [predictions[k].belief for k in group]
        for j, g in enumerate(grids):
            check_deadline(deadline)
            found = grid_chain_bounds(
                g.grid,
                robot.shape,
                beliefs,
                robot_turns=robot.model.heading_index is not None,
                skip_fraction=PAIR_SKIP_FRACTION,
                deadline=deadline,
            )
            for k, value in zip(group, found, strict=True):
                out[k][j] = value
    return out


def _predict_all(
    candidates: Sequence[Candidate], sensors: Sequence[Sensor]
) -> list[PropagationReport]:
    """:func:`predict` of every candidate; one propagation per robot and horizon."""
    beliefs: dict[int, Belief] = {}
    closed: dict[int, ClosedLoopBelief] = {}
    for k, c in enumerate(candidates):
        if c.robot.feedback is not None:  # gains depend on each plan: one at a time
            with _of_candidate(k):
                closed[k] = _closed_loop(c.robot, c.controls, sensors)
                beliefs[k] = closed[k].belief()
    open_loop = [k for k, c in enumerate(candidates) if c.robot.feedback is None]
    for part in _groups(
        [(id(candidates[k].robot), candidates[k].controls.shape) for k in open_loop]
    ):
        group = [open_loop[i] for i in part]
        robot = candidates[group[0]].robot
        controls = np.stack([candidates[k].controls for k in group])
        found = propagate_many(robot.model, robot.uncertainty, controls)
        beliefs.update(zip(group, found, strict=True))
    out = []
    for k, c in enumerate(candidates):
        with _of_candidate(k):
            out.append(_report_of(c.robot, beliefs[k], sensors, closed.get(k)))
    return out


_ObstacleAnalytic = tuple[FloatArray, FloatArray, AnalyticCollision]


def _obstacle_analytic(
    candidates: Sequence[Candidate],
    predictions: Sequence[PropagationReport],
    obstacles: Sequence[Obstacle],
) -> list[list[_ObstacleAnalytic]]:
    """Relative positions and analytic probabilities of every (candidate, obstacle);
    the disc integrals of all candidates in one vectorized call."""
    for k, c in enumerate(candidates):
        for j, o in enumerate(obstacles):
            with _of_candidate(k):
                check_horizon(o.motion, c.controls.shape[0], ("obstacles", j, "motion"))
    relative = [
        [
            relative_position(p.belief.position_mean, p.belief.position_cov, o, c.robot.model.dt)
            for o in obstacles
        ]
        for c, p in zip(candidates, predictions, strict=True)
    ]
    cases = [
        AnalyticCase(
            c.robot.shape,
            [mean for mean, _ in rel],
            [cov for _, cov in rel],
            robot_turns=c.robot.model.heading_index is not None,
        )
        for c, rel in zip(candidates, relative, strict=True)
    ]
    try:
        analytic = analytic_collisions_many(cases, list(obstacles))
    except InvalidInputError as exc:
        index, *loc = exc.loc
        assert isinstance(index, int)
        error = InvalidInputError(
            f"relative position to this obstacle: {exc.message}", ("obstacles", *loc)
        )
        raise _CandidateError(index, error) from None
    return [
        [(m, c, a) for (m, c), a in zip(rel, values, strict=True)]
        for rel, values in zip(relative, analytic, strict=True)
    ]


def _report(
    world: World,
    options: MonteCarloOptions | None,
    prediction: PropagationReport,
    obstacle_analytic: list[_ObstacleAnalytic],
    grid_analytic: list[grid_mod.GridGaussianRisk],
    pairs: list[FloatArray],
    grid_chains: list[float],
    pairwise_lower: float | None,
    sampled: _Sampled | None,
    others: list[EstimatorResult],
) -> RiskReport:
    """One candidate's report from its analytic and Monte Carlo results."""
    obstacles, grids = world.obstacles, world.grids
    belief = prediction.belief
    obstacle_terms = [a.value for _, _, a in obstacle_analytic]
    grid_sums = [float(np.sum(g.upper_bound)) for g in grid_analytic]
    terms = obstacle_terms + [g.upper_bound for g in grid_analytic]
    union = float(min(1.0, sum(float(np.sum(t)) for t in terms))) if terms else 0.0
    upper = union
    if grid_chains or any(p is not None and np.any(p > 0) for p in pairs):
        # Hunter's bound over the obstacles' chains, and each grid by the smaller of its
        # summed per-state bounds and its chains: never above the union bound.
        grid_part = sum(min(s, c) for s, c in zip(grid_sums, grid_chains, strict=True))
        upper = min(union, hunter_upper_bound(obstacle_terms, pairs) + grid_part, 1.0)
    hunter = upper < union
    lower_terms = [a.value for _, _, a in obstacle_analytic if a.kind == "exact"]
    lower_terms += [a.lower_bound for _, _, a in obstacle_analytic if a.lower_bound is not None]
    lower_terms += [g.lower_bound for g in grid_analytic]
    lower = max((float(np.max(t)) for t in lower_terms), default=0.0) if terms else 0.0
    pairwise = pairwise_lower is not None and pairwise_lower > lower
    if pairwise:
        assert pairwise_lower is not None
        lower = pairwise_lower

    obstacle_mc: list[tuple[FloatArray, FloatArray] | None] = [None] * len(obstacles)
    grid_mc: list[tuple[FloatArray, FloatArray] | None] = [None] * len(grids)
    summary = None
    trajectory_mc: tuple[float, tuple[float, float]] | None = None
    mc_upper: float | None = None
    if sampled is not None:
        obstacle_mc, grid_mc = list(sampled.obstacles), list(sampled.grids)
        trajectory_mc, mc_upper, summary = sampled.trajectory, sampled.upper, sampled.summary
    elif options is not None:  # only other estimators ran
        summary = MonteCarloSummary(options.samples, options.seed, None, None, 0)

    note = "" if belief.exact else LINEARIZED_NOTE
    obstacle_risks = []
    for j, (obstacle, (rel_mean, rel_cov, a), mc) in enumerate(
        zip(obstacles, obstacle_analytic, obstacle_mc, strict=True)
    ):
        series = CollisionSeries(
            a.value,
            a.kind,
            a.method + ("" if obstacle.motion is None else MOVING_NOTE) + note,
            a.lower_bound,
            *_fractions(mc),
            estimates=tuple(r.obstacles[j] for r in others),
        )
        obstacle_risks.append(ObstacleRisk(obstacle.id, rel_mean, rel_cov, series))
    grid_risks = [
        GridRisk(
            g.id,
            CollisionSeries(
                # The estimate within the true bounds (a QMC rule can miss a tiny mass).
                np.clip(found.estimate, found.lower_bound, found.upper_bound),
                grid_mod.GAUSSIAN_KIND,
                GRID_METHOD + note,
                found.lower_bound,
                *_fractions(mc),
                estimates=tuple(r.grids[j] for r in others),
                analytic_upper_bound=found.upper_bound,
                analytic_ci95=found.ci95,
                analytic_bound_method=GRID_BOUND_METHOD + note,
            ),
        )
        for j, (g, found, mc) in enumerate(zip(grids, grid_analytic, grid_mc, strict=True))
    ]
    trajectory = TrajectoryRisk(
        upper,
        (HUNTER_METHOD if hunter else UNION_BOUND_METHOD) + note,
        lower if lower_terms else None,
        (PAIRWISE_LOWER_METHOD if pairwise else MAX_LOWER_BOUND_METHOD) + note,
        decide(upper, belief.exact, mc_upper),
        monte_carlo=None if trajectory_mc is None else trajectory_mc[0],
        monte_carlo_ci95=None if trajectory_mc is None else trajectory_mc[1],
        monte_carlo_upper_bound=mc_upper,
        estimates=tuple(r.trajectory for r in others),
    )
    return RiskReport(
        prediction.times,
        belief,
        obstacle_risks,
        grid_risks,
        prediction.measurements,
        trajectory,
        summary,
        prediction.closed_loop,
    )


def _fractions(
    mc: tuple[FloatArray, FloatArray] | None,
) -> tuple[FloatArray | None, FloatArray | None]:
    """An object's Monte Carlo fractions and intervals, or (None, None) without."""
    return (None, None) if mc is None else mc


# --------------------------------------------------------------------------- Monte Carlo


@dataclass(frozen=True)
class _Sampled:
    """One candidate's Monte Carlo results: per-state fractions with their Wilson
    intervals for each obstacle and grid, the trajectory fraction with its interval and
    its one-sided upper bound, and the summary."""

    obstacles: list[tuple[FloatArray, FloatArray]]
    grids: list[tuple[FloatArray, FloatArray]]
    trajectory: tuple[float, tuple[float, float]]
    upper: float
    summary: MonteCarloSummary


class _Run:
    """One candidate's Monte Carlo state, filled chunk by chunk: hit counts per object
    (obstacles, then grids) and state, trajectories with any hit, sample moments, FCL
    queries, and the first K trajectories with their first collisions (state index,
    object index)."""

    def __init__(self, objects: int, steps: int, n_state: int, keep: int, moments: bool) -> None:
        self.counts = np.zeros((objects, steps + 1), dtype=np.int64)
        self.any_hit = 0
        self.moments = MomentAccumulator() if moments else None
        self.fcl_queries = 0
        self.kept = np.empty((keep, steps + 1, n_state))
        self.first_state = np.full(keep, steps + 1, dtype=np.int64)  # T+1: none yet
        self.first_object = np.full(keep, -1, dtype=np.int64)

    def first_hits(self, obj: int, hits: BoolArray, start: int) -> None:
        """Record object ``obj``'s hits (N, T+1) of the chunk from sample ``start`` as the
        first collision of kept trajectories that had none before that state."""
        rows = min(self.kept.shape[0] - start, hits.shape[0])
        if rows <= 0:
            return
        mine = hits[:rows]
        first = np.where(mine.any(axis=1), mine.argmax(axis=1), hits.shape[1])
        earlier = np.flatnonzero(first < self.first_state[start : start + rows])
        # Strictly earlier only: at a tie the object first in world order keeps it.
        self.first_state[start + earlier] = first[earlier]
        self.first_object[start + earlier] = obj

    def summary(self, ids: list[str], options: MonteCarloOptions) -> MonteCarloSummary:
        mean = cov = None
        if self.moments is not None:
            mean, cov = self.moments.result()
            if not np.all(np.isfinite(cov)):
                raise _overflowed("the sample covariance")
        steps = self.kept.shape[1] - 1
        first: list[tuple[int, str] | None] = [
            None if t > steps else (int(t), ids[j])
            for t, j in zip(self.first_state, self.first_object, strict=True)
        ]
        kept = self.kept if options.return_samples else None
        return MonteCarloSummary(
            options.samples, options.seed, mean, cov, self.fcl_queries, kept, first
        )


def _overflowed(what: str) -> InvalidInputError:
    return InvalidInputError(
        f"{what} overflowed to non-finite values; check the magnitudes of the controls, dt, "
        "noise and parameters",
        ("controls",),
    )


def _parts(items: list[int], most: int) -> list[list[int]]:
    """``items`` in consecutive parts of near-equal size, at most ``most`` each."""
    count = -(-len(items) // max(1, most))
    size = -(-len(items) // count)
    return [items[i : i + size] for i in range(0, len(items), size)]


def _monte_carlo_all(
    candidates: Sequence[Candidate],
    world: World,
    options: MonteCarloOptions,
    progress: Callable[[float], None] | None,
    deadline: Deadline | None,
    sensors: Sequence[Sensor] = (),
) -> list[_Sampled]:
    """Sample whole trajectories in chunks and count collisions, for every candidate.

    A robot with feedback runs its closed loop in every sample (true state, noisy
    measurements of ``sensors``, filter, controller: :func:`sampling.simulate_feedback`),
    with the same initial, parameter and noise draws as the open loop.

    Every static quantity (initial state, parameters, each obstacle's centre, each
    grid's cells) is drawn once per trajectory from its own stream
    (:class:`streams.Streams`); control and process noise anew at every step. The
    draws of a chunk are made once and shared by the candidates (common random
    numbers). Candidates with the same horizon share chunks; those with the same robot
    are simulated and tested together, at most ``BATCH_CHUNK_FACTOR`` chunks' worth of
    sample-states at once. Peak memory is set by :func:`chunk_samples`, whatever
    ``options.samples``.
    """
    n = options.samples
    streams = Streams(options.seed)
    centre_factors = [covariance_factor(o.cov) for o in world.obstacles]
    grid_seeds = [streams.grid_seed(g.id) for g in world.grids]
    objects = len(world.obstacles) + len(world.grids)
    runs = [
        _Run(
            objects,
            c.controls.shape[0],
            c.robot.model.n_state,
            options.return_samples,
            options.moments,
        )
        for c in candidates
    ]
    done = 0  # sample-trajectories of all candidates
    for group in _groups([c.controls.shape[0] for c in candidates]):
        steps = candidates[group[0]].controls.shape[0]
        size = chunk_samples(steps)
        for start in range(0, n, size):
            check_deadline(deadline)
            stop = min(n, start + size)
            draws = StreamDraws(streams, start, stop, steps)
            # A moving obstacle's centres depend on the robot's dt: once per dt.
            centres: dict[float, list[FloatArray]] = {}
            most = BATCH_CHUNK_FACTOR * CHUNK_STATES // ((stop - start) * (steps + 1))
            for same_robot in _groups([id(candidates[k].robot) for k in group]):
                dt = candidates[group[same_robot[0]]].robot.model.dt
                if dt not in centres:
                    centres[dt] = _centres(world, draws, centre_factors, dt)
                for part in _parts([group[k] for k in same_robot], most):
                    _chunk(candidates, part, runs, world, draws, centres[dt], grid_seeds, sensors)
            done += (stop - start) * len(group)
            if progress:
                progress(done / (n * len(candidates)))
    ids = [o.id for o in world.obstacles] + [g.id for g in world.grids]
    summaries = []
    for k, run in enumerate(runs):
        with _of_candidate(k):
            summaries.append(run.summary(ids, options))
    # The intervals of all candidates in one call each (they are elementwise).
    counts = np.concatenate([run.counts.reshape(-1) for run in runs])
    fractions, intervals = counts / n, wilson_interval(counts, n)
    any_hit = np.array([run.any_hit for run in runs])
    trajectory_ci = wilson_interval(any_hit, n)
    uppers = clopper_pearson_upper(any_hit, n, DECISION_LEVEL)
    out, offset = [], 0
    for k, (run, summary) in enumerate(zip(runs, summaries, strict=True)):
        t1 = run.counts.shape[1]
        rows = [slice(offset + j * t1, offset + (j + 1) * t1) for j in range(objects)]
        series = [(fractions[r], intervals[r]) for r in rows]
        offset += objects * t1
        lo, hi = trajectory_ci[k]
        out.append(
            _Sampled(
                series[: len(world.obstacles)],
                series[len(world.obstacles) :],
                (run.any_hit / n, (float(lo), float(hi))),
                float(uppers[k]),
                summary,
            )
        )
    return out


def _centres(
    world: World, draws: StreamDraws, factors: list[FloatArray], dt: float
) -> list[FloatArray]:
    """Each obstacle's sampled centres in the chunk ``draws``, from its own streams:
    (N, 2) for a static one, drawn once per trajectory; (N, T+1, 2) for a moving one
    (:func:`moving.sample_centres`: c_0 as a static centre, its velocity once per
    trajectory, its walk or an independent track's draws per step)."""
    out = []
    for o, factor in zip(world.obstacles, factors, strict=True):
        z = draws.once(OBSTACLE, 2, o.id)
        if o.motion is None:
            out.append(o.mean + z @ factor.T)
            continue
        velocity, steps = needs_normals(o.motion)
        normals = MotionNormals(
            z,
            draws.once(OBSTACLE_VELOCITY, 2, o.id) if velocity else None,
            draws.all_steps(OBSTACLE_STEPS, 2, o.id) if steps else None,
        )
        out.append(sample_centres(o.mean, o.cov, o.motion, draws.steps, dt, normals))
    return out


def _chunk(
    candidates: Sequence[Candidate],
    part: list[int],
    runs: list[_Run],
    world: World,
    draws: StreamDraws,
    centres: list[FloatArray],
    grid_seeds: list[int],
    sensors: Sequence[Sensor] = (),
) -> None:
    """One chunk of samples of the candidates ``part`` (same robot and horizon),
    simulated and tested together; counts reduced per candidate."""
    robot = candidates[part[0]].robot
    controls = np.stack([candidates[k].controls for k in part])
    if robot.feedback is not None:
        states = _closed_loop_states(candidates, part, draws, sensors)
    else:
        states, _ = simulate_many(robot.model, robot.uncertainty, controls, draws)
    count, size, t1 = states.shape[:3]
    start = draws.start
    if runs[part[0]].moments is not None:
        means, scatters = chunk_moments(states)
    else:
        # Only finiteness: one sum per candidate and state component.
        means, scatters = states.sum(axis=1), None
    for c, k in enumerate(part):
        # A non-finite state makes the mean (or sum) non-finite: no separate pass.
        if not np.all(np.isfinite(means[c])):
            raise _CandidateError(k, _overflowed("sampled states"))
        accumulator = runs[k].moments
        if accumulator is not None:
            assert scatters is not None
            accumulator.add_moments(size, means[c], scatters[c])
        keep = min(runs[k].kept.shape[0], draws.stop) - start
        if keep > 0:
            runs[k].kept[start : start + keep] = states[c, :keep]
    # (C N, T+1, n): a view (C and N are adjacent in the layout of simulate_many).
    flat = states.transpose(2, 0, 1, 3).reshape(t1, count * size, -1).transpose(1, 0, 2)
    poses = poses_of(robot, flat)
    blocks = [slice(c * size, (c + 1) * size) for c in range(count)]
    union = np.zeros((count * size, t1), dtype=bool)  # any object hit
    # Hits per candidate and state as one product: float32 sums of 0/1 are exact integers
    # below 2**24 samples (a chunk holds far fewer), in any order.
    ones = np.ones(size, dtype=np.float32)
    for j, hits in enumerate(
        _object_hits(robot, part, runs, world, poses, blocks, draws, centres, grid_seeds)
    ):
        per_candidate = (ones @ hits.reshape(count, size, t1).astype(np.float32)).astype(np.int64)
        union |= hits
        for c, k in enumerate(part):
            runs[k].counts[j] += per_candidate[c]
            runs[k].first_hits(j, hits[blocks[c]], start)
    trajectories = np.count_nonzero(union.reshape(count, size, t1).any(axis=2), axis=1)
    for c, k in enumerate(part):
        runs[k].any_hit += int(trajectories[c])


def _closed_loop_states(
    candidates: Sequence[Candidate], part: list[int], draws: StreamDraws, sensors: Sequence[Sensor]
) -> FloatArray:
    """Closed-loop states (C, N, T+1, n) of the candidates ``part`` (same robot), one
    plan at a time (each has its own gains); the Monte Carlo's estimates are not kept."""
    robot = candidates[part[0]].robot
    assert robot.feedback is not None
    models = measurement_models(robot, sensors)
    out = []
    for k in part:
        controls = candidates[k].controls
        with _of_candidate(k):
            gains = robot.feedback.gains(robot.model, robot.uncertainty, controls)
        out.append(
            simulate_feedback(
                robot.model,
                robot.uncertainty,
                controls,
                gains,
                draws,
                models,
                [s.id for s in sensors],
                robot.feedback.update_every,
            ).states
        )
    return np.stack(out)


def _object_hits(
    robot: Robot,
    part: list[int],
    runs: list[_Run],
    world: World,
    poses: FloatArray,
    blocks: list[slice],
    draws: StreamDraws,
    centres: list[FloatArray],
    grid_seeds: list[int],
) -> Iterator[BoolArray]:
    """Collision indicators (C N, T+1) of the candidates ``part`` at ``poses`` with each
    object in world order (obstacles, then grids); FCL queries counted per candidate."""
    count = len(part)
    together: PosedRobot | None = None
    alone: list[PosedRobot] | None = None
    for obstacle, centre in zip(world.obstacles, centres, strict=True):
        if robot.shape.is_convex and obstacle.shape.is_convex:
            # Elementwise per pose and no FCL query to count: every candidate at once.
            if together is None:
                together = PosedRobot(robot.shape, poses)
            # (C N, 2), or (C N, T+1, 2) for a moving obstacle.
            tiled = np.tile(centre, (count,) + (1,) * (centre.ndim - 1))
            yield sampled_collisions_counted(together, obstacle.shape, tiled).hits
            continue
        if alone is None:
            alone = [PosedRobot(robot.shape, poses[b]) for b in blocks]
        hits = np.empty(poses.shape[:2], dtype=bool)
        for c, k in enumerate(part):
            found = sampled_collisions_counted(alone[c], obstacle.shape, centre)
            runs[k].fcl_queries += found.fcl_queries
            hits[blocks[c]] = found.hits
        yield hits
    for g, seed in zip(world.grids, grid_seeds, strict=True):
        hits = np.empty(poses.shape[:2], dtype=bool)
        for b in blocks:
            # Row r of a block is world sample start + r: one call per candidate.
            hits[b] = grid_mod.sample_grid_collisions(
                g.grid, robot.shape, poses[b], seed, draws.start
            )
        yield hits
