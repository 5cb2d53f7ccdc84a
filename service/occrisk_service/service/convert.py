"""Wire models -> engine objects, with every check that needs more than one field.

Each failure is an ``InvalidInputError`` whose ``loc`` is the request path of the
offending field, e.g. ``("body", "robot", "belief", "cov")``.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager

import numpy as np

from occrisk import wire

from ..engine import grid as grid_mod
from ..engine import motion, moving, risk, shapes
from ..engine.errors import InvalidInputError
from ..engine.feedback import Feedback, feedback_of
from ..engine.gaussian import as_covariance
from ..engine.obstacles import Obstacle
from ..engine.propagation import Uncertainty
from ..engine.sensors import RangeBearingSensor

Loc = tuple[str | int, ...]


@contextmanager
def located(*prefix: str | int, extend: bool = False) -> Iterator[None]:
    """Give engine errors raised inside the request path ``prefix`` as their ``loc``.

    With ``extend`` the engine's own ``loc`` (the field of the engine object it
    checked, named as on the wire) is appended; otherwise ``prefix`` is the whole path.
    """
    try:
        yield
    except InvalidInputError as exc:
        raise InvalidInputError(exc.message, (*prefix, *exc.loc) if extend else prefix) from None


def matrix(rows: list[list[float]], shape: tuple[int, int], loc: Loc) -> np.ndarray:
    """A list of rows as an array of ``shape``; ragged or wrong-size input is refused."""
    if len(rows) != shape[0] or any(len(r) != shape[1] for r in rows):
        got = f"{len(rows)} rows of lengths {sorted({len(r) for r in rows})}"
        raise InvalidInputError(f"must have shape {shape}, got {got}", loc)
    return np.array(rows, dtype=float).reshape(shape)


def covariance(rows: list[list[float]] | None, size: int, loc: Loc) -> np.ndarray:
    if rows is None:
        return np.zeros((size, size))
    with located(*loc):
        return as_covariance(matrix(rows, (size, size), loc), size, str(loc[-1]))


def shape_of(spec: wire.Circle | wire.Rectangle | wire.Polygon, loc: Loc) -> shapes.Shape:
    with located(*loc, extend=True):
        if isinstance(spec, wire.Circle):
            return shapes.Circle(spec.radius)
        if isinstance(spec, wire.Rectangle):
            return shapes.rectangle(spec.length, spec.width, spec.yaw)
        return shapes.polygon_shape(spec.vertices, spec.yaw)


def motion_model(
    spec: wire.Motion, uncertain_means: dict[str, float], loc: Loc
) -> motion.MotionModel:
    """The motion model, with nominal parameters from ``motion.parameters`` overridden by
    the means of parameters declared uncertain."""
    cls = motion.MOTION_MODELS[spec.model]
    if spec.model == "linear":
        if spec.A is None or spec.B is None:
            missing = "A" if spec.A is None else "B"
            raise InvalidInputError(
                "the linear model needs A (n x n) and B (n x m)", (*loc, missing)
            )
        n = len(spec.A)
        a = matrix(spec.A, (n, n), (*loc, "A"))
        b = matrix(spec.B, (n, len(spec.B[0]) if spec.B else 0), (*loc, "B"))
        with located(*loc, extend=True):
            return motion.LinearModel(dt=spec.dt, a=a, b=b)
    for name in ("A", "B"):
        if getattr(spec, name) is not None:
            raise InvalidInputError(f"{name} is only for the linear model", (*loc, name))
    for name in spec.parameters:
        if name not in cls.parameter_names:
            raise InvalidInputError(
                f"model {spec.model!r} has no parameter {name!r} "
                f"(it has {list(cls.parameter_names) or 'none'})",
                (*loc, "parameters", name),
            )
    for name, mean in uncertain_means.items():
        if name in spec.parameters and spec.parameters[name] != mean:
            raise InvalidInputError(
                f"{name} is given twice with different values: {spec.parameters[name]} here "
                f"and mean {mean} in robot.parameters; give it once",
                (*loc, "parameters", name),
            )
    nominal = {**spec.parameters, **uncertain_means}
    if cls is motion.Bicycle and "wheelbase" not in nominal:
        raise InvalidInputError(
            "the bicycle model needs a wheelbase (m): set motion.parameters.wheelbase "
            "or declare it uncertain in robot.parameters",
            (*loc, "parameters"),
        )
    try:
        return cls(dt=spec.dt, **nominal)
    except InvalidInputError as exc:
        field = str(exc.loc[0]) if exc.loc else ""
        if field in uncertain_means:  # the value came from robot.parameters.mean
            index = list(uncertain_means).index(field)
            raise InvalidInputError(exc.message, (*loc[:-1], "parameters", "mean", index)) from None
        raise InvalidInputError(exc.message, (*loc, "parameters", *exc.loc)) from None


@contextmanager
def relocated(paths: Mapping[str, Loc]) -> Iterator[None]:
    """Give engine errors the request path of the field they name: an engine ``loc``
    ``(head, *rest)`` becomes ``(*paths[head], *rest)``, else ``("body", head, *rest)``."""
    try:
        yield
    except InvalidInputError as exc:
        head, rest = (exc.loc[0], exc.loc[1:]) if exc.loc else ("", ())
        prefix = paths.get(str(head), ("body", head) if head != "" else ("body",))
        raise InvalidInputError(exc.message, (*prefix, *rest)) from None


def robot_of(spec: wire.Robot, loc: Loc = ("body", "robot")) -> risk.Robot:
    params = spec.parameters
    uncertain_means: dict[str, float] = {}
    if params is not None:
        ploc = (*loc, "parameters")
        names = motion.MOTION_MODELS[spec.motion.model].parameter_names
        for k, name in enumerate(params.names):
            if name not in names:
                raise InvalidInputError(
                    f"model {spec.motion.model!r} has no parameter {name!r} "
                    f"(it has {list(names) or 'none'})",
                    (*ploc, "names", k),
                )
        if len(set(params.names)) != len(params.names):
            raise InvalidInputError("parameter names must be distinct", (*ploc, "names"))
        if len(params.mean) != len(params.names):
            raise InvalidInputError(
                f"must have length {len(params.names)} (one per name)", (*ploc, "mean")
            )
        uncertain_means = dict(zip(params.names, params.mean, strict=True))
    model = motion_model(spec.motion, uncertain_means, (*loc, "motion"))
    n, m = model.n_state, model.n_control
    if len(spec.belief.mean) != n:
        raise InvalidInputError(
            f"must have length {n} for model {model.name!r} (state {list(model.state_names)}),"
            f" got {len(spec.belief.mean)}",
            (*loc, "belief", "mean"),
        )
    mean0 = np.asarray(spec.belief.mean, dtype=float)
    cov0 = covariance(spec.belief.cov, n, (*loc, "belief", "cov"))
    process_noise = _process_noise(spec, model.dt, n, loc)
    control_noise = covariance(spec.control_noise, m, (*loc, "control_noise"))
    theta_mean = model.nominal_parameters
    theta_cov = np.zeros((theta_mean.size, theta_mean.size))
    if params is not None:
        cov = covariance(params.cov, len(params.names), (*loc, "parameters", "cov"))
        idx = [model.parameter_names.index(name) for name in params.names]
        theta_cov[np.ix_(idx, idx)] = cov
    uncertainty = Uncertainty(mean0, cov0, process_noise, control_noise, theta_mean, theta_cov)
    shape = shape_of(spec.shape, (*loc, "shape"))
    fb = None if spec.feedback is None else _feedback_of(spec.feedback, n, m, (*loc, "feedback"))
    return risk.Robot(model, uncertainty, shape, fb)


def _feedback_of(spec: wire.Feedback, n: int, m: int, loc: Loc) -> Feedback:
    """Closed-loop specification; the gains' horizon is checked with the controls."""
    costs = {
        name: None if value is None else matrix(value, (size, size), (*loc, name))
        for name, value, size in (
            ("state_cost", spec.state_cost, n),
            ("control_cost", spec.control_cost, m),
            ("terminal_cost", spec.terminal_cost, n),
        )
    }
    if spec.gain == "lqr":
        with located(*loc, extend=True):
            return feedback_of(n, m, **costs, update_every=spec.update_every)
    for name, value in costs.items():
        if value is not None:
            raise InvalidInputError('costs are for gain "lqr"; given gains take none', (*loc, name))
    gains = [matrix(g, (m, n), (*loc, "gain", t)) for t, g in enumerate(spec.gain)]
    with located(*loc, extend=True):
        return feedback_of(
            n,
            m,
            gain=np.stack(gains) if gains else np.zeros((0, m, n)),
            update_every=spec.update_every,
        )


def _process_noise(spec: wire.Robot, dt: float, n: int, loc: Loc) -> np.ndarray:
    """Q per step: ``process_noise`` as given, or ``process_noise_rate`` (per second) x dt."""
    if spec.process_noise_rate is None:
        return covariance(spec.process_noise, n, (*loc, "process_noise"))
    if spec.process_noise is not None:
        raise InvalidInputError(
            "give at most one of process_noise (per step) and process_noise_rate (per second)",
            (*loc, "process_noise_rate"),
        )
    return covariance(spec.process_noise_rate, n, (*loc, "process_noise_rate")) * dt


def controls_of(
    rows: list[list[float]],
    robot: risk.Robot,
    loc: Loc = ("body", "controls"),
    robot_loc: Loc = ("body", "robot"),
) -> np.ndarray:
    """Controls (T, m), with the checks only a motion model can make."""
    model = robot.model
    controls = (
        matrix(rows, (len(rows), model.n_control), loc) if rows else np.zeros((0, model.n_control))
    )
    if isinstance(model, motion.Bicycle):
        _check_bicycle(robot, controls, loc, robot_loc)
    return controls


# Six standard deviations: a Gaussian puts less than 1e-9 of its mass beyond.
_SIGMAS = 6.0


def _check_bicycle(robot: risk.Robot, controls: np.ndarray, loc: Loc, robot_loc: Loc) -> None:
    """A bicycle needs wheelbase > 0 and |steering| < pi/2 (tan blows up) for every
    sample the Monte Carlo may draw, not only for the means."""
    unc = robot.uncertainty
    wheelbase_sd = float(np.sqrt(unc.parameter_cov[0, 0]))
    if unc.parameter_mean[0] - _SIGMAS * wheelbase_sd <= 0:
        raise InvalidInputError(
            f"the wheelbase's uncertainty allows wheelbases <= 0 (mean "
            f"{unc.parameter_mean[0]:g} m, standard deviation {wheelbase_sd:g} m): the mean "
            f"must exceed {_SIGMAS:g} standard deviations",
            (*robot_loc, "parameters", "cov"),
        )
    steering_sd = float(np.sqrt(unc.control_noise[1, 1]))
    bad = np.nonzero(np.abs(controls[:, 1]) + _SIGMAS * steering_sd >= np.pi / 2)[0]
    if bad.size:
        raise InvalidInputError(
            f"steering must stay inside (-pi/2, pi/2) by {_SIGMAS:g} standard deviations of "
            f"the control noise ({steering_sd:g} rad); got {controls[bad[0], 1]:g} rad",
            (*loc, int(bad[0]), 1),
        )


def world_of(spec: wire.World, loc: Loc = ("body",)) -> risk.World:
    """The engine's world from its wire form; errors located below ``loc``."""
    return risk.World(
        tuple(obstacles_of(spec.obstacles, (*loc, "obstacles"))),
        tuple(grids_of(spec.grids, (*loc, "grids"))),
    )


def obstacles_of(specs: list[wire.Obstacle], where: Loc = ("body", "obstacles")) -> list[Obstacle]:
    out = []
    for k, spec in enumerate(specs):
        loc: Loc = (*where, k)
        centre_at_start(spec, loc)
        # A track's first cov stands in for an omitted obstacle cov (the wire copies it):
        # its errors are the track's.
        cov_loc: Loc = (*loc, "cov")
        if isinstance(spec.motion, wire.Track) and spec.cov == spec.motion.cov[0]:
            cov_loc = (*loc, "motion", "cov", 0)
        cov = covariance(spec.cov, 2, cov_loc)
        motion_spec = spec.motion
        found = obstacle_motion(motion_spec, cov, (*loc, "motion"))
        shape = spec.shape
        if isinstance(found, moving.ConstantVelocity) and not isinstance(shape, wire.Circle):
            assert isinstance(motion_spec, wire.ConstantVelocity)
            if motion_spec.heading == "velocity":
                with located(*loc, extend=True):
                    heading = moving.velocity_heading(found)
                shape = shape.model_copy(update={"yaw": shape.yaw + heading})
        out.append(
            Obstacle(
                spec.id,
                shape_of(shape, (*loc, "shape")),
                np.asarray(spec.mean, dtype=float),
                cov,
                found,
            )
        )
    distinct_ids([o.id for o in out], where)
    return out


def centre_at_start(spec: wire.Obstacle, loc: Loc) -> None:
    """Refuse an obstacle without a centre mean, or a track whose first entry is not the
    obstacle's ``mean`` and ``cov`` (omitted ones are filled from it by the wire)."""
    motion_spec = spec.motion
    if not isinstance(motion_spec, wire.Track):
        if spec.mean is None:
            raise InvalidInputError("required unless motion is a track", (*loc, "mean"))
        return
    for name, given, first in (
        ("mean", spec.mean, motion_spec.mean[0]),
        ("cov", spec.cov, motion_spec.cov[0]),
    ):
        if given != first:
            raise InvalidInputError(
                f"{given} differs from the track's first entry {first}: omit it, the track "
                "gives the centre at every state",
                (*loc, name),
            )


def obstacle_motion(
    spec: wire.ConstantVelocity | wire.Track | None, centre_cov: np.ndarray, loc: Loc
) -> moving.Motion | None:
    """The engine's motion model of an obstacle (None: static); errors at ``loc``."""
    if spec is None:
        return None
    # Shapes are checked here (full paths); the engine checks values and names its
    # fields after "motion".
    if isinstance(spec, wire.Track):
        covs = np.array([matrix(c, (2, 2), (*loc, "cov", t)) for t, c in enumerate(spec.cov)])
        with located(*loc[:-1], extend=True):
            return moving.track(spec.mean, covs, independent=spec.correlation == "independent")

    def optional(rows: list[list[float]] | None, *field: str) -> np.ndarray | None:
        return None if rows is None else matrix(rows, (2, 2), (*loc, *field))

    v = spec.velocity
    velocity_cov = optional(v.cov, "velocity", "cov")
    cross = optional(spec.position_velocity_cov, "position_velocity_cov")
    walk = optional(spec.process_noise, "process_noise")
    with located(*loc[:-1], extend=True):
        return moving.constant_velocity(centre_cov, v.mean, velocity_cov, cross, walk)


def grids_of(specs: list[wire.Grid], where: Loc = ("body", "grids")) -> list[risk.Grid]:
    out = []
    for k, spec in enumerate(specs):
        loc: Loc = (*where, k)
        if (spec.probabilities is None) == (spec.occupancy is None):
            raise InvalidInputError(
                "give exactly one of probabilities (0..1) or occupancy (ROS int8 0..100, -1)",
                loc,
            )
        field = "probabilities" if spec.probabilities is not None else "occupancy"
        data = spec.probabilities if spec.probabilities is not None else spec.occupancy
        assert data is not None
        if len(data) != spec.width * spec.height:
            raise InvalidInputError(
                f"must have width * height = {spec.width * spec.height} entries, got {len(data)}",
                (*loc, field),
            )
        unknown = None
        with located(*loc, field):
            if spec.probabilities is not None:
                probabilities = np.asarray(data, dtype=float)
            else:
                occupancy = np.asarray(data)
                probabilities = grid_mod.probabilities_from_ros(occupancy, spec.unknown_probability)
                mask = (occupancy == -1).reshape(spec.height, spec.width)
                unknown = mask if mask.any() else None  # no mask without unknown cells
        with located(*loc, extend=True):
            g = grid_mod.OccupancyGrid(
                np.asarray(spec.origin, dtype=float),
                spec.resolution,
                spec.width,
                spec.height,
                probabilities,
                yaw=spec.yaw,
            )
        out.append(risk.Grid(spec.id, g, unknown))
    distinct_ids([g.id for g in out], where)
    return out


def sensors_of(specs: list[wire.Sensor]) -> list[risk.Sensor]:
    out = []
    for k, spec in enumerate(specs):
        loc: Loc = ("body", "sensors", k)
        noise = covariance(spec.noise, 2, (*loc, "noise"))
        out.append(
            risk.Sensor(
                spec.id,
                RangeBearingSensor(
                    np.asarray(spec.landmarks, float),
                    noise,
                    max_range=spec.max_range,
                    field_of_view=spec.field_of_view,
                ),
            )
        )
    distinct_ids([s.id for s in out], ("body", "sensors"))
    return out


def distinct_ids(ids: list[str], where: Loc) -> None:
    seen: set[str] = set()
    for k, i in enumerate(ids):
        if i in seen:
            raise InvalidInputError(f"id {i!r} is used twice", (*where, k, "id"))
        seen.add(i)
