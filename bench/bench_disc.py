"""p_disc throughput on heterogeneous batches, beside scipy dblquad in the same run.

Run with ``.venv/bin/python bench/bench_disc.py`` (a few seconds to a minute). For
N = 1, 30, 210 and 2010 random cases (seeded; mostly full-rank, in every regime from
inside the disc to 1e-250 tails, with discs far smaller than sigma, rank-one and zero
covariances) it prints the median time per evaluation of :func:`p_disc`, wall clock
and CPU time of this process (the latter is steadier when other jobs share the
machine). The baseline is ``scipy.integrate.dblquad`` (epsrel 1e-10) on a few
moderate cases, where it converges, per case, with the worst relative difference of
p_disc from it.

``--disc PATH`` times another copy of ``engine/disc.py`` instead (e.g. an older
version saved to /tmp), imported inside the package so its relative imports work.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from types import ModuleType

import numpy as np
from scipy import integrate

SIZES = (1, 30, 210, 2010)
# (batches, repeats per batch) for each size: medians over all timings.
PLAN = {1: (100, 5), 30: (30, 5), 210: (10, 5), 2010: (5, 5)}
N_DBLQUAD = 5


def load_disc(path: str | None) -> ModuleType:
    if path is None:
        from occrisk_service.engine import disc

        return disc
    name = "occrisk_service.engine._bench_disc"  # inside the package: relative imports work
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def rotated(sx: float, sy: float, theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    return rot @ np.diag([sx * sx, sy * sy]) @ rot.T


def random_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """One (mean, cov, radius): a mix of the regimes p_disc distinguishes."""
    radius = float(10 ** rng.uniform(-1, 1))
    theta, phi = rng.uniform(0, math.pi), rng.uniform(0, 2 * math.pi)
    u = np.array([math.cos(phi), math.sin(phi)])
    kind = rng.choice(["general", "small", "rank1", "zero"], p=[0.8, 0.1, 0.07, 0.03])
    if kind == "small":  # disc far smaller than sigma: the series
        sy = radius * 10 ** rng.uniform(3, 12)
        cov = rotated(sy * 10 ** rng.uniform(0, 2), sy, theta)
        return u * sy * rng.uniform(0, 5), cov, radius
    if kind == "rank1":
        cov = rotated(radius * 10 ** rng.uniform(-2, 1), 0.0, theta)
        return u * radius * rng.uniform(0, 3), cov, radius
    if kind == "zero":
        return u * radius * rng.uniform(0, 2), np.zeros((2, 2)), radius
    sx = radius * 10 ** rng.uniform(-3, 2)
    cov = rotated(sx, sx / 10 ** rng.uniform(0, 3), theta)
    if rng.uniform() < 1 / 3:  # inside or near the boundary
        return u * radius * rng.uniform(0, 1), cov, radius
    # outside, k Mahalanobis units beyond the boundary along u: P down to ~1e-250
    k = rng.uniform(0, 33)
    return u * (radius + k / math.sqrt(u @ np.linalg.solve(cov, u))), cov, radius


def batch(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cases = [random_case(rng) for _ in range(n)]
    return (
        np.array([c[0] for c in cases]),
        np.array([c[1] for c in cases]),
        np.array([c[2] for c in cases]),
    )


def seconds(fn: Callable[[], object]) -> tuple[float, float]:
    """Wall-clock and CPU (this process) seconds of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def dblquad_p(mean: np.ndarray, cov: np.ndarray, radius: float) -> float:
    inv, det = np.linalg.inv(cov), np.linalg.det(cov)
    norm = 1.0 / (2.0 * math.pi * math.sqrt(det))

    def pdf(y: float, x: float) -> float:
        dx, dy = x - mean[0], y - mean[1]
        return norm * math.exp(
            -0.5 * (inv[0, 0] * dx * dx + 2 * inv[0, 1] * dx * dy + inv[1, 1] * dy * dy)
        )

    def half(x: float) -> float:
        return math.sqrt(max(radius * radius - x * x, 0.0))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        return integrate.dblquad(
            pdf, -radius, radius, lambda x: -half(x), half, epsabs=0.0, epsrel=1e-10
        )[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--disc", help="path of an alternative engine/disc.py to time")
    args = parser.parse_args()
    disc = load_disc(args.disc)

    # Baseline: dblquad on moderate cases (sigma ~ R, mean within a few sigma), where it
    # converges; per case.
    rng = np.random.default_rng(2)
    means, covs, radii = [], [], []
    for _ in range(N_DBLQUAD):
        radius = float(10 ** rng.uniform(-1, 1))
        sx = radius * 10 ** rng.uniform(-0.7, 0.5)
        covs.append(rotated(sx, sx / 10 ** rng.uniform(0, 0.7), rng.uniform(0, math.pi)))
        phi = rng.uniform(0, 2 * math.pi)
        means.append(np.array([math.cos(phi), math.sin(phi)]) * (radius + rng.uniform(0, 3) * sx))
        radii.append(radius)
    base_times, ref = [], []
    for m, c, r in zip(means, covs, radii, strict=True):
        ref.append(dblquad_p(m, c, r))
        base_times += [seconds(lambda m=m, c=c, r=r: dblquad_p(m, c, r))[0] for _ in range(3)]
    base = statistics.median(base_times)
    ours = disc.p_disc(np.array(means), np.array(covs), np.array(radii))
    worst = max(abs(p / q - 1.0) for p, q in zip(ours, ref, strict=True))

    print(
        "| N | p_disc µs / evaluation (median) | CPU µs / evaluation (median) "
        "| dblquad µs / case (median) | ratio |"
    )
    print("|---:|---:|---:|---:|---:|")
    rng = np.random.default_rng(1)
    for n in SIZES:
        n_batches, repeats = PLAN[n]
        wall, cpu = [], []
        for _ in range(n_batches):
            m, c, r = batch(rng, n)
            disc.p_disc(m, c, r)  # warm-up
            for _ in range(repeats):
                w, p = seconds(lambda m=m, c=c, r=r: disc.p_disc(m, c, r))
                wall.append(w / n)
                cpu.append(p / n)
        t, t_cpu = statistics.median(wall), statistics.median(cpu)
        print(f"| {n} | {t * 1e6:.1f} | {t_cpu * 1e6:.1f} | {base * 1e6:.0f} | {base / t:.0f} |")
    print()
    print(
        f"Worst relative difference of p_disc from dblquad on the {N_DBLQUAD} baseline cases "
        f"(P from {min(ref):.1e} to {max(ref):.1e}): {worst:.1e}"
    )


if __name__ == "__main__":
    main()
