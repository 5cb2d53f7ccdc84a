"""A trajectory-level upper bound from consecutive-state pairs (Hunter, 1976).

Let A_{t,k} be "collision at state t with object k". For any spanning tree (or forest:
leaving edges out only loosens the bound) of the events,

    P(U_{t,k} A_{t,k}) <= sum_{t,k} P(A_{t,k}) - sum_{edges (i, j)} P(A_i and A_j)

(Hunter's bound). The edges used here are the consecutive states of one object,
(t, k)-(t+1, k): a forest of chains. Replacing P(A_{t,k}) by an upper bound U_{t,k}
and P(A_{t,k} and A_{t+1,k}) by a lower bound L_{t,k} keeps it a bound:

    P(any collision) <= min(1, sum_{t,k} U_{t,k} - sum_{k, t<T} L_{t,k}).

When every trajectory's collision times with an object form one run of consecutive
states (a pass by an obstacle), the bound with the exact pair probabilities is exact,
so its slack is that of the L (and U).

Pair lower bound
----------------
The relative positions r_t = p_t - c and r_{t+1} of a static obstacle (c drawn once)
are jointly Gaussian with moments m_t, S_t, m_{t+1}, S_{t+1} and lag covariance
C_t = Cov(r_{t+1}, r_t) = Cov(p_{t+1}, p_t) + Sigma_c. Regress r_{t+1} on r_t:

    r_{t+1} = A r_t + w,   A = C_t S_t^{-1},   w ~ N(wbar, S_w) independent of r_t,
    wbar = m_{t+1} - A m_t,   S_w = S_{t+1} - A S_t A^T.

Let K be a convex polygon contained in the collision region D (see
:func:`inner_collision_polygon`; for a disc region, :func:`pair_lower_bounds` places
most vertices on the arc where r_t's mass is) with outward unit normals n_j and offsets
b_j, and write w - wbar = S_w^{1/2} z with z ~ N(0, I) independent of r_t. Partition
the z-plane into cells C (rings eps_{i-1} <= |z| <= eps_i cut into angular sectors;
beyond the last ring nothing is claimed). For z in C, A r_t + w lies in K whenever

    r_t in G_C = K ∩ {r : (A^T n_j) . r <= b_j - n_j . wbar - h_C(S_w^{1/2} n_j), all j},

h_C the support function of C (|n'| times the largest cosine between n' and the cell's
directions, at the cell's outer radius, or its inner one if that cosine is negative).
The events {z in C, r_t in G_C} are disjoint, each makes both states collide, and z is
independent of r_t, so

    P(A_t and A_{t+1}) >= sum_C P(r_t in G_C) P(z in C),
    P(z in C) = (exp(-eps_{i-1}^2 / 2) - exp(-eps_i^2 / 2)) / (sectors of ring i).

G_C is K clipped by the half-planes (vectorized; a clipped run of vertices) and
P(r_t in G_C) the exact polygon integral of :mod:`region` (absolute error ~1e-13). With
one ring this is the bound of the brief (r_t in K ∩ (erode(K, eps) - dbar) minus
P(|delta - dbar| > eps)) improved three ways: the regression residual has a smaller
covariance than the increment delta = r_{t+1} - r_t (S_w <= Cov(delta)); the ellipse
fits it; independence turns the difference into a product (which matters for small
probabilities). Rings and sectors then follow where the residual actually goes: on
the lesson lab's two obstacles the Hunter bound is 0.367 with 4 rings, 0.292 with 3
rings x 4 sectors (the default), 0.273 with 20 cells, against 0.20 by Monte Carlo.

Grids
-----
A grid's cells are drawn once, independently of the robot. Split its possibly occupied
cells into disjoint rectangles B (runs of a row extended over the rows with the same
run); a collision with a cell of B needs some cell of B occupied (probability pi_B) and
the footprint meeting B, a certain static rectangle, so (:func:`grid_chain_bounds`)

    P(collision with the grid) <= sum_B pi_B min(1, sum_t U_{B,t} - sum_t L_{B,t}),

with the per-state upper bounds U of the rectangle's region and the pair lower bounds
L above. A wall passed over many states then counts once instead of at every state,
and so does a block of uncertain cells met by several of its cells at once (pi_B, not
the sum of its cells' p): on the lesson lab the grid's bound is 0.403 against 0.39 by
Monte Carlo (its summed per-state upper bounds: 1.27).

Floating error: K is shrunk towards its centroid by a relative 1e-9; the regression's
rounding (:func:`gaussian.regression`: S_w deflated by more than its rounding, the
half-planes tightened by the slack that covers the rounding of A r + wbar over K and the
deflated remainder, beyond which it goes with probability exp(-72)) is absorbed; and
:data:`PAIR_LOWER_BOUND_ERROR` (1e-12) is subtracted from each L.
Pairs with cond(S_t) > 1e12 (:data:`gaussian.REGRESSION_COND_MAX`: a rank-deficient
relative covariance) get L = 0, as do moving obstacles, beliefs without a lag covariance,
and shapes without an inner region
(a turning robot that does not contain its own origin).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import region
from .deadline import Deadline
from .deadline import check as check_deadline
from .errors import InvalidInputError
from .gaussian import regression
from .grid import OccupancyGrid
from .obstacles import Obstacle
from .propagation import Belief
from .region import _p_polygon_rows, minkowski_sum
from .shapes import Circle, Shape, inscribed_radius, rectangle

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = [
    "FAST",
    "GRID_CHAIN_PAIRS_PER_STEP",
    "GRID_CHAIN_SIGMAS",
    "HUNTER_METHOD",
    "PAIR_LOWER_BOUND_ERROR",
    "TIGHT",
    "PairCase",
    "grid_chain_bounds",
    "hunter_upper_bound",
    "inner_collision_polygon",
    "inner_disc_radius",
    "pair_case",
    "pair_lower_bounds",
]

HUNTER_METHOD = (
    "Hunter bound over consecutive states: Hunter's (1976) bound over the tree of "
    "consecutive states of each "
    "object, min(1, sum over states and objects of the per-state analytic values or upper "
    "bounds minus, for each static Gaussian obstacle, the sum over t of a lower bound on "
    "P(collision at t and at t+1)); the pair lower bound regresses r_t+1 on r_t (the "
    "Gaussian residual is independent of r_t), splits the residual's plane into cells and "
    "integrates r_t exactly over the part of a polygon inside the collision region that "
    "keeps r_t+1 inside it for every residual of the cell; a bound for the Gaussian "
    "belief (exact for linear models, linearized otherwise); each grid enters by the "
    "smaller of its summed per-state upper bounds and its chains: over the disjoint "
    "rectangles of its possibly occupied cells, the sum of P(some cell of the rectangle "
    "is occupied) times Hunter's bound on the footprint meeting that (certain) "
    "rectangle, plus the position's mass outside 8-sigma boxes; moving obstacles and "
    "rank-deficient relative covariances enter without pair terms"
)

#: Absolute floating allowance subtracted from every pair lower bound.
PAIR_LOWER_BOUND_ERROR = 1e-12
_SHRINK = 1e-9  # relative shrink of K towards its centroid (absorbs rounding)
_CHUNK_PAIRS = 256  # pairs per vectorized block (x cells rows)
_CHUNK_ROWS = 8192  # grid chains: (belief, rectangle, state) rows per region call
DEFAULT_EPS = (1.25, 2.25, 3.5)
DEFAULT_SEGMENTS = 20
DEFAULT_SECTORS = 4
#: Keyword presets of :func:`pair_lower_bounds`: 4 cells per pair (about a third of the
#: default's work, ~25% looser Hunter bound on the lesson lab) and 20 cells (about 2.5x
#: the work, ~7% tighter). The default has 12.
FAST: dict[str, Any] = {"segments": 16, "sectors": 1, "eps": (1.0, 2.0, 3.0, 4.5)}
TIGHT: dict[str, Any] = {"segments": 24, "sectors": 6, "eps": (1.0, 1.75, 2.5, 3.5, 5.0)}


@dataclass(frozen=True, eq=False)
class PairCase:
    """One candidate of :func:`pair_lower_bounds`: the robot's shape and whether it turns
    with its heading, and for each obstacle its shape and the relative position's
    moments, arrays (T+1, 2), (T+1, 2, 2) and the lag covariance Cov(r_{t+1}, r_t)
    (T, 2, 2), or None where there is none (a moving obstacle: no pair terms)."""

    robot_shape: Shape
    robot_turns: bool
    obstacle_shapes: list[Shape]
    relative_means: list[FloatArray]
    relative_covs: list[FloatArray]
    relative_lag_covs: list[FloatArray | None]


def pair_case(
    robot_shape: Shape,
    belief: Belief,
    obstacles: Sequence[Obstacle],
    *,
    robot_turns: bool,
    relative_means: Sequence[FloatArray] | None = None,
    relative_covs: Sequence[FloatArray] | None = None,
) -> PairCase:
    """The :class:`PairCase` of a belief against obstacles.

    For a static obstacle r_t = p_t - c: mean mu_t - c_hat, covariance Sigma_t + Sigma_c
    and lag covariance Cov(p_{t+1}, p_t) + Sigma_c (c is drawn once). A moving obstacle,
    or a belief without ``lag_cov``, gets no lag covariance.

    Parameters
    ----------
    robot_shape : Shape
    belief : Belief
        With ``lag_cov`` (T, n, n) for pair terms.
    obstacles : sequence of Obstacle
    robot_turns : bool
    relative_means, relative_covs : sequences of arrays (T+1, 2), (T+1, 2, 2), optional
        The relative moments already computed (e.g. by ``obstacles.relative_position``,
        required for moving obstacles); by default formed here for static ones.
    """
    lag = belief.position_lag_cov
    means, covs, lags = [], [], []
    for k, o in enumerate(obstacles):
        if relative_means is not None and relative_covs is not None:
            means.append(np.asarray(relative_means[k], dtype=float))
            covs.append(np.asarray(relative_covs[k], dtype=float))
        elif o.motion is None:
            means.append(belief.position_mean - o.mean)
            covs.append(belief.position_cov + o.cov)
        else:
            raise InvalidInputError(
                "a moving obstacle needs its relative moments", ("obstacles", k, "motion")
            )
        lags.append(None if (lag is None or o.motion is not None) else lag + o.cov)
    return PairCase(robot_shape, robot_turns, [o.shape for o in obstacles], means, covs, lags)


def inner_collision_polygon(
    robot_shape: Shape,
    obstacle_shape: Shape,
    *,
    robot_turns: bool,
    segments: int = DEFAULT_SEGMENTS,
) -> FloatArray | None:
    """A convex polygon contained in the collision region {r : shapes overlap}.

    The region is obstacle + (-robot) (Minkowski sum, r = robot position - obstacle
    centre). Inside it: Q + (-F) + disc(rho), with Q the obstacle's (largest) convex
    part, F the robot's if it does not turn, and rho the summed radii of the circular
    shapes (a turning polygon robot contributes its inscribed radius: it contains that
    disc whatever its heading); the disc is replaced by its inscribed regular
    ``segments``-gon (vertices on the circle), and the result is shrunk towards its
    vertex centroid by a relative 1e-9 so that rounding keeps it inside.

    Returns
    -------
    array (M, 2) or None
        Counter-clockwise vertices (m); None if nothing is a sure collision (a turning
        robot without an inscribed disc).
    """
    rho = 0.0
    parts: list[FloatArray] = []
    if isinstance(robot_shape, Circle):
        rho += robot_shape.radius
    elif robot_turns:
        inner = inscribed_radius(robot_shape)
        if not inner > 0.0:
            return None
        rho += inner
    else:
        parts.append(-robot_shape.convex_parts[0].vertices)  # point reflection keeps CCW
    if isinstance(obstacle_shape, Circle):
        rho += obstacle_shape.radius
    else:
        parts.append(obstacle_shape.convex_parts[0].vertices)
    if rho > 0.0:
        theta = 2.0 * math.pi * np.arange(segments) / segments
        parts.append(rho * np.column_stack([np.cos(theta), np.sin(theta)]))
    if not parts:
        return None
    region = parts[0]
    for p in parts[1:]:
        region = minkowski_sum(region, p)
    centre = region.mean(axis=0)
    return np.ascontiguousarray(centre + (1.0 - _SHRINK) * (region - centre))


def inner_disc_radius(robot_shape: Shape, obstacle_shape: Shape, *, robot_turns: bool) -> float:
    """Radius of a disc about r = 0 inside the collision region when the region's sure
    part is a disc (circle vs circle; a turning robot's inscribed disc vs a circle), or
    0.0 when it is not (then :func:`inner_collision_polygon` applies)."""
    if not isinstance(obstacle_shape, Circle):
        return 0.0
    if isinstance(robot_shape, Circle):
        return robot_shape.radius + obstacle_shape.radius
    if robot_turns:
        inner = inscribed_radius(robot_shape)
        return inner + obstacle_shape.radius if inner > 0.0 else 0.0
    return 0.0


def pair_lower_bounds(
    cases: Sequence[PairCase],
    *,
    upper_terms: Sequence[Sequence[FloatArray]] | None = None,
    skip_fraction: float = 0.0,
    max_pairs: int | Sequence[int] | None = None,
    eps: Sequence[float] = DEFAULT_EPS,
    sectors: int = DEFAULT_SECTORS,
    segments: int = DEFAULT_SEGMENTS,
) -> list[list[FloatArray]]:
    """Lower bounds on P(A_t and A_{t+1}) for every case, obstacle and consecutive pair.

    See the module docstring for the bound (true for the Gaussian belief, up to
    :data:`PAIR_LOWER_BOUND_ERROR` per pair). All pairs of all cases are clipped and
    integrated together (one vectorized polygon integral per call); the cost is about
    ``cells`` polygon integrals per pair (see ``eps`` and ``sectors``).

    Parameters
    ----------
    cases : sequence of PairCase
    upper_terms : sequence (per case) of sequences (per obstacle) of arrays (T+1,), optional
        Per-state upper bounds (or exact values) of the same obstacles, for skipping.
    skip_fraction : float
        With ``upper_terms``: per case, the pairs with the smallest min(U_t, U_{t+1})
        whose sum is at most ``skip_fraction`` times the case's sum of U are not
        integrated (L = 0): Hunter's bound rises by at most that fraction of the union
        bound, and the work goes to the pairs that matter.
    max_pairs : int or sequence of int (per case), optional
        With ``upper_terms``: per case, at most this many pairs are integrated, those
        of the largest min(U_t, U_{t+1}) (the others get L = 0): a cap on the work.
    eps : sequence of float
        Ring radii eps_1 < ... of the cells in the whitened residual's plane (standard
        deviations); the last bounds the residual (mass exp(-eps^2 / 2) beyond it is
        dropped).
    sectors : int
        Angular sectors of each ring carrying more than 5% of the residual's mass (the
        others get one): they let the bound follow the direction of the residual.
        Cells = sum over rings of their sectors.
    segments : int
        Vertices of the polygon inscribed in a disc (>= 8): for a disc region, placed
        two thirds within the arc where the relative position's mass is (within
        4 sigma_max / R radians of the mean's direction), the rest elsewhere; for a
        polygon rounded by a disc, uniform.

    Returns
    -------
    list of list of array (T,)
        ``[i][k][t]`` lower bound on P(collision with k at t and at t+1) for case i,
        in [0, 1]; zeros where no pair term is available or the pair was skipped.

    Raises
    ------
    InvalidInputError
        If moments have the wrong shapes or ``eps``, ``sectors``, ``segments`` or
        ``skip_fraction`` are invalid.
    """
    eps_arr = np.sort(np.asarray(eps, dtype=float))
    if eps_arr.ndim != 1 or eps_arr.size == 0 or not np.all(np.isfinite(eps_arr) & (eps_arr > 0)):
        raise InvalidInputError("eps must be a non-empty sequence of numbers > 0", ("eps",))
    if not (isinstance(segments, int) and segments >= 8):
        raise InvalidInputError(f"segments must be an integer >= 8, got {segments}", ("segments",))
    if not (isinstance(sectors, int) and sectors >= 1):
        raise InvalidInputError(f"sectors must be an integer >= 1, got {sectors}", ("sectors",))
    if not (0.0 <= skip_fraction < 1.0):
        raise InvalidInputError("skip_fraction must be in [0, 1)", ("skip_fraction",))
    caps = (
        [max_pairs] * len(cases)
        if max_pairs is None or isinstance(max_pairs, int)
        else list(max_pairs)
    )
    if len(caps) != len(cases) or not all(
        c is None or (isinstance(c, int) and c >= 0) for c in caps
    ):
        raise InvalidInputError(
            "max_pairs must be an integer >= 0, or one per case", ("max_pairs",)
        )
    out: list[list[FloatArray]] = []
    # Per selected pair: (i, k, t) and its moments; polygon rows or disc radii.
    parts: list[tuple[int, int, IntArray, FloatArray, FloatArray, FloatArray, float]] = []
    polys: dict[tuple[int, int, bool], FloatArray | None] = {}
    for i, case in enumerate(cases):
        row: list[FloatArray] = []
        chosen: list[tuple[int, IntArray, FloatArray, FloatArray, FloatArray, float]] = []
        weights: list[FloatArray] = []
        total_u = 0.0
        for k, shape in enumerate(case.obstacle_shapes):
            m = np.asarray(case.relative_means[k], dtype=float)
            s = np.asarray(case.relative_covs[k], dtype=float)
            states = m.shape[0]
            if m.ndim != 2 or m.shape[1] != 2 or s.shape != (states, 2, 2) or states < 1:
                raise InvalidInputError(
                    "relative moments must have shapes (T+1, 2) and (T+1, 2, 2)", (i, k)
                )
            row.append(np.zeros(states - 1))
            u = None
            if upper_terms is not None:
                u = np.asarray(upper_terms[i][k], dtype=float)
                if u.shape != (states,):
                    raise InvalidInputError(
                        f"upper_terms must have shape ({states},), got {u.shape}", (i, k)
                    )
                total_u += float(np.sum(u))
            lag = case.relative_lag_covs[k]
            if lag is None or states < 2:
                continue
            c = np.asarray(lag, dtype=float)
            if c.shape != (states - 1, 2, 2):
                raise InvalidInputError(
                    f"lag covariance must have shape ({states - 1}, 2, 2), got {c.shape}", (i, k)
                )
            radius = inner_disc_radius(case.robot_shape, shape, robot_turns=case.robot_turns)
            if radius == 0.0:
                key = (id(case.robot_shape), id(shape), case.robot_turns)
                if key not in polys:
                    polys[key] = inner_collision_polygon(
                        case.robot_shape, shape, robot_turns=case.robot_turns, segments=segments
                    )
                if polys[key] is None:
                    continue
            t = np.arange(states - 1)
            chosen.append((k, t, m, s, c, radius))
            weights.append(np.zeros(t.size) if u is None else np.minimum(u[:-1], u[1:]))
        if chosen and upper_terms is not None:
            w_all = np.concatenate(weights)
            order = np.argsort(w_all, kind="stable")
            skip = np.zeros(w_all.size, dtype=bool)
            skip[order] = np.cumsum(w_all[order]) <= skip_fraction * total_u
            skip |= w_all <= 0.0  # a pair with a state of probability 0
            cap = caps[i]
            if cap is not None and np.count_nonzero(~skip) > cap:
                skip[order[: w_all.size - cap]] = True  # all but the largest
            ends = np.cumsum([t.size for _, t, *_ in chosen])[:-1]
            chosen = [
                (k, t[~sk], m, s, c, radius)
                for (k, t, m, s, c, radius), sk in zip(chosen, np.split(skip, ends), strict=True)
            ]
        for k, t, m, s, c, radius in chosen:
            if t.size:
                parts.append((i, k, t, m, s, c, radius))
        out.append(row)
    if not parts:
        return out
    m0 = np.concatenate([m[t] for _, _, t, m, *_ in parts])
    s0 = np.concatenate([s[t] for _, _, t, _, s, *_ in parts])
    m1 = np.concatenate([m[t + 1] for _, _, t, m, *_ in parts])
    s1 = np.concatenate([s[t + 1] for _, _, t, _, s, *_ in parts])
    c0 = np.concatenate([c[t] for _, _, t, _, _, c, _ in parts])
    radii = np.concatenate([np.full(t.size, radius) for _, _, t, *_, radius in parts])
    fixed = [
        polys[id(cases[i].robot_shape), id(cases[i].obstacle_shapes[k]), cases[i].robot_turns]
        for i, k, *_, radius in parts
        if radius == 0.0
    ]
    width = max([segments] + [p.shape[0] for p in fixed if p is not None])
    poly = np.empty((m0.shape[0], width, 2))
    disc = radii > 0.0
    if np.any(disc):
        poly[disc] = _disc_polygons(radii[disc], m0[disc], s0[disc], segments, width)
    start = 0
    for i, k, t, *_, radius in parts:
        if radius == 0.0:
            key = (id(cases[i].robot_shape), id(cases[i].obstacle_shapes[k]), cases[i].robot_turns)
            p = polys[key]
            assert p is not None
            poly[start : start + t.size] = _pad(p[None], width)[0]
        start += t.size
    # Chunks of pairs bound the memory of the (pair, cell) rows.
    values = np.concatenate(
        [
            _pair_bounds(
                m0[j : j + _CHUNK_PAIRS],
                s0[j : j + _CHUNK_PAIRS],
                m1[j : j + _CHUNK_PAIRS],
                s1[j : j + _CHUNK_PAIRS],
                c0[j : j + _CHUNK_PAIRS],
                poly[j : j + _CHUNK_PAIRS],
                eps_arr,
                sectors,
            )
            for j in range(0, m0.shape[0], _CHUNK_PAIRS)
        ]
    )
    ends = np.cumsum([t.size for _, _, t, *_ in parts])[:-1]
    for (i, k, t, *_), value in zip(parts, np.split(values, ends), strict=True):
        out[i][k][t] = value
    return out


def _disc_polygons(
    radius: FloatArray, mean: FloatArray, cov: FloatArray, segments: int, width: int
) -> FloatArray:
    """Polygons (N, width, 2) inscribed in the discs of ``radius`` (N,) about 0: vertices
    on the circle (shrunk by a relative 1e-9), two thirds of ``segments`` spread over the
    arc within 4 sigma_max / R of the mean's direction, the rest over the other arc;
    padded to ``width`` by repeating the last vertex."""
    n = radius.size
    dense = (2 * segments) // 3
    sparse = segments - dense
    sigma = np.sqrt(np.maximum(np.linalg.eigvalsh(cov)[:, -1], 0.0))
    half = np.minimum(4.0 * sigma / radius, math.pi * dense / segments)
    centre = np.arctan2(mean[:, 1], mean[:, 0])
    # dense + 1 vertices over [centre - half, centre + half], sparse - 1 strictly inside
    # the remaining arc.
    f_dense = np.linspace(-1.0, 1.0, dense + 1)
    f_sparse = np.arange(1, sparse) / sparse
    ang = np.concatenate(
        [
            centre[:, None] + half[:, None] * f_dense,
            centre[:, None] + half[:, None] + (2.0 * math.pi - 2.0 * half)[:, None] * f_sparse,
        ],
        axis=1,
    )
    r = (1.0 - _SHRINK) * radius[:, None]
    out = np.empty((n, width, 2))
    out[:, :segments, 0] = r * np.cos(ang)
    out[:, :segments, 1] = r * np.sin(ang)
    out[:, segments:] = out[:, segments - 1 : segments]
    return out


def hunter_upper_bound(
    upper_terms: Sequence[FloatArray], pair_terms: Sequence[FloatArray | None]
) -> float:
    """Hunter's bound on P(any collision) over the chains of consecutive states.

    ``min(1, sum_k sum_t U_{t,k} - sum_k sum_t min(L_{t,k}, U_{t,k}, U_{t+1,k}))``: the
    pair terms of object k are capped by its per-state upper bounds (a pair probability
    is at most either state's), which keeps them lower bounds and each chain's
    contribution at least its largest U.

    Parameters
    ----------
    upper_terms : sequence of arrays (T_k + 1,)
        Per object (obstacle or grid), the per-state exact values or upper bounds.
    pair_terms : sequence of arrays (T_k,) or None
        Per object, in the order of ``upper_terms`` (it may be shorter: missing objects
        have no pair terms), TRUE lower bounds on P(A_t and A_{t+1}); None or zeros
        where there are none.

    Returns
    -------
    float
        The bound in [0, 1]; 0 without objects.
    """
    if len(pair_terms) > len(upper_terms):
        raise InvalidInputError("more pair terms than objects", ("pair_terms",))
    total = 0.0
    for k, u_raw in enumerate(upper_terms):
        u = np.asarray(u_raw, dtype=float)
        if u.ndim != 1:
            raise InvalidInputError(f"upper_terms[{k}] must have shape (T+1,)", ("upper_terms", k))
        total += float(np.sum(u))
        pair = pair_terms[k] if k < len(pair_terms) else None
        if pair is None or u.size < 2:
            continue
        lo = np.asarray(pair, dtype=float)
        if lo.shape != (u.size - 1,):
            raise InvalidInputError(
                f"pair_terms[{k}] must have shape ({u.size - 1},), got {lo.shape}",
                ("pair_terms", k),
            )
        total -= float(np.sum(np.clip(np.minimum(lo, np.minimum(u[:-1], u[1:])), 0.0, None)))
    return float(min(1.0, max(0.0, total)))


# --------------------------------------------------------------------------- grids

#: A state's position box for the grid chains: mean +- this many standard deviations per
#: axis; a position outside has probability at most 2 erfc(k / sqrt 2) = 2.5e-15.
GRID_CHAIN_SIGMAS = 8.0
#: Pair terms integrated per belief and grid, per step (those of the largest weight; the
#: rest get none): the cost model counts this many.
GRID_CHAIN_PAIRS_PER_STEP = 2


def grid_chain_bounds(
    grid: OccupancyGrid,
    robot_shape: Shape,
    beliefs: Sequence[Belief],
    *,
    robot_turns: bool,
    skip_fraction: float = 0.0,
    deadline: Deadline | None = None,
) -> list[float]:
    """Upper bounds on P(collision with the grid at some state) of each belief.

    The possibly occupied cells are split into disjoint rectangles B
    (:attr:`OccupancyGrid.occupied_blocks`), each with ``pi_B = P(some cell of B is
    occupied)``. The cells are drawn once and independently of the robot, and meeting a
    cell of B is meeting B, so with E_B = "some cell of B occupied" and M_{B,t} = "the
    footprint meets B at state t",

        P(collision at some t) <= sum_B pi_B P(U_t M_{B,t})
                               <= sum_B pi_B min(1, sum_t U_{B,t} - sum_t L_{B,t}),

    Hunter's bound per rectangle, where M_{B,t} is the event of a certain static
    rectangle obstacle: U from :func:`obstacles.analytic_collision` (exact or an upper
    bound) and L from :func:`pair_lower_bounds`. A rectangle enters only at the states
    whose box ``mean +- k sd`` (k = :data:`GRID_CHAIN_SIGMAS`, per axis), widened by the
    footprint's bounding radius and a cell, meets it; meeting it at any other state needs
    the position outside its box, which adds ``2 erfc(k / sqrt 2)`` for each state with a
    rectangle left out. A wall passed over many states counts once, where the sum of
    per-state bounds counts it at every state.

    Parameters
    ----------
    grid : OccupancyGrid
    robot_shape : Shape
    beliefs : sequence of Belief
        One per candidate, with ``lag_cov`` for pair terms (without, the bound is the
        per-rectangle union bound, still capped at pi_B each).
    robot_turns : bool
        Whether the footprint turns with a random heading (then its bounding disc).
    skip_fraction : float
        As in :func:`pair_lower_bounds`, per belief; at most
        :data:`GRID_CHAIN_PAIRS_PER_STEP` T pairs are integrated per belief.
    deadline : Deadline, optional
        Checked between beliefs and between chunks of rows (the rectangles near a
        belief, and so the work, are known only from it).

    Returns
    -------
    list of float
        Per belief, a bound in [0, 1] for the Gaussian belief.
    """
    blocks, p_any = grid.occupied_blocks
    out = [0.0] * len(beliefs)
    if blocks.shape[0] == 0 or not beliefs:
        return out
    h = grid.resolution
    # Each block's centre and half sides in the grid frame (for the upper bounds widened
    # by a relative 1e-12: rounding must not shrink it), and as a world-frame rectangle
    # for the pair terms (whose inner polygons are shrunk instead).
    sides = h * (blocks[:, 2:] - blocks[:, :2])
    half = 0.5 * sides * (1.0 + 1e-12)
    centre = 0.5 * h * (blocks[:, :2] + blocks[:, 2:])
    world_centre = grid.from_grid_frame(centre)
    reach = robot_shape.bounding_radius
    tail = float(2.0 * math.erfc(GRID_CHAIN_SIGMAS / math.sqrt(2.0)))
    signs = np.array([[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]])
    rot = grid.rotation  # grid-frame offsets = rot @ world offsets
    rows: list[tuple[int, IntArray, IntArray]] = []  # per belief: blocks, (block, state) pairs
    tails = []
    for belief in beliefs:
        check_deadline(deadline)
        mean, cov = belief.position_mean, belief.position_cov
        box = GRID_CHAIN_SIGMAS * np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2), 0.0))
        box = box + reach
        # The box's corners in the grid frame, then the cells its bounding box meets
        # (one more on each side: touching counts, and rounding).
        local = grid.to_grid_frame(mean[:, None, :] + signs[None] * box[:, None, :])
        lo = np.floor(local.min(axis=1) / h) - 1.0
        hi = np.floor(local.max(axis=1) / h) + 1.0
        meets = (
            (blocks[:, None, 0] <= hi[None, :, 0])
            & (blocks[:, None, 2] - 1 >= lo[None, :, 0])
            & (blocks[:, None, 1] <= hi[None, :, 1])
            & (blocks[:, None, 3] - 1 >= lo[None, :, 1])
        )  # (B, T+1)
        tails.append(tail * float(np.count_nonzero(~meets.all(axis=0))))
        b, t = np.nonzero(meets)
        rows.append((mean.shape[0], b, t))
    # Per-state upper bounds of every (belief, block, state) row in one call.
    mean_rows = np.concatenate(
        [
            grid.to_grid_frame(bl.position_mean[t]) - centre[b]
            for bl, (_, b, t) in zip(beliefs, rows, strict=True)
        ]
    )
    cov_rows = np.concatenate(
        [rot @ bl.position_cov[t] @ rot.T for bl, (_, b, t) in zip(beliefs, rows, strict=True)]
    )
    half_rows = np.concatenate([half[b] for _, b, _ in rows])
    # In chunks: bounded temporaries, and the deadline between them (a wide belief over
    # a scattered grid meets thousands of rectangles at every state).
    parts = []
    for j in range(0, mean_rows.shape[0], _CHUNK_ROWS):
        check_deadline(deadline)
        rows_j = slice(j, j + _CHUNK_ROWS)
        parts.append(
            _block_uppers(
                robot_shape,
                robot_turns,
                grid,
                mean_rows[rows_j],
                cov_rows[rows_j],
                half_rows[rows_j],
            )
        )
    values = np.concatenate(parts) if parts else np.zeros(0)
    cases, uppers, chosen = [], [], []
    start = 0
    for belief, (states, b, t) in zip(beliefs, rows, strict=True):
        kept, index = np.unique(b, return_inverse=True)
        u = np.zeros((kept.size, states))
        u[index, t] = values[start : start + b.size]
        start += b.size
        shapes: list[Shape] = [rectangle(sides[k, 0], sides[k, 1], grid.yaw) for k in kept]
        mean, cov = belief.position_mean, belief.position_cov
        lag = belief.position_lag_cov
        cases.append(
            PairCase(
                robot_shape,
                robot_turns,
                shapes,
                [mean - world_centre[k] for k in kept],
                [cov] * kept.size,
                [lag] * kept.size,
            )
        )
        uppers.append(list(u))
        chosen.append(kept)
    check_deadline(deadline)
    pairs = pair_lower_bounds(
        cases,
        upper_terms=uppers,
        skip_fraction=skip_fraction,
        max_pairs=[GRID_CHAIN_PAIRS_PER_STEP * (states - 1) for states, _, _ in rows],
    )
    for i, (kept, terms, lower) in enumerate(zip(chosen, uppers, pairs, strict=True)):
        chains = [hunter_upper_bound([u], [lo]) for u, lo in zip(terms, lower, strict=True)]
        total = float(np.dot(p_any[kept], chains)) if kept.size else 0.0
        out[i] = min(1.0, total + tails[i])
    return out


def _block_uppers(
    robot_shape: Shape,
    robot_turns: bool,
    grid: OccupancyGrid,
    mean: FloatArray,
    cov: FloatArray,
    half: FloatArray,
) -> FloatArray:
    """Upper bounds (N,) on P(the footprint meets the centred box of half sides ``half``
    (N, 2)) for positions ~ N(mean, cov) relative to its centre, in the grid frame: the
    box rounded by the robot's radius (a turning polygon: its bounding radius), or, for
    a polygon that does not turn, the box plus the reflected hull (exact)."""
    if mean.shape[0] == 0:
        return np.zeros(0)
    if isinstance(robot_shape, Circle) or robot_turns:
        radius = robot_shape.bounding_radius
        return region.p_rounded_boxes_bound(mean, cov, half, radius, "upper")
    hull = robot_shape.hull.vertices @ grid.rotation.T  # the footprint in the grid's axes
    polys = {}
    for key in np.unique(half, axis=0):
        corner = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * key
        polys[tuple(key)] = region.minkowski_sum(corner, -hull)
    width = max(p.shape[0] for p in polys.values())
    vertices = np.stack([_pad(polys[tuple(k)][None], width)[0] for k in half])
    return region.p_convex_polygons(mean, cov, vertices)


# --------------------------------------------------------------------------- internals


def _pad(poly: FloatArray, width: int) -> FloatArray:
    """Polygons (N, M, 2) padded to (N, width, 2) by repeating the last vertex."""
    if poly.shape[1] == width:
        return poly
    extra = np.broadcast_to(poly[:, -1:], (poly.shape[0], width - poly.shape[1], 2))
    return np.concatenate([poly, extra], axis=1)


def _pair_bounds(
    m0: FloatArray,
    s0: FloatArray,
    m1: FloatArray,
    s1: FloatArray,
    c: FloatArray,
    poly: FloatArray,
    eps: FloatArray,
    sectors: int,
) -> FloatArray:
    """The pair lower bounds (N,) for rows of moments and inner polygons (N, M, 2)."""
    n = m0.shape[0]
    # Rounding of A and wbar moves A r + wbar by at most the slack for r in K; plus |e|.
    reach = np.max(np.hypot(*np.moveaxis(poly - m0[:, None], -1, 0)), axis=1)
    reg = regression(m0, s0, m1, s1, c, reach)
    amat, wbar, well = reg.amat, reg.wbar, reg.usable
    w_val, w_vec = reg.eigenvalues, reg.eigenvectors
    s0 = 0.5 * (s0 + s0.transpose(0, 2, 1))

    # Half-planes of K: outward unit normals and offsets (N, M).
    e = np.roll(poly, -1, axis=1) - poly
    length = np.hypot(e[..., 0], e[..., 1])
    nrm = np.stack([e[..., 1], -e[..., 0]], axis=-1) / np.where(length > 0, length, 1.0)[..., None]
    off = np.einsum("nmj,nmj->nm", nrm, poly)
    keep_edge = length > 0.0
    mu = reg.slack
    # n' = S_w^{1/2} n: the whitened residual z = S_w^{-1/2} (w - wbar) is N(0, I), and
    # the support of a cell C of z-space in direction n is h_C(n') (|n'| times the
    # largest cosine reached in the cell, at its outer or, if negative, inner radius).
    root = (w_vec * np.sqrt(w_val)[:, None, :]) @ w_vec.transpose(0, 2, 1)
    n_white = np.einsum("nij,nmj->nmi", root, nrm)
    n_len = np.hypot(n_white[..., 0], n_white[..., 1])
    n_ang = np.mod(np.arctan2(n_white[..., 1], n_white[..., 0]), 2.0 * math.pi)
    normal_a = np.einsum("nji,nmj->nmi", amat, nrm)  # A^T n_j
    base = off - np.einsum("nmj,nj->nm", nrm, wbar) - mu[:, None]

    # Cells: rings eps_{j-1} <= |z| <= eps_j times ``sectors`` equal angular sectors; the
    # events {z in cell, r_t in G_cell} are disjoint and each makes both states collide,
    # and z is independent of r_t: L = sum over cells of P(G_cell) P(z in cell).
    levels = np.sort(eps)
    cdf = -np.expm1(-0.5 * levels * levels)
    ring_mass = np.diff(np.concatenate([[0.0], cdf]))
    per_ring = np.where(ring_mass > 0.05, sectors, 1)
    outer_r = np.repeat(levels, per_ring)
    inner_r = np.repeat(np.concatenate([[0.0], levels[:-1]]), per_ring)
    weight = np.repeat(ring_mass / per_ring, per_ring)
    span_r = np.repeat(2.0 * math.pi / per_ring, per_ring)
    lo_ang = np.concatenate([np.arange(q) * (2.0 * math.pi / q) for q in per_ring])
    cells = outer_r.size
    idx = np.flatnonzero(well)
    best = np.zeros(n)
    if idx.size == 0:
        return best
    # Rows (pair, cell), all clipped and integrated at once.
    span = span_r[None, :, None]
    rel = np.mod(n_ang[idx, None, :] - lo_ang[None, :, None], 2.0 * math.pi)
    cosine = np.where(rel <= span, 1.0, np.maximum(np.cos(rel), np.cos(rel - span)))
    radius = np.where(cosine > 0.0, outer_r[None, :, None], inner_r[None, :, None])
    bound = (base[idx, None, :] - n_len[idx, None, :] * radius * cosine).reshape(-1, base.shape[1])
    rows = np.repeat(idx, cells)
    g, nonempty = poly[rows], np.ones(rows.size, dtype=bool)
    for j in range(poly.shape[1]):
        edge = keep_edge[rows, j]
        g, ok = _clip(
            g, np.where(edge[:, None], normal_a[rows, j], 0.0), np.where(edge, bound[:, j], 0.0)
        )
        nonempty &= ok
    g = _compact(g)
    p = np.zeros(rows.size)
    area = _area(g)
    size = np.max(np.ptp(g, axis=1), axis=1)
    good = nonempty & (area > 1e-12 * size * size)
    if np.any(good):
        p[good] = _p_polygon_rows(m0[rows[good]], s0[rows[good]], g[good])
    best[idx] = (p.reshape(idx.size, cells) * weight).sum(axis=1)
    return np.clip(best - PAIR_LOWER_BOUND_ERROR, 0.0, 1.0)


def _clip(v: FloatArray, normal: FloatArray, limit: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Convex polygons (N, W, 2) clipped to {x : normal . x <= limit}.

    The vertices inside form one cyclic run (convexity); the clipped polygon is the
    entry point, the run and the exit point. Where rounding splits the run, the first
    run is kept: the result is then a (smaller) convex polygon inside the true one, all
    of whose vertices lie in both the polygon and the half-plane (up to rounding). Rows
    are padded by repeated vertices; returns the rows (N, W', 2), W' <= W + 1, and
    whether each is non-empty (N,); an empty row becomes a single repeated point.
    """
    n, w = v.shape[:2]
    s = np.einsum("nwj,nj->nw", v, normal) - limit[:, None]
    inside = s <= 0.0
    full = np.all(inside, axis=1)
    start = inside & ~np.roll(inside, 1, axis=1)
    nonempty = full | np.any(start, axis=1)
    s0 = np.argmax(start, axis=1)
    ring = (s0[:, None] + np.arange(w)[None, :]) % w
    run_in = np.take_along_axis(inside, ring, axis=1)
    run = np.where(full, w, np.argmin(run_in, axis=1))  # length of the first run
    partial = nonempty & ~full
    rows = np.arange(n)

    def crossing(j0: FloatArray) -> FloatArray:
        """Point where the edge from vertex j0 to j0 + 1 meets the line."""
        j1 = (j0 + 1) % w
        a, b = s[rows, j0], s[rows, j1]
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(partial, a / np.where(partial, a - b, 1.0), 0.0)
        return v[rows, j0] + f[:, None] * (v[rows, j1] - v[rows, j0])

    x_in = crossing((s0 - 1) % w)
    x_out = crossing((s0 + run - 1) % w)
    width = w if not np.any(partial) else max(w, int(run[partial].max()) + 2)
    j = np.arange(width)[None, :]
    # Partial rows: entry, run, exit, then the exit repeated; full rows: v padded.
    idx = np.where(full[:, None], np.minimum(j, w - 1), (s0[:, None] + j - 1) % w)
    out = np.take_along_axis(v, idx[..., None], axis=1)
    first = partial[:, None] & (j == 0)
    last = partial[:, None] & (j > run[:, None])
    out = np.where(first[..., None], x_in[:, None], out)
    out = np.where(last[..., None], x_out[:, None], out)
    # An empty row collapses to one point (area 0 from here on).
    out = np.where(nonempty[:, None, None], out, out[:, :1])
    return out, nonempty


def _compact(v: FloatArray) -> FloatArray:
    """Padded polygons (N, W, 2) without their exact repeats of the previous vertex (the
    integration's work grows with the vertex count), padded again to the new width."""
    w = v.shape[1]
    keep = np.any(v != np.roll(v, 1, axis=1), axis=2)
    keep[~np.any(keep, axis=1), 0] = True  # a single point stays
    count = np.count_nonzero(keep, axis=1)
    width = int(count.max())
    if width == w:
        return v
    order = np.argsort(~keep, axis=1, kind="stable")[:, :width]
    out = np.take_along_axis(v, order[..., None], axis=1)
    fill = np.arange(width)[None, :] >= count[:, None]
    return np.where(fill[..., None], out[:, :1], out)


def _area(v: FloatArray) -> FloatArray:
    """Signed areas (N,) of padded polygons (N, W, 2)."""
    nxt = np.roll(v, -1, axis=1)
    return 0.5 * np.sum(v[..., 0] * nxt[..., 1] - v[..., 1] * nxt[..., 0], axis=1)
