"""Work limits, checked on the parsed request before any heavy computation."""

from __future__ import annotations

from collections.abc import Sequence

from occrisk import wire

from ..engine import grid as grid_mod
from ..engine import risk
from ..engine.errors import LimitExceededError
from ..engine.shapes import Polygon, Shape
from .settings import Settings


def check_limits(request: wire.PropagateRequest, settings: Settings) -> None:
    """Raise LimitExceededError (413) naming the first limit the request exceeds."""
    steps = len(request.controls)
    _check("max_steps", steps, settings.max_steps)
    n = len(request.robot.belief.mean)
    _check("max_state_dim", n, settings.max_state_dim)
    _check(
        "max_landmarks",
        sum(len(s.landmarks) for s in request.sensors),
        settings.max_landmarks,
    )
    if not isinstance(request, wire.RiskRequest):
        return
    objects = len(request.obstacles) + len(request.grids)
    _check("max_objects", objects, settings.max_objects)
    for g in request.grids:
        _check("max_grid_cells", g.width * g.height, settings.max_grid_cells)
    if request.monte_carlo is not None:
        samples = request.monte_carlo.samples
        _check("max_samples", samples, settings.max_samples)
        _check("max_sample_states", samples * (steps + 1) * n, settings.max_sample_states)
        _check(
            "max_collision_checks",
            samples * (steps + 1) * objects,
            settings.max_collision_checks,
        )


def check_grid_work(
    grids: Sequence[risk.Grid], shape: Shape, steps: int, samples: int, settings: Settings
) -> None:
    """Footprint-cell tests the grids will need: for each grid, K candidate cells per pose
    times (steps + 1) times (the analytic rule's points + Monte Carlo samples)."""
    poses = (steps + 1) * (grid_mod.GAUSSIAN_DEFAULT_POINTS + samples)
    # A polygon footprint costs a separating-axis test per edge and candidate cell.
    per_cell = max(1, shape.vertices.shape[0] // 4) if isinstance(shape, Polygon) else 1
    work = sum(grid_mod.candidate_count(g.grid, shape) * poses * per_cell for g in grids)
    _check("max_grid_work", work, settings.max_grid_work)


def _check(limit: str, value: int, maximum: int) -> None:
    if value > maximum:
        raise LimitExceededError(limit, value, maximum)
