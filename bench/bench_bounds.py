"""Trajectory bounds against the Monte Carlo value, and what the pairwise bounds cost.

Run with ``.venv/bin/python bench/bench_bounds.py`` (about a minute). For each scene it
prints the union bound, Hunter's bound (``"trajectory_bound": "hunter"``), the plain
Monte Carlo estimate of the whole trajectory with its 95% interval (100,000 samples,
one seed), the bounds' ratios to the estimate, the lower bounds (the largest single
state's, and with ``"hunter"`` the pairwise one) and the median wall time of the
analytic part alone (no sampling) with each mode, their calls alternated (this 2-core
VM's speed drifts). Scenes: the examples with grids (``lesson_lab``: two obstacles and
a map; ``corridor``: a turning rectangle between walls), ``safe_pass`` (a pass by a
Gaussian obstacle), a point robot running along a wall of certain cells and one passing
five Gaussian people in turn (linear models: their Gaussian beliefs, and so the
bounds, are exact, not linearized).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import run
from occrisk import LocalRiskClient
from occrisk_service.service.settings import Settings

EXAMPLES = Path(__file__).parents[1] / "examples"
SAMPLES = 100_000
ROUNDS = 5


def example(name: str) -> dict[str, Any]:
    return json.loads((EXAMPLES / f"{name}.json").read_text())


def wall_pass() -> dict[str, Any]:
    """A point robot 0.15 m (its radius) plus 0.15 m from a 6 m wall of certain cells,
    40 steps."""
    cells = [0] * (60 * 10)
    for j in (6, 7):
        for i in range(60):
            cells[j * 60 + i] = 100
    return {
        "robot": {
            "motion": {"model": "point", "dt": 0.1},
            "belief": {"mean": [-2.5, 0.0], "cov": [[0.004, 0.0], [0.0, 0.004]]},
            "process_noise": [[2e-4, 0.0], [0.0, 2e-4]],
            "shape": {"type": "circle", "radius": 0.15},
        },
        "controls": [[1.0, 0.0]] * 40,
        "grids": [
            {
                "id": "wall",
                "origin": [-3.0, -0.3],
                "resolution": 0.1,
                "width": 60,
                "height": 10,
                "occupancy": cells,
                "unknown_probability": 0.5,
            }
        ],
    }


SCENES = {
    "lesson_lab": lambda: example("lesson_lab"),
    "corridor": lambda: example("corridor"),
    "safe_pass": lambda: example("safe_pass"),
    "wall pass (point robot)": wall_pass,
    "slalom (point robot, 5 people)": lambda: example("slalom"),
}


def main() -> None:
    # The long Monte Carlo runs exceed the default work limit on the grid scenes.
    client = LocalRiskClient(settings=Settings(max_work_seconds=120, deadline_s=300))
    print(
        "| scene | union | Hunter | Monte Carlo (95% CI) | union / MC | Hunter / MC "
        "| largest state | lower, with Hunter | lower / MC | analytic time, union | with Hunter |"
    )
    print("|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, make in SCENES.items():
        body = make()
        bodies = {}
        for bound in ("union", "hunter"):
            b = copy.deepcopy(body)
            b["trajectory_bound"] = bound
            b.pop("monte_carlo", None)
            bodies[bound] = b
        found = {bound: client.risk(b).trajectory.p_collision for bound, b in bodies.items()}
        sampled = copy.deepcopy(bodies["union"])
        sampled["monte_carlo"] = {"samples": SAMPLES, "seed": 1}
        mc = client.risk(sampled).trajectory.p_collision
        assert mc.monte_carlo is not None and mc.monte_carlo_ci95 is not None
        seconds = run.interleaved_medians(
            {bound: (lambda b=b: client.risk(b)) for bound, b in bodies.items()}, ROUNDS
        )
        union, hunter = found["union"].upper_bound, found["hunter"].upper_bound
        single, paired = (found[b].lower_bound or 0.0 for b in ("union", "hunter"))
        lo, hi = mc.monte_carlo_ci95
        print(
            f"| {name} | {union:.3g} | {hunter:.3g} | {mc.monte_carlo:.3g} ({lo:.3g}-{hi:.3g}) "
            f"| {union / mc.monte_carlo:.2f} | {hunter / mc.monte_carlo:.2f} "
            f"| {single:.3g} | {paired:.3g} | {paired / mc.monte_carlo:.2f} "
            f"| {seconds['union'] * 1e3:.0f} ms | {seconds['hunter'] * 1e3:.0f} ms |"
        )


if __name__ == "__main__":
    main()
