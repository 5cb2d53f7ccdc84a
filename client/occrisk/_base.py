"""What the synchronous and asynchronous clients share: configuration, request
preparation, the retry policy, response parsing and error mapping.

Nothing here does I/O. A public method of either client builds a :class:`Call`
here (validated, serialised request plus the parser of its answer) and hands it to
the client's ``_request`` loop, whose only own lines are ``send``, ``close`` and
``sleep``; every decision in that loop is a method of :class:`BaseClient`.
"""

from __future__ import annotations

import os
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, Literal, TypeVar

import httpx
import numpy as np
import pydantic

from . import __version__, wire
from .errors import (
    InvalidRequestError,
    OccriskConnectionError,
    OccriskTimeoutError,
    RequestTooLargeError,
    ServerError,
    StatusError,
    TransportError,
    UnexpectedResponseError,
    WorldNotFoundError,
    format_loc,
)
from .results import BatchResult, Health, PropagateResult, RiskResult

T = TypeVar("T")
M = TypeVar("M", bound=pydantic.BaseModel)

#: Where the service is looked for when neither ``base_url`` nor ``OCCRISK_URL`` is set.
DEFAULT_URL = "http://127.0.0.1:8000"
#: Environment variable read for the default ``base_url``.
URL_ENV = "OCCRISK_URL"
#: Environment variable read for the default ``api_key``.
API_KEY_ENV = "OCCRISK_API_KEY"
#: 5 s to connect; 60 s for everything else (large Monte Carlo runs take a while).
DEFAULT_TIMEOUT: httpx.Timeout = httpx.Timeout(60.0, connect=5.0)

RequestLike = pydantic.BaseModel | Mapping[str, Any]
TimeoutLike = float | httpx.Timeout | None


@dataclass(frozen=True)
class Retry:
    """When and how often a failed request is sent again.

    Only failures that cannot have started any work on the service are retried:

    - the connection could not be made (refused, DNS failure, connect or pool
      timeout): the request was never sent;
    - HTTP 503 Service Unavailable: the service (or a proxy in front of it) declined
      the request without processing it. A ``Retry-After`` of up to
      ``max_backoff`` seconds is honoured; a longer one is not waited for, and the
      503 is raised as :class:`~occrisk.errors.ServerError`. A 503 saying the
      request ran past the service's deadline (``deadline_exceeded``) is not
      retried: it did compute, and would again.

    GET requests (``models``, ``health``) are also retried after a read timeout or a
    broken connection, since they are cheap and have no effect. POST requests are
    never retried once sent: after a read timeout the service may still be
    computing a large Monte Carlo run, and sending it again would double the load.
    4xx answers are never retried.

    Parameters
    ----------
    retries : int
        Retries after the first attempt (0 disables retrying).
    backoff : float
        Wait before the first retry, in s; doubled for each further one.
    max_backoff : float
        Cap on any single wait, in s.
    jitter : bool
        Scale each wait by a random factor in [0.5, 1] so that many planners
        retrying against one service spread out.
    """

    retries: int = 2
    backoff: float = 0.25
    max_backoff: float = 2.0
    jitter: bool = True

    def __post_init__(self) -> None:
        if self.retries < 0 or self.backoff < 0 or self.max_backoff < 0:
            raise ValueError("retries, backoff and max_backoff must be >= 0")

    def delay(self, retry: int) -> float:
        """Seconds to wait before retry number ``retry`` (1, 2, ...)."""
        wait = min(self.max_backoff, self.backoff * 2.0 ** (retry - 1))
        return wait * random.uniform(0.5, 1.0) if self.jitter else wait


@dataclass(frozen=True)
class Call(Generic[T]):
    """One API call, ready to send: method, path, JSON body and the parser of a 2xx.
    ``world`` is the world to store again if the service answers that the request's
    world ref is unknown (the client stored it with ``put_world``)."""

    method: Literal["GET", "POST"]
    path: str
    content: bytes | None
    parse: Callable[[httpx.Response], T]
    world: wire.World | None = None


_ATOMS = frozenset({float, int, str, bool, type(None)})


def plain(value: Any) -> Any:
    """``value`` with numpy arrays and scalars (at any depth, in dicts, lists, tuples
    and pydantic models) turned into Python lists and numbers."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, pydantic.BaseModel):
        return plain(value.model_dump(exclude_unset=True, warnings=False))
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        if all(type(v) in _ATOMS for v in value):  # the common case, e.g. a long grid
            return list(value)
        return [plain(v) for v in value]
    return value


def validated(request: RequestLike, model: type[M], *, drop: frozenset[str] = frozenset()) -> M:
    """``request`` as a ``model`` instance, validated with the wire model.

    Parameters
    ----------
    request : pydantic model or mapping
        Numpy arrays and scalars may stand anywhere (see :func:`plain`).
    model : type
        The wire model of the request.
    drop : frozenset of str
        Top-level fields left out before validation.

    Raises
    ------
    InvalidRequestError
        With ``status_code`` None and the ``loc`` the service would report.
    TypeError
        If ``request`` is neither a pydantic model nor a mapping.
    """
    if not isinstance(request, pydantic.BaseModel | Mapping):
        raise TypeError(
            f"a request is a wire.{model.__name__} or a mapping (e.g. parsed JSON), "
            f"not {type(request).__name__}"
        )
    data = plain(request)
    if drop and isinstance(data, dict):
        data = {k: v for k, v in data.items() if k not in drop}
    try:
        return model.model_validate(data)
    except pydantic.ValidationError as exc:
        detail = wire.capped(
            [
                wire.ErrorItem(
                    loc=["body", *wire.field_loc(e["loc"])], msg=e["msg"], type=e["type"]
                )
                for e in exc.errors(include_url=False, include_context=False, include_input=False)
            ]
        )
        raise InvalidRequestError(None, detail) from exc


#: Fields of a /v1/risk body that /v1/propagate does not take; ``propagate`` leaves them out.
RISK_ONLY_FIELDS = frozenset(wire.RiskRequest.model_fields) - frozenset(
    wire.PropagateRequest.model_fields
)


def _body(model: pydantic.BaseModel) -> bytes:
    return model.model_dump_json(exclude_none=True).encode()


def _parser(model: type[M], wrap: Callable[[M], T]) -> Callable[[httpx.Response], T]:
    def parse(response: httpx.Response) -> T:
        try:
            return wrap(model.model_validate_json(response.content))
        except pydantic.ValidationError as exc:
            raise UnexpectedResponseError(
                f"{response.request.method} {response.request.url} answered "
                f"{response.status_code} with a body that is not a wire.{model.__name__} "
                f"(are client {__version__} and the service the same API version?): "
                f"{exc.error_count()} problem(s), first at "
                f"{format_loc(exc.errors()[0]['loc'])}: {exc.errors()[0]['msg']}",
                response,
            ) from exc

    return parse


def _health(response: httpx.Response) -> Health:
    try:
        body = response.json()
        return Health(status=str(body["status"]), version=str(body.get("version", "")))
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise UnexpectedResponseError(
            f"GET {response.request.url} answered {response.status_code} with "
            f"{response.text[:200]!r}, not a health status",
            response,
        ) from exc


def status_error(response: httpx.Response) -> StatusError:
    """The :class:`StatusError` subclass for an error ``response`` (status >= 400)."""
    detail: list[wire.ErrorItem] = []
    try:
        detail = wire.ErrorResponse.model_validate_json(response.content).detail
    except pydantic.ValidationError:
        pass  # not the service's error body (a proxy's page, plain text): keep the text
    return status_error_of(response.status_code, detail, text=response.text, response=response)


def status_error_of(
    code: int,
    detail: list[wire.ErrorItem],
    *,
    text: str = "",
    response: httpx.Response | None = None,
) -> StatusError:
    """The :class:`StatusError` subclass for status ``code`` with the service's ``detail``."""
    cls: type[StatusError] = StatusError
    if code == 422:
        cls = InvalidRequestError
    elif code == 413:
        cls = RequestTooLargeError
    elif code == 404 and any(item.type == "world_not_found" for item in detail):
        cls = WorldNotFoundError
    elif code >= 500:
        cls = ServerError
    return cls(code, detail, text=text, response=response)


def resolve_base_url(base_url: str | None) -> str:
    """``base_url``, else ``$OCCRISK_URL``, else :data:`DEFAULT_URL`; without a trailing
    slash. A path prefix (``http://host/occrisk``) is kept.

    Raises
    ------
    ValueError
        If the URL is not http(s) with a host.
    """
    source = "base_url"
    if base_url is None:
        base_url = os.environ.get(URL_ENV) or None
        source = URL_ENV
    if base_url is None:
        return DEFAULT_URL
    url = httpx.URL(base_url.strip())
    if url.scheme not in ("http", "https") or not url.host:
        raise ValueError(f"{source} must be an http(s) URL like {DEFAULT_URL}, got {base_url!r}")
    return str(url).rstrip("/")


class BaseClient:
    """Configuration and every I/O-free step of a call; see :class:`occrisk.RiskClient`."""

    def __init__(
        self,
        *,
        base_url: str | None,
        timeout: TimeoutLike,
        api_key: str | None,
        retries: int | Retry,
        headers: Mapping[str, str] | None,
    ) -> None:
        self.base_url = resolve_base_url(base_url)
        self.timeout = timeout if isinstance(timeout, httpx.Timeout) else httpx.Timeout(timeout)
        self.retry = retries if isinstance(retries, Retry) else Retry(retries=retries)
        api_key = api_key if api_key is not None else os.environ.get(API_KEY_ENV) or None
        self._headers = {
            "accept": "application/json",
            "user-agent": f"occrisk-python/{__version__} httpx/{httpx.__version__}",
            **(headers or {}),
        }
        if api_key:
            self._headers["authorization"] = f"Bearer {api_key}"
        #: Worlds stored with put_world, by ref: uploaded again when the service lost one.
        self._worlds: dict[str, wire.World] = {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(base_url={self.base_url!r})"

    # -- calls -------------------------------------------------------------------------

    def _risk_call(self, request: RequestLike) -> Call[RiskResult]:
        model = validated(request, wire.RiskRequest)
        parse = _parser(wire.RiskResponse, RiskResult.from_wire)
        return Call("POST", "/v1/risk", _body(model), parse, self._held_world(model.world))

    def _risk_batch_call(self, request: RequestLike) -> Call[BatchResult]:
        model = validated(request, wire.BatchRequest)
        parse = _parser(wire.BatchResponse, BatchResult.from_wire)
        return Call("POST", "/v1/risk/batch", _body(model), parse, self._held_world(model.world))

    def _put_world_call(self, world: RequestLike | wire.World) -> Call[str]:
        model = validated(world, wire.World)
        self._worlds[wire.world_ref(model)] = model

        parse = _parser(wire.WorldStored, lambda stored: stored.ref)
        return Call("POST", "/v1/worlds", _body(model), parse)

    def _held_world(self, spec: wire.World | wire.WorldRef | None) -> wire.World | None:
        """The world behind a ref this client stored, to store again if it was evicted."""
        return self._worlds.get(spec.ref) if isinstance(spec, wire.WorldRef) else None

    def _propagate_call(self, request: RequestLike) -> Call[PropagateResult]:
        body = _body(validated(request, wire.PropagateRequest, drop=RISK_ONLY_FIELDS))
        parse = _parser(wire.PropagateResponse, PropagateResult.from_wire)
        return Call("POST", "/v1/propagate", body, parse)

    def _models_call(self) -> Call[wire.ModelsResponse]:
        return Call("GET", "/v1/models", None, _parser(wire.ModelsResponse, lambda m: m))

    def _health_call(self) -> Call[Health]:
        return Call("GET", "/healthz", None, _health)

    # -- the steps of the request loop -------------------------------------------------

    def _build(self, http: httpx.Client | httpx.AsyncClient, call: Call[Any]) -> httpx.Request:
        headers = dict(self._headers)
        if call.content is not None:
            headers["content-type"] = "application/json"
        return http.build_request(
            call.method,
            self.base_url + call.path,
            content=call.content,
            headers=headers,
            timeout=self.timeout,
        )

    def _retry_delay(
        self,
        call: Call[Any],
        attempt: int,
        *,
        error: httpx.TransportError | None = None,
        response: httpx.Response | None = None,
    ) -> float | None:
        """Seconds to wait before sending again after ``attempt`` (1-based) failed with
        ``error`` or answered ``response``; None: do not retry."""
        if attempt > self.retry.retries:
            return None
        if error is not None:
            never_sent = isinstance(
                error, httpx.ConnectError | httpx.ConnectTimeout | httpx.PoolTimeout
            )
            harmless = call.method == "GET" and isinstance(
                error, httpx.TimeoutException | httpx.NetworkError | httpx.RemoteProtocolError
            )
            return self.retry.delay(attempt) if never_sent or harmless else None
        if response is not None and response.status_code == 503:
            if b"deadline_exceeded" in response.content:
                return None  # it computed until its deadline: the same request would too
            wait = self.retry.delay(attempt)
            after = _retry_after(response)
            if after is None:
                return wait
            return max(wait, after) if after <= self.retry.max_backoff else None
        return None

    def _transport_error(
        self, error: httpx.TransportError, call: Call[Any], attempts: int
    ) -> TransportError:
        """The occrisk error for an ``httpx`` transport failure."""
        where = f"{call.method} {self.base_url}{call.path}"
        tries = f" (after {attempts} attempts)" if attempts > 1 else ""
        reason = str(error) or type(error).__name__
        if isinstance(error, httpx.TimeoutException):
            phase = {
                httpx.ConnectTimeout: "connect",
                httpx.ReadTimeout: "read",
                httpx.WriteTimeout: "write",
                httpx.PoolTimeout: "pool",
            }.get(type(error), "read")
            limit = getattr(self.timeout, phase, None)
            seconds = "" if limit is None else f" of {limit:g} s"
            hint = {
                "connect": f"is the occrisk service running at {self.base_url}?",
                "read": "the service may still be computing; raise timeout= or ask "
                "for fewer Monte Carlo samples",
            }.get(phase, "")
            message = f"{where}: {phase} timeout{seconds} expired{tries}"
            return OccriskTimeoutError(
                f"{message}; {hint}" if hint else message, phase=phase, attempts=attempts
            )
        if isinstance(error, httpx.ConnectError):
            return OccriskConnectionError(
                f"cannot connect to the occrisk service at {self.base_url}{tries}: {reason} "
                "(is it running? `occrisk serve` starts one)",
                attempts=attempts,
            )
        if isinstance(error, httpx.NetworkError | httpx.RemoteProtocolError):
            return OccriskConnectionError(
                f"{where}: the connection broke{tries}: {reason}", attempts=attempts
            )
        return TransportError(f"{where}: {reason}", attempts=attempts)

    def _result(self, call: Call[T], response: httpx.Response) -> T:
        """The parsed answer of a read ``response``, or the error it stands for."""
        if response.status_code >= 400:
            raise status_error(response)
        if not response.is_success:
            raise StatusError(response.status_code, text=response.text, response=response)
        return call.parse(response)


def _retry_after(response: httpx.Response) -> float | None:
    value = response.headers.get("retry-after")
    if value is None:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        return float("inf")  # an HTTP date: later than any backoff we are willing to wait
