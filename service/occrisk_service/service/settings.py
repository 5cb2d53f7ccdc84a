"""Service settings, read from the environment with the prefix ``OCCRISK_``."""

from __future__ import annotations

from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Limits on the work one request may ask for, all checked before any heavy work,
    and the world cache's size.

    Each is set by ``OCCRISK_<NAME>``, e.g. ``OCCRISK_MAX_SAMPLES=200000``.
    """

    model_config = SettingsConfigDict(env_prefix="OCCRISK_")

    max_samples: int = 100_000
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
