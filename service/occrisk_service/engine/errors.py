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
    """A request asks for more work than the configured limit allows.

    Parameters
    ----------
    limit : str
        The setting's name, e.g. ``"max_samples"``.
    value, maximum : float
        What the request asks for and what the setting allows.
    detail : str, optional
        What makes up ``value`` (e.g. the cost model's dominant term).
    """

    def __init__(self, limit: str, value: float, maximum: float, detail: str = "") -> None:
        message = f"{limit} = {_number(value)} exceeds the configured maximum {_number(maximum)}"
        super().__init__(f"{message}; {detail}" if detail else message)
        self.limit = limit
        self.value = value
        self.maximum = maximum


class WorldNotFoundError(OccriskError):
    """A world ``ref`` the service does not hold (never stored, or evicted)."""

    def __init__(self, ref: str) -> None:
        super().__init__(
            f"unknown world ref {ref!r}: never stored or evicted from the cache; "
            "POST the world to /v1/worlds again (the Python client does this itself)"
        )
        self.ref = ref


class DeadlineExceededError(OccriskError):
    """The computation ran past the request deadline and was stopped between chunks."""

    def __init__(self, deadline_s: float) -> None:
        super().__init__(
            f"the request ran past its deadline of deadline_s = {_number(deadline_s)} s and was "
            "stopped; ask for fewer samples, steps or candidates"
        )
        self.deadline_s = deadline_s


def _number(x: float) -> str:
    """An integer as is, up to 15 digits; anything else with 4 significant digits."""
    if float(x).is_integer() and abs(x) < 1e15:
        return str(int(x))
    return f"{x:.4g}"
