"""The error contract: each domain exception as a status, headers and the one error body

    {"detail": [{"loc": ["body", "robot", "belief", "cov"], "msg": "...", "type": "..."}]}

The HTTP layer renders it; the in-process client raises the same client exceptions
from it, so both doors fail alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from occrisk import wire

from ..engine.errors import (
    DeadlineExceededError,
    InvalidInputError,
    LimitExceededError,
    OccriskError,
    WorldNotFoundError,
)


@dataclass(frozen=True)
class ErrorAnswer:
    """What an error answers: status, the error items and extra headers."""

    status: int
    detail: list[wire.ErrorItem]
    headers: dict[str, str] = field(default_factory=dict)


def error_item(loc: Sequence[str | int], msg: str, kind: str) -> wire.ErrorItem:
    parts = [p if isinstance(p, int) else str(p) for p in loc]
    return wire.ErrorItem(loc=parts, msg=msg, type=kind)


def domain_error(exc: OccriskError) -> ErrorAnswer:
    """422 invalid input, 413 over a limit, 404 an unknown world ref, 503 past the
    deadline."""
    if isinstance(exc, InvalidInputError):
        return ErrorAnswer(422, [error_item(exc.loc, exc.message, "value_error")])
    if isinstance(exc, LimitExceededError):
        return ErrorAnswer(413, [error_item(["body", exc.limit], str(exc), "limit_exceeded")])
    if isinstance(exc, WorldNotFoundError):
        return ErrorAnswer(404, [error_item(["body", "world", "ref"], str(exc), "world_not_found")])
    if isinstance(exc, DeadlineExceededError):
        return ErrorAnswer(503, [error_item(["deadline_s"], str(exc), "deadline_exceeded")])
    return ErrorAnswer(422, [error_item(["body"], str(exc), "value_error")])
