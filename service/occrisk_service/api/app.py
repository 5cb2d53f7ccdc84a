"""The FastAPI application factory."""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles

from .. import __version__
from ..service.evaluate import RiskService
from ..service.settings import Settings
from .admission import Admission
from .auth import Authorized
from .body_limit import BodySizeLimit
from .errors import install_error_handlers
from .observe import Metrics, Observe
from .routers import inspector, meta, ops, risk, worlds

DESCRIPTION = """
Collision risk of candidate robot trajectories under uncertainty: the belief
propagated through the motion model, relative-position distributions to every
obstacle, and per-state and whole-trajectory collision probabilities, analytic and
Monte Carlo, each saying how it was obtained (exact, estimate with its 95% interval,
or bound). Units: metres, radians, seconds; covariances in squared units.

Every error has one body, `{"detail": [{"loc", "msg", "type"}]}`, where `loc` is the
path of the offending field.
"""


def create_app(
    settings: Settings | None = None, *, progress: Callable[[float], None] | None = None
) -> FastAPI:
    """Build the occrisk service.

    Parameters
    ----------
    settings : Settings, optional
        Defaults to the ``OCCRISK_*`` environment.
    progress : callable, optional
        Called with the completed fraction of each /v1/risk Monte Carlo run (from the
        worker thread); for an in-process caller.
    """
    settings = settings or Settings()
    app = FastAPI(
        title="occrisk",
        version=__version__,
        summary="Collision risk of candidate robot trajectories under uncertainty.",
        description=DESCRIPTION,
        docs_url=None,  # served by routers.ops with local assets
        redoc_url=None,
    )
    app.state.service = RiskService(settings, progress=progress)
    app.state.api_keys = frozenset(k.encode() for k in settings.keys())
    app.state.metrics = metrics = Metrics()
    install_error_handlers(app)
    for router in (risk.router, worlds.router, meta.router):
        app.include_router(router, dependencies=[Authorized])
    app.include_router(ops.router)
    app.include_router(inspector.router)  # open like /docs: the page holds no secret
    app.mount(
        ops.DOCS_ASSETS,
        StaticFiles(packages=[("fastapi_offline", "static")]),
        name="docs-assets",
    )
    # The last added is the outermost: observe everything, then read the body (size and
    # time limits), then admit to a computing slot.
    origins = [o.strip() for o in settings.cors_origins.split(",") if o.strip()]
    if origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=origins,
            allow_methods=["GET", "POST"],
            allow_headers=["authorization", "content-type", "x-request-id"],
        )
    app.add_middleware(
        Admission,
        max_concurrent=settings.max_concurrent,
        max_queue=settings.max_queue,
        metrics=metrics,
    )
    app.add_middleware(
        BodySizeLimit, max_bytes=settings.max_body_bytes, timeout_s=settings.body_timeout_s
    )
    app.add_middleware(Observe, metrics=metrics)
    _log_to_stderr()
    return app


def _log_to_stderr() -> None:
    """One JSON line per request on stderr (the access logger), set up once."""
    access = logging.getLogger("occrisk.access")
    if not access.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        access.addHandler(handler)
        access.setLevel(logging.INFO)
        access.propagate = False
