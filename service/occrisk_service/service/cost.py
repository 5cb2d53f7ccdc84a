"""Limits of the service, checked against the cost model before any heavy work."""

from __future__ import annotations

from ..engine.cost import UNITS, WorkEstimate
from ..engine.errors import LimitExceededError
from .settings import Settings


def check(limit: str, value: float, maximum: float) -> None:
    """Raise LimitExceededError (413) when ``value`` exceeds the setting ``limit``."""
    if value > maximum:
        raise LimitExceededError(limit, value, maximum)


def check_work(work: WorkEstimate, settings: Settings) -> None:
    """Refuse work whose estimated time or response size exceeds the settings, naming
    the dominant term with its value and estimated seconds."""
    numbers = work.terms.get("response_numbers", 0.0)
    check("max_response_numbers", numbers, settings.max_response_numbers)
    seconds = work.seconds()
    if seconds > settings.max_work_seconds:
        term = work.dominant()
        raise LimitExceededError(
            "max_work_seconds",
            seconds,
            settings.max_work_seconds,
            detail=f"dominant term {term} = {work.terms[term]:.3g} {UNITS[term]} "
            f"(~{work.seconds(term):.3g} s)",
        )
