"""Collision probability against occupancy grids with independent Bernoulli cells.

Grid model
----------
A grid has origin ``o = (ox, oy)`` (m), yaw ``phi`` (rad), resolution ``h`` (m),
``width`` columns and ``height`` rows. As in ROS ``nav_msgs/OccupancyGrid`` the cells
are stored row-major: flat index ``c = j * width + i`` is the closed square

    o + R(phi) ([i*h, (i+1)*h] x [j*h, (j+1)*h])

(with ``phi = 0`` the axis-aligned ``[ox + i*h, ox + (i+1)*h] x [oy + j*h, oy + (j+1)*h]``).
Each cell is occupied with probability ``p_c``, independently of every other cell.
**Outside the grid nothing is known to be occupied: cells beyond its extent have p = 0**
and never contribute to a collision. Callers who want "unknown outside" must pad the
grid with cells carrying their prior.

A rotated grid is handled exactly: every function first expresses the poses in the
grid's frame (positions rotated by ``-phi`` about ``o``, headings less ``phi``; for a
Gaussian belief the mean so, and the covariance ``J Sigma J^T`` with ``J = R(-phi)``
on the position block), a rigid motion that preserves every overlap, and then works
with the axis-aligned cells below. With ``phi = 0`` nothing is transformed.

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
The probabilities only need the candidates with ``p > 0``: the summed-area table of
the cells with ``p > 0`` settles poses whose window holds none in O(1); where they are
sparse it counts them per window row (two reads per row), and only the cells with
``p > 0`` of the rows that hold one get the exact test (and, in the Monte Carlo, a
uniform), so the work per pose follows the possibly occupied cells near it, not the
window's size; dense windows (over 1/8 possibly occupied) are tested whole.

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

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import lru_cache, partial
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
# Candidate cells (poses x window) per chunk of the tests of cells with p > 0: a few
# (n, m) arrays per chunk, and the rows they read, at most n m^3 / 8 cells (windows
# denser than that are tested in blocks of _CHUNK_ELEMENTS). Large chunks keep the
# per-chunk overhead of sparse maps small.
_OCCUPIED_CHUNK_ELEMENTS = 1 << 20
# A window with more than 1/_DENSE_WINDOW of its cells possibly occupied is tested whole:
# a test per pose-cell pair costs ~4-10x a cell of the whole-window test (measured).
_DENSE_WINDOW = 8
# Sampled poses per chunk of steps in p_collision_gaussian.
_GAUSSIAN_CHUNK_POSES = 1 << 18


# --------------------------------------------------------------------------- grid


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
        return self.origin + local @ self._rotation  # R(yaw) v = v @ R(-yaw)

    def _grid_frame(self, poses: FloatArray) -> FloatArray:
        """Poses (..., 3) (x, y, heading) in the frame the cells are axis-aligned in:
        positions rotated by -yaw about ``origin``, headings less yaw (a rigid motion,
        so every overlap is unchanged). The poses themselves when yaw = 0."""
        if self.yaw == 0.0:
            return poses
        out = np.empty_like(poses)
        offset = poses[..., :2] - self.origin
        out[..., :2] = self.origin + offset @ self._rotation.T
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


@dataclass(frozen=True, eq=False)
class _PoseFrame:
    """The per-pose data of the footprint-cell tests for a chunk of n poses (grid frame).

    ``i0, j0`` (n,) are the first column and row of each pose's candidate window. Every
    float array has the pose axis last, so that ``map`` can gather poses (sparse tests)
    or add broadcasting axes (dense windows): ``px, py`` the positions; per convex part
    ``(xlo, xhi, ylo, yhi, nx, ny)``, the part's bounding box relative to the pose (n,)
    each and its rotated outward edge normals (E, n) each.
    """

    i0: IntArray
    j0: IntArray
    px: FloatArray
    py: FloatArray
    parts: tuple[tuple[FloatArray, ...], ...]

    def map(self, f: Callable[[FloatArray], FloatArray]) -> _PoseFrame:
        """The same frame with ``f`` applied to every float array (not i0, j0)."""
        parts = tuple(tuple(f(a) for a in part) for part in self.parts)
        return _PoseFrame(self.i0, self.j0, f(self.px), f(self.py), parts)

    def take(self, idx: IntArray) -> _PoseFrame:
        """The frame of the poses ``idx``."""
        picked = self.map(partial(_pick_poses, idx=idx))
        return _PoseFrame(self.i0[idx], self.j0[idx], picked.px, picked.py, picked.parts)


def _pose_frame(grid: OccupancyGrid, fp: _Footprint, pos: FloatArray, hd: FloatArray) -> _PoseFrame:
    """:class:`_PoseFrame` of poses (n, 2) + (n,), in the grid frame."""
    h, m = grid.resolution, fp.m
    px, py = pos[:, 0], pos[:, 1]
    parts: list[tuple[FloatArray, ...]] = []
    if fp.polygon is None:
        xlo, ylo = px - fp.radius, py - fp.radius
    else:
        verts = posed_vertices(fp.polygon, pos, hd)  # (n, V, 2)
        xlo, ylo = verts[..., 0].min(axis=1), verts[..., 1].min(axis=1)
        c, s = np.cos(hd), np.sin(hd)
        for part in fp.parts:
            # The polygon itself if convex: its vertices are posed above.
            pv = verts if part.polygon is fp.polygon else posed_vertices(part.polygon, pos, hd)
            nbx, nby = part.normals[:, 0, None], part.normals[:, 1, None]
            parts.append(
                (
                    pv[..., 0].min(axis=1) - px,
                    pv[..., 0].max(axis=1) - px,
                    pv[..., 1].min(axis=1) - py,
                    pv[..., 1].max(axis=1) - py,
                    c * nbx - s * nby,  # (E, n)
                    s * nbx + c * nby,
                )
            )
    i0 = _window_start(xlo, float(grid.origin[0]), h, grid.width, m)
    j0 = _window_start(ylo, float(grid.origin[1]), h, grid.height, m)
    return _PoseFrame(i0, j0, px, py, tuple(parts))


def _cell_hits(
    grid: OccupancyGrid, fp: _Footprint, frame: _PoseFrame, i: IntArray, j: IntArray
) -> BoolArray:
    """Whether the footprint at each pose of ``frame`` meets the closed cell (i, j);
    all arrays broadcast together (dense windows or gathered pose-cell pairs)."""
    h = grid.resolution
    ox, oy = float(grid.origin[0]), float(grid.origin[1])
    # Cell bounds relative to the pose (m).
    bx0 = ox + i * h - frame.px
    bx1 = ox + (i + 1) * h - frame.px
    by0 = oy + j * h - frame.py
    by1 = oy + (j + 1) * h - frame.py
    if fp.polygon is None:
        # Squared distance from the centre to the box.
        dx2 = np.maximum(np.maximum(bx0, -bx1), 0.0) ** 2
        dy2 = np.maximum(np.maximum(by0, -by1), 0.0) ** 2
        return np.asarray(dy2 + dx2 <= fp.radius**2)
    # A footprint overlaps a cell iff one of its convex parts does.
    hit: BoolArray | None = None
    for part, (xlo, xhi, ylo, yhi, nx, ny) in zip(fp.parts, frame.parts, strict=True):
        # Box edges (both sides of each box axis).
        part_hit = ((by0 <= yhi) & (by1 >= ylo)) & ((bx0 <= xhi) & (bx1 >= xlo))
        # Polygon edges: separated iff the box lies strictly outside the edge line, i.e.
        # min over box corners of (corner - pose) . n_k > support_k (rotation-invariant).
        for k, support in enumerate(part.support):
            ax = np.minimum(bx0 * nx[k], bx1 * nx[k])
            ay = np.minimum(by0 * ny[k], by1 * ny[k])
            part_hit &= ay + ax <= support
        hit = part_hit if hit is None else hit | part_hit
    assert hit is not None
    return hit


def _overlap_chunk(
    grid: OccupancyGrid, fp: _Footprint, pos: FloatArray, hd: FloatArray
) -> IntArray:
    """Flat overlapped-cell indices (n, m*m), -1 padded, for poses (n, 2) + (n,) in the
    grid frame: every candidate of the window tested."""
    return _window_cells(grid, fp, _pose_frame(grid, fp, pos, hd))


def _window_cells(grid: OccupancyGrid, fp: _Footprint, frame: _PoseFrame) -> IntArray:
    """:func:`_overlap_chunk` of the poses of a frame."""
    m = fp.m
    ar = np.arange(m, dtype=np.int64)
    i = frame.i0[:, None] + ar  # (n, m)
    j = frame.j0[:, None] + ar  # (n, m)
    # Poses (n, 1, 1), columns (n, 1, m), rows (n, m, 1): the tests of the m x m window
    # are outer sums of per-row and per-column terms.
    hit = _cell_hits(
        grid, fp, frame.map(lambda a: a[..., None, None]), i[:, None, :], j[:, :, None]
    )
    # Cells outside the grid have p = 0: drop them.
    hit &= ((i >= 0) & (i < grid.width))[:, None, :] & ((j >= 0) & (j < grid.height))[:, :, None]
    flat = (j * grid.width)[:, :, None] + i[:, None, :]
    return np.where(hit, flat, -1).reshape(len(i), m * m)


def _chunk_size(fp: _Footprint) -> int:
    return max(1, _CHUNK_ELEMENTS // (fp.m * fp.m))


def _iter_overlap(
    grid: OccupancyGrid, fp: _Footprint, poses: FloatArray
) -> Iterator[tuple[slice, IntArray]]:
    """Yield ``(rows, cells (len(rows), K))`` over chunks of poses (N, 3), grid frame."""
    step = _chunk_size(fp)
    for start in range(0, len(poses), step):
        sl = slice(start, min(start + step, len(poses)))
        chunk = poses[sl]
        yield sl, _overlap_chunk(grid, fp, chunk[:, :2], chunk[:, 2])


def _iter_occupied(
    grid: OccupancyGrid, fp: _Footprint, poses: FloatArray
) -> Iterator[tuple[IntArray, IntArray | None, IntArray]]:
    """The overlapped cells with p > 0, over groups of poses (N, 3) in the grid frame.

    Yields ``(rows, pose, cells)``, ``rows`` the pose indices of a group, in one of two
    layouts: pose-cell pairs, ``pose`` the pair's pose (an index into ``rows``) and
    ``cells`` its flat cell, ordered by pose, then cell (a pose without pairs meets no
    cell with p > 0); or whole windows, ``pose`` None and ``cells`` (len(rows), m*m) as
    :func:`_window_cells` (-1 padded; cells with p = 0 may appear).

    The summed-area table settles the poses whose window holds no cell with p > 0,
    then counts such cells in each window row (two reads per row). Where they are
    sparse (at most 1/:data:`_DENSE_WINDOW` of the window), only the rows holding one
    are read and only their cells with p > 0 get the exact test: work in proportion to
    the possibly occupied cells near the pose, not to the window. Dense windows are
    tested whole (:func:`_window_cells`: outer sums of per-row and per-column terms,
    cheaper per cell than a test per pair).
    """
    # A polygon poses its vertices to find its windows: first settle the poses far from
    # any possibly occupied cell in O(1) each. A circle's window costs no more.
    if fp.polygon is None:
        near = np.arange(len(poses))
    else:
        near = np.flatnonzero(_reaches_occupied(grid, fp, poses))
    m = fp.m
    ar = np.arange(m, dtype=np.int64)
    width, height = grid.width, grid.height
    s = grid._occupied_sum.ravel()  # flat reads (np.take) are faster than 2-D indexing
    step = max(1, _OCCUPIED_CHUNK_ELEMENTS // (m * m))
    for start in range(0, near.size, step):
        rows = near[start : start + step]
        frame = _pose_frame(grid, fp, poses[rows, :2], poses[rows, 2])
        # Possibly occupied cells of each window and of its rows: differences of the
        # summed-area table over the window's columns (clipped to the grid).
        ia = np.clip(frame.i0, 0, width)
        ib = np.clip(frame.i0 + m, 0, width)
        ja = np.clip(frame.j0, 0, height) * (width + 1)
        jb = np.clip(frame.j0 + m, 0, height) * (width + 1)
        total = s.take(jb + ib) - s.take(ja + ib) - s.take(jb + ia) + s.take(ja + ia)
        dense = total * _DENSE_WINDOW > m * m
        if dense.any():
            group = np.flatnonzero(dense)
            for part in range(0, group.size, _chunk_size(fp)):  # cache-sized blocks
                sub = group[part : part + _chunk_size(fp)]
                yield rows[sub], None, _window_cells(grid, fp, frame.take(sub))
        group = np.flatnonzero((total > 0) & ~dense)  # windows without one: no pair
        frame, rows, ia, ib = frame.take(group), rows[group], ia[group], ib[group]
        jj = np.clip(frame.j0[:, None] + np.arange(m + 1), 0, height) * (width + 1)
        below = s.take(jj + ib[:, None]) - s.take(jj + ia[:, None])  # in the rows below jj
        pose_r, row_r = np.nonzero(below[:, 1:] != below[:, :-1])
        j = frame.j0[pose_r] + row_r  # inside the grid: the row holds a cell
        i = frame.i0[pose_r, None] + ar  # (R, m)
        flat = np.where((i >= 0) & (i < width), j[:, None] * width + i, -1)
        r, col = np.nonzero(grid._p_pad[flat] > 0)  # index -1 reads p = 0
        pose = pose_r[r]
        hit = _cell_hits(grid, fp, frame.take(pose), i[r, col], j[r])
        yield rows, pose[hit], flat[r, col][hit]


def _pick_poses(a: FloatArray, idx: IntArray) -> FloatArray:
    """The poses ``idx`` of a per-pose array (pose axis last)."""
    return a[..., idx]


def _reaches_occupied(grid: OccupancyGrid, fp: _Footprint, poses: FloatArray) -> BoolArray:
    """Whether the square of half-side ``fp.reach`` about each pose (grid frame; it holds
    the footprint at any heading) meets a cell with p > 0: a superset of the poses that
    overlap one, from the summed-area table in O(1) per pose."""
    return _boxes_reach(grid, fp.reach, poses[:, :2], poses[:, :2])


def _boxes_reach(grid: OccupancyGrid, reach: float, low: FloatArray, high: FloatArray) -> BoolArray:
    """Whether each box [low, high] (K, 2) (grid frame), widened by ``reach``, meets a
    cell with p > 0: one summed-area-table query per box."""
    h = grid.resolution
    ranges = []
    for axis, cells in ((0, grid.width), (1, grid.height)):
        lo = (low[:, axis] - reach - grid.origin[axis]) / h
        hi = (high[:, axis] + reach - grid.origin[axis]) / h
        # One cell of margin on each side absorbs the rounding of the divisions.
        first = np.clip(np.floor(lo) - 1, 0, cells).astype(np.int64)
        last = np.clip(np.floor(hi) + 2, 0, cells).astype(np.int64)  # exclusive
        ranges.append((first, last))
    (i0, i1), (j0, j1) = ranges
    s = grid._occupied_sum.ravel()
    j0 *= grid.width + 1
    j1 *= grid.width + 1
    count = s.take(j1 + i1) - s.take(j0 + i1) - s.take(j1 + i0) + s.take(j0 + i0)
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
    p = grid._grid_frame(_poses(poses, ("poses",), ndim=2))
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
    p = grid._grid_frame(_poses(poses, ("poses",), ndim=2))
    return _p_given_pose(grid, _footprint(shape, grid.resolution), p)


def _p_given_pose(grid: OccupancyGrid, fp: _Footprint, poses: FloatArray) -> FloatArray:
    """P(collision | x) at poses (N, 3) in the grid frame."""
    out = np.zeros(len(poses))
    for rows, pose, cells in _iter_occupied(grid, fp, poses):
        # -inf (a certain cell) sums to -inf: P = 1. Padding (-1) reads log = 0.
        if pose is None:
            log_survival = grid._log_pad[cells].sum(axis=1)
        else:
            log_survival = np.bincount(pose, weights=grid._log_pad[cells], minlength=rows.size)
        out[rows] = 0.0 - np.expm1(log_survival)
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
    p = grid._grid_frame(_poses(poses, ("poses",), ndim=3))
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
    pose_mean = grid._grid_frame(np.column_stack([mu, hd]) if d == 2 else mu)
    if grid.yaw != 0.0:
        # The belief in the grid's frame: x' = o + R(-yaw)(x - o), heading' = heading -
        # yaw, so cov' = J cov J^T with J = R(-yaw) on the position block (exact).
        jac = np.eye(d)
        jac[:2, :2] = grid._rotation
        sigma = jac @ sigma @ jac.T
        sigma = 0.5 * (sigma + sigma.transpose(0, 2, 1))
    out = _p_given_pose(grid, fp, pose_mean)  # exact where cov_t = 0
    spread = np.flatnonzero(sigma.any(axis=(1, 2)))
    if spread.size == 0:
        return out
    z = _std_normal_points(n, d)  # (n, d)
    root = _sqrt_psd(sigma[spread])  # (T', d, d)
    # A step whose whole point cloud (|(S_t z_k)_i| <= sum_j |S_t,ij| max_k |z_kj|),
    # widened by the footprint's reach, meets no cell with p > 0 has P = 0 at every
    # point, as the points would give: they are not built.
    extent = np.abs(root[:, :2, :]) @ np.abs(z).max(axis=0)  # (T', 2)
    centre = pose_mean[spread, :2]
    near = _boxes_reach(grid, fp.reach, centre - extent, centre + extent)
    spread, root = spread[near], root[near]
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
