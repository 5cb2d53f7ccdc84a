"""The occupancy grid: :class:`OccupancyGrid`, the ROS layout, and the validation
helpers shared by the grid modules.

See the package docstring (:mod:`occrisk_service.engine.grid`) for the grid model (cell
layout, rotation, "outside is free") and the collision convention.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidInputError
from ..shapes import Circle, Polygon, SimplePolygon

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["BoolArray", "FloatArray", "IntArray", "OccupancyGrid", "probabilities_from_ros"]


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """Occupancy grid of independent Bernoulli cells, optionally rotated.

    Parameters
    ----------
    origin : array (2,)
        World coordinates (m) of the lower-left corner of cell (i=0, j=0): the origin
        of the grid's frame.
    resolution : float
        Cell side h (m), finite and > 0.
    width, height : int
        Number of columns (along x) and rows (along y), each >= 1.
    probabilities : array (width*height,) or (height, width)
        Occupancy probability of each cell in [0, 1]. A flat array is row-major as in
        ROS: ``probabilities[j * width + i]`` is column i, row j. Stored as
        ``(height, width)``, read-only.
    yaw : float, optional
        Rotation (rad) of the grid's frame about ``origin``, counter-clockwise from the
        world x axis (the ROS map origin's yaw); default 0. Columns run along the
        grid's x axis ``(cos yaw, sin yaw)``, rows along ``(-sin yaw, cos yaw)``.

    Attributes
    ----------
    log_survival : array (height, width)
        ``log1p(-p)``; ``-inf`` where p = 1 (the cell is certainly occupied).
    possibly_occupied : bool
        Whether some cell has p > 0 (else every collision probability is exactly 0).

    Raises
    ------
    InvalidInputError
        With ``loc`` naming the offending field (``("probabilities",)`` etc.).

    Notes
    -----
    Cells outside the grid have p = 0 (nothing is known to be occupied there).
    """

    origin: FloatArray
    resolution: float
    width: int
    height: int
    probabilities: FloatArray
    yaw: float = 0.0
    log_survival: FloatArray = field(init=False, repr=False)
    _p_pad: FloatArray = field(init=False, repr=False)
    _log_pad: FloatArray = field(init=False, repr=False)
    _occupied_sum: NDArray[np.int32] = field(init=False, repr=False)
    _rotation: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        origin = _as_float_array(self.origin, ("origin",)).copy()  # never freeze the caller's
        if origin.shape != (2,) or not np.all(np.isfinite(origin)):
            raise InvalidInputError(
                f"origin must be a finite array of shape (2,), got shape {origin.shape}",
                ("origin",),
            )
        h = _finite_float(self.resolution, ("resolution",))
        if not h > 0:
            raise InvalidInputError("resolution must be a finite number > 0 (m)", ("resolution",))
        width = _positive_int(self.width, ("width",))
        height = _positive_int(self.height, ("height",))
        yaw = _finite_float(self.yaw, ("yaw",))
        p = _as_float_array(self.probabilities, ("probabilities",))
        if p.shape == (width * height,):
            p = p.reshape(height, width)
        elif p.shape != (height, width):
            raise InvalidInputError(
                f"probabilities must have shape (width*height,) = ({width * height},) "
                f"row-major, or (height, width) = ({height}, {width}); got {p.shape}",
                ("probabilities",),
            )
        if np.isnan(p).any():
            raise InvalidInputError("probabilities must not contain NaN", ("probabilities",))
        if np.any((p < 0.0) | (p > 1.0)):
            raise InvalidInputError("probabilities must lie in [0, 1]", ("probabilities",))
        # Padded flat copies: index -1 (padding / outside the grid) reads p = 0, log = 0.
        # The (height, width) attributes are views of them.
        p_pad = np.append(p.ravel(), 0.0)
        with np.errstate(divide="ignore"):
            log_pad = np.log1p(-p_pad)  # -inf where p = 1
        p = p_pad[:-1].reshape(height, width)
        log_s = log_pad[:-1].reshape(height, width)
        for arr in (origin, p_pad, log_pad, p, log_s):
            arr.setflags(write=False)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "resolution", h)
        object.__setattr__(self, "width", width)
        object.__setattr__(self, "height", height)
        object.__setattr__(self, "yaw", yaw)
        # R(-yaw): world offsets from the origin to grid-frame offsets.
        rotation = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
        rotation.setflags(write=False)
        object.__setattr__(self, "_rotation", rotation)
        object.__setattr__(self, "probabilities", p)
        object.__setattr__(self, "log_survival", log_s)
        object.__setattr__(self, "_p_pad", p_pad)
        object.__setattr__(self, "_log_pad", log_pad)
        # Summed-area table of the cells with p > 0: a window of cells holds none exactly
        # when its sum is 0, which settles poses in free space without touching a cell.
        occupied = np.zeros((height + 1, width + 1), dtype=np.int32)
        np.cumsum(np.cumsum(p > 0, axis=0, dtype=np.int32), axis=1, out=occupied[1:, 1:])
        occupied.setflags(write=False)
        object.__setattr__(self, "_occupied_sum", occupied)

    @classmethod
    def from_ros(
        cls,
        origin: ArrayLike,
        resolution: float,
        width: int,
        height: int,
        data: ArrayLike,
        unknown_prior: float,
        yaw: float = 0.0,
    ) -> OccupancyGrid:
        """Build a grid from ROS ``nav_msgs/OccupancyGrid`` int8 data.

        ``data`` is the flat row-major (width*height,) array of occupancy in percent
        (0..100) with -1 for unknown; see :func:`probabilities_from_ros`. ``origin``
        (2,) and ``yaw`` (rad) are the map origin's position and yaw.
        """
        return cls(
            np.asarray(origin, dtype=float),
            resolution,
            width,
            height,
            probabilities_from_ros(data, unknown_prior),
            yaw,
        )

    @property
    def n_cells(self) -> int:
        """Number of cells, ``width * height``."""
        return self.width * self.height

    @cached_property
    def _occupied(self) -> IntArray:
        """Flat indices (ascending) of the cells with p > 0, made on first use: the
        bounds enumerate the possibly occupied cells near a belief from it, row by row
        (binary search)."""
        listed = np.flatnonzero(self._p_pad[:-1] > 0).astype(np.int64)
        listed.setflags(write=False)
        return listed

    @cached_property
    def _certain_blocks(self) -> tuple[IntArray, IntArray]:
        """The certainly occupied cells (p = 1) as disjoint rectangles, made on first use.

        Returns ``(blocks, block_of)``: ``blocks`` (B, 4) ``[i0, j0, i1, j1)`` (columns
        and rows, ends exclusive), each a maximal run of certain cells in a row extended
        over the following rows that have the identical run; ``block_of`` (M,) the block
        of each cell of :attr:`_occupied` (-1 for the cells with 0 < p < 1). A collision
        with any cell of a block is the footprint meeting the block: the bounds treat a
        wall as one region instead of a cell each.
        """
        certain = self._p_pad[:-1].reshape(self.height, self.width) >= 1.0
        blocks, row, start, _, run_block = _blocks_of_runs(certain)
        # The run (row-major order) of each listed cell: the last run starting at or before it.
        cells = self._occupied
        run_first = row.astype(np.int64) * self.width + start
        run = np.searchsorted(run_first, cells, side="right") - 1
        inside = self._p_pad[cells] >= 1.0
        block_of = np.full(cells.size, -1, dtype=np.int64)
        block_of[inside] = run_block[run[inside]]
        blocks.setflags(write=False)
        block_of.setflags(write=False)
        return blocks, block_of

    @property
    def occupied_blocks(self) -> tuple[IntArray, FloatArray]:
        """The possibly occupied cells (p > 0) as disjoint rectangles, made on first use.

        Returns ``(blocks, p_any)``: ``blocks`` (B, 4) ``[i0, j0, i1, j1)`` as in
        :attr:`_certain_blocks` (runs of cells with p > 0 extended over the rows with the
        identical run), and ``p_any`` (B,) the probability that some cell of the block is
        occupied, ``1 - prod (1 - p)`` (1 with a certain cell), rounded up: the cells are
        independent of the robot, so meeting a block collides with at most that
        probability, however many of its cells the footprint meets, and at every state.
        """
        blocks, p_any, _, _ = self._possible_blocks
        return blocks, p_any

    @cached_property
    def _possible_blocks(self) -> tuple[IntArray, FloatArray, IntArray, BoolArray]:
        """:attr:`occupied_blocks`, with ``block_of`` (M,), the block of each cell of
        :attr:`_occupied`, and ``uncertain`` (B,), whether a block has no certain cell."""
        p = self._p_pad[:-1].reshape(self.height, self.width)
        blocks, row, start, stop, run_block = _blocks_of_runs(p > 0.0)
        # Each run's log survival summed on its own (terms of one sign: relative rounding
        # below length * eps; -inf with a certain cell), then over the runs of its block.
        first = row.astype(np.int64) * self.width + start
        ends = np.column_stack([first, first + (stop - start)]).ravel()
        run_log = np.add.reduceat(self._log_pad, ends)[::2] if ends.size else np.zeros(0)
        log_any = np.bincount(run_block, run_log, minlength=blocks.shape[0])
        uncertain = ~np.isneginf(log_any)
        # 1 + 1e-11: more than the sums' rounding, so p_any is not rounded down.
        p_any = np.where(uncertain, -np.expm1(log_any * (1.0 + 1e-11)), 1.0)
        p_any = np.minimum(p_any, 1.0)
        # Every listed cell lies in a run: the last run starting at or before it.
        run = np.searchsorted(first, self._occupied, side="right") - 1
        block_of = run_block[run] if run.size else np.zeros(0, dtype=np.int64)
        for arr in (blocks, p_any, block_of, uncertain):
            arr.setflags(write=False)
        return blocks, p_any, block_of, uncertain

    @property
    def possibly_occupied(self) -> bool:
        """Whether some cell has p > 0 (O(1): the summed-area table's total)."""
        return bool(self._occupied_sum[-1, -1] > 0)

    def cell_bounds(self, cells: ArrayLike) -> FloatArray:
        """Closed bounds ``[xmin, ymin, xmax, ymax]`` (M, 4) (m) of flat cell indices (M,)
        in the grid's frame translated to ``origin`` (its axes are the grid's): world
        coordinates when ``yaw`` = 0. :meth:`cell_corners` gives world corners."""
        c = np.asarray(cells, dtype=np.int64)
        i, j = c % self.width, c // self.width
        h = self.resolution
        x0 = self.origin[0] + i * h
        y0 = self.origin[1] + j * h
        return np.stack([x0, y0, self.origin[0] + (i + 1) * h, self.origin[1] + (j + 1) * h], -1)

    def cell_corners(self, cells: ArrayLike) -> FloatArray:
        """World coordinates (M, 4, 2) (m) of the corners of flat cell indices (M,),
        counter-clockwise from the corner nearest the grid's origin."""
        x0, y0, x1, y1 = np.moveaxis(self.cell_bounds(cells), -1, 0)
        local = np.stack([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])  # (4, 2, M)
        local = np.moveaxis(local, -1, 0) - self.origin  # (M, 4, 2) grid-frame offsets
        return self.origin + _turn(local, self._rotation.T)  # R(yaw) = R(-yaw)^T

    @property
    def rotation(self) -> FloatArray:
        """R(-yaw) (2, 2), read-only: world directions to the grid's axes."""
        return self._rotation

    def to_grid_frame(self, points: ArrayLike) -> FloatArray:
        """World points (..., 2) (m) as offsets from ``origin`` along the grid's axes,
        where cell (i, j) is ``[i h, (i+1) h] x [j h, (j+1) h]``."""
        return _turn(np.asarray(points, dtype=float) - self.origin, self._rotation)

    def from_grid_frame(self, offsets: ArrayLike) -> FloatArray:
        """The inverse of :meth:`to_grid_frame`: world points (..., 2) (m)."""
        return self.origin + _turn(np.asarray(offsets, dtype=float), self._rotation.T)

    def _grid_frame(self, poses: FloatArray) -> FloatArray:
        """Poses (..., 3) (x, y, heading) in the frame the cells are axis-aligned in:
        positions rotated by -yaw about ``origin``, headings less yaw (a rigid motion,
        so every overlap is unchanged). The poses themselves when yaw = 0."""
        if self.yaw == 0.0:
            return poses
        out = np.empty_like(poses)
        offset = poses[..., :2] - self.origin
        out[..., :2] = self.origin + _turn(offset, self._rotation)
        out[..., 2] = poses[..., 2] - self.yaw
        return out


def probabilities_from_ros(data: ArrayLike, unknown_prior: float) -> FloatArray:
    """Convert ROS int8 occupancy values to probabilities.

    Parameters
    ----------
    data : array (M,) of int
        Occupancy in percent, 0..100, or -1 for unknown (ROS ``nav_msgs/OccupancyGrid``).
    unknown_prior : float
        Occupancy probability in [0, 1] assigned to unknown cells (a stated prior, e.g.
        0.5 for "no information").

    Returns
    -------
    array (M,)
        ``p = value / 100``; ``p = unknown_prior`` where value = -1.

    Raises
    ------
    InvalidInputError
        ``loc=("data",)`` for values other than -1, 0..100; ``("unknown_prior",)``.
    """
    prior = _finite_float(unknown_prior, ("unknown_prior",))
    if not 0.0 <= prior <= 1.0:
        raise InvalidInputError("unknown_prior must lie in [0, 1]", ("unknown_prior",))
    raw = np.asarray(data)
    if raw.ndim != 1:
        raise InvalidInputError(
            f"data must be a flat array of shape (width*height,), got shape {raw.shape}",
            ("data",),
        )
    if raw.dtype.kind not in "iu":
        if raw.dtype.kind != "f" or not np.all(np.isfinite(raw)) or np.any(raw != np.round(raw)):
            raise InvalidInputError("data must be integers in {-1, 0..100}", ("data",))
    v = raw.astype(np.int64)
    if np.any((v < -1) | (v > 100)):
        raise InvalidInputError("data values must be -1 (unknown) or 0..100", ("data",))
    return np.where(v < 0, prior, v / 100.0)


# --------------------------------------------------------------------------- validation


def _as_float_array(x: Any, loc: tuple[str | int, ...]) -> FloatArray:
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{loc[-1]} must be numeric", loc) from exc


def _finite_float(x: Any, loc: tuple[str | int, ...]) -> float:
    if isinstance(x, bool):
        raise InvalidInputError(f"{loc[-1]} must be a number", loc)
    try:
        v = float(x)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{loc[-1]} must be a number", loc) from exc
    if not np.isfinite(v):
        raise InvalidInputError(f"{loc[-1]} must be finite", loc)
    return v


def _positive_int(x: Any, loc: tuple[str | int, ...]) -> int:
    if isinstance(x, bool) or not isinstance(x, int | np.integer) or x < 1:
        raise InvalidInputError(f"{loc[-1]} must be an integer >= 1", loc)
    return int(x)


def _seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise InvalidInputError("seed must be an integer in [0, 2**64)", ("seed",))
    if not 0 <= int(seed) < 1 << 64:
        raise InvalidInputError("seed must be an integer in [0, 2**64)", ("seed",))
    return int(seed)


def _check_shape(shape: Any) -> None:
    if not isinstance(shape, Circle | Polygon | SimplePolygon):
        raise InvalidInputError("shape must be a Circle or a Polygon", ("shape",))


def _poses(x: Any, loc: tuple[str | int, ...], ndim: int) -> FloatArray:
    p = _as_float_array(x, loc)
    expected = "(N, 3) or (N, 2)" if ndim == 2 else "(N, T+1, 3) or (N, T+1, 2)"
    if p.ndim != ndim or p.shape[-1] not in (2, 3):
        raise InvalidInputError(
            f"{loc[-1]} must have shape {expected} (x, y[, heading]), got {p.shape}", loc
        )
    if not np.all(np.isfinite(p)):
        raise InvalidInputError(f"{loc[-1]} must be finite", loc)
    if p.shape[-1] == 2:
        p = np.concatenate([p, np.zeros((*p.shape[:-1], 1))], axis=-1)
    return p


def _blocks_of_runs(mask: BoolArray) -> tuple[IntArray, IntArray, IntArray, IntArray, IntArray]:
    """The True cells of ``mask`` (height, width) as disjoint rectangles: each a maximal
    run of a row extended over the following rows that have the identical run.

    Returns ``(blocks, row, start, stop, run_block)``: ``blocks`` (B, 4) ``[i0, j0, i1,
    j1)`` (columns and rows, ends exclusive); the runs in row-major order, their row,
    first column and end column (exclusive), and the block each belongs to.
    """
    edges = np.diff(np.pad(mask, ((0, 0), (1, 1))).astype(np.int8), axis=1)
    row, start = np.nonzero(edges == 1)  # runs in row-major order
    _, stop = np.nonzero(edges == -1)
    order = np.lexsort((row, stop, start))
    r, a, b = row[order], start[order], stop[order]
    new = np.ones(r.size, dtype=bool)
    new[1:] = (a[1:] != a[:-1]) | (b[1:] != b[:-1]) | (r[1:] != r[:-1] + 1)
    block_sorted = np.cumsum(new) - 1
    last = np.append(np.flatnonzero(new)[1:] - 1, r.size - 1)[: int(new.sum())]
    blocks = np.column_stack([a[new], r[new], b[new], r[last] + 1]).astype(np.int64)
    run_block = np.empty(r.size, dtype=np.int64)
    run_block[order] = block_sorted
    return blocks, row, start, stop, run_block


def _turn(v: FloatArray, rotation: FloatArray) -> FloatArray:
    """``rotation @ v`` for vectors along the last axis (..., 2), elementwise: each row's
    result depends on that row alone (a matrix product's rounding depends on how many
    rows it is given, so a batch would not reproduce its candidates bit for bit)."""
    x, y = v[..., 0], v[..., 1]
    return np.stack(
        [rotation[0, 0] * x + rotation[0, 1] * y, rotation[1, 0] * x + rotation[1, 1] * y], -1
    )
