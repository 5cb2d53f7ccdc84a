"""Importance sampling of rare collisions: a defensive mixture of mean shifts.

Every random quantity of a sampled trajectory is a function of standard normals: the
robot's noise vector z (D = :attr:`estimates.NoiseLayout.dim`; initial state,
parameters, control and process noise per step) and, per obstacle k, the normals w_k
its centres are affine in, c_k,t = c0_k,t + L_k,t w_k (a static centre: 2; a moving
obstacle's initial centre, random velocity and per-step walk or independent-track
draws, :func:`moving.sample_centres`). Write
x = [z; w_1; ...; w_K] (F normals) with density phi(x) = N(x; 0, I). Instead of phi the
estimator samples the defensive mixture

    q(x) = a_0 phi(x) + sum_j a_j phi(x - mu_j),

and weighs each sample by the EXACT likelihood ratio

    w(x) = phi(x) / q(x) = 1 / (a_0 + sum_j a_j exp(mu_j . x - |mu_j|^2 / 2))  <=  1 / a_0,

so E_q[w f] = E_phi[f] for every f: per state and object, and for the whole
trajectory,

    P_hat(A_tk) = mean(w 1{hit_tk}),    P_hat(any) = mean(w 1{any hit}).

Design points. mu_j is the most likely collision (the minimum-norm x) of one event
(state t, obstacle k) under the linearization of the relative position at the
noise-free trajectory, r_t = p_t(z) - c_k,t(w) ~ r0 + G x, G = [J_t, -L_k,t] with J_t from
central differences of the true simulation (:func:`sampling.simulate_many` with
:meth:`estimates.NoiseLayout.draws`). The collision region is the disc |r - d| <= R
(d, R: the exact centre and summed radii for two circles; for a polygon the centre of
the region's centroids and the summed mean half-widths, perimeter / 2 pi, a proxy).
With S = G G^T (the linearized covariance of r_t), the point of the disc
nearest r0 in the metric of S is r* = d + (I + lambda S)^{-1} (r0 - d) with
|r* - d| = R (a 1-D root in lambda >= 0), and

    mu_j = G^T S^{-1} (r* - r0) = -lambda G^T (r* - d).

Shares: a_0 = ``defensive`` (the nominal share: weights stay bounded, and the estimate
keeps its variance where the events are not rare); the rest split (1 - ``uniform``)
in proportion to each event's linearized probability (:func:`disc.p_disc` of
N(r0, S) over the disc) and ``uniform`` equally among the events with a linearized
probability >= :data:`UNIFORM_FLOOR`, at most :data:`MAX_COMPONENTS` components.
None of this needs to be accurate: any proposal gives an unbiased estimate, a good
one a small variance.

What is shifted: every normal above, the robot's and each obstacle's (a moving
obstacle's per-step normals too, all drawn with the trajectory); the grid cells are
drawn from their own distributions, unshifted (weight factor 1), so the estimate stays
unbiased for them too. Interval: a normal approximation of the weighted mean
(:func:`weighted_interval`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .deadline import Deadline
from .deadline import check as check_deadline
from .disc import p_disc
from .errors import InvalidInputError
from .estimates import Estimate, EstimatorResult, NoiseLayout, estimator_inputs
from .gaussian import covariance_factor
from .geometry import PosedRobot, sampled_collisions_counted
from .intervals import Z95
from .motion import MotionModel
from .moving import MotionNormals, needs_normals, sample_centres
from .obstacles import Obstacle
from .propagation import Uncertainty
from .sampling import simulate_many
from .shapes import Circle, Shape
from .streams import BLOCK_SAMPLES, IMPORTANCE_DRAWS, id_key

if TYPE_CHECKING:
    from .grid import OccupancyGrid

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

NAME = "importance"
#: Default share a_0 of the nominal N(0, I) in the mixture (weights <= 1 / a_0).
DEFENSIVE_SHARE = 0.1
#: Default part of the shifted share split equally among the events (the rest goes in
#: proportion to their linearized probabilities), so that per-state estimates of the
#: less likely states get samples too.
UNIFORM_SHARE = 0.3
#: Events with a linearized probability below this get no equal share (only their
#: proportional one): nobody certifies a plan on them.
UNIFORM_FLOOR = 1e-12
#: At most this many shifted components (the most likely events): the weights cost
#: N x F x J per run.
MAX_COMPONENTS = 256
#: Components with a smaller share than this are dropped (their share goes to a_0).
MIN_SHARE = 1e-6
#: Central-difference step of the robot Jacobian, in standard-normal units.
FD_STEP = 1e-4
#: Perturbed trajectories per simulation call of the Jacobian (bounds its memory).
FD_BATCH = 512
#: Sample-states per chunk (peak memory does not grow with the samples).
CHUNK_STATES = 1 << 17
#: Per chunk at most this many sample-component products (the weights' memory).
CHUNK_PRODUCTS = 1 << 21
#: -log(0.05): with no hit in N samples, P(A) <= -log(0.05) / (a_0 N) at 95%.
NO_HIT_FACTOR = -math.log(0.05)

METHOD = (
    "importance: unbiased importance-sampling estimate over whole sampled trajectories "
    "of the true (nonlinear) model. The standard normals of the robot and of each "
    "obstacle (its centre; a moving one's velocity and per-step motion too) are drawn "
    "from a defensive mixture a0 N(0, I) + sum_j a_j N(mu_j, I), a0 = {a0:.3g}, mu_j the "
    "most likely collision (design point) of state t with obstacle k under the "
    "linearization of the relative position at the noise-free trajectory, and each "
    "sample is weighted by the exact likelihood ratio w = phi / q <= 1/a0; a static "
    "obstacle's centre is drawn once per trajectory; grid cells are drawn from their own "
    "distributions, unshifted; hits by the same collision geometry as the plain Monte "
    "Carlo. Value mean(w 1{{hit}}); 95% interval: normal approximation of the weighted "
    "mean with its sample standard error, clipped to [0, 1] (it assumes enough weighted "
    "hits for the central limit theorem and can be too narrow when few samples hit); "
    "with no hit, [0, 3.0/(a0 N)] (one-sided 95%, since q >= a0 phi); effective_samples "
    "= (sum w)^2 / sum w^2 over all samples"
)


@dataclass(frozen=True)
class Proposal:
    """The mixture q(x) = sum_j shares[j] phi(x - means[j]) over the shifted normals x.

    Attributes
    ----------
    shares : array (J+1,)
        a_0 (the nominal, ``means[0] = 0``) then a_1..a_J; sum 1.
    means : array (J+1, F)
        Component means in x = [z (D) | obstacle 0's normals | obstacle 1's ...].
    robot_dim : int
        D, the robot's normals (the first D coordinates).
    obstacle_slices : tuple of slice
        Where each obstacle's normals sit in x (2; + 2 for a random velocity; + 2 T for
        per-step motion).
    events : array (J, 2) of int
        (state t, obstacle k) of each shifted component.
    linearized : array (T+1, K)
        The linearized probability of every event (N(r0, S) over the proxy disc).
    """

    shares: FloatArray
    means: FloatArray
    robot_dim: int
    obstacle_slices: tuple[slice, ...]
    events: IntArray
    linearized: FloatArray

    @property
    def dim(self) -> int:
        """F, the shifted normals per trajectory."""
        return int(self.means.shape[1])

    def log_weights(self, x: FloatArray) -> FloatArray:
        """log w(x) = -log(sum_j a_j exp(mu_j . x - |mu_j|^2 / 2)) for samples x (N, F).

        Returns
        -------
        array (N,)
            log(phi(x) / q(x)), <= -log(a_0).
        """
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(f"x must have shape (N, {self.dim}), got {x.shape}")
        offset = np.log(self.shares) - 0.5 * np.einsum("jf,jf->j", self.means, self.means)
        a = x @ self.means.T
        a += offset
        # log-sum-exp by rows, in place (scipy's costs several times more here).
        top = a.max(axis=1)
        a -= top[:, None]
        np.exp(a, out=a)
        return -(np.log(a.sum(axis=1)) + top)


@dataclass(frozen=True)
class _CentreMap:
    """An obstacle's centre at every state as an affine map of all its normals u (d,):
    c_t = c0[t] + gain[t] u, u = [centre (2) | velocity (2, if random) | per-step
    (T x 2, a walk or an independent track's draws, if any)]."""

    c0: FloatArray  # (T+1, 2)
    gain: FloatArray  # (T+1, 2, d)
    velocity: bool
    walks: bool

    @property
    def dim(self) -> int:
        return int(self.gain.shape[2])

    def normals(self, u: FloatArray) -> MotionNormals:
        """The :class:`moving.MotionNormals` of normals u (N, d)."""
        n, steps = u.shape[0], self.c0.shape[0] - 1
        first = 4 if self.velocity else 2
        per_step = u[:, first:].reshape(n, steps, 2).transpose(1, 0, 2) if self.walks else None
        return MotionNormals(u[:, :2], u[:, 2:4] if self.velocity else None, per_step)


def importance(
    model: MotionModel,
    uncertainty: Uncertainty,
    shape: Shape,
    controls: FloatArray,
    obstacles: Sequence[Obstacle],
    grids: Sequence[tuple[str, OccupancyGrid]],
    *,
    samples: int,
    seed: int,
    deadline: Deadline | None = None,
    defensive: float = DEFENSIVE_SHARE,
    uniform: float = UNIFORM_SHARE,
) -> EstimatorResult:
    """Importance-sampling estimates of the per-state and trajectory collision
    probabilities of an open-loop robot (module docstring).

    Parameters
    ----------
    model : MotionModel
    uncertainty : Uncertainty
    shape : Shape
        The robot's footprint (a polygon turns with ``model.heading_index``).
    controls : array (T, m)
        Commanded controls.
    obstacles : sequence of Obstacle
    grids : sequence of (id, OccupancyGrid)
    samples : int
        N >= 1, sampled robot trajectories.
    seed : int
        In [0, 2**63); the draws come from ``SeedSequence(seed, spawn_key=
        (IMPORTANCE_DRAWS, ...))`` in blocks of :data:`streams.BLOCK_SAMPLES`
        trajectories, an obstacle's and a grid's keyed by its id: sample s's draws do
        not depend on how the run is chunked in memory.
    deadline : Deadline or None
        Checked between chunks.
    defensive : float
        a_0 in (0, 1], the nominal share (1 gives plain Monte Carlo with weights 1).
    uniform : float
        In [0, 1], the part of the shifted share split equally among the events.

    Returns
    -------
    EstimatorResult
        One :class:`Estimate` per obstacle and per grid (value (T+1,), ci95 (T+1, 2))
        and the trajectory's (value (), ci95 (2,)), all with ``effective_samples``.

    Raises
    ------
    InvalidInputError
        For controls not (T, m), samples < 1, a seed outside [0, 2**63) or shares
        outside their ranges; ``("controls",)`` for a simulation that overflowed.
    DeadlineExceededError
        Past ``deadline`` (checked before every chunk of samples).
    """
    u_all = _check_inputs(model, controls, samples, seed, defensive, uniform)
    steps = u_all.shape[0]
    obstacles = list(obstacles)
    maps = [_centre_map(o, steps, model.dt) for o in obstacles]
    prop = _proposal(model, uncertainty, shape, u_all, obstacles, maps, defensive, uniform)
    grid_seeds = [_grid_seed(seed, gid) for gid, _ in grids]
    cumulative = np.cumsum(prop.shares)
    t1 = steps + 1
    n_objects = len(obstacles) + len(grids)
    s1 = np.zeros((n_objects, t1))
    s2 = np.zeros((n_objects, t1))
    hit_counts = np.zeros((n_objects, t1), dtype=np.int64)
    traj = np.zeros(3)  # sum w 1{any}, sum (w 1{any})^2, count
    w_sum = w2_sum = 0.0
    per_chunk = min(CHUNK_STATES // t1, CHUNK_PRODUCTS // prop.shares.shape[0])
    chunk = max(1, per_chunk // BLOCK_SAMPLES) * BLOCK_SAMPLES
    for start in range(0, samples, chunk):
        check_deadline(deadline)
        stop = min(samples, start + chunk)
        x = _draw(prop, cumulative, maps, obstacles, seed, start, stop)
        w = np.exp(prop.log_weights(x))
        w_sum += float(w.sum())
        w2_sum += float(w @ w)
        hits = _object_hits(
            model,
            uncertainty,
            shape,
            u_all,
            obstacles,
            grids,
            maps,
            prop,
            x,
            grid_seeds,
            start,
        )
        any_hit = np.zeros((stop - start,), dtype=bool)
        for j, hit in enumerate(hits):
            wh = np.where(hit, w[:, None], 0.0)
            s1[j] += wh.sum(axis=0)
            s2[j] += (wh * wh).sum(axis=0)
            hit_counts[j] += hit.sum(axis=0)
            any_hit |= hit.any(axis=1)
        wa = np.where(any_hit, w, 0.0)
        traj += (wa.sum(), wa @ wa, any_hit.sum())
    ess = w_sum * w_sum / w2_sum if w2_sum > 0 else 0.0
    # a_0 >= defensive: dropped components' shares went to the nominal (1 with none).
    a0 = float(prop.shares[0])
    method = METHOD.format(a0=a0)

    def estimate(t_s1: FloatArray, t_s2: FloatArray, count: FloatArray) -> Estimate:
        value, ci = weighted_interval(t_s1, t_s2, count, samples, a0)
        return Estimate(NAME, value, ci, samples, method, ess)

    per_object = [estimate(s1[j], s2[j], hit_counts[j]) for j in range(n_objects)]
    trajectory = estimate(traj[0], traj[1], traj[2])
    return EstimatorResult(per_object[: len(obstacles)], per_object[len(obstacles) :], trajectory)


def weighted_interval(
    s1: FloatArray | float, s2: FloatArray | float, hits: FloatArray | float, n: int, a0: float
) -> tuple[FloatArray, FloatArray]:
    """The weighted mean of Y = w 1{hit} and its 95% interval.

    Parameters
    ----------
    s1, s2 : array (...)
        sum Y and sum Y^2 over the n samples.
    hits : array (...)
        Number of samples with a hit.
    n : int
        Samples.
    a0 : float
        The defensive share (q >= a0 phi).

    Returns
    -------
    value : array (...)
        s1 / n, clipped to [0, 1].
    ci95 : array (..., 2)
        value -+ 1.96 SE, SE^2 = (s2 - s1^2 / n) / (n (n - 1)), clipped to [0, 1]; with
        no hit [0, min(1, -log(0.05) / (a0 n))]: P(no hit) = (1 - q(A))^n <=
        exp(-a0 P(A) n) <= 0.05 beyond it. [0, 1] when n = 1 and there is a hit.
    """
    s1, s2, hits = (np.asarray(a, dtype=float) for a in (s1, s2, hits))
    value = s1 / n
    if n > 1:
        var = np.maximum(s2 - s1 * s1 / n, 0.0) / (n - 1)
        half = Z95 * np.sqrt(var / n)
    else:
        half = np.full_like(value, np.inf)
    lo = np.clip(value - half, 0.0, 1.0)
    hi = np.clip(value + half, 0.0, 1.0)
    none = hits <= 0
    lo = np.where(none, 0.0, lo)
    hi = np.where(none, min(1.0, NO_HIT_FACTOR / (a0 * n)), hi)
    # The weighted mean is unbiased but may leave [0, 1] (weights above 1 on most
    # samples of a likely event); a probability is reported within [0, 1].
    return np.clip(value, 0.0, 1.0), np.stack([lo, hi], axis=-1)


def proposal(
    model: MotionModel,
    uncertainty: Uncertainty,
    shape: Shape,
    controls: FloatArray,
    obstacles: Sequence[Obstacle],
    *,
    defensive: float = DEFENSIVE_SHARE,
    uniform: float = UNIFORM_SHARE,
) -> Proposal:
    """The mixture proposal :func:`importance` samples (module docstring).

    Parameters
    ----------
    model, uncertainty, shape
    controls : array (T, m)
    obstacles : sequence of Obstacle
    defensive, uniform : float
        As in :func:`importance`.

    Returns
    -------
    Proposal
    """
    u_all = _check_inputs(model, controls, 1, 0, defensive, uniform)
    steps = u_all.shape[0]
    maps = [_centre_map(o, steps, model.dt) for o in obstacles]
    prop = _proposal(model, uncertainty, shape, u_all, list(obstacles), maps, defensive, uniform)
    return prop


def sample_proposal(
    prop: Proposal,
    obstacles: Sequence[Obstacle],
    steps: int,
    dt: float,
    seed: int,
    start: int,
    stop: int,
) -> FloatArray:
    """The shifted normals x (stop - start, F) :func:`importance` draws for samples
    [start, stop) (``start`` a multiple of :data:`streams.BLOCK_SAMPLES`) of a robot with
    ``steps`` controls of ``dt`` s."""
    maps = [_centre_map(o, steps, dt) for o in obstacles]
    return _draw(prop, np.cumsum(prop.shares), maps, list(obstacles), seed, start, stop)


def design_point(
    r0: FloatArray, cov: FloatArray, radius: FloatArray
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """The point of the disc |r| <= R nearest r0 in the metric of S = ``cov``.

    Minimizes (r - r0)^T S^+ (r - r0) over the disc (r - r0 in the range of S): for r0
    outside, r* = (I + lambda S)^{-1} r0 with |r*| = R, lambda >= 0 (bisection on
    log lambda in S's eigenbasis; |r*(lambda)| decreases).

    Parameters
    ----------
    r0 : array (J, 2)
        Nominal relative positions (m), relative to the disc's centre.
    cov : array (J, 2, 2)
        S, symmetric PSD (m^2), singular allowed.
    radius : array (J,)
        R > 0 (m).

    Returns
    -------
    r_star : array (J, 2)
        The nearest point (r0 itself when inside).
    lam : array (J,)
        lambda, with S^+ (r* - r0) = -lambda r* (0 inside).
    feasible : array (J,) of bool
        False when no point of the disc is reachable (r0 plus the range of S misses the
        open disc): the event has linearized probability 0.
    """
    r0, cov, radius = (np.asarray(a, dtype=float) for a in (r0, cov, radius))
    eig, vec = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
    top = np.maximum(eig[:, 1], 0.0)
    s = np.where(eig > 1e-14 * top[:, None], eig, 0.0)  # (J, 2), rounding-level -> 0
    y0 = np.einsum("jki,jk->ji", vec, r0)  # r0 in the eigenbasis
    r2 = radius * radius
    inside = np.einsum("ji,ji->j", r0, r0) <= r2
    # lambda -> infinity leaves the null-space part of r0: it must be inside the disc.
    fixed = np.where(s > 0, 0.0, y0)
    feasible = inside | (np.einsum("ji,ji->j", fixed, fixed) < r2)
    positive = np.where(s > 0, s, np.inf)
    low = np.log(1e-30 / np.maximum(top, 1e-300))
    high = np.log(1e30 / np.minimum(positive.min(axis=1), 1e300))
    for _ in range(120):  # the bracket spans < 200 in log lambda: 2^-120 of it
        mid = 0.5 * (low + high)
        y = y0 / (1.0 + np.exp(mid)[:, None] * s)
        outside = np.einsum("ji,ji->j", y, y) > r2
        low = np.where(outside, mid, low)
        high = np.where(outside, high, mid)
    lam = np.where(inside | ~feasible, 0.0, np.exp(high))
    y = y0 / (1.0 + lam[:, None] * s)
    r_star = np.where(inside[:, None], r0, np.einsum("jik,jk->ji", vec, y))
    return r_star, lam, feasible


def _check_inputs(
    model: MotionModel,
    controls: FloatArray,
    samples: int,
    seed: int,
    defensive: float,
    uniform: float,
) -> FloatArray:
    u_all = estimator_inputs(model, controls, samples, 1, seed)
    if not 0.0 < defensive <= 1.0:
        raise InvalidInputError("defensive must be in (0, 1]", ("defensive",))
    if not 0.0 <= uniform <= 1.0:
        raise InvalidInputError("uniform must be in [0, 1]", ("uniform",))
    return u_all


def _centre_map(obstacle: Obstacle, steps: int, dt: float) -> _CentreMap:
    """The obstacle's centre at every state as an affine map of its normals, read off
    :func:`moving.sample_centres` (affine in every normal it takes) at unit vectors."""
    velocity, walks = (False, False) if obstacle.motion is None else needs_normals(obstacle.motion)
    d = 2 + 2 * velocity + 2 * steps * walks
    probe = _CentreMap(np.zeros((steps + 1, 2)), np.zeros((steps + 1, 2, d)), velocity, walks)
    basis = np.vstack([np.zeros((1, d)), np.eye(d)])  # (d+1, d): 0, e_1..e_d
    centres = sample_centres(
        obstacle.mean, obstacle.cov, obstacle.motion, steps, dt, probe.normals(basis)
    )
    c0 = centres[0]
    return _CentreMap(c0, (centres[1:] - c0).transpose(1, 2, 0), velocity, walks)


def _robot_jacobian(
    model: MotionModel, uncertainty: Uncertainty, controls: FloatArray, layout: NoiseLayout
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The noise-free trajectory's positions p0 (T+1, 2) and headings (T+1,) (0 without a
    heading), and J = dp_t/dz (T+1, 2, D) by central differences of the true model."""
    dim = layout.dim
    nominal, _ = simulate_many(model, uncertainty, controls[None], layout.draws(np.zeros((1, dim))))
    p0 = nominal[0, 0, :, :2]
    h = model.heading_index
    heading = nominal[0, 0, :, h] if h is not None else np.zeros(p0.shape[0])
    jac = np.empty((p0.shape[0], 2, dim))
    for first in range(0, dim, FD_BATCH):
        idx = np.arange(first, min(dim, first + FD_BATCH))
        z = np.zeros((2 * idx.size, dim))
        z[np.arange(idx.size), idx] = FD_STEP
        z[idx.size + np.arange(idx.size), idx] = -FD_STEP
        states, _ = simulate_many(model, uncertainty, controls[None], layout.draws(z))
        p = states[0, :, :, :2]  # (2 b, T+1, 2)
        jac[:, :, idx] = ((p[: idx.size] - p[idx.size :]) / (2 * FD_STEP)).transpose(1, 2, 0)
    return p0, heading, jac


def _mean_half_width(shape: Shape) -> float:
    """Half the mean width of the (hull of the) shape, perimeter / 2 pi (m): additive
    under Minkowski sums; the radius for a circle."""
    if isinstance(shape, Circle):
        return float(shape.radius)
    v = shape.hull.vertices
    return float(np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1).sum() / (2 * math.pi))


def _centroid(shape: Shape) -> FloatArray:
    """The hull's area centroid in the body frame (m); the origin for a circle."""
    if isinstance(shape, Circle):
        return np.zeros(2)
    v = shape.hull.vertices
    nxt = np.roll(v, -1, axis=0)
    cross = v[:, 0] * nxt[:, 1] - nxt[:, 0] * v[:, 1]
    return np.asarray(((v + nxt) * cross[:, None]).sum(axis=0) / (3.0 * cross.sum()))


def _proposal(
    model: MotionModel,
    uncertainty: Uncertainty,
    shape: Shape,
    controls: FloatArray,
    obstacles: list[Obstacle],
    maps: list[_CentreMap],
    defensive: float,
    uniform: float,
) -> Proposal:
    """The mixture of the design points of every event (state t, obstacle k)."""
    steps = controls.shape[0]
    t1 = steps + 1
    layout = NoiseLayout.of(uncertainty, steps)
    dim = layout.dim
    slices, offset = [], dim
    for m in maps:
        slices.append(slice(offset, offset + m.dim))
        offset += m.dim
    k_obst = len(obstacles)
    linearized = np.zeros((t1, k_obst))
    if k_obst == 0:
        return Proposal(
            np.ones(1), np.zeros((1, offset)), dim, (), np.zeros((0, 2), np.int64), linearized
        )
    p0, heading, jac = _robot_jacobian(model, uncertainty, controls, layout)
    if not (np.all(np.isfinite(jac)) and np.all(np.isfinite(p0))):
        raise _overflowed("the noise-free trajectory or its Jacobian")
    turns = not isinstance(shape, Circle) and model.heading_index is not None
    robot_centroid = _centroid(shape)
    c, s = np.cos(heading), np.sin(heading)
    if turns:
        robot_offset = np.column_stack(
            [
                c * robot_centroid[0] - s * robot_centroid[1],
                s * robot_centroid[0] + c * robot_centroid[1],
            ]
        )
    else:
        robot_offset = np.broadcast_to(robot_centroid, (t1, 2))
    r_robot = _mean_half_width(shape)
    # Per event (t, k): r = p - c ~ r0 + G x with G = [J_t | -gain_k[t]] (in their slots).
    r0 = np.empty((t1, k_obst, 2))
    cov = np.empty((t1, k_obst, 2, 2))
    radius = np.empty((t1, k_obst))
    robot_cov = jac @ jac.transpose(0, 2, 1)  # (T+1, 2, 2)
    for k, (o, m) in enumerate(zip(obstacles, maps, strict=True)):
        # Collision iff r in O (+) (-robot): its centre ~ centroid(O) - R(phi) centroid(robot).
        centre = _centroid(o.shape) - robot_offset
        r0[:, k] = p0 - m.c0 - centre
        cov[:, k] = robot_cov + m.gain @ m.gain.transpose(0, 2, 1)
        radius[:, k] = _mean_half_width(o.shape) + r_robot
    flat_r0, flat_cov, flat_radius = r0.reshape(-1, 2), cov.reshape(-1, 2, 2), radius.reshape(-1)
    linearized = p_disc(flat_r0, flat_cov, flat_radius).reshape(t1, k_obst)
    r_star, lam, feasible = design_point(flat_r0, flat_cov, flat_radius)
    shifted = feasible & (lam > 0) & (linearized.reshape(-1) > 0)
    # An event the nominal already meets (lambda = 0) is covered by a_0: no component.
    p_flat = linearized.reshape(-1)
    candidates = np.flatnonzero(shifted)
    order = candidates[np.argsort(-p_flat[candidates], kind="stable")][:MAX_COMPONENTS]
    shares = np.zeros(order.size)
    if order.size:
        p_sel = p_flat[order]  # all > 0
        floor = p_sel >= UNIFORM_FLOOR
        split = uniform if floor.any() else 0.0
        shares = (1.0 - split) * p_sel / p_sel.sum() + split * floor / max(1, floor.sum())
    shares = (1.0 - defensive) * shares
    keep = shares >= MIN_SHARE
    order, shares = order[keep], shares[keep]
    # At least ``defensive`` (rounding), more when components were dropped.
    a0 = max(defensive, 1.0 - float(shares.sum()))
    means = np.zeros((order.size + 1, offset))
    events = np.column_stack([order // k_obst, order % k_obst]).astype(np.int64)
    for row, (t, k) in enumerate(events, start=1):
        j = t * k_obst + k
        direction = -lam[j] * r_star[j]  # S^+ (r* - r0)
        means[row, :dim] = jac[t].T @ direction
        means[row, slices[k]] = -(maps[k].gain[t].T @ direction)
    return Proposal(np.concatenate([[a0], shares]), means, dim, tuple(slices), events, linearized)


def _block_generator(seed: int, *key: int) -> np.random.Generator:
    return np.random.Generator(
        np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(IMPORTANCE_DRAWS, *key)))
    )


def _grid_seed(seed: int, grid_id: str) -> int:
    sequence = np.random.SeedSequence(seed, spawn_key=(IMPORTANCE_DRAWS, id_key(grid_id)))
    return int(sequence.generate_state(1, np.uint64)[0])


def _draw(
    prop: Proposal,
    cumulative: FloatArray,
    maps: list[_CentreMap],
    obstacles: list[Obstacle],
    seed: int,
    start: int,
    stop: int,
) -> FloatArray:
    """The normals x (N, F) of samples [start, stop), drawn from the mixture: N(0, I)
    plus the mean of a component picked with probability a_j; block b of the robot's,
    of the picks and of each obstacle's from its own stream."""
    n = stop - start
    x = np.empty((n, prop.dim))
    pick = np.empty(n)
    keys = [id_key(o.id) for o in obstacles]
    for first in range(start, stop, BLOCK_SAMPLES):
        b = first // BLOCK_SAMPLES
        size = min(BLOCK_SAMPLES, stop - first)
        rows = slice(first - start, first - start + size)
        x[rows, : prop.robot_dim] = _block_generator(seed, 0, b).standard_normal(
            (size, prop.robot_dim)
        )
        pick[rows] = _block_generator(seed, 0, b, 1).random(size)
        for key, m, cols in zip(keys, maps, prop.obstacle_slices, strict=True):
            x[rows, cols] = _block_generator(seed, key, b).standard_normal((size, m.dim))
    component = np.minimum(
        np.searchsorted(cumulative, pick, side="right"), prop.shares.shape[0] - 1
    )
    x += prop.means[component]
    return x


def _object_hits(
    model: MotionModel,
    uncertainty: Uncertainty,
    shape: Shape,
    controls: FloatArray,
    obstacles: list[Obstacle],
    grids: Sequence[tuple[str, OccupancyGrid]],
    maps: list[_CentreMap],
    prop: Proposal,
    x: FloatArray,
    grid_seeds: list[int],
    start: int,
) -> Iterator[BoolArray]:
    """Collision indicators (N, T+1) of the samples x with each object in world order
    (obstacles, then grids): the true model simulated from the robot's normals, each
    obstacle's centre from its own, the plain Monte Carlo's collision geometry."""
    steps = controls.shape[0]
    layout = NoiseLayout.of(uncertainty, steps)
    states, _ = simulate_many(
        model, uncertainty, controls[None], layout.draws(x[:, : prop.robot_dim])
    )
    poses = _poses(model, states[0])
    if not np.all(np.isfinite(poses)):
        raise _overflowed("sampled states")
    posed = PosedRobot(shape, poses)
    for o, m, cols in zip(obstacles, maps, prop.obstacle_slices, strict=True):
        u = x[:, cols]
        if o.motion is None:
            # The plain Monte Carlo's expression of a static centre.
            centres = o.mean + u @ covariance_factor(o.cov).T
        else:
            centres = sample_centres(o.mean, o.cov, o.motion, steps, model.dt, m.normals(u))
        yield sampled_collisions_counted(posed, o.shape, centres).hits
    if not grids:
        return
    # Imported here: the obstacle-only estimator does not need the grid package.
    from .grid import sample_grid_collisions

    for (_, g), grid_seed in zip(grids, grid_seeds, strict=True):
        yield sample_grid_collisions(g, shape, poses, grid_seed, start)


def _overflowed(what: str) -> InvalidInputError:
    """The plain Monte Carlo's error for a simulation that left the finite numbers."""
    return InvalidInputError(
        f"{what} overflowed to non-finite values; check the magnitudes of the controls, dt, "
        "noise and parameters",
        ("controls",),
    )


def _poses(model: MotionModel, states: FloatArray) -> FloatArray:
    """(x, y, heading) (N, T+1, 3) of sampled states; heading 0 without one."""
    h = model.heading_index
    heading = states[..., h] if h is not None else np.zeros(states.shape[:-1])
    return np.concatenate([states[..., :2], heading[..., None]], axis=-1)
