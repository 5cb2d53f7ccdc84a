"""A trajectory-level lower bound from pairs of states (de Caen, 1997; Dawson and Sankoff,
1967).

Let A_i be "collision at state t_i with static Gaussian obstacle k_i" for events i of a
set S. For any S, P(any collision) >= P(U_{i in S} A_i), and

    de Caen:          P(U A_i) >= sum_i P(A_i)^2 / sum_j P(A_i and A_j),
    Dawson-Sankoff:   P(U A_i) >= 2 S_1 / (k + 1) - 2 S_2 / (k (k + 1)),
                      k = 1 + floor(2 S_2 / S_1),

with S_1 = sum_i P(A_i) and S_2 = sum_{i<j} P(A_i and A_j) (each valid for any integer
k >= 1). Both rise with every P(A_i) and fall with every P(A_i and A_j), so they stay
lower bounds with a lower bound L_i in place of P(A_i) (the exact disc integral, or a
per-state lower bound) and an upper bound V_ij in place of P(A_i and A_j). (Kounias's
inequality, sum_i P(A_i) - max_j sum_{i != j} P(A_i and A_j), is an *upper* bound: a
star-shaped case of Hunter's.)

Pair upper bound
----------------
The collision regions are contained in discs about r = 0 of radius rho = the robot's
bounding radius + the obstacle's. The relative positions r_i = p_{t_i} - c_{k_i} and
r_j are jointly Gaussian (Cov(r_j, r_i) = Cov(p_{t_j}, p_{t_i}), plus Sigma_c for the
same obstacle, drawn once). Regress r_j = A r_i + w, w ~ N(wbar, S_w) independent of r_i
(:func:`gaussian.regression`). Cover the disc of r_i by cells Q (the regular polygon
circumscribed about it, cut into sectors and by nested polygons: trapezoids); for r_i in
Q, r_j in disc(rho_j) needs w within rho_j + max_{v in Q} |A (v - c_Q)| of -A c_Q, so

    P(A_i and A_j) <= sum_Q P(r_i in Q) P(|w + A c_Q| <= rho_j + max_v |A (v - c_Q)|),

both factors exact (polygon and disc integrals), plus the regression's rounding slack
and 1e-12 per cell for the integrals' absolute error; the cells of least mass, together
at most 5% of a pair's, take the strip |n . u| <= radius about the second disc (a
superset) in place of its disc integral. Both orders (i on j, j on i) are tried and the
smaller kept, and V_ij is at most min(U_i, U_j), which is also all a pair gets where
min(U_i, U_j) is below 1e-3 of the largest L, or where Cov(p_t, p_s) is not known (a
closed-loop robot's belief carries only consecutive lag covariances).

Choice of S: a pool of up to :data:`POOL` events with L_i > 0, round by round: each
obstacle's largest first, then each one's next (an obstacle's states at least
:data:`SPACING` steps, or a quarter of its support, apart); then, from the largest, the
event that raises the better of the two bounds most is added, until none does. The
bound is the largest of that and the largest single L_i (the bound of S = {i}).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .disc import p_disc
from .gaussian import regression
from .grid.bounds import _interval_mass
from .obstacles import Obstacle
from .propagation import Belief, position_cross_covs
from .region import p_convex_polygons
from .shapes import Shape, bounding_radius

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = [
    "PAIRWISE_LOWER_METHOD",
    "POOL",
    "SPACING",
    "pair_upper_bounds",
    "pairwise_lower_bound",
    "union_lower_bound",
]

#: Events considered per candidate (pairs: POOL (POOL - 1) / 2, each 2 x CELLS integrals).
POOL = 12
#: An obstacle's events in the pool are at least this many states apart (neighbours
#: overlap the most and add the least).
SPACING = 2
#: ... or its support (states within 1e-3 of its largest term) over this.
_PER_SUPPORT = 4
#: Ring radii (fractions of rho) and sectors of the cells covering the first disc.
_RINGS = (0.0, 0.6, 0.85, 1.0)
_SECTORS = 12
#: Absolute allowance per cell for the polygon integral's error.
_CELL_ERROR = 1e-12
_DISC_RTOL = 1e-9  # p_disc's tested relative accuracy
_EPS = float(np.finfo(float).eps)
_TAIL_72 = 1e-31  # > exp(-72): the regression remainder's chance of exceeding its slack
_LIGHT = 0.05  # fraction of a pair's cell mass bounded by a strip, not a disc integral

PAIRWISE_LOWER_METHOD = (
    "pairwise lower bound: the larger of de Caen's (1997) and Dawson and Sankoff's (1967) "
    "bounds on P(collision at some state of a set S of (state, static Gaussian obstacle) "
    "events), with the per-state exact probabilities or lower bounds and upper bounds on "
    "P(collision at both states of a pair) (the joint Gaussian of the two relative "
    "positions, the second regressed on the first, the first's disc covered by cells, "
    "each cell's exact mass times the second's disc mass, exact or, for the lightest 5% "
    "of the cells' mass, bounded by a strip, for the worst point of the cell; the smaller "
    "of the two per-state terms where that is below 1e-3 of the largest or the two "
    "states' cross-covariance is not known), S chosen greedily from up to 12 events; at "
    "least the largest single exact per-step probability or per-step lower bound (a "
    "grid's by its true lower bound); a bound for the Gaussian belief (exact for linear "
    "models, linearized otherwise)"
)


def _cells() -> FloatArray:
    """(Q, 4, 2) trapezoids tiling the regular polygon circumscribed about the unit disc:
    its sectors cut by the nested polygons whose apothems are the ring radii (disjoint
    cells, their union 1.02 times the disc's area with 12 sectors)."""
    step = 2.0 * math.pi / _SECTORS
    lo = (np.arange(_SECTORS) - 0.5) * step  # sector 0 centred on the x axis
    hi = lo + step
    scale = 1.0 / math.cos(0.5 * step)  # vertex radius of a polygon of apothem 1
    out = []
    for inner, outer in itertools.pairwise(_RINGS):
        a, b = inner * scale, outer * scale
        quad = np.stack(
            [
                np.column_stack([a * np.cos(lo), a * np.sin(lo)]),
                np.column_stack([b * np.cos(lo), b * np.sin(lo)]),
                np.column_stack([b * np.cos(hi), b * np.sin(hi)]),
                np.column_stack([a * np.cos(hi), a * np.sin(hi)]),
            ],
            axis=1,
        )
        out.append(quad)
    return np.concatenate(out)


_UNIT_CELLS = _cells()
_UNIT_REACH = float(np.max(np.hypot(_UNIT_CELLS[..., 0], _UNIT_CELLS[..., 1])))  # vertex radius


def pair_upper_bounds(
    mean_i: FloatArray,
    cov_i: FloatArray,
    mean_j: FloatArray,
    cov_j: FloatArray,
    cross: FloatArray,
    radius_i: FloatArray,
    radius_j: FloatArray,
) -> FloatArray:
    """Upper bounds on P(|r_i| <= rho_i and |r_j| <= rho_j) for N pairs of jointly
    Gaussian planar vectors (see the module docstring).

    Parameters
    ----------
    mean_i, mean_j : arrays (N, 2)
        Means of r_i and r_j (m).
    cov_i, cov_j : arrays (N, 2, 2)
        Their covariances (m^2), PSD.
    cross : array (N, 2, 2)
        Cov(r_j, r_i) (m^2).
    radius_i, radius_j : arrays (N,)
        Disc radii rho (m), > 0.

    Returns
    -------
    ndarray (N,)
        In [0, 1]; the smaller of the two orders of conditioning.
    """
    args = [np.asarray(a, dtype=float) for a in (mean_i, cov_i, mean_j, cov_j, cross)]
    rho_i, rho_j = (np.asarray(r, dtype=float) for r in (radius_i, radius_j))
    n = args[0].shape[0]
    shapes = [(n, 2), (n, 2, 2), (n, 2), (n, 2, 2), (n, 2, 2)]
    for a, shape in zip(args, shapes, strict=True):
        if a.shape != shape:
            raise ValueError(f"pair moments must have shapes {shapes}, got {a.shape}")
    if rho_i.shape != (n,) or rho_j.shape != (n,) or not np.all((rho_i > 0) & (rho_j > 0)):
        raise ValueError(f"radii must have shape ({n},) and be > 0")
    m_i, s_i, m_j, s_j, c = args
    forward = _conditioned(m_i, s_i, m_j, s_j, c, rho_i, rho_j)
    backward = _conditioned(m_j, s_j, m_i, s_i, c.transpose(0, 2, 1), rho_j, rho_i)
    return np.minimum(forward, backward)


def _conditioned(
    m0: FloatArray,
    s0: FloatArray,
    m1: FloatArray,
    s1: FloatArray,
    c: FloatArray,
    rho0: FloatArray,
    rho1: FloatArray,
) -> FloatArray:
    """The bound with r1 regressed on r0 (c = Cov(r1, r0)), rows (N,)."""
    n, q = m0.shape[0], _UNIT_CELLS.shape[0]
    out = np.ones(n)
    if n == 0:
        return out
    # Sector 0 faces the mean: the polygon touches the disc there, where the mass of a
    # mean outside the disc is. The cover is grown by 16 ulps of the lengths in play:
    # the rounded vertices (and the polygon integral's offsets from the mean) would
    # otherwise cut a sliver off the disc just where a concentrated mass sits.
    angle = np.arctan2(m0[:, 1], m0[:, 0])
    cover = rho0 * (1.0 + 16.0 * _EPS) + 16.0 * _EPS * np.hypot(*m0.T)
    cos, sin = cover * np.cos(angle), cover * np.sin(angle)
    x, y = _UNIT_CELLS[..., 0], _UNIT_CELLS[..., 1]
    verts = np.stack(
        [
            cos[:, None, None] * x - sin[:, None, None] * y,
            sin[:, None, None] * x + cos[:, None, None] * y,
        ],
        axis=-1,
    )  # (N, Q, 4, 2)
    reach = np.hypot(*m0.T) + cover * _UNIT_REACH
    reg = regression(m0, s0, m1, s1, c, reach)
    good = np.flatnonzero(reg.usable)
    if good.size == 0:
        return out
    v = verts[good]
    centre = v.mean(axis=2)  # (G, Q, 2)
    amat = reg.amat[good]
    spread = np.max(
        np.hypot(*np.moveaxis(np.einsum("gij,gqvj->gqvi", amat, v - centre[:, :, None]), -1, 0)),
        axis=2,
    )
    s0g = 0.5 * (s0[good] + s0[good].transpose(0, 2, 1))
    mass = p_convex_polygons(
        np.repeat(m0[good], q, axis=0), np.repeat(s0g, q, axis=0), v.reshape(-1, 4, 2)
    )
    mass = np.minimum(mass.reshape(-1, q) + _CELL_ERROR, 1.0)
    shift = reg.wbar[good][:, None, :] + np.einsum("gij,gqj->gqi", amat, centre)
    radius = rho1[good][:, None] + spread + reg.slack[good][:, None]
    # The cells of least mass, together at most _LIGHT of the pair's, take the strip
    # |n . u| <= radius along the direction n of their mean (a superset of the disc) in
    # place of the disc integral: much of the work, little of the bound.
    order = np.argsort(mass, axis=1, kind="stable")
    light = np.zeros(mass.shape, dtype=bool)
    cumulative = np.cumsum(np.take_along_axis(mass, order, 1), 1)
    np.put_along_axis(light, order, cumulative <= _LIGHT * mass.sum(1)[:, None], 1)
    heavy = ~light
    cov = np.broadcast_to(reg.cov[good][:, None], (*mass.shape, 2, 2))
    hit = _strip_bound(shift, cov, radius)
    hit[heavy] = p_disc(shift[heavy], cov[heavy], radius[heavy]) * (1.0 + _DISC_RTOL)
    hit = np.minimum(hit + _TAIL_72, 1.0)  # the regression's remainder beyond its slack
    total = (mass * hit).sum(1)
    out[good] = np.minimum(total, 1.0)
    return out


def _strip_bound(mean: FloatArray, cov: FloatArray, radius: FloatArray) -> FloatArray:
    """P(|n . u| <= radius) >= P(|u| <= radius) for u ~ N(mean, cov), n along the mean
    (any unit n would do), elementwise over the leading axes."""
    dist = np.hypot(mean[..., 0], mean[..., 1])
    safe = np.where(dist > 0.0, dist, 1.0)
    nx, ny = np.where(dist > 0.0, mean[..., 0] / safe, 1.0), mean[..., 1] / safe
    var = nx * nx * cov[..., 0, 0] + 2.0 * nx * ny * cov[..., 0, 1] + ny * ny * cov[..., 1, 1]
    # n . u ~ N(|mean|, sd^2): the grid bounds' tail-safe, ulp-widened interval mass.
    strip = _interval_mass(-radius - dist, radius - dist, np.sqrt(np.maximum(var, 0.0)))
    return np.minimum(strip * (1.0 + 1e-12) + 1e-15, 1.0)


@dataclass(frozen=True)
class LowerBound:
    """A union lower bound and the events it used (indices into the inputs)."""

    value: float
    events: IntArray


def union_lower_bound(lower: FloatArray, pair_upper: FloatArray) -> LowerBound:
    """The better of de Caen's and Dawson-Sankoff's bounds over a greedily chosen subset.

    Parameters
    ----------
    lower : array (E,)
        Lower bounds on P(A_i), in [0, 1].
    pair_upper : array (E, E)
        Symmetric upper bounds on P(A_i and A_j) (the diagonal is not used).

    Returns
    -------
    LowerBound
        A lower bound on P(U A_i) (at least max_i lower_i) and the chosen events.
    """
    low = np.asarray(lower, dtype=float)
    v = np.asarray(pair_upper, dtype=float)
    e = low.size
    if v.shape != (e, e):
        raise ValueError(f"pair_upper must have shape ({e}, {e}), got {v.shape}")
    if e == 0:
        return LowerBound(0.0, np.zeros(0, dtype=np.intp))
    v = np.minimum(v, v.T)  # either entry bounds the same probability: the smaller
    np.fill_diagonal(v, 0.0)
    chosen = [int(np.argmax(low))]
    best = float(low[chosen[0]])
    while len(chosen) < e:
        rest = np.setdiff1d(np.arange(e), chosen)
        scores = np.array([_bound(low, v, np.array([*chosen, int(r)])) for r in rest])
        k = int(np.argmax(scores))
        if not scores[k] > best * (1.0 + 1e-12):
            break
        best = float(scores[k])
        chosen.append(int(rest[k]))
    return LowerBound(best, np.array(chosen, dtype=np.intp))


def _bound(low: FloatArray, v: FloatArray, s: IntArray) -> float:
    """max(de Caen, Dawson-Sankoff) for the events ``s``, clipped to [0, 1]."""
    p = low[s]
    pair = v[np.ix_(s, s)]
    denominator = p + pair.sum(axis=1)
    de_caen = float(np.sum(np.where(p > 0.0, p * p / np.where(p > 0.0, denominator, 1.0), 0.0)))
    s1, s2 = float(p.sum()), 0.5 * float(pair.sum())
    k = 1 + math.floor(2.0 * s2 / s1) if s1 > 0.0 else 1
    dawson = 2.0 * s1 / (k + 1) - 2.0 * s2 / (k * (k + 1))
    return min(1.0, max(de_caen, dawson, 0.0))


def pairwise_lower_bound(
    robot_shape: Shape,
    belief: Belief,
    obstacles: Sequence[Obstacle],
    relative_means: Sequence[FloatArray],
    relative_covs: Sequence[FloatArray],
    lower_terms: Sequence[FloatArray | None],
    upper_terms: Sequence[FloatArray],
    *,
    floor: float = 0.0,
) -> LowerBound:
    """The pairwise lower bound on P(any collision) over static Gaussian obstacles.

    Parameters
    ----------
    robot_shape : Shape
    belief : Belief
        With ``transition`` for pairs of any states (else same or consecutive states).
    obstacles : sequence of Obstacle
        Moving ones take no part.
    relative_means, relative_covs : per obstacle, arrays (T+1, 2), (T+1, 2, 2)
    lower_terms : per obstacle, array (T+1,) or None
        Exact per-state probabilities or per-state lower bounds (None: none).
    upper_terms : per obstacle, array (T+1,)
        Per-state exact probabilities or upper bounds.
    floor : float
        A lower bound known otherwise (e.g. a grid's largest state): when the pool's
        lower terms sum to no more (both bounds are at most that sum), no pair is
        integrated and the result is empty.

    Returns
    -------
    LowerBound
        The bound (0.0 with no ``events`` when none was formed) and its events as
        k * (T+1) + t (obstacle k, state t).
    """
    states = belief.mean.shape[0]
    pool = _pool(obstacles, lower_terms, states)
    if pool.size == 0:
        return LowerBound(0.0, pool)
    k, t = np.divmod(pool, states)
    # Exact values: p_disc's are exact to 1e-9 relative, polygon integrals to ~4e-13
    # absolute; the lower terms are shrunk by both, the upper ones grown.
    given = np.array([lower_terms[a][b] for a, b in zip(k, t, strict=True)])
    low = np.maximum((1.0 - _DISC_RTOL) * given - _CELL_ERROR, 0.0)
    if not float(np.sum(low)) > floor:
        return LowerBound(0.0, np.zeros(0, dtype=np.intp))
    up = np.array([upper_terms[a][b] for a, b in zip(k, t, strict=True)])
    up = np.minimum((1.0 + _DISC_RTOL) * up + _CELL_ERROR, 1.0)
    ii, jj = np.triu_indices(pool.size, 1)
    cap = np.minimum(up[ii], up[jj])
    v = np.zeros((pool.size, pool.size))
    # Only pairs that could lower the bound are integrated; the others take min(U).
    work = np.flatnonzero(cap > 1e-3 * float(low.max()))
    v[ii, jj] = cap
    if work.size:
        a, b = ii[work], jj[work]
        first = np.where(t[a] <= t[b], a, b)
        second = np.where(t[a] <= t[b], b, a)
        cross, known = position_cross_covs(belief, t[first], t[second])
        same = k[first] == k[second]
        # The same obstacle's centre is drawn once: its covariance joins the cross term.
        centre_cov = np.array([o.cov for o in obstacles])
        cross[same] += centre_cov[k[first[same]]]
        rho = np.array([bounding_radius(robot_shape) + bounding_radius(o.shape) for o in obstacles])
        means, covs = np.asarray(relative_means), np.asarray(relative_covs)  # (K, T+1, ...)
        kn = np.flatnonzero(known)
        if kn.size:
            f, s = first[kn], second[kn]
            bound = pair_upper_bounds(
                means[k[f], t[f]],
                covs[k[f], t[f]],
                means[k[s], t[s]],
                covs[k[s], t[s]],
                cross[kn],
                rho[k[f]],
                rho[k[s]],
            )
            w = work[kn]
            v[ii[w], jj[w]] = np.minimum(cap[w], bound)
    v = v + v.T
    found = union_lower_bound(low, v)
    return LowerBound(found.value, pool[found.events])


def _pool(
    obstacles: Sequence[Obstacle], lower_terms: Sequence[FloatArray | None], states: int
) -> IntArray:
    """Up to POOL events k * states + t, round by round: each obstacle's largest lower
    term first (the round in decreasing order), then each one's next largest, an
    obstacle's events at least max(SPACING, its support / _PER_SUPPORT) states apart (its
    support: the states within 1e-3 of its largest term). A pass's neighbouring states
    are nearly one event; without the rounds a finely sampled pass filled the pool."""
    ranked: list[list[tuple[float, int]]] = []
    for k, (o, low) in enumerate(zip(obstacles, lower_terms, strict=True)):
        if o.motion is not None or low is None:
            continue
        values = np.asarray(low, dtype=float)
        if not np.any(values > 0.0):
            continue
        support = int(np.count_nonzero(values >= 1e-3 * values.max()))
        spacing = max(SPACING, math.ceil(support / _PER_SUPPORT))
        kept: list[int] = []
        for t in np.argsort(-values, kind="stable"):
            if values[t] <= 0.0 or len(kept) == POOL:
                break
            if all(abs(int(t) - u) >= spacing for u in kept):
                kept.append(int(t))
        ranked.append([(float(values[t]), k * states + t) for t in kept])
    taken: list[int] = []
    for depth in range(POOL):
        round_ = sorted((r[depth] for r in ranked if depth < len(r)), key=lambda e: -e[0])
        if not round_:
            break
        taken += [key for _, key in round_[: POOL - len(taken)]]
        if len(taken) == POOL:
            break
    return np.array(taken, dtype=np.intp)
