"""Shared dependencies of the routers."""

from __future__ import annotations

from fastapi import Request

from ..settings import Settings


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings
