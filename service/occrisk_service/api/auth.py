"""API keys: when configured, every /v1 route needs ``Authorization: Bearer <key>``."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from .errors import Unauthorized

bearer = HTTPBearer(
    auto_error=False,
    description="An API key of the service (OCCRISK_API_KEYS); needed when keys are set.",
)


def require_key(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> None:
    """Refuse (401) a request without one of the configured keys; no keys, no check."""
    keys: frozenset[bytes] = request.app.state.api_keys
    if not keys:
        return
    token = b"" if credentials is None else credentials.credentials.encode()
    # Compare with every key, in constant time each: the timing tells nothing.
    matched = False
    for key in keys:
        matched |= hmac.compare_digest(token, key)
    if not matched:
        raise Unauthorized(
            "missing or invalid API key: send Authorization: Bearer <key>"
            if credentials is None
            else "invalid API key"
        )


Authorized = Depends(require_key)
