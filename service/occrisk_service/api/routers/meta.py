"""GET /v1/models."""

from __future__ import annotations

from fastapi import APIRouter

from occrisk import wire

from .deps import Service, errors

router = APIRouter(prefix="/v1", tags=["meta"])


@router.get(
    "/models", response_model=wire.ModelsResponse, responses=errors(401), operation_id="models"
)
def get_models(service: Service) -> wire.ModelsResponse:
    """Motion models with their state, control and parameter names; shapes; sensors."""
    return service.models()
