"""GET /v1/models and GET /healthz."""

from __future__ import annotations

from fastapi import APIRouter

from occrisk import wire

from .deps import Service

router = APIRouter()


@router.get("/v1/models", response_model=wire.ModelsResponse, tags=["meta"], operation_id="models")
def get_models(service: Service) -> wire.ModelsResponse:
    """Motion models with their state, control and parameter names; shapes; sensors."""
    return service.models()


@router.get("/healthz", response_model=wire.HealthResponse, tags=["meta"], operation_id="health")
def healthz(service: Service) -> wire.HealthResponse:
    """Liveness: the service answers."""
    return service.health()
