"""Random streams of a Monte Carlo run: one ``numpy.random.SeedSequence`` per role.

Every source of randomness draws from its own stream, derived from the run's seed,
the role and, for an object of the world, its id:

    SeedSequence(seed, spawn_key=(role, id_key, block))

Roles are the initial state, the uncertain parameters, the control noise, the process
noise, each obstacle's centre (and a moving one's velocity and per-step walk or
track draws), each grid's cells and (closed loop) each sensor's measurement noise.
Samples are drawn in fixed blocks of :data:`BLOCK_SAMPLES` trajectories, and block
``b`` of every role has its own generator, so

- a number depends only on (seed, number of samples, role, id, sample, step): how
  the run is chunked in memory never changes a result;
- removing or adding an unrelated object leaves every other stream unchanged;
- two candidate trajectories evaluated with the same seed share their noise
  (common random numbers), so their difference has low variance; step t's noise is
  the same whatever the horizon.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

#: Trajectories per generator block (a number depends on the block, not on chunking).
BLOCK_SAMPLES = 256

INITIAL_STATE = 1
PARAMETERS = 2
CONTROL_NOISE = 3
PROCESS_NOISE = 4
OBSTACLE = 5
GRID = 6
#: Measurement noise of a sensor in closed loop, per step, keyed by the sensor's id.
MEASUREMENT_NOISE = 7
#: A moving obstacle's velocity given its centre, once per trajectory, keyed by its id.
OBSTACLE_VELOCITY = 8
#: A moving obstacle's walk w_0..w_{T-1}, or an independent track's z_1..z_T, per step,
#: keyed by its id.
OBSTACLE_STEPS = 9
#: The scrambles of the randomized quasi-Monte Carlo estimator (:mod:`conditional_qmc`).
QMC_SCRAMBLE = 10
#: The draws of the importance-sampling estimator (:mod:`importance`).
IMPORTANCE_DRAWS = 11


def id_key(object_id: str) -> int:
    """A stable 64-bit integer for an object id (its stream does not depend on order)."""
    return int.from_bytes(hashlib.sha256(object_id.encode()).digest()[:8], "little")


@dataclass(frozen=True)
class Streams:
    """The streams of a run with ``seed`` in [0, 2**63)."""

    seed: int

    def generator(self, role: int, block: int, object_id: str | None = None) -> np.random.Generator:
        """PCG64 generator of ``role`` (and object) for sample block ``block``."""
        key = (role, 0 if object_id is None else id_key(object_id), block)
        return np.random.Generator(
            np.random.PCG64(np.random.SeedSequence(self.seed, spawn_key=key))
        )

    def grid_seed(self, object_id: str) -> int:
        """Seed in [0, 2**64) of a grid's counter-based cell draws (one per run and grid,
        shared by every block: cell c of sample s is a pure function of the seed, s and c)."""
        sequence = np.random.SeedSequence(self.seed, spawn_key=(GRID, id_key(object_id)))
        return int(sequence.generate_state(1, np.uint64)[0])

    def standard_normal(
        self, role: int, start: int, stop: int, width: int, object_id: str | None = None
    ) -> np.ndarray:
        """Standard normals (stop - start, width) of samples [start, stop), one row per
        sample, drawn once per sample (initial state, parameters, obstacle centres).

        ``start`` must be a multiple of :data:`BLOCK_SAMPLES`.
        """
        parts = [
            self.generator(role, b, object_id).standard_normal((size, width))
            for b, size in _blocks(start, stop)
        ]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def step_normals(
        self,
        role: int,
        start: int,
        stop: int,
        steps: int,
        width: int,
        object_id: str | None = None,
    ) -> np.ndarray:
        """Standard normals (steps, stop - start, width) of samples [start, stop), drawn
        anew at every step (control and process noise; a sensor's measurement noise by
        its id): ``[t]`` is step t's.

        Block ``b`` draws its steps in order from its own stream, all in one call: a
        generator's stream does not depend on how it is split, so ``[t]`` equals the
        t-th :meth:`StepNoise.next` of the same block. ``start`` must be a multiple of
        :data:`BLOCK_SAMPLES`.
        """
        parts = [
            self.generator(role, b, object_id).standard_normal((steps, size, width))
            for b, size in _blocks(start, stop)
        ]
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)


@dataclass
class StepNoise:
    """Per-step noise of samples [start, stop): ``next(width)`` returns the standard
    normals (stop - start, width) of the next step, each block from its own stream
    (one step at a time; :meth:`Streams.step_normals` draws every step at once)."""

    generators: list[tuple[np.random.Generator, int]]

    @classmethod
    def of(cls, streams: Streams, role: int, start: int, stop: int) -> StepNoise:
        return cls([(streams.generator(role, b), size) for b, size in _blocks(start, stop)])

    def next(self, width: int) -> np.ndarray:
        return np.concatenate([g.standard_normal((size, width)) for g, size in self.generators])


def _blocks(start: int, stop: int) -> list[tuple[int, int]]:
    """(block index, samples used from it) covering [start, stop)."""
    if start % BLOCK_SAMPLES:
        raise ValueError(f"start must be a multiple of {BLOCK_SAMPLES}, got {start}")
    out = []
    for first in range(start, stop, BLOCK_SAMPLES):
        out.append((first // BLOCK_SAMPLES, min(BLOCK_SAMPLES, stop - first)))
    return out
