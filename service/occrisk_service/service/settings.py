"""Service settings, read from the environment with the prefix ``OCCRISK_``."""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


def _cores() -> int:
    return os.cpu_count() or 1


class Settings(BaseSettings):
    """Limits on the work one request may ask for, all checked before any heavy work,
    and the world cache's size.

    Each is set by ``OCCRISK_<NAME>``, e.g. ``OCCRISK_MAX_SAMPLES=200000``.
    """

    model_config = SettingsConfigDict(env_prefix="OCCRISK_")

    max_samples: int = 100_000
    #: sampled trajectories returned by ``monte_carlo.return_samples`` (for plots).
    max_return_samples: int = 200
    max_steps: int = 2_000
    max_objects: int = 64
    #: candidates of one /v1/risk/batch request.
    max_candidates: int = 256
    #: state dimension n (the linear model's A is n x n).
    max_state_dim: int = 12
    max_landmarks: int = 256
    max_grid_cells: int = 16_000_000
    #: estimated single-core seconds of one request by the cost model (engine/cost.py),
    #: summed over a batch's candidates; the 413 names the dominant term.
    max_work_seconds: float = 10.0
    #: numbers in one response (a batch's summed); bounds its serialisation memory.
    max_response_numbers: int = 5_000_000
    max_body_bytes: int = 64 * 1024 * 1024
    #: bytes of preprocessed worlds kept for /v1/worlds refs (least recently used go first).
    world_cache_bytes: int = 512 * 1024 * 1024

    # -- operations ----------------------------------------------------------------
    #: API keys, comma-separated; when set (here or in api_keys_file), every /v1 route
    #: needs ``Authorization: Bearer <key>``.
    api_keys: str = ""
    #: a file with one API key per line (blank lines and # comments ignored).
    api_keys_file: Path | None = None
    #: origins allowed by CORS, comma-separated (none by default: CORS closed).
    cors_origins: str = ""
    #: requests computing at once; more wait in the queue.
    max_concurrent: int = Field(default_factory=_cores, ge=1)
    #: requests waiting for a computing slot; beyond, 503 with Retry-After at once.
    max_queue: int = Field(default_factory=_cores, ge=0)
    #: seconds a request may compute (the engine checks between chunks); then 503.
    deadline_s: float = Field(default=30.0, gt=0)
    #: seconds for the whole request body to arrive; then 408 and the connection closes.
    body_timeout_s: float = Field(default=30.0, gt=0)

    def keys(self) -> frozenset[str]:
        """The accepted API keys (empty: no authentication)."""
        keys = {k.strip() for k in self.api_keys.split(",")}
        if self.api_keys_file is not None:
            for line in self.api_keys_file.read_text().splitlines():
                if line.strip() and not line.lstrip().startswith("#"):
                    keys.add(line.strip())
        return frozenset(k for k in keys if k)
