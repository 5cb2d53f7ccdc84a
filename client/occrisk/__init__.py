"""occrisk: wire models and Python client of the occrisk collision-risk service.

>>> from occrisk import RiskClient
>>> with RiskClient() as client:                   # doctest: +SKIP
...     result = client.risk(request)
...     result.trajectory.p_collision.monte_carlo

``occrisk.wire`` holds the request and response models (the one definition of the
format, shared with the service); ``occrisk.errors`` the exception tree.
"""

__version__ = "0.1.0"

from . import errors, wire
from ._base import DEFAULT_URL, Retry
from .client import AsyncRiskClient, RiskClient
from .errors import (
    InvalidRequestError,
    OccriskConnectionError,
    OccriskError,
    OccriskTimeoutError,
    RequestTooLargeError,
    ServerError,
    StatusError,
    TransportError,
    UnexpectedResponseError,
    WorldNotFoundError,
)
from .local import LocalRiskClient
from .results import (
    BatchResult,
    Belief,
    CandidateResult,
    CollisionSeries,
    Estimate,
    GaussianSeries,
    GridResult,
    Health,
    Measurement,
    ObstacleResult,
    Peak,
    PropagateResult,
    RiskResult,
    TrajectoryCollision,
    TrajectoryResult,
)

__all__ = [
    "DEFAULT_URL",
    "AsyncRiskClient",
    "BatchResult",
    "Belief",
    "CandidateResult",
    "CollisionSeries",
    "Estimate",
    "GaussianSeries",
    "GridResult",
    "Health",
    "InvalidRequestError",
    "LocalRiskClient",
    "Measurement",
    "ObstacleResult",
    "OccriskConnectionError",
    "OccriskError",
    "OccriskTimeoutError",
    "Peak",
    "PropagateResult",
    "RequestTooLargeError",
    "Retry",
    "RiskClient",
    "RiskResult",
    "ServerError",
    "StatusError",
    "TrajectoryCollision",
    "TrajectoryResult",
    "TransportError",
    "UnexpectedResponseError",
    "WorldNotFoundError",
    "errors",
    "wire",
]
