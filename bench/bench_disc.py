"""Timing of ``engine.disc.p_disc`` on batches of N = 1000 random cases.

Run with ``.venv/bin/python bench/bench_disc.py``. Prints the median of repeated
runs for three batch mixes; not a timed test.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from occrisk_service.engine.disc import p_disc


def _rotated(sx: np.ndarray, sy: np.ndarray, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    return rot @ (np.eye(2) * np.stack([sx**2, sy**2], -1)[:, None, :]) @ rot.transpose(0, 2, 1)


def planner_batch(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Typical planner queries: sigmas 1 cm - 1 m, ratio <= 10, distances 0 - 5 m."""
    sx = 10 ** rng.uniform(-2, 0, n)
    sy = sx / 10 ** rng.uniform(0, 1, n)
    cov = _rotated(sx, sy, rng.uniform(0, np.pi, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    mean = np.stack([np.cos(phi), np.sin(phi)], -1) * rng.uniform(0, 5, n)[:, None]
    return mean, cov, rng.uniform(0.3, 1.5, n)


def extreme_batch(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sigmas 1e-6 R - 1e4 R, ratios up to 1e4, far tails and near-certain hits."""
    radius = 10 ** rng.uniform(-2, 2, n)
    sx = radius * 10 ** rng.uniform(-6, 4, n)
    sy = sx / 10 ** rng.uniform(0, 4, n)
    cov = _rotated(sx, sy, rng.uniform(0, np.pi, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    u = np.stack([np.cos(phi), np.sin(phi)], -1)
    sd = np.sqrt(np.einsum("ni,nij,nj->n", u, cov, u))
    dist = np.where(rng.random(n) < 0.5, radius * rng.uniform(0, 1.5, n), radius + 34 * sd)
    return u * dist[:, None], cov, radius


def singular_batch(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A third zero covariances, a third rank one, a third regular."""
    mean, cov, radius = planner_batch(n, rng)
    kind = rng.integers(3, size=n)
    cov[kind == 0] = 0.0
    v = rng.normal(size=(n, 2))
    cov[kind == 1] = (v[:, :, None] * v[:, None, :])[kind == 1]
    return mean, cov, radius


def median_seconds(args: tuple[np.ndarray, np.ndarray, np.ndarray], repeat: int = 7) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        p_disc(*args)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    n = 1000
    rng = np.random.default_rng(7)
    print(f"p_disc, N = {n} (median of 7 runs)")
    for name, make in [
        ("planner-like", planner_batch),
        ("extreme (tails, 1e-6..1e4 sigma, 1e4:1)", extreme_batch),
        ("singular mix (zero / rank-1 / full)", singular_batch),
    ]:
        args = make(n, rng)
        t = median_seconds(args)
        print(f"  {name:42s} {t * 1e3:8.1f} ms   {t / n * 1e6:6.1f} us/case")


if __name__ == "__main__":
    main()
