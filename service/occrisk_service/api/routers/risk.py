"""POST /v1/risk, POST /v1/risk/batch and POST /v1/propagate."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Response

from occrisk import wire

from .. import examples
from .deps import COMPUTE_ERRORS, Service, answer

router = APIRouter(prefix="/v1", tags=["risk"])


# Plain `def`: the numerics are CPU-bound and run in the thread pool.
@router.post(
    "/risk", response_model=wire.RiskResponse, responses=COMPUTE_ERRORS, operation_id="risk"
)
def post_risk(
    request: Annotated[wire.RiskRequest, Body(openapi_examples=examples.risk())], service: Service
) -> Response:
    """Per-step and whole-trajectory collision probabilities, analytic and Monte Carlo."""
    return answer(service.risk(request))


@router.post(
    "/risk/batch",
    response_model=wire.BatchResponse,
    responses=COMPUTE_ERRORS,
    operation_id="risk_batch",
)
def post_risk_batch(
    request: Annotated[wire.BatchRequest, Body(openapi_examples=examples.batch())],
    service: Service,
) -> Response:
    """Many candidate trajectories against one world, with common random numbers."""
    return answer(service.risk_batch(request))


@router.post(
    "/propagate",
    response_model=wire.PropagateResponse,
    responses=COMPUTE_ERRORS,
    operation_id="propagate",
)
def post_propagate(
    request: Annotated[wire.PropagateRequest, Body(openapi_examples=examples.propagate())],
    service: Service,
) -> Response:
    """Analytic belief at every state and predicted measurements (no collision checks)."""
    return answer(service.propagate(request))
