""":class:`LocalRiskClient`: the service in this process, without HTTP or JSON.

It calls the same service function the HTTP routes call, with the same validation,
limits, errors and results as :class:`occrisk.RiskClient`, and needs the service
package (``pip install .`` from the repository root, or the ``make run`` venv).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import TracebackType
from typing import Any, Self, TypeVar

from . import wire
from ._base import RISK_ONLY_FIELDS, RequestLike, status_error_of, validated
from .results import BatchResult, Health, PropagateResult, RiskResult

__all__ = ["LocalRiskClient"]

T = TypeVar("T")
#: The module holding the service function, imported by name so that a client-only
#: install never needs it.
SERVICE_MODULE = "occrisk_service.service.evaluate"


def _import(name: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise ImportError(
            "LocalRiskClient runs the occrisk service in this process and needs its "
            "package, which is not installed: `pip install .` from the occrisk repository "
            f"root (the client alone talks to a server with RiskClient) [{exc}]"
        ) from exc


class LocalRiskClient:
    """In-process client with the methods of :class:`occrisk.RiskClient`.

    Parameters
    ----------
    settings : occrisk_service Settings, optional
        The service's limits; default the ``OCCRISK_*`` environment, as a server's.
    progress : callable, optional
        Called with the completed fraction of each ``risk`` Monte Carlo run.

    Raises
    ------
    ImportError
        If the service package is not installed.

    Examples
    --------
    >>> with LocalRiskClient() as client:                          # doctest: +SKIP
    ...     result = client.risk(json.load(open("examples/lesson_lab.json")))
    """

    def __init__(
        self, *, settings: Any = None, progress: Callable[[float], None] | None = None
    ) -> None:
        service = _import(SERVICE_MODULE)
        self._errors = _import("occrisk_service.engine.errors")
        self._domain_error = _import("occrisk_service.service.errors").domain_error
        kwargs = {} if settings is None else {"settings": settings}
        self._service = service.RiskService(**kwargs, progress=progress)

    def risk(self, request: RequestLike) -> RiskResult:
        """Collision risk of one candidate trajectory; see :meth:`RiskClient.risk`."""
        model = validated(request, wire.RiskRequest)
        return RiskResult.from_wire(self._call(self._service.risk, model))

    def risk_batch(self, request: RequestLike) -> BatchResult:
        """Many candidates against one world; see :meth:`RiskClient.risk_batch`."""
        model = validated(request, wire.BatchRequest)
        return BatchResult.from_wire(self._call(self._service.risk_batch, model))

    def put_world(self, world: RequestLike) -> str:
        """Store a world in this process's cache and return its ref."""
        stored = self._call(self._service.put_world, validated(world, wire.World))
        ref: str = stored.ref
        return ref

    def propagate(self, request: RequestLike) -> PropagateResult:
        """Belief and predicted measurements only; see :meth:`RiskClient.propagate`."""
        model = validated(request, wire.PropagateRequest, drop=RISK_ONLY_FIELDS)
        return PropagateResult.from_wire(self._call(self._service.propagate, model))

    def models(self) -> wire.ModelsResponse:
        """Motion models with their state, control and parameter names; shapes; sensors."""
        models: wire.ModelsResponse = self._service.models()
        return models

    def health(self) -> Health:
        """Always ok: the service is this process."""
        answer = self._service.health()
        return Health(status=answer.status, version=answer.version)

    def close(self) -> None:
        """Nothing to close; for symmetry with :class:`RiskClient`."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return "LocalRiskClient()"

    def _call(self, operation: Callable[[Any], T], request: Any) -> T:
        """Run ``operation``; a domain error becomes the client's exception for the
        status the HTTP service would have answered, with the same detail."""
        try:
            return operation(request)
        except self._errors.OccriskError as exc:
            answer = self._domain_error(exc)
            raise status_error_of(answer.status, answer.detail) from exc
