"""Collision probability against occupancy grids with independent Bernoulli cells.

Grid model
----------
A grid has origin ``(ox, oy)`` (m), resolution ``h`` (m), ``width`` columns and
``height`` rows. As in ROS ``nav_msgs/OccupancyGrid`` the cells are stored row-major:
flat index ``c = j * width + i`` is the closed square

    [ox + i*h, ox + (i+1)*h] x [oy + j*h, oy + (j+1)*h].

Each cell is occupied with probability ``p_c``, independently of every other cell.
The grid is axis-aligned (a rotated ROS map origin is not supported). **Outside the
grid nothing is known to be occupied: cells beyond its extent have p = 0** and never
contribute to a collision. Callers who want "unknown outside" must pad the grid with
cells carrying their prior.

Collision convention
--------------------
The footprint and the cells are *closed* sets: a footprint collides with a cell when
their closures intersect, so **touching counts** (a circle whose edge touches a cell
side, or a polygon vertex on a cell corner, overlaps that cell). Exact touching is
decided in floating point and may flip with rounding of the last bit; it has
probability zero under any continuous pose distribution.

Geometry
--------
* Circle of radius r centred at the pose vs box B: ``dist(centre, B) <= r``.
* Convex polygon vs box: separating-axis test on the box axes (both sides) and the
  polygon's outward edge normals. For two closed convex polygons a separating line
  exists iff one of them lies strictly outside an edge line of the other, so these
  one-sided tests are exact.
* Non-convex polygon vs box: it overlaps the box iff one of its convex parts
  (``shape.convex_parts``) does, each by the test above; the candidate window comes
  from its convex hull.

Candidate cells come from the footprint's axis-aligned bounding box at each pose: a
window of ``m x m`` cells with ``m = floor(D / h) + 2`` (D = circle diameter or the
polygon's largest vertex-to-vertex distance, which bounds the box side at every
heading), so the number of candidates ``K = m * m`` is fixed per footprint and grid.

Probabilities
-------------
* :func:`p_collision_given_pose` -- exact, ``1 - prod_c (1 - p_c)`` over overlapped cells.
* :func:`p_collision_given_path` -- exact for a known path, cells drawn once: the union
  of the cells swept by all its poses.
* :func:`p_collision_gaussian` -- estimate of ``E_x[P(collision | x)]`` under a Gaussian
  pose belief by a fixed scrambled-Sobol rule (:data:`GAUSSIAN_METHOD`).
* :func:`sample_grid_collisions` -- Monte Carlo indicators with each cell drawn once per
  sampled trajectory through a counter-based hash.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import norm, qmc

from .errors import InvalidInputError
from .gaussian import as_covariances
from .shapes import Circle, Polygon, Shape, SimplePolygon, bounding_radius, posed_vertices

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "GAUSSIAN_ABS_ERROR_ALLOWANCE",
    "GAUSSIAN_DEFAULT_POINTS",
    "GAUSSIAN_KIND",
    "GAUSSIAN_METHOD",
    "GAUSSIAN_SOBOL_SEED",
    "MC_METHOD",
    "OccupancyGrid",
    "candidate_count",
    "cell_uniforms",
    "overlapped_cells",
    "p_collision_gaussian",
    "p_collision_given_path",
    "p_collision_given_pose",
    "probabilities_from_ros",
    "sample_grid_collisions",
]

#: Name of the analytic-side method of :func:`p_collision_gaussian`.
GAUSSIAN_METHOD = "qmc_expected_conditional_survival"
#: :func:`p_collision_gaussian` returns an estimate (deterministic), not an exact value.
GAUSSIAN_KIND = "estimate"
#: Seed of the scrambled Sobol point set (fixed: the estimate is deterministic).
GAUSSIAN_SOBOL_SEED = 0x0CC215C
#: Default number of Sobol points (a power of two).
GAUSSIAN_DEFAULT_POINTS = 4096
#: Stated allowance on ``|estimate - E[P(collision | x)]|`` at the default point count.
#: Validation (wall with doorway, clutter, unknown-prior maps; circle and rectangle robots;
#: sigma from 1/100 of a cell to 3 cells, rank-1 and heading covariances): standard
#: deviation over 64 independent scrambles <= 0.0014, worst error of the fixed point set
#: against a 262,144-point reference 0.0020. A validation tolerance, not a proven bound:
#: the integrand is discontinuous in the pose.
GAUSSIAN_ABS_ERROR_ALLOWANCE = 0.005
#: Name of the Monte Carlo method of :func:`sample_grid_collisions`.
MC_METHOD = "splitmix64_cells_drawn_once_per_sample"

# Pose-candidate pairs per chunk: temporaries stay at about 0.5 MB per float array (a size
# that measured fastest, cache-resident), whatever N is.
_CHUNK_ELEMENTS = 1 << 16
# Sampled poses per chunk of steps in p_collision_gaussian.
_GAUSSIAN_CHUNK_POSES = 1 << 18


# --------------------------------------------------------------------------- grid


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """Axis-aligned occupancy grid of independent Bernoulli cells.

    Parameters
    ----------
    origin : array (2,)
        World coordinates (m) of the lower-left corner of cell (i=0, j=0).
    resolution : float
        Cell side h (m), finite and > 0.
    width, height : int
        Number of columns (along x) and rows (along y), each >= 1.
    probabilities : array (width*height,) or (height, width)
        Occupancy probability of each cell in [0, 1]. A flat array is row-major as in
        ROS: ``probabilities[j * width + i]`` is column i, row j. Stored as
        ``(height, width)``, read-only.

    Attributes
    ----------
    log_survival : array (height, width)
        ``log1p(-p)``; ``-inf`` where p = 1 (the cell is certainly occupied).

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
    log_survival: FloatArray = field(init=False, repr=False)
    _p_pad: FloatArray = field(init=False, repr=False)
    _log_pad: FloatArray = field(init=False, repr=False)
    _occupied_sum: NDArray[np.int32] = field(init=False, repr=False)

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
    ) -> OccupancyGrid:
        """Build a grid from ROS ``nav_msgs/OccupancyGrid`` int8 data.

        ``data`` is the flat row-major (width*height,) array of occupancy in percent
        (0..100) with -1 for unknown; see :func:`probabilities_from_ros`.
        """
        return cls(
            np.asarray(origin, dtype=float),
            resolution,
            width,
            height,
            probabilities_from_ros(data, unknown_prior),
        )

    @property
    def n_cells(self) -> int:
        """Number of cells, ``width * height``."""
        return self.width * self.height

    def cell_bounds(self, cells: ArrayLike) -> FloatArray:
        """Closed bounds ``[xmin, ymin, xmax, ymax]`` (M, 4) (m) of flat cell indices (M,)."""
        c = np.asarray(cells, dtype=np.int64)
        i, j = c % self.width, c // self.width
        h = self.resolution
        x0 = self.origin[0] + i * h
        y0 = self.origin[1] + j * h
        return np.stack([x0, y0, self.origin[0] + (i + 1) * h, self.origin[1] + (j + 1) * h], -1)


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


# --------------------------------------------------------------------------- overlap


@dataclass(frozen=True, eq=False)
class _Part:
    """A convex polygon of the footprint with its separating-axis data (body frame)."""

    polygon: Polygon
    normals: FloatArray  # (E, 2) outward unit normals
    support: FloatArray  # (E,) max_v v . n_k


@dataclass(frozen=True, eq=False)
class _Footprint:
    """Precomputed footprint data for one (shape, resolution)."""

    m: int  # candidate window side (cells)
    reach: float  # the footprint lies within this distance (m) of its pose
    radius: float  # circle radius; 0 for polygons
    polygon: Polygon | None  # body frame: the polygon, or the hull of a non-convex one
    parts: tuple[_Part, ...]  # its convex parts (the polygon itself if convex); () for a circle


def _footprint(shape: Shape, h: float) -> _Footprint:
    if isinstance(shape, Circle):
        diameter = 2.0 * shape.radius
        m = int(np.floor(diameter / h * (1.0 + 1e-12))) + 2
        return _Footprint(m, float(shape.radius), float(shape.radius), None, ())
    if isinstance(shape, Polygon | SimplePolygon):
        hull = shape.hull
        v = hull.vertices
        diameter = float(np.max(np.linalg.norm(v[:, None, :] - v[None, :, :], axis=-1)))
        m = int(np.floor(diameter / h * (1.0 + 1e-12))) + 2
        parts = []
        for part in shape.convex_parts:
            n = part.edge_normals
            support = np.einsum("kj,kj->k", n, part.vertices)  # edge k's own vertices attain it
            parts.append(_Part(part, n, support))
        return _Footprint(m, bounding_radius(shape), 0.0, hull, tuple(parts))
    raise InvalidInputError("shape must be a Circle or a Polygon", ("shape",))


def candidate_count(grid: OccupancyGrid, shape: Shape) -> int:
    """Number of candidate cells examined per pose, fixed per footprint and grid.

    Parameters
    ----------
    grid : OccupancyGrid
        The grid (only its resolution ``h``, m per cell, matters).
    shape : Shape
        The footprint.

    Returns
    -------
    int
        ``K = m * m``, with ``m = floor(D / h) + 2`` cells the side of a square
        window that holds the footprint at any pose and ``D`` the footprint's
        diameter (m); the row length of :func:`overlapped_cells`.

    Raises
    ------
    InvalidInputError
        If ``shape`` is not a :class:`Circle` or a :class:`Polygon`.
    """
    return _footprint(shape, grid.resolution).m ** 2


def _window_start(low: FloatArray, origin: float, h: float, n_cells: int, m: int) -> IntArray:
    """First candidate index along one axis: smallest k with (k+1) h >= low - origin."""
    k = np.ceil((low - origin) / h) - 1.0
    # Windows entirely outside the grid stay outside after clipping; clipping avoids
    # integer overflow for far-away poses.
    return np.clip(k, -m - 1, n_cells + 1).astype(np.int64)


def _overlap_chunk(
    grid: OccupancyGrid, fp: _Footprint, pos: FloatArray, hd: FloatArray
) -> IntArray:
    """Flat overlapped-cell indices (n, m*m), -1 padded, for poses (n, 2) + (n,)."""
    h = grid.resolution
    ox, oy = float(grid.origin[0]), float(grid.origin[1])
    m = fp.m
    ar = np.arange(m, dtype=np.int64)
    px, py = pos[:, 0], pos[:, 1]
    if fp.polygon is None:
        r = fp.radius
        xlo, ylo = px - r, py - r
    else:
        verts = posed_vertices(fp.polygon, pos, hd)  # (n, V, 2)
        xlo, ylo = verts[..., 0].min(axis=1), verts[..., 1].min(axis=1)
        xhi, yhi = verts[..., 0].max(axis=1), verts[..., 1].max(axis=1)
    i = _window_start(xlo, ox, h, grid.width, m)[:, None] + ar  # (n, m)
    j = _window_start(ylo, oy, h, grid.height, m)[:, None] + ar  # (n, m)
    # Cell bounds relative to the pose (m).
    bx0 = ox + i * h - px[:, None]
    bx1 = ox + (i + 1) * h - px[:, None]
    by0 = oy + j * h - py[:, None]
    by1 = oy + (j + 1) * h - py[:, None]
    in_i = (i >= 0) & (i < grid.width)  # cells outside the grid have p = 0: drop them
    in_j = (j >= 0) & (j < grid.height)
    hit: BoolArray | None = None
    if fp.polygon is None:
        # Squared distance from the centre to [bx0, bx1] (inf outside the grid).
        dx2 = np.where(in_i, np.maximum(np.maximum(bx0, -bx1), 0.0) ** 2, np.inf)
        dy2 = np.where(in_j, np.maximum(np.maximum(by0, -by1), 0.0) ** 2, np.inf)
        hit = dy2[:, :, None] + dx2[:, None, :] <= fp.radius**2  # (n, mj, mi)
    else:
        # A footprint overlaps a cell iff one of its convex parts does (the polygon
        # itself if convex, so then this loop runs once, on the vertices posed above).
        c, s = np.cos(hd)[:, None], np.sin(hd)[:, None]
        proj = np.empty((len(pos), m, m))
        ok = np.empty((len(pos), m, m), dtype=bool)
        for part in fp.parts:
            if part.polygon is not fp.polygon:
                pv = posed_vertices(part.polygon, pos, hd)
                xlo, ylo = pv[..., 0].min(axis=1), pv[..., 1].min(axis=1)
                xhi, yhi = pv[..., 0].max(axis=1), pv[..., 1].max(axis=1)
            # Box edges (both sides of each box axis).
            okx = in_i & (bx0 <= (xhi - px)[:, None]) & (bx1 >= (xlo - px)[:, None])
            oky = in_j & (by0 <= (yhi - py)[:, None]) & (by1 >= (ylo - py)[:, None])
            part_hit = oky[:, :, None] & okx[:, None, :]
            # Polygon edges: separated iff the box lies strictly outside the edge line,
            # i.e. min over box corners of (corner - pose) . n_k > support_k
            # (rotation-invariant).
            nbx, nby = part.normals[:, 0], part.normals[:, 1]
            nx = c * nbx - s * nby  # (n, E)
            ny = s * nbx + c * nby
            for k in range(len(part.support)):  # E edges; each an (n, m, m) outer sum
                ax = np.minimum(bx0 * nx[:, k, None], bx1 * nx[:, k, None])
                ay = np.minimum(by0 * ny[:, k, None], by1 * ny[:, k, None])
                np.add(ay[:, :, None], ax[:, None, :], out=proj)
                np.less_equal(proj, part.support[k], out=ok)
                part_hit &= ok
            hit = part_hit if hit is None else hit | part_hit
        assert hit is not None
    flat = (j * grid.width)[:, :, None] + i[:, None, :]
    return np.where(hit, flat, -1).reshape(len(pos), m * m)


def _chunk_size(fp: _Footprint) -> int:
    return max(1, _CHUNK_ELEMENTS // (fp.m * fp.m))


Rows = slice | IntArray


def _iter_overlap(
    grid: OccupancyGrid, fp: _Footprint, poses: FloatArray, *, occupied_only: bool = False
) -> Iterator[tuple[Rows, IntArray]]:
    """Yield ``(rows, cells (len(rows), K))`` over chunks of poses (N, 3).

    With ``occupied_only`` the poses whose footprint cannot reach a cell with p > 0
    are left out (their collision probability is exactly 0): ``rows`` then indexes
    the poses that remain.
    """
    step = _chunk_size(fp)
    if occupied_only:
        near = np.flatnonzero(_reaches_occupied(grid, fp, poses))
        for start in range(0, near.size, step):
            rows = near[start : start + step]
            yield rows, _overlap_chunk(grid, fp, poses[rows, :2], poses[rows, 2])
        return
    for start in range(0, len(poses), step):
        sl = slice(start, min(start + step, len(poses)))
        chunk = poses[sl]
        yield sl, _overlap_chunk(grid, fp, chunk[:, :2], chunk[:, 2])


def _row_indices(rows: Rows) -> IntArray:
    if isinstance(rows, slice):
        return np.arange(rows.start, rows.stop, dtype=np.int64)
    return rows


def _reaches_occupied(grid: OccupancyGrid, fp: _Footprint, poses: FloatArray) -> BoolArray:
    """Whether the square of half-side ``fp.reach`` about each pose (it holds the
    footprint at any heading) meets a cell with p > 0: a superset of the poses that
    overlap one, from the summed-area table in O(1) per pose."""
    h = grid.resolution
    ranges = []
    for axis, cells in ((0, grid.width), (1, grid.height)):
        low = (poses[:, axis] - fp.reach - grid.origin[axis]) / h
        high = (poses[:, axis] + fp.reach - grid.origin[axis]) / h
        # One cell of margin on each side absorbs the rounding of the divisions.
        first = np.clip(np.floor(low) - 1, 0, cells).astype(np.int64)
        last = np.clip(np.floor(high) + 2, 0, cells).astype(np.int64)  # exclusive
        ranges.append((first, last))
    (i0, i1), (j0, j1) = ranges
    s = grid._occupied_sum
    count = s[j1, i1] - s[j0, i1] - s[j1, i0] + s[j0, i0]
    return count > 0


def overlapped_cells(grid: OccupancyGrid, shape: Shape, poses: ArrayLike) -> IntArray:
    """Flat indices of the grid cells the footprint overlaps at each pose.

    Parameters
    ----------
    grid : OccupancyGrid
    shape : Shape
        Circle centred on the pose, or convex polygon in the body frame (turns with
        the heading).
    poses : array (N, 3) or (N, 2)
        ``(x, y, heading)`` (m, m, rad); with two columns the heading is 0.

    Returns
    -------
    array (N, K) of int64
        Flat cell indices ``j * width + i`` of overlapped cells (closed sets: touching
        counts), ``-1`` padding for non-overlapping candidates and cells outside the
        grid. ``K = candidate_count(grid, shape)``; the order within a row is the
        candidate window's row-major order (ascending for in-grid cells).
    """
    _check_shape(shape)
    p = _poses(poses, ("poses",), ndim=2)
    fp = _footprint(shape, grid.resolution)
    out = np.empty((len(p), fp.m * fp.m), dtype=np.int64)
    for sl, cells in _iter_overlap(grid, fp, p):
        out[sl] = cells
    return out


# --------------------------------------------------------------------------- exact


def p_collision_given_pose(grid: OccupancyGrid, shape: Shape, poses: ArrayLike) -> FloatArray:
    """Exact collision probability of the footprint at known poses.

    Parameters
    ----------
    grid : OccupancyGrid
    shape : Shape
    poses : array (N, 3) or (N, 2)
        ``(x, y, heading)`` (m, m, rad); heading 0 with two columns.

    Returns
    -------
    array (N,)
        ``P(collision | x) = 1 - prod_{c in O(x)} (1 - p_c) = -expm1(sum_c log1p(-p_c))``
        over the set O(x) of cells overlapped at x (exact; 1 if any overlapped p_c = 1).
    """
    _check_shape(shape)
    p = _poses(poses, ("poses",), ndim=2)
    return _p_given_pose(grid, _footprint(shape, grid.resolution), p)


def _p_given_pose(grid: OccupancyGrid, fp: _Footprint, poses: FloatArray) -> FloatArray:
    out = np.zeros(len(poses))
    for rows, cells in _iter_overlap(grid, fp, poses, occupied_only=True):
        out[rows] = 0.0 - np.expm1(grid._log_pad[cells].sum(axis=1))
    return out


def p_collision_given_path(grid: OccupancyGrid, shape: Shape, poses: ArrayLike) -> FloatArray:
    """Exact trajectory-level collision probability of known paths, cells drawn once.

    Parameters
    ----------
    grid : OccupancyGrid
    shape : Shape
    poses : array (N, T+1, 3) or (N, T+1, 2)
        N paths of T+1 poses ``(x, y, heading)`` (m, m, rad).

    Returns
    -------
    array (N,)
        ``1 - prod_{c in U} (1 - p_c)`` with ``U`` the union of the cells overlapped by
        the path's poses (each cell counted once: the world does not re-roll between
        steps). Exact for the given poses; the collision event is checked at the poses
        only, not between them.
    """
    _check_shape(shape)
    p = _poses(poses, ("poses",), ndim=3)
    n, t1 = p.shape[:2]
    fp = _footprint(shape, grid.resolution)
    k = fp.m * fp.m
    out = np.empty(n)
    rows = max(1, _chunk_size(fp) // max(t1, 1))
    for start in range(0, n, rows):
        stop = min(start + rows, n)
        cells = _overlap_chunk(
            grid, fp, p[start:stop, :, :2].reshape(-1, 2), p[start:stop, :, 2].reshape(-1)
        ).reshape(stop - start, t1 * k)
        cells.sort(axis=1)
        dup = np.zeros_like(cells, dtype=bool)
        dup[:, 1:] = cells[:, 1:] == cells[:, :-1]
        cells[dup] = -1
        out[start:stop] = 0.0 - np.expm1(grid._log_pad[cells].sum(axis=1))
    return out


# --------------------------------------------------------------------------- Gaussian


@lru_cache(maxsize=16)
def _std_normal_points(n_points: int, d: int) -> FloatArray:
    """Fixed scrambled-Sobol points (n_points, d) mapped to N(0, I) by the inverse CDF."""
    sampler = qmc.Sobol(d=d, scramble=True, seed=GAUSSIAN_SOBOL_SEED)
    u = sampler.random_base2(int(n_points).bit_length() - 1)
    tiny = np.finfo(float).eps
    z = np.asarray(norm.ppf(np.clip(u, tiny, 1.0 - tiny)), dtype=np.float64)
    z.setflags(write=False)
    return z


def _sqrt_psd(cov: FloatArray) -> FloatArray:
    """Symmetric square roots (T, d, d) of PSD matrices by eigen-decomposition."""
    w, v = np.linalg.eigh(cov)
    w = np.clip(w, 0.0, None)
    return np.einsum("tik,tk,tjk->tij", v, np.sqrt(w), v)


def p_collision_gaussian(
    grid: OccupancyGrid,
    shape: Shape,
    mean: ArrayLike,
    cov: ArrayLike,
    n_points: int = GAUSSIAN_DEFAULT_POINTS,
    heading: ArrayLike | None = None,
) -> FloatArray:
    """Per-step collision probability under a Gaussian pose belief (deterministic estimate).

    Parameters
    ----------
    grid : OccupancyGrid
    shape : Shape
    mean : array (T, d)
        Mean pose per step, d = 2 (x, y) or d = 3 (x, y, heading) (m, m, rad).
    cov : array (T, d, d)
        Symmetric positive semi-definite covariances (m^2, m*rad, rad^2), as judged
        by :func:`gaussian.as_covariances`. Singular (including zero) covariances
        are valid.
    n_points : int
        Number of Sobol points, a power of two (default 4096).
    heading : array (T,), optional
        Known heading (rad) per step when d = 2; default 0. Not allowed with d = 3.

    Returns
    -------
    array (T,)
        Estimate of ``E_{x ~ N(mean_t, cov_t)}[P(collision | x)]`` with
        ``P(collision | x) = 1 - prod_{c in O(x)} (1 - p_c)``:

            P_t ~= (1/n) sum_k P(collision | mean_t + S_t z_k),

        ``z_k = Phi^{-1}(u_k)`` for a fixed scrambled Sobol set ``u_k`` (seed
        :data:`GAUSSIAN_SOBOL_SEED`), ``S_t`` the symmetric square root of ``cov_t``
        (eigen-decomposition; negative rounding eigenvalues clipped to 0). The same
        points serve every step. It is an *estimate* (:data:`GAUSSIAN_KIND`,
        method :data:`GAUSSIAN_METHOD`) with validated absolute error below
        :data:`GAUSSIAN_ABS_ERROR_ALLOWANCE` at 4096 points; with ``cov_t = 0`` it equals
        the conditional probability at the mean exactly. It is a per-step marginal:
        multiplying or summing these over steps does not give the trajectory
        probability (cells are shared between steps).
    """
    _check_shape(shape)
    mu = _as_float_array(mean, ("mean",))
    if mu.ndim != 2 or mu.shape[1] not in (2, 3) or not np.all(np.isfinite(mu)):
        raise InvalidInputError(
            f"mean must be a finite array of shape (T, d) with d = 2 or 3, got {mu.shape}",
            ("mean",),
        )
    t, d = mu.shape
    sigma = _as_float_array(cov, ("cov",))
    if sigma.shape != (t, d, d) or not np.all(np.isfinite(sigma)):
        raise InvalidInputError(
            f"cov must be a finite array of shape (T, d, d) = ({t}, {d}, {d}), got {sigma.shape}",
            ("cov",),
        )
    sigma = as_covariances(sigma, d, "cov")
    if isinstance(n_points, bool) or not isinstance(n_points, int | np.integer):
        raise InvalidInputError("n_points must be an integer power of two", ("n_points",))
    n = int(n_points)
    if n < 1 or n & (n - 1) or n > 1 << 22:
        raise InvalidInputError("n_points must be a power of two in [1, 2**22]", ("n_points",))
    if heading is not None:
        if d == 3:
            raise InvalidInputError(
                "heading is only allowed with d = 2 (with d = 3 it is in mean)", ("heading",)
            )
        hd = _as_float_array(heading, ("heading",))
        if hd.shape != (t,) or not np.all(np.isfinite(hd)):
            raise InvalidInputError(
                f"heading must be a finite array of shape (T,) = ({t},), got {hd.shape}",
                ("heading",),
            )
    else:
        hd = np.zeros(t)
    fp = _footprint(shape, grid.resolution)
    pose_mean = np.column_stack([mu, hd]) if d == 2 else mu
    out = _p_given_pose(grid, fp, pose_mean)  # exact where cov_t = 0
    spread = np.flatnonzero(sigma.any(axis=(1, 2)))
    if spread.size == 0:
        return out
    z = _std_normal_points(n, d)  # (n, d)
    root = _sqrt_psd(sigma[spread])  # (T', d, d)
    steps_per_chunk = max(1, _GAUSSIAN_CHUNK_POSES // n)
    for start in range(0, spread.size, steps_per_chunk):
        ts = spread[start : start + steps_per_chunk]
        x = pose_mean[ts][:, None, :] + np.zeros((1, n, 3))  # (t', n, 3)
        x[..., :d] += z @ root[start : start + len(ts)].transpose(0, 2, 1)  # S_t z_k
        p = _p_given_pose(grid, fp, x.reshape(len(ts) * n, 3))
        out[ts] = p.reshape(len(ts), n).mean(axis=1)
    return out


# --------------------------------------------------------------------------- Monte Carlo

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
    p = _poses(poses, ("poses",), ndim=3)
    key = _seed_key(_seed(seed))
    if isinstance(first_sample, bool) or not isinstance(first_sample, int) or first_sample < 0:
        raise InvalidInputError("first_sample must be an integer >= 0", ("first_sample",))
    n, t1 = p.shape[:2]
    flat = p.reshape(n * t1, 3)
    fp = _footprint(shape, grid.resolution)
    out = np.zeros(n * t1, dtype=bool)
    for rows, cells in _iter_overlap(grid, fp, flat, occupied_only=True):
        sample = first_sample + _row_indices(rows)[:, None] // t1
        # Padding (-1) reads p = 0 and is never occupied; p = 1 is always (u < 1).
        out[rows] = (_uniforms(key, sample, cells) < grid._p_pad[cells]).any(axis=1)
    return out.reshape(n, t1)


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
