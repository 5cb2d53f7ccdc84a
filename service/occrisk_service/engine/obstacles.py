"""Gaussian obstacles: relative-position distributions and collision probabilities.

An obstacle has a body-frame shape and an uncertain centre c ~ N(c_hat, Sigma_c),
drawn once per trajectory (a static obstacle does not re-roll between steps).
With the robot position p ~ N(mu_p, Sigma_p) independent of c (lesson, problem 5),

    r = p - c ~ N(mu_p - c_hat, Sigma_p + Sigma_c).

A moving obstacle (``motion``, :mod:`moving`) has a centre c_t per state; then
r_t ~ N(mu_t - E[c_t], Sigma_t + Cov(c_t)) exactly, and everything below applies
per state unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .disc import p_disc
from .errors import InvalidInputError
from .moving import Motion, centre_moments
from .region import (
    minkowski_sum,
    p_convex_polygon,
    p_rounded_polygon_bound,
    p_rounded_polygon_bounds,
)
from .shapes import Circle, ConvexShape, Polygon, Shape, bounding_radius, inscribed_radius

FloatArray = NDArray[np.float64]

EXACT_DISC_METHOD = (
    "gaussian_disc_integral: exact integral of the Gaussian relative-position density "
    "over the disc of summed radii"
)
EXACT_POLYGON_METHOD = (
    "gaussian_polygon_integral: exact integral of the Gaussian relative-position density "
    "over the Minkowski sum obstacle + (-robot) (both polygons; the robot does not turn)"
)
ROUNDED_POLYGON_METHOD = (
    "rounded_polygon_bounds: the collision region polygon + disc lies between the polygon "
    "plus an inscribed and plus a circumscribed 64-gon of the disc; the Gaussian "
    "integral over the outer one is the upper bound, over the inner one the lower bound"
)
BOUNDING_DISC_METHOD = (
    "bounding_circles: exact Gaussian integral over the disc of summed bounding radii "
    "(robot about its pose origin, obstacle about its centre), which contains every "
    "colliding relative position, hence an upper bound; analytic_lower_bound uses the "
    "inscribed radius of the robot (0 if it does not contain its own origin)"
)
TURNING_POLYGON_METHOD = (
    "turning_robot_bounds: the robot, whatever its heading, lies inside its bounding "
    "circle and contains its inscribed circle; obstacle + those discs bound the collision "
    "region (Gaussian integrals over polygon + 64-gon), upper and lower"
)
NONCONVEX_POLYGON_METHOD = (
    "convex_hull_bounds: a shape is not convex; upper bound: exact Gaussian integral over "
    "the Minkowski sum of the convex hulls, obstacle hull + (-robot hull), which contains "
    "the collision region; lower bound: the same over obstacle part + (-robot part), the "
    "largest-area convex part of each non-convex shape (a convex shape is its own part), "
    "which the collision region contains (the robot does not turn)"
)
NONCONVEX_ROUNDED_METHOD = (
    "convex_hull_bounds: the polygon is not convex; upper bound: the outer "
    "rounded_polygon_bounds integral (polygon + circumscribed 64-gon of the disc) over its "
    "convex hull, which contains it; lower bound: the inner one (polygon + inscribed "
    "64-gon) over its largest-area convex part, which it contains"
)
NONCONVEX_TURNING_METHOD = (
    "convex_hull_bounds, turning robot: the robot, whatever its heading, lies inside its "
    "bounding circle and contains its inscribed circle (0 if it does not contain its own "
    "origin); upper bound: Gaussian integral over the obstacle's convex hull + the "
    "bounding disc, lower bound: over the obstacle's largest-area convex part + the "
    "inscribed disc (polygon + 64-gon; for a circular obstacle the disc of summed radii)"
)


@dataclass(frozen=True, eq=False)
class Obstacle:
    """An obstacle: ``shape`` in its body frame (fixed yaw applied), centre ``mean``
    (2,) and covariance ``cov`` (2, 2) at t = 0, in m and m^2; ``motion`` None (static)
    or its motion model (:mod:`moving`; a track's state 0 is ``mean`` and ``cov``)."""

    id: str
    shape: Shape
    mean: FloatArray
    cov: FloatArray
    motion: Motion | None = None


@dataclass(frozen=True)
class AnalyticCollision:
    """Per-step analytic collision probability with its provenance.

    ``value`` (T+1,); ``kind`` is ``"exact"`` or ``"upper_bound"`` (for the Gaussian
    belief); ``lower_bound`` (T+1,) or None.
    """

    value: FloatArray
    kind: str
    method: str
    lower_bound: FloatArray | None


def relative_position(
    position_mean: FloatArray, position_cov: FloatArray, obstacle: Obstacle, dt: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Distribution of the relative position r = p - c at each state (lesson, problem 5).

    Parameters
    ----------
    position_mean : array (T+1, 2)
        Robot position means mu_p (m).
    position_cov : array (T+1, 2, 2)
        Robot position covariances Sigma_p (m^2).
    obstacle : Obstacle
    dt : float
        The robot's time step (s): state t is at time t dt (used by a moving obstacle).

    Returns
    -------
    mean : array (T+1, 2)
        mu_p - c_hat, or mu_t - E[c_t] for a moving obstacle.
    cov : array (T+1, 2, 2)
        Sigma_p + Sigma_c, or Sigma_t + Cov(c_t) (robot and obstacle independent).

    Raises
    ------
    InvalidInputError
        ``("motion", "mean")`` for a track whose length is not T+1.
    """
    if obstacle.motion is None:
        return position_mean - obstacle.mean, position_cov + obstacle.cov
    steps = position_mean.shape[0] - 1
    mean, cov = centre_moments(obstacle.mean, obstacle.cov, obstacle.motion, steps, dt)
    return position_mean - mean, position_cov + cov


@dataclass(frozen=True, eq=False)
class AnalyticCase:
    """One candidate of :func:`analytic_collisions_many`: the robot's shape, the
    relative position's moments for each obstacle, lists of arrays (T+1, 2) and
    (T+1, 2, 2), and whether the robot turns with its heading."""

    robot_shape: Shape
    relative_means: list[FloatArray]
    relative_covs: list[FloatArray]
    robot_turns: bool


def analytic_collisions(
    robot_shape: Shape,
    relative_means: list[FloatArray],
    relative_covs: list[FloatArray],
    obstacles: list[Obstacle],
    *,
    robot_turns: bool,
) -> list[AnalyticCollision]:
    """:func:`analytic_collision` for every obstacle, with the exact disc integrals of
    all circle pairs evaluated in one vectorized call.

    Parameters
    ----------
    robot_shape : Shape
    relative_means, relative_covs : lists of arrays (T+1, 2) and (T+1, 2, 2)
        The relative position's moments for each obstacle.
    obstacles : list of Obstacle
    robot_turns : bool

    Returns
    -------
    list of AnalyticCollision
        In the order of ``obstacles``.

    Raises
    ------
    InvalidInputError
        With ``loc`` ``(k, *loc)`` for obstacle k.
    """
    case = AnalyticCase(robot_shape, relative_means, relative_covs, robot_turns)
    try:
        return analytic_collisions_many([case], obstacles)[0]
    except InvalidInputError as exc:
        raise InvalidInputError(exc.message, exc.loc[1:]) from None


def analytic_collisions_many(
    cases: list[AnalyticCase], obstacles: list[Obstacle]
) -> list[list[AnalyticCollision]]:
    """:func:`analytic_collision` for every case (candidate) and obstacle, with the exact
    disc integrals of all circle pairs of all cases in one vectorized call.

    :func:`disc.p_disc` treats its rows independently, so each case's values are
    those of :func:`analytic_collisions` for it alone, bit for bit.

    Parameters
    ----------
    cases : list of AnalyticCase
        Each with one relative-position mean and covariance per obstacle.
    obstacles : list of Obstacle

    Returns
    -------
    list of list of AnalyticCollision
        ``[i][k]`` for case i and obstacle k.

    Raises
    ------
    InvalidInputError
        With ``loc`` ``(i, k, *loc)`` for case i and obstacle k (the first in order).
    """
    rows = [
        (i, k)
        for i, case in enumerate(cases)
        for k, o in enumerate(obstacles)
        if isinstance(case.robot_shape, Circle) and isinstance(o.shape, Circle)
    ]
    out: dict[tuple[int, int], AnalyticCollision] = {}
    if rows:
        means = [cases[i].relative_means[k] for i, k in rows]
        radii = [
            np.full(m.shape[0], _summed_radius(cases[i].robot_shape, obstacles[k].shape))
            for (i, k), m in zip(rows, means, strict=True)
        ]
        try:
            values = _p_disc_distinct(
                np.concatenate(means),
                np.concatenate([cases[i].relative_covs[k] for i, k in rows]),
                np.concatenate(radii),
            )
        except InvalidInputError:
            values = None  # find the pair at fault below, one by one
        if values is not None:
            ends = np.cumsum([m.shape[0] for m in means])[:-1]
            for key, value in zip(rows, np.split(values, ends), strict=True):
                out[key] = AnalyticCollision(value, "exact", EXACT_DISC_METHOD, None)
    result = []
    for i, case in enumerate(cases):
        row = []
        for k, o in enumerate(obstacles):
            if (i, k) not in out:
                try:
                    out[i, k] = analytic_collision(
                        case.robot_shape,
                        case.relative_means[k],
                        case.relative_covs[k],
                        o,
                        robot_turns=case.robot_turns,
                    )
                except InvalidInputError as exc:
                    raise InvalidInputError(exc.message, (i, k)) from None
            row.append(out[i, k])
        result.append(row)
    return result


def _p_disc_distinct(mean: FloatArray, cov: FloatArray, radius: FloatArray) -> FloatArray:
    """:func:`disc.p_disc` with each distinct row integrated once (candidates of a batch
    often share states: the start, a common prefix of controls). Rows are compared bit
    for bit, and p_disc's rows are independent, so the values are those of p_disc."""
    rows = np.column_stack([mean, cov.reshape(-1, 4), radius])
    distinct, first, inverse = np.unique(
        np.ascontiguousarray(rows).view(np.uint64), axis=0, return_index=True, return_inverse=True
    )
    if distinct.shape[0] == rows.shape[0]:
        return p_disc(mean, cov, radius)
    return p_disc(mean[first], cov[first], radius[first])[inverse.reshape(-1)]


def _summed_radius(a: Shape, b: Shape) -> float:
    assert isinstance(a, Circle) and isinstance(b, Circle)
    return a.radius + b.radius


def analytic_collision(
    robot_shape: Shape,
    relative_mean: FloatArray,
    relative_cov: FloatArray,
    obstacle: Obstacle,
    *,
    robot_turns: bool,
) -> AnalyticCollision:
    """Analytic collision probability at each state from the relative-position Gaussian.

    The shapes overlap exactly when r lies in the Minkowski sum O + (-R) of the
    obstacle O and the reflected robot R, so P = integral of N(r) over that region:

    - circle vs circle: a disc, exact (:func:`disc.p_disc`);
    - a fixed-orientation polygon robot (``robot_turns`` False) vs a polygon: a
      polygon, exact (:func:`region.p_convex_polygon`);
    - circle vs polygon, either way round: a polygon rounded by a disc, bracketed by
      polygons to within ~1e-3 of the disc radius (:func:`region.p_rounded_polygon_bounds`);
    - a polygon robot that turns with its heading: R lies inside its bounding circle
      and contains its inscribed circle (0 if it does not contain its own origin),
      which bound the region from outside and inside.

    A non-convex polygon on either side gives kind ``"upper_bound"``: the region
    built as above from the convex HULLS contains the collision region (upper bound),
    and the one built from the largest-area convex PART of each non-convex shape (for
    a turning robot: its inscribed circle) is contained in it (lower bound).

    Parameters
    ----------
    robot_shape : Shape
    relative_mean : array (T+1, 2)
    relative_cov : array (T+1, 2, 2)
    obstacle : Obstacle
    robot_turns : bool
        Whether the robot's footprint rotates with a (random) heading.
    """
    obs = obstacle.shape
    if not (robot_shape.is_convex and obs.is_convex):
        return _non_convex_collision(robot_shape, relative_mean, relative_cov, obs, robot_turns)
    # A convex shape is its own hull.
    return _convex_collision(robot_shape.hull, relative_mean, relative_cov, obs.hull, robot_turns)


def _non_convex_collision(
    robot_shape: Shape,
    relative_mean: FloatArray,
    relative_cov: FloatArray,
    obs: Shape,
    robot_turns: bool,
) -> AnalyticCollision:
    """Bounds from convex stand-ins: the collision region of ``outside`` (the hulls, or
    the turning robot's bounding circle) contains the true one, that of ``inside`` (the
    largest convex parts, or its inscribed circle) is contained in it."""
    states = relative_mean.shape[0]
    turning = robot_turns and not isinstance(robot_shape, Circle)
    inside_robot: ConvexShape | None
    if turning:
        outside_robot: ConvexShape = Circle(robot_shape.bounding_radius)
        inner = robot_shape.inscribed_radius
        inside_robot = Circle(inner) if inner > 0 else None
        method = NONCONVEX_TURNING_METHOD
    else:
        outside_robot, inside_robot = robot_shape.hull, robot_shape.convex_parts[0]
        polygons = not isinstance(robot_shape, Circle) and not isinstance(obs, Circle)
        method = NONCONVEX_POLYGON_METHOD if polygons else NONCONVEX_ROUNDED_METHOD
    outside = _convex_collision(outside_robot, relative_mean, relative_cov, obs.hull, False)
    lower = np.zeros(states)
    if inside_robot is not None:
        inside = _convex_collision(
            inside_robot, relative_mean, relative_cov, obs.convex_parts[0], False
        )
        lower = inside.value if inside.lower_bound is None else inside.lower_bound
    # Rounding (~1e-16) must not put the bounds out of order.
    return AnalyticCollision(
        np.maximum(outside.value, lower), "upper_bound", method, np.minimum(lower, outside.value)
    )


def _convex_collision(
    robot_shape: ConvexShape,
    relative_mean: FloatArray,
    relative_cov: FloatArray,
    obs: ConvexShape,
    robot_turns: bool,
) -> AnalyticCollision:
    """:func:`analytic_collision` for two convex shapes."""
    if isinstance(robot_shape, Circle) and isinstance(obs, Circle):
        radius = robot_shape.radius + obs.radius
        return AnalyticCollision(
            p_disc(relative_mean, relative_cov, radius), "exact", EXACT_DISC_METHOD, None
        )
    if isinstance(robot_shape, Polygon) and not robot_turns:
        reflected = -robot_shape.vertices  # a point reflection keeps the polygon CCW
        if isinstance(obs, Polygon):
            region = minkowski_sum(obs.vertices, reflected)
            value = p_convex_polygon(relative_mean, relative_cov, region)
            return AnalyticCollision(value, "exact", EXACT_POLYGON_METHOD, None)
        lower, upper = p_rounded_polygon_bounds(relative_mean, relative_cov, reflected, obs.radius)
        return AnalyticCollision(upper, "upper_bound", ROUNDED_POLYGON_METHOD, lower)
    if isinstance(robot_shape, Circle) and isinstance(obs, Polygon):
        lower, upper = p_rounded_polygon_bounds(
            relative_mean, relative_cov, obs.vertices, robot_shape.radius
        )
        return AnalyticCollision(upper, "upper_bound", ROUNDED_POLYGON_METHOD, lower)
    # A turning polygon robot. Without an inscribed disc (the robot does not contain its
    # own origin) nothing is a sure collision: the lower bound is 0.
    outer, inner = bounding_radius(robot_shape), inscribed_radius(robot_shape)
    lower = np.zeros(relative_mean.shape[0])
    if isinstance(obs, Circle):
        upper = p_disc(relative_mean, relative_cov, outer + obs.radius)
        if inner > 0:
            lower = p_disc(relative_mean, relative_cov, inner + obs.radius)
        return AnalyticCollision(upper, "upper_bound", BOUNDING_DISC_METHOD, lower)
    # Only the outer disc's upper and the inner disc's lower bound are kept: integrate
    # just those (half the work of both bounds of each).
    upper = p_rounded_polygon_bound(relative_mean, relative_cov, obs.vertices, outer, "upper")
    if inner > 0:
        lower = p_rounded_polygon_bound(relative_mean, relative_cov, obs.vertices, inner, "lower")
    return AnalyticCollision(upper, "upper_bound", TURNING_POLYGON_METHOD, lower)
