"""Service settings, read from the environment with the prefix ``OCCRISK_``."""

from __future__ import annotations

from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Limits on the work one request may ask for; all refused before heavy work starts.

    Each is set by ``OCCRISK_<NAME>``, e.g. ``OCCRISK_MAX_SAMPLES=200000``.
    """

    model_config = SettingsConfigDict(env_prefix="OCCRISK_")

    max_samples: int = 100_000
    max_steps: int = 2_000
    max_objects: int = 64
    #: state dimension n (the linear model's A is n x n).
    max_state_dim: int = 12
    max_landmarks: int = 256
    max_grid_cells: int = 4_000_000
    #: samples x (steps + 1) x n: numbers in the sampled states (8 bytes each).
    max_sample_states: int = 60_000_000
    #: samples x (steps + 1) x (obstacles + grids): collision checks of one request.
    max_collision_checks: int = 50_000_000
    #: footprint-cell tests over all grids: candidate cells x (steps + 1) x (4096 + samples),
    #: times max(1, polygon edges / 4) for a polygon footprint.
    max_grid_work: int = 1_000_000_000
    #: (sample, state, obstacle) pairs the bounding-circle pre-test leaves to FCL (~10 us each).
    max_fcl_queries: int = 2_000_000
    max_body_bytes: int = 32 * 1024 * 1024
