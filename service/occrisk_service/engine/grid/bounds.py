"""True bounds on the grid collision probability under a Gaussian pose belief.

Bounds
------
Let ``X_i(x)`` be 1 when the footprint at pose ``x`` overlaps cell ``i`` and
``q_i = P(X_i = 1)`` under ``x ~ N(mean, cov)``. With the cells independent Bernoulli
``p_i`` and independent of the pose,

    P(collision) = E[1 - prod_i (1 - p_i)^{X_i}],
    max_i p_i q_i  <=  P(collision)  <=  min(1, sum_i p_i q_i),

since ``p_j X_j <= 1 - prod_i (1 - p_i X_i) <= sum_i p_i X_i`` pointwise. The certain
cells (p = 1) are first grouped into disjoint rectangles, *blocks*
(``OccupancyGrid._certain_blocks``: a row's run of certain cells extended over the rows
with the identical run): meeting any cell of a block is meeting the block, so a block
``B`` is one term ``q_B = P(footprint meets B)`` with p = 1, in both bounds. Summing one
term per block instead of one per cell removes the over-count of a robot that touches
several cells of a wall at once (measured: 4.6x tighter on the target map). The upper
bound takes an upper bound of every term, the lower bound a lower bound of one (the
largest); items below are blocks and uncertain cells (0 < p < 1) alike, each a
rectangle ``C`` with centre ``c``.

Blocks of uncertain cells: the possibly occupied cells also split into disjoint
rectangles ``B`` (:attr:`OccupancyGrid.occupied_blocks`, the same construction over
p > 0). For a ``B`` without certain cells, ``1 - prod_{i in B} (1 - p_i X_i) <=
pi_B X_B`` with ``pi_B = 1 - prod_{i in B} (1 - p_i)`` and ``X_B`` the footprint
meeting ``B``, so its cells' terms may be replaced by ``pi_B q_B`` wherever that is
smaller (after the refinement below, for the blocks of two or more listed cells whose
terms matter; ``q_B`` the smaller of the cheap bound and the region integral): a robot
meeting several cells of an unknown region at once counts it once (the lesson lab's
map: 0.62 summed over its states, 1.27 cell by cell).

Regions
-------
The footprint meets ``C`` exactly when the position lies in a region of the plane built
from it (in the grid frame, where ``C`` is axis-aligned; a rotated grid is so handled):

* circle robot of radius ``r`` (any d): ``C`` rounded by ``r``, ``C ⊕ disc(r)``;
* polygon robot with known heading (d = 2, or a zero heading variance): the convex
  polygon ``C ⊕ (-R(theta) F)`` (``region.minkowski_sum``; for a non-convex ``F`` the
  hull for the upper bound, its largest convex part for the lower);
* turning polygon robot (d = 3): the footprint at every heading lies inside
  ``disc(bounding_radius)`` and contains ``disc(inscribed_radius)``, so
  ``C ⊕ disc(bounding_radius)`` (upper) and ``C ⊕ disc(inscribed_radius)`` (lower; with
  radius 0 the cell itself if the body origin lies on the footprint's boundary, else no
  lower bound). More upper bounds, the smallest kept per state: within ``+- delta =
  k_theta sd(heading)`` of the mean heading (``k_theta`` in
  :data:`GAUSSIAN_HEADING_TRUNCATION_SIGMAS`, for ``delta < pi / 4``) the footprint lies
  in the convex polygon ``S`` of its hull's vertices turned by ``+- delta`` and pushed out
  to ``v / cos(delta)`` (each vertex's arc lies in that triangle), so ``C ⊕ (-R(mean
  heading) S)`` with ``erfc(k_theta / sqrt 2)`` added for the headings outside (cheap tier
  only).

The probability of each region under the position marginal is bounded in two tiers.

1. *Cheap, every item near the belief.* For two directions ``a, b`` with
   ``a^T Sigma b = 0`` the projections ``a . x`` and ``b . x`` are independent normals, so
   the mass of the region is at most the product of the masses of its extents along
   ``a`` and ``b`` (from its support function ``h(u) = u . c + w/2 |u_x| + l/2 |u_y| +
   h_K(u)``, ``h_K = r |u|`` for a disc, ``max_v v . u`` for a polygon): four normal
   CDFs. Two pairs are used and the smaller product kept: the principal axes of
   ``Sigma``, and the Mahalanobis direction to the centre, ``a = Sigma^{-1} (c - mean)``,
   with ``b = (c - mean)^perp`` (where ``Sigma`` is conditioned better than 1e6).
2. *Exact region integrals for the largest terms.* Per state, in decreasing order of
   ``p q``, the cheap values are replaced by region integrals
   (``region.p_rounded_boxes_bound`` with a circumscribed :data:`_SEGMENTS`-gon, or
   ``region.p_convex_polygon``; each item's region centred at 0, ``P(x in Q + c) =
   P(x - c in Q)``) until the cheap rest is at most 1% of the state's bound or 1e-9, or
   :data:`_MAX_REFINED` items are refined; the smaller of the two values is kept. For a
   disc region one round is one vectorized call for the items of every size (each row's
   polygon built on its own), and the first round also carries the lower bound's inner
   integrals (redone after the rounds only where the largest term moved): a call's fixed
   cost (~0.5 ms) dominated when each size had its own.

Truncation
----------
Only the items holding a possibly occupied cell that a pose inside the ``k``-sigma
ellipse of the position (``k`` = :data:`GAUSSIAN_TRUNCATION_SIGMAS`) could overlap are
visited: the cells meeting its bounding box ``mean +- k sqrt(diag Sigma)`` widened by the
footprint's reach. A collision with any other cell needs the position outside the
ellipse, of probability ``exp(-k^2 / 2)`` (the chi-square tail with two degrees of
freedom; a rank-one or zero covariance has a smaller one), which is added to the upper
bound whenever some possibly occupied cell is left out:

    P(collision) <= P(collision, x inside) + P(x outside)
                 <= min(1, sum_{kept items} p q^up + exp(-k^2 / 2) [some cell left out]).

States with a zero covariance (a circle: a zero position covariance) are exact:
``P(collision | mean)``.

Floating error: every region integral is accurate to ~1e-16 absolute (<= 4e-13 measured,
``region``), the cheap products to a few ulps; the bounds hold up to that error per item.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import special, stats

from .. import region
from ..deadline import Deadline
from ..deadline import check as check_deadline
from ..shapes import Circle, Polygon, Shape
from .gaussian import (
    GAUSSIAN_DEFAULT_POINTS,
    GAUSSIAN_DEFAULT_SCRAMBLES,
    GAUSSIAN_SOBOL_SEED,
    _check_points,
    _gaussian_inputs,
    _rqmc,
)
from .map import BoolArray, FloatArray, IntArray, OccupancyGrid
from .overlap import _Footprint, _p_given_pose

__all__ = [
    "GAUSSIAN_HEADING_TRUNCATION_SIGMAS",
    "GAUSSIAN_TRUNCATION_SIGMAS",
    "GRID_LOWER_BOUND_METHOD",
    "GRID_UPPER_BOUND_METHOD",
    "GridGaussianRisk",
    "gaussian_bounds",
    "gaussian_risk",
]

#: The cells visited are those a pose inside this many standard deviations (the
#: position's Mahalanobis ellipse) could overlap; the rest add exp(-k^2/2) = 2.3e-11.
GAUSSIAN_TRUNCATION_SIGMAS = 7.0

#: A turning polygon's heading windows: headings within k standard deviations of the
#: mean, each k a bound (the rest add erfc(k / sqrt 2): 6.3e-5, 3.9e-8, 2.6e-12); the
#: smallest is kept.
GAUSSIAN_HEADING_TRUNCATION_SIGMAS = (4.0, 5.5, 7.0)

#: What the upper bound of :func:`gaussian_risk` is and assumes.
GRID_UPPER_BOUND_METHOD = (
    "upper bound min(1, sum_i p_i q_i + truncation): cells independent Bernoulli p_i, "
    "independent of the Gaussian pose belief, certain cells grouped into rectangles (one "
    "term each, p = 1), a rectangle of uncertain cells replaced by P(some cell of it "
    "occupied) times its own q where that is smaller; q_i an upper bound of "
    "P(footprint overlaps item i) (its Minkowski "
    "sum with the footprint, or for a turning polygon with its bounding disc or with its "
    "hull swept over a k-sigma heading window plus erfc(k/sqrt 2), k = 4, 5.5, 7, the hull if "
    "non-convex), by the Gaussian mass of the region (exact "
    "polygon integral over a circumscribed polygon for the largest terms, a product of "
    "two independent 1-D interval masses for the rest); only cells a pose inside the "
    "7-sigma position ellipse can reach, the rest bounded by exp(-49/2) and added; a true "
    "bound up to ~1e-13 floating error per cell"
)
#: What the lower bound of :func:`gaussian_risk` is and assumes.
GRID_LOWER_BOUND_METHOD = (
    "lower bound max_i p_i q_i: cells independent Bernoulli p_i, independent of the "
    "Gaussian pose belief, certain cells grouped into rectangles (p = 1); q_i a lower "
    "bound of P(footprint overlaps item i) (its "
    "Minkowski sum with the footprint, with an inscribed polygon for a disc, with the "
    "largest convex part if non-convex, with the inscribed disc for a turning polygon), "
    "by an exact polygon integral, for the item with the largest upper term; a true bound "
    "up to ~1e-13 floating error"
)

# Refinement of the cheap terms by region integrals: until the cheap rest is at most
# _REL_TOL of the state's bound or _ABS_TOL, at most _MAX_REFINED cells per state, in at
# most _PASSES rounds (each round one vectorized call for a disc region).
_REL_TOL = 0.01
_ABS_TOL = 1e-9
_MAX_REFINED = 48
_LOWER_TRIES = 4  # items per state whose inner region integral may give the lower bound
_TAIL_8 = math.erfc(8.0 / math.sqrt(2.0))  # P(|Z| > 8): see _box_mass
_PASSES = 4
# Sides of the circumscribed polygon of the rounded cell: its corners reach 1 / cos(pi /
# 24) - 1 = 0.9% of the radius beyond the disc (measured median gap 1.5% of P, cost per
# cell ~30 us; 64 sides: 0.3%, ~55 us).
_SEGMENTS = 24
# The Mahalanobis-direction box needs Sigma^{-1}: only where cond(Sigma) <= this.
_MAX_CONDITION = 1e6
# Pairs (state, cell) per chunk of the cheap tier, and cells of the truncation boxes of
# the states handled together (memory bounds).
_CHUNK_PAIRS = 1 << 19
_CHUNK_CELLS = 1 << 20
_EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class GridGaussianRisk:
    """Per-state grid collision probability under a Gaussian pose belief.

    Attributes
    ----------
    estimate : array (N,)
        Randomized-QMC estimate of ``E_x[P(collision | x)]``
        (:data:`grid.GAUSSIAN_ESTIMATE_METHOD`); exact where the covariance is 0.
    std_error : array (N,)
        Its standard error, ``sd / sqrt(R)`` over ``R`` independent scrambles (0 where
        the value is exact or every point misses every possibly occupied cell; NaN with
        R = 1).
    ci95 : array (N, 2)
        ``estimate -+ t_{R-1, 0.975} std_error``, clipped to ``[lower_bound,
        upper_bound]``.
    upper_bound : array (N,)
        True upper bound, <= 1 (:data:`GRID_UPPER_BOUND_METHOD`).
    lower_bound : array (N,)
        True lower bound (:data:`GRID_LOWER_BOUND_METHOD`).
    points : int
        Total QMC points per state.
    """

    estimate: FloatArray
    std_error: FloatArray
    ci95: FloatArray
    upper_bound: FloatArray
    lower_bound: FloatArray
    points: int


def gaussian_risk(
    grid: OccupancyGrid,
    shape: Shape,
    mean: ArrayLike,
    cov: ArrayLike,
    heading: ArrayLike | None = None,
    n_points: int = GAUSSIAN_DEFAULT_POINTS,
    scrambles: int = GAUSSIAN_DEFAULT_SCRAMBLES,
    seed: int = GAUSSIAN_SOBOL_SEED,
    deadline: Deadline | None = None,
) -> GridGaussianRisk:
    """Estimate, interval and true bounds of the per-state grid collision probability.

    Parameters
    ----------
    grid : OccupancyGrid
    shape : Shape
        Circle, convex or non-convex polygon (body frame).
    mean : array (N, d)
        Mean pose per state, d = 2 (x, y) or d = 3 (x, y, heading) (m, m, rad).
    cov : array (N, d, d)
        Symmetric PSD covariances (m^2, m rad, rad^2); singular (zero) ones are valid.
    heading : array (N,), optional
        Known heading (rad) per state when d = 2 (default 0); not allowed with d = 3.
    n_points : int
        Total QMC points per state, a power of two (default 4096).
    scrambles : int
        Number R of independent scrambles, a power of two (default 8, of 512 points).
    seed : int
        Root seed of the scrambles (default :data:`grid.GAUSSIAN_SOBOL_SEED`: the
        numbers of :func:`grid.p_collision_gaussian`).
    deadline : Deadline, optional
        Checked between groups of states of the bounds (DeadlineExceededError): their
        work grows with the cells a belief can reach, which only the belief tells.

    Returns
    -------
    GridGaussianRisk
        ``estimate`` equal to :func:`grid.p_collision_gaussian` with the same points,
        its ``std_error`` and ``ci95``, and ``lower_bound <= P <= upper_bound`` (see the
        module docstring). States with a zero covariance (for a circle: a zero position
        covariance) are exact: all five numbers equal ``P(collision | mean)``.

    Raises
    ------
    InvalidInputError
        As :func:`grid.p_collision_gaussian`.
    """
    fp, pose_mean, sigma, d = _gaussian_inputs(grid, shape, mean, cov, heading)
    per, r = _check_points(n_points, scrambles)
    est, se = _rqmc(grid, fp, pose_mean, sigma, d, per, r, int(seed))
    upper, lower = _bounds(grid, shape, fp, pose_mean, sigma, d, deadline)
    t_crit = float(stats.t.ppf(0.975, r - 1)) if r > 1 else math.inf
    with np.errstate(invalid="ignore"):
        half = np.where(se > 0, t_crit * se, 0.0)
    lo = np.clip(est - half, lower, upper)
    hi = np.clip(est + half, lower, upper)
    return GridGaussianRisk(est, se, np.column_stack([lo, hi]), upper, lower, per * r)


def gaussian_bounds(
    grid: OccupancyGrid,
    shape: Shape,
    mean: ArrayLike,
    cov: ArrayLike,
    heading: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The bounds of :func:`gaussian_risk` alone (no QMC points).

    Parameters
    ----------
    grid, shape, mean, cov, heading
        As :func:`gaussian_risk`.

    Returns
    -------
    upper, lower : arrays (N,)
        ``lower <= E_x[P(collision | x)] <= upper`` (:data:`GRID_UPPER_BOUND_METHOD`,
        :data:`GRID_LOWER_BOUND_METHOD`).
    """
    fp, pose_mean, sigma, d = _gaussian_inputs(grid, shape, mean, cov, heading)
    return _bounds(grid, shape, fp, pose_mean, sigma, d)


# --------------------------------------------------------------------------- core


@dataclass(frozen=True, eq=False)
class _Regions:
    """The collision regions of the states of one kind, up to the cell translation.

    ``disc`` kind: ``C ⊕ disc(radius)`` with ``upper_radius`` / ``lower_radius``
    (``has_lower`` False: no lower region). ``polygon`` kind: the body-frame polygons
    ``upper`` (hull) and ``lower`` (largest convex part) turned by each state's heading.
    """

    upper_radius: float
    lower_radius: float
    upper: Polygon | None
    lower: Polygon | None
    has_lower: bool = True


def _regions(shape: Shape, fp: _Footprint) -> tuple[_Regions, _Regions]:
    """(regions of states with a known heading, regions of turning states)."""
    if isinstance(shape, Circle):
        disc = _Regions(float(shape.radius), float(shape.radius), None, None)
        return disc, disc
    assert fp.polygon is not None
    fixed = _Regions(0.0, 0.0, fp.polygon, fp.parts[0].polygon)
    # The turning footprint always contains disc(inscribed_radius); with radius 0, the
    # body origin itself if it lies in the closed footprint (on its boundary): then the
    # cell itself is a lower region.
    inner = float(shape.inscribed_radius)
    has_lower = inner > 0.0 or any(bool(np.all(part.support >= 0.0)) for part in fp.parts)
    turning = _Regions(float(shape.bounding_radius), inner, None, None, has_lower)
    return fixed, turning


def _bounds(
    grid: OccupancyGrid,
    shape: Shape,
    fp: _Footprint,
    pose_mean: FloatArray,
    sigma: FloatArray,
    d: int,
    deadline: Deadline | None = None,
) -> tuple[FloatArray, FloatArray]:
    """(upper, lower) (N,) for validated grid-frame inputs."""
    n = pose_mean.shape[0]
    upper = np.zeros(n)
    lower = np.zeros(n)
    if n == 0 or not grid.possibly_occupied:
        return upper, lower
    pos_cov = sigma[:, :2, :2]
    pos_zero = ~pos_cov.any(axis=(1, 2))
    heading_fixed = np.ones(n, dtype=bool) if d == 2 else sigma[:, 2, 2] == 0.0
    circle = isinstance(shape, Circle)
    # Exact states: nothing random that moves the footprint.
    exact = pos_zero & (heading_fixed | circle)
    if exact.any():
        p = _p_given_pose(grid, fp, pose_mean[exact])
        upper[exact], lower[exact] = p, p
    fixed, turning = _regions(shape, fp)
    groups = [
        (~exact & (heading_fixed | circle), fixed),
        (~exact & ~heading_fixed & ~circle, turning),
    ]
    heading_sd = np.sqrt(np.maximum(sigma[:, 2, 2], 0.0)) if d == 3 else np.zeros(n)
    for (sel, kind), turns in zip(groups, (False, True), strict=True):
        states = np.flatnonzero(sel)
        for chunk in _state_chunks(grid, max(fp.reach, kind.upper_radius), pos_cov[states]):
            check_deadline(deadline)
            ts = states[chunk]
            upper[ts], lower[ts] = _bounds_of(
                grid, fp, kind, pose_mean[ts], pos_cov[ts], heading_sd[ts] if turns else None
            )
    return np.minimum(upper, 1.0), np.minimum(lower, upper)


def _state_chunks(grid: OccupancyGrid, reach: float, cov: FloatArray) -> list[IntArray]:
    """Consecutive groups of states whose truncation boxes hold at most
    :data:`_CHUNK_CELLS` cells together (a bound on their pairs, hence on memory)."""
    k = GAUSSIAN_TRUNCATION_SIGMAS
    half = k * np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2), 0.0)) + reach
    side = np.minimum(2.0 * half / grid.resolution + 3.0, [grid.width, grid.height])
    cells = np.cumsum(np.prod(side, axis=1))
    group = (cells // _CHUNK_CELLS).astype(np.int64)
    return np.split(np.arange(cov.shape[0]), np.flatnonzero(np.diff(group)) + 1) if cov.size else []


def _bounds_of(
    grid: OccupancyGrid,
    fp: _Footprint,
    kind: _Regions,
    mean: FloatArray,
    cov: FloatArray,
    heading_sd: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """(upper, lower) (S,) of states of one region kind: poses (S, 3), position
    covariances (S, 2, 2), grid frame; ``heading_sd`` (S,) for turning polygons (the
    heading-window bound, :func:`_swept_hull`)."""
    s = mean.shape[0]
    reach = max(fp.reach, kind.upper_radius)
    state, centre, half, p, dropped, group = _nearby_items(grid, mean, cov, reach)
    tail = math.exp(-0.5 * GAUSSIAN_TRUNCATION_SIGMAS**2)
    upper: FloatArray = np.where(dropped & cov.any(axis=(1, 2)), tail, 0.0)
    lower = np.zeros(s)
    if state.size == 0:
        return upper, lower
    offset = mean[state, :2] - centre  # the mean relative to the item's centre
    heading = mean[state, 2]
    swept_upper = np.full(s, np.inf)
    if heading_sd is not None and fp.polygon is not None:
        # More bounds: the footprint over heading windows, cheap tier only.
        for k in GAUSSIAN_HEADING_TRUNCATION_SIGMAS:
            swept, usable = _swept_hull(fp.polygon, k * heading_sd)
            if not usable.any():
                continue
            q_sw = _cheap_bound(offset, half, cov, state, heading, kind, swept)
            heading_tail = float(special.erfc(k / math.sqrt(2.0)))
            bound = np.bincount(state, weights=p * q_sw, minlength=s) + upper + heading_tail
            swept_upper = np.where(usable, np.minimum(swept_upper, bound), swept_upper)
    q = _cheap_bound(offset, half, cov, state, heading, kind)
    value = p * q
    # Refine the largest terms of each state by region integrals, in decreasing order.
    order = np.lexsort((-value, state))
    state_o = state[order]
    value_o = value[order]
    first = np.searchsorted(state_o, np.arange(s))
    rank = np.arange(order.size) - first[state_o]
    # Suffix sums within each state: the cheap rest after a state's first k terms.
    rev = np.append(np.cumsum(value_o[::-1])[::-1], 0.0)
    ends = np.append(first[1:], order.size)
    suffix = rev[:-1] - rev[ends[state_o]]
    refined = np.zeros(s, dtype=np.int64)
    total = np.bincount(state_o, weights=value_o, minlength=s)
    has = np.flatnonzero(np.bincount(state_o, minlength=s) > 0)
    # The lower bound is the inner region integral of each state's largest term after
    # refinement; usually the largest cheap one, so it rides along with the first pass's
    # call (the fixed cost of a call dominates) and is redone below where it moved.
    guess = order[first[has]] if kind.has_lower else np.zeros(0, dtype=np.int64)
    q_guess = np.zeros(0)
    for k in range(_PASSES):
        threshold = np.maximum(_ABS_TOL, _REL_TOL * total)
        need = np.bincount(state_o, weights=suffix > threshold[state_o], minlength=s)
        need = np.minimum(np.maximum(refined, need.astype(np.int64)), _MAX_REFINED)
        todo = np.flatnonzero((rank >= refined[state_o]) & (rank < need[state_o]))
        low = guess if k == 0 else guess[:0]
        if todo.size == 0 and low.size == 0:
            break
        idx = order[todo]
        rows = np.concatenate([idx, low])
        is_up = np.arange(rows.size) < idx.size
        q_both = _region_masses(
            offset[rows], half[rows], cov[state[rows]], heading[rows], kind, is_up
        )
        q_guess = q_both[idx.size :] if k == 0 else q_guess
        if todo.size == 0:
            break
        value_o[todo] = p[idx] * np.minimum(q[idx], q_both[: idx.size])
        refined = need
        total = np.bincount(state_o, weights=value_o, minlength=s)
    upper += _by_blocks(
        grid, kind, mean, cov, state_o, value_o, group[order], np.asarray(total, dtype=float)
    )
    upper = np.minimum(upper, swept_upper)
    # Lower bound: the region integral from inside for the largest term of each state
    # (largest after refinement).
    if kind.has_lower:
        best = np.lexsort((-value_o, state_o))
        top = order[best[first[has]]]
        q_lo = q_guess.copy()
        moved = np.flatnonzero(top != guess)
        if moved.size:
            t = top[moved]
            q_lo[moved] = _region_mass(offset[t], half[t], cov[state[t]], heading[t], kind, "lower")
        lower[has] = p[top] * q_lo
        # Near ties the largest term's inner region may hold far less than another's
        # (a turning footprint's inscribed disc against its bounding one): the runners-up
        # within a factor 2 of it are tried too, at most _LOWER_TRIES per state.
        ranked_state = state_o[best]
        rank = np.arange(best.size) - first[ranked_state]
        top_value = np.zeros(s)
        top_value[has] = value_o[best[first[has]]]
        near = (
            (rank >= 1) & (rank < _LOWER_TRIES) & (value_o[best] >= 0.5 * top_value[ranked_state])
        )
        if near.any():
            t = order[best[near]]
            q_near = _region_mass(offset[t], half[t], cov[state[t]], heading[t], kind, "lower")
            np.maximum.at(lower, state[t], p[t] * q_near)
    return upper, lower


def _by_blocks(
    grid: OccupancyGrid,
    kind: _Regions,
    mean: FloatArray,
    cov: FloatArray,
    state: IntArray,
    value: FloatArray,
    group: IntArray,
    total: FloatArray,
) -> FloatArray:
    """The states' sums ``total`` (S,) with each block of uncertain cells counted the
    cheaper way: the sum of its cells' terms ``value`` (those of ``group`` = its index),
    or ``p_any q_B``, P(some cell of the block occupied) times an upper bound on the
    footprint meeting the block (both bound the collision with its cells, the second
    also with those beyond the truncation box). Only blocks of two or more listed
    cells whose terms sum to more than the refinement's tolerance are tried."""
    sel = group >= 0
    if not sel.any():
        return total
    blocks, p_any, _, _ = grid._possible_blocks
    key = state[sel] * blocks.shape[0] + group[sel]
    keys, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    cells = np.bincount(inverse.reshape(-1), weights=value[sel], minlength=keys.size)
    st, blk = keys // blocks.shape[0], keys % blocks.shape[0]
    tried = (counts >= 2) & (cells > np.maximum(_ABS_TOL, _REL_TOL * total[st]))
    if not tried.any():
        return total
    st, blk, cells = st[tried], blk[tried], cells[tried]
    b, h = blocks[blk], grid.resolution
    centre = grid.origin + 0.5 * h * np.column_stack([b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]])
    half = 0.5 * h * np.column_stack([b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]])
    offset, heading = mean[st, :2] - centre, mean[st, 2]
    q = _cheap_bound(offset, half, cov, st, heading, kind)
    q = np.minimum(q, _region_masses(offset, half, cov[st], heading, kind, np.ones(st.size, bool)))
    saving = np.maximum(cells - p_any[blk] * q, 0.0)
    return total - np.bincount(st, weights=saving, minlength=total.size)


def _swept_hull(body: Polygon, delta: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Polygons (S, 3V, 2) (body frame about the mean heading) that contain the convex
    footprint ``body`` at every heading within ``+- delta`` (S,), and whether
    ``delta < pi / 4`` (else the bounding disc serves).

    Each vertex ``v`` sweeps an arc from ``R(-delta) v`` to ``R(delta) v``, inside the
    triangle of its end points and the meeting point ``v / cos(delta)`` of the tangents
    there; the footprint at heading ``theta`` is the hull of its turned vertices, so it
    lies in the hull of the triangles, which is returned as the 3V points (a superset of
    its vertices: the support function is the same).
    """
    usable = delta < 0.25 * math.pi
    d = np.where(usable, delta, 0.0)[:, None]
    c, sn = np.cos(d), np.sin(d)
    vx, vy = body.vertices[:, 0], body.vertices[:, 1]
    plus = np.stack([c * vx - sn * vy, sn * vx + c * vy], axis=-1)
    minus = np.stack([c * vx + sn * vy, -sn * vx + c * vy], axis=-1)
    apex = body.vertices[None] / c[..., None]
    return np.concatenate([plus, minus, apex], axis=1), usable


def _nearby_items(
    grid: OccupancyGrid, mean: FloatArray, cov: FloatArray, reach: float
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, BoolArray, IntArray]:
    """The occupied items a pose inside each state's k-sigma ellipse could meet.

    An item is a block of certain cells (``OccupancyGrid._certain_blocks``: a collision
    with any of its cells is the footprint meeting the block) or a single cell with
    0 < p < 1. The items are those holding a possibly occupied cell that meets the
    ellipse's bounding box ``mean +- k sqrt(diag cov)`` widened by ``reach`` (and one
    cell for the rounding of the divisions); the cells are read row by row from the
    sorted list of possibly occupied cells, located by the summed-area table.

    Returns
    -------
    state : (P,) int, ascending
    centre, half : (P, 2)
        Centre (grid frame, m) and half sides (m) of each pair's item.
    p : (P,)
        The item's probability (1 for a block).
    dropped : (S,) bool
        Whether some possibly occupied cell was left out for the state.
    group : (P,) int
        For an uncertain cell, its block of possibly occupied cells
        (``OccupancyGrid._possible_blocks``) when that block has no certain cell; -1
        otherwise (and for blocks of certain cells).
    """
    h, w, ht = grid.resolution, grid.width, grid.height
    k = GAUSSIAN_TRUNCATION_SIGMAS
    reach_xy = k * np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2), 0.0)) + reach
    lo = (mean[:, :2] - reach_xy - grid.origin) / h
    hi = (mean[:, :2] + reach_xy - grid.origin) / h
    i0 = np.clip(np.floor(lo[:, 0]) - 1, 0, w).astype(np.int64)
    i1 = np.clip(np.floor(hi[:, 0]) + 2, 0, w).astype(np.int64)  # exclusive
    j0 = np.clip(np.floor(lo[:, 1]) - 1, 0, ht).astype(np.int64)
    j1 = np.clip(np.floor(hi[:, 1]) + 2, 0, ht).astype(np.int64)
    occupied = grid._occupied
    # Only the states whose box holds a possibly occupied cell (the summed-area table's
    # count of the box) enumerate its rows: usually few of them.
    sat = grid._occupied_sum
    inside = sat[j1, i1] - sat[j0, i1] - sat[j1, i0] + sat[j0, i0]
    rows = np.where((i1 > i0) & (inside > 0), np.maximum(j1 - j0, 0), 0)
    row_state = np.repeat(np.arange(mean.shape[0]), rows)
    row_j = j0[row_state] + np.arange(row_state.size) - np.repeat(np.cumsum(rows) - rows, rows)
    # Positions in the sorted list of the row's first and one-past-last cells: the number
    # of listed cells before them, read from the summed-area table (rows above, plus the
    # row's own cells to the left), as np.searchsorted(occupied, row_j * w + i) would.
    table = grid._occupied_sum.ravel()  # (height + 1) x (w + 1), int32
    at = row_j * (w + 1)  # flat index of (row_j, 0)
    above = table[at + w]
    ia, ib = at + i0[row_state], at + i1[row_state]
    a = (above + (table[ia + (w + 1)] - table[ia])).astype(np.int64)
    b = (above + (table[ib + (w + 1)] - table[ib])).astype(np.int64)
    count = b - a
    state = np.repeat(row_state, count)
    listed = np.repeat(a - (np.cumsum(count) - count), count) + np.arange(state.size)
    dropped = np.bincount(state, minlength=mean.shape[0]) < occupied.size
    blocks, block_of = grid._certain_blocks
    block = block_of[listed]
    # One pair per (state, block): the first cell of the block met (pairs are sorted by
    # state, so a key sort keeps them sorted).
    in_block = block >= 0
    key = state[in_block] * blocks.shape[0] + block[in_block]
    key, pick = np.unique(key, return_index=True)
    b_state = state[in_block][pick]
    b_block = blocks[block[in_block][pick]]
    cell = occupied[listed[~in_block]]
    c_state = state[~in_block]
    state = np.concatenate([b_state, c_state])
    i_lo = np.concatenate([b_block[:, 0], cell % w])
    j_lo = np.concatenate([b_block[:, 1], cell // w])
    i_hi = np.concatenate([b_block[:, 2], cell % w + 1])
    j_hi = np.concatenate([b_block[:, 3], cell // w + 1])
    p = np.concatenate([np.ones(b_state.size), grid._p_pad[cell]])
    # The uncertain cells' block of possibly occupied cells, where it has no certain one.
    _, _, possible_of, uncertain = grid._possible_blocks
    g = possible_of[listed[~in_block]]
    group = np.concatenate([np.full(b_state.size, -1), np.where(uncertain[g], g, -1)])
    order = np.argsort(state, kind="stable")
    half = 0.5 * h * np.column_stack([i_hi - i_lo, j_hi - j_lo])[order]
    centre = grid.origin + 0.5 * h * np.column_stack([i_lo + i_hi, j_lo + j_hi])[order]
    return state[order], centre, half, p[order], dropped, group[order]


def _support(
    ax: FloatArray,
    ay: FloatArray,
    half: FloatArray,
    heading: FloatArray,
    kind: _Regions,
    verts: FloatArray | None = None,
) -> FloatArray:
    """Support function ``h_R(a)`` of the region about its item's centre: the centred
    box of half sides ``half`` (P, 2) plus the upper footprint term (disc, or polygon:
    ``kind.upper``, or per pair ``verts`` (P, V, 2) when given)."""
    out = half[:, 0] * np.abs(ax) + half[:, 1] * np.abs(ay)
    if kind.upper is None and verts is None:
        return out + kind.upper_radius * np.hypot(ax, ay)
    # K = -R(theta) F: h_K(a) = max_v -(v . R(theta)^T a).
    c, s = np.cos(heading), np.sin(heading)
    bx = c * ax + s * ay
    by = c * ay - s * ax
    if verts is not None:
        return out + np.max(-(bx[:, None] * verts[..., 0] + by[:, None] * verts[..., 1]), axis=1)
    assert kind.upper is not None
    v = kind.upper.vertices
    return out + np.max(-(bx[:, None] * v[:, 0] + by[:, None] * v[:, 1]), axis=1)


def _interval_mass(lo: FloatArray, hi: FloatArray, sd: FloatArray) -> FloatArray:
    """``P(lo <= Z sd <= hi)`` for Z standard normal, the interval widened by a few
    ulps (an upper bound up to rounding); the indicator of ``lo <= 0 <= hi`` where
    ``sd = 0``. Tail-safe: the upper tail is mirrored into the lower one."""
    slack = 8.0 * _EPS * (np.abs(lo) + np.abs(hi))
    lo, hi = lo - slack, hi + slack
    res = ((lo <= 0.0) & (hi >= 0.0)).astype(float)
    pos = sd > 0
    zl = lo[pos] / sd[pos]
    zh = hi[pos] / sd[pos]
    flip = zl > 0
    a = np.where(flip, -zh, zl)
    b = np.where(flip, -zl, zh)
    res[pos] = np.maximum(special.ndtr(b) - special.ndtr(a), 0.0)
    return res


def _box_mass(
    u: FloatArray,
    var: FloatArray,
    offset: FloatArray,
    half: FloatArray,
    heading: FloatArray,
    kind: _Regions,
    verts: FloatArray | None,
    spread: FloatArray,
) -> FloatArray:
    """Mass of the region's extent along directions ``u`` (P, 2): ``u . x`` is normal
    with variance ``var``; the region spans ``u . c + [-h_R(-u), h_R(u)]``.

    ``var`` is computed: the true variance may differ by up to ``spread^2`` (P,)
    (eigenvalues are exact to ~eps lambda_max; a true minor variance of 1e-17 came out
    0). A normal of variance ``var +- spread^2`` differs from one of ``var`` by an
    independent term of sd <= ``spread``, so the extent widened by ``8 spread`` holds
    the mass up to ``erfc(8 / sqrt 2) = 1.2e-15``, which is added."""
    m = u[:, 0] * offset[:, 0] + u[:, 1] * offset[:, 1]  # u . (mean - c)
    hi = _support(u[:, 0], u[:, 1], half, heading, kind, verts) - m + 8.0 * spread
    lo = -_support(-u[:, 0], -u[:, 1], half, heading, kind, verts) - m - 8.0 * spread
    return _interval_mass(lo, hi, np.sqrt(var)) + _TAIL_8


def _cheap_bound(
    offset: FloatArray,
    half: FloatArray,
    cov: FloatArray,
    state: IntArray,
    heading: FloatArray,
    kind: _Regions,
    swept: FloatArray | None = None,
) -> FloatArray:
    """Upper bounds (P,) of the region masses from products of two independent 1-D
    interval masses (see the module docstring). ``offset`` (P, 2) is mean - centre;
    ``swept`` (S, V, 2), when given, is each state's body-frame footprint polygon."""
    out = np.empty(offset.shape[0])
    # Eigen-decompositions (ascending) of the states that have pairs only (often few;
    # LAPACK takes one matrix at a time, so a matrix's result does not depend on the rest).
    lam, vec = np.zeros((cov.shape[0], 2)), np.zeros((cov.shape[0], 2, 2))
    used = np.unique(state)
    lam[used], vec[used] = np.linalg.eigh(cov[used])
    lam = np.maximum(lam, 0.0)
    spread_all = np.sqrt(64.0 * _EPS * lam[:, 1])  # ascending: lam[:, 1] is the largest
    for start in range(0, offset.shape[0], _CHUNK_PAIRS):
        sl = slice(start, start + _CHUNK_PAIRS)
        st, off, hf, hd = state[sl], offset[sl], half[sl], heading[sl]
        vs = None if swept is None else swept[st]
        spread = spread_all[st]
        # The principal axes of Sigma: independent projections.
        best = np.ones(off.shape[0])
        for k in (0, 1):
            best *= _box_mass(vec[st, :, k], lam[st, k], off, hf, hd, kind, vs, spread)
        # The Mahalanobis direction to the centre, a = Sigma^{-1} (c - mean), and
        # b = (c - mean)^perp: a^T Sigma b = (c - mean) . b = 0.
        # A centre within 1e-150 m of the mean has no direction worth the name (and its
        # tiny vectors would reach subnormal variances): the principal axes serve.
        ok = (lam[st, 0] * _MAX_CONDITION >= lam[st, 1]) & (lam[st, 1] > 0)
        ok &= np.hypot(off[:, 0], off[:, 1]) > 1e-150
        if ok.any():
            sto, o = st[ok], -off[ok]  # c - mean
            v, lk = vec[sto], lam[sto]
            proj = np.einsum("pij,pi->pj", v, o)  # V^T (c - mean)
            a = np.einsum("pij,pj->pi", v, proj / lk)
            b = np.column_stack([-o[:, 1], o[:, 0]])
            # Unit directions: the bound does not depend on their lengths.
            a /= np.hypot(a[:, 0], a[:, 1])[:, None]
            b /= np.hypot(b[:, 0], b[:, 1])[:, None]
            pa = np.einsum("pij,pi->pj", v, a)
            pb = np.einsum("pij,pi->pj", v, b)
            vo = None if vs is None else vs[ok]
            var_a, var_b = np.sum(pa * pa * lk, axis=1), np.sum(pb * pb * lk, axis=1)
            sp = spread[ok]
            prod = _box_mass(a, var_a, off[ok], hf[ok], hd[ok], kind, vo, sp)
            prod *= _box_mass(b, var_b, off[ok], hf[ok], hd[ok], kind, vo, sp)
            best[ok] = np.minimum(best[ok], prod)
        out[sl] = np.minimum(best, 1.0)
    return out


def _region_mass(
    offset: FloatArray,
    half: FloatArray,
    cov: FloatArray,
    heading: FloatArray,
    kind: _Regions,
    side: str,
) -> FloatArray:
    """Region integrals (P,) from outside (``side="upper"``) or inside (``"lower"``):
    ``P(x - c in Q)`` with ``x - c ~ N(offset, cov)`` and ``Q`` the region of the item
    centred at 0, half sides ``half`` (P, 2); see :func:`_region_masses`."""
    upper = np.full(offset.shape[0], side == "upper")
    return _region_masses(offset, half, cov, heading, kind, upper)


def _region_masses(
    offset: FloatArray,
    half: FloatArray,
    cov: FloatArray,
    heading: FloatArray,
    kind: _Regions,
    upper: BoolArray,
) -> FloatArray:
    """Region integrals (P,), from outside where ``upper`` (P,) and from inside elsewhere,
    as :func:`_region_mass`. A disc kind takes one vectorized call for all rows (each
    row's rounded box built on its own: ``region.p_rounded_boxes_bound``); a polygon
    footprint one call per side and distinct (item size, heading)."""
    out = np.zeros(offset.shape[0])
    if offset.shape[0] == 0:
        return out
    if kind.upper is None:
        radius = np.where(upper, kind.upper_radius, kind.lower_radius)
        sides = np.where(upper, "upper", "lower")
        return region.p_rounded_boxes_bound(offset, cov, half, radius, sides, _SEGMENTS)
    for is_up in (True, False):
        rows = np.flatnonzero(upper == is_up)
        if rows.size == 0:
            continue
        body = kind.upper if is_up else kind.lower
        assert body is not None
        keys = np.column_stack([half[rows], heading[rows]])
        values, inverse = np.unique(keys, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        for k, key in enumerate(values):
            sel = rows[inverse == k]
            hx, hy = float(key[0]), float(key[1])
            box = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
            c, s = math.cos(float(key[2])), math.sin(float(key[2]))
            turned = body.vertices @ np.array([[c, s], [-s, c]])  # rows R(theta) v
            q = region.minkowski_sum(box, -turned)
            out[sel] = region.p_convex_polygon(offset[sel], cov[sel], q)
    return out
