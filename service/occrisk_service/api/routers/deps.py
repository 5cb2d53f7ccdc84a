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

_REASONS = {
    400: 'the body is not valid JSON; loc is ["body"]',
    401: "no valid API key (Authorization: Bearer <key>), when keys are configured",
    404: "unknown world ref; store the world with POST /v1/worlds",
    408: "the body did not arrive within body_timeout_s",
    413: "over a configured limit (named in loc); refused before any work",
    422: "invalid request; loc names the field",
    503: "busy (max_concurrent + max_queue; Retry-After) or past deadline_s",
}


def errors(*statuses: int) -> dict[int | str, dict]:
    """OpenAPI entries of the error statuses a route can answer, all with the one body."""
    return {s: {"model": wire.ErrorResponse, "description": _REASONS[s]} for s in statuses}


#: What every compute route can answer besides 200.
COMPUTE_ERRORS = errors(400, 401, 404, 408, 413, 422, 503)
