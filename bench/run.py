"""occrisk benchmarks: each row times occrisk beside a baseline measured in the same run.

Run with ``make bench`` (``.venv/bin/python bench/run.py``); it prints markdown tables.
Every time is the median of repeated runs after one warm-up run; a ratio is
occrisk / baseline (below 1: occrisk is faster). Nothing here asserts on time: the
target column says what the issue asked for and the next column whether this run met it.

HTTP rows talk to a real server (``python -m occrisk serve``) that the bench starts on
a free loopback port and stops at the end; request bodies are encoded once, and a
time runs from sending the request to the parsed JSON answer.

``python bench/run.py --profile`` instead prints, per scenario S1..S4, where the time
of one request goes in process (cProfile, grouped by component); see bench/README.md.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import json
import math
import os
import platform
import pstats
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fcl
import httpx
import numpy as np
import scipy
from scipy import integrate

import scenarios
from occrisk import LocalRiskClient, wire
from occrisk_service.engine.cost import WorkEstimate
from occrisk_service.engine.disc import p_disc
from occrisk_service.engine.geometry import PosedRobot, sampled_collisions, sampled_collisions_fcl
from occrisk_service.engine.motion import Unicycle
from occrisk_service.engine.propagation import Uncertainty
from occrisk_service.engine.sampling import sample_trajectories
from occrisk_service.engine.shapes import rectangle
from occrisk_service.service import evaluate
from occrisk_service.service.settings import Settings

COMMAND = "make bench"
HERE = Path(__file__).resolve().parent
MIB = 1024 * 1024

# --------------------------------------------------------------------------- timing


def median_seconds(
    fn: Callable[[], object],
    repeat: int,
    warmup: int = 1,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Median time of ``fn()`` over ``repeat`` runs, after ``warmup`` untimed runs.

    Parameters
    ----------
    fn : callable
        The work to time.
    repeat : int
        Timed runs.
    warmup : int
        Untimed runs first (imports, caches, connection set-up).
    clock : callable
        Seconds now: wall time by default; ``time.process_time`` for this process's
        CPU time.

    Returns
    -------
    float
        Seconds.
    """
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        start = clock()
        fn()
        times.append(clock() - start)
    return statistics.median(times)


def interleaved_medians(
    fns: dict[str, Callable[[], object]], rounds: int, warmup: int = 1
) -> dict[str, float]:
    """Median wall time of each function, calling each once per round in turn.

    This machine's speed drifts by up to ~2x over seconds (shared host), so the work
    and its baseline are timed in alternation: a slow spell hits both alike.

    Parameters
    ----------
    fns : dict of name to callable
    rounds : int
        Timed calls of each.
    warmup : int
        Untimed rounds first.
    """
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def once_seconds(fn: Callable[[], object]) -> tuple[float, Any]:
    """Wall time of one ``fn()`` and its result."""
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


# --------------------------------------------------------------------------- tables


def format_seconds(seconds: float) -> str:
    """A time with a unit that keeps 3-4 significant digits readable."""
    size = abs(seconds)
    if size < 1e-3:
        return f"{seconds * 1e6:.2f} us"
    if size < 1.0:
        return f"{seconds * 1e3:.1f} ms"
    return f"{seconds:.2f} s"


def format_ratio(ratio: float) -> str:
    """occrisk / baseline; below 1 also as a speed-up."""
    if ratio < 1.0:
        return f"{ratio:.3g} ({1 / ratio:.1f}x faster)"
    return f"{ratio:.2f}"


def print_table(header: Sequence[str], rows: Sequence[Sequence[str]], right: int = 0) -> None:
    """Print a markdown table; columns 1..``right`` (after the first) are right-aligned."""
    print("| " + " | ".join(header) + " |")
    align = ["---"] + ["---:" if 0 < i <= right else "---" for i in range(1, len(header))]
    print("|" + "|".join(align) + "|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print()


@dataclass(frozen=True)
class Comparison:
    """One table row: occrisk's time beside a baseline's, and the issue's target.

    Attributes
    ----------
    case : str
    ours, base : float
        Median seconds of occrisk and of the baseline (extrapolated if it says so).
    baseline : str
        What the baseline is, including any scaling down and extrapolation.
    max_ratio : float or None
        Target: occrisk / baseline at most this. None: no target on the ratio.
    target : str
        The target as text (default from ``max_ratio``).
    met : bool or None
        Whether the target is met (default from ``max_ratio``).
    """

    case: str
    ours: float
    base: float
    baseline: str
    max_ratio: float | None = None
    target: str = ""
    met: bool | None = None

    @property
    def ratio(self) -> float:
        return self.ours / self.base

    def cells(self) -> list[str]:
        target, met = self.target, self.met
        if self.max_ratio is not None:
            target = target or f"<= {self.max_ratio:g}"
            met = self.ratio <= self.max_ratio if met is None else met
        return [
            self.case,
            format_seconds(self.ours),
            format_seconds(self.base),
            format_ratio(self.ratio),
            target or "-",
            {True: "yes", False: "**no**", None: "-"}[met],
            self.baseline,
        ]


def print_notes(notes: Sequence[str]) -> None:
    """A markdown list and a blank line."""
    for note in notes:
        print(f"- {note}")
    print()


def print_comparisons(title: str, rows: Sequence[Comparison]) -> None:
    print(f"### {title}\n")
    header = ["case", "occrisk", "baseline", "occrisk / baseline", "target", "met", "baseline is"]
    print_table(header, [r.cells() for r in rows], right=3)


# --------------------------------------------------------------------------- scenarios


def load(name: str) -> dict[str, Any]:
    """A committed scenario, ``bench/scenarios/<name>.json``."""
    data: dict[str, Any] = json.loads((HERE / "scenarios" / f"{name}.json").read_text())
    return data


def encode(body: Any) -> bytes:
    """Compact JSON bytes of a request body."""
    return json.dumps(body, separators=(",", ":")).encode()


def with_world_ref(request: dict[str, Any], ref: str) -> dict[str, Any]:
    """``request`` with its inline obstacles and grids replaced by a stored world."""
    out = {k: v for k, v in request.items() if k not in ("obstacles", "grids", "world")}
    return {**out, "world": {"ref": ref}}


def resized(
    request: dict[str, Any],
    *,
    samples: int | None = None,
    steps: int | None = None,
    obstacles: int | None = None,
) -> dict[str, Any]:
    """An S1-like request with another sample count, horizon (its first control
    repeated) or obstacle count (S1's obstacles, mirrored in y under new ids when more
    are asked for)."""
    out = dict(request)
    if samples is not None:
        out["monte_carlo"] = {**request["monte_carlo"], "samples": samples}
    if steps is not None:
        out["controls"] = [request["controls"][0]] * steps
    if obstacles is not None:
        base = request["obstacles"]
        mirrored = [{**o, "id": f"{o['id']}m", "mean": [o["mean"][0], -o["mean"][1]]} for o in base]
        pool = base + mirrored
        if obstacles > len(pool):
            raise ValueError(f"at most {len(pool)} obstacles")
        out["obstacles"] = pool[:obstacles]
    return out


def singles_of_batch(batch: dict[str, Any]) -> list[dict[str, Any]]:
    """The /v1/risk requests equivalent to each candidate of an inline-world batch."""
    world = batch["world"]
    return [
        {
            "robot": c.get("robot", batch["robot"]),
            "controls": c["controls"],
            "obstacles": world.get("obstacles", []),
            "grids": world.get("grids", []),
            "monte_carlo": batch["monte_carlo"],
        }
        for c in batch["candidates"]
    ]


# --------------------------------------------------------------------------- cost model


class _Estimated(Exception):
    """Carries the estimate out of the service (a signal, not an error)."""

    def __init__(self, work: WorkEstimate) -> None:
        self.work = work


def estimate(
    request: dict[str, Any],
    *,
    batch: bool = False,
    service: evaluate.RiskService | None = None,
) -> WorkEstimate:
    """The cost model's estimate the service computes for ``request`` before any work.

    Runs the service's own request path with its ``check_work`` intercepted, so it is
    exactly the service's number (conversion of the world happens; no engine work).

    Parameters
    ----------
    request : dict
        A /v1/risk body, or a /v1/risk/batch body with ``batch=True``.
    service : RiskService, optional
        The service whose stored worlds a ``{"world": {"ref": ...}}`` names; default a
        fresh one.
    """
    original = evaluate.check_work

    def intercept(work: WorkEstimate, settings: Settings) -> None:
        raise _Estimated(work)

    evaluate.check_work = intercept
    try:
        service = service or evaluate.RiskService()
        if batch:
            service.risk_batch(wire.BatchRequest.model_validate(request))
        else:
            service.risk(wire.RiskRequest.model_validate(request))
    except _Estimated as signal:
        return signal.work
    finally:
        evaluate.check_work = original
    raise RuntimeError("the service answered without consulting the cost model")


def describe(work: WorkEstimate) -> str:
    """Estimated seconds and the dominant term, as the 413 would name them."""
    term = work.dominant()
    return f"{work.seconds():.2f} s (dominant {term} ~{work.seconds(term):.2f} s)"


# --------------------------------------------------------------------------- subprocess

#: Run in a fresh interpreter: one LocalRiskClient request read from stdin; answers
#: as JSON its wall and CPU seconds, the RSS before the call, the peak RSS during it
#: and ru_maxrss after it (KiB). The peak mark is reset (/proc/self/clear_refs) just
#: before the call, so a transient peak of the imports cannot hide the call's own; the
#: peak is read as VmHWM because Linux carries the parent's RSS at fork into the
#: child's ru_maxrss (signal->maxrss is set from the pre-exec mm), which clear_refs
#: does not reset.
_MEASURE = """
import json, resource, sys, time
from pathlib import Path
from occrisk import LocalRiskClient

def status(key):
    lines = Path("/proc/self/status").read_text().splitlines()
    return next(int(line.split()[1]) for line in lines if line.startswith(key + ":"))

spec = json.load(sys.stdin)
client = LocalRiskClient()
call = client.risk_batch if spec["batch"] else client.risk
before = status("VmRSS")
Path("/proc/self/clear_refs").write_text("5")
start, cpu = time.perf_counter(), time.process_time()
call(spec["request"])
seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
out = {"seconds": seconds, "cpu": cpu, "before_kib": before, "peak_kib": status("VmHWM"),
       "maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}
print(json.dumps(out))
"""


@dataclass(frozen=True)
class ProcessRun:
    """One request in a fresh process: wall and CPU seconds, RSS before the call, peak
    RSS during it and ru_maxrss after it (MB = MiB)."""

    seconds: float
    cpu_seconds: float
    before_mb: float
    peak_mb: float
    maxrss_mb: float

    @property
    def added_mb(self) -> float:
        return self.peak_mb - self.before_mb


def run_in_subprocess(
    request: dict[str, Any],
    *,
    batch: bool = False,
    env: dict[str, str] | None = None,
    timeout: float | None = None,
) -> ProcessRun:
    """Time one request with :class:`LocalRiskClient` in a fresh interpreter.

    Parameters
    ----------
    request : dict
        A /v1/risk body (or /v1/risk/batch with ``batch=True``).
    env : dict, optional
        Extra environment (e.g. ``OCCRISK_MAX_WORK_SECONDS``).
    timeout : float, optional
        Seconds before the process is killed (``subprocess.TimeoutExpired``).
    """
    spec = {"request": request, "batch": batch}
    done = subprocess.run(
        [sys.executable, "-c", _MEASURE],
        input=json.dumps(spec),
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        check=False,
        timeout=timeout,
    )
    if done.returncode != 0:
        raise RuntimeError(f"measuring subprocess failed:\n{done.stderr[-3000:]}")
    out = json.loads(done.stdout)
    mb = {k: out[f"{k}_kib"] / 1024 for k in ("before", "peak", "maxrss")}
    return ProcessRun(out["seconds"], out["cpu"], mb["before"], mb["peak"], mb["maxrss"])


# --------------------------------------------------------------------------- the server


def free_port() -> int:
    """A TCP port free on the loopback interface now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


class Server:
    """``python -m occrisk serve`` on a free loopback port, and an httpx client to it.

    Use as a context manager: the server is started on entry (waiting for
    ``/healthz``) and terminated on exit.
    """

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = env or {}
        self.process: subprocess.Popen[bytes] | None = None
        self.client = httpx.Client(base_url=self.url, timeout=600.0)
        self.log = tempfile.TemporaryFile()

    def __enter__(self) -> Server:
        command = [sys.executable, "-m", "occrisk", "serve", "--port", str(self.port)]
        self.process = subprocess.Popen(
            [*command, "--log-level", "warning"],
            env={**os.environ, **self.env},
            stdout=subprocess.DEVNULL,
            stderr=self.log,
        )
        try:
            self._wait_healthy(timeout=60)
        except BaseException:
            self.__exit__()
            raise
        return self

    def _wait_healthy(self, timeout: float) -> None:
        assert self.process is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.TransportError):
                if self.client.get("/healthz").status_code == 200:
                    return
            if self.process.poll() is not None:
                break
            time.sleep(0.2)
        raise RuntimeError(f"the server did not answer /healthz:\n{self.log_tail()}")

    def log_tail(self, chars: int = 3000) -> str:
        """The end of the server's stderr."""
        self.log.seek(0)
        return self.log.read().decode(errors="replace")[-chars:]

    def __exit__(self, *exc: object) -> None:
        self.client.close()
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.log.close()

    def cpu_seconds(self) -> float:
        """CPU seconds (user + system) the server process has used so far."""
        assert self.process is not None
        fields = Path(f"/proc/{self.process.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def post(self, path: str, body: bytes, parse: bool = True) -> Any:
        """POST JSON bytes; the parsed answer, or its bytes if not ``parse`` (raises on
        an error status)."""
        response = self.client.post(
            path, content=body, headers={"content-type": "application/json"}
        )
        if response.status_code != 200:
            raise RuntimeError(
                f"POST {path}: {response.status_code} {response.text[:500]}\n{self.log_tail()}"
            )
        return response.json() if parse else response.content


# --------------------------------------------------------------------------- baselines


def _cholesky(cov: Any) -> np.ndarray:
    return np.linalg.cholesky(np.asarray(cov, dtype=float))


@dataclass(frozen=True)
class FloorResult:
    """Bare-numpy Monte Carlo of a circle scenario: sampled states and hit counts."""

    states: np.ndarray  # (N, T+1, 3)
    centres: list[np.ndarray]  # per obstacle (N, 2)
    counts: np.ndarray  # (K, T+1)
    p_any: float

    @property
    def hit_fraction(self) -> float:
        """Fraction of (sample, state, obstacle) triples in collision."""
        return float(self.counts.sum() / (self.states.shape[0] * self.counts.size))


def numpy_floor(request: dict[str, Any], samples: int, rng: np.random.Generator) -> FloorResult:
    """The bare-numpy floor of a unicycle, circle-robot, circle-obstacle request.

    The same sampling as occrisk (initial state from the belief, control noise M and
    process noise Q at every step, each obstacle centre once per trajectory, nominal
    parameters) from one generator, then squared-distance tests of every state against
    every sampled obstacle: per-state counts and the any-collision fraction.
    """
    robot = request["robot"]
    dt = robot["motion"]["dt"]
    controls = np.asarray(request["controls"], dtype=float)
    steps = controls.shape[0]
    belief = robot["belief"]
    states = np.empty((samples, steps + 1, 3))
    states[:, 0] = belief["mean"] + rng.standard_normal((samples, 3)) @ _cholesky(belief["cov"]).T
    control_factor = _cholesky(robot["control_noise"])
    process_factor = _cholesky(robot["process_noise"])
    for t in range(steps):
        u = controls[t] + rng.standard_normal((samples, 2)) @ control_factor.T
        x = states[:, t]
        speed = u[:, 0] * dt
        step = np.column_stack([speed * np.cos(x[:, 2]), speed * np.sin(x[:, 2]), u[:, 1] * dt])
        states[:, t + 1] = x + step + rng.standard_normal((samples, 3)) @ process_factor.T
    radius = robot["shape"]["radius"]
    counts, centres = [], []
    any_hit = np.zeros(samples, dtype=bool)
    for o in request["obstacles"]:
        c = np.asarray(o["mean"]) + rng.standard_normal((samples, 2)) @ _cholesky(o["cov"]).T
        dx = states[:, :, 0] - c[:, 0, None]
        dy = states[:, :, 1] - c[:, 1, None]
        hits = dx * dx + dy * dy <= (radius + o["shape"]["radius"]) ** 2
        counts.append(hits.sum(axis=0))
        any_hit |= hits.any(axis=1)
        centres.append(c)
    return FloorResult(states, centres, np.array(counts), float(any_hit.mean()))


def fcl_naive(request: dict[str, Any], samples: int, rng: np.random.Generator) -> float:
    """The naive baseline: the floor's sampling, then one ``fcl.collide`` per
    (sample, state, obstacle) with FCL spheres in the z = 0 plane (exact for circles).

    Returns the fraction of (sample, state, obstacle) triples in collision.
    """
    floor = numpy_floor(request, samples, rng)
    radius = request["robot"]["shape"]["radius"]
    robot = fcl.CollisionObject(fcl.Sphere(radius), fcl.Transform())
    obstacles = [
        fcl.CollisionObject(fcl.Sphere(o["shape"]["radius"]), fcl.Transform())
        for o in request["obstacles"]
    ]
    query = fcl.CollisionRequest()
    hits = 0
    for s in range(samples):
        for obstacle, centre in zip(obstacles, floor.centres, strict=True):
            obstacle.setTranslation(np.array([centre[s, 0], centre[s, 1], 0.0]))
            for x, y, _ in floor.states[s]:
                robot.setTranslation(np.array([x, y, 0.0]))
                hits += fcl.collide(robot, obstacle, query, fcl.CollisionResult()) > 0
    return hits / (samples * floor.states.shape[1] * len(obstacles))


LESSON_DT = 0.1
LESSON_Q = np.diag([0.01**2, 0.01**2, np.deg2rad(1.0) ** 2])
LESSON_U = np.array([1.0, 0.2])


def lesson_loop(n: int) -> np.ndarray:
    """The lesson's lab as written there: a Python loop over particles and 20 steps."""
    rng = np.random.default_rng(42)

    def f(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        px, py, phi = x
        v, omega = u
        return np.array(
            [
                px + v * np.cos(phi) * LESSON_DT,
                py + v * np.sin(phi) * LESSON_DT,
                phi + omega * LESSON_DT,
            ]
        )

    particles = np.zeros((n, 3))
    for _ in range(20):
        for i in range(n):
            particles[i] = f(particles[i], LESSON_U) + rng.multivariate_normal(
                np.zeros(3), LESSON_Q
            )
    return particles


def dblquad_disc(mean: np.ndarray, cov: np.ndarray, radius: float) -> float:
    """P(|r| <= radius) for r ~ N(mean, cov) by scipy dblquad (epsrel 1e-10)."""
    inv, det = np.linalg.inv(cov), np.linalg.det(cov)
    norm = 1.0 / (2 * np.pi * np.sqrt(det))

    def pdf(y: float, x: float) -> float:
        d = np.array([x, y]) - mean
        return float(norm * np.exp(-0.5 * d @ inv @ d))

    def half(x: float) -> float:
        return math.sqrt(max(radius * radius - x * x, 0.0))

    value, _ = integrate.dblquad(
        pdf, -radius, radius, lambda x: -half(x), half, epsabs=1e-14, epsrel=1e-10
    )
    return float(value)


# --------------------------------------------------------------------------- HTTP rows


@dataclass(frozen=True)
class HttpResult:
    """Rows and notes of the HTTP scenarios."""

    rows: list[Comparison]
    notes: list[str]


def upload(server: Server, body: bytes) -> tuple[float, str]:
    """POST /v1/worlds once: its seconds and the ref."""
    seconds, stored = once_seconds(lambda: server.post("/v1/worlds", body))
    return seconds, stored["ref"]


def poster(server: Server, path: str, request: Any) -> Callable[[], object]:
    """A function POSTing ``request`` (encoded once) to ``path``."""
    body = encode(request)
    return lambda: server.post(path, body)


def single_rows(server: Server, s4_ref: str) -> list[Comparison]:
    """S1 against the bare-numpy floor and the naive FCL loop; S2 against the floor;
    S4 (by world ref) against S1: timed in alternation."""
    s1 = load("S1")
    n, sub = s1["monte_carlo"]["samples"], 1_000
    t = interleaved_medians(
        {
            "S1": poster(server, "/v1/risk", s1),
            "floor": lambda: numpy_floor(s1, n, np.random.default_rng(0)),
            "naive": lambda: fcl_naive(s1, sub, np.random.default_rng(0)),
            "S2": poster(server, "/v1/risk", load("S2")),
            "S4": poster(server, "/v1/risk", with_world_ref(s1, s4_ref)),
        },
        rounds=15,
    )
    naive = (n / sub) * t["naive"]
    return [
        Comparison(
            "S1 POST /v1/risk vs numpy floor",
            t["S1"],
            t["floor"],
            "bare numpy: 10k x 21 unicycle states, same noise, squared distances to 10 "
            "sampled circles",
            max_ratio=1.5,
        ),
        Comparison(
            "S1 POST /v1/risk vs naive FCL",
            t["S1"],
            naive,
            f"numpy sampling + per-pair fcl.collide (spheres), {sub // 1000}k of {n // 1000}k "
            f"samples, x{n / sub:g}",
            max_ratio=1 / 40,
            target="<= 0.025 (>= 40x faster)",
        ),
        Comparison(
            "S2 POST /v1/risk vs S1 numpy floor", t["S2"], t["floor"], "the S1 floor", max_ratio=3
        ),
        Comparison(
            "S4 POST /v1/risk, world ref (S1 + 16M-cell grid)",
            t["S4"],
            t["S1"],
            "S1 POST /v1/risk (no grid)",
            max_ratio=2.0,
        ),
    ]


def s1_agreement(server: Server, sub: int = 1_000) -> str:
    """A line showing that occrisk, the floor and the naive loop compute the same thing."""
    s1 = load("S1")
    answer = server.post("/v1/risk", encode(s1))
    ours = np.mean([o["p_collision"]["monte_carlo"] for o in answer["obstacles"]])
    floor = numpy_floor(s1, s1["monte_carlo"]["samples"], np.random.default_rng(1))
    naive = fcl_naive(s1, sub, np.random.default_rng(2))
    p_any = answer["trajectory"]["p_collision"]["monte_carlo"]
    return (
        "S1 fraction of (sample, state, obstacle) in collision (all three compute the same "
        f"thing): occrisk {ours:.4f}, numpy floor {floor.hit_fraction:.4f}, naive FCL "
        f"({sub} samples) {naive:.4f}; P(any collision) occrisk {p_any:.4f}, floor "
        f"{floor.p_any:.4f}"
    )


def server_cpu(server: Server, fn: Callable[[], object]) -> float:
    """CPU seconds the server process spends on ``fn()`` (steadier than wall time on
    this shared VM; the client's own work is not counted)."""
    before = server.cpu_seconds()
    fn()
    return server.cpu_seconds() - before


def s3_rows(server: Server, ref: str) -> tuple[list[Comparison], str]:
    """S3: one batch against 50 singles; with a warm world ref against no grid, against
    the inline world and against the inline world less its upload: timed in
    alternation. Also a note with the server's CPU time for the batch and for the 50
    singles."""
    s3 = load("S3")
    singles = [encode(r) for r in singles_of_batch(s3)]
    no_grid = {**s3, "world": {"obstacles": s3["world"]["obstacles"], "grids": []}}
    fns = {
        "inline": poster(server, "/v1/risk/batch", s3),
        "singles": lambda: [server.post("/v1/risk", b) for b in singles],
        "ref": poster(server, "/v1/risk/batch", {**s3, "world": {"ref": ref}}),
        "no grid": poster(server, "/v1/risk/batch", no_grid),
        # The world's upload alone: POST /v1/worlds of the stored world (sent, parsed,
        # validated and hashed; its preprocessed form is already cached).
        "upload": poster(server, "/v1/worlds", s3["world"]),
    }
    # The grid's own work (its analytic bounds and estimate, its Monte Carlo cell tests),
    # in process: the same batch by a warm ref and without the grid, no HTTP or JSON.
    local = LocalRiskClient()
    local_ref = {**s3, "world": {"ref": local.put_world(s3["world"])}}
    fns["local ref"] = lambda: local.risk_batch(local_ref)
    fns["local no grid"] = lambda: local.risk_batch(no_grid)
    t = interleaved_medians(fns, rounds=3)
    batch_cpu, singles_cpu = server_cpu(server, fns["inline"]), server_cpu(server, fns["singles"])
    note = (
        f"S3 server CPU time (once each): the inline batch {format_seconds(batch_cpu)}, its "
        f"{len(singles)} singles {format_seconds(singles_cpu)}, ratio "
        f"{format_ratio(batch_cpu / singles_cpu)}; the warm-ref batch's median less the "
        f"no-grid batch's: {format_seconds(t['ref'] - t['no grid'])} over HTTP, "
        f"{format_seconds(t['local ref'] - t['local no grid'])} in process (LocalRiskClient: "
        "the grid's own work, no upload in either)"
    )
    rows = [
        Comparison(
            "S3 POST /v1/risk/batch (inline world)",
            t["inline"],
            t["singles"],
            f"{len(singles)} single POST /v1/risk, each carrying the grid",
            max_ratio=0.1,
        ),
        Comparison(
            "S3 batch, warm world ref",
            t["ref"],
            t["no grid"],
            "the same batch with no grid at all (inline obstacles only)",
            max_ratio=1.0,
        ),
        Comparison(
            "S3 batch, warm world ref (upload saved)",
            t["ref"],
            t["inline"],
            "the same batch with the world inline (grid parsed every call)",
        ),
        Comparison(
            "S3 batch, warm world ref, vs inline less the upload",
            t["ref"],
            t["inline"] - t["upload"],
            f"the inline batch less one POST /v1/worlds of its world "
            f"({format_seconds(t['upload'])}): the literal reading of the target",
        ),
    ]
    return rows, note


def http_rows(server: Server, s4_body: bytes, s4_limit: str) -> HttpResult:
    """S1..S4 over HTTP, each beside its baseline, with the one-off upload notes."""
    s3_world = encode(load("S3")["world"])
    s3_upload, s3_ref = upload(server, s3_world)
    s4_upload, s4_ref = upload(server, s4_body)
    s3, s3_note = s3_rows(server, s3_ref)
    rows = single_rows(server, s4_ref) + s3
    notes = [
        s1_agreement(server),
        s3_note,
        f"S3 POST /v1/worlds (384 x 384 grid + 5 obstacles, {len(s3_world) / MIB:.2f} MiB): "
        f"{format_seconds(s3_upload)} once",
        f"S4 POST /v1/worlds (4000 x 4000 grid + S1's 10 obstacles, {len(s4_body) / MIB:.1f} "
        f"MiB JSON): {format_seconds(s4_upload)} once; {s4_limit}",
    ]
    return HttpResult(rows, notes)


def s4_world() -> dict[str, Any]:
    """S4's world: S1's obstacles and the 4000 x 4000 grid."""
    return {"obstacles": load("S1")["obstacles"], "grids": [scenarios.s4_grid()]}


# --------------------------------------------------------------------------- engine rows


def lab_uncertainty() -> Uncertainty:
    zero3, zero2 = np.zeros((3, 3)), np.zeros((2, 2))
    return Uncertainty(np.zeros(3), zero3, LESSON_Q, zero2, np.ones(2), zero2)


def relative_rows(request: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Relative-position Gaussians of every (state, obstacle) of an analytic request,
    stacked, with the summed radii: the inputs p_disc gets inside occrisk."""
    analytic = {k: v for k, v in request.items() if k != "monte_carlo"}
    with LocalRiskClient() as local:
        result = local.risk(analytic)
    robot_radius = request["robot"]["shape"]["radius"]
    means, covs, radii = [], [], []
    for o in request["obstacles"]:
        rel = result.obstacle(o["id"]).relative
        means.append(rel.mean)
        covs.append(rel.cov)
        radii.append(np.full(rel.mean.shape[0], robot_radius + o["shape"]["radius"]))
    return np.concatenate(means), np.concatenate(covs), np.concatenate(radii)


def disc_rows() -> tuple[list[Comparison], str]:
    """p_disc per evaluation on S1's (state, obstacle) rows, beside dblquad per case."""
    s1 = load("S1")
    rows = []
    cases = {"21 states x 10 obstacles": s1, "2001 states x 10 obstacles": resized(s1, steps=2000)}
    base_mean, base_cov, base_radius = relative_rows(s1)
    picks = np.linspace(0, base_mean.shape[0] - 1, 5).astype(int)
    per_case = [
        median_seconds(
            lambda k=k: dblquad_disc(base_mean[k], base_cov[k], base_radius[k]), 1, warmup=0
        )
        for k in picks
    ]
    dblquad = statistics.median(per_case)
    # Agreement on 5 rows above 1e-6: below, dblquad's absolute tolerance (1e-14) rules
    # (the engine's accuracy tests check the tails against mpmath).
    ours_all = p_disc(base_mean, base_cov, base_radius)
    above = np.flatnonzero(ours_all > 1e-6)
    checked = above[np.linspace(0, above.size - 1, 5).astype(int)]
    exact = [dblquad_disc(base_mean[k], base_cov[k], base_radius[k]) for k in checked]
    worst = max(abs(ours_all[k] - e) / e for k, e in zip(checked, exact, strict=True))
    for label, request in cases.items():
        mean, cov, radius = relative_rows(request)
        n = mean.shape[0]
        seconds = median_seconds(lambda m=mean, c=cov, r=radius: p_disc(m, c, r), repeat=21)
        rows.append(
            Comparison(
                f"p_disc per evaluation, {label} ({n} rows)",
                seconds / n,
                dblquad,
                f"scipy dblquad per case (epsrel 1e-10), median of {len(picks)} S1 cases",
                target="<= 10 us per evaluation",
                met=seconds / n <= 10e-6,
            )
        )
    return rows, (
        f"p_disc vs dblquad on 5 S1 rows with P > 1e-6 (below, dblquad's absolute tolerance "
        f"1e-14 rules): worst relative difference {worst:.1e}"
    )


def engine_rows() -> tuple[list[Comparison], list[str]]:
    """In-process engine rows: propagation vs the lesson's loop, p_disc vs dblquad,
    vectorized rectangle collisions vs FCL."""
    model, unc = Unicycle(dt=LESSON_DT), lab_uncertainty()
    controls = np.tile(LESSON_U, (20, 1))
    ours = median_seconds(
        lambda: sample_trajectories(model, unc, controls, 10_000, np.random.default_rng(0)), 7
    )
    loop = 10 * median_seconds(lambda: lesson_loop(1_000), 3, warmup=0)
    rows = [
        Comparison(
            "MC propagation 10k x 20 (lesson lab)",
            ours,
            loop,
            "the lesson's per-particle loop, 1k of 10k particles, x10",
        )
    ]
    disc, note = disc_rows()
    rows += disc
    rows.append(rect_collision_row())
    return rows, [note]


def rect_collision_row() -> Comparison:
    """S2's geometry: the rectangle robot at 10k x 21 sampled poses against S2's 10
    rectangle obstacles, exact vectorized tests vs every pair through FCL."""
    s2 = load("S2")
    shape = s2["robot"]["shape"]
    robot_shape = rectangle(shape["length"], shape["width"])
    unc = Uncertainty(
        np.zeros(3),
        np.diag([0.05, 0.05, 0.2]),
        LESSON_Q,
        np.zeros((2, 2)),
        np.ones(2),
        np.zeros((2, 2)),
    )
    model = Unicycle(dt=LESSON_DT)
    controls = np.tile(LESSON_U, (20, 1))
    n, sub = 10_000, 500
    states, _ = sample_trajectories(model, unc, controls, n, np.random.default_rng(2))
    obstacles = []
    rng = np.random.default_rng(3)
    for o in s2["obstacles"]:
        s = o["shape"]
        centres = np.asarray(o["mean"]) + rng.standard_normal((n, 2)) @ _cholesky(o["cov"]).T
        obstacles.append((rectangle(s["length"], s["width"], s["yaw"]), centres))

    def check(collide: Callable[..., np.ndarray], k: int) -> None:
        posed = PosedRobot(robot_shape, states[:k])
        for obstacle_shape, centres in obstacles:
            collide(posed, obstacle_shape, centres[:k])

    ours = median_seconds(lambda: check(sampled_collisions, n), 5)
    base = (n / sub) * median_seconds(lambda: check(sampled_collisions_fcl, sub), 1, warmup=0)
    return Comparison(
        "collision tests, S2 rect robot vs 10 rects, 10k x 21",
        ours,
        base,
        f"every pair through FCL (occrisk's adapter), {sub} of {n // 1000}k samples, x{n // sub}",
    )


# --------------------------------------------------------------------------- memory


def memory_rows() -> list[list[str]]:
    """Peak RSS of one 100k x 100 x 10-circle request (S1's world) in a fresh process."""
    s1 = load("S1")
    request = resized(s1, samples=100_000, steps=100)
    work = estimate(request)
    default = Settings().max_work_seconds
    env = {}
    if work.seconds() > default:
        env["OCCRISK_MAX_WORK_SECONDS"] = f"{math.ceil(work.seconds() * 1.5)}"
    run = run_in_subprocess(request, env=env)
    limit = (
        f"raised to OCCRISK_MAX_WORK_SECONDS={env['OCCRISK_MAX_WORK_SECONDS']} in that process"
        if env
        else f"within the default max_work_seconds = {default:g}"
    )
    return [
        ["request", "S1 world, 100,000 samples x 100 steps x 10 circles, LocalRiskClient", "-"],
        ["cost-model estimate", f"{describe(work)}; {limit}", "-"],
        ["wall time of the call", format_seconds(run.seconds), "-"],
        ["CPU time of the call", format_seconds(run.cpu_seconds), "-"],
        ["RSS before the call (VmRSS)", f"{run.before_mb:.0f} MB", "-"],
        [
            "peak RSS during the call (VmHWM after a reset)",
            f"{run.peak_mb:.0f} MB",
            f"<= 600 MB: {'yes' if run.peak_mb <= 600 else '**no**'}",
        ],
        ["peak - before", f"{run.added_mb:.0f} MB", "-"],
        [
            "ru_maxrss after the call",
            f"{run.maxrss_mb:.0f} MB (at least the bench's own RSS at fork: a Linux quirk)",
            "-",
        ],
    ]


# --------------------------------------------------------------------------- scaling

SCALING = {
    "samples": (5_000, 10_000, 20_000),
    "steps": (20, 40, 80),
    "obstacles": (5, 10, 20),
}


def scaling_rows() -> list[list[str]]:
    """In-process S1-like time along each axis (all configurations timed in
    alternation), with the fitted log-log exponent and the fixed part of a linear fit."""
    s1 = load("S1")
    configs = {
        (axis, v): resized(s1, **{axis: v}) for axis, values in SCALING.items() for v in values
    }
    with LocalRiskClient() as local:
        t = interleaved_medians(
            {f"{k}": (lambda r=r: local.risk(r)) for k, r in configs.items()}, rounds=7
        )
    out = []
    for axis, values in SCALING.items():
        times = [t[f"{(axis, v)}"] for v in values]
        slope = np.polyfit(np.log(values), np.log(times), 1)[0]
        fixed = np.polyfit(values, times, 1)[1]
        out.append(
            [
                axis,
                ", ".join(f"{v:,}" for v in values),
                ", ".join(format_seconds(x) for x in times),
                f"{slope:.2f}",
                "~1.0",
                f"{format_seconds(fixed)} ({100 * fixed / times[1]:.0f}% at {values[1]:,})",
            ]
        )
    return out


# --------------------------------------------------------------------------- profile

#: Components that own their time, by a fragment of the source path; anything else
#: (numpy's Python wrappers, C functions, the standard library) is charged to the
#: nearest owner up the call stack.
OWNERS = (
    ("occrisk_service/engine/", "engine"),
    ("occrisk_service/service/", "service layer"),
    ("occrisk/", "client wire models"),
    ("pydantic", "pydantic validation / serialisation"),
    ("/json/", "json encode / decode"),
)

Func = tuple[str, int, str]


def owner_label(func: Func) -> str | None:
    """The component owning a profiled function (engine functions by file and name),
    or None if its time belongs to its callers."""
    path = func[0].replace(os.sep, "/")
    for fragment, name in OWNERS:
        if fragment in path:
            if name == "engine":
                return f"engine/{path.rsplit('/', 1)[-1]}: {func[2]}"
            return name
    return None


def grouped_times(stats: pstats.Stats) -> dict[str, float]:
    """Self time per owning component (:func:`owner_label`): the time of a function that
    owns none is given to its callers in proportion to the time spent in it from each
    (cProfile's per-caller cumulative time), so a numpy kernel counts where the engine
    uses it."""
    raw: dict[Func, Any] = stats.stats  # type: ignore[attr-defined]
    totals: dict[str, float] = defaultdict(float)

    def owners(func: Func, depth: int = 0) -> list[tuple[str, float]]:
        label = owner_label(func)
        if label is not None:
            return [(label, 1.0)]
        callers = raw[func][4] if func in raw else {}
        spent = sum(edge[3] for edge in callers.values())
        if depth > 30 or spent <= 0:
            return [("other (interpreter, top level)", 1.0)]
        out = []
        for caller, edge in callers.items():
            out += [(name, s * edge[3] / spent) for name, s in owners(caller, depth + 1)]
        return out

    for func, (_, _, tottime, _, _) in raw.items():
        for name, share in owners(func):
            totals[name] += tottime * share
    return dict(totals)


def server_path(service: evaluate.RiskService, body: bytes, batch: bool) -> bytes:
    """What the server does for a request, in this thread: decode and validate the
    JSON, run the service, serialise the answer."""
    model_type = wire.BatchRequest if batch else wire.RiskRequest
    model = model_type.model_validate(json.loads(body))
    answer = service.risk_batch(model) if batch else service.risk(model)  # type: ignore[arg-type]
    return answer.model_dump_json().encode()


#: Stages of a request, by the engine files that do them.
STAGES = (
    (("streams.py",), "random streams (a generator per role, object and 256 samples)"),
    (("sampling.py", "motion.py"), "trajectory simulation and sample moments"),
    (("geometry.py", "fcl_adapter.py", "shapes.py"), "sampled collision tests"),
    (("grid.py",), "occupancy grid (analytic rule and Monte Carlo)"),
    (("disc.py", "region.py", "obstacles.py"), "analytic obstacle probabilities"),
    (("propagation.py", "gaussian.py", "_float.py"), "belief propagation, covariance checks"),
    (("risk.py", "intervals.py", "cost.py", "deadline.py"), "orchestration (risk.py), intervals"),
)
REQUEST_RESPONSE = "request and response: JSON, pydantic, conversion"


def stage_of(label: str) -> str:
    """The stage of a component from :func:`owner_label`."""
    if not label.startswith("engine/"):
        return "other" if label.startswith("other") else REQUEST_RESPONSE
    filename = label.split(":", 1)[0].removeprefix("engine/")
    for files, stage in STAGES:
        if filename in files:
            return stage
    return "engine, other"


def profile(fn: Callable[[], object], repeat: int, warmup: bool) -> tuple[float, dict[str, float]]:
    """cProfile ``repeat`` runs of ``fn`` (after one untimed run if ``warmup``).

    Returns the wall seconds per run under the profiler and the seconds per run of
    each component (:func:`grouped_times`).
    """
    if warmup:
        fn()
    profiler = cProfile.Profile()
    start = time.perf_counter()
    profiler.enable()
    for _ in range(repeat):
        fn()
    profiler.disable()
    wall = (time.perf_counter() - start) / repeat
    totals = grouped_times(pstats.Stats(profiler))
    return wall, {name: t / repeat for name, t in totals.items()}


def share_rows(times: dict[str, float], top: int) -> list[list[str]]:
    """The ``top`` largest entries with their share of the whole, and the rest."""
    whole = sum(times.values())
    ranked = sorted(times.items(), key=lambda kv: -kv[1])
    rows = [[name, f"{100 * t / whole:.1f}%", format_seconds(t)] for name, t in ranked[:top]]
    rest = sum(t for _, t in ranked[top:])
    if rest > 0:
        rows.append(["everything else", f"{100 * rest / whole:.1f}%", format_seconds(rest)])
    return rows


def profile_main() -> None:
    """Per scenario, where one request's time goes in process (``--profile``): by
    stage, then the functions that take most (numpy kernels charged to their callers)."""
    s1, s2, s3 = load("S1"), load("S2"), load("S3")
    service = evaluate.RiskService()
    s4_body = encode(s4_world())
    ref = service.put_world(wire.World.model_validate(json.loads(s4_body))).ref
    cold = evaluate.RiskService()  # an empty world store: the upload does all its work
    cases: dict[str, tuple[Callable[[], object], int, bool]] = {
        "S1 /v1/risk": (lambda: server_path(service, encode(s1), False), 10, True),
        "S2 /v1/risk": (lambda: server_path(service, encode(s2), False), 5, True),
        "S3 /v1/risk/batch (inline world)": (
            lambda: server_path(service, encode(s3), True),
            2,
            True,
        ),
        "S4 /v1/risk (world ref)": (
            lambda: server_path(service, encode(with_world_ref(s1, ref)), False),
            5,
            True,
        ),
        "S4 /v1/worlds (upload of the 16M-cell grid)": (
            lambda: cold.put_world(wire.World.model_validate(json.loads(s4_body))),
            1,
            False,
        ),
    }
    print("Command: `.venv/bin/python bench/run.py --profile` (cProfile, in process)\n")
    for name, (fn, repeat, warmup) in cases.items():
        wall, times = profile(fn, repeat, warmup)
        stages: dict[str, float] = defaultdict(float)
        for label, t in times.items():
            stages[stage_of(label)] += t
        print(f"#### {name}: {format_seconds(wall)} per request under the profiler\n")
        print_table(["stage", "share", "time per request"], share_rows(stages, 12), right=2)
        print_table(["function", "share", "time per request"], share_rows(times, 6), right=2)


# --------------------------------------------------------------------------- main


def machine() -> list[str]:
    """Facts about this machine and the software measured."""
    cpu = platform.processor() or "unknown CPU"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    import fastapi
    import pydantic

    return [
        f"cores: {os.cpu_count()} ({cpu}); {platform.system()} {platform.release()}; "
        f"load average at start {os.getloadavg()[0]:.2f}",
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"scipy {scipy.__version__}, pydantic {pydantic.__version__}, "
        f"fastapi {fastapi.__version__}, httpx {httpx.__version__}, fcl {fcl.__version__}",
    ]


def s4_body_and_limit() -> tuple[bytes, dict[str, str], str]:
    """S4's world as JSON bytes, the server environment it needs and a note saying so."""
    body = encode(s4_world())
    default = Settings().max_body_bytes
    if len(body) <= default:
        return body, {}, f"within the default OCCRISK_MAX_BODY_BYTES = {default / MIB:g} MiB"
    limit = 2 * len(body)
    note = (
        f"the bench server runs with OCCRISK_MAX_BODY_BYTES={limit} "
        f"(the default {default} is too small)"
    )
    return body, {"OCCRISK_MAX_BODY_BYTES": str(limit)}, note


def bench_main() -> None:
    started = time.perf_counter()
    print(f"Command: `{COMMAND}` (`.venv/bin/python bench/run.py`)\n")
    for fact in machine():
        print(f"- {fact}")
    print(
        "- medians of repeated runs after a warm-up, a row's work and baseline timed in "
        "alternation; ratio = occrisk / baseline; HTTP rows: one uvicorn worker on loopback\n"
    )
    s4_body, env, s4_limit = s4_body_and_limit()
    with Server(env) as server:
        http = http_rows(server, s4_body, s4_limit)
    print_comparisons("Scenarios over HTTP", http.rows)
    print_notes(http.notes)
    rows, notes = engine_rows()
    print_comparisons("Engine, in process", rows)
    print_notes(notes)
    print("### Memory (fresh process; VmRSS before, VmHWM peak, ru_maxrss)\n")
    print_table(["measurement", "value", "target"], memory_rows())
    print("### Scaling (in-process LocalRiskClient.risk, S1-like; the other axes at S1's)\n")
    print_table(
        [
            "axis",
            "values",
            "median times",
            "fitted exponent (log t vs log x)",
            "target",
            "fixed part a of t = a + b x",
        ],
        scaling_rows(),
    )
    print(f"Whole run: {time.perf_counter() - started:.0f} s")


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", action="store_true", help="profile S1..S4 instead")
    args = parser.parse_args(argv)
    if args.profile:
        profile_main()
    else:
        bench_main()


if __name__ == "__main__":
    main()
