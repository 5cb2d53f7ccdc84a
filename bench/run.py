"""occrisk benchmarks: each row times occrisk beside a baseline in the same run.

Run with ``make bench``. Medians of repeated runs; ratios are baseline / occrisk.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np
from scipy import integrate

from occrisk_service.engine import risk
from occrisk_service.engine.disc import p_disc
from occrisk_service.engine.geometry import PosedRobot, sampled_collisions, sampled_collisions_fcl
from occrisk_service.engine.motion import Unicycle
from occrisk_service.engine.obstacles import Obstacle
from occrisk_service.engine.propagation import Uncertainty
from occrisk_service.engine.sampling import sample_trajectories
from occrisk_service.engine.shapes import Circle, rectangle

DT = 0.1
Q = np.diag([0.01**2, 0.01**2, np.deg2rad(1.0) ** 2])
U = np.array([1.0, 0.2])


def median_seconds(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def lesson_loop(n: int) -> np.ndarray:
    """The lesson's lab, as written there: a Python loop over particles and steps."""
    rng = np.random.default_rng(42)

    def f(x, u):
        px, py, phi = x
        v, omega = u
        return np.array([px + v * np.cos(phi) * DT, py + v * np.sin(phi) * DT, phi + omega * DT])

    particles = np.zeros((n, 3))
    for _ in range(20):
        for i in range(n):
            particles[i] = f(particles[i], U) + rng.multivariate_normal(np.zeros(3), Q)
    return particles


def lab_uncertainty() -> Uncertainty:
    return Uncertainty(
        np.zeros(3), np.zeros((3, 3)), Q, np.zeros((2, 2)), np.ones(2), np.zeros((2, 2))
    )


def row(name: str, ours: float, base: float, baseline: str) -> None:
    cells = f"{ours * 1e3:>9.2f} | {base * 1e3:>10.2f} | {base / ours:>7.1f}"
    print(f"| {name:<40} | {cells} | {baseline}")


def main() -> None:
    print("| case | occrisk ms (median) | baseline ms (median) | ratio | baseline")
    print("|---|---:|---:|---:|---|")
    model, unc = Unicycle(dt=DT), lab_uncertainty()
    controls = np.tile(U, (20, 1))

    # 1. Propagation: 10,000 particles x 20 steps; the loop baseline runs 1,000 and is scaled x10.
    ours = median_seconds(
        lambda: sample_trajectories(model, unc, controls, 10_000, np.random.default_rng(0)), 7
    )
    base = 10 * median_seconds(lambda: lesson_loop(1_000), 3)
    row("MC propagation 10k x 20 (lab)", ours, base, "lesson's per-particle loop (1k, x10)")

    # 2. Gaussian-over-disc probability: 21 states (one trajectory), vs scipy dblquad.
    rng = np.random.default_rng(1)
    means = rng.normal(0, 1, (21, 2))
    g = rng.normal(0, 0.5, (21, 2, 2))
    covs = g @ np.swapaxes(g, 1, 2) + 0.01 * np.eye(2)
    radius = 0.5

    def dblquad_all() -> list[float]:
        out = []
        for m, c in zip(means, covs, strict=True):
            inv, det = np.linalg.inv(c), np.linalg.det(c)

            def pdf(y: float, x: float, m=m, inv=inv, det=det) -> float:
                d = np.array([x, y]) - m
                return float(np.exp(-0.5 * d @ inv @ d) / (2 * np.pi * np.sqrt(det)))

            out.append(
                integrate.dblquad(
                    pdf,
                    -radius,
                    radius,
                    lambda x: -np.sqrt(radius**2 - x**2),
                    lambda x: np.sqrt(radius**2 - x**2),
                    epsabs=1e-12,
                    epsrel=1e-10,
                )[0]
            )
        return out

    ours = median_seconds(lambda: p_disc(means, covs, radius), 21)
    base = median_seconds(dblquad_all, 3)
    row("p_disc, 21 states", ours, base, "scipy dblquad per state (epsrel 1e-10)")

    # 3. Monte Carlo collision checks: rectangle robot vs rectangle obstacle, exact vs all-FCL.
    unc_wide = Uncertainty(
        np.zeros(3), np.diag([0.05, 0.05, 0.2]), Q, np.zeros((2, 2)), np.ones(2), np.zeros((2, 2))
    )
    states, _ = sample_trajectories(model, unc_wide, controls, 2_000, np.random.default_rng(2))
    obstacle = Obstacle("o", rectangle(0.5, 0.3, 0.3), np.array([1.5, 0.3]), np.diag([0.01, 0.01]))
    centres = np.tile(obstacle.mean, (2_000, 1))
    robot_shape = rectangle(0.5, 0.3)
    ours = median_seconds(
        lambda: sampled_collisions(PosedRobot(robot_shape, states), obstacle.shape, centres), 5
    )
    base = median_seconds(
        lambda: sampled_collisions_fcl(PosedRobot(robot_shape, states), obstacle.shape, centres), 3
    )
    row("collisions 2k x 21, rect vs rect", ours, base, "every sample through FCL")

    # 4. Whole assessment: lab with a circle obstacle, 10,000 samples.
    robot = risk.Robot(model, unc, Circle(0.2))
    circle = Obstacle("o1", Circle(0.3), np.array([1.5, 0.4]), np.diag([0.01, 0.01]))
    ours = median_seconds(
        lambda: risk.assess(
            robot, controls, risk.World((circle,)), monte_carlo=risk.MonteCarloOptions(10_000, 42)
        ),
        5,
    )
    lab_states, _ = sample_trajectories(model, unc, controls, 10_000, np.random.default_rng(3))
    lab_centres = np.tile(circle.mean, (10_000, 1))

    def naive() -> None:
        lesson_loop(1_000)  # scaled x10 below, like row 1
        sampled_collisions_fcl(PosedRobot(robot.shape, lab_states), circle.shape, lab_centres)

    loop = 9 * median_seconds(lambda: lesson_loop(1_000), 1)
    base = loop + median_seconds(naive, 1)
    row("assess: lab + 1 obstacle, 10k samples", ours, base, "lesson loop + all pairs via FCL")


if __name__ == "__main__":
    main()
