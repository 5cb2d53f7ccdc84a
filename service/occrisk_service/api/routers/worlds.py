"""POST /v1/worlds: store a world once, refer to it by its content hash."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body

from occrisk import wire

from .. import examples
from .deps import COMPUTE_ERRORS, Service

router = APIRouter(prefix="/v1", tags=["worlds"])


@router.post(
    "/worlds",
    response_model=wire.WorldStored,
    responses=COMPUTE_ERRORS,
    operation_id="put_world",
)
def post_world(
    world: Annotated[wire.World, Body(openapi_examples=examples.world())], service: Service
) -> wire.WorldStored:
    """Store obstacles and grids, preprocessed; send ``{"world": {"ref": ...}}`` after."""
    return service.put_world(world)
