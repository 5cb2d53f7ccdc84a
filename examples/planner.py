"""A small planner on top of occrisk: pick the fastest safe candidate trajectory.

It generates constant-command candidates (speed x turn rate) for the world of
``lesson_lab.json``, asks the service for each one's collision risk, and picks the
fastest whose whole-trajectory collision probability is under 1% with 95%
confidence: the Monte Carlo upper 95% bound, not the point estimate, must be below
the threshold. Run it against ``make run``'s service:

    .venv/bin/python examples/planner.py [--url http://127.0.0.1:8000]
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np

from occrisk import OccriskError, RiskClient

HERE = Path(__file__).resolve().parent
THRESHOLD = 0.01
SPEEDS = (0.3, 0.45, 0.6, 0.9, 1.2)  # m/s
TURN_RATES = (-0.6, -0.3, 0.0, 0.2)  # rad/s
STEPS = 20


def candidates(world: dict) -> list[tuple[float, float, dict]]:
    """(speed, turn rate, /v1/risk request) for every constant command."""
    out = []
    for v in SPEEDS:
        for omega in TURN_RATES:
            request = copy.deepcopy(world)
            request["controls"] = np.tile([v, omega], (STEPS, 1))
            out.append((v, omega, request))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default=None, help="service URL (default $OCCRISK_URL)")
    parser.add_argument("--samples", type=int, default=4000, help="Monte Carlo samples")
    args = parser.parse_args(argv)
    world = json.loads((HERE / "lesson_lab.json").read_text())
    world["monte_carlo"] = {"samples": args.samples, "seed": 1}

    rows = []
    try:
        with RiskClient(base_url=args.url, timeout=120) as client:
            for v, omega, request in candidates(world):
                p = client.risk(request).trajectory.p_collision
                assert p.monte_carlo is not None and p.monte_carlo_ci95 is not None
                rows.append((v, omega, p.monte_carlo, p.monte_carlo_ci95[1], p.upper_bound))
    except OccriskError as exc:
        print(f"planner: {exc}", file=sys.stderr)
        return 2

    print(
        f"{'v m/s':>6} {'omega rad/s':>11} {'P(collision) MC':>16} {'upper 95%':>10} "
        f"{'union bound':>12}  safe"
    )
    for v, omega, p_mc, p_hi, bound in rows:
        safe = "yes" if p_hi < THRESHOLD else "no"
        print(f"{v:>6.2f} {omega:>11.2f} {p_mc:>16.4f} {p_hi:>10.4f} {bound:>12.4f}  {safe}")
    safe_rows = [r for r in rows if r[3] < THRESHOLD]
    if not safe_rows:
        print(f"\nno candidate is below {THRESHOLD:.0%} with 95% confidence")
        return 1
    v, omega, _, p_hi, _ = max(safe_rows, key=lambda r: (r[0], -abs(r[1])))
    print(
        f"\nchosen: v = {v} m/s, omega = {omega} rad/s "
        f"(P(collision) <= {p_hi:.4f} at 95% confidence)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
