"""POST /v1/worlds: store a world once, refer to it by its content hash."""

from __future__ import annotations

from fastapi import APIRouter

from occrisk import wire

from .deps import COMPUTE_ERRORS, Service

router = APIRouter(prefix="/v1", tags=["worlds"])


@router.post(
    "/worlds",
    response_model=wire.WorldStored,
    responses=COMPUTE_ERRORS,
    operation_id="put_world",
)
def post_world(world: wire.World, service: Service) -> wire.WorldStored:
    """Store obstacles and grids, preprocessed; send ``{"world": {"ref": ...}}`` after."""
    return service.put_world(world)
