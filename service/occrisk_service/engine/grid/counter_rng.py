"""Counter-based cell draws (splitmix64) and the Monte Carlo collision indicators.

Cell ``c`` is occupied in world sample ``s`` iff ``u(seed, s, c) < p_c`` with a
counter-based uniform (:func:`cell_uniforms`), so a cell's state is the same at every
step of a sample (epistemic: the world does not re-roll) without storing any draw, and
a chunk of samples can be drawn anywhere (its first sample index is all it needs).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidInputError
from ..shapes import Shape
from .map import BoolArray, FloatArray, IntArray, OccupancyGrid, _check_shape, _poses, _seed
from .overlap import _boxes_reach, _footprint, _iter_occupied

__all__ = ["MC_METHOD", "cell_uniforms", "sample_grid_collisions"]

#: Name of the Monte Carlo method of :func:`sample_grid_collisions`.
MC_METHOD = "splitmix64_cells_drawn_once_per_sample"

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


def _splitmix64(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """Vectorized splitmix64 output function of state ``x`` (wrapping uint64 arithmetic)."""
    z = x + _GOLDEN
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


def _seed_key(seed: int) -> NDArray[np.uint64]:
    return _splitmix64(np.array([seed], dtype=np.uint64))


def _uniforms(key: NDArray[np.uint64], sample: IntArray, cell: IntArray) -> FloatArray:
    """Uniforms in [0, 1) from (key, sample, cell) (broadcastable); same arguments, same value.

    The top 53 bits scaled by 2**-53 are exact in float64, so ``u < p`` is an exact test.
    """
    with np.errstate(over="ignore"):
        ks = _splitmix64(key + sample.astype(np.uint64))
        bits = _splitmix64(ks ^ _splitmix64(cell.astype(np.uint64)))
    return (bits >> _S11).astype(np.float64) * (1.0 / (1 << 53))


def cell_uniforms(seed: int, samples: ArrayLike, cells: ArrayLike) -> FloatArray:
    """The counter-based uniforms behind :func:`sample_grid_collisions`.

    Parameters
    ----------
    seed : int
        In [0, 2**64).
    samples, cells : arrays of int >= 0, broadcastable
        Sample (row) index and flat cell index.

    Returns
    -------
    array
        ``u = splitmix64(splitmix64(splitmix64(seed) + s) ^ splitmix64(c)) / 2**64`` (top 53
        bits) in [0, 1); cell c is occupied in sample s iff ``u < p_c``.
    """
    key = _seed_key(_seed(seed))
    s, c = np.broadcast_arrays(np.asarray(samples, dtype=np.int64), np.asarray(cells, np.int64))
    if np.any(s < 0) or np.any(c < 0):
        raise InvalidInputError("samples and cells must be >= 0", ("cells",))
    return _uniforms(key, s, c).reshape(s.shape)


def sample_grid_collisions(
    grid: OccupancyGrid, shape: Shape, poses: ArrayLike, seed: int, first_sample: int = 0
) -> BoolArray:
    """Monte Carlo collision indicators with each cell drawn once per sampled trajectory.

    Parameters
    ----------
    grid : OccupancyGrid
    shape : Shape
    poses : array (N, T+1, 3) or (N, T+1, 2)
        Sampled trajectories, sample axis first: ``(x, y, heading)`` (m, m, rad) at
        t = 0..T (heading 0 with two columns).
    seed : int
        In [0, 2**64). Same seed -> identical output.
    first_sample : int
        Index of the world sample of row 0 (a chunk of a larger run): row r draws the
        cells of world sample ``first_sample + r``.

    Returns
    -------
    array (N, T+1) of bool
        ``hit[s, t]`` = some cell overlapped by the footprint at ``poses[s, t]`` is
        occupied in world sample s. Cell c is occupied in sample s iff
        ``u(seed, s, c) < p_c`` with a counter-based splitmix64 uniform
        (:func:`cell_uniforms`), so a cell's state is the same at every step of
        sample s (epistemic: the world does not re-roll). ``hit.any(axis=1)`` is the
        trajectory indicator (union of swept cells). The world of row s depends only
        on (seed, s): a prefix of the rows gives the same indicators. The frequency
        ``k/N`` of hits estimates a probability with standard error
        ``sqrt(P(1-P)/N)``; report a Wilson interval.
    """
    _check_shape(shape)
    p = grid._grid_frame(_poses(poses, ("poses",), ndim=3))
    key = _seed_key(_seed(seed))
    if isinstance(first_sample, bool) or not isinstance(first_sample, int) or first_sample < 0:
        raise InvalidInputError("first_sample must be an integer >= 0", ("first_sample",))
    n, t_all = p.shape[:2]
    fp = _footprint(shape, grid.resolution)
    # A step whose sampled poses, widened by the footprint's reach, meet no cell with
    # p > 0 hits nothing: only the other steps' poses are tested.
    xy = p[..., :2]
    near = np.flatnonzero(_boxes_reach(grid, fp.reach, xy.min(axis=0), xy.max(axis=0)))
    hits = np.zeros((n, t_all), dtype=bool)
    if near.size == 0:
        return hits
    t1 = near.size
    flat = p[:, near].reshape(n * t1, 3)
    out = np.zeros(n * t1, dtype=bool)
    for rows, pose, cells in _iter_occupied(grid, fp, flat):
        if pose is None:  # whole windows; padding (-1) reads p = 0, never occupied
            sample = first_sample + rows[:, None] // t1
            out[rows] = (_uniforms(key, sample, cells) < grid._p_pad[cells]).any(axis=1)
            continue
        # Pairs have p > 0 (p = 0 is never occupied: u >= 0), and only those with p < 1
        # need their uniform (u < 1 = p always): the same indicators as drawing every
        # overlapped cell.
        p = grid._p_pad[cells]
        occupied = p >= 1.0
        draw = np.flatnonzero(~occupied)
        sample = first_sample + rows[pose[draw]] // t1
        occupied[draw] = _uniforms(key, sample, cells[draw]) < p[draw]
        out[rows[pose[occupied]]] = True
    hits[:, near] = out.reshape(n, t1)
    return hits
