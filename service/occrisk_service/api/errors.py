"""The one place exceptions become HTTP responses, all with one body shape
(:mod:`occrisk_service.service.errors` decides status and detail).

Validation errors never echo the offending input back, so the body stays valid
JSON even when the request held NaN or Infinity.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from occrisk import wire

from ..engine.errors import OccriskError
from ..service.errors import domain_error, error_item

logger = logging.getLogger("occrisk")


def error_response(status: int, items: Sequence[wire.ErrorItem]) -> JSONResponse:
    return JSONResponse(
        status_code=status, content={"detail": [item.model_dump() for item in items]}
    )


async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
    items = [
        error_item(wire.field_loc(e.get("loc", ())), str(e.get("msg", "")), str(e.get("type", "")))
        for e in exc.errors()
    ]
    return error_response(422, items)


async def _domain(_: Request, exc: OccriskError) -> JSONResponse:
    return error_response(*domain_error(exc))


async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
    return error_response(exc.status_code, [error_item([], str(exc.detail), "http_error")])


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    logger.exception("unhandled error on %s %s", request.method, request.url.path)
    item = error_item([], "internal error; the server log has the details", "internal")
    return error_response(500, [item])


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _validation)  # type: ignore[arg-type]
    app.add_exception_handler(OccriskError, _domain)  # type: ignore[arg-type]
    app.add_exception_handler(StarletteHTTPException, _http)  # type: ignore[arg-type]
    app.add_exception_handler(Exception, _unexpected)
