"""POST /v1/risk and POST /v1/propagate."""

from __future__ import annotations

import secrets
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Depends, Request

from occrisk import wire

from ...engine import risk
from .. import convert
from ..limits import check_grid_work, check_limits
from ..responses import propagate_response, risk_response
from ..settings import Settings
from .deps import get_settings

router = APIRouter(prefix="/v1", tags=["risk"])
ERRORS: dict[int | str, dict] = {
    413: {"model": wire.ErrorResponse, "description": "over a configured limit"},
    422: {"model": wire.ErrorResponse, "description": "invalid request; loc names the field"},
}


def _robot_and_controls(
    request: wire.PropagateRequest, settings: Settings
) -> tuple[risk.Robot, np.ndarray]:
    check_limits(request, settings)
    robot = convert.robot_of(request.robot)
    return robot, convert.controls_of(request.controls, robot)


# Plain `def`: the numerics are CPU-bound and run in the thread pool.
@router.post("/risk", response_model=wire.RiskResponse, responses=ERRORS)
def post_risk(
    request: wire.RiskRequest,
    settings: Annotated[Settings, Depends(get_settings)],
    http: Request,
) -> wire.RiskResponse:
    """Per-step and whole-trajectory collision probabilities, analytic and Monte Carlo."""
    robot, controls = _robot_and_controls(request, settings)
    grids = convert.grids_of(request.grids)
    monte_carlo = None
    if request.monte_carlo is not None:
        seed = request.monte_carlo.seed
        monte_carlo = risk.MonteCarloOptions(
            request.monte_carlo.samples, secrets.randbits(63) if seed is None else seed
        )
    samples = monte_carlo.samples if monte_carlo else 0
    check_grid_work(grids, robot.shape, controls.shape[0], samples, settings)
    obstacles = convert.obstacles_of(request.obstacles)
    sensors = convert.sensors_of(request.sensors)
    # Engine errors name request fields below the body (e.g. ("obstacles", 0)).
    with convert.located("body", extend=True):
        report = risk.assess(
            robot,
            controls,
            obstacles=obstacles,
            grids=grids,
            sensors=sensors,
            monte_carlo=monte_carlo,
            max_fcl_queries=settings.max_fcl_queries,
            progress=http.app.state.progress,
        )
    return risk_response(report)


@router.post("/propagate", response_model=wire.PropagateResponse, responses=ERRORS)
def post_propagate(
    request: wire.PropagateRequest, settings: Annotated[Settings, Depends(get_settings)]
) -> wire.PropagateResponse:
    """Analytic belief at every state and predicted measurements (no collision checks)."""
    robot, controls = _robot_and_controls(request, settings)
    sensors = convert.sensors_of(request.sensors)
    with convert.located("body", extend=True):
        return propagate_response(risk.predict(robot, controls, sensors))
