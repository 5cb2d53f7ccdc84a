"""The orchestration of every request: parse wire models into engine objects, check the
limits and the cost model, run the engine, build the response.

The HTTP routes, ``occrisk assess --local`` and :class:`occrisk.LocalRiskClient` all
call :class:`RiskService`; none of them does more than parse and hand over.
"""

from __future__ import annotations

import secrets
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from occrisk import wire

from .. import __version__
from ..engine import risk as engine_risk
from ..engine.cost import WorkEstimate, work_estimate
from ..engine.deadline import Deadline
from ..engine.errors import InvalidInputError
from ..engine.risk import MonteCarloOptions, RiskReport, Robot, Sensor, World
from . import catalog, convert, responses, usage, warnings
from .cost import check, check_work
from .settings import Settings
from .worlds import WorldCache

Loc = convert.Loc
#: The world's fields, whose errors and warnings are located below the world's path.
WORLD_FIELDS = ("obstacles", "grids")
Progress = Callable[[float], None]


@dataclass(frozen=True, eq=False)
class _Job:
    """One candidate, converted: robot, controls and where its fields are in the request."""

    id: str
    robot: Robot
    controls: np.ndarray
    controls_loc: Loc
    robot_loc: Loc = ("body", "robot")
    #: The robot field that gave its process noise (per step or per second), for warnings.
    noise_field: str = "process_noise"


@dataclass(eq=False)
class RiskService:
    """The service: settings, the stored worlds and, for an in-process caller, a
    progress callback (the completed fraction of a /v1/risk Monte Carlo run)."""

    settings: Settings = field(default_factory=Settings)
    worlds: WorldCache | None = None
    progress: Progress | None = None

    def __post_init__(self) -> None:
        if self.worlds is None:
            self.worlds = WorldCache(self.settings.world_cache_bytes)

    # -- the operations ------------------------------------------------------------

    def risk(self, request: wire.RiskRequest) -> wire.RiskResponse:
        """Per-state and trajectory collision risk of one candidate (``POST /v1/risk``)."""
        self._check_robot_request(request.robot, request.controls, request.sensors)
        options = self._monte_carlo(request.monte_carlo)
        world = self._world_of_risk_request(request)
        robot = convert.robot_of(request.robot)
        job = _Job(
            "",
            robot,
            convert.controls_of(request.controls, robot),
            ("body", "controls"),
            noise_field=_noise_field(request.robot),
        )
        self._check_work([job], world, options, request.sensors, request.trajectory_bound)
        sensors = convert.sensors_of(request.sensors)
        deadline = Deadline.after(self.settings.deadline_s)
        prefix: Loc = ("body",) if request.world is None else ("body", "world")
        paths = {k: (*prefix, k) for k in WORLD_FIELDS}
        report = self._assess(
            [job], world, sensors, options, self.progress, paths, deadline, request.trajectory_bound
        )[0]
        found = warnings.risk_warnings(
            robot,
            world,
            report,
            threshold=request.threshold,
            paths=paths,
            noise_field=job.noise_field,
        )
        return responses.risk_response(report, found)

    def risk_batch(self, request: wire.BatchRequest) -> wire.BatchResponse:
        """Many candidates against one world (``POST /v1/risk/batch``); every candidate
        uses the same seed, hence the same random streams (common random numbers)."""
        check("max_candidates", len(request.candidates), self.settings.max_candidates)
        for k, candidate in enumerate(request.candidates):
            loc: Loc = ("body", "candidates", k)
            robot_spec = candidate.robot or request.robot
            if robot_spec is None:
                raise InvalidInputError(
                    "no robot: give a default robot for the batch or one per candidate",
                    (*loc, "robot"),
                )
            self._check_robot_request(robot_spec, candidate.controls, request.sensors)
        convert.distinct_ids([c.id for c in request.candidates], ("body", "candidates"))
        # A summary shows no belief: the sample moments are not formed.
        options = self._monte_carlo(request.monte_carlo, moments=request.detail == "full")
        world = self._resolve_world(request.world, ("body", "world"))
        default = None if request.robot is None else convert.robot_of(request.robot)
        jobs = []
        for k, candidate in enumerate(request.candidates):
            loc = ("body", "candidates", k)
            robot = default
            robot_loc: Loc = ("body", "robot")
            if candidate.robot is not None:
                robot, robot_loc = (
                    convert.robot_of(candidate.robot, (*loc, "robot")),
                    (*loc, "robot"),
                )
            assert robot is not None  # checked above
            controls = convert.controls_of(candidate.controls, robot, (*loc, "controls"), robot_loc)
            spec = candidate.robot or request.robot
            assert spec is not None
            jobs.append(
                _Job(
                    candidate.id, robot, controls, (*loc, "controls"), robot_loc, _noise_field(spec)
                )
            )
        self._check_work(jobs, world, options, request.sensors, request.trajectory_bound)
        sensors = convert.sensors_of(request.sensors)
        paths: dict[str, Loc] = {k: ("body", "world", k) for k in WORLD_FIELDS}
        deadline = Deadline.after(self.settings.deadline_s)
        results = []
        reports = self._assess(
            jobs, world, sensors, options, None, paths, deadline, request.trajectory_bound
        )
        for job, report in zip(jobs, reports, strict=True):
            found = warnings.risk_warnings(
                job.robot,
                world,
                report,
                threshold=request.threshold,
                paths={**paths, "robot": job.robot_loc},
                noise_field=job.noise_field,
            )
            results.append(responses.candidate_result(job.id, report, request.detail, found))
        return wire.BatchResponse(results=results)

    def propagate(self, request: wire.PropagateRequest) -> wire.PropagateResponse:
        """Analytic belief and predicted measurements (``POST /v1/propagate``)."""
        self._check_robot_request(request.robot, request.controls, request.sensors)
        robot = convert.robot_of(request.robot)
        controls = convert.controls_of(request.controls, robot)
        sensors = convert.sensors_of(request.sensors)
        with convert.relocated({}):
            report = engine_risk.predict(robot, controls, sensors)
        found = warnings.propagate_warnings(robot, report, _noise_field(request.robot))
        return responses.propagate_response(report, found)

    def put_world(self, world: wire.World) -> wire.WorldStored:
        """Store a world (``POST /v1/worlds``); its ref is its content hash."""
        self._check_world(world)
        ref = wire.world_ref(world)
        assert self.worlds is not None
        if ref not in self.worlds:
            self.worlds.put(ref, convert.world_of(world))
        return wire.WorldStored(ref=ref, obstacles=len(world.obstacles), grids=len(world.grids))

    @staticmethod
    def models() -> wire.ModelsResponse:
        """Motion models with their state, control and parameter names; shapes; sensors."""
        return catalog.models_response()

    @staticmethod
    def health() -> wire.HealthResponse:
        """Liveness: the service answers."""
        return wire.HealthResponse(status="ok", version=__version__)

    # -- the steps -----------------------------------------------------------------

    def _check_robot_request(
        self,
        robot: wire.Robot,
        controls: Sequence[Sequence[float]],
        sensors: Sequence[wire.Sensor],
    ) -> None:
        """Structural limits that need no conversion: refused before any is done."""
        check("max_steps", len(controls), self.settings.max_steps)
        check("max_state_dim", len(robot.belief.mean), self.settings.max_state_dim)
        landmarks = sum(len(s.landmarks) for s in sensors)
        check("max_landmarks", landmarks, self.settings.max_landmarks)

    def _check_world(self, world: wire.World) -> None:
        check("max_objects", len(world.obstacles) + len(world.grids), self.settings.max_objects)
        for g in world.grids:
            check("max_grid_cells", g.width * g.height, self.settings.max_grid_cells)

    def _world_of_risk_request(self, request: wire.RiskRequest) -> World:
        if request.world is None:
            inline = wire.World(obstacles=request.obstacles, grids=request.grids)
            self._check_world(inline)
            return convert.world_of(inline)
        if request.obstacles or request.grids:
            raise InvalidInputError(
                "give obstacles and grids inline or as world, not both", ("body", "world")
            )
        return self._resolve_world(request.world, ("body", "world"))

    def _resolve_world(self, spec: wire.World | wire.WorldRef, loc: Loc) -> World:
        if isinstance(spec, wire.WorldRef):
            assert self.worlds is not None
            return self.worlds.get(spec.ref)
        self._check_world(spec)
        return convert.world_of(spec, loc)

    def _monte_carlo(
        self, spec: wire.MonteCarlo | None, *, moments: bool = True
    ) -> MonteCarloOptions | None:
        if spec is None:
            return None
        check("max_samples", spec.samples, self.settings.max_samples)
        check("max_return_samples", spec.return_samples, self.settings.max_return_samples)
        if spec.return_samples > spec.samples:
            raise InvalidInputError(
                f"must be at most samples ({spec.samples}), got {spec.return_samples}",
                ("body", "monte_carlo", "return_samples"),
            )
        seed = secrets.randbits(63) if spec.seed is None else spec.seed
        with convert.relocated({}):
            return MonteCarloOptions(
                spec.samples, seed, spec.return_samples, moments, tuple(spec.estimators)
            )

    def _check_work(
        self,
        jobs: Sequence[_Job],
        world: World,
        options: MonteCarloOptions | None,
        sensors: Sequence[wire.Sensor],
        trajectory_bound: str = "union",
    ) -> None:
        """The cost model over every candidate, before any engine work."""
        total = WorkEstimate()
        # A closed-loop robot filters 2 measurements (range, bearing) per landmark.
        measurements = sum(2 * len(s.landmarks) for s in sensors)
        for job in jobs:
            total = total + work_estimate(
                job.robot.shape,
                steps=job.controls.shape[0],
                state_dim=job.robot.model.n_state,
                samples=0 if options is None else options.samples,
                obstacles=[o.shape for o in world.obstacles],
                grids=[g.grid for g in world.grids],
                returned_samples=0 if options is None else options.return_samples,
                moving_obstacles=sum(o.motion is not None for o in world.obstacles),
                filter_size=None if job.robot.feedback is None else measurements,
                estimators=() if options is None else options.estimators,
                pair_bounds=trajectory_bound == "hunter",
            )
        check_work(total, self.settings)

    @staticmethod
    def _assess(
        jobs: Sequence[_Job],
        world: World,
        sensors: Sequence[Sensor],
        options: MonteCarloOptions | None,
        progress: Progress | None,
        paths: Mapping[str, Loc],
        deadline: Deadline,
        trajectory_bound: str = "union",
    ) -> list[RiskReport]:
        """The engine on every candidate at once (:func:`engine.risk.assess_batch`: each
        report as the candidate alone would get, common random numbers drawn once)."""
        candidates = [engine_risk.Candidate(job.robot, job.controls) for job in jobs]
        try:
            reports = engine_risk.assess_batch(
                candidates,
                world,
                sensors=sensors,
                monte_carlo=options,
                progress=progress,
                deadline=deadline,
                trajectory_bound=trajectory_bound,
            )
        except InvalidInputError as exc:
            # Engine errors name the candidate and engine fields, e.g. ("candidates", 2,
            # "obstacles", 0); give them request paths.
            loc: tuple[str | int, ...] = exc.loc
            controls_loc: Loc = ("body", "controls")
            robot_loc: Loc = ("body", "robot")
            message = exc.message
            index = loc[1] if len(loc) > 1 and loc[0] == "candidates" else None
            if isinstance(index, int):
                job = jobs[index]
                loc, controls_loc, robot_loc = loc[2:], job.controls_loc, job.robot_loc
                if len(jobs) > 1 and job.id:  # a world error: say whose horizon met it
                    message = f"candidate {job.id!r}: {message}"
            with convert.relocated({"controls": controls_loc, "robot": robot_loc, **paths}):
                raise InvalidInputError(message, loc) from None
        for report in reports:
            mc = report.monte_carlo
            usage.record(
                samples=0 if mc is None else mc.samples,
                fcl_queries=0 if mc is None else mc.fcl_queries,
                candidates=1,
            )
        return reports


def _noise_field(spec: wire.Robot) -> str:
    """The robot field that gave the process noise."""
    return "process_noise_rate" if spec.process_noise_rate is not None else "process_noise"
