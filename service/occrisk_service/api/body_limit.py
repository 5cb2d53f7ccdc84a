"""ASGI middleware reading the request body before any parsing: over the size limit
is 413 (by Content-Length up front, or counted while streaming, since chunked uploads
have none); a body that does not arrive within the timeout is 408 and the
connection is closed."""

from __future__ import annotations

import asyncio

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ..service.errors import error_item
from .errors import send_error


class BodySizeLimit:
    """Refuse bodies larger than ``max_bytes`` or slower than ``timeout_s``."""

    def __init__(self, app: ASGIApp, max_bytes: int, timeout_s: float) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.timeout_s = timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.max_bytes:
            await self._too_large(send)
            return
        # Buffer the body (it is parsed whole anyway), counting as it arrives.
        chunks: list[bytes] = []
        received = 0
        try:
            async with asyncio.timeout(self.timeout_s):
                while True:
                    message = await receive()
                    if message["type"] != "http.request":
                        break
                    chunk = message.get("body", b"")
                    received += len(chunk)
                    if received > self.max_bytes:
                        await self._too_large(send)
                        return
                    chunks.append(chunk)
                    if not message.get("more_body", False):
                        break
        except TimeoutError:
            msg = f"the request body did not arrive within body_timeout_s = {self.timeout_s:g} s"
            item = error_item(["body"], msg, "body_timeout")
            await send_error(send, 408, [item], {"connection": "close"})
            return
        body = b"".join(chunks)
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _too_large(self, send: Send) -> None:
        msg = f"request body exceeds max_body_bytes = {self.max_bytes}"
        await send_error(send, 413, [error_item(["body"], msg, "limit_exceeded")])
