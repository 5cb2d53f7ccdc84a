"""Load test of a real ``occrisk serve`` (uvicorn) on loopback, above its admission limit.

Run by ``.ci/load-test`` after ``make test`` (not part of the pytest suite):

    .venv/bin/python tests/load/run_load.py [--rounds 3] [--round-seconds 10] [--clients 4]

It starts ``python -m occrisk serve`` on a free 127.0.0.1 port with
``OCCRISK_MAX_CONCURRENT=2`` and ``OCCRISK_MAX_QUEUE=2``, then runs rounds of closed-loop
clients, ``--clients`` of each kind (12 by default, three times what the service admits):

- ``analytic``: ``POST /v1/risk``, the lesson's lab without Monte Carlo;
- ``monte_carlo``: the same with ``--samples`` Monte Carlo trajectories (a new seed each);
- ``batch``: ``POST /v1/risk/batch``, three turn rates in the lab's world, with Monte Carlo;

and one more client that gives up on Monte Carlo requests after 0.3 s (it disconnects
while queued or computing), while ``/healthz`` is polled every 0.1 s. It checks that

- every answer is a 200, or a documented 503 (``overloaded`` with ``Retry-After``, or
  ``deadline_exceeded``) with the one error body; no other status, no broken connection;
- every kind got 200s in every round, and the service shed load (503 ``overloaded``);
- ``/healthz`` answered 200 within 1 s every time, throughout;
- after each round nothing is left in flight or queued (``/metrics``), and a new request
  is admitted at once;
- the server's RSS is flat: after the last round at most 1.2 x after the first + 50 MB;
- the server logged no traceback, and stops within 15 s on SIGTERM.

It prints a table per round (p50/p99 latency per kind, RSS before and after) and exits
non-zero when a check failed. Only loopback is used; every loop is bounded in count and
time, and a watchdog stops the run whatever happens.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[2]
HOST = "127.0.0.1"
#: Statuses a compute route may answer under load; the 503 types that go with them.
SERVICE_UNAVAILABLE = {"overloaded", "deadline_exceeded"}
HEALTH_LIMIT_S = 1.0
HEALTH_PERIOD_S = 0.1
#: Most requests one round may send, whatever the timing.
MAX_REQUESTS_PER_ROUND = 5000
#: Backoff after a 503 overloaded: short, so that the load stays above the limit.
BACKOFF_S = (0.02, 0.2)
MB = 1024 * 1024
#: Seconds after which the abandoning client disconnects.
ABANDON_S = 0.3
#: Seconds a round's leftovers may take to finish (the service's deadline_s is 30).
DRAIN_S = 35.0


# ---------------------------------------------------------------------------- requests


def lab() -> dict[str, Any]:
    body: dict[str, Any] = json.loads((ROOT / "examples" / "lesson_lab.json").read_text())
    return body


def analytic_body(_: int, samples: int) -> dict[str, Any]:
    body = lab()
    body.pop("monte_carlo", None)
    return body


def monte_carlo_body(k: int, samples: int) -> dict[str, Any]:
    body = lab()
    body["monte_carlo"] = {"samples": samples, "seed": k}
    return body


def batch_body(k: int, samples: int) -> dict[str, Any]:
    body = lab()
    steps = len(body["controls"])
    return {
        "world": {"obstacles": body["obstacles"], "grids": body["grids"]},
        "robot": body["robot"],
        "candidates": [
            {"id": f"omega={w}", "controls": [[1.0, w]] * steps} for w in (-0.3, 0.0, 0.2)
        ],
        "sensors": body["sensors"],
        "monte_carlo": {"samples": max(1, samples // 3), "seed": k},
        "detail": "summary",
    }


KINDS = {
    "analytic": ("/v1/risk", analytic_body),
    "monte_carlo": ("/v1/risk", monte_carlo_body),
    "batch": ("/v1/risk/batch", batch_body),
}


# ---------------------------------------------------------------------------- records


@dataclass
class KindStats:
    sent: int = 0
    ok: int = 0
    overloaded: int = 0
    deadline: int = 0
    latencies: list[float] = field(default_factory=list)  # of the 200s, seconds


@dataclass
class Round:
    number: int
    kinds: dict[str, KindStats] = field(default_factory=lambda: {k: KindStats() for k in KINDS})
    health: list[float] = field(default_factory=list)
    abandoned: int = 0
    rss_before: int = 0
    rss_after: int = 0
    seconds: float = 0.0


class Checks:
    """Named checks: each failure is remembered with its reason, the first few printed."""

    def __init__(self) -> None:
        self.passed: list[str] = []
        self.failures: dict[str, list[str]] = {}

    def fail(self, name: str, reason: str) -> None:
        reasons = self.failures.setdefault(name, [])
        if len(reasons) < 5:
            reasons.append(reason)
        elif len(reasons) == 5:
            reasons.append("... (more)")

    def ok(self, name: str) -> None:
        if name not in self.failures and name not in self.passed:
            self.passed.append(name)

    def expect(self, name: str, condition: bool, reason: str) -> None:
        if condition:
            self.ok(name)
        else:
            self.fail(name, reason)


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile (``q`` in 0..100); NaN for no values."""
    if not values:
        return float("nan")
    ordered = sorted(values)
    rank = max(1, min(len(ordered), round(q / 100 * len(ordered) + 0.5)))
    return ordered[rank - 1]


def rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for pid {pid}")


# ---------------------------------------------------------------------------- the server


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def start_server(port: int, log: Path) -> subprocess.Popen[bytes]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("OCCRISK_")}
    env.update(OCCRISK_MAX_CONCURRENT="2", OCCRISK_MAX_QUEUE="2")
    command = [sys.executable, "-m", "occrisk", "serve", "--host", HOST, "--port", str(port)]
    with log.open("wb") as out:
        return subprocess.Popen(command, env=env, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)


def wait_until_up(base: str, server: subprocess.Popen[bytes], timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    with httpx.Client(base_url=base, timeout=2.0, trust_env=False) as client:
        while time.monotonic() < end:
            if server.poll() is not None:
                raise RuntimeError(f"the server exited with status {server.returncode}")
            try:
                if client.get("/healthz").status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.2)
    raise RuntimeError(f"the server did not answer /healthz within {timeout_s:g} s")


def stop_server(server: subprocess.Popen[bytes], timeout_s: float) -> tuple[int | None, float]:
    """SIGTERM, then wait; SIGKILL if it does not stop. Its exit status and seconds."""
    start = time.monotonic()
    if server.poll() is None:
        server.send_signal(signal.SIGTERM)
        try:
            server.wait(timeout_s)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(10)
            return None, time.monotonic() - start
    return server.returncode, time.monotonic() - start


# ---------------------------------------------------------------------------- the load


def check_answer(
    checks: Checks, kind: str, response: httpx.Response, stats: KindStats, seconds: float
) -> str | None:
    """Record one answer; its 503 type, if any."""
    status = response.status_code
    if status == 200:
        stats.ok += 1
        stats.latencies.append(seconds)
        return None
    where = f"{kind}: {status} {response.text[:300]!r}"
    if status != 503:
        checks.fail("only 200 or a documented 503", where)
        return None
    try:
        items = response.json()["detail"]
        kinds = {item["type"] for item in items}
        assert all(set(item) == {"loc", "msg", "type"} for item in items)
    except (ValueError, KeyError, TypeError, AssertionError):
        checks.fail("503 has the error body", where)
        return None
    if not kinds <= SERVICE_UNAVAILABLE or len(kinds) != 1:
        checks.fail("only 200 or a documented 503", where)
        return None
    kind_503 = kinds.pop()
    if kind_503 == "overloaded":
        stats.overloaded += 1
        checks.expect(
            "overloaded 503 has Retry-After", "retry-after" in response.headers, f"{where}"
        )
    else:
        stats.deadline += 1
    return kind_503


async def client_loop(
    checks: Checks,
    client: httpx.AsyncClient,
    kind: str,
    worker: int,
    stats: KindStats,
    end: float,
    budget: list[int],
    samples: int,
) -> None:
    path, make = KINDS[kind]
    rng = random.Random(f"{kind}-{worker}")
    k = 0
    while time.monotonic() < end and budget[0] > 0:
        budget[0] -= 1
        k += 1
        body = make(worker * 100_000 + k, samples)
        start = time.monotonic()
        try:
            response = await client.post(path, json=body)
        except httpx.HTTPError as exc:
            checks.fail("no broken connection", f"{kind}: {type(exc).__name__}: {exc}")
            await asyncio.sleep(0.1)
            continue
        finally:
            stats.sent += 1
        if check_answer(checks, kind, response, stats, time.monotonic() - start) == "overloaded":
            await asyncio.sleep(rng.uniform(*BACKOFF_S))


async def health_loop(
    checks: Checks, base: str, stop: asyncio.Event, latencies: list[float]
) -> None:
    """Poll /healthz on a connection of its own, until ``stop``."""
    async with httpx.AsyncClient(base_url=base, timeout=10.0, trust_env=False) as client:
        while not stop.is_set():
            start = time.monotonic()
            try:
                response = await client.get("/healthz")
            except httpx.HTTPError as exc:
                checks.fail("/healthz answers 200 within 1 s", f"{type(exc).__name__}: {exc}")
            else:
                seconds = time.monotonic() - start
                latencies.append(seconds)
                checks.expect(
                    "/healthz answers 200 within 1 s",
                    response.status_code == 200 and seconds < HEALTH_LIMIT_S,
                    f"status {response.status_code} after {seconds * 1000:.0f} ms",
                )
            try:
                await asyncio.wait_for(stop.wait(), HEALTH_PERIOD_S)
            except TimeoutError:
                pass


async def abandoning_loop(
    client: httpx.AsyncClient, end: float, budget: list[int], samples: int, record: Round
) -> None:
    """One client that gives up on Monte Carlo requests after ABANDON_S (it disconnects,
    queued or computing): the service must not count them as admitted forever."""
    k = 0
    while time.monotonic() < end and budget[0] > 0:
        budget[0] -= 1
        k += 1
        try:
            await client.post("/v1/risk", json=monte_carlo_body(k, samples), timeout=ABANDON_S)
        except httpx.TimeoutException:
            record.abandoned += 1
        except httpx.HTTPError:
            pass  # the loops of record check the connections; this one only leaves
        await asyncio.sleep(0.5)


async def drained(client: httpx.AsyncClient, timeout_s: float) -> dict[str, float]:
    """Wait until nothing is in flight or queued; what is left after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while True:
        metrics = (await client.get("/metrics")).text
        left = {n: gauge(metrics, n) for n in ("occrisk_in_flight", "occrisk_queued")}
        left = {n: v for n, v in left.items() if v}
        if not left or time.monotonic() > end:
            return left
        await asyncio.sleep(0.2)


def gauge(metrics: str, name: str) -> float:
    for line in metrics.splitlines():
        if line.startswith(name + " "):
            return float(line.split()[1])
    raise KeyError(name)


async def run_round(
    checks: Checks, base: str, pid: int, number: int, args: argparse.Namespace
) -> Round:
    record = Round(number)
    record.rss_before = rss_bytes(pid)
    limits = httpx.Limits(max_connections=4 * args.clients * len(KINDS))
    timeout = httpx.Timeout(args.request_timeout)
    stop = asyncio.Event()
    started = time.monotonic()
    health = asyncio.create_task(health_loop(checks, base, stop, record.health))
    async with httpx.AsyncClient(
        base_url=base, timeout=timeout, limits=limits, trust_env=False
    ) as client:
        end = time.monotonic() + args.round_seconds
        budget = [MAX_REQUESTS_PER_ROUND]
        workers = [
            client_loop(checks, client, kind, w, record.kinds[kind], end, budget, args.samples)
            for kind in KINDS
            for w in range(args.clients)
        ]
        workers.append(abandoning_loop(client, end, budget, args.samples, record))
        await asyncio.gather(*workers)
        # Drained: nothing may be left computing or queued (the abandoned requests may
        # still compute for a while, up to the deadline), and a new request is admitted.
        left = await drained(client, DRAIN_S)
        checks.expect(
            "nothing in flight or queued after a round",
            not left,
            f"round {number}: after {DRAIN_S:g} s still {left}",
        )
        after = await client.post("/v1/risk", json=analytic_body(0, 0))
        checks.expect(
            "a request is admitted after a round",
            after.status_code == 200,
            f"round {number}: {after.status_code} {after.text[:200]!r}",
        )
    stop.set()
    await health
    record.seconds = time.monotonic() - started
    record.rss_after = rss_bytes(pid)
    for kind, stats in record.kinds.items():
        checks.expect(
            "every kind answered 200 in every round",
            stats.ok > 0,
            f"round {number}: {kind} got no 200 in {stats.sent} requests",
        )
    return record


# ---------------------------------------------------------------------------- the report


def print_report(rounds: list[Round]) -> None:
    print()
    head = (
        f"{'round':>5}  {'kind':<12}{'sent':>6}{'200':>6}{'503 busy':>10}{'503 late':>10}"
        f"{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}"
    )
    print(head)
    print("-" * len(head))
    for r in rounds:
        for kind, s in r.kinds.items():
            p50, p99 = percentile(s.latencies, 50), percentile(s.latencies, 99)
            top = max(s.latencies, default=float("nan"))
            print(
                f"{r.number:>5}  {kind:<12}{s.sent:>6}{s.ok:>6}{s.overloaded:>10}{s.deadline:>10}"
                f"{p50 * 1000:>9.0f}{p99 * 1000:>9.0f}{top * 1000:>9.0f}"
            )
    print()
    head = (
        f"{'round':>5}{'seconds':>9}{'req/s':>8}{'RSS before MB':>15}{'RSS after MB':>14}"
        f"{'healthz n':>11}{'p99 ms':>8}{'max ms':>8}{'abandoned':>11}"
    )
    print(head)
    print("-" * len(head))
    for r in rounds:
        sent = sum(s.sent for s in r.kinds.values())
        print(
            f"{r.number:>5}{r.seconds:>9.1f}{sent / r.seconds:>8.1f}{r.rss_before / MB:>15.1f}"
            f"{r.rss_after / MB:>14.1f}{len(r.health):>11}"
            f"{percentile(r.health, 99) * 1000:>8.0f}{max(r.health, default=0) * 1000:>8.0f}"
            f"{r.abandoned:>11}"
        )
    print()


async def load(checks: Checks, base: str, pid: int, args: argparse.Namespace) -> list[Round]:
    rounds = []
    for number in range(1, args.rounds + 1):
        rounds.append(await run_round(checks, base, pid, number, args))
    return rounds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--round-seconds", type=float, default=10.0)
    parser.add_argument("--clients", type=int, default=4, help="concurrent clients per kind")
    parser.add_argument("--samples", type=int, default=3000, help="Monte Carlo samples")
    parser.add_argument("--request-timeout", type=float, default=60.0)
    parser.add_argument("--watchdog", type=float, default=300.0, help="hard stop (s)")
    args = parser.parse_args(argv)
    if args.rounds < 2:
        parser.error("--rounds must be at least 2 (RSS is compared across rounds)")

    checks = Checks()
    started = time.monotonic()
    logdir = Path(tempfile.mkdtemp(prefix="occrisk-load-"))
    log = logdir / "server.log"
    port = free_port()
    base = f"http://{HOST}:{port}"
    server = start_server(port, log)
    rounds: list[Round] = []
    try:
        wait_until_up(base, server)
        print(
            f"server pid {server.pid} on {base}: max_concurrent 2, max_queue 2; "
            f"log {log} (kept on failure)"
        )
        print(
            f"{args.rounds} rounds of {args.round_seconds:g} s, {args.clients} clients per kind "
            f"({args.clients * len(KINDS)} concurrent), Monte Carlo {args.samples} samples"
        )
        rounds = asyncio.run(asyncio.wait_for(load(checks, base, server.pid, args), args.watchdog))
    except TimeoutError:
        checks.fail("the run ends in time", f"watchdog: over {args.watchdog:g} s")
    except Exception as exc:  # the report still runs, and the server is stopped
        checks.fail("the run completes", f"{type(exc).__name__}: {exc}")
    finally:
        status, seconds = stop_server(server, timeout_s=15.0)
    text = log.read_text(errors="replace")
    checks.expect(
        "the server stops gracefully within 15 s on SIGTERM",
        status is not None and "Finished server process" in text,
        f"status {status} after {seconds:.1f} s",
    )

    if rounds:
        print_report(rounds)
        busy = sum(s.overloaded for r in rounds for s in r.kinds.values())
        checks.expect(
            "the service sheds load above its limit (503 overloaded)",
            busy > 0,
            "no 503 overloaded at 12 concurrent clients against 2 + 2 admitted",
        )
        first, last = rounds[0].rss_after, rounds[-1].rss_after
        allowed = 1.2 * first + 50 * MB
        checks.expect(
            "RSS flat across rounds",
            last <= allowed,
            f"after round {rounds[-1].number}: {last / MB:.1f} MB > 1.2 x {first / MB:.1f} MB "
            f"+ 50 MB = {allowed / MB:.1f} MB",
        )
        print(
            f"RSS after round 1 {first / MB:.1f} MB, after round {rounds[-1].number} "
            f"{last / MB:.1f} MB (allowed {allowed / MB:.1f} MB)"
        )
    checks.expect(
        "the server logged no traceback",
        "Traceback" not in text and "unhandled error" not in text,
        "see " + str(log),
    )
    total = time.monotonic() - started
    how = "gracefully" if "Finished server process" in text else "NOT gracefully"
    print(
        f"server stopped {how} on SIGTERM in {seconds:.1f} s (exit status {status}: uvicorn "
        f"re-raises the signal after its shutdown); total {total:.1f} s"
    )
    for name in checks.passed:
        print(f"  ok    {name}")
    for name, reasons in checks.failures.items():
        print(f"  FAIL  {name}")
        for reason in reasons:
            print(f"          {reason}")
    if checks.failures:
        tail = "\n".join(text.splitlines()[-40:])
        print(f"\nlast lines of the server log ({log}):\n{tail}")
    else:
        shutil.rmtree(logdir, ignore_errors=True)  # kept, with the log, only on failure
    print(f"load-test: {len(checks.passed)} passed, {len(checks.failures)} failed")
    return 1 if checks.failures else 0


if __name__ == "__main__":
    sys.exit(main())
