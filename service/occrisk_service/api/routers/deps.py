"""Shared dependencies of the routers."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from occrisk import wire

from ...service.evaluate import RiskService


def get_service(request: Request) -> RiskService:
    service: RiskService = request.app.state.service
    return service


Service = Annotated[RiskService, Depends(get_service)]


def errors(*statuses: int) -> dict[int | str, dict]:
    """OpenAPI entries of the error statuses a route can answer, all with the one body."""
    reasons = {
        404: "unknown world ref; store the world with POST /v1/worlds",
        413: "over a configured limit (named in loc); refused before any work",
        422: "invalid request; loc names the field",
    }
    return {s: {"model": wire.ErrorResponse, "description": reasons[s]} for s in statuses}
