"""Shared dependencies of the routers."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request, Response
from pydantic import BaseModel

from occrisk import wire

from ...service.evaluate import RiskService


def get_service(request: Request) -> RiskService:
    service: RiskService = request.app.state.service
    return service


Service = Annotated[RiskService, Depends(get_service)]


def answer(model: BaseModel) -> Response:
    """A wire model as the response body, serialised once by pydantic. The service built
    it from the wire models, so FastAPI's own check and re-encoding of a returned model
    (validate, dump, jsonable_encoder, json.dumps) would repeat work for a large answer;
    the route's ``response_model`` still documents it."""
    return Response(model.model_dump_json(), media_type="application/json")


_REASONS = {
    400: 'the body is not valid JSON; loc is ["body"]',
    401: "no valid API key (Authorization: Bearer <key>), when keys are configured",
    404: "unknown world ref; store the world with POST /v1/worlds",
    408: "the body did not arrive within body_timeout_s",
    413: "over a configured limit (named in loc); refused before any work",
    422: "invalid request; loc names the field",
    503: "busy (max_concurrent + max_queue; Retry-After) or past deadline_s",
}


_HEADERS = {
    401: {"WWW-Authenticate": {"description": "Bearer", "schema": {"type": "string"}}},
    503: {
        "Retry-After": {
            "description": "seconds to wait, when the service is busy",
            "schema": {"type": "integer"},
        }
    },
}


def errors(*statuses: int) -> dict[int | str, dict]:
    """OpenAPI entries of the error statuses a route can answer, all with the one body."""
    out: dict[int | str, dict] = {}
    for s in statuses:
        out[s] = {"model": wire.ErrorResponse, "description": _REASONS[s]}
        if s in _HEADERS:
            out[s]["headers"] = _HEADERS[s]
    return out


#: What every compute route can answer besides 200.
COMPUTE_ERRORS = errors(400, 401, 404, 408, 413, 422, 503)
