"""The error contract: each domain exception as a status and the one error body.

    {"detail": [{"loc": ["body", "robot", "belief", "cov"], "msg": "...", "type": "..."}]}

The HTTP layer renders it; the in-process client raises the same client exceptions
from it, so both doors fail alike.
"""

from __future__ import annotations

from collections.abc import Sequence

from occrisk import wire

from ..engine.errors import InvalidInputError, LimitExceededError, OccriskError, WorldNotFoundError


def error_item(loc: Sequence[str | int], msg: str, kind: str) -> wire.ErrorItem:
    return wire.ErrorItem(
        loc=[p if isinstance(p, int) else str(p) for p in loc], msg=msg, type=kind
    )


def domain_error(exc: OccriskError) -> tuple[int, list[wire.ErrorItem]]:
    """Status and detail of a domain exception: 422 invalid input, 413 over a limit,
    404 an unknown world ref."""
    if isinstance(exc, InvalidInputError):
        return 422, [error_item(exc.loc, exc.message, "value_error")]
    if isinstance(exc, LimitExceededError):
        return 413, [error_item(["body", exc.limit], str(exc), "limit_exceeded")]
    if isinstance(exc, WorldNotFoundError):
        return 404, [error_item(["body", "world", "ref"], str(exc), "world_not_found")]
    return 422, [error_item(["body"], str(exc), "value_error")]
