"""Footprint-cell overlap: which cells a footprint at a pose meets, and the exact
collision probabilities at known poses and along known paths.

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

Every function here works in the grid's frame (poses turned by
``OccupancyGrid._grid_frame`` at the public edge).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InvalidInputError
from ..shapes import Circle, Polygon, Shape, SimplePolygon, bounding_radius, posed_vertices
from .map import BoolArray, FloatArray, IntArray, OccupancyGrid, _check_shape, _poses

__all__ = [
    "candidate_count",
    "overlapped_cells",
    "p_collision_given_path",
    "p_collision_given_pose",
]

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
