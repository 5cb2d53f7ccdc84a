"""The one place exceptions become HTTP responses, all with one body shape
(:mod:`occrisk_service.service.errors` decides status, detail and headers).

Validation errors never echo the offending input back, so the body stays valid
JSON even when the request held NaN or Infinity; at most 50 items are listed.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import Send

from occrisk import wire

from ..engine.errors import OccriskError
from ..service.errors import domain_error, error_item

logger = logging.getLogger("occrisk")


class Unauthorized(Exception):
    """No valid API key: 401 with ``WWW-Authenticate: Bearer``."""


def error_response(
    status: int, items: Sequence[wire.ErrorItem], headers: Mapping[str, str] | None = None
) -> JSONResponse:
    content = {"detail": [item.model_dump() for item in wire.capped(list(items))]}
    return JSONResponse(status_code=status, content=content, headers=dict(headers or {}))


async def send_error(
    send: Send,
    status: int,
    items: Sequence[wire.ErrorItem],
    headers: Mapping[str, str] | None = None,
) -> None:
    """Answer with the error body straight from ASGI middleware (before any route)."""
    payload = json.dumps({"detail": [item.model_dump() for item in items]}).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(payload)).encode())]
    raw += [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": payload})


def _json_error(kind: str) -> bool:
    return kind in ("json_invalid", "json_type") or kind.startswith("json")


async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
    items = []
    for e in exc.errors():
        kind = str(e.get("type", ""))
        if _json_error(kind):  # the body is not JSON: no field to name, and no offset
            msg = f"the request body is not valid JSON: {e.get('msg', '')}"
            items.append(error_item(["body"], _short(msg), "json_invalid"))
            continue
        items.append(error_item(wire.field_loc(e.get("loc", ())), str(e.get("msg", "")), kind))
    return error_response(422, items)


async def _domain(_: Request, exc: OccriskError) -> JSONResponse:
    answer = domain_error(exc)
    return error_response(answer.status, answer.detail, answer.headers)


async def _unauthorized(_: Request, exc: Unauthorized) -> JSONResponse:
    item = error_item(["header", "authorization"], str(exc), "unauthorized")
    return error_response(401, [item], {"WWW-Authenticate": "Bearer"})


#: FastAPI's only 400: json.loads refused the body.
UNPARSEABLE = (
    "the request body could not be parsed as JSON: it is not UTF-8, holds a number too "
    "long to convert (over 4300 digits), or nests deeper than the parser allows"
)


async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
    if exc.status_code == 400:
        item = error_item(["body"], UNPARSEABLE, "json_invalid")
    else:
        item = error_item([], _short(str(exc.detail)), "http_error")
    return error_response(exc.status_code, [item], exc.headers)


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    logger.exception("unhandled error on %s %s", request.method, request.url.path)
    item = error_item([], "internal error; the server log has the details", "internal")
    return error_response(500, [item])


def _short(text: str, limit: int = 300) -> str:
    """A message without runs of more than 20 digits (a huge literal echoed back)."""
    out, digits = [], 0
    for ch in text:
        digits = digits + 1 if ch.isdigit() else 0
        if digits <= 20:
            out.append(ch)
        elif digits == 21:
            out.append("...")
    message = "".join(out)
    return message if len(message) <= limit else message[: limit - 3] + "..."


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _validation)  # type: ignore[arg-type]
    app.add_exception_handler(OccriskError, _domain)  # type: ignore[arg-type]
    app.add_exception_handler(Unauthorized, _unauthorized)  # type: ignore[arg-type]
    app.add_exception_handler(StarletteHTTPException, _http)  # type: ignore[arg-type]
    app.add_exception_handler(Exception, _unexpected)
