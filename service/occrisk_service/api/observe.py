"""Request ids, one JSON log line per request, and the Prometheus metrics.

Each request gets an id (the caller's ``X-Request-ID`` when it is sane, else a new
one), returned in the same header. The log line holds the id, method, route,
status, duration, Monte Carlo samples, FCL queries and, for a 4xx/5xx, the reason
(the first error item's loc and type) — never a body or a key.
"""

from __future__ import annotations

import json
import logging
import re
import time
import uuid
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ..service import usage

logger = logging.getLogger("occrisk.access")
_REQUEST_ID = re.compile(r"^[A-Za-z0-9._:-]{1,128}$")
_ERROR_BYTES = 1 << 16


class Metrics:
    """The service's metrics, in a registry of their own (one per app)."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.requests = Counter(
            "occrisk_requests", "Requests answered", ["route", "status"], registry=r
        )
        self.latency = Histogram(
            "occrisk_request_seconds",
            "Time from request to answer",
            ["route"],
            buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60),
            registry=r,
        )
        self.in_flight = Gauge("occrisk_in_flight", "Requests being computed", registry=r)
        self.queued = Gauge("occrisk_queued", "Requests waiting for a slot", registry=r)
        self.rejected = Counter(
            "occrisk_rejected", "Requests shed or stopped", ["reason"], registry=r
        )
        self.samples = Counter("occrisk_monte_carlo_samples", "Trajectories sampled", registry=r)
        self.fcl_queries = Counter("occrisk_fcl_queries", "Exact FCL checks", registry=r)


class Observe:
    """ASGI middleware: request id, access log line and request metrics."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        given = dict(scope.get("headers") or []).get(b"x-request-id", b"").decode("latin-1")
        request_id = given if _REQUEST_ID.match(given) else uuid.uuid4().hex
        used = usage.begin()
        status = 500
        error_body = bytearray()

        async def send_observed(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                message["headers"] = [
                    *message.get("headers", []),
                    (b"x-request-id", request_id.encode()),
                ]
            elif message["type"] == "http.response.body" and status >= 400:
                if len(error_body) < _ERROR_BYTES:  # an error body is at most 50 items
                    error_body.extend(message.get("body", b"")[:_ERROR_BYTES])
            await send(message)

        try:
            await self.app(scope, receive, send_observed)
        finally:
            seconds = time.perf_counter() - start
            route = _route(scope)
            self.metrics.requests.labels(route, str(status)).inc()
            self.metrics.latency.labels(route).observe(seconds)
            self.metrics.samples.inc(used.samples)
            self.metrics.fcl_queries.inc(used.fcl_queries)
            line: dict[str, Any] = {
                "request_id": request_id,
                "method": scope.get("method"),
                "route": route,
                "status": status,
                "seconds": round(seconds, 6),
                "samples": used.samples,
                "fcl_queries": used.fcl_queries,
            }
            if status >= 400:
                line["reason"] = _reason(bytes(error_body))
            logger.info(json.dumps(line))


def _route(scope: Scope) -> str:
    """The route template (``/v1/risk``), not the raw path: bounded label values. A
    request answered before routing (shed by admission control, refused by the body
    limit) is labelled by its path when that is one of the API's (the OpenAPI schema's,
    cached by FastAPI), else ``unmatched``."""
    path = getattr(scope.get("route"), "path", None)
    if path:
        return str(path)
    # Not routed: a path of the API without parameters is its own template.
    openapi = getattr(scope.get("app"), "openapi", None)
    raw = scope.get("path")
    if callable(openapi) and raw in openapi().get("paths", {}):
        return str(raw)
    return "unmatched"


def _reason(body: bytes) -> str:
    try:
        item = json.loads(body)["detail"][0]
        loc = ".".join(str(p) for p in item["loc"])
        return f"{item['type']} at {loc}" if loc else str(item["type"])
    except (ValueError, KeyError, IndexError, TypeError):
        return "unparsed error body"
