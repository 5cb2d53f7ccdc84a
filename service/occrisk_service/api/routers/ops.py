"""For operators, never behind a key: GET /healthz, /readyz, /metrics, and /docs and
/redoc with their assets served by the service itself (they work on an offline robot
network)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from occrisk import wire

from .deps import Service

router = APIRouter(tags=["ops"])
#: Where the Swagger UI assets are mounted (see create_app).
DOCS_ASSETS = "/docs-assets"


@router.get("/healthz", response_model=wire.HealthResponse, operation_id="health")
def healthz(service: Service) -> wire.HealthResponse:
    """Liveness: the service answers."""
    return service.health()


@router.get("/readyz", response_model=wire.HealthResponse, operation_id="ready")
def readyz(service: Service) -> wire.HealthResponse:
    """Readiness: the service is set up and takes requests (a busy one sheds them with 503)."""
    return service.health()


@router.get("/metrics", response_class=Response, operation_id="metrics")
def metrics(request: Request) -> Response:
    """Prometheus metrics: requests by route and status, latency, in-flight and queued
    requests, rejections, Monte Carlo samples and FCL queries."""
    body = generate_latest(request.app.state.metrics.registry)
    return Response(body, media_type=CONTENT_TYPE_LATEST)


@router.get("/docs", include_in_schema=False)
def docs(request: Request) -> HTMLResponse:
    return get_swagger_ui_html(
        openapi_url=request.app.openapi_url or "/openapi.json",
        title=f"{request.app.title} - API docs",
        swagger_js_url=f"{DOCS_ASSETS}/swagger-ui-bundle.js",
        swagger_css_url=f"{DOCS_ASSETS}/swagger-ui.css",
        swagger_favicon_url=f"{DOCS_ASSETS}/favicon.png",
    )


@router.get("/redoc", include_in_schema=False)
def redoc(request: Request) -> HTMLResponse:
    return get_redoc_html(
        openapi_url=request.app.openapi_url or "/openapi.json",
        title=f"{request.app.title} - API reference",
        redoc_js_url=f"{DOCS_ASSETS}/redoc.standalone.js",
        redoc_favicon_url=f"{DOCS_ASSETS}/favicon.png",
        with_google_fonts=False,
    )
