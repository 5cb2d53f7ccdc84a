"""A small planner on top of occrisk: pick the fastest safe candidate trajectory.

It stores the world of ``lesson_lab.json`` once (``put_world``), generates
constant-command candidates (speed x turn rate), scores all of them in one batch
call against that world, and picks the fastest whose whole-trajectory collision
probability is under 1% with 95% confidence: the service's decision bound (the
one-sided exact upper 95% bound of the Monte Carlo estimate), not the point
estimate, must be below the threshold. Every candidate uses the same
random streams (common random numbers), so their differences are not sampling
noise. Run it against ``make run``'s service:

    .venv/bin/python examples/planner.py [--url http://127.0.0.1:8000]
"""

from __future__ import annotations

import argparse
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


def candidates() -> list[dict]:
    """One batch candidate per constant command (speed, turn rate)."""
    return [
        {"id": f"v={v} omega={omega}", "controls": np.tile([v, omega], (STEPS, 1))}
        for v in SPEEDS
        for omega in TURN_RATES
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default=None, help="service URL (default $OCCRISK_URL)")
    parser.add_argument("--samples", type=int, default=4000, help="Monte Carlo samples")
    args = parser.parse_args(argv)
    scenario = json.loads((HERE / "lesson_lab.json").read_text())
    world = {"obstacles": scenario["obstacles"], "grids": scenario["grids"]}
    fan = candidates()
    rows = []
    try:
        with RiskClient(base_url=args.url, timeout=120) as client:
            ref = client.put_world(world)  # stored once, by content hash
            batch = client.risk_batch(
                {
                    "world": {"ref": ref},
                    "robot": scenario["robot"],
                    "candidates": fan,
                    "monte_carlo": {"samples": args.samples, "seed": 1},
                    "detail": "summary",
                }
            )
    except OccriskError as exc:
        print(f"planner: {exc}", file=sys.stderr)
        return 2
    for candidate, result in zip(fan, batch, strict=True):
        v, omega = candidate["controls"][0]
        p = result.trajectory.p_collision
        assert p.monte_carlo is not None
        rows.append((v, omega, p.monte_carlo, p.decision_bound()[0], p.upper_bound))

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
