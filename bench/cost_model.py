"""Calibrate the cost model (service/occrisk_service/engine/cost.py) on this machine.

Run with ``.venv/bin/python bench/cost_model.py`` (a few minutes). For every term of
``SECONDS_PER_UNIT`` it times requests that isolate the term and prints:

- per case, the term's measured seconds per unit: the request's time minus that of
  reference requests without the term's work (e.g. the same request without its
  obstacles), over the units of the term;
- per term, the median and max over the cases beside the current constant;
- per case, estimate / measured for the whole request, with the current constants and
  with the recommended ones (want between 1 and ~3; below 1 the limit can be exceeded).

Times are CPU seconds of the computing process (``time.process_time`` in process, the
server's /proc CPU time over HTTP): the cost model counts single-core seconds, and CPU
time is far less disturbed than wall time by other work on the machine. In-process
requests take the server's path without the socket: decode the JSON body, validate it,
run :class:`RiskService`, serialise the answer. ``response_numbers`` is measured over
HTTP (a real server), where the serialisation happens.

Last, "most expensive allowed" requests (estimate just under max_work_seconds = 10)
run in fresh processes with the current and with the recommended constants, reporting
wall time, CPU time and peak RSS (the default limits should keep them within ~10 s on
2 cores and below 1 GB).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import run
import scenarios
from occrisk import wire
from occrisk_service.engine.cost import SECONDS_PER_UNIT, UNITS, WorkEstimate
from occrisk_service.engine.errors import OccriskError
from occrisk_service.engine.risk import chunk_samples
from occrisk_service.service import evaluate
from occrisk_service.service.settings import Settings

Request = dict[str, Any]
#: Recommended constant = this margin x the largest measured seconds per unit.
MARGIN = 1.5
#: Seconds before a "most expensive allowed" run is stopped.
MAX_RUN_SECONDS = 120.0

# --------------------------------------------------------------------------- requests


def polygon(radius: float, sides: int) -> dict[str, Any]:
    """A regular convex polygon about the origin."""
    angles = 2 * np.pi * np.arange(sides) / sides
    return {
        "type": "polygon",
        "vertices": [[radius * math.cos(a), radius * math.sin(a)] for a in angles],
    }


SHAPES: dict[str, dict[str, Any]] = {
    "circle": {"type": "circle", "radius": 0.2},
    "rect": {"type": "rectangle", "length": 0.5, "width": 0.3},
    "octagon": polygon(0.3, 8),
    "thin": {"type": "rectangle", "length": 1.0, "width": 0.05},
}


def unicycle(shape: str) -> dict[str, Any]:
    """S1's unicycle robot with one of :data:`SHAPES`."""
    return {**run.load("S1")["robot"], "shape": SHAPES[shape]}


def point_robot() -> dict[str, Any]:
    """A holonomic point robot (n = 2) with a circle footprint."""
    return {
        "motion": {"model": "point", "dt": 0.1},
        "belief": {"mean": [0, 0], "cov": [[1e-3, 0], [0, 1e-3]]},
        "process_noise": [[1e-4, 0], [0, 1e-4]],
        "control_noise": [[0.01, 0], [0, 0.01]],
        "shape": SHAPES["circle"],
    }


def linear_robot(n: int = 12) -> dict[str, Any]:
    """A linear model with n = 12 states (the largest allowed) driven by 2 controls."""
    a = np.eye(n) + 0.01 * np.eye(n, k=2)
    b = np.zeros((n, 2))
    b[0, 0] = b[1, 1] = 0.1
    return {
        "motion": {"model": "linear", "dt": 0.1, "A": a.tolist(), "B": b.tolist()},
        "belief": {"mean": [0.0] * n, "cov": (1e-3 * np.eye(n)).tolist()},
        "process_noise": (1e-4 * np.eye(n)).tolist(),
        "control_noise": [[0.01, 0], [0, 0.01]],
        "shape": SHAPES["circle"],
    }


def spread(base: Sequence[dict[str, Any]], count: int, shape: dict | None = None) -> list[dict]:
    """``count`` obstacles cycling through ``base`` (a new id and a small shift for each
    repeat), optionally all with ``shape``."""
    out = []
    for k in range(count):
        o = base[k % len(base)]
        shift = 0.05 * (k // len(base))
        out.append(
            {
                **o,
                "id": f"{o['id']}_{k}",
                "mean": [o["mean"][0] + shift, o["mean"][1] - shift],
                **({"shape": shape} if shape else {}),
            }
        )
    return out


def circles(count: int) -> list[dict]:
    return spread(run.load("S1")["obstacles"], count)


def rects(count: int) -> list[dict]:
    return spread(run.load("S2")["obstacles"], count)


def s3_grid() -> dict[str, Any]:
    grid: dict[str, Any] = run.load("S3")["world"]["grids"][0]
    return grid


def fine_grid() -> dict[str, Any]:
    """A 1000 x 1000 room map at 1 cm (10 m x 10 m about the path): many cells per pose."""
    side = 1000
    return {
        "id": "fine",
        "origin": [-2.0, -5.0],
        "resolution": 0.01,
        "width": side,
        "height": side,
        "occupancy": scenarios.room_occupancy(side, side, 5),
        "unknown_probability": 0.5,
    }


def unknown_grid() -> dict[str, Any]:
    """S3's grid with every cell unknown (p = 0.5): no pose is settled as free."""
    grid = s3_grid()
    return {**grid, "id": "unknown", "occupancy": [-1] * (grid["width"] * grid["height"])}


def request(
    robot: dict[str, Any],
    steps: int,
    samples: int = 0,
    obstacles: Sequence[dict] = (),
    grids: Sequence[dict] = (),
) -> Request:
    """A /v1/risk body: ``steps`` controls (1 m/s, 0.2 rad/s or the point's (1, 0.2))."""
    out: Request = {
        "robot": robot,
        "controls": [[1.0, 0.2]] * steps,
        "obstacles": list(obstacles),
        "grids": list(grids),
    }
    if samples:
        out["monte_carlo"] = {"samples": samples, "seed": 7}
    return out


def without(req: Request, *keys: str) -> Request:
    """``req`` without its Monte Carlo (``"monte_carlo"``), obstacles or grids."""
    out = dict(req)
    for key in keys:
        if key == "monte_carlo":
            out.pop(key, None)
        else:
            out[key] = []
    return out


def batch_of(candidates: int, samples: int) -> Request:
    """S3's batch with ``candidates`` candidates (its fan repeated) and ``samples``."""
    s3 = run.load("S3")
    fan = s3["candidates"]
    chosen = [{**fan[k % len(fan)], "id": f"c{k}"} for k in range(candidates)]
    return {**s3, "candidates": chosen, "monte_carlo": {"samples": samples, "seed": 3}}


# --------------------------------------------------------------------------- measuring


@dataclass
class Timer:
    """Median CPU seconds of requests, in process (the server's path, one shared
    :class:`RiskService` so stored worlds persist) or over HTTP; each distinct body is
    timed once."""

    server: run.Server | None = None
    repeat: int = 3
    service: evaluate.RiskService = field(default_factory=evaluate.RiskService)
    cache: dict[bytes, float] = field(default_factory=dict)

    def seconds(self, req: Request, *, batch: bool = False, http: bool = False) -> float:
        body = run.encode(req)
        key = (b"http:" if http else b"local:") + body
        if key not in self.cache:
            self.cache[key] = self._http(body, batch) if http else self._local(body, batch)
        return self.cache[key]

    def _local(self, body: bytes, batch: bool) -> float:
        return run.median_seconds(
            lambda: run.server_path(self.service, body, batch),
            self.repeat,
            clock=time.process_time,
        )

    def _http(self, body: bytes, batch: bool) -> float:
        """Server CPU per request; a timed run repeats the request for at least ~0.3 s,
        as /proc counts CPU time in 10 ms ticks."""
        assert self.server is not None
        server = self.server
        path = "/v1/risk/batch" if batch else "/v1/risk"
        wall, _ = run.once_seconds(lambda: server.post(path, body, parse=False))  # warm-up
        k = max(1, math.ceil(0.3 / wall))

        def requests() -> None:
            for _ in range(k):
                server.post(path, body, parse=False)

        return run.median_seconds(requests, self.repeat, 0, server.cpu_seconds) / k


@dataclass(frozen=True)
class Case:
    """A request that isolates ``term``, and the references whose signed sum removes
    the rest of its work: term time = t(request) - sum(sign * t(reference))."""

    term: str
    name: str
    request: Request
    references: tuple[tuple[int, Request], ...] = ()
    batch: bool = False
    http: bool = False


@dataclass(frozen=True)
class Measured:
    case: Case
    seconds: float  # the whole request
    term_seconds: float
    work: WorkEstimate
    term_units: float

    @property
    def per_unit(self) -> float:
        return self.term_seconds / self.term_units

    def ratio(self, constants: dict[str, float]) -> float:
        """Estimate with ``constants`` / measured, for the whole request."""
        return seconds_with(self.work, constants) / self.seconds


def seconds_with(work: WorkEstimate, constants: dict[str, float]) -> float:
    """The estimated seconds of ``work`` with other constants."""
    return sum(units * constants.get(term, 0.0) for term, units in work.terms.items())


def measure(case: Case, timer: Timer, known: dict[str, float]) -> Measured:
    """Time a case and its references; the term's seconds and units by difference.

    Parameters
    ----------
    known : dict
        Seconds per unit of other terms (in process): the work of those terms that the
        case does beyond its references (e.g. the response series of its obstacles) is
        taken off the term's time.
    """
    work = run.estimate(case.request, batch=case.batch)
    seconds = timer.seconds(case.request, batch=case.batch, http=case.http)
    term_seconds = seconds
    extra = dict(work.terms)  # the case's units beyond its references, per term
    for sign, ref in case.references:
        term_seconds -= sign * timer.seconds(ref, batch=case.batch, http=case.http)
        for term, units in run.estimate(ref, batch=case.batch).terms.items():
            extra[term] = extra.get(term, 0.0) - sign * units
    for term, per_unit in known.items():
        if term != case.term:
            term_seconds -= extra.get(term, 0.0) * per_unit
    return Measured(case, seconds, term_seconds, work, extra.get(case.term, 0.0))


def states_of(req: Request, batch: bool) -> int:
    """States T+1 summed over a request's candidates."""
    if batch:
        return sum(len(c["controls"]) + 1 for c in req["candidates"])
    return len(req["controls"]) + 1


@dataclass(frozen=True)
class Fit:
    """seconds = a x first + b x second, least squares in relative error."""

    a: float
    b: float
    worst: float  # largest |relative error| of the fit


def fit(rows: Sequence[tuple[float, float, float]]) -> Fit:
    """Fit (first, second, seconds) rows."""
    x = np.array([[u / t, c / t] for u, c, t in rows])
    a, b = np.linalg.lstsq(x, np.ones(len(rows)), rcond=None)[0]
    worst = max(abs(a * u + b * c - t) / t for u, c, t in rows)
    return Fit(float(a), float(b), float(worst))


def response_fits(cases: Sequence[Case], timer: Timer) -> tuple[Fit, Fit]:
    """Response cases fitted as a x response_numbers + b x states, over HTTP (server
    CPU) and in process."""
    fits = []
    for http in (True, False):
        rows = []
        for case in cases:
            numbers = run.estimate(case.request, batch=case.batch).terms["response_numbers"]
            seconds = timer.seconds(case.request, batch=case.batch, http=http)
            rows.append((numbers, states_of(case.request, case.batch), seconds))
        fits.append(fit(rows))
    return fits[0], fits[1]


# --------------------------------------------------------------------------- the cases


def sampling_case(name: str, robot: dict, samples: int, steps: int) -> Case:
    req = request(robot, steps, samples)
    return Case("sample_states", name, req, ((1, without(req, "monte_carlo")),))


def collision_case(name: str, robot: dict, obstacles: list[dict], samples: int = 40_000) -> Case:
    """Short horizons (20 steps, as S1) carry the most per-sample work per state."""
    req = request(robot, 20, samples, obstacles)
    refs = (
        (1, without(req, "obstacles")),
        (1, without(req, "monte_carlo")),
        (-1, without(req, "monte_carlo", "obstacles")),
    )
    return Case("collision_tests", name, req, refs)


def fcl_case(name: str, robot: dict, obstacles: list[dict], samples: int = 2_000) -> Case:
    """Non-convex pairs whose part pairs exceed the per-pose budget, so FCL decides the
    rest; the term time also holds the hull and part tests (collision_tests, which for
    non-convex shapes assume hulls meeting at 1/4 of the poses and cannot be taken off),
    so its seconds per FCL query are an upper bound."""
    base = collision_case(name, robot, obstacles, samples)
    return Case("fcl_queries", name, base.request, base.references)


def star(points: int, outer: float, inner: float) -> dict[str, Any]:
    """A non-convex star polygon with ``points`` spikes (2 ``points`` vertices)."""
    radii = [outer if k % 2 == 0 else inner for k in range(2 * points)]
    angles = [math.pi * k / points for k in range(2 * points)]
    return {
        "type": "polygon",
        "vertices": [
            [r * math.cos(a), r * math.sin(a)] for r, a in zip(radii, angles, strict=True)
        ],
    }


def analytic_case(name: str, robot: dict, obstacles: list[dict], steps: int) -> Case:
    req = request(robot, steps, 0, obstacles)
    return Case("analytic_evaluations", name, req, ((1, without(req, "obstacles")),))


def grid_case(name: str, robot: dict, grid: dict, samples: int, steps: int = 20) -> Case:
    req = request(robot, steps, samples, grids=[grid])
    return Case("grid_cell_tests", name, req, ((1, without(req, "grids")),))


def response_case(name: str, req: Request, batch: bool = False) -> Case:
    return Case("response_numbers", name, req, batch=batch, http=True)


def full_batch(robot: dict, candidates: int, steps: int) -> Request:
    """An analytic batch with ``"detail": "full"`` answers and no world."""
    return {
        "world": {"obstacles": [], "grids": []},
        "robot": robot,
        "candidates": [
            {"id": f"c{k}", "controls": [[1.0, 0.2]] * steps} for k in range(candidates)
        ],
        "detail": "full",
    }


def response_cases() -> list[Case]:
    """Analytic requests with no obstacles: propagation and the response only."""
    circle, linear = unicycle("circle"), linear_robot()
    return [
        response_case("point (n = 2), 2000 steps", request(point_robot(), 2000)),
        response_case("unicycle, 2000 steps", request(circle, 2000)),
        response_case("linear (n = 12), 2000 steps", request(linear, 2000)),
        response_case(
            "batch 200 x unicycle, 100 steps, full", full_batch(circle, 200, 100), batch=True
        ),
        response_case(
            "batch 200 x linear (n = 12), 100 steps, full",
            full_batch(linear, 200, 100),
            batch=True,
        ),
    ]


def cases() -> list[Case]:
    """The isolating cases, term by term (response_numbers: :func:`response_cases`)."""
    circle, rect, octagon, thin = (unicycle(s) for s in ("circle", "rect", "octagon", "thin"))
    near = [
        {
            "id": f"n{k}",
            "shape": SHAPES["thin"],
            "mean": [0.2 * k, 0.05],
            "cov": [[0.01, 0], [0, 0.01]],
        }
        for k in range(10)
    ]
    l_shape = {
        "type": "polygon",
        "vertices": [[0, 0], [0.6, 0], [0.6, 0.2], [0.2, 0.2], [0.2, 0.6], [0, 0.6]],
    }
    return [
        sampling_case("unicycle, 50k samples x 20 steps", circle, 50_000, 20),
        sampling_case("unicycle, 20k x 100", circle, 20_000, 100),
        sampling_case("unicycle, 5k x 500", circle, 5_000, 500),
        sampling_case("unicycle, 2k x 2000", circle, 2_000, 2000),
        sampling_case("point (n = 2), 20k x 100", point_robot(), 20_000, 100),
        sampling_case("linear (n = 12), 20k x 100", linear_robot(), 20_000, 100),
        sampling_case("linear (n = 12), 2k x 2000", linear_robot(), 2_000, 2000),
        collision_case("circle robot vs 10 circles (S1)", circle, circles(10)),
        collision_case("circle robot vs 40 circles", circle, circles(40)),
        collision_case("circle robot vs 10 rectangles", circle, rects(10)),
        collision_case("rectangle robot vs 10 circles", rect, circles(10)),
        collision_case("rectangle robot vs 10 rectangles (S2)", rect, rects(10)),
        collision_case(
            "octagon robot vs 10 octagons", octagon, spread(rects(10), 10, polygon(0.25, 8))
        ),
        collision_case("thin rectangles on the path (all ambiguous)", thin, near),
        collision_case(
            "flat 8-gons on the path (all ambiguous)",
            {**circle, "shape": thin_octagons(1)[0]["shape"]},
            thin_octagons(10),
        ),
        analytic_case("circle vs 64 circles, 2000 steps", circle, circles(64), 2000),
        analytic_case("circle vs 10 rectangles, 200 steps", circle, rects(10), 200),
        analytic_case("rectangle vs 10 circles, 200 steps", rect, circles(10), 200),
        analytic_case("rectangle vs 10 rectangles, 200 steps", rect, rects(10), 200),
        analytic_case(
            "octagon vs 20 octagons, 100 steps",
            octagon,
            spread(rects(10), 20, polygon(0.25, 8)),
            100,
        ),
        grid_case("circle, S3 grid (5 cm), 2k samples", circle, s3_grid(), 2_000),
        grid_case("circle, S3 grid, 20k samples", circle, s3_grid(), 20_000),
        grid_case("circle, all-unknown grid, 20k samples", circle, unknown_grid(), 20_000),
        grid_case("circle, 1 cm grid, 2k samples", circle, fine_grid(), 2_000),
        grid_case("rectangle, S3 grid, 5k samples", rect, s3_grid(), 5_000),
        grid_case("rectangle, all-unknown grid, 5k samples", rect, unknown_grid(), 5_000),
        grid_case("octagon, S3 grid, 2k samples", octagon, s3_grid(), 2_000),
        grid_case("octagon, all-unknown grid, 2k samples", octagon, unknown_grid(), 2_000),
        collision_case(
            "non-convex L robot vs 10 circles",
            {**circle, "shape": l_shape},
            circles(10),
        ),
        fcl_case(
            "16-point star robot vs 5 star obstacles",
            {**circle, "shape": star(16, 0.3, 0.12)},
            [{**o, "shape": star(16, 0.25, 0.1)} for o in circles(5)],
        ),
        *response_cases(),
    ]


# --------------------------------------------------------------------------- fits


def chunk_steps(req: Request) -> float:
    """Monte Carlo (chunk, step) iterations of a request: the per-step Python work."""
    samples = req.get("monte_carlo", {}).get("samples", 0)
    steps = len(req["controls"])
    return math.ceil(samples / chunk_samples(steps)) * steps if samples else 0.0


def sampling_fit(results: Sequence[Measured]) -> Fit:
    """Sampling seconds = a x sample_states + b x chunk-steps (:func:`chunk_steps`)."""
    return fit([(m.term_units, chunk_steps(m.case.request), m.term_seconds) for m in results])


def round_up(x: float) -> float:
    """Up to two significant digits."""
    if x <= 0:
        return x
    scale = 10 ** (math.floor(math.log10(x)) - 1)
    return math.ceil(x / scale) * scale


def recommend(results: Sequence[Measured], http_fit: Fit) -> dict[str, float]:
    """Per term :data:`MARGIN` x the largest measured seconds per unit (rounded up);
    terms without a case keep their constant. With a ``belief_states`` term in the
    model, it and ``response_numbers`` come from the response fit over HTTP (which
    separates the two), else response_numbers carries the per-state work too."""
    out = dict(SECONDS_PER_UNIT)
    for term in SECONDS_PER_UNIT:
        per_unit = [m.per_unit for m in results if m.case.term == term]
        if per_unit:
            out[term] = round_up(MARGIN * max(per_unit))
    if "belief_states" in SECONDS_PER_UNIT:
        out["response_numbers"] = round_up(MARGIN * http_fit.a)
        out["belief_states"] = round_up(MARGIN * http_fit.b)
    return out


# --------------------------------------------------------------------------- expensive

#: An estimate in seconds of a request (``batch`` says which kind).
Estimator = Callable[[Request, bool], float]


@dataclass(frozen=True)
class Expensive:
    """A request family with one integer knob, sized to the largest allowed value."""

    name: str
    make: Callable[[int], Request]
    lowest: int
    highest: int
    knob: str
    batch: bool = False


def thin_octagons(count: int) -> list[dict]:
    """Flat 8-gons across the path: nearly every pose is in the ambiguous band."""
    flat = {
        "type": "polygon",
        "vertices": [[0.5 * math.cos(a), 0.03 * math.sin(a)] for a in np.arange(8) * np.pi / 4],
    }
    return [
        {"id": f"t{k}", "shape": flat, "mean": [0.1 * k, 0.05], "cov": [[0.01, 0], [0, 0.01]]}
        for k in range(count)
    ]


def expensive() -> list[Expensive]:
    """The families: each term pushed to the limit, alone or mixed."""
    circle, rect = unicycle("circle"), unicycle("rect")
    flat_robot = {**circle, "shape": thin_octagons(1)[0]["shape"]}
    s2_shapes = rects(64)
    s2_with_grid = rects(63)  # max_objects = 64 counts the grid too
    steps, samples = ("steps", 1, 2000), ("samples", 1, 100_000)

    def family(name: str, make: Callable[[int], Request], knob: tuple, batch: bool = False):
        return Expensive(name, make, knob[1], knob[2], knob[0], batch)

    return [
        family(
            "MC, unicycle, no obstacles, 100k samples", lambda t: request(circle, t, 100_000), steps
        ),
        family(
            "MC, linear n = 12, no obstacles, 100k samples",
            lambda t: request(linear_robot(), t, 100_000),
            steps,
        ),
        family(
            "MC, rectangle robot vs 64 rectangles, 100k samples",
            lambda t: request(rect, t, 100_000, s2_shapes),
            steps,
        ),
        family(
            "MC, flat 8-gon robot vs 64 flat 8-gons on the path, 20 steps",
            lambda n: request(flat_robot, 20, n, thin_octagons(64)),
            samples,
        ),
        family(
            "analytic, rectangle robot vs 64 rectangles",
            lambda t: request(rect, t, 0, s2_shapes),
            steps,
        ),
        family(
            "analytic, circle robot vs 64 circles",
            lambda t: request(circle, t, 0, circles(64)),
            steps,
        ),
        family(
            "analytic batch, 256 point robots, no world",
            lambda t: full_batch(point_robot(), 256, t),
            steps,
            batch=True,
        ),
        family(
            "MC, circle robot, all-unknown grid, 20 steps",
            lambda n: request(circle, 20, n, grids=[unknown_grid()]),
            samples,
        ),
        family(
            "MC, S3 world, 256 candidates x 20 steps",
            lambda n: batch_of(256, n),
            samples,
            batch=True,
        ),
        family(
            "MC, rectangle robot, 63 rectangles + S3 grid, 100k samples",
            lambda t: request(rect, t, 100_000, s2_with_grid, [s3_grid()]),
            steps,
        ),
    ]


def largest_allowed(family: Expensive, estimator: Estimator, limit: float) -> int | None:
    """The largest knob value whose estimate is below ``limit`` and which passes the
    structural limits, by bisection; None if even the lowest does not."""
    max_numbers = Settings().max_response_numbers

    def allowed(k: int) -> bool:
        req = family.make(k)
        try:
            numbers = run.estimate(req, batch=family.batch).terms.get("response_numbers", 0.0)
        except OccriskError:  # a structural limit (e.g. max_steps)
            return False
        return numbers <= max_numbers and estimator(req, family.batch) < limit

    lo, hi = family.lowest, family.highest
    if not allowed(lo):
        return None
    if allowed(hi):
        return hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if allowed(mid) else (lo, mid)
    return lo


def expensive_rows(estimator: Estimator, label: str) -> list[list[str]]:
    """Run each family at its largest size allowed by ``estimator`` in a fresh process
    (whose own work limit is lifted, so the current model does not refuse it, and whose
    deadline is :data:`MAX_RUN_SECONDS`)."""
    limit = Settings().max_work_seconds
    # No work limit (the sizes are this estimator's), and the deadline at our timeout.
    env = {"OCCRISK_MAX_WORK_SECONDS": "1e9", "OCCRISK_DEADLINE_S": f"{MAX_RUN_SECONDS:g}"}
    timeout = MAX_RUN_SECONDS + 60
    rows = []
    for family in expensive():
        k = largest_allowed(family, estimator, limit)
        if k is None:
            rows.append([label, family.name, "refused at the smallest size", "-", "-", "-"])
            continue
        req = family.make(k)
        try:
            done = run.run_in_subprocess(req, batch=family.batch, env=env, timeout=timeout)
            wall, cpu, rss = (
                run.format_seconds(done.seconds),
                run.format_seconds(done.cpu_seconds),
                f"{done.peak_mb:.0f} MB",
            )
        except (subprocess.TimeoutExpired, RuntimeError) as exc:
            # The service's deadline (503) or our timeout stopped it.
            reason = str(exc).strip().splitlines()[-1][:120]
            wall, cpu, rss = f"> {MAX_RUN_SECONDS:.0f} s, stopped: {reason}", "-", "-"
        estimate = estimator(req, family.batch)
        rows.append(
            [label, f"{family.name}, {family.knob} = {k:,}", f"{estimate:.2f} s", wall, cpu, rss]
        )
    return rows


# --------------------------------------------------------------------------- report


def print_cases(results: Sequence[Measured], recommended: dict[str, float]) -> None:
    rows = []
    for m in results:
        rows.append(
            [
                m.case.term,
                m.case.name,
                f"{m.term_units:.3g}",
                run.format_seconds(m.term_seconds),
                f"{m.per_unit:.3g}",
                run.format_seconds(m.seconds),
                f"{m.ratio(SECONDS_PER_UNIT):.2f}",
                f"{m.ratio(recommended):.2f}",
            ]
        )
    header = [
        "term",
        "case",
        "term units",
        "term time",
        "s / unit",
        "request time",
        "estimate / measured: current",
        "recommended",
    ]
    run.print_table(header, rows, right=7)


def print_terms(results: Sequence[Measured], recommended: dict[str, float]) -> None:
    rows = []
    for term, current in SECONDS_PER_UNIT.items():
        per_unit = [m.per_unit for m in results if m.case.term == term]
        if not per_unit:
            rows.append([term, UNITS[term], "no case", "-", f"{current:.3g}", "-", "-"])
            continue
        ratios = [m.ratio(SECONDS_PER_UNIT) for m in results if m.case.term == term]
        rows.append(
            [
                term,
                UNITS[term],
                f"{statistics.median(per_unit):.3g}",
                f"{max(per_unit):.3g}",
                f"{current:.3g}",
                f"{min(ratios):.2f} .. {max(ratios):.2f}",
                f"{recommended[term]:.3g}",
            ]
        )
    header = [
        "term",
        "unit",
        "measured s / unit (median)",
        "(max)",
        "current constant",
        "estimate / measured, current",
        f"recommended ({MARGIN:g} x max)",
    ]
    run.print_table(header, rows, right=6)


def scenario_rows(timer: Timer, recommended: dict[str, float]) -> list[list[str]]:
    """The benchmark scenarios: measured CPU time beside the two estimates."""
    s1 = run.load("S1")
    world = wire.World.model_validate(run.s4_world())
    ref = timer.service.put_world(world).ref
    entries = [
        ("S1", s1, False),
        ("S2", run.load("S2"), False),
        ("S3 batch (inline world)", run.load("S3"), True),
        ("S4 (world ref)", run.with_world_ref(s1, ref), False),
        (
            "bench memory row: S1 world, 100k x 100",
            run.resized(s1, samples=100_000, steps=100),
            False,
        ),
    ]
    limit = Settings().max_work_seconds
    rows = []
    for name, req, batch in entries:
        work = run.estimate(req, batch=batch, service=timer.service)
        measured = timer.seconds(req, batch=batch)
        estimates = [work.seconds(), seconds_with(work, recommended)]
        cells = [name, run.format_seconds(measured)]
        for estimate in estimates:
            refused = " **refused**" if estimate > limit else ""
            cells.append(f"{estimate:.3g} s ({estimate / measured:.2f}){refused}")
        rows.append(cells)
    return rows


def print_constants(constants: dict[str, float]) -> None:
    print("```python")
    print("SECONDS_PER_UNIT: dict[str, float] = {")
    for term, value in constants.items():
        print(f'    "{term}": {value:.2g},')
    print("}")
    print("```\n")


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-expensive", action="store_true", help="no max-size runs")
    parser.add_argument(
        "--terms",
        nargs="+",
        choices=sorted(SECONDS_PER_UNIT),
        help="time only these terms' cases (and skip the scenarios and max-size runs)",
    )
    args = parser.parse_args(argv)
    started = time.perf_counter()
    print("Command: `.venv/bin/python bench/cost_model.py`\n")
    for fact in run.machine():
        print(f"- {fact}")
    print("- times: median CPU seconds of 3 runs after a warm-up\n")
    results, skipped = [], []
    with run.Server() as server:
        timer = Timer(server)
        http_fit, local_fit = response_fits(response_cases(), timer)
        known = {"response_numbers": local_fit.a}
        for case in cases():
            if args.terms and case.term not in args.terms:
                continue
            try:
                results.append(measure(case, timer, known))
            except OccriskError as exc:
                skipped.append(f"{case.term}, {case.name}: the service refuses it ({exc})")
    recommended = recommend(results, http_fit)
    print("### Cases\n")
    print_cases(results, recommended)
    for line in skipped:
        print(f"- skipped: {line}")
    print()
    print("### Terms\n")
    print_terms(results, recommended)
    sampling = sampling_fit([m for m in results if m.case.term == "sample_states"])
    print(
        f"- sampling fit: seconds = {sampling.a:.3g} x sample_states + {sampling.b:.3g} x "
        "Monte Carlo chunk-steps (ceil(N / chunk_samples(T)) x T); worst relative error "
        f"{100 * sampling.worst:.0f}%"
    )
    for where, f in (("over HTTP (server CPU)", http_fit), ("in process", local_fit)):
        print(
            f"- response fit {where}: seconds = {f.a:.3g} x response_numbers + {f.b:.3g} x "
            f"states (T+1 per candidate); worst relative error {100 * f.worst:.0f}%"
        )
    print(
        f"- the non-response cases have {local_fit.a:.3g} s per response number they add "
        "taken off their term time (the in-process response fit); an FCL case's term "
        "time includes its hull and part tests (an upper bound per query)\n"
    )
    print(f"Recommended constants for the current formulas ({MARGIN:g} x the max):\n")
    print_constants(recommended)
    if args.terms:
        return
    print("### The benchmark scenarios (in-process CPU time; estimate / measured)\n")
    header = ["request", "measured", "current", "recommended"]
    run.print_table(header, scenario_rows(Timer(), recommended), right=3)
    if not args.skip_expensive:
        print(
            "### Most expensive allowed requests (estimate just under max_work_seconds = "
            f"{Settings().max_work_seconds:g}; fresh process each)\n"
        )
        estimators: dict[str, Estimator] = {
            "current": lambda req, batch: run.estimate(req, batch=batch).seconds(),
            "recommended": lambda req, batch: seconds_with(
                run.estimate(req, batch=batch), recommended
            ),
        }
        rows = []
        for label, estimator in estimators.items():
            rows += expensive_rows(estimator, label)
        header = ["model", "request", "estimate", "wall", "CPU", "peak RSS (VmHWM)"]
        run.print_table(header, rows)
    print(
        f"Whole run: {time.perf_counter() - started:.0f} s; "
        f"load average at the end {os.getloadavg()[0]:.2f}"
    )


if __name__ == "__main__":
    main()
