"""Conditional randomized quasi-Monte Carlo: robot trajectories from scrambled Sobol
points, each Gaussian obstacle integrated given the robot's pose.

Per state (exact conditioning)
------------------------------
The robot's randomness is a vector of D standard normals per trajectory
(:class:`estimates.NoiseLayout`). R independent scrambles of a Sobol sequence give
``n = samples // R`` points u_s in [0, 1)^D each; ``z_s = ndtri(u_s)`` (clipped away
from 0 and 1) drives the TRUE nonlinear model (:func:`sampling.simulate_many`). Given
the robot's pose x = (p, theta) at state t and an obstacle centre c_t ~ N(m_t, S_t)
(:func:`moving.centre_moments`; a static obstacle has m_t = c_hat, S_t = Sigma_c), the
collision probability is a Gaussian integral over the collision region
``K_t(x) = {c : robot at x overlaps the obstacle at c}``:

    f_t(x) = P(c_t in K_t(x) | x) = int_{p - C} N(c; m_t, S_t) dc
           = P(r in C),  r = p - c_t ~ N(p - m_t, S_t),

with C the Minkowski sum obstacle + (-robot), so

- circle robot, circle obstacle: C the disc of summed radii, f = :func:`disc.p_disc`;
- polygon robot that does not turn (no heading), polygon obstacle: C a convex
  polygon, f = :func:`region.p_convex_polygon`;

both exact to ~1e-12 (for a covariance broad next to the disc a fixed-covariance
Gauss-Legendre rule, :func:`p_disc_fixed`, to 1e-10 absolute). Rows whose value is
provably below 1e-20 (the mean more than 9.3 standard deviations outside the
projection of C on a principal axis of S_t) are set to 0 without integrating. The
estimate of P(collision at t) is the average over the n R sampled trajectories of

    f_t(x) - f_t(p_lin) + E[f_t(p_lin)],

a control variate: p_lin = p_bar_t + J_t^T z is the linearized position driven by the
same normals (p_bar_t the noise-free path, J_t the forward-difference sensitivity
of p_t to z), exactly Gaussian N(p_bar_t, J_t^T J_t) whatever J_t is, so
E[f_t(p_lin)] is one more exact integral, over N(p_bar_t - m_t, J_t^T J_t + S_t). The
estimate stays unbiased; its variance is that of the nonlinear part only.

Other shape pairs (a circle robot and a polygon obstacle, whose region is a rounded
polygon with only bounds available; a polygon robot turning with its sampled
heading; non-convex shapes) use the obstacle's inner rule below per state too: the
average over M randomized centre points of the exact geometric collision test
(:func:`geometry.sampled_collisions`). That is still an unbiased estimate given
the robot's trajectory, just not an exact integral.

Grids: given the pose the cells are independent, so the exact
``1 - prod (1 - p_i)`` over the overlapped cells (:func:`grid.p_collision_given_pose`).

Trajectory
----------
The obstacle is drawn ONCE per trajectory, so given the robot trajectory X and with
the obstacles and grid cells independent of each other and of the robot,

    P(no collision | X) = prod_k (1 - P(c_k in U_k(X))) * prod_g (1 - P_g(X)),

with U_k(X) the union over t of the collision regions (for a moving obstacle: the
event that c_{k,t} is in K_t(x_t) for some t) and P_g the exact path probability of
grid g with its cells drawn once (:func:`grid.p_collision_given_path`).
For a circle pair whose centre is c_t = c_0 + drift_t (static, or a known velocity
without walk) and Sigma_c of full rank, P(c_0 in U(X)) is estimated by the swept
union rule (:func:`_union_rule`): c_0 = c_hat + eta a1 + xi a2 with (eta, xi) standard
normals, xi pointing (whitened) from the mean to the nearest disc of the noise-free
path; for a given eta the T+1 discs are chords
in xi and the normal mass of their union is exact, and eta is integrated by M
stratified points of the normal truncated to the band of eta where some chord
exists (mass of the band times the stratified mean: unbiased, and every point lands
where the union is). Other obstacles use an inner rule: M points of a 2-D (or, for a
moving obstacle with a random velocity or walk, higher-dimensional) scrambled Sobol
net V_k, one net per scramble and obstacle, randomly shifted per trajectory
(``frac(V_k + w_s)``, w_s the s-th point of the obstacle's own scrambled Sobol
sequence: uniform and independent of the robot's s-th point, so every shifted point
is an exact draw of the centre and every inner average is unbiased given X), mapped
to centres through the obstacle's motion model (:func:`moving.sample_centres`) and
tested at every state. Different obstacles use independent nets and shifts, so the
expectation of the product is the product of the expectations.

Variance reduction
------------------
Any orthogonal map keeps z ~ N(0, I). The trajectory's points use the PCA
construction (Acworth, Broadie and Glasserman): the eigenvectors, largest first, of
sum_t J_t^T J_t, J_t the sensitivity of state t's pose to z at z = 0 (forward
differences of the true model). Each state's per-state value is simulated from its
own rotation Q_t (Householder reflections) that puts the first Sobol coordinates on
the principal directions of J_t: a linear model's position at t then depends on two
Sobol coordinates only, where scrambled Sobol points converge fastest. That costs
T+1 simulations of up to T steps: beyond 100 steps the per-state values use the
paths' own states (the PCA rotation only up to D = 2048 normals). The
collision function is still evaluated on the true nonlinear model.

Interval
--------
Each scramble r gives an unbiased estimate X_r; the R are independent and
identically distributed, so the 95% interval is ``mean +- t_{0.975, R-1} s / sqrt(R)``
(Student t with R - 1 degrees of freedom, s the sample standard deviation of the
X_r), clipped to [0, 1]. It assumes the scramble means are close to normal (they
average n points each). When every scramble gives the same value (e.g. all 0: no
sampled pose came near the object) it is widened to value -+ 3 / (n R), the rule of
three for n R independent trajectories.

Randomness: scramble r of the robot uses ``Streams(seed).generator(QMC_SCRAMBLE, r)``,
obstacle k's net and shifts ``Streams(seed).generator(QMC_SCRAMBLE, r, obstacle.id)``,
so adding an object changes neither the robot's points nor another obstacle's
(its per-state estimates stay the same bit for bit; the trajectory's changes).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy import special, stats
from scipy.stats import qmc

from . import grid as grid_mod
from .deadline import Deadline
from .deadline import check as check_deadline
from .disc import p_disc
from .errors import InvalidInputError
from .estimates import Estimate, EstimatorResult, NoiseLayout, estimator_inputs
from .gaussian import covariance_factor
from .geometry import PosedRobot, sampled_collisions
from .motion import MotionModel
from .moving import (
    MotionNormals,
    Track,
    centre_moments,
    check_horizon,
    needs_normals,
    sample_centres,
)
from .obstacles import Obstacle
from .propagation import Uncertainty
from .region import minkowski_sum, p_convex_polygon
from .sampling import simulate_many
from .shapes import Circle, Polygon, Shape
from .streams import QMC_SCRAMBLE, Streams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

NAME = "conditional_qmc"
#: Fewest samples an interval can be made from: two scrambles of two points.
MIN_SAMPLES = 4
#: Independent scrambles (the interval has SCRAMBLES - 1 degrees of freedom).
SCRAMBLES = 16
#: Inner centre points per trajectory and obstacle (a power of two: a Sobol net).
INNER_POINTS = 16
#: Sample-states (times inner points) held at once; peak memory does not grow with samples.
CHUNK_STATES = 1 << 19
#: A row is set to 0 when its mean lies more than this many standard deviations outside
#: the region's projection on a principal axis: then P <= Phi(-9.3) < 1e-20.
SCREEN_Z = 9.3
_PCA = True  # the PCA constructions (False: unrotated Sobol points, for comparison)
_CV = True  # the linearized control variate of the exact per-state integrals
_SENS_BLOCK = 256  # perturbed paths simulated at once for the sensitivities
_PER_STATE_MAX_STEPS = 100  # beyond, per-state values use the path's own states
_PCA_MAX_DIM = 2048  # beyond, the trajectory's points are not rotated (per-state ones are)
_SOBOL_MAX_DIM = 21201  # scipy.stats.qmc.Sobol's direction numbers
_U_MIN = 2.0**-53  # ndtri(u) finite: u in [2^-53, 1 - 2^-53]

_INTERVAL = (
    "; the 95% interval is Student t with {dof} degrees of freedom over {r} independent "
    "scrambles' means, clipped to [0, 1] (it assumes those means are near normal); where "
    "every scramble gives the same value, value -+ 3/{total} (the rule of three)"
)
_ROBOT = (
    "robot trajectories of the true nonlinear model from {r} independent scrambles of a "
    "Sobol sequence ({n} points each, normals by the inverse CDF)"
)
_CONTROL = (
    ", with the linearized position as a control variate (the same integral at "
    "p_bar_t + J_t^T z subtracted and its exact Gaussian mean added back: unbiased)"
)
EXACT_DISC_METHOD = (
    "conditional_qmc: estimate of P(collision at t), the average over {total} "
    + _ROBOT
    + " of the exact Gaussian integral of the obstacle centre (its Gaussian at state t) over "
    "the disc of summed radii given the robot's position (p_disc, or a fixed Gauss-Legendre "
    "rule accurate to 1e-10 absolute where the covariance is broad next to the disc; rows "
    "provably below 1e-20 set to 0)" + _CONTROL
)
EXACT_POLYGON_METHOD = (
    "conditional_qmc: estimate of P(collision at t), the average over {total} "
    + _ROBOT
    + " of the exact Gaussian integral of the obstacle centre over the Minkowski sum "
    "obstacle + (-robot) given the robot's position (the robot does not turn; rows "
    "provably below 1e-20 set to 0)" + _CONTROL
)
INNER_METHOD = (
    "conditional_qmc: estimate of P(collision at t), the average over {total} "
    + _ROBOT
    + " of the fraction of {m} obstacle centres (a scrambled Sobol net per scramble, "
    "randomly shifted per trajectory) that collide with the robot at its sampled pose "
    "(exact geometric test); used because this shape pair has no exact Gaussian "
    "integral at a given pose"
)
GRID_METHOD = (
    "conditional_qmc: estimate of P(collision at t), the average over {total} "
    + _ROBOT
    + " of the exact 1 - prod(1 - p_i) over the cells the footprint overlaps at the "
    "sampled pose"
)
TRAJECTORY_METHOD = (
    "conditional_qmc: estimate of P(any collision), the average over {total} "
    + _ROBOT
    + " of 1 - prod_k (1 - q_k) prod_g (1 - P_g), each obstacle drawn once per "
    "trajectory and independent of the others: q_k, unbiased for P(obstacle k meets the "
    "path | path), is for a circle pair with a static (or known-velocity) centre the "
    "exact normal mass of the union of the states' disc chords along one axis, averaged "
    "over {m} stratified points of the other axis truncated to where a chord exists, and "
    "otherwise the fraction of {m} obstacle centres (scrambled Sobol net, randomly shifted "
    "per trajectory) colliding at some state; P_g the exact path probability of grid g "
    "with its cells drawn once (collisions checked at the states only)"
)
TRAJECTORY_CONTROL = (
    "; with a control variate: the exact per-state integrals summed along the path, less "
    "the sum of the per-state estimates, times the regression slope fitted on the other "
    "scrambles (unbiased; the scrambles' values then share that slope's data)"
)


def conditional_qmc(
    model: MotionModel,
    uncertainty: Uncertainty,
    shape: Shape,
    controls: FloatArray,
    obstacles: Sequence[Obstacle],
    grids: Sequence[tuple[str, grid_mod.OccupancyGrid]],
    *,
    samples: int,
    seed: int,
    deadline: Deadline | None = None,
    scrambles: int = SCRAMBLES,
    inner_points: int = INNER_POINTS,
) -> EstimatorResult:
    """Conditional randomized-QMC estimates of every object's per-state collision
    probability and of the trajectory's (see the module docstring for the method).

    Parameters
    ----------
    model : MotionModel
        The robot's motion model (open loop).
    uncertainty : Uncertainty
        Its initial state, parameter, control and process noise.
    shape : Shape
        The robot's body-frame footprint (turns with ``model.heading_index``).
    controls : array (T, m)
        Commanded controls.
    obstacles : sequence of Obstacle
        Gaussian obstacles, static or moving.
    grids : sequence of (id, OccupancyGrid)
    samples : int
        Robot trajectories in all; ``scrambles`` * (samples // scrambles) are used
        (fewer scrambles when samples < 2 * scrambles, at least 2).
    seed : int
        In [0, 2**63): the scrambles' streams (:mod:`streams`, role QMC_SCRAMBLE).
    deadline : Deadline or None
        Checked between chunks.
    scrambles : int
        R, independent scrambles (>= 2).
    inner_points : int
        M, inner centre points per trajectory and obstacle (a power of two).

    Returns
    -------
    EstimatorResult
        One Estimate per obstacle and grid (value (T+1,), ci95 (T+1, 2)) and one for
        the trajectory (value (), ci95 (2,)), each with the samples used.

    Raises
    ------
    InvalidInputError
        If ``controls`` is not (T, m), ``samples`` < 4, ``scrambles`` < 2,
        ``inner_points`` is not a power of two, or a track's length is not T+1.
    DeadlineExceededError
        When ``deadline`` passes.
    """
    u_all = estimator_inputs(model, controls, samples, MIN_SAMPLES, seed)
    if scrambles < 2:
        raise InvalidInputError("scrambles must be >= 2", ("scrambles",))
    if inner_points < 1 or inner_points & (inner_points - 1):
        raise InvalidInputError("inner_points must be a power of two", ("inner_points",))
    steps = u_all.shape[0]
    for j, o in enumerate(obstacles):
        check_horizon(o.motion, steps, ("obstacles", j, "motion"))
    r_count = min(scrambles, int(samples) // 2)
    per = int(samples) // r_count
    layout = NoiseLayout.of(uncertainty, steps)
    if layout.dim > _SOBOL_MAX_DIM:
        raise InvalidInputError(
            f"conditional_qmc supports at most {_SOBOL_MAX_DIM} robot noise dimensions (scipy's "
            f"Sobol sequence), this trajectory has {layout.dim}",
            ("controls",),
        )
    plans = [_plan(o, shape, model, steps) for o in obstacles]
    dim = max(1, layout.dim)
    t1 = steps + 1
    # Every scramble's points [start, start + size) in one chunk of r_count * size rows.
    chunk = max(1, min(per, CHUNK_STATES // (t1 * inner_points * r_count)))
    streams = Streams(seed)
    sens = _sensitivities(model, uncertainty, u_all, layout, shape)
    nominal, _ = simulate_many(
        model, uncertainty, u_all[None], layout.draws(np.zeros((1, layout.dim)))
    )
    nominal_pos = _poses(model, nominal[0])[0, :, :2]
    for plan in plans:
        if plan.union is not None:
            plan.union = plan.union.along(nominal_pos)
    # Control variate: the linearized position p_lin = p_bar_t + J_t z is exactly
    # Gaussian, so the mean of f_t(p_lin) is one exact integral per state.
    linear = [_linear_exact(plan, nominal_pos, sens) if plan.exact else None for plan in plans]
    # The whole-path PCA needs an eigendecomposition of a D x D matrix: up to a size.
    pca = _PCA and layout.dim <= _PCA_MAX_DIM
    rotation = _pca_rotation(sens) if pca else None
    # Per-state simulations cost O(T^2) steps: up to a horizon.
    per_state = steps <= _PER_STATE_MAX_STEPS
    reflections = (
        _state_reflections(sens, layout) if _PCA and per_state else [[] for _ in range(steps + 1)]
    )
    k_obs, k_grid = len(obstacles), len(grids)
    samplers = [
        qmc.Sobol(d=dim, scramble=True, seed=streams.generator(QMC_SCRAMBLE, r))
        for r in range(r_count)
    ]
    # Obstacle k's inner net and its per-trajectory shifts, per scramble: its own stream.
    inner = [
        [
            _inner_rule(p.inner_dim, inner_points, streams.generator(QMC_SCRAMBLE, r, o.id))
            for r in range(r_count)
        ]
        for p, o in zip(plans, obstacles, strict=True)
    ]
    # Per scramble: sums over its points of every object's per-state value, and of the
    # trajectory value.
    sums = np.zeros((r_count, k_obs + k_grid, t1))
    traj = np.zeros(r_count)
    # The trajectory's control variate g = sum over exact obstacles and states of f_t on
    # the path: per scramble sum g, sum g h and sum g^2.
    moments = np.zeros((r_count, 3))
    for start in range(0, per, chunk):
        check_deadline(deadline)
        size = min(chunk, per - start)
        u = np.concatenate([_draw(sampler, size) for sampler in samplers])
        z = special.ndtri(np.clip(u[:, : layout.dim], _U_MIN, 1.0 - _U_MIN))
        # Orthogonal maps keep z standard normal; they put the directions that move the
        # robot most on the first (best distributed) Sobol coordinates: for the whole
        # path (trajectory) and for each state's pose (per-state values).
        path_z = z if rotation is None else z @ rotation.T
        states, _ = simulate_many(model, uncertainty, u_all[None], layout.draws(path_z))
        poses = _poses(model, states[0])
        if per_state:
            at_state, lin = _state_poses(
                model, uncertainty, u_all, z, reflections, sens, nominal_pos
            )
        else:  # long horizons: the path's own states (one simulation, not T + 1)
            at_state = poses
            lin = nominal_pos + np.einsum("nd,dti->nti", path_z, sens[:, :, :2])
        robot = PosedRobot(shape, poses)
        robot_at_state = PosedRobot(shape, at_state)
        survive = np.ones(r_count * size)
        control = np.zeros(r_count * size)

        def add(k: int, per_state: FloatArray, size: int = size) -> None:
            sums[:, k] += per_state.reshape(r_count, size, t1).sum(axis=1)

        for k, (o, plan) in enumerate(zip(obstacles, plans, strict=True)):
            shift = np.concatenate([_draw(shifts, size) for _, shifts in inner[k]])
            if plan.union is not None:
                survive *= 1.0 - _union_rule(plan.union, poses, shift[:, 0], inner_points)
                add(k, _controlled(plan, at_state, lin, linear[k]))
                control += _exact_states(plan, poses).sum(axis=1)
                continue
            net = np.repeat(np.stack([v for v, _ in inner[k]]), size, axis=0)  # (R size, M, q)
            hits = _inner_hits(o, plan, shape, robot, net, shift, model.dt, steps)
            if plan.exact is None:
                alone = _inner_hits(o, plan, shape, robot_at_state, net, shift, model.dt, steps)
                add(k, alone.mean(axis=1))
            else:
                add(k, _controlled(plan, at_state, lin, linear[k]))
                control += _exact_states(plan, poses).sum(axis=1)
            survive *= 1.0 - hits.any(axis=2).mean(axis=1)
        for g, (_, grid) in enumerate(grids):
            flat = at_state.reshape(-1, 3)
            add(k_obs + g, grid_mod.p_collision_given_pose(grid, shape, flat))
            survive *= 1.0 - grid_mod.p_collision_given_path(grid, shape, poses)
        hit = (1.0 - survive).reshape(r_count, size)
        traj += hit.sum(axis=1)
        gp = control.reshape(r_count, size)
        moments += np.stack([gp.sum(axis=1), (gp * hit).sum(axis=1), (gp * gp).sum(axis=1)], 1)
    total = r_count * per
    means, traj_means = sums / per, traj / per
    exact = [k for k, plan in enumerate(plans) if plan.exact is not None]
    traj_method = TRAJECTORY_METHOD
    if exact and _CV:
        traj_means = _trajectory_control(traj_means, traj, moments, means[:, exact], per)
        traj_method += TRAJECTORY_CONTROL
    fmt = {"r": r_count, "n": per, "total": total, "m": inner_points, "dof": r_count - 1}
    interval = _INTERVAL.format(**fmt)
    out_obs = []
    for k, plan in enumerate(plans):
        value, ci = _student(means[:, k], total)
        out_obs.append(Estimate(NAME, value, ci, total, plan.method.format(**fmt) + interval))
    out_grid = []
    for g in range(k_grid):
        value, ci = _student(means[:, k_obs + g], total)
        out_grid.append(Estimate(NAME, value, ci, total, GRID_METHOD.format(**fmt) + interval))
    value, ci = _student(traj_means, total)
    # An object no sampled pose came near (0 in every scramble and state) adds nothing
    # to the trajectory's spread; its rule-of-three share widens the interval.
    unresolved = int(np.sum(np.all(means == 0.0, axis=(0, -1))))
    ci = np.array([ci[0], min(1.0, float(ci[1]) + unresolved * 3.0 / total)])
    trajectory = Estimate(NAME, value, ci, total, traj_method.format(**fmt) + interval)
    return EstimatorResult(out_obs, out_grid, trajectory)


# --------------------------------------------------------------------------- plans


class _Plan:
    """How one obstacle is handled: its centre moments per state, the exact per-state
    region (``exact``: "disc" or "polygon", or None for the inner rule), the inner
    rule's dimension and the method string."""

    def __init__(
        self,
        mean: FloatArray,
        cov: FloatArray,
        exact: str | None,
        radius: float,
        vertices: FloatArray | None,
        inner_dim: int,
        velocity: bool,
        walk: bool,
        method: str,
    ) -> None:
        self.mean, self.cov = mean, cov
        self.exact, self.radius, self.vertices = exact, radius, vertices
        self.inner_dim, self.velocity, self.walk = inner_dim, velocity, walk
        self.method = method
        self.union: _Union | None = None
        # Principal axes of each S_t and the region's projections on them (screening).
        lam, vec = np.linalg.eigh(cov)
        self.axes = vec  # (T+1, 2, 2): columns are the axes
        self.sigma = np.sqrt(np.maximum(lam, 0.0))  # (T+1, 2)
        if exact == "disc":
            self.low = np.full((cov.shape[0], 2), -radius)
            self.high = -self.low
        elif exact == "polygon":
            assert vertices is not None
            proj = np.einsum("kj,tji->tki", vertices, vec)  # (T+1, K, 2)
            self.low, self.high = proj.min(axis=1), proj.max(axis=1)


def _plan(o: Obstacle, shape: Shape, model: MotionModel, steps: int) -> _Plan:
    mean, cov = centre_moments(o.mean, o.cov, o.motion, steps, model.dt)
    mean, cov = np.ascontiguousarray(mean), np.ascontiguousarray(cov)
    velocity, walk = (False, False) if o.motion is None else needs_normals(o.motion)
    inner_dim = 2 + 2 * velocity + 2 * steps * walk
    args = (inner_dim, velocity, walk)
    if isinstance(shape, Circle) and isinstance(o.shape, Circle):
        radius = shape.radius + o.shape.radius
        plan = _Plan(mean, cov, "disc", radius, None, *args, EXACT_DISC_METHOD)
        # c_t = c_0 + (E[c_t] - c_hat) exactly: static, or a known velocity and no walk.
        drifts = o.motion is None or not (velocity or walk or isinstance(o.motion, Track))
        if drifts and np.linalg.eigvalsh(o.cov)[0] > 1e-12 * max(float(np.trace(o.cov)), 1e-300):
            plan.union = _Union.of(o.mean, o.cov, mean - o.mean, radius)
        return plan
    if isinstance(shape, Polygon) and isinstance(o.shape, Polygon) and model.heading_index is None:
        region = minkowski_sum(o.shape.vertices, -shape.vertices)
        return _Plan(mean, cov, "polygon", 0.0, region, *args, EXACT_POLYGON_METHOD)
    return _Plan(mean, cov, None, 0.0, None, *args, INNER_METHOD)


def _sensitivities(
    model: MotionModel,
    uncertainty: Uncertainty,
    controls: FloatArray,
    layout: NoiseLayout,
    shape: Shape,
) -> FloatArray:
    """J (D, T+1, 3): the sensitivity of each state's pose (x, y and, for a turning
    polygon, heading times its bounding radius; else 0) to the noise vector at z = 0,
    by forward differences of the true model (non-finite entries set to 0)."""
    d, t1 = layout.dim, controls.shape[0] + 1
    if d == 0:
        return np.zeros((0, t1, 3))
    eps = 1e-6
    scale = np.array([1.0, 1.0, 0.0])
    if not isinstance(shape, Circle) and model.heading_index is not None:
        scale[2] = shape.bounding_radius
    base, _ = simulate_many(model, uncertainty, controls[None], layout.draws(np.zeros((1, d))))
    origin = _poses(model, base[0])[0]
    sens = np.empty((d, t1, 3))
    for start in range(0, d, _SENS_BLOCK):  # D + 1 paths, a block at a time
        stop = min(d, start + _SENS_BLOCK)
        z = np.zeros((stop - start, d))
        z[np.arange(stop - start), np.arange(start, stop)] = eps
        states, _ = simulate_many(model, uncertainty, controls[None], layout.draws(z))
        with np.errstate(all="ignore"):
            sens[start:stop] = (_poses(model, states[0]) - origin) * scale / eps
    return np.where(np.isfinite(sens), sens, 0.0)


def _pca_rotation(sens: FloatArray) -> FloatArray:
    """The PCA construction of quasi-Monte Carlo (Acworth, Broadie and Glasserman) for
    the whole path: an orthogonal (D, D) matrix whose columns are the eigenvectors,
    largest first, of sum_t J_t^T J_t. Any orthogonal matrix keeps z ~ N(0, I): this
    choice only decides which Sobol coordinates drive which directions."""
    flat = sens.reshape(sens.shape[0], -1)
    _, vec = np.linalg.eigh(flat @ flat.T)
    return np.ascontiguousarray(vec[:, ::-1])


def _state_reflections(sens: FloatArray, layout: NoiseLayout) -> list[list[FloatArray]]:
    """Per state t, Householder vectors w (D_t,) whose product Q_t = H_1 H_2 ... (H = I -
    2 w w^T) maps the first Sobol coordinates onto the (at most 3) principal directions
    of J_t, the sensitivity of that state's pose to the D_t normals it depends on (the
    initial state, parameters and the first t steps' noise)."""
    out: list[list[FloatArray]] = []
    for t in range(sens.shape[1]):
        d_t = layout.n_state + layout.n_param + t * layout.per_step
        jt = sens[:d_t, t, :]  # (D_t, 3)
        if d_t == 0:
            out.append([])
            continue
        basis, sv, _ = np.linalg.svd(jt, full_matrices=False)
        keep = sv > 1e-9 * sv[0] if sv.size and sv[0] > 0 else np.zeros(sv.size, dtype=bool)
        out.append(_householders(basis[:, keep]))
    return out


def _householders(basis: FloatArray) -> list[FloatArray]:
    """Householder vectors of the QR factorisation of ``basis`` (d, k), orthonormal
    columns: Q = H_1 ... H_k has Q e_i = +-basis[:, i] (R of orthonormal columns is a
    diagonal of signs) and is orthogonal."""
    a = basis.copy()
    d, k = a.shape
    out = []
    for i in range(k):
        x = a[i:, i]
        alpha = -math.copysign(float(np.linalg.norm(x)), float(x[0]))
        w = np.zeros(d)
        w[i:] = x
        w[i] -= alpha
        norm = float(np.linalg.norm(w))
        if norm == 0.0:
            continue
        w /= norm
        a -= 2.0 * np.outer(w, w @ a)
        out.append(w)
    return out


def _state_poses(
    model: MotionModel,
    uncertainty: Uncertainty,
    controls: FloatArray,
    z: FloatArray,
    reflections: list[list[FloatArray]],
    sens: FloatArray,
    nominal: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Poses (N, T+1, 3): state t's pose simulated from its own rotated normals
    ``z_t = Q_t z[:, :D_t]`` (rows: z Q_t^T = z H_k ... H_1), t steps of the true model;
    and the linearized positions (N, T+1, 2) ``nominal_t + z_t J_t`` of the same
    normals (J_t = ``sens[:D_t, t, :2]``)."""
    n, t1 = z.shape[0], len(reflections)
    out = np.empty((n, t1, 3))
    lin = np.empty((n, t1, 2))
    for t in range(t1):
        layout = NoiseLayout.of(uncertainty, t)
        zt = z[:, : layout.dim].copy()
        for w in reversed(reflections[t]):
            zt -= 2.0 * np.outer(zt @ w, w)
        states, _ = simulate_many(model, uncertainty, controls[None, :t], layout.draws(zt))
        out[:, t] = _poses(model, states[0][:, -1:])[:, 0]
        lin[:, t] = nominal[t] + zt @ sens[: layout.dim, t, :2]
    return out, lin


class _Union:
    """The swept union of a circle pair whose centre is c_t = c_0 + drift_t with c_0 =
    c_hat + eta a1 + xi a2, (eta, xi) independent standard normals (a1 = L n_eta,
    a2 = L n_xi for a factor L L^T = Sigma_c and orthonormal whitened directions; see
    :meth:`along`)."""

    def __init__(
        self, centre: FloatArray, drift: FloatArray, a1: FloatArray, a2: FloatArray, radius: float
    ) -> None:
        self.centre, self.drift, self.a1, self.a2, self.radius = centre, drift, a1, a2, radius

    @classmethod
    def of(cls, centre: FloatArray, cov: FloatArray, drift: FloatArray, radius: float) -> _Union:
        lam, vec = np.linalg.eigh(cov)
        root = (vec * np.sqrt(lam)) @ vec.T  # symmetric square root (full rank here)
        return cls(centre, drift, root[:, 1], root[:, 0], radius)

    def along(self, nominal: FloatArray) -> _Union:
        """The same union with xi (the exactly integrated axis) pointing, in whitened
        coordinates, from the centre's mean to the nearest of the discs of ``nominal``
        (T+1, 2), the robot's path at z = 0: there the mass is (the design point), so
        the stratified axis eta runs across the mean, where the chord masses g(eta)
        vary slowly."""
        root = np.column_stack([self.a2, self.a1])  # back to L (any factor works)
        w = np.linalg.solve(root, (nominal - self.drift - self.centre).T).T
        dist = np.hypot(w[:, 0], w[:, 1])
        near = w[int(np.argmin(dist))]
        norm = float(np.hypot(*near))
        n_xi = near / norm if norm > 1e-12 and np.isfinite(norm) else np.array([1.0, 0.0])
        n_eta = np.array([-n_xi[1], n_xi[0]])
        return _Union(self.centre, self.drift, root @ n_eta, root @ n_xi, self.radius)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _union_rule(u: _Union, poses: FloatArray, shift: FloatArray, points: int) -> FloatArray:
    """q (N,): P(c_0 in U(X) | X), U the union over t of the discs |c_0 + drift_t - p_t|
    <= R along each path, estimated without bias.

    With c_0 = c_hat + eta a1 + xi a2 and d_t = p_t - drift_t - c_hat, disc t is
    |d_t - eta a1 - xi a2| <= R: for a given eta a chord in xi (an interval, possibly
    empty), so g(eta) = P(xi in the union of the chords) is exact (intervals sorted by
    their lower ends; interval i adds [max(lo_i, max_{j<i} hi_j), hi_i]; each normal
    mass from the tail it lies in). g vanishes outside the band [eta_lo, eta_hi] where
    some chord is not empty, so

        q = (Phi(eta_hi) - Phi(eta_lo)) E[g(eta) | eta in band],

    the conditional expectation by M stratified points of the truncated normal,
    eta_j = Phi^-1(Phi(eta_lo) + (Phi(eta_hi) - Phi(eta_lo)) (j + w) / M), w the
    trajectory's own uniform (each eta_j an exact draw given the band: unbiased)."""
    d = poses[:, :, :2] - u.drift - u.centre  # (N, T+1, 2)
    a1, a2, r = u.a1, u.a2, u.radius
    n2 = float(a2 @ a2)
    kappa = float(_cross(a2, a1))  # != 0: a1, a2 independent
    # Chord t is not empty iff |a2 x d_t - eta kappa| <= |a2| R.
    c = _cross(np.broadcast_to(a2, d.shape), d)  # (N, T+1)
    ends = (c[..., None] + np.array([-1.0, 1.0]) * math.sqrt(n2) * r) / kappa
    lo_t, hi_t = ends.min(axis=2), ends.max(axis=2)
    lo, hi = lo_t.min(axis=1), hi_t.max(axis=1)  # the band (N,)
    # Sample the band on its lower-tail side (reflected when it lies above 0), so its
    # normal mass and the inverse CDF never form 1 - (1 - tiny).
    flip = lo > 0.0
    sign = np.where(flip, -1.0, 1.0)
    lo_f, hi_f = np.where(flip, -hi, lo), np.where(flip, -lo, hi)
    f_lo, f_hi = special.ndtr(lo_f), special.ndtr(hi_f)
    band = f_hi - f_lo
    strata = (np.arange(points)[None, :] + shift[:, None]) / points  # (N, M)
    level = f_lo[:, None] + band[:, None] * strata
    eta = sign[:, None] * special.ndtri(np.clip(level, f_lo[:, None], f_hi[:, None]))
    eta = np.clip(eta, lo[:, None], hi[:, None])
    # e = d_t - eta a1 (N, M, T+1, 2); chord |e - xi a2| <= R in xi.
    e = d[:, None, :, :] - eta[:, :, None, None] * a1
    mid = (e @ a2) / n2
    h2 = n2 * r * r - _cross(np.broadcast_to(a2, e.shape), e) ** 2
    meets = h2 >= 0.0
    half = np.sqrt(np.where(meets, h2, 0.0)) / n2
    lo_x = np.where(meets, mid - half, np.inf)
    hi_x = np.where(meets, mid + half, -np.inf)
    order = np.argsort(lo_x, axis=2)
    lo_x = np.take_along_axis(lo_x, order, axis=2)
    hi_x = np.take_along_axis(hi_x, order, axis=2)
    reach = np.maximum.accumulate(hi_x, axis=2)
    start = lo_x.copy()
    start[:, :, 1:] = np.maximum(lo_x[:, :, 1:], reach[:, :, :-1])
    adds = hi_x > start
    # Phi(hi) - Phi(start) as Phi(-start) - Phi(-hi) when start > 0: no 1 - 1 cancellation.
    upper = start > 0.0
    x = np.where(adds, np.where(upper, -hi_x, start), 0.0)
    y = np.where(adds, np.where(upper, -start, hi_x), 0.0)
    g = np.clip((special.ndtr(y) - special.ndtr(x)).sum(axis=2), 0.0, 1.0)  # (N, M)
    return np.clip(band * g.mean(axis=1), 0.0, 1.0)


def _inner_rule(dim: int, points: int, rng: np.random.Generator) -> tuple[FloatArray, qmc.Sobol]:
    """An obstacle's inner rule for one scramble: a scrambled Sobol net of ``points`` (a
    power of two) points in [0, 1)^dim, and an independently scrambled Sobol sequence
    whose s-th point shifts the net for trajectory s (uniform and independent of the
    robot's s-th point, so each shifted centre is an exact draw of the obstacle)."""
    net = qmc.Sobol(d=dim, scramble=True, seed=rng).random_base2(points.bit_length() - 1)
    return net, qmc.Sobol(d=dim, scramble=True, seed=rng)


def _draw(sampler: qmc.Sobol, size: int) -> FloatArray:
    """The next ``size`` points of a Sobol sequence (chunks of a power-of-two total need
    not be powers of two themselves: scipy's balance warning does not apply)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return sampler.random(size)


def _poses(model: MotionModel, states: FloatArray) -> FloatArray:
    """Poses (N, T+1, 3) (x, y, heading) of states (N, T+1, n); heading 0 without one."""
    h = model.heading_index
    heading = states[..., h] if h is not None else np.zeros(states.shape[:-1])
    return np.concatenate([states[..., :2], heading[..., None]], axis=-1)


# --------------------------------------------------------------------------- per state


def _exact_states(plan: _Plan, poses: FloatArray) -> FloatArray:
    """f_t(x) (N, T+1): the exact Gaussian integral of the centre over the collision
    region at each sampled pose; rows provably below 1e-20 are 0."""
    n, t1 = poses.shape[:2]
    rel = poses[:, :, :2] - plan.mean  # (N, T+1, 2): the mean of r = p - c_t
    # Coordinates on S_t's principal axes; distance outside the region's projection.
    proj = np.einsum("ntj,tji->nti", rel, plan.axes)
    gap = np.maximum(plan.low - proj, proj - plan.high)  # (N, T+1, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(plan.sigma > 0, gap / plan.sigma, np.where(gap > 0, np.inf, -np.inf))
    live = np.flatnonzero(~np.any(z > SCREEN_Z, axis=2).reshape(-1))
    out = np.zeros(n * t1)
    if live.size:
        t_of = live % t1
        mean = rel.reshape(-1, 2)[live]
        cov = plan.cov[t_of]
        if plan.exact == "disc":
            out[live] = _p_disc_rows(mean, plan, t_of)
        else:
            assert plan.vertices is not None
            out[live] = p_convex_polygon(mean, cov, plan.vertices)
    return out.reshape(n, t1)


def _trajectory_control(
    values: FloatArray, hits: FloatArray, moments: FloatArray, per_state: FloatArray, per: int
) -> FloatArray:
    """Scramble r's trajectory value with a control variate: h_r - beta_{-r} B_r, where
    B_r = mean of g over its paths - sum of its own per-state estimates (E[B_r] = 0:
    both estimate sum_t P_t) and beta_{-r} the regression slope of h on g pooled over
    the OTHER scrambles (independent of B_r, so E[beta_{-r} B_r] = 0: unbiased)."""
    g, gh, gg = moments.T
    b = g / per - per_state.sum(axis=(1, 2))
    cov = gh - g * hits / per  # within-scramble centred sums
    var = gg - g * g / per
    cov_rest, var_rest = cov.sum() - cov, var.sum() - var
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.where(var_rest > 0, cov_rest / var_rest, 0.0)
    return values - beta * b


def _controlled(
    plan: _Plan, poses: FloatArray, lin: FloatArray, linear: FloatArray | None
) -> FloatArray:
    """f_t(x) - f_t(p_lin) + E[f_t(p_lin)] (N, T+1): unbiased for P(collision at t), and
    of low variance where the pose is close to linear in the noise."""
    assert linear is not None
    if not _CV:
        return _exact_states(plan, poses)
    return _exact_states(plan, poses) - _exact_states(plan, lin) + linear


def _linear_exact(plan: _Plan, nominal: FloatArray, sens: FloatArray) -> FloatArray:
    """E[f_t(p_lin)] (T+1,) for p_lin ~ N(nominal_t, J_t^T J_t), J_t = sens[:, t, :2]:
    the exact integral of N(nominal_t - m_t, J_t^T J_t + S_t) over the region."""
    jt = sens[:, :, :2]
    cov = np.einsum("dti,dtj->tij", jt, jt) + plan.cov
    mean = nominal - plan.mean
    if plan.exact == "disc":
        return p_disc(mean, cov, np.full(mean.shape[0], plan.radius))
    assert plan.vertices is not None
    return p_convex_polygon(mean, cov, plan.vertices)


def _p_disc_rows(mean: FloatArray, plan: _Plan, t_of: NDArray[np.intp]) -> FloatArray:
    """p_disc(mean, S_t, R) of rows at states ``t_of``: rows of a state whose covariance
    is broad next to the disc (:func:`p_disc_fixed`'s fast rule), the rest by
    :func:`disc.p_disc`."""
    out = np.empty(mean.shape[0])
    states = np.unique(t_of)
    # A static obstacle has one covariance: every row at once.
    if np.all(plan.cov == plan.cov[0]):
        return p_disc_fixed(mean, plan.cov[0], plan.radius)
    for t in states:
        rows = np.flatnonzero(t_of == t)
        out[rows] = p_disc_fixed(mean[rows], plan.cov[t], plan.radius)
    return out


#: Gauss-Legendre nodes of the fixed-covariance rule by the ratio s_min / R at least
#: this; below the smallest ratio p_disc integrates (see p_disc_fixed).
_FIXED_RULES = (
    (1.0, np.polynomial.legendre.leggauss(16)),
    (0.5, np.polynomial.legendre.leggauss(20)),
    (0.35, np.polynomial.legendre.leggauss(24)),
    (0.25, np.polynomial.legendre.leggauss(32)),
)
_FIXED_WINDOW = 10.0  # standard deviations of the narrow axis kept each side of its mean


def p_disc_fixed(mean: FloatArray, cov: FloatArray, radius: float) -> FloatArray:
    """P(|r| <= radius) for r ~ N(mean_i, cov): many means, ONE covariance.

    In the principal axes of ``cov`` (s_x >= s_y, the frame computed once),
    ``y = R sin(theta)`` turns the disc integral into

        P = int R cos(theta) phi((y - m_y) / s_y) / s_y
                [Phi((c - m_x) / s_x) - Phi((-c - m_x) / s_x)] dtheta,   c = R cos(theta),

    smooth in theta (no square-root end singularity), over ``|y - m_y| <= 10 s_y``
    (the mass left out is below 2 Phi(-10) = 1.5e-23). When the Gaussian is broad next
    to the disc (``s_y >= R / 4``) the integrand varies slowly over the interval and a
    fixed Gauss-Legendre rule is accurate to 1e-10 absolute and 1e-6 relative where
    P > 1e-12 (16 nodes for s_y >= R, 20 for >= R / 2, 24 for >= 0.35 R, else 32;
    measured against :func:`disc.p_disc` on 300 random cases per tier: at most 1e-11
    absolute, 4e-7 relative; tested in tests/engine/test_conditional_qmc.py); otherwise
    every row goes to :func:`disc.p_disc` (exact to 1e-9 relative).

    Parameters
    ----------
    mean : array (N, 2)
        Means of r (m).
    cov : array (2, 2)
        Its covariance (m^2), symmetric PSD.
    radius : float
        R > 0 (m).

    Returns
    -------
    array (N,)
        The probabilities.
    """
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    if mean.ndim != 2 or mean.shape[1] != 2 or cov.shape != (2, 2):
        raise ValueError(f"mean must be (N, 2) and cov (2, 2), got {mean.shape}, {cov.shape}")
    lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
    sx, sy = math.sqrt(max(lam[1], 0.0)), math.sqrt(max(lam[0], 0.0))
    rule = next((r for ratio, r in _FIXED_RULES if sy >= ratio * radius), None)
    if rule is None or mean.shape[0] == 0:
        return p_disc(mean, np.broadcast_to(cov, (mean.shape[0], 2, 2)), np.full(len(mean), radius))
    nodes, weights = rule
    mx, my = mean @ vec[:, 1], mean @ vec[:, 0]
    lo = np.clip((my - _FIXED_WINDOW * sy) / radius, -1.0, 1.0)
    hi = np.clip((my + _FIXED_WINDOW * sy) / radius, -1.0, 1.0)
    a, b = np.arcsin(lo), np.arcsin(hi)
    half = 0.5 * (b - a)
    theta = (0.5 * (a + b))[:, None] + half[:, None] * nodes
    c = radius * np.cos(theta)
    zy = (radius * np.sin(theta) - my[:, None]) / sy
    # Phi(up) - Phi(down) with up = (c - m_x) / s_x >= down = (-c - m_x) / s_x, as
    # Phi(hi) - Phi(lo) with hi + lo <= 0 (reflected when m_x < 0: Phi(-down) - Phi(-up)),
    # so lo is the far tail: no 1 - 1 cancellation.
    shift = (np.abs(mx) / sx)[:, None]
    width = c / sx
    mass = special.ndtr(width - shift)
    mass -= special.ndtr(-width - shift)
    f = np.exp(-0.5 * zy * zy)
    f *= mass
    f *= c
    return np.clip((f @ weights) * half / (sy * math.sqrt(2.0 * math.pi)), 0.0, 1.0)


# --------------------------------------------------------------------------- inner rule


def _inner_hits(
    o: Obstacle,
    plan: _Plan,
    shape: Shape,
    robot: PosedRobot,
    net: FloatArray,
    shift: FloatArray,
    dt: float,
    steps: int,
) -> BoolArray:
    """hits (N, M, T+1): the robot at state t of trajectory s overlaps the obstacle at
    inner centre j of that trajectory (net point j shifted by the trajectory's own
    uniforms, mapped to a centre path by the obstacle's motion model)."""
    n, m, t1 = shift.shape[0], net.shape[-2], steps + 1
    u = net + shift[:, None, :]  # net (M, q) or one per row (N, M, q)
    u -= np.floor(u)
    zz = special.ndtri(np.clip(u, _U_MIN, 1.0 - _U_MIN)).reshape(n * m, -1)
    if o.motion is None:
        centres = o.mean + zz @ covariance_factor(o.cov).T  # (N M, 2)
    else:
        velocity = zz[:, 2:4] if plan.velocity else None
        rest = 2 + 2 * plan.velocity
        walk = None
        if plan.walk:
            walk = np.ascontiguousarray(zz[:, rest:].reshape(n * m, steps, 2).transpose(1, 0, 2))
        normals = MotionNormals(zz[:, :2], velocity, walk)
        centres = sample_centres(o.mean, o.cov, o.motion, steps, dt, normals)  # (N M, T+1, 2)
    if isinstance(shape, Circle) and isinstance(o.shape, Circle):
        reach = shape.radius + o.shape.radius
        pos = robot.poses[:, None, :, :2]  # (N, 1, T+1, 2)
        c = centres.reshape(n, m, 1, 2) if centres.ndim == 2 else centres.reshape(n, m, t1, 2)
        d = pos - c
        return np.einsum("nmti,nmti->nmt", d, d) <= reach * reach
    repeated = PosedRobot(shape, np.repeat(robot.poses, m, axis=0))
    return sampled_collisions(repeated, o.shape, centres).reshape(n, m, t1)


# --------------------------------------------------------------------------- interval


def _student(x: FloatArray, samples: int) -> tuple[FloatArray, FloatArray]:
    """Mean over the first axis (R scrambles) and its 95% Student-t interval
    (R - 1 degrees of freedom), clipped to [0, 1]; ci has a trailing axis of 2.

    Where every scramble gives the same value (typically 0: no sampled pose reached
    the object) the t interval has zero width; it is widened to value -+ 3 / samples,
    the rule of three for ``samples`` independent trajectories."""
    r = x.shape[0]
    value = x.mean(axis=0)
    spread = x.std(axis=0, ddof=1)
    half = np.where(spread > 0, stats.t.ppf(0.975, r - 1) * spread / math.sqrt(r), 3.0 / samples)
    ci = np.stack([value - half, value + half], axis=-1)
    return np.clip(value, 0.0, 1.0), np.clip(ci, 0.0, 1.0)
