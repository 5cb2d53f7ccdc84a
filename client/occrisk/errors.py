"""Exceptions raised by the occrisk client.

Every exception the client raises on purpose derives from :class:`OccriskError`::

    OccriskError
    ├── TransportError                no HTTP answer was received
    │   ├── OccriskConnectionError    could not connect, or the connection broke
    │   └── OccriskTimeoutError       connect, write, read or pool timeout
    ├── StatusError                   the service answered with a 4xx/5xx status
    │   ├── InvalidRequestError       422, or refused by the client's own validation
    │   ├── RequestTooLargeError      413: over a configured limit of the service
    │   ├── WorldNotFoundError        404: a world ref the service does not hold
    │   └── ServerError               5xx (503 after the retries ran out)
    └── UnexpectedResponseError       a 2xx answer the wire models do not accept

The connection and timeout errors are prefixed with ``Occrisk`` so that they do not
shadow (and are not confused with) the builtins ``ConnectionError`` and
``TimeoutError``; they do not derive from them. The originating ``httpx`` or
``pydantic`` exception is kept as ``__cause__``.

A :class:`StatusError` carries the service's ``detail`` list (``loc``, ``msg``,
``type`` per problem) and its ``str()`` names each offending field, e.g.::

    HTTP 422 Unprocessable Entity: body.robot.belief.cov: must be symmetric ...
"""

from __future__ import annotations

from collections.abc import Sequence
from http import HTTPStatus

import httpx

from .wire import ErrorItem

__all__ = [
    "InvalidRequestError",
    "OccriskConnectionError",
    "OccriskError",
    "OccriskTimeoutError",
    "RequestTooLargeError",
    "ServerError",
    "StatusError",
    "TransportError",
    "UnexpectedResponseError",
    "WorldNotFoundError",
    "format_loc",
]


class OccriskError(Exception):
    """Base class of every error the occrisk client raises on purpose."""


class TransportError(OccriskError):
    """No HTTP answer was received (the request may or may not have reached the service).

    Parameters
    ----------
    message : str
        What went wrong, with the URL.
    attempts : int
        How many times the request was sent (1 + retries used).
    """

    def __init__(self, message: str, *, attempts: int = 1) -> None:
        super().__init__(message)
        self.attempts = attempts


class OccriskConnectionError(TransportError):
    """The service could not be reached (refused, DNS, reset), or the connection broke."""


class OccriskTimeoutError(TransportError):
    """A timeout expired. ``phase`` is ``"connect"``, ``"write"``, ``"read"`` or
    ``"pool"``; after a read timeout the service may still be computing."""

    def __init__(self, message: str, *, phase: str, attempts: int = 1) -> None:
        super().__init__(message, attempts=attempts)
        self.phase = phase


def format_loc(loc: Sequence[str | int]) -> str:
    """``["body", "obstacles", 0, "cov"]`` as ``"body.obstacles[0].cov"``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else part
    return out or "(request)"


class StatusError(OccriskError):
    """The service answered with an error status.

    Parameters
    ----------
    status_code : int or None
        The HTTP status; ``None`` only for :class:`InvalidRequestError` raised by the
        client's own validation before anything was sent.
    detail : sequence of ErrorItem
        The service's ``detail`` list: ``loc`` (path of the offending field, e.g.
        ``["body", "robot", "belief", "cov"]``), ``msg`` and ``type`` per problem.
        Empty when the body was not the service's error format (e.g. a proxy's page).
    text : str
        The response body as text.
    response : httpx.Response or None
        The response itself, for headers and anything else.

    Attributes
    ----------
    status_code, detail, text, response
        As given.
    """

    def __init__(
        self,
        status_code: int | None,
        detail: Sequence[ErrorItem] = (),
        *,
        text: str = "",
        response: httpx.Response | None = None,
    ) -> None:
        self.status_code = status_code
        self.detail = list(detail)
        self.text = text
        self.response = response
        super().__init__(self._message())

    @property
    def locs(self) -> list[str]:
        """The offending fields as dotted paths, e.g. ``["body.robot.belief.cov"]``."""
        return [format_loc(item.loc) for item in self.detail]

    def _header(self) -> str:
        if self.status_code is None:
            return "invalid request (refused by the client before sending)"
        try:
            phrase = HTTPStatus(self.status_code).phrase
        except ValueError:
            phrase = "error"
        return f"HTTP {self.status_code} {phrase}"

    def _message(self) -> str:
        header = self._header()
        items = [f"{format_loc(item.loc)}: {item.msg}" for item in self.detail]
        if not items:
            body = " ".join(self.text.split())
            return f"{header}: {body[:300]}" if body else header
        if len(items) == 1:
            return f"{header}: {items[0]}"
        return f"{header} ({len(items)} problems):\n" + "\n".join(f"  {i}" for i in items)


class InvalidRequestError(StatusError):
    """HTTP 422: the request is malformed; ``detail`` names each offending field.

    Also raised, with ``status_code`` None, when the client's validation with the
    wire models (the same ones the service uses) refuses a request before sending it;
    its ``loc`` then starts with ``"body"`` exactly as the service's would.
    """


class RequestTooLargeError(StatusError):
    """HTTP 413: the request asks for more work than a configured limit allows; the
    service refused it before computing anything."""

    @property
    def limit(self) -> str | None:
        """Name of the limit, e.g. ``"max_samples"`` or ``"max_body_bytes"``."""
        for item in self.detail:
            if len(item.loc) >= 2 and isinstance(item.loc[-1], str):
                return item.loc[-1]
            if item.type == "limit_exceeded" and "max_body_bytes" in item.msg:
                return "max_body_bytes"
        return None


class WorldNotFoundError(StatusError):
    """HTTP 404: the world ``ref`` is unknown to the service (never stored, or evicted
    from its cache). A client that stored the world itself (``put_world``) uploads it
    again and retries once before raising this."""


class ServerError(StatusError):
    """HTTP 5xx: the service failed (500) or was unavailable (503, after retries)."""


class UnexpectedResponseError(OccriskError):
    """A success status whose body the wire models do not accept: most likely the
    client and the service are different versions of the API.

    Attributes
    ----------
    response : httpx.Response
    """

    def __init__(self, message: str, response: httpx.Response) -> None:
        super().__init__(message)
        self.response = response
