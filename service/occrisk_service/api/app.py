"""The FastAPI application factory."""

from __future__ import annotations

from collections.abc import Callable

from fastapi import FastAPI

from .. import __version__
from ..service.evaluate import RiskService
from ..service.settings import Settings
from .body_limit import BodySizeLimit
from .errors import install_error_handlers
from .routers import meta, risk, worlds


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
        worker thread); for an in-process caller such as ``occrisk assess --local``.
    """
    settings = settings or Settings()
    app = FastAPI(
        title="occrisk",
        version=__version__,
        summary="Collision risk of candidate robot trajectories under uncertainty.",
    )
    app.state.service = RiskService(settings, progress=progress)
    install_error_handlers(app)
    app.include_router(risk.router)
    app.include_router(worlds.router)
    app.include_router(meta.router)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    return app
