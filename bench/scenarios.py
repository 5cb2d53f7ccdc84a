"""The benchmark scenarios, made from fixed seeds: ``python bench/scenarios.py`` writes
``bench/scenarios/S1.json`` .. ``S3.json`` (committed) and the big ``S4`` grid (not
committed: 16 million cells; the benchmark makes it in memory).

- S1: unicycle, 10,000 samples x 21 states x 10 circle obstacles, circle robot.
- S2: S1 with a turning rectangle robot and 10 rectangle obstacles.
- S3: a batch of 50 candidates (a fan of turn rates), 2,000 samples each, against a
  384 x 384 occupancy grid at 5 cm (a room with walls, furniture and unknown space, like
  a ROS map_server map) and 5 obstacles.
- S4: S1 with a 4,000 x 4,000 grid at 5 cm (200 m x 200 m) around the path.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent / "scenarios"
LAB_Q = [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 3.0461741978670857e-4]]


def _robot(shape: dict) -> dict:
    return {
        "motion": {"model": "unicycle", "dt": 0.1},
        "belief": {"mean": [0, 0, 0], "cov": [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3]]},
        "process_noise": LAB_Q,
        "control_noise": [[0.01, 0], [0, 0.001]],
        "shape": shape,
    }


def _obstacles(rng: np.random.Generator, count: int, shape: Any) -> list[dict]:
    out = []
    for k in range(count):
        mean = [float(rng.uniform(0.3, 2.2)), float(rng.uniform(-0.8, 1.2))]
        s = float(rng.uniform(0.05, 0.2))
        out.append(
            {
                "id": f"o{k}",
                "shape": shape(rng),
                "mean": mean,
                "cov": [[s * s, 0.3 * s * s], [0.3 * s * s, s * s]],
            }
        )
    return out


def _circle(rng: np.random.Generator) -> dict:
    return {"type": "circle", "radius": float(rng.uniform(0.1, 0.3))}


def _rectangle(rng: np.random.Generator) -> dict:
    return {
        "type": "rectangle",
        "length": float(rng.uniform(0.2, 0.6)),
        "width": float(rng.uniform(0.1, 0.4)),
        "yaw": float(rng.uniform(-np.pi, np.pi)),
    }


def s1() -> dict:
    rng = np.random.default_rng(1)
    return {
        "robot": _robot({"type": "circle", "radius": 0.2}),
        "controls": [[1.0, 0.2]] * 20,
        "obstacles": _obstacles(rng, 10, _circle),
        "monte_carlo": {"samples": 10_000, "seed": 1},
    }


def s2() -> dict:
    rng = np.random.default_rng(2)
    return {
        "robot": _robot({"type": "rectangle", "length": 0.5, "width": 0.3}),
        "controls": [[1.0, 0.2]] * 20,
        "obstacles": _obstacles(rng, 10, _rectangle),
        "monte_carlo": {"samples": 10_000, "seed": 2},
    }


def room_occupancy(width: int, height: int, seed: int) -> list[int]:
    """A ROS int8 map: walls round the edge and across the room with a door, boxes of
    furniture, sparse sensor noise and an unknown (-1) region, row-major."""
    rng = np.random.default_rng(seed)
    occ = np.zeros((height, width), dtype=np.int64)
    occ[:4, :] = occ[-4:, :] = occ[:, :4] = occ[:, -4:] = 100
    occ[:, width // 2 : width // 2 + 3] = 100
    occ[height // 2 - 20 : height // 2 + 20, width // 2 : width // 2 + 3] = 0  # a door
    for _ in range(40):
        i, j = rng.integers(10, width - 30), rng.integers(10, height - 30)
        occ[j : j + rng.integers(5, 25), i : i + rng.integers(5, 25)] = 100
    noise = rng.random((height, width)) < 0.01
    occ[noise] = rng.integers(20, 80, size=int(noise.sum()))
    occ[height - height // 5 :, : width // 4] = -1
    # Keep the robot's corridor free: a planner asks about paths through free space.
    occ[height // 2 - 30 : height // 2 + 30, 8 : width // 2 - 2] = 0
    return [int(v) for v in occ.ravel()]


def s3() -> dict:
    rng = np.random.default_rng(3)
    side, resolution = 384, 0.05
    origin = [-2.0, -side * resolution / 2]
    grid = {
        "id": "map",
        "origin": origin,
        "resolution": resolution,
        "width": side,
        "height": side,
        "occupancy": room_occupancy(side, side, 3),
        "unknown_probability": 0.5,
    }
    omegas = np.linspace(-0.6, 0.6, 50)
    return {
        "world": {"obstacles": _obstacles(rng, 5, _circle), "grids": [grid]},
        "robot": _robot({"type": "circle", "radius": 0.2}),
        "candidates": [
            {"id": f"omega={w:+.3f}", "controls": [[1.0, float(w)]] * 20} for w in omegas
        ],
        "monte_carlo": {"samples": 2_000, "seed": 3},
        "detail": "summary",
    }


def s4_grid(side: int = 4000) -> dict:
    """The S4 grid: 200 m x 200 m at 5 cm, the path at its centre (made, not stored)."""
    resolution = 0.05
    return {
        "id": "big",
        "origin": [-side * resolution / 2, -side * resolution / 2],
        "resolution": resolution,
        "width": side,
        "height": side,
        "occupancy": room_occupancy(side, side, 4),
        "unknown_probability": 0.5,
    }


def main() -> None:
    HERE.mkdir(exist_ok=True)
    for name, make in (("S1", s1), ("S2", s2), ("S3", s3)):
        (HERE / f"{name}.json").write_text(json.dumps(make(), separators=(",", ":")) + "\n")
        print(f"wrote {HERE / name}.json")


if __name__ == "__main__":
    main()
