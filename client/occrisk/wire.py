"""Request and response models of the occrisk HTTP API v1: the wire format, defined once.

The service validates requests with these models and serialises responses with
them; the client builds requests and parses responses with the same classes.
Units: metres, radians, seconds; covariances in the squared units of their vector.
Matrices are lists of rows. Checks that need the motion model (dimensions,
symmetry, positive semi-definiteness) are made by the service, which reports them
as 422 errors with the offending field's ``loc``.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    field_validator,
    model_validator,
)

#: Largest magnitude accepted for any number (m, rad, s and their squares alike): far
#: beyond any physical robot, and small enough that squares and sums stay finite.
MAX_MAGNITUDE = 1e15

# strict: true/false and "0.1" are not numbers (an int is).
Finite = Annotated[
    float, Field(strict=True, allow_inf_nan=False, ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE)
]
Positive = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False, le=MAX_MAGNITUDE)]
#: Sizes (radius, length, width; m): at least a nanometre, so probabilities stay
#: representable next to positions of up to MAX_MAGNITUDE.
MIN_SIZE = 1e-9
Size = Annotated[float, Field(strict=True, ge=MIN_SIZE, allow_inf_nan=False, le=MAX_MAGNITUDE)]
Probability = Annotated[float, Field(strict=True, ge=0, le=1, allow_inf_nan=False)]
Vector = list[Finite]
Matrix = list[list[Finite]]
OutMatrix = list[list[float]]
Point = Annotated[list[Finite], Field(min_length=2, max_length=2)]
Interval = Annotated[list[float], Field(min_length=2, max_length=2)]
AnalyticKind = Literal["exact", "upper_bound", "estimate"]
#: The Monte Carlo estimators: plain sampling (the estimate of record) and the two
#: variance-reduced ones (conditional on the robot sample with randomized Sobol points;
#: importance sampling toward the most likely collisions, for rare events).
EstimatorName = Literal["plain", "conditional_qmc", "importance"]
#: The analytic trajectory bounds: the union bound over states and objects (and the
#: largest single state as the lower bound), or Hunter's bound over consecutive states
#: (tighter near obstacles and grids, ~1-3 ms per pair) with the pairwise (de Caen,
#: Dawson-Sankoff) lower bound.
TrajectoryBound = Literal["union", "hunter"]


def _trajectory_bound_field() -> Any:
    return Field(
        default="union",
        description=(
            "analytic trajectory bounds: union (upper: sum of the per-state terms; lower: the "
            "largest one) or hunter (upper: minus lower bounds on collision at consecutive "
            "states, a grid's rectangles of cells counted once: tighter near obstacles and "
            "walls, about 1-3 ms per pair of states that matters; lower: also the pairwise "
            "de Caen and Dawson-Sankoff bounds over the static Gaussian obstacles)"
        ),
    )


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


# --------------------------------------------------------------------------- requests


class Motion(_Model):
    """Motion model and time step. ``A``/``B`` only for ``linear``; ``parameters``
    sets nominal parameter values (e.g. ``{"wheelbase": 2.5}``, required for ``bicycle``
    unless the wheelbase is declared uncertain in ``robot.parameters``)."""

    model: Literal["unicycle", "bicycle", "point", "linear"] = Field(
        description=(
            "motion model: unicycle (x, y, heading | v, omega), bicycle (x, y, heading | "
            "v, steering), point (x, y | vx, vy) or linear (A, B)"
        )
    )
    dt: Positive = Field(description="time step (s); controls are held for dt")
    A: Matrix | None = Field(
        default=None, description="linear model only: state matrix (n x n) of x' = A x + B u"
    )
    B: Matrix | None = Field(default=None, description="linear model only: control matrix (n x m)")
    parameters: dict[str, Finite] = Field(
        default_factory=dict, description="nominal parameter values by name (e.g. wheelbase in m)"
    )


class GaussianBelief(_Model):
    """Initial belief N(mean, cov); ``cov`` may be singular (e.g. all zeros)."""

    mean: Vector = Field(description="initial state mean (n), in the state's units (m, m, rad)")
    cov: Matrix = Field(
        description="initial state covariance (n x n) in squared units; may be singular"
    )


class UncertainParameters(_Model):
    """Epistemic parameters theta ~ N(mean, cov), constant along a trajectory."""

    names: list[str] = Field(
        min_length=1, description="parameter names of the motion model (see GET /v1/models)"
    )
    mean: Vector = Field(description="parameter means, one per name")
    cov: Matrix = Field(
        description="parameter covariance (p x p), drawn once per sampled trajectory"
    )


class Circle(_Model):
    type: Literal["circle"]
    radius: Size = Field(description="radius (m)")


class Rectangle(_Model):
    """``length`` along the body x axis, ``width`` along y, centred; ``yaw`` (rad) is a
    fixed rotation within the body frame (an obstacle's orientation)."""

    type: Literal["rectangle"]
    length: Size = Field(description="side along the body x axis (m)")
    width: Size = Field(description="side along the body y axis (m)")
    yaw: Finite = Field(default=0.0, description="fixed rotation within the body frame (rad)")


class Polygon(_Model):
    """Simple polygon, convex or not (its edges may not cross or touch), with 3 to 64
    vertices in order (clockwise or counter-clockwise) in the body frame (relative to
    the pose / centre); ``yaw`` (rad) is a fixed rotation within the body frame."""

    type: Literal["polygon"]
    vertices: list[Point] = Field(min_length=3, max_length=64)
    yaw: Finite = 0.0


Shape = Annotated[Circle | Rectangle | Polygon, Field(discriminator="type")]
#: The tags pydantic puts into error paths after these fields (tagged unions).
_UNION_TAGS = {
    "shape": frozenset({"circle", "rectangle", "polygon"}),
    "motion": frozenset({"constant_velocity", "track"}),
    "world": frozenset({"inline", "ref"}),
}


def field_loc(loc: Sequence[str | int]) -> list[str | int]:
    """The path of a field in the request, from a pydantic error ``loc``: pydantic puts
    the tag of a tagged union into the path (``shape.circle.radius``,
    ``world.inline.obstacles``); the request has no such key (``shape.radius``), so the
    tag is dropped."""
    out: list[str | int] = []
    for part in loc:
        if out and isinstance(out[-1], str) and part in _UNION_TAGS.get(out[-1], ()):
            continue
        out.append(part)
    return out


class Feedback(_Model):
    """Closed-loop tracking of the plan (LQG). The controls are the nominal plan u_bar;
    x_bar follows from the noise-free model with the mean parameters; the robot applies
    u_t = u_bar_t + L_t (x_hat_t - x_bar_t) (heading difference wrapped to (-pi, pi]).
    x_hat is an extended Kalman filter started at the belief (no update at t = 0) that
    uses every sensor of the request after each prediction at t = k, 2k, ... (k =
    update_every); uncertain parameters are not estimated, only accounted for (Schmidt
    filter). Without sensors the loop corrects nothing: the belief is the open loop's."""

    gain: Literal["lqr"] | list[Matrix] = Field(
        description=(
            '"lqr": finite-horizon time-varying LQR gains along the nominal (backward '
            "Riccati on the linearization; L_t = -K_t), or the gains L_t themselves, T "
            "matrices m x n for t = 0..T-1"
        )
    )
    state_cost: Matrix | None = Field(
        default=None, description="LQR state weight (n x n, symmetric PSD); required with lqr"
    )
    control_cost: Matrix | None = Field(
        default=None,
        description="LQR control weight (m x m, symmetric positive definite); required with lqr",
    )
    terminal_cost: Matrix | None = Field(
        default=None, description="LQR weight of the last state (n x n, PSD); default state_cost"
    )
    update_every: int = Field(
        default=1, ge=1, strict=True, description="filter updates at states t = k, 2k, ..."
    )


class Robot(_Model):
    motion: Motion
    belief: GaussianBelief
    process_noise: Matrix | None = Field(
        default=None,
        description=(
            "Q (n x n) per step, added to the state every step (squared state units); "
            "default 0. Changing dt does not rescale it: use process_noise_rate for that"
        ),
    )
    process_noise_rate: Matrix | None = Field(
        default=None,
        description=(
            "Q per second (n x n, squared state units per s): the per-step Q is this times "
            "dt. Give at most one of process_noise and process_noise_rate"
        ),
    )
    control_noise: Matrix | None = Field(
        default=None, description="M (m x m), added to the commanded control every step; default 0"
    )
    parameters: UncertainParameters | None = None
    shape: Shape = Field(description="footprint in the body frame; turns with the heading")
    feedback: Feedback | None = Field(
        default=None,
        description=(
            "closed loop: the controls become a nominal plan tracked by "
            "u_t = u_bar_t + L_t (x_hat_t - x_bar_t), x_hat from an EKF using the request's "
            "sensors; absent: open loop"
        ),
    )


class Velocity(_Model):
    """An obstacle's velocity v ~ N(mean, cov), drawn once per sampled trajectory."""

    mean: Point = Field(description="mean velocity [vx, vy] (m/s)")
    cov: Matrix = Field(
        default_factory=lambda: [[0.0, 0.0], [0.0, 0.0]],
        description="velocity covariance (2 x 2, m^2/s^2); default 0 (known velocity)",
    )


class ConstantVelocity(_Model):
    """c_t = c_0 + t dt v + w_0 + ... + w_{t-1} at state t (dt the robot's), with
    (c_0, v) jointly Gaussian and drawn once per sampled trajectory, and the walk w_k ~
    N(0, process_noise) drawn every step. E[c_t] = mean + t dt v_mean, Cov(c_t) = cov +
    t dt (P + P^T) + t^2 dt^2 velocity.cov + t process_noise, P the
    position_velocity_cov."""

    type: Literal["constant_velocity"]
    velocity: Velocity
    position_velocity_cov: Matrix | None = Field(
        default=None,
        description=(
            "Cov(c_0, v) (2 x 2, m^2/s; rows for the centre, columns for the velocity), "
            "e.g. from a tracker's state covariance; default 0. The joint covariance "
            "[[cov, P], [P^T, velocity.cov]] must be positive semi-definite"
        ),
    )
    process_noise: Matrix | None = Field(
        default=None,
        description="covariance of the walk w_k added every step (2 x 2, m^2); default 0",
    )
    heading: Literal["fixed", "velocity"] = Field(
        default="fixed",
        description=(
            "the shape's orientation, fixed along the trajectory: 'fixed' as the shape "
            "gives it; 'velocity' turns the shape's body x axis along the MEAN velocity "
            "(then the shape's yaw is relative to it); a sampled velocity does not turn it"
        ),
    )


class Track(_Model):
    """A predicted track, one Gaussian per state t = 0..T (exactly T+1 of them): the
    centre at state t is N(mean[t], cov[t]). The Monte Carlo draws one standard normal
    z per sampled trajectory and sets c_t = mean[t] + cov[t]^(1/2) z (symmetric square
    root): the obstacle's deviation from its prediction persists along the trajectory.
    correlation 'independent' draws a fresh z at every state instead (only if the
    predictor's errors really are independent between states)."""

    type: Literal["track"]
    mean: list[Point] = Field(min_length=1, description="centre mean per state (T+1 x 2, m)")
    cov: list[Matrix] = Field(
        min_length=1, description="centre covariance per state (T+1 x 2 x 2, m^2)"
    )
    correlation: Literal["correlated", "independent"] = Field(
        default="correlated",
        description="how the Monte Carlo couples the states (see the model's description)",
    )


ObstacleMotion = Annotated[ConstantVelocity | Track, Field(discriminator="type")]


class Obstacle(_Model):
    """An obstacle whose centre is N(mean, cov), drawn once per trajectory; static
    unless it has a ``motion``. The robot and every obstacle are independent, so at
    each state the relative position is N(robot mean - E[c_t], robot cov + Cov(c_t))."""

    id: str = Field(
        min_length=1,
        description="the obstacle's name in the response (its random streams are keyed by it)",
    )
    shape: Shape
    mean: Point | None = Field(
        default=None,
        description=(
            "centre mean (m) at t = 0; required unless motion is a track, whose first "
            "entry it then is (it may be omitted)"
        ),
    )
    cov: Matrix | None = Field(
        default=None,
        description=(
            "centre covariance (m^2) at t = 0, drawn once per sampled trajectory; default "
            "0, or a track's first entry"
        ),
    )
    motion: ObstacleMotion | None = Field(
        default=None,
        description=(
            "how the centre moves: constant_velocity or a predicted track; absent = static"
        ),
    )

    @model_validator(mode="after")
    def _centre_at_start(self) -> Obstacle:
        # A track carries the centre at t = 0: an omitted mean and cov are its first
        # entry (the service checks that given ones agree, and that a static or
        # constant-velocity obstacle has a mean).
        if isinstance(self.motion, Track):
            if self.mean is None:
                self.mean = self.motion.mean[0]
            if self.cov is None:
                self.cov = self.motion.cov[0]
        if self.cov is None:
            self.cov = [[0.0, 0.0], [0.0, 0.0]]
        return self


class Grid(_Model):
    """Occupancy grid, row-major as ROS ``nav_msgs/OccupancyGrid``: index j*width + i is
    the cell [i h, (i+1) h] x [j h, (j+1) h] of the grid's frame, whose corner is at
    ``origin`` and whose x axis is turned by ``yaw`` from the world's. Give either
    ``probabilities`` (in [0, 1]) or ROS ``occupancy`` (0..100 percent, -1 unknown,
    which gets ``unknown_probability``). ``origin`` may also be ROS map_server's
    ``[x, y, yaw]``."""

    id: str = Field(
        min_length=1,
        description="the grid's name in the response (its random stream is keyed by it)",
    )
    origin: Annotated[list[Finite], Field(min_length=2, max_length=3)] = Field(
        description=(
            "world position of the corner of cell (0, 0) (m), or ROS map_server's "
            "[x, y, yaw] (m, m, rad)"
        )
    )
    yaw: Finite = Field(
        default=0.0,
        description="rotation of the grid's axes from the world's about the origin (rad)",
    )
    resolution: Positive = Field(description="cell side (m)")
    width: int = Field(gt=0, strict=True, description="columns (along x)")
    height: int = Field(gt=0, strict=True, description="rows (along y)")
    probabilities: list[Probability] | None = Field(
        default=None,
        description="occupancy probability per cell in [0, 1], row-major (width*height)",
    )
    occupancy: list[Annotated[int, Field(ge=-1, le=100, strict=True)]] | None = Field(
        default=None,
        description="ROS int8 occupancy per cell, 0..100 percent or -1 unknown, row-major",
    )
    unknown_probability: Probability = Field(
        default=0.5, description="occupancy probability of unknown (-1) cells"
    )

    @model_validator(mode="after")
    def _ros_origin(self) -> Grid:
        # [x, y, yaw] is stored as origin [x, y] and yaw, so both spellings of one grid
        # are one grid (and one world ref).
        if len(self.origin) == 3:
            x, y, yaw = self.origin
            if "yaw" in self.model_fields_set and self.yaw != yaw:
                raise ValueError(f"origin's yaw {yaw} and yaw {self.yaw} differ: give the yaw once")
            self.origin = [x, y]
            self.yaw = yaw
        return self


class Sensor(_Model):
    """Range–bearing sensor to known landmarks with measurement noise R (2 x 2)."""

    id: str = Field(min_length=1)
    type: Literal["range_bearing"]
    landmarks: list[Point] = Field(min_length=1, description="known landmark positions (m)")
    noise: Matrix = Field(description="measurement noise R (2 x 2) of (range m, bearing rad)")
    max_range: Positive | None = Field(
        default=None,
        description=(
            "landmarks farther than this (m) from the nominal position are not measured "
            "(closed loop); default: no limit"
        ),
    )
    field_of_view: Annotated[float, Field(strict=True, gt=0, le=2 * math.pi)] | None = Field(
        default=None,
        description=(
            "full angular width (rad) about the heading in which landmarks are measured "
            "(closed loop); default: all around"
        ),
    )


def _plain_only() -> list[EstimatorName]:
    return ["plain"]


class MonteCarlo(_Model):
    """``samples`` whole trajectories; every random stream (initial state, parameters,
    control and process noise, each obstacle and grid by its id) is derived from
    ``seed``, so the same seed gives the same numbers, and candidates evaluated with
    one seed share their noise (common random numbers)."""

    # strict: true/false are not sample counts or seeds
    samples: int = Field(gt=0, strict=True, description="whole trajectories sampled")
    seed: int | None = Field(
        default=None,
        ge=0,
        lt=2**63,
        strict=True,
        description="seed of every random stream; absent: one is drawn and reported",
    )
    return_samples: int = Field(
        default=0,
        ge=0,
        strict=True,
        description=(
            "return the first K sampled trajectories (states and first collision), for "
            "plots; at most samples and the server's limit"
        ),
    )
    estimators: list[EstimatorName] = Field(
        default_factory=_plain_only,
        min_length=1,
        description=(
            "estimators to run, each with samples robot trajectories: plain (the estimate "
            "of record: monte_carlo, monte_carlo_ci95), conditional_qmc, importance (listed "
            "under estimates); without plain no plain run is made"
        ),
    )

    @field_validator("estimators")
    @classmethod
    def _distinct_estimators(cls, value: list[EstimatorName]) -> list[EstimatorName]:
        if len(set(value)) != len(value):
            raise ValueError(f"estimators must be distinct, got {value}")
        return value


class World(_Model):
    """Obstacles and occupancy grids: what a robot may collide with."""

    obstacles: list[Obstacle] = Field(default_factory=list)
    grids: list[Grid] = Field(default_factory=list)


class WorldRef(_Model):
    """A world stored with ``POST /v1/worlds``, by the ``ref`` it answered."""

    ref: str = Field(min_length=1, max_length=200)


def _world_kind(value: object) -> str:
    if isinstance(value, WorldRef) or (isinstance(value, dict) and "ref" in value):
        return "ref"
    return "inline"


#: A world given inline or by the ref of a stored one.
WorldSpec = Annotated[
    Annotated[World, Tag("inline")] | Annotated[WorldRef, Tag("ref")],
    Discriminator(_world_kind),
]


def world_ref(world: World) -> str:
    """The content hash of a world: the same obstacles and grids, the same ref, however
    the JSON was written (key order, 1 or 1.0, defaults given or left out)."""
    canonical = world.model_dump_json(exclude_unset=False).encode()
    return "sha256:" + hashlib.sha256(canonical).hexdigest()


Threshold = Annotated[float, Field(strict=True, gt=0, le=1, allow_inf_nan=False)]


def _threshold_field() -> Any:
    return Field(
        default=0.01,
        description=(
            "the risk budget the plan is held against: a warning says when the Monte Carlo "
            "cannot decide against it (no number depends on it)"
        ),
    )


class PropagateRequest(_Model):
    robot: Robot
    controls: Matrix = Field(description="controls (T x m), one per step; states t = 0..T")
    sensors: list[Sensor] = Field(default_factory=list)


class RiskRequest(PropagateRequest):
    """``obstacles`` and ``grids`` inline, or ``world`` (inline or a stored ``ref``)
    instead of them."""

    obstacles: list[Obstacle] = Field(default_factory=list)
    grids: list[Grid] = Field(default_factory=list)
    world: WorldSpec | None = None
    monte_carlo: MonteCarlo | None = None
    threshold: Threshold = _threshold_field()
    trajectory_bound: TrajectoryBound = _trajectory_bound_field()


class Candidate(_Model):
    """One candidate trajectory of a batch: its ``controls`` (T x m), and a ``robot``
    replacing the batch's default robot."""

    id: str = Field(min_length=1, description="the candidate's name in the results")
    controls: Matrix = Field(description="controls (T x m) of this candidate")
    robot: Robot | None = Field(
        default=None, description="replaces the batch's default robot for this candidate"
    )


class BatchRequest(_Model):
    """Many candidates against one world. Candidate k's numbers equal, bit for bit,
    those of a /v1/risk request with the same robot, controls, world, sensors and seed.
    ``detail``: ``full`` (each result as a /v1/risk response) or ``summary`` (the
    trajectory probabilities and each object's peak per-step probability)."""

    world: WorldSpec = Field(default_factory=World)
    robot: Robot | None = Field(default=None, description="the default robot of every candidate")
    candidates: list[Candidate] = Field(min_length=1)
    sensors: list[Sensor] = Field(default_factory=list)
    monte_carlo: MonteCarlo | None = None
    threshold: Threshold = _threshold_field()
    trajectory_bound: TrajectoryBound = _trajectory_bound_field()
    detail: Literal["full", "summary"] = Field(
        default="full",
        description=(
            "full: each result as a /v1/risk response; summary: the trajectory "
            "probabilities and each object's peak"
        ),
    )


# -------------------------------------------------------------------------- responses


class Moments(_Model):
    mean: OutMatrix
    cov: list[OutMatrix]


class BeliefOut(_Model):
    """Belief of the true state at t = 0..T: ``mean`` (T+1, n), ``cov`` (T+1, n, n).
    ``method`` says how: ``exact`` (linear model, and linear sensors in closed loop) or
    ``linearized`` (first-order: EKF prediction, or LQG-MP along the nominal)."""

    mean: OutMatrix
    cov: list[OutMatrix]
    method: Literal["exact", "linearized"]
    monte_carlo: Moments | None = None
    estimator_cov: list[OutMatrix] | None = Field(
        default=None,
        description=(
            "closed loop only: the filter's own a-posteriori covariance at t = 0..T "
            "((T+1) x n x n) along the nominal, i.e. Cov(x_t - x_hat_t) to first order"
        ),
    )
    feedback_spectral_radius: list[float] | None = Field(
        default=None,
        description=(
            "closed loop only: spectral radius of A_t + B_t L_t for t = 0..T-1; above 1 the "
            "gain amplifies deviations at that step (a warning says so)"
        ),
    )


class StateEstimate(_Model):
    """One estimator's per-state probabilities (T+1) with their 95% intervals."""

    name: EstimatorName
    value: list[float]
    ci95: list[Interval]
    samples: int = Field(description="robot trajectories used")
    method: str
    effective_samples: float | None = Field(
        default=None, description="importance sampling: (sum w)^2 / sum w^2"
    )


class TrajectoryEstimate(_Model):
    """One estimator's P(any collision) with its 95% interval."""

    name: EstimatorName
    value: float
    ci95: Interval
    samples: int
    method: str
    effective_samples: float | None = None


class PCollision(_Model):
    """Per-state collision probabilities. ``analytic_kind`` qualifies ``analytic`` for
    the Gaussian belief above (a grid's is an estimate, with its interval and true
    bounds); ``monte_carlo`` is the fraction of sampled trajectories in collision at
    each state, with its Wilson 95% interval; ``estimates`` the other estimators'."""

    analytic: list[float]
    analytic_method: str
    analytic_kind: AnalyticKind
    analytic_lower_bound: list[float] | None = None
    analytic_upper_bound: list[float] | None = Field(
        default=None, description="a true upper bound where analytic is an estimate (grids)"
    )
    analytic_ci95: list[Interval] | None = Field(
        default=None, description="95% interval of an analytic estimate (grids: randomized QMC)"
    )
    analytic_bound_method: str | None = None
    monte_carlo: list[float] | None = None
    monte_carlo_ci95: list[Interval] | None = None
    estimates: list[StateEstimate] = Field(default_factory=list)


class Relative(_Model):
    """Relative position r = p_robot - c: mean (T+1, 2), cov (T+1, 2, 2)."""

    mean: OutMatrix
    cov: list[OutMatrix]


class ObstacleRisk(_Model):
    id: str
    relative: Relative
    p_collision: PCollision


class GridRisk(_Model):
    id: str
    p_collision: PCollision


class MeasurementOut(_Model):
    """Predicted (range, bearing) mean (T+1, 2) and innovation covariance (T+1, 2, 2)."""

    sensor: str
    landmark: int
    mean: OutMatrix
    cov: list[OutMatrix]


class Decision(_Model):
    """The number to hold against a risk budget: ``value``, its ``source`` field and
    how it was obtained."""

    value: float
    source: Literal["monte_carlo_upper_bound", "upper_bound"]
    method: str


class TrajectoryPCollision(_Model):
    """P(collision at any state with anything): the analytic ``upper_bound`` (the union
    bound, or Hunter's bound over consecutive states; ``upper_bound_method`` says which)
    and ``lower_bound`` (the largest term, or with Hunter's bound a pairwise bound where
    larger; ``lower_bound_method`` says which); the Monte Carlo estimate of record with its Wilson
    95% interval and its one-sided exact (Clopper-Pearson) 95% ``monte_carlo_upper_bound``;
    the ``decision`` bound; the other estimators' ``estimates``."""

    upper_bound: float
    upper_bound_method: str
    lower_bound: float | None = None
    lower_bound_method: str
    monte_carlo: float | None = None
    monte_carlo_ci95: Interval | None = None
    monte_carlo_upper_bound: float | None = None
    decision: Decision
    estimates: list[TrajectoryEstimate] = Field(default_factory=list)


class TrajectoryRisk(_Model):
    p_collision: TrajectoryPCollision


class FirstCollision(_Model):
    """Where a sampled trajectory first collided: its state index, time (s) and the
    object's id (the first obstacle, else grid, in request order at that state)."""

    state: int
    time: float
    object: str


class SampledTrajectory(_Model):
    states: OutMatrix = Field(description="the sampled true states ((T+1) x n)")
    first_collision: FirstCollision | None = None


class MonteCarloOut(_Model):
    samples: int
    seed: int
    fcl_queries: int
    trajectories: list[SampledTrajectory] | None = Field(
        default=None, description="the first return_samples sampled trajectories, if asked"
    )


class ScenarioWarning(_Model):
    """Something about the scenario that is probably not what its author meant: the
    numbers are still right for the request as sent."""

    code: str = Field(description="stable machine-readable name, e.g. start_in_collision")
    msg: str
    loc: list[str | int] = Field(description="the request field it is about")


class PropagateResponse(_Model):
    times: list[float]
    belief: BeliefOut
    measurements: list[MeasurementOut]
    warnings: list[ScenarioWarning] = Field(default_factory=list)


class RiskResponse(PropagateResponse):
    obstacles: list[ObstacleRisk]
    grids: list[GridRisk]
    trajectory: TrajectoryRisk
    monte_carlo: MonteCarloOut | None = None


class Peak(_Model):
    """The largest per-state collision probability of one object, with its time (s):
    the analytic value (of ``analytic_kind``) and the Monte Carlo fraction with its
    Wilson 95% interval, each at its own peak."""

    analytic: float
    analytic_kind: AnalyticKind
    analytic_time: float
    monte_carlo: float | None = None
    monte_carlo_ci95: Interval | None = None
    monte_carlo_time: float | None = None


class ObjectPeak(_Model):
    id: str
    object: Literal["obstacle", "grid"]
    peak: Peak


class CandidateRisk(RiskResponse):
    """A batch result with ``detail: full``: the candidate's id and a /v1/risk response."""

    detail: Literal["full"] = "full"
    id: str
    peaks: list[ObjectPeak]


class CandidateSummary(_Model):
    """A batch result with ``detail: summary``."""

    detail: Literal["summary"] = "summary"
    id: str
    trajectory: TrajectoryRisk
    peaks: list[ObjectPeak]
    monte_carlo: MonteCarloOut | None = None
    warnings: list[ScenarioWarning] = Field(default_factory=list)


class BatchResponse(_Model):
    """One result per candidate, in request order."""

    results: list[Annotated[CandidateRisk | CandidateSummary, Field(discriminator="detail")]]


class WorldStored(_Model):
    """Answer of ``POST /v1/worlds``: the world's content hash, to send as
    ``{"world": {"ref": ...}}``."""

    ref: str
    obstacles: int
    grids: int


class ModelInfo(_Model):
    name: str
    state: list[str]
    control: list[str]
    parameters: dict[str, float | None]
    linear: bool
    description: str


class ModelsResponse(_Model):
    motion_models: list[ModelInfo]
    shapes: list[str]
    sensors: list[str]


class HealthResponse(_Model):
    status: Literal["ok"]
    version: str


class ErrorItem(_Model):
    loc: list[str | int]
    msg: str
    type: str


class ErrorResponse(_Model):
    """Body of every 4xx/5xx answer."""

    detail: list[ErrorItem]


#: At most this many items in one error body; the last says how many there were.
MAX_ERROR_ITEMS = 50


def capped(items: list[ErrorItem]) -> list[ErrorItem]:
    """The first :data:`MAX_ERROR_ITEMS` items; the last notes how many there were."""
    if len(items) <= MAX_ERROR_ITEMS:
        return items
    last = items[MAX_ERROR_ITEMS - 1]
    note = f" ({len(items)} problems in all; the first {MAX_ERROR_ITEMS} are listed)"
    return [*items[: MAX_ERROR_ITEMS - 1], last.model_copy(update={"msg": last.msg + note})]
