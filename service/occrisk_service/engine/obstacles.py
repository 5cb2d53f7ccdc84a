"""Gaussian obstacles: relative-position distributions and collision probabilities.

An obstacle has a body-frame shape and an uncertain centre c ~ N(c_hat, Sigma_c),
drawn once per trajectory (a static obstacle does not re-roll between steps).
With the robot position p ~ N(mu_p, Sigma_p) independent of c (lesson, problem 5),

    r = p - c ~ N(mu_p - c_hat, Sigma_p + Sigma_c).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import fcl_adapter
from .disc import p_disc
from .errors import LimitExceededError
from .region import minkowski_sum, p_convex_polygon, p_rounded_polygon_bounds
from .shapes import Circle, Polygon, Shape, bounding_radius, inscribed_radius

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


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A static obstacle: ``shape`` in its body frame (fixed yaw applied), centre
    ``mean`` (2,) and covariance ``cov`` (2, 2), in m and m^2."""

    id: str
    shape: Shape
    mean: FloatArray
    cov: FloatArray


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


def signed_distance(points: FloatArray, shape: Shape) -> FloatArray:
    """Signed distance (m) from ``points`` (..., 2), in the shape's body frame, to
    ``shape``: positive outside, negative inside. A disc of radius rho about a point
    meets the shape exactly when the distance is <= rho."""
    if isinstance(shape, Circle):
        return np.linalg.norm(points, axis=-1) - shape.radius
    v, normals = shape.vertices, shape.edge_normals
    rel = points[..., None, :] - v  # (..., K, 2)
    inside_depth = np.max(np.einsum("...kj,kj->...k", rel, normals), axis=-1)
    # Outside: the nearest point of the boundary lies on some edge v_k -> v_k+1.
    edges = np.roll(v, -1, axis=0) - v
    along, length2 = np.einsum("...kj,kj->...k", rel, edges), np.sum(edges**2, axis=1)
    # An edge too short to square (1e-160 m) is a point: its nearest point is its start.
    t = np.clip(np.divide(along, length2, out=np.zeros_like(along), where=length2 > 0), 0, 1)
    gap = np.linalg.norm(rel - t[..., None] * edges, axis=-1).min(axis=-1)
    return np.where(inside_depth <= 0, inside_depth, gap)


def _circle_pretest(
    robot_shape: Shape, robot_poses: FloatArray, obstacle_shape: Shape, centres: FloatArray
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Sure hits and sure misses from each shape's bounding and inscribed circles against
    the other shape's exact outline (exact when either shape is a circle).

    The robot lies inside its bounding disc about its pose and contains its inscribed
    disc (when it contains its own origin), whatever its heading; the same holds for the
    obstacle about its centre. A bounding disc that misses the other shape is a sure
    miss; an inscribed disc that meets it is a sure hit.
    """
    robot_rel = robot_poses[..., :2] - centres[:, None, :]  # obstacle frame = world axes
    c, s = np.cos(robot_poses[..., 2]), np.sin(robot_poses[..., 2])
    # The obstacle centre in the robot's body frame: R(-heading) (c - p).
    obstacle_rel = np.stack(
        [
            -c * robot_rel[..., 0] - s * robot_rel[..., 1],
            s * robot_rel[..., 0] - c * robot_rel[..., 1],
        ],
        axis=-1,
    )
    d_robot = signed_distance(robot_rel, obstacle_shape)
    d_obstacle = signed_distance(obstacle_rel, robot_shape)
    misses = (d_robot > bounding_radius(robot_shape)) | (
        d_obstacle > bounding_radius(obstacle_shape)
    )
    hits = np.zeros_like(misses)
    for distance, shape in ((d_robot, robot_shape), (d_obstacle, obstacle_shape)):
        inner = inscribed_radius(shape)
        if inner > 0:
            hits |= distance <= inner
    return hits, misses


def relative_position(
    position_mean: FloatArray, position_cov: FloatArray, obstacle: Obstacle
) -> tuple[FloatArray, FloatArray]:
    """Distribution of the relative position r = p - c at each state (lesson, problem 5).

    Parameters
    ----------
    position_mean : array (T+1, 2)
        Robot position means mu_p (m).
    position_cov : array (T+1, 2, 2)
        Robot position covariances Sigma_p (m^2).
    obstacle : Obstacle

    Returns
    -------
    mean : array (T+1, 2)
        mu_p - c_hat.
    cov : array (T+1, 2, 2)
        Sigma_p + Sigma_c (robot and obstacle independent).
    """
    return position_mean - obstacle.mean, position_cov + obstacle.cov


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
    _, upper = p_rounded_polygon_bounds(relative_mean, relative_cov, obs.vertices, outer)
    if inner > 0:
        lower, _ = p_rounded_polygon_bounds(relative_mean, relative_cov, obs.vertices, inner)
    return AnalyticCollision(upper, "upper_bound", TURNING_POLYGON_METHOD, lower)


def sampled_collisions(
    robot_shape: Shape,
    robot_poses: FloatArray,
    obstacle: Obstacle,
    centres: FloatArray,
    *,
    pretest: bool = True,
    max_fcl_queries: int | None = None,
) -> tuple[NDArray[np.bool_], int]:
    """Collision indicators of sampled trajectories with one sampled obstacle each.

    Parameters
    ----------
    robot_shape : Shape
    robot_poses : array (N, T+1, 3)
        Sampled poses (x, y, heading).
    obstacle : Obstacle
    centres : array (N, 2)
        The obstacle centre of each sampled trajectory (drawn once per trajectory).
    pretest : bool
        Settle clear-cut samples with bounding/inscribed circles (vectorized) and send
        only the ambiguous ones to FCL. ``False`` sends every sample to FCL.
    max_fcl_queries : int, optional
        Refuse (LimitExceededError) before calling FCL if more pairs need it.

    Returns
    -------
    hits : array (N, T+1) of bool
    fcl_queries : int
        How many (sample, step) pairs FCL decided.
    """
    n, steps = robot_poses.shape[:2]
    if pretest:
        hits, misses = _circle_pretest(robot_shape, robot_poses, obstacle.shape, centres)
        ambiguous = ~(hits ^ misses)  # neither, or (at a rounding tie) both
        hits &= ~ambiguous
    else:
        hits = np.zeros((n, steps), dtype=bool)
        ambiguous = np.ones((n, steps), dtype=bool)
    sample_idx, step_idx = np.nonzero(ambiguous)
    if max_fcl_queries is not None and sample_idx.size > max_fcl_queries:
        raise LimitExceededError("max_fcl_queries", int(sample_idx.size), max_fcl_queries)
    if sample_idx.size:
        obstacle_poses = np.column_stack([centres[sample_idx], np.zeros(sample_idx.size)])
        hits[sample_idx, step_idx] = fcl_adapter.collide_posed(
            robot_shape, robot_poses[sample_idx, step_idx], obstacle.shape, obstacle_poses
        )
    return hits, int(sample_idx.size)
