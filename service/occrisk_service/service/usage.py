"""What a request used, for its log line and the metrics: recorded by the service into
the request's :class:`Usage`, read by the HTTP layer after the answer.

The HTTP layer sets a fresh Usage in a context variable per request; the worker thread
that computes sees the same object (the context is copied into it), so what the
service records there is what the request's log line reports.
"""

from __future__ import annotations

import contextvars
from dataclasses import dataclass


@dataclass
class Usage:
    samples: int = 0
    fcl_queries: int = 0
    candidates: int = 0


_current: contextvars.ContextVar[Usage | None] = contextvars.ContextVar("usage", default=None)


def begin() -> Usage:
    """A fresh Usage for the request now starting in this context."""
    usage = Usage()
    _current.set(usage)
    return usage


def record(*, samples: int = 0, fcl_queries: int = 0, candidates: int = 0) -> None:
    """Add to the current request's usage (nothing if no request is being observed)."""
    usage = _current.get()
    if usage is not None:
        usage.samples += samples
        usage.fcl_queries += fcl_queries
        usage.candidates += candidates
