"""Estimators beyond plain sampling, at equal wall time: interval half-widths.

Run with ``.venv/bin/python bench/bench_estimators.py`` (about a minute per section).
Each section prints a table: estimator, samples, seconds (median of the rounds),
the 95% half-width at the state of interest and for the trajectory, and the ratio of
plain sampling's half-width AT EQUAL WALL TIME to the estimator's
(``hw_plain * sqrt(t_plain / t_estimator) / hw_estimator``: plain's half-width falls as
1 / sqrt(samples), its time grows as samples). Plain sampling is the Monte Carlo of
record (:func:`risk.assess` with ``monte_carlo``; Wilson intervals); its time includes
the analytic part of ``assess`` (under 5% here). Runs alternate between estimators,
one call of each per round, because this 2-core VM's speed drifts; half-widths are
averaged over the rounds (a round uses its own seed).

Sections: ``conditional_qmc`` (engine/conditional_qmc.py): a unicycle (105 noise
dimensions) past a static Gaussian circle, per-state peak ~1e-3, once with the robot's
default uncertainty and once well localized (5x smaller standard deviations) past a
more uncertain obstacle. ``importance`` (engine/importance.py): a point robot past a
Gaussian circle at per-state ~1e-3 and ~1e-6 (exact analytic value), conditional_qmc's
unicycle scene, and a turning unicycle (circle or rectangle footprint) past a circle and
a square at ~1e-3 and ~1e-6; relative half-widths, plain's from its binomial standard
error at the importance estimate. ``--sections`` picks some.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from occrisk_service.engine.conditional_qmc import conditional_qmc
from occrisk_service.engine.importance import importance
from occrisk_service.engine.motion import PointModel, Unicycle
from occrisk_service.engine.obstacles import Obstacle
from occrisk_service.engine.propagation import Uncertainty
from occrisk_service.engine.risk import MonteCarloOptions, Robot, World, assess
from occrisk_service.engine.shapes import Circle, Shape, rectangle

ROUNDS = 3


def unicycle_scene(localized: bool = False) -> tuple[Robot, np.ndarray, World]:
    """A unicycle (initial, parameter, control and process noise: 105 normals per
    trajectory) passing a static Gaussian circle; per-state probability peaks near 1e-3.
    ``localized``: a robot whose own uncertainty is 5x smaller (in standard deviation)
    than the default one's, passing a more uncertain obstacle."""
    model = Unicycle(dt=0.1)
    k = 0.04 if localized else 1.0
    unc = Uncertainty(
        mean0=np.zeros(3),
        cov0=k * np.diag([0.01, 0.01, 0.002]),
        process_noise=k * np.diag([1e-4, 1e-4, 1e-4]),
        control_noise=k * np.diag([0.01, 0.005]),
        parameter_mean=np.ones(2),
        parameter_cov=k * np.diag([0.002, 0.0]),
    )
    controls = np.tile([1.0, 0.0], (20, 1))
    centre, cov = (np.array([1.0, 1.21]), np.diag([0.06, 0.06])) if localized else (
        np.array([1.0, 1.17]), np.diag([0.04, 0.04])
    )  # fmt: skip
    obstacle = Obstacle("a", Circle(0.3), centre, cov)
    return Robot(model, unc, Circle(0.2)), controls, World((obstacle,))


def _half(ci: np.ndarray) -> np.ndarray:
    return (ci[..., 1] - ci[..., 0]) / 2


def _compare(title: str, robot: Robot, controls: np.ndarray, world: World) -> None:
    """Plain sampling (200,000 trajectories) against conditional_qmc (4,096 and 16,384)."""
    plain_n, sizes = 200_000, (4096, 16384)
    report = assess(robot, controls, world)
    analytic = report.obstacles[0].p_collision.analytic
    t_star = int(np.argmax(analytic))  # the state of interest: the analytic peak
    times: dict[str, list[float]] = {}
    hws: dict[str, list[tuple[float, float]]] = {}
    values: dict[str, list[float]] = {}

    def keep(key: str, seconds: float, value: float, half_t: float, half_traj: float) -> None:
        times.setdefault(key, []).append(seconds)
        values.setdefault(key, []).append(value)
        hws.setdefault(key, []).append((half_t, half_traj))

    for rnd in range(ROUNDS):
        start = time.perf_counter()
        options = MonteCarloOptions(samples=plain_n, seed=100 + rnd)
        plain = assess(robot, controls, world, monte_carlo=options)
        seconds = time.perf_counter() - start
        series, traj = plain.obstacles[0].p_collision, plain.trajectory
        assert series.monte_carlo is not None and series.monte_carlo_ci95 is not None
        assert traj.monte_carlo_ci95 is not None
        lo, hi = traj.monte_carlo_ci95
        half_t = float(_half(series.monte_carlo_ci95)[t_star])
        keep("plain", seconds, float(series.monte_carlo[t_star]), half_t, (hi - lo) / 2)
        for n in sizes:
            start = time.perf_counter()
            res = conditional_qmc(
                robot.model,
                robot.uncertainty,
                robot.shape,
                controls,
                world.obstacles,
                [],
                samples=n,
                seed=200 + rnd,
            )
            seconds = time.perf_counter() - start
            est = res.obstacles[0]
            half_t, half_traj = float(_half(est.ci95)[t_star]), float(_half(res.trajectory.ci95))
            keep(f"conditional_qmc/{n}", seconds, float(est.value[t_star]), half_t, half_traj)
    print(f"## conditional_qmc: {title}, state t={t_star} "
          f"(analytic {analytic[t_star]:.3g}, linearized), {ROUNDS} rounds")  # fmt: skip
    print()
    print(
        "| estimator | samples | seconds | P(t) | half-width t | half-width traj | "
        "ratio t at equal time | ratio traj at equal time |"
    )
    print("|" + "---|" * 8)
    t_plain = statistics.median(times["plain"])
    hw_plain = np.mean(hws["plain"], axis=0)
    for key, runs in times.items():
        seconds = statistics.median(runs)
        hw = np.mean(hws[key], axis=0)
        ratio = hw_plain * np.sqrt(t_plain / seconds) / hw
        samples = plain_n if key == "plain" else int(key.split("/")[1])
        print(
            f"| {key.split('/')[0]} | {samples} | {seconds:.3f} | {np.mean(values[key]):.4g} | "
            f"{hw[0]:.3g} | {hw[1]:.3g} | {ratio[0]:.1f} | {ratio[1]:.1f} |"
        )
    print()


def conditional_qmc_section() -> None:
    _compare("unicycle past a Gaussian circle", *unicycle_scene())
    _compare("well-localized unicycle past a Gaussian circle", *unicycle_scene(localized=True))


# --- importance (engine/importance.py) ---------------------------------------------


def point_pass_scene(offset: float) -> tuple[Robot, np.ndarray, World]:
    """A point robot (radius 0.3, initial and control noise) driving along x at 1 m/s
    past a static Gaussian circle (radius 0.5) at (1, ``offset``): the exact per-state
    probability is the disc integral of the relative Gaussian (linear model)."""
    model = PointModel(dt=0.1)
    unc = Uncertainty(
        mean0=np.zeros(2),
        cov0=np.array([[0.02, 0.005], [0.005, 0.01]]),
        process_noise=np.zeros((2, 2)),
        control_noise=0.04 * np.eye(2),
        parameter_mean=np.zeros(0),
        parameter_cov=np.zeros((0, 0)),
    )
    obstacle = Obstacle(
        "o", Circle(0.5), np.array([1.0, offset]), np.array([[0.01, -0.002], [-0.002, 0.015]])
    )
    return Robot(model, unc, Circle(0.3)), np.tile([1.0, 0.0], (20, 1)), World((obstacle,))


def unicycle_two_scene(shift: float, shape: Shape) -> tuple[Robot, np.ndarray, World]:
    """A turning unicycle (105 normals) past a Gaussian circle and a Gaussian square,
    ``shift`` m further away than at the ~1e-3 level; robot ``shape``."""
    unc = Uncertainty(
        mean0=np.zeros(3),
        cov0=np.diag([0.01, 0.01, 0.003]),
        process_noise=np.diag([1e-4, 1e-4, 1e-3]),
        control_noise=np.diag([0.01, 0.01]),
        parameter_mean=np.ones(2),
        parameter_cov=np.diag([0.01, 0.0]),
    )
    controls = np.column_stack([np.ones(20), np.full(20, 0.2)])
    obstacles = (
        Obstacle("a", Circle(0.3), np.array([1.2, 1.5 + shift]), 0.01 * np.eye(2)),
        Obstacle("b", rectangle(0.4, 0.4, 0.3), np.array([1.8, 1.7 + shift]), 0.02 * np.eye(2)),
    )
    return Robot(Unicycle(dt=0.1), unc, shape), controls, World(obstacles)


def _importance_compare(title: str, robot: Robot, controls: np.ndarray, world: World) -> None:
    """Plain sampling (100,000 trajectories) against importance (10,000 and 100,000).

    Half-widths are relative (half-width / value). Plain's is its binomial one at the
    importance estimate p, 1.96 sqrt((1 - p) / (p n)) (at 1e-6 a plain run sees no hit
    at all, and its Wilson interval's width says nothing about p).
    """
    plain_n, sizes = 100_000, (10_000, 100_000)
    obstacles = list(world.obstacles)
    report = assess(robot, controls, world)
    analytic = np.array([o.p_collision.analytic for o in report.obstacles])
    k_star, t_star = (int(i) for i in np.unravel_index(np.argmax(analytic), analytic.shape))
    kind = report.obstacles[k_star].p_collision.analytic_kind
    times: dict[str, list[float]] = {}
    rows: dict[str, list[tuple[float, float, float, float, float]]] = {}
    for rnd in range(ROUNDS):
        start = time.perf_counter()
        options = MonteCarloOptions(samples=plain_n, seed=300 + rnd, moments=False)
        assess(robot, controls, world, monte_carlo=options)
        times.setdefault("plain", []).append(time.perf_counter() - start)
        for n in sizes:
            start = time.perf_counter()
            res = importance(
                robot.model, robot.uncertainty, robot.shape, controls, obstacles, [],
                samples=n, seed=400 + rnd,
            )  # fmt: skip
            times.setdefault(f"importance/{n}", []).append(time.perf_counter() - start)
            est, traj = res.obstacles[k_star], res.trajectory
            p_t, p_traj = float(est.value[t_star]), float(traj.value)
            rel_t = float(_half(est.ci95)[t_star]) / p_t
            rel_traj = float(_half(traj.ci95)) / p_traj
            ess = float(traj.effective_samples or 0.0)
            rows.setdefault(f"importance/{n}", []).append((p_t, rel_t, p_traj, rel_traj, ess))
    t_plain = statistics.median(times["plain"])
    print(f"## importance: {title}, obstacle {obstacles[k_star].id!r} state t={t_star} "
          f"(analytic {analytic[k_star, t_star]:.3g}, {kind}), {ROUNDS} rounds")  # fmt: skip
    print()
    print(
        "| estimator | samples | seconds | P(t) | rel. half-width t | P(traj) | "
        "rel. half-width traj | ESS | ratio t at equal time | ratio traj at equal time |"
    )
    print("|" + "---|" * 10)
    print(f"| plain | {plain_n} | {t_plain:.3f} | | | | | | 1 | 1 |")
    for key, runs in rows.items():
        seconds = statistics.median(times[key])
        p_t, rel_t, p_traj, rel_traj, ess = np.mean(runs, axis=0)
        z = 1.959963984540054
        plain_t = z * np.sqrt((1 - p_t) / (p_t * plain_n))
        plain_traj = z * np.sqrt((1 - p_traj) / (p_traj * plain_n))
        scale = np.sqrt(t_plain / seconds)
        print(
            f"| importance | {key.split('/')[1]} | {seconds:.3f} | {p_t:.3g} | {rel_t:.3g} | "
            f"{p_traj:.3g} | {rel_traj:.3g} | {ess:.0f} | {plain_t * scale / rel_t:.1f} | "
            f"{plain_traj * scale / rel_traj:.1f} |"
        )
    print()


def importance_section() -> None:
    _importance_compare("point robot past a Gaussian circle, ~1e-3", *point_pass_scene(1.25))
    _importance_compare("point robot past a Gaussian circle, ~1e-6", *point_pass_scene(1.6))
    _importance_compare("unicycle past a Gaussian circle (conditional_qmc's scene)",
                        *unicycle_scene())  # fmt: skip
    for shape, name in ((Circle(0.3), "circle"), (rectangle(0.6, 0.3), "0.6 x 0.3 rectangle")):
        for shift, level in ((0.0, "~1e-3"), (0.45, "~1e-6")):
            _importance_compare(
                f"turning unicycle ({name}) past a circle and a square, {level}",
                *unicycle_two_scene(shift, shape),
            )


SECTIONS: dict[str, Callable[[], None]] = {
    "conditional_qmc": conditional_qmc_section,
    "importance": importance_section,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sections", nargs="*", default=list(SECTIONS), choices=list(SECTIONS))
    args = parser.parse_args()
    for name in args.sections:
        SECTIONS[name]()


if __name__ == "__main__":
    main()
