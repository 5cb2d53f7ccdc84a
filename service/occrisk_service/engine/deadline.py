"""A time budget that long computations check between chunks of work."""

from __future__ import annotations

import time
from dataclasses import dataclass

from .errors import DeadlineExceededError


@dataclass(frozen=True)
class Deadline:
    """``seconds`` from ``start`` (``time.monotonic()``); :meth:`check` raises once past."""

    seconds: float
    start: float

    @classmethod
    def after(cls, seconds: float) -> Deadline:
        """A deadline ``seconds`` from now."""
        return cls(seconds, time.monotonic())

    def check(self) -> None:
        """Raise DeadlineExceededError if the time is up."""
        if time.monotonic() - self.start > self.seconds:
            raise DeadlineExceededError(self.seconds)


def check(deadline: Deadline | None) -> None:
    """:meth:`Deadline.check`, for an optional deadline."""
    if deadline is not None:
        deadline.check()
