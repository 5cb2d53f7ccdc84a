"""The ``occrisk`` command line.

``occrisk serve``
    Start the service with uvicorn (needs the service package installed).
``occrisk assess scenario.json``
    Send a scenario (a ``/v1/risk`` request body) to a running service, or compute
    it in process with ``--local``, and print the peak per-step and the trajectory
    collision probabilities with a verdict against ``--threshold``.

Exit status: 0 safe, 1 unsafe, 2 bad input, usage or connection error (the
reason, with the offending field's ``loc`` for invalid scenarios, on stderr).

The service is imported only by ``serve`` and ``--local``, through
:func:`importlib.import_module`: a client-only install (``pip install ./client``)
has neither it nor FastAPI, and those two commands then exit 2 saying so.
"""

from __future__ import annotations

import argparse
import asyncio
import importlib
import json
import math
import sys
import time
from collections.abc import Awaitable, Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, TextIO, TypeVar

import httpx
import numpy as np

from . import __version__
from ._base import DEFAULT_URL, URL_ENV, Retry, resolve_base_url
from .client import AsyncRiskClient
from .errors import OccriskConnectionError, OccriskError
from .local import SERVICE_MODULE, LocalRiskClient
from .results import CollisionSeries, RiskResult

__all__ = ["main"]

T = TypeVar("T")

#: Seconds a stopping server lets requests in flight finish: above the default
#: request deadline (OCCRISK_DEADLINE_S = 30 s).
GRACEFUL_SHUTDOWN_S = 35
#: The service's application factory, as uvicorn's import string.
APP_FACTORY = "occrisk_service.api.app:create_app"
#: Exit statuses.
SAFE, UNSAFE, ERROR = 0, 1, 2
SPINNER = "|/-\\"


class UsageError(Exception):
    """Bad input or usage: printed on stderr, exit status 2."""


# ----------------------------------------------------------------------------- parsing


def _probability(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text}")
    return value


def _natural(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``occrisk``."""
    parser = argparse.ArgumentParser(
        prog="occrisk",
        description="Collision risk of robot trajectories under uncertainty.",
        epilog="Exit status: 0 safe, 1 unsafe, 2 bad input, usage or connection error.",
    )
    parser.add_argument("--version", action="version", version=f"occrisk {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    serve = commands.add_parser(
        "serve", help="start the occrisk service", description="Start the service (uvicorn)."
    )
    serve.add_argument("--host", default="127.0.0.1", help="interface (default: %(default)s)")
    serve.add_argument(
        "--port", type=int, default=8000, metavar="N", help="port (default: %(default)s)"
    )
    serve.add_argument(
        "--workers", type=int, default=1, metavar="N", help="processes (default: %(default)s)"
    )
    serve.add_argument(
        "--log-level",
        default="info",
        choices=["critical", "error", "warning", "info", "debug"],
        help="uvicorn log level (default: %(default)s)",
    )
    serve.set_defaults(run=_serve)

    assess = commands.add_parser(
        "assess",
        help="print the collision risk of a scenario",
        description="Send a scenario (a /v1/risk request body) to the service, or compute "
        "it in process with --local, and print the collision risk with a verdict.",
        epilog="Exit status: 0 safe, 1 unsafe, 2 bad input, usage or connection error.",
    )
    assess.add_argument("scenario", help="scenario JSON file ('-' reads standard input)")
    where = assess.add_mutually_exclusive_group()
    where.add_argument(
        "--url", help=f"service URL (default: ${URL_ENV}, else {DEFAULT_URL})", default=None
    )
    where.add_argument(
        "--local", action="store_true", help="compute in this process, without a server"
    )
    assess.add_argument(
        "--threshold",
        type=_probability,
        default=0.01,
        metavar="P",
        help="largest acceptable trajectory collision probability (default: %(default)s)",
    )
    assess.add_argument("--json", action="store_true", help="print the response JSON instead")
    assess.add_argument(
        "--samples",
        type=_natural,
        metavar="N",
        help="Monte Carlo samples, replacing the scenario's (0: analytic only)",
    )
    assess.add_argument(
        "--seed", type=_natural, metavar="S", help="Monte Carlo seed, replacing the scenario's"
    )
    assess.add_argument(
        "--timeout",
        type=_seconds,
        default=60.0,
        metavar="SECONDS",
        help="seconds to wait for the service (default: %(default)g; at most 5 to connect)",
    )
    assess.add_argument(
        "--retries",
        type=_natural,
        default=2,
        metavar="N",
        help="retries of connection failures and 503 (default: %(default)s)",
    )
    assess.set_defaults(run=_assess)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``occrisk`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status."""
    args = build_parser().parse_args(argv)
    try:
        status: int = args.run(args)
    except (UsageError, OccriskError) as exc:
        print(f"occrisk: error: {exc}", file=sys.stderr)
        if isinstance(exc, OccriskConnectionError):
            print(
                f"occrisk: --url (or ${URL_ENV}) sets the service; --local computes without one",
                file=sys.stderr,
            )
        return ERROR
    except KeyboardInterrupt:
        print("occrisk: interrupted", file=sys.stderr)
        return 130
    return status


# -------------------------------------------------------------------------------- serve


def _import_service(module: str, command: str) -> ModuleType:
    """Import a module of the service, which a client-only install does not have."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        raise UsageError(
            f"`occrisk {command}` needs the occrisk service, which is not installed "
            f"here (no module named {exc.name!r}). This is a client-only install: "
            "install the service package (from the repository root: "
            "`pip install ./client .`), or point --url at a running service."
        ) from exc


def _serve(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be in 0..65535, got {args.port}")
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    _import_service(APP_FACTORY.split(":")[0], "serve")
    uvicorn = _import_service("uvicorn", "serve")
    try:
        uvicorn.run(
            APP_FACTORY,
            factory=True,
            host=args.host,
            port=args.port,
            workers=args.workers,
            log_level=args.log_level,
            access_log=False,  # the service logs one JSON line per request itself
            # On SIGTERM, requests in flight may finish: up to the deadline and a margin.
            timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S,
        )
    except SystemExit as exc:  # uvicorn exits 3 when it cannot start (e.g. port in use)
        if exc.code not in (0, None):
            raise UsageError(
                f"the service did not start on {args.host}:{args.port} "
                f"(uvicorn exit status {exc.code}; its log above says why)"
            ) from None
    return SAFE


# ------------------------------------------------------------------------------- assess


def load_scenario(path: str) -> dict[str, Any]:
    """The scenario JSON at ``path`` (``-``: standard input) as a dict."""
    name = "standard input" if path == "-" else path
    try:
        text = sys.stdin.read() if path == "-" else Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"cannot read the scenario {name}: {exc.strerror or exc}") from exc
    try:
        scenario = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(
            f"{name} is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from exc
    if not isinstance(scenario, dict):
        raise UsageError(
            f"{name} must hold a JSON object (a /v1/risk request body), "
            f"not a {type(scenario).__name__}"
        )
    return scenario


def apply_overrides(scenario: dict[str, Any], samples: int | None, seed: int | None) -> None:
    """Set ``monte_carlo.samples`` / ``.seed`` from the command line (samples 0: drop it)."""
    if samples == 0:
        if seed is not None:
            raise UsageError("--seed needs Monte Carlo, but --samples is 0")
        scenario.pop("monte_carlo", None)
        return
    current = scenario.get("monte_carlo")
    if samples is None and seed is None:
        return
    if current is None and samples is None:
        raise UsageError("--seed needs Monte Carlo: give --samples N or a monte_carlo block")
    if current is not None and not isinstance(current, dict):
        return  # malformed: leave it to validation, which names the field
    updated = dict(current or {})
    if samples is not None:
        updated["samples"] = samples
    if seed is not None:
        updated["seed"] = seed
    scenario["monte_carlo"] = updated


async def with_progress(
    work: Awaitable[T],
    label: str,
    stream: TextIO,
    *,
    delay: float = 0.5,
    every: float = 0.2,
    fraction: Callable[[], float | None] = lambda: None,
) -> T:
    """Await ``work``; if it takes longer than ``delay`` s and ``stream`` is a terminal,
    show ``label`` with a spinner, the completed ``fraction()`` when known (an
    in-process run reports it) and the elapsed time, updated every ``every`` s."""
    task = asyncio.ensure_future(work)
    if not stream.isatty():
        return await task
    start = time.monotonic()
    shown = False
    try:
        done, _ = await asyncio.wait({task}, timeout=delay)
        frame = 0
        while not done:
            elapsed = time.monotonic() - start
            done_part = fraction()
            share = "" if done_part is None else f" {100 * done_part:3.0f}%"
            stream.write(f"\r{label} {SPINNER[frame % len(SPINNER)]}{share} {elapsed:5.1f} s")
            stream.flush()
            shown = True
            frame += 1
            done, _ = await asyncio.wait({task}, timeout=every)
    finally:
        if not task.done():
            task.cancel()
        if shown:
            stream.write("\r\033[K")
            stream.flush()
    return task.result()


async def _compute(scenario: dict[str, Any], args: argparse.Namespace, base_url: str) -> RiskResult:
    completed: list[float] = []  # the engine reports from its worker thread
    label = "computing in process" if args.local else f"waiting for {base_url}"
    mc = scenario.get("monte_carlo")
    if isinstance(mc, dict) and "samples" in mc:
        label += f" ({mc['samples']} Monte Carlo samples)"
    if args.local:
        _import_service(SERVICE_MODULE, "assess --local")  # a usage error, not a traceback
        local = LocalRiskClient(progress=completed.append)
        work: Awaitable[RiskResult] = asyncio.to_thread(local.risk, scenario)
        return await with_progress(
            work, label, sys.stderr, fraction=lambda: completed[-1] if completed else None
        )
    client = AsyncRiskClient(
        base_url=base_url,
        timeout=httpx.Timeout(args.timeout, connect=min(args.timeout, 5.0)),
        retries=Retry(retries=args.retries),
    )
    async with client:
        return await with_progress(client.risk(scenario), label, sys.stderr)


def _assess(args: argparse.Namespace) -> int:
    try:
        base_url = resolve_base_url(args.url)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    scenario = load_scenario(args.scenario)
    apply_overrides(scenario, args.samples, args.seed)
    result = asyncio.run(_compute(scenario, args, base_url))
    if args.json:
        print(result.raw.model_dump_json(indent=2))
    else:
        source = "in process (--local)" if args.local else base_url
        print(render(result, args.threshold, scenario=args.scenario, service=source))
    return SAFE if result.is_safe(args.threshold) else UNSAFE


# -------------------------------------------------------------------------------- table


def fmt_p(p: float | None) -> str:
    """A probability: 4 decimals from 0.001 up, 3 significant digits below, "-" if none."""
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "-"
    if p == 0:
        return "0"
    return f"{p:.4f}" if p >= 1e-3 else f"{p:.2e}"


def _fmt_t(t: float) -> str:
    return f"{t:.2f} s"


def _table(rows: list[list[str]], right: set[int]) -> list[str]:
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    out = []
    for row in rows:
        cells = [
            cell.rjust(widths[i]) if i in right else cell.ljust(widths[i])
            for i, cell in enumerate(row)
        ]
        out.append("  " + "  ".join(cells).rstrip())
    return out


def _peak_row(kind: str, name: str, p: CollisionSeries, times: np.ndarray) -> list[str]:
    k = int(np.argmax(p.analytic))
    row = [name, kind, fmt_p(float(p.analytic[k])), p.analytic_kind.replace("_", " ")]
    row.append(_fmt_t(float(times[k])) if p.analytic[k] > 0 else "-")
    if p.monte_carlo is None or p.monte_carlo_ci95 is None:
        return [*row, "-", "-", "-"]
    j = int(np.argmax(p.monte_carlo))
    lo, hi = p.monte_carlo_ci95[j]
    return [
        *row,
        fmt_p(float(p.monte_carlo[j])),
        f"[{fmt_p(float(lo))}, {fmt_p(float(hi))}]",
        _fmt_t(float(times[j])) if p.monte_carlo[j] > 0 else "-",
    ]


def render(result: RiskResult, threshold: float, *, scenario: str, service: str) -> str:
    """The human-readable report of ``occrisk assess``."""
    steps = result.times.size - 1
    states = (
        f"t = 0..{steps} (dt {float(result.times[1] - result.times[0]):g} s, "
        f"horizon {float(result.times[-1]):g} s)"
        if steps
        else "t = 0 only (no controls)"
    )
    lines = [
        f"scenario  {scenario}",
        f"service   {service}",
        f"states    {states}; belief {result.belief.method}",
    ]
    mc = result.monte_carlo
    lines.append(
        "sampling  analytic only (no Monte Carlo)"
        if mc is None
        else f"sampling  {mc.samples} Monte Carlo trajectories, seed {mc.seed}, "
        f"{mc.fcl_queries} FCL queries"
    )
    lines += ["", "Peak per-step collision probability"]
    objects = [_peak_row("obstacle", o.id, o.p_collision, result.times) for o in result.obstacles]
    objects += [_peak_row("grid", g.id, g.p_collision, result.times) for g in result.grids]
    if objects:
        header = ["object", "type", "analytic", "kind", "at", "Monte Carlo", "95% interval", "at"]
        lines += _table([header, *objects], right={2, 4, 5, 7})
    else:
        lines.append("  no obstacles or grids: nothing to collide with")

    t = result.trajectory.p_collision
    lines += ["", "Trajectory collision probability (any state, any object)"]
    rows = [
        ["upper bound", fmt_p(t.upper_bound), "", "union bound of the per-step analytic terms"],
        ["lower bound", fmt_p(t.lower_bound), "", "largest single exact or lower-bound term"],
    ]
    if t.monte_carlo is not None and t.monte_carlo_ci95 is not None:
        lo, hi = t.monte_carlo_ci95
        interval = f"[{fmt_p(lo)}, {fmt_p(hi)}]"
        rows.append(["Monte Carlo", fmt_p(t.monte_carlo), interval, "estimate of record"])
        rows.append(
            ["  exact 95%", fmt_p(t.monte_carlo_upper_bound), "", "one-sided Clopper-Pearson bound"]
        )
    lines += _table(rows, right={1})

    value, source = t.decision_bound()
    safe = value < threshold
    basis = {
        "monte_carlo_upper_bound": "the Monte Carlo exact upper 95% bound",
        "upper_bound": "the analytic upper bound",
    }[source]
    relation = "is below" if safe else "is not below"
    lines += [
        "",
        f"verdict   {'SAFE' if safe else 'UNSAFE'}: {basis} {fmt_p(value)} {relation} "
        f"the threshold {threshold:g}",
    ]
    if not safe and t.monte_carlo is not None and t.monte_carlo < threshold:
        lines.append(
            f"          the estimate {fmt_p(t.monte_carlo)} is below the threshold but its "
            "95% interval is not; more samples (--samples) would narrow it"
        )
    if not safe and source == "upper_bound":
        lines.append(
            "          the union bound is conservative; --samples N adds the Monte Carlo estimate"
        )
    return "\n".join(lines)
