"""The ``occrisk`` command line.

``occrisk serve``
    Start the service with uvicorn (needs the service package installed).
``occrisk assess scenario.json``
    Send a scenario (a ``/v1/risk`` request body) to a running service, or compute
    it in process with ``--local``, and print the peak per-step and the trajectory
    collision probabilities with a verdict against ``--threshold``.
``occrisk plot scenario.json -o risk.png``
    The same evaluation drawn (:func:`occrisk.plot.plot_risk`) into a PNG, SVG or
    PDF file, by the suffix; needs matplotlib (``pip install "occrisk[plot]"``).

Exit status (:data:`SAFE` ... :data:`UNREACHABLE`): 0 safe (``plot``: written), 1
unsafe, 2 bad input or usage (the reason, with the offending field's ``loc`` for
invalid scenarios, on stderr), 3 the service could not be reached or did not answer
in time (connection refused or broken, DNS, a timeout). With ``--json`` an error is
one JSON object on standard output instead (:func:`error_object`). The response's
``warnings`` are printed to stderr as ``warning: <code>: <msg> (at <loc>)``.

The service is imported only by ``serve`` and ``--local``, through
:func:`importlib.import_module`: a client-only install (``pip install ./client``)
has neither it nor FastAPI, and those two commands then exit 2 saying so; matplotlib
likewise only by ``plot``.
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
from typing import Any, NoReturn, TextIO, TypeVar, get_args

import httpx
import numpy as np

from . import __version__
from ._base import DEFAULT_URL, URL_ENV, Retry, resolve_base_url
from .client import AsyncRiskClient
from .errors import OccriskError, StatusError, TransportError, format_loc
from .local import SERVICE_MODULE, LocalRiskClient
from .results import CollisionSeries, RiskResult
from .wire import EstimatorName, TrajectoryBound

__all__ = ["main"]

T = TypeVar("T")

#: Seconds a stopping server lets requests in flight finish: above the default
#: request deadline (OCCRISK_DEADLINE_S = 30 s).
GRACEFUL_SHUTDOWN_S = 35
#: Seconds uvicorn keeps an idle connection open (above clients' 5 s keep-alive).
KEEP_ALIVE_S = 75
#: The service's application factory, as uvicorn's import string.
APP_FACTORY = "occrisk_service.api.app:create_app"
#: Exit statuses: safe (``plot``: the file was written), unsafe, bad input or usage,
#: and the service unreachable (no answer: connection failed or broke, or timed out).
SAFE, UNSAFE, ERROR, UNREACHABLE = 0, 1, 2, 3
EXIT_STATUSES = (
    "Exit status: 0 safe, 1 unsafe, 2 bad input or usage error, "
    "3 service unreachable (connection failed or timed out)."
)
PLOT_EXIT_STATUSES = (
    "Exit status: 0 written, 2 bad input or usage error (also: matplotlib missing), "
    "3 service unreachable (connection failed or timed out)."
)
#: Sampled trajectories ``plot`` asks for and draws unless --samples says otherwise.
#: The verdict's threshold when neither --threshold nor the scenario gives one.
DEFAULT_THRESHOLD = 0.01
PLOT_SAMPLES = 30
#: File suffixes ``plot`` writes (matplotlib picks the format by the suffix).
PLOT_FORMATS = (".png", ".svg", ".pdf")
SPINNER = "|/-\\"


class UsageError(Exception):
    """Bad input or usage: printed on stderr, exit status 2.

    Parameters
    ----------
    message : str
    loc : sequence of str or int
        The argument or field it is about, e.g. ``["--samples"]``; empty if none.
    """

    def __init__(self, message: str, loc: Sequence[str | int] = ()) -> None:
        super().__init__(message)
        self.loc = list(loc)


class _ArgumentError(Exception):
    """argparse refused the command line (raised instead of exiting; see :func:`main`)."""

    def __init__(self, parser: argparse.ArgumentParser, message: str) -> None:
        super().__init__(message)
        self.parser = parser
        self.message = message


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors :func:`main` reports, as text or as JSON."""

    def error(self, message: str) -> NoReturn:
        raise _ArgumentError(self, message)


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


#: The estimator names ``--estimator`` accepts (those of ``monte_carlo.estimators``).
ESTIMATORS: tuple[str, ...] = get_args(EstimatorName)


def _add_evaluation_options(command: argparse.ArgumentParser) -> None:
    """The options ``assess`` and ``plot`` share: the scenario, where it is computed,
    the threshold, the seed and the connection's timeout and retries."""
    command.add_argument("scenario", help="scenario JSON file ('-' reads standard input)")
    where = command.add_mutually_exclusive_group()
    where.add_argument(
        "--url", help=f"service URL (default: ${URL_ENV}, else {DEFAULT_URL})", default=None
    )
    where.add_argument(
        "--local", action="store_true", help="compute in this process, without a server"
    )
    command.add_argument(
        "--threshold",
        type=_probability,
        default=None,
        metavar="P",
        help=(
            "largest acceptable trajectory collision probability (default: the scenario's "
            f"threshold, else {DEFAULT_THRESHOLD})"
        ),
    )
    command.add_argument(
        "--seed", type=_natural, metavar="S", help="Monte Carlo seed, replacing the scenario's"
    )
    command.add_argument(
        "--bound",
        choices=get_args(TrajectoryBound),
        default=None,
        help=(
            "analytic trajectory bounds: union, or hunter (a tighter upper bound near "
            "obstacles and grids and a pairwise lower bound, costs more); default: the "
            "scenario's, else union"
        ),
    )
    command.add_argument(
        "--timeout",
        type=_seconds,
        default=60.0,
        metavar="SECONDS",
        help="seconds to wait for the service (default: %(default)g; at most 5 to connect)",
    )
    command.add_argument(
        "--retries",
        type=_natural,
        default=2,
        metavar="N",
        help="retries of connection failures and 503 (default: %(default)s)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``occrisk``."""
    parser = _Parser(
        prog="occrisk",
        description="Collision risk of robot trajectories under uncertainty.",
        epilog=EXIT_STATUSES,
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
        epilog=EXIT_STATUSES,
    )
    _add_evaluation_options(assess)
    assess.add_argument(
        "--json",
        action="store_true",
        help="print the response JSON instead (and an error as one JSON object)",
    )
    assess.add_argument(
        "--samples",
        type=_natural,
        metavar="N",
        help="Monte Carlo samples, replacing the scenario's (0: analytic only)",
    )
    assess.add_argument(
        "--estimator",
        action="append",
        choices=ESTIMATORS,
        dest="estimators",
        metavar="NAME",
        help=(
            "a Monte Carlo estimator to run, repeatable, replacing the scenario's list: "
            f"{', '.join(ESTIMATORS)} (default: the scenario's, else plain)"
        ),
    )
    assess.set_defaults(run=_assess)

    plot = commands.add_parser(
        "plot",
        help="draw the scenario and its collision risk into an image",
        description="Evaluate a scenario as `assess` does and draw it: the top view (grids, "
        "obstacles with 2-sigma ellipses, the robot's mean path, footprints and 2-sigma "
        "ellipses, sampled trajectories) and the per-state collision probabilities on a "
        'log scale. Needs matplotlib: pip install "occrisk[plot]".',
        epilog=PLOT_EXIT_STATUSES,
    )
    _add_evaluation_options(plot)
    plot.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="FILE",
        help="image to write: .png, .svg or .pdf (the format follows the suffix)",
    )
    plot.add_argument(
        "--samples",
        type=_natural,
        metavar="K",
        help="sampled trajectories to draw (monte_carlo.return_samples; default "
        f"{PLOT_SAMPLES}, at most the scenario's Monte Carlo samples; 0: none)",
    )
    plot.set_defaults(run=_plot)
    return parser


def _wants_json(argv: Sequence[str]) -> bool:
    """Whether the command line asks for --json (argparse also takes an abbreviation)."""
    return any(a.startswith("--js") and "--json".startswith(a) for a in argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``occrisk`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status.

    Usage errors of the command line exit with status 2 through :class:`SystemExit`,
    as argparse does, except with ``--json``, where they are returned as the others.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    as_json = _wants_json(argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except _ArgumentError as exc:
        if not as_json:
            exc.parser.print_usage(sys.stderr)
            exc.parser.exit(ERROR, f"{exc.parser.prog}: error: {exc.message}\n")
        return report_error(UsageError(exc.message, ["argv"]), as_json=True)
    try:
        status: int = args.run(args)
    except (UsageError, OccriskError) as exc:
        return report_error(exc, as_json=getattr(args, "json", False))
    except KeyboardInterrupt:
        print("occrisk: interrupted", file=sys.stderr)
        return 130
    return status


def exit_status(exc: Exception) -> int:
    """:data:`UNREACHABLE` when no answer came (connection or timeout), else :data:`ERROR`."""
    return UNREACHABLE if isinstance(exc, TransportError) else ERROR


def _hint(exc: Exception) -> str | None:
    if isinstance(exc, TransportError):
        return f"--url (or ${URL_ENV}) sets the service; --local computes without one"
    return None


def error_object(exc: UsageError | OccriskError) -> dict[str, Any]:
    """The ``--json`` form of an error: one object, shaped like the service's error body.

    Returns
    -------
    dict
        ``error`` (the exception's class name, e.g. ``"InvalidRequestError"``,
        ``"OccriskConnectionError"``, ``"UsageError"``), ``exit_status``,
        ``status_code`` (the HTTP status, or None when there was no answer),
        ``message`` (what the text form prints), ``detail`` (a list of ``loc``,
        ``msg``, ``type``: the service's for an HTTP error, else one item), and
        ``hint`` (or None).
    """
    if isinstance(exc, StatusError) and exc.detail:
        detail = [item.model_dump() for item in exc.detail]
    else:
        loc = exc.loc if isinstance(exc, UsageError) else []
        detail = [{"loc": loc, "msg": str(exc), "type": type(exc).__name__}]
    return {
        "error": type(exc).__name__,
        "exit_status": exit_status(exc),
        "status_code": exc.status_code if isinstance(exc, StatusError) else None,
        "message": str(exc),
        "detail": detail,
        "hint": _hint(exc),
    }


def report_error(exc: UsageError | OccriskError, *, as_json: bool) -> int:
    """Print ``exc`` (as JSON on stdout with ``as_json``, else on stderr); its exit status."""
    if as_json:
        print(json.dumps(error_object(exc), indent=2))
        return exit_status(exc)
    print(f"occrisk: error: {exc}", file=sys.stderr)
    hint = _hint(exc)
    if hint:
        print(f"occrisk: {hint}", file=sys.stderr)
    return exit_status(exc)


def print_warnings(result: RiskResult, stream: TextIO) -> None:
    """The response's warnings, one line each: ``warning: <code>: <msg> (at <loc>)``."""
    for warning in result.warnings:
        at = f" (at {format_loc(warning.loc)})" if warning.loc else ""
        print(f"warning: {warning.code}: {warning.msg}{at}", file=stream)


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
        raise UsageError(f"--port must be in 0..65535, got {args.port}", ["--port"])
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}", ["--workers"])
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
            # Idle connections stay open longer than clients keep them (httpx: 5 s, the
            # same as uvicorn's default): a client never reuses one the server is closing.
            timeout_keep_alive=KEEP_ALIVE_S,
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
        raise UsageError(
            f"cannot read the scenario {name}: {exc.strerror or exc}", ["scenario"]
        ) from exc
    try:
        scenario = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(
            f"{name} is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}",
            ["scenario"],
        ) from exc
    if not isinstance(scenario, dict):
        raise UsageError(
            f"{name} must hold a JSON object (a /v1/risk request body), "
            f"not a {type(scenario).__name__}",
            ["scenario"],
        )
    return scenario


def apply_overrides(
    scenario: dict[str, Any],
    samples: int | None,
    seed: int | None,
    estimators: list[str] | None = None,
) -> None:
    """Set ``monte_carlo.samples`` / ``.seed`` / ``.estimators`` from the command line
    (samples 0: drop the Monte Carlo)."""
    needs = [name for name, value in (("--seed", seed), ("--estimator", estimators)) if value]
    if samples == 0:
        if needs:
            raise UsageError(f"{needs[0]} needs Monte Carlo, but --samples is 0", needs[:1])
        scenario.pop("monte_carlo", None)
        return
    current = scenario.get("monte_carlo")
    if samples is None and not needs:
        return
    if current is None and samples is None:
        raise UsageError(
            f"{needs[0]} needs Monte Carlo: give --samples N or a monte_carlo block", needs[:1]
        )
    if current is not None and not isinstance(current, dict):
        return  # malformed: leave it to validation, which names the field
    updated = dict(current or {})
    if samples is not None:
        updated["samples"] = samples
    if seed is not None:
        updated["seed"] = seed
    if estimators:
        updated["estimators"] = list(dict.fromkeys(estimators))
    scenario["monte_carlo"] = updated


def apply_threshold(scenario: dict[str, Any], given: float | None) -> float:
    """The threshold of the verdict: ``--threshold``, else the scenario's ``threshold``,
    else the default; the request carries it, so the service's warnings use it too."""
    if given is not None:
        scenario["threshold"] = given
        return given
    current = scenario.get("threshold", DEFAULT_THRESHOLD)
    if isinstance(current, bool) or not isinstance(current, int | float):
        return DEFAULT_THRESHOLD  # malformed: validation names the field
    return float(current)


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
        _import_service(SERVICE_MODULE, f"{args.command} --local")  # a usage error, not a traceback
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


def _service_url(args: argparse.Namespace) -> str:
    """The service's URL from --url or the environment (checked before any work)."""
    try:
        return resolve_base_url(args.url)
    except ValueError as exc:
        raise UsageError(str(exc), ["--url"]) from exc


def _evaluate(
    args: argparse.Namespace, scenario: dict[str, Any], base_url: str
) -> tuple[RiskResult, str]:
    """Compute ``scenario`` where the options say; print its warnings to stderr.

    Returns
    -------
    result : RiskResult
    source : str
        Where it was computed: the service URL, or "in process (--local)".
    """
    result = asyncio.run(_compute(scenario, args, base_url))
    print_warnings(result, sys.stderr)
    return result, "in process (--local)" if args.local else base_url


def _assess(args: argparse.Namespace) -> int:
    base_url = _service_url(args)
    scenario = load_scenario(args.scenario)
    apply_overrides(scenario, args.samples, args.seed, args.estimators)
    if args.bound is not None:
        scenario["trajectory_bound"] = args.bound
    args.threshold = apply_threshold(scenario, args.threshold)
    result, source = _evaluate(args, scenario, base_url)
    if args.json:
        print(result.raw.model_dump_json(indent=2))
    else:
        print(render(result, args.threshold, scenario=args.scenario, service=source))
    return SAFE if result.is_safe(args.threshold) else UNSAFE


# --------------------------------------------------------------------------------- plot


def ask_for_samples(scenario: dict[str, Any], count: int | None) -> None:
    """Set ``monte_carlo.return_samples`` for ``plot``: ``count``, or by default
    :data:`PLOT_SAMPLES` capped at the scenario's samples (a ``return_samples`` the
    scenario gives is kept); nothing without Monte Carlo unless ``count`` asks."""
    current = scenario.get("monte_carlo")
    if current is None:
        if count:
            raise UsageError(
                "--samples draws sampled trajectories, which need Monte Carlo: the scenario "
                "has no monte_carlo block",
                ["--samples"],
            )
        return
    if not isinstance(current, dict):
        return  # malformed: leave it to validation, which names the field
    if count is None:
        if "return_samples" in current:
            return
        total = current.get("samples")
        count = min(PLOT_SAMPLES, total) if isinstance(total, int) and total > 0 else PLOT_SAMPLES
    scenario["monte_carlo"] = {**current, "return_samples": count}


def _import_plot() -> ModuleType:
    """:mod:`occrisk.plot`, or a usage error naming the extra when matplotlib is missing."""
    try:
        return importlib.import_module("occrisk.plot")
    except ImportError as exc:
        raise UsageError(
            "`occrisk plot` needs matplotlib, which is not installed here: "
            f'pip install "occrisk[plot]" ({exc})'
        ) from exc


def _plot(args: argparse.Namespace) -> int:
    output = Path(args.output)
    if output.suffix.lower() not in PLOT_FORMATS:
        raise UsageError(
            f"--output must end in {', '.join(PLOT_FORMATS)} (the image format), "
            f"got {output.name!r}",
            ["--output"],
        )
    plot = _import_plot()  # before computing: a missing extra should not cost a run
    base_url = _service_url(args)
    scenario = load_scenario(args.scenario)
    apply_overrides(scenario, None, args.seed)
    if args.bound is not None:
        scenario["trajectory_bound"] = args.bound
    ask_for_samples(scenario, args.samples)
    args.threshold = apply_threshold(scenario, args.threshold)
    result, source = _evaluate(args, scenario, base_url)
    figure = plot.plot_risk(scenario, result, threshold=args.threshold)
    try:
        figure.savefig(output, dpi=150)
    except OSError as exc:
        raise UsageError(f"cannot write {output}: {exc.strerror or exc}", ["--output"]) from exc
    verdict = "safe" if result.is_safe(args.threshold) else "unsafe"
    print(f"wrote {output} ({verdict} at threshold {args.threshold:g}; computed {source})")
    return SAFE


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


def _headline(method: str) -> str:
    """A method string's first clause (what the number is, without its assumptions)."""
    return method.split(":")[0].split(";")[0]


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
        ["upper bound", fmt_p(t.upper_bound), "", _headline(t.upper_bound_method)],
        ["lower bound", fmt_p(t.lower_bound), "", _headline(t.lower_bound_method)],
    ]
    if t.monte_carlo is not None and t.monte_carlo_ci95 is not None:
        lo, hi = t.monte_carlo_ci95
        interval = f"[{fmt_p(lo)}, {fmt_p(hi)}]"
        rows.append(["Monte Carlo", fmt_p(t.monte_carlo), interval, "estimate of record"])
        rows.append(
            ["  exact 95%", fmt_p(t.monte_carlo_upper_bound), "", "one-sided Clopper-Pearson bound"]
        )
    for e in t.estimates:
        lo, hi = (float(v) for v in e.ci95)
        note = f"{e.samples} samples" + (
            "" if e.effective_samples is None else f", effective {e.effective_samples:.0f}"
        )
        rows.append([e.name, fmt_p(float(e.value)), f"[{fmt_p(lo)}, {fmt_p(hi)}]", note])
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
            "          the analytic bound is conservative; --samples N adds the Monte Carlo "
            "estimate (and --bound hunter tightens the bound near obstacles and grids)"
        )
    return "\n".join(lines)
