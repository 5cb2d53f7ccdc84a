"""Domain exceptions of the engine.

Every exception the engine raises on purpose derives from :class:`OccriskError`.
The HTTP layer maps them to responses in one place (``api.errors``).
"""

from __future__ import annotations


class OccriskError(Exception):
    """Base class of all occrisk engine errors."""


class InvalidInputError(OccriskError, ValueError):
    """An input violates a documented precondition.

    Parameters
    ----------
    message : str
        Why the input is invalid, in words a caller can act on.
    loc : tuple of str or int, optional
        Where the input lives, e.g. ``("robot", "belief", "cov")``. The engine knows
        only its own argument names; callers that know the wire path may re-raise
        with a longer ``loc``.
    """

    def __init__(self, message: str, loc: tuple[str | int, ...] = ()) -> None:
        super().__init__(message)
        self.message = message
        self.loc = loc


class LimitExceededError(OccriskError):
    """A request asks for more work than the configured limit allows."""

    def __init__(self, limit: str, value: float, maximum: float) -> None:
        super().__init__(f"{limit} = {value} exceeds the configured maximum {maximum}")
        self.limit = limit
        self.value = value
        self.maximum = maximum
