"""Admission control: at most ``max_concurrent`` requests compute at once and at most
``max_queue`` more wait; the rest get 503 with ``Retry-After`` at once, so an
overloaded service sheds load instead of queueing without bound. Only the compute
routes (``POST /v1/...``) are admitted; ``/healthz``, ``/readyz`` and ``/metrics``
always answer.
"""

from __future__ import annotations

import asyncio

from starlette.types import ASGIApp, Receive, Scope, Send

from ..service.errors import error_item
from .errors import send_error
from .observe import Metrics

#: Seconds a shed client is told to wait.
RETRY_AFTER_S = 1


class Admission:
    """ASGI middleware limiting computing and waiting requests."""

    def __init__(self, app: ASGIApp, *, max_concurrent: int, max_queue: int, metrics: Metrics):
        self.app = app
        self.max_concurrent = max_concurrent
        self.max_queue = max_queue
        self.metrics = metrics
        self._slots: asyncio.Semaphore | None = None  # made in the server's event loop
        self._admitted = 0

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not _computes(scope):
            await self.app(scope, receive, send)
            return
        if self._admitted >= self.max_concurrent + self.max_queue:
            self.metrics.rejected.labels("overloaded").inc()
            await _overloaded(send, self.max_concurrent, self.max_queue)
            return
        if self._slots is None:
            self._slots = asyncio.Semaphore(self.max_concurrent)
        self._admitted += 1
        self.metrics.queued.inc()
        waiting = True
        try:
            async with self._slots:
                self.metrics.queued.dec()
                waiting = False
                self.metrics.in_flight.inc()
                try:
                    await self.app(scope, receive, send)
                finally:
                    self.metrics.in_flight.dec()
        finally:
            if waiting:  # the client left while it waited
                self.metrics.queued.dec()
            self._admitted -= 1


def _computes(scope: Scope) -> bool:
    return scope.get("method") == "POST" and str(scope.get("path", "")).startswith("/v1/")


async def _overloaded(send: Send, concurrent: int, queue: int) -> None:
    msg = (
        f"the service is busy: {concurrent} requests computing and {queue} waiting "
        f"(max_concurrent, max_queue); retry after {RETRY_AFTER_S} s"
    )
    item = error_item(["max_queue"], msg, "overloaded")
    await send_error(send, 503, [item], {"retry-after": str(RETRY_AFTER_S)})
