"""The one place exceptions become HTTP responses, all with one body shape:

    {"detail": [{"loc": ["body", "robot", "belief", "cov"], "msg": "...", "type": "..."}]}

Validation errors never echo the offending input back, so the body stays valid
JSON even when the request held NaN or Infinity.
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from occrisk import wire

from ..engine.errors import InvalidInputError, LimitExceededError, OccriskError

logger = logging.getLogger("occrisk")


def error_response(status: int, loc: list[str | int], msg: str, kind: str) -> JSONResponse:
    return JSONResponse(status_code=status, content={"detail": [error_item(loc, msg, kind)]})


def error_item(loc: list[str | int] | tuple[str | int, ...], msg: str, kind: str) -> dict:
    return {"loc": [p if isinstance(p, int) else str(p) for p in loc], "msg": msg, "type": kind}


async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
    items = [
        error_item(wire.field_loc(e.get("loc", ())), str(e.get("msg", "")), str(e.get("type", "")))
        for e in exc.errors()
    ]
    return JSONResponse(status_code=422, content={"detail": items})


async def _invalid(_: Request, exc: InvalidInputError) -> JSONResponse:
    return error_response(422, list(exc.loc), exc.message, "value_error")


async def _limit(_: Request, exc: LimitExceededError) -> JSONResponse:
    return error_response(413, ["body", exc.limit], str(exc), "limit_exceeded")


async def _domain(_: Request, exc: OccriskError) -> JSONResponse:
    return error_response(422, ["body"], str(exc), "value_error")


async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
    return error_response(exc.status_code, [], str(exc.detail), "http_error")


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    logger.exception("unhandled error on %s %s", request.method, request.url.path)
    return error_response(500, [], "internal error; the server log has the details", "internal")


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _validation)  # type: ignore[arg-type]
    app.add_exception_handler(InvalidInputError, _invalid)  # type: ignore[arg-type]
    app.add_exception_handler(LimitExceededError, _limit)  # type: ignore[arg-type]
    app.add_exception_handler(OccriskError, _domain)  # type: ignore[arg-type]
    app.add_exception_handler(StarletteHTTPException, _http)  # type: ignore[arg-type]
    app.add_exception_handler(Exception, _unexpected)
