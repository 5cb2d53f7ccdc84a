"""GET /inspector: a page that runs a scenario against this service and draws it.

The page (``api/inspector/index.html``), its script and its stylesheet are package
data served by the service itself: no CDN, so it works on an offline robot network.
It holds no secret (the API key is typed into the page and sent only with
``POST /v1/risk``), so, like /docs, it is open when API keys are configured. So are
the example scenarios it offers, which the OpenAPI schema publishes anyway.

Every answer of this router carries a Content-Security-Policy that allows scripts,
styles and requests from this origin only and no inline script or style: the page
needs none, and a browser then refuses anything injected into it.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response

from ...service.errors import error_item
from .. import examples
from ..errors import error_response

router = APIRouter(tags=["inspector"], include_in_schema=False)

#: The files of ``api/inspector/`` and their media types; nothing else is served.
ASSETS = {
    "index.html": "text/html; charset=utf-8",
    "inspector.js": "text/javascript; charset=utf-8",
    "inspector.css": "text/css; charset=utf-8",
}
#: data: images are the grids, drawn into a canvas and placed in the SVG, and the
#: empty favicon (which spares the browser a request that would answer 404).
CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    # Small files that change with every release: revalidate rather than go stale.
    "Cache-Control": "no-cache",
}


@cache
def _asset(name: str) -> bytes:
    return resources.files("occrisk_service.api").joinpath("inspector", name).read_bytes()


def _serve(name: str) -> Response:
    return Response(_asset(name), media_type=ASSETS[name], headers=HEADERS)


def _not_found(field: str, value: str, known: list[str]) -> JSONResponse:
    msg = f"no {field} {value!r}; known: {', '.join(known)}"
    return error_response(404, [error_item(["path", field], msg, "not_found")], HEADERS)


@router.get("/inspector")
def page() -> Response:
    """The inspector page."""
    return _serve("index.html")


@router.get("/inspector/examples")
def example_list() -> JSONResponse:
    """The example scenarios the page offers: ``{"examples": [{"name", "summary"}]}``."""
    listed = [{"name": name, "summary": e["summary"]} for name, e in examples.risk().items()]
    return JSONResponse({"examples": listed}, headers=HEADERS)


@router.get("/inspector/examples/{name}")
def example(name: str) -> JSONResponse:
    """The example scenario ``name``: a /v1/risk body."""
    known: dict[str, Any] = examples.risk()
    if name not in known:
        return _not_found("example", name, sorted(known))
    return JSONResponse(known[name]["value"], headers=HEADERS)


@router.get("/inspector/{asset}")
def asset(asset: str) -> Response:
    """The page's script and stylesheet."""
    if asset not in ASSETS:
        return _not_found("asset", asset, sorted(ASSETS))
    return _serve(asset)
