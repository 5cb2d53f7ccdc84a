"""The occrisk clients: :class:`RiskClient` (blocking) and :class:`AsyncRiskClient`.

Both take the same options and have the same methods; everything except sending,
closing and sleeping between retries lives in :class:`occrisk._base.BaseClient`.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Mapping
from types import TracebackType
from typing import Any, Self, TypeVar

import httpx

from . import wire
from ._base import DEFAULT_TIMEOUT, BaseClient, Call, RequestLike, Retry, TimeoutLike
from .errors import WorldNotFoundError
from .results import BatchResult, Health, PropagateResult, RiskResult

__all__ = ["AsyncRiskClient", "RiskClient"]

T = TypeVar("T")


def _check_injection(http_client: object, transport: object) -> None:
    if http_client is not None and transport is not None:
        raise ValueError("give http_client or transport, not both")


class RiskClient(BaseClient):
    """Blocking client of the occrisk service.

    Use it as a context manager, or call :meth:`close`; one client may be shared by
    threads. Requests are wire models or mappings (e.g. a scenario JSON file parsed
    with ``json.load``) in which numpy arrays may stand anywhere a list is expected.

    Parameters
    ----------
    base_url : str, optional
        Root URL of the service; default ``$OCCRISK_URL``, else http://127.0.0.1:8000.
        A path prefix (``https://host/occrisk``) is kept.
    timeout : float, httpx.Timeout or None
        Seconds per request (None: wait forever). Default 5 s to connect and 60 s
        for the rest. Applies to every request, also through ``http_client``.
    api_key : str, optional
        Sent as ``Authorization: Bearer <api_key>``; default ``$OCCRISK_API_KEY``.
    retries : int or Retry
        Retries of the failures that are safe to retry (see :class:`occrisk.Retry`);
        an int n means ``Retry(retries=n)``. Default 2.
    headers : mapping, optional
        Extra headers for every request.
    http_client : httpx.Client, optional
        Send through this client (its proxies, certificates, limits, event hooks),
        e.g. a ``fastapi.testclient.TestClient``. :meth:`close` does not close it.
    transport : httpx.BaseTransport, optional
        Transport of the client made here, e.g. an ``httpx.MockTransport`` in tests.
        Not together with ``http_client``.

    Examples
    --------
    >>> with RiskClient(base_url="http://127.0.0.1:8000") as client:  # doctest: +SKIP
    ...     result = client.risk(json.load(open("examples/lesson_lab.json")))
    >>> result.trajectory.p_collision.monte_carlo                       # doctest: +SKIP
    """

    def __init__(
        self,
        *,
        base_url: str | None = None,
        timeout: TimeoutLike = DEFAULT_TIMEOUT,
        api_key: str | None = None,
        retries: int | Retry = 2,
        headers: Mapping[str, str] | None = None,
        http_client: httpx.Client | None = None,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        _check_injection(http_client, transport)
        super().__init__(
            base_url=base_url, timeout=timeout, api_key=api_key, retries=retries, headers=headers
        )
        self._owns_http = http_client is None
        self._http = (
            http_client
            if http_client is not None
            else httpx.Client(transport=transport, timeout=self.timeout)
        )
        self._sleep: Callable[[float], object] = time.sleep

    def risk(self, request: RequestLike) -> RiskResult:
        """Collision risk of one candidate trajectory (``POST /v1/risk``).

        Parameters
        ----------
        request : wire.RiskRequest or mapping
            The request body; numpy arrays are accepted for any list.

        Returns
        -------
        RiskResult
            Belief, per-object and trajectory collision probabilities as arrays.

        Raises
        ------
        InvalidRequestError
            The request is invalid (``loc`` names the field); RequestTooLargeError,
            ServerError, OccriskConnectionError, OccriskTimeoutError: see
            :mod:`occrisk.errors`.
        """
        return self._request(self._risk_call(request))

    def risk_batch(self, request: RequestLike) -> BatchResult:
        """Many candidate trajectories against one world (``POST /v1/risk/batch``).

        Parameters
        ----------
        request : wire.BatchRequest or mapping
            ``world`` (inline, or ``{"ref": ...}`` from :meth:`put_world`), a default
            ``robot``, ``candidates`` (each an ``id``, ``controls`` and optionally its
            own ``robot``), ``sensors``, ``monte_carlo`` and ``detail``.

        Returns
        -------
        BatchResult
            One result per candidate, in request order; all share the seed's random
            streams, so their differences are estimated with low variance.

        Raises
        ------
        WorldNotFoundError
            The world ref is unknown to the service and this client did not store it
            (a world stored with :meth:`put_world` is uploaded again and the request
            retried once). Otherwise as :meth:`risk`.
        """
        return self._request(self._risk_batch_call(request))

    def put_world(self, world: RequestLike) -> str:
        """Store a world on the service (``POST /v1/worlds``) and return its ref.

        Parameters
        ----------
        world : wire.World or mapping
            ``obstacles`` and ``grids``.

        Returns
        -------
        str
            The world's content hash; send ``{"world": {"ref": ref}}`` in ``risk`` or
            ``risk_batch``. The client keeps the world and stores it again if the
            service evicted it.
        """
        return self._request(self._put_world_call(world))

    def propagate(self, request: RequestLike) -> PropagateResult:
        """Belief and predicted measurements only (``POST /v1/propagate``).

        Parameters
        ----------
        request : wire.PropagateRequest, wire.RiskRequest or mapping
            A /v1/risk request is accepted too: its ``obstacles``, ``grids`` and
            ``monte_carlo`` are left out (any other unknown field is an error).

        Returns
        -------
        PropagateResult
        """
        return self._request(self._propagate_call(request))

    def models(self) -> wire.ModelsResponse:
        """Motion models with their state, control and parameter names; shapes; sensors."""
        return self._request(self._models_call())

    def health(self) -> Health:
        """Liveness and version of the service (``GET /healthz``)."""
        return self._request(self._health_call())

    def close(self) -> None:
        """Close the connections (not those of an injected ``http_client``)."""
        if self._owns_http:
            self._http.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _request(self, call: Call[T]) -> T:
        try:
            return self._send(call)
        except WorldNotFoundError:
            if call.world is None:
                raise
            self._send(self._put_world_call(call.world))
            return self._send(call)

    def _send(self, call: Call[T]) -> T:
        attempt = 1
        while True:
            request = self._build(self._http, call)
            try:
                response = self._http.send(request)
            except httpx.TransportError as error:
                delay = self._retry_delay(call, attempt, error=error)
                if delay is None:
                    raise self._transport_error(error, call, attempt) from error
            else:
                delay = self._retry_delay(call, attempt, response=response)
                if delay is None:
                    return self._result(call, response)
                response.close()
            self._sleep(delay)
            attempt += 1


class AsyncRiskClient(BaseClient):
    """Asynchronous client of the occrisk service, with the methods of :class:`RiskClient`.

    Use it as ``async with AsyncRiskClient() as client:``, or await :meth:`aclose`.

    Parameters
    ----------
    base_url, timeout, api_key, retries, headers
        As for :class:`RiskClient`.
    http_client : httpx.AsyncClient, optional
        Send through this client. :meth:`aclose` does not close it.
    transport : httpx.AsyncBaseTransport, optional
        Transport of the client made here, e.g. ``httpx.MockTransport`` or
        ``httpx.ASGITransport(app=create_app())`` to run the service in process.
        Not together with ``http_client``.
    """

    def __init__(
        self,
        *,
        base_url: str | None = None,
        timeout: TimeoutLike = DEFAULT_TIMEOUT,
        api_key: str | None = None,
        retries: int | Retry = 2,
        headers: Mapping[str, str] | None = None,
        http_client: httpx.AsyncClient | None = None,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        _check_injection(http_client, transport)
        super().__init__(
            base_url=base_url, timeout=timeout, api_key=api_key, retries=retries, headers=headers
        )
        self._owns_http = http_client is None
        self._http = (
            http_client
            if http_client is not None
            else httpx.AsyncClient(transport=transport, timeout=self.timeout)
        )
        self._sleep: Callable[[float], Awaitable[Any]] = asyncio.sleep

    async def risk(self, request: RequestLike) -> RiskResult:
        """Collision risk of one candidate trajectory; see :meth:`RiskClient.risk`."""
        return await self._request(self._risk_call(request))

    async def risk_batch(self, request: RequestLike) -> BatchResult:
        """Many candidates against one world; see :meth:`RiskClient.risk_batch`."""
        return await self._request(self._risk_batch_call(request))

    async def put_world(self, world: RequestLike) -> str:
        """Store a world and return its ref; see :meth:`RiskClient.put_world`."""
        return await self._request(self._put_world_call(world))

    async def propagate(self, request: RequestLike) -> PropagateResult:
        """Belief and predicted measurements only; see :meth:`RiskClient.propagate`."""
        return await self._request(self._propagate_call(request))

    async def models(self) -> wire.ModelsResponse:
        """Motion models, shapes and sensors; see :meth:`RiskClient.models`."""
        return await self._request(self._models_call())

    async def health(self) -> Health:
        """Liveness and version of the service (``GET /healthz``)."""
        return await self._request(self._health_call())

    async def aclose(self) -> None:
        """Close the connections (not those of an injected ``http_client``)."""
        if self._owns_http:
            await self._http.aclose()

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    async def _request(self, call: Call[T]) -> T:
        try:
            return await self._send(call)
        except WorldNotFoundError:
            if call.world is None:
                raise
            await self._send(self._put_world_call(call.world))
            return await self._send(call)

    async def _send(self, call: Call[T]) -> T:
        attempt = 1
        while True:
            request = self._build(self._http, call)
            try:
                response = await self._http.send(request)
            except httpx.TransportError as error:
                delay = self._retry_delay(call, attempt, error=error)
                if delay is None:
                    raise self._transport_error(error, call, attempt) from error
            else:
                delay = self._retry_delay(call, attempt, response=response)
                if delay is None:
                    return self._result(call, response)
                await response.aclose()
            await self._sleep(delay)
            attempt += 1
