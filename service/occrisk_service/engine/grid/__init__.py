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

Modules
-------
* :mod:`.map` -- :class:`OccupancyGrid`, the ROS layout (:func:`probabilities_from_ros`)
  and the validation helpers the other modules share.
* :mod:`.overlap` -- footprint-cell tests (geometry, candidate windows, the summed-area
  table) and the exact probabilities at known poses and paths.
* :mod:`.counter_rng` -- splitmix64 counter-based cell uniforms and the Monte Carlo
  indicators with cells drawn once per sampled trajectory.
* :mod:`.gaussian` -- the randomized-QMC estimate under a Gaussian pose belief.
* :mod:`.bounds` -- true upper and lower bounds under a Gaussian pose belief, with the
  estimate and its interval (:func:`gaussian_risk`).

Probabilities
-------------
* :func:`p_collision_given_pose` -- exact, ``1 - prod_c (1 - p_c)`` over overlapped cells.
* :func:`p_collision_given_path` -- exact for a known path, cells drawn once: the union
  of the cells swept by all its poses.
* :func:`p_collision_gaussian` -- estimate of ``E_x[P(collision | x)]`` under a Gaussian
  pose belief by randomized QMC (:data:`GAUSSIAN_METHOD`, deterministic seeds).
* :func:`gaussian_risk` -- that estimate with its standard error and 95% interval, and
  true upper and lower bounds (:class:`GridGaussianRisk`).
* :func:`sample_grid_collisions` -- Monte Carlo indicators with each cell drawn once per
  sampled trajectory through a counter-based hash.
"""

from __future__ import annotations

from .bounds import (
    GAUSSIAN_HEADING_TRUNCATION_SIGMAS,
    GAUSSIAN_TRUNCATION_SIGMAS,
    GRID_LOWER_BOUND_METHOD,
    GRID_UPPER_BOUND_METHOD,
    GridGaussianRisk,
    gaussian_bounds,
    gaussian_risk,
)
from .counter_rng import MC_METHOD, cell_uniforms, sample_grid_collisions
from .gaussian import (
    GAUSSIAN_ABS_ERROR_ALLOWANCE,
    GAUSSIAN_DEFAULT_POINTS,
    GAUSSIAN_DEFAULT_SCRAMBLES,
    GAUSSIAN_ESTIMATE_METHOD,
    GAUSSIAN_KIND,
    GAUSSIAN_METHOD,
    GAUSSIAN_SOBOL_SEED,
    p_collision_gaussian,
)
from .map import OccupancyGrid, probabilities_from_ros
from .overlap import (
    candidate_count,
    overlapped_cells,
    p_collision_given_path,
    p_collision_given_pose,
)

__all__ = [
    "GAUSSIAN_ABS_ERROR_ALLOWANCE",
    "GAUSSIAN_DEFAULT_POINTS",
    "GAUSSIAN_DEFAULT_SCRAMBLES",
    "GAUSSIAN_ESTIMATE_METHOD",
    "GAUSSIAN_HEADING_TRUNCATION_SIGMAS",
    "GAUSSIAN_KIND",
    "GAUSSIAN_METHOD",
    "GAUSSIAN_SOBOL_SEED",
    "GAUSSIAN_TRUNCATION_SIGMAS",
    "GRID_LOWER_BOUND_METHOD",
    "GRID_UPPER_BOUND_METHOD",
    "MC_METHOD",
    "GridGaussianRisk",
    "OccupancyGrid",
    "candidate_count",
    "cell_uniforms",
    "gaussian_bounds",
    "gaussian_risk",
    "overlapped_cells",
    "p_collision_gaussian",
    "p_collision_given_path",
    "p_collision_given_pose",
    "probabilities_from_ros",
    "sample_grid_collisions",
]
