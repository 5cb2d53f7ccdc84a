"""The FastAPI application factory."""

from __future__ import annotations

from fastapi import FastAPI

from .. import __version__
from .body_limit import BodySizeLimit
from .errors import install_error_handlers
from .routers import meta, risk
from .settings import Settings


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the occrisk service; ``settings`` default to the ``OCCRISK_*`` environment."""
    settings = settings or Settings()
    app = FastAPI(
        title="occrisk",
        version=__version__,
        summary="Collision risk of candidate robot trajectories under uncertainty.",
    )
    app.state.settings = settings
    install_error_handlers(app)
    app.include_router(risk.router)
    app.include_router(meta.router)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    return app
