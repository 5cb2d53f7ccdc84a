"""Responses as numpy arrays: read-only views of the wire models.

Each wrapper is built from a wire model, exposes every series as a read-only
``numpy.ndarray`` of ``float64`` and keeps the wire model as ``raw``. Shapes use
T = number of controls, so there are T + 1 states t = 0..T, and n = state size.

>>> result = client.risk(request)                         # doctest: +SKIP
>>> result.belief.mean.shape, result.belief.cov.shape      # doctest: +SKIP
((21, 3), (21, 3, 3))
>>> result.obstacle("o1").p_collision.analytic.max()       # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import wire

__all__ = [
    "BatchResult",
    "Belief",
    "CandidateResult",
    "CollisionSeries",
    "GaussianSeries",
    "GridResult",
    "Health",
    "Measurement",
    "ObstacleResult",
    "Peak",
    "PropagateResult",
    "RiskResult",
    "SampledTrajectory",
    "TrajectoryCollision",
    "TrajectoryResult",
]

FloatArray = NDArray[np.float64]


def _array(values: Any) -> FloatArray:
    out = np.array(values, dtype=np.float64)
    out.flags.writeable = False
    return out


def _optional(values: Any | None) -> FloatArray | None:
    return None if values is None else _array(values)


def _lookup(kind: str, key: str, items: Sequence[Any]) -> Any:
    for item in items:
        if item.id == key:
            return item
    raise KeyError(f"no {kind} {key!r}; the {kind}s are {[item.id for item in items]}")


@dataclass(frozen=True, eq=False)
class GaussianSeries:
    """A Gaussian at every state: ``mean`` (T+1, k) and ``cov`` (T+1, k, k)."""

    mean: FloatArray
    cov: FloatArray

    @property
    def std(self) -> FloatArray:
        """Standard deviations, the square roots of the covariance diagonals (T+1, k)."""
        return np.sqrt(np.clip(np.diagonal(self.cov, axis1=-2, axis2=-1), 0.0, None))

    @classmethod
    def from_wire(cls, raw: wire.Moments | wire.Relative) -> GaussianSeries:
        return cls(_array(raw.mean), _array(raw.cov))


@dataclass(frozen=True, eq=False)
class Belief(GaussianSeries):
    """The analytic belief N(mean, cov) over the state at t = 0..T.

    Attributes
    ----------
    mean : ndarray (T+1, n)
    cov : ndarray (T+1, n, n)
    method : {"exact", "linearized"}
        Exact for linear models, first order (EKF prediction) otherwise.
    monte_carlo : GaussianSeries or None
        Sample mean and covariance of the Monte Carlo states, when sampled.
    raw : wire.BeliefOut
    """

    method: str
    monte_carlo: GaussianSeries | None
    raw: wire.BeliefOut = field(repr=False)

    @classmethod
    def from_wire(cls, raw: wire.BeliefOut) -> Belief:  # type: ignore[override]
        return cls(
            _array(raw.mean),
            _array(raw.cov),
            raw.method,
            None if raw.monte_carlo is None else GaussianSeries.from_wire(raw.monte_carlo),
            raw,
        )


@dataclass(frozen=True, eq=False)
class Estimate:
    """One estimator's answer beside plain sampling.

    Attributes
    ----------
    name : {"conditional_qmc", "importance", "plain"}
    value : ndarray (T+1,) per state, or a 0-d array for the trajectory
    ci95 : ndarray (T+1, 2) or (2,)
        95% interval (low, high).
    samples : int
        Robot trajectories used.
    method : str
        How it was obtained and what the interval assumes.
    effective_samples : float or None
        Importance sampling's effective sample size.
    """

    name: str
    value: FloatArray
    ci95: FloatArray
    samples: int
    method: str
    effective_samples: float | None

    @classmethod
    def from_wire(cls, raw: wire.StateEstimate | wire.TrajectoryEstimate) -> Estimate:
        return cls(
            raw.name,
            _array(raw.value),
            _array(raw.ci95),
            raw.samples,
            raw.method,
            raw.effective_samples,
        )


def _estimate(estimates: Sequence[Estimate], name: str) -> Estimate:
    for e in estimates:
        if e.name == name:
            return e
    known = [e.name for e in estimates]
    raise KeyError(
        f"no {name!r} estimate; this result has {known} (ask with monte_carlo.estimators)"
    )


@dataclass(frozen=True, eq=False)
class CollisionSeries:
    """Per-state collision probabilities of one obstacle or grid, t = 0..T.

    Attributes
    ----------
    analytic : ndarray (T+1,)
        For the Gaussian belief; ``analytic_kind`` says what it is.
    analytic_kind : {"exact", "upper_bound", "estimate"}
    analytic_method : str
    analytic_lower_bound : ndarray (T+1,) or None
        Lower bound where ``analytic`` is an upper bound.
    monte_carlo : ndarray (T+1,) or None
        Fraction of sampled trajectories in collision at each state.
    monte_carlo_ci95 : ndarray (T+1, 2) or None
        Wilson 95% interval (low, high) of each.
    analytic_upper_bound : ndarray (T+1,) or None
        A true upper bound where ``analytic`` is an estimate (grids).
    analytic_ci95 : ndarray (T+1, 2) or None
        The 95% interval of an analytic estimate (grids).
    estimates : tuple of Estimate
        The estimators besides plain sampling (``monte_carlo.estimators``).
    raw : wire.PCollision
    """

    analytic: FloatArray
    analytic_kind: str
    analytic_method: str
    analytic_lower_bound: FloatArray | None
    monte_carlo: FloatArray | None
    monte_carlo_ci95: FloatArray | None
    analytic_upper_bound: FloatArray | None
    analytic_ci95: FloatArray | None
    estimates: tuple[Estimate, ...]
    raw: wire.PCollision = field(repr=False)

    def estimate(self, name: str) -> Estimate:
        """The estimate of estimator ``name`` (KeyError naming those present)."""
        return _estimate(self.estimates, name)

    @classmethod
    def from_wire(cls, raw: wire.PCollision) -> CollisionSeries:
        return cls(
            _array(raw.analytic),
            raw.analytic_kind,
            raw.analytic_method,
            _optional(raw.analytic_lower_bound),
            _optional(raw.monte_carlo),
            None if raw.monte_carlo_ci95 is None else _array(raw.monte_carlo_ci95).reshape(-1, 2),
            _optional(raw.analytic_upper_bound),
            None if raw.analytic_ci95 is None else _array(raw.analytic_ci95).reshape(-1, 2),
            tuple(Estimate.from_wire(e) for e in raw.estimates),
            raw,
        )


@dataclass(frozen=True, eq=False)
class ObstacleResult:
    """One obstacle: ``relative`` position r = p_robot - c (mean (T+1, 2), cov
    (T+1, 2, 2)) and ``p_collision``; ``raw`` is the wire.ObstacleRisk."""

    id: str
    relative: GaussianSeries
    p_collision: CollisionSeries
    raw: wire.ObstacleRisk = field(repr=False)

    @classmethod
    def from_wire(cls, raw: wire.ObstacleRisk) -> ObstacleResult:
        return cls(
            raw.id,
            GaussianSeries.from_wire(raw.relative),
            CollisionSeries.from_wire(raw.p_collision),
            raw,
        )


@dataclass(frozen=True, eq=False)
class GridResult:
    """One occupancy grid: ``p_collision``; ``raw`` is the wire.GridRisk."""

    id: str
    p_collision: CollisionSeries
    raw: wire.GridRisk = field(repr=False)

    @classmethod
    def from_wire(cls, raw: wire.GridRisk) -> GridResult:
        return cls(raw.id, CollisionSeries.from_wire(raw.p_collision), raw)


@dataclass(frozen=True, eq=False)
class Measurement(GaussianSeries):
    """Predicted (range, bearing) of ``landmark`` (its index in the sensor's list) by
    ``sensor``: ``mean`` (T+1, 2), innovation covariance ``cov`` (T+1, 2, 2)."""

    sensor: str
    landmark: int
    raw: wire.MeasurementOut = field(repr=False)

    @classmethod
    def from_wire(cls, raw: wire.MeasurementOut) -> Measurement:  # type: ignore[override]
        return cls(_array(raw.mean), _array(raw.cov), raw.sensor, raw.landmark, raw)


@dataclass(frozen=True, eq=False)
class TrajectoryCollision:
    """Probability that the trajectory collides at any state with anything.

    Attributes
    ----------
    upper_bound : float
        Union bound over states and objects, for the Gaussian belief.
    upper_bound_method : str
    lower_bound : float or None
        Largest single exact per-step probability or per-step lower bound.
    lower_bound_method : str
    monte_carlo : float or None
        Fraction of sampled trajectories that collide anywhere: the estimate of record.
    monte_carlo_ci95 : tuple of float or None
        Its Wilson 95% interval (low, high).
    monte_carlo_upper_bound : float or None
        Its one-sided exact (Clopper-Pearson) 95% upper confidence bound.
    decision : wire.Decision
        The number decisions use (``value``, ``source``, ``method``).
    estimates : tuple of Estimate
        The estimators besides plain sampling (``monte_carlo.estimators``).
    raw : wire.TrajectoryPCollision
    """

    upper_bound: float
    upper_bound_method: str
    lower_bound: float | None
    lower_bound_method: str
    monte_carlo: float | None
    monte_carlo_ci95: tuple[float, float] | None
    monte_carlo_upper_bound: float | None
    decision: wire.Decision
    estimates: tuple[Estimate, ...]
    raw: wire.TrajectoryPCollision = field(repr=False)

    def estimate(self, name: str) -> Estimate:
        """The estimate of estimator ``name`` (KeyError naming those present)."""
        return _estimate(self.estimates, name)

    def decision_bound(self) -> tuple[float, str]:
        """The number to hold against a risk budget, and its field name.

        The service's decision: with sampling, the one-sided exact (Clopper-Pearson)
        95% upper bound of the Monte Carlo estimate, or the analytic ``upper_bound``
        when that is a true bound (linear model, no grid estimates) and lower; without,
        the analytic ``upper_bound`` (then only a bound for the Gaussian belief unless
        the model is linear and no grid enters).

        Returns
        -------
        value : float
        source : {"monte_carlo_upper_bound", "upper_bound"}
        """
        return self.decision.value, self.decision.source

    def is_safe(self, threshold: float) -> bool:
        """Whether :meth:`decision_bound` is below ``threshold``."""
        value, _ = self.decision_bound()
        return value < threshold

    @classmethod
    def from_wire(cls, raw: wire.TrajectoryPCollision) -> TrajectoryCollision:
        ci = raw.monte_carlo_ci95
        return cls(
            raw.upper_bound,
            raw.upper_bound_method,
            raw.lower_bound,
            raw.lower_bound_method,
            raw.monte_carlo,
            None if ci is None else (float(ci[0]), float(ci[1])),
            raw.monte_carlo_upper_bound,
            raw.decision,
            tuple(Estimate.from_wire(e) for e in raw.estimates),
            raw,
        )


@dataclass(frozen=True, eq=False)
class TrajectoryResult:
    """The whole trajectory: ``p_collision``; ``raw`` is the wire.TrajectoryRisk."""

    p_collision: TrajectoryCollision
    raw: wire.TrajectoryRisk = field(repr=False)


@dataclass(frozen=True, eq=False)
class SampledTrajectory:
    """One sampled trajectory: its true ``states`` (T+1, n) and where it first collided
    (``state``, ``time``, ``object``), or None."""

    states: FloatArray
    first_collision: wire.FirstCollision | None


@dataclass(frozen=True, eq=False)
class PropagateResult:
    """Answer of ``propagate``: ``times`` (T+1,) in s, ``belief`` and ``measurements``.

    ``raw`` is the wire.PropagateResponse (``raw.model_dump_json()`` gives the JSON).
    """

    times: FloatArray
    belief: Belief
    measurements: tuple[Measurement, ...]
    raw: wire.PropagateResponse = field(repr=False)

    @classmethod
    def from_wire(cls, raw: wire.PropagateResponse) -> PropagateResult:
        return cls(
            _array(raw.times),
            Belief.from_wire(raw.belief),
            tuple(Measurement.from_wire(m) for m in raw.measurements),
            raw,
        )

    @property
    def warnings(self) -> tuple[wire.ScenarioWarning, ...]:
        """What looks wrong with the scenario (``code``, ``msg``, ``loc``); empty if nothing."""
        return tuple(self.raw.warnings)

    def measurement(self, sensor: str, landmark: int = 0) -> Measurement:
        """The predicted measurement of ``landmark`` (index) by ``sensor``.

        Raises
        ------
        KeyError
            Naming the (sensor, landmark) pairs there are.
        """
        for m in self.measurements:
            if (m.sensor, m.landmark) == (sensor, landmark):
                return m
        known = [(m.sensor, m.landmark) for m in self.measurements]
        raise KeyError(f"no measurement {(sensor, landmark)!r}; there are {known}")


@dataclass(frozen=True, eq=False)
class RiskResult(PropagateResult):
    """Answer of ``risk``: everything in :class:`PropagateResult` and the collision risk.

    Attributes
    ----------
    times : ndarray (T+1,)
    belief : Belief
    measurements : tuple of Measurement
    obstacles : tuple of ObstacleResult
        In request order; look one up with :meth:`obstacle`.
    grids : tuple of GridResult
        In request order; look one up with :meth:`grid`.
    trajectory : TrajectoryResult
        ``trajectory.p_collision.monte_carlo`` etc.
    monte_carlo : wire.MonteCarloOut or None
        ``samples``, ``seed`` (the one drawn if none was given) and ``fcl_queries``.
    raw : wire.RiskResponse
    """

    obstacles: tuple[ObstacleResult, ...]
    grids: tuple[GridResult, ...]
    trajectory: TrajectoryResult
    monte_carlo: wire.MonteCarloOut | None
    raw: wire.RiskResponse = field(repr=False)

    @classmethod
    def from_wire(cls, raw: wire.RiskResponse) -> RiskResult:  # type: ignore[override]
        return cls(
            _array(raw.times),
            Belief.from_wire(raw.belief),
            tuple(Measurement.from_wire(m) for m in raw.measurements),
            obstacles=tuple(ObstacleResult.from_wire(o) for o in raw.obstacles),
            grids=tuple(GridResult.from_wire(g) for g in raw.grids),
            trajectory=TrajectoryResult(
                TrajectoryCollision.from_wire(raw.trajectory.p_collision), raw.trajectory
            ),
            monte_carlo=raw.monte_carlo,
            raw=raw,
        )

    @property
    def sampled_trajectories(self) -> tuple[SampledTrajectory, ...]:
        """The first ``monte_carlo.return_samples`` sampled trajectories; empty if none
        were asked for."""
        mc = self.monte_carlo
        if mc is None or mc.trajectories is None:
            return ()
        return tuple(
            SampledTrajectory(_array(t.states), t.first_collision) for t in mc.trajectories
        )

    def obstacle(self, id: str) -> ObstacleResult:
        """The obstacle with this ``id``.

        Raises
        ------
        KeyError
            Naming the obstacle ids there are.
        """
        result: ObstacleResult = _lookup("obstacle", id, self.obstacles)
        return result

    def grid(self, id: str) -> GridResult:
        """The grid with this ``id``.

        Raises
        ------
        KeyError
            Naming the grid ids there are.
        """
        result: GridResult = _lookup("grid", id, self.grids)
        return result

    def is_safe(self, threshold: float) -> bool:
        """Whether :meth:`TrajectoryCollision.decision_bound` is below ``threshold``."""
        return self.trajectory.p_collision.is_safe(threshold)

    def __repr__(self) -> str:
        p = self.trajectory.p_collision
        mc = "" if p.monte_carlo is None else f", monte_carlo={p.monte_carlo:.4g}"
        return (
            f"RiskResult(steps={self.times.size - 1}, obstacles={[o.id for o in self.obstacles]}, "
            f"grids={[g.id for g in self.grids]}, upper_bound={p.upper_bound:.4g}{mc})"
        )


@dataclass(frozen=True, eq=False)
class Peak:
    """The largest per-state collision probability of one obstacle or grid.

    Attributes
    ----------
    id : str
    object : {"obstacle", "grid"}
    analytic, analytic_kind, analytic_time
        The largest analytic value, its kind and the time (s) of its state.
    monte_carlo, monte_carlo_ci95, monte_carlo_time
        The largest Monte Carlo fraction, its Wilson 95% interval and time; None
        without sampling.
    """

    id: str
    object: str
    analytic: float
    analytic_kind: str
    analytic_time: float
    monte_carlo: float | None
    monte_carlo_ci95: tuple[float, float] | None
    monte_carlo_time: float | None

    @classmethod
    def from_wire(cls, raw: wire.ObjectPeak) -> Peak:
        p = raw.peak
        ci = p.monte_carlo_ci95
        return cls(
            raw.id,
            raw.object,
            p.analytic,
            p.analytic_kind,
            p.analytic_time,
            p.monte_carlo,
            None if ci is None else (float(ci[0]), float(ci[1])),
            p.monte_carlo_time,
        )


@dataclass(frozen=True, eq=False)
class CandidateResult:
    """One candidate of a batch.

    Attributes
    ----------
    id : str
    trajectory : TrajectoryResult
    peaks : tuple of Peak
        Each obstacle's and grid's, in request order; look one up with :meth:`peak`.
    risk : RiskResult or None
        The whole answer (``detail: "full"``), as :meth:`RiskClient.risk` gives it.
    monte_carlo : wire.MonteCarloOut or None
    raw : wire.CandidateRisk or wire.CandidateSummary
    """

    id: str
    trajectory: TrajectoryResult
    peaks: tuple[Peak, ...]
    risk: RiskResult | None
    monte_carlo: wire.MonteCarloOut | None
    raw: wire.CandidateRisk | wire.CandidateSummary = field(repr=False)

    @classmethod
    def from_wire(cls, raw: wire.CandidateRisk | wire.CandidateSummary) -> CandidateResult:
        full = RiskResult.from_wire(raw) if isinstance(raw, wire.CandidateRisk) else None
        return cls(
            raw.id,
            TrajectoryResult(
                TrajectoryCollision.from_wire(raw.trajectory.p_collision), raw.trajectory
            ),
            tuple(Peak.from_wire(p) for p in raw.peaks),
            full,
            raw.monte_carlo,
            raw,
        )

    @property
    def warnings(self) -> tuple[wire.ScenarioWarning, ...]:
        """What looks wrong with this candidate's scenario; empty if nothing."""
        return tuple(self.raw.warnings)

    def peak(self, id: str) -> Peak:
        """The peak of the obstacle or grid with this ``id`` (KeyError naming the ids)."""
        result: Peak = _lookup("object", id, self.peaks)
        return result

    def is_safe(self, threshold: float) -> bool:
        """Whether :meth:`TrajectoryCollision.decision_bound` is below ``threshold``."""
        return self.trajectory.p_collision.is_safe(threshold)


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Answer of ``risk_batch``: one :class:`CandidateResult` per candidate, in request
    order; ``raw`` is the wire.BatchResponse."""

    results: tuple[CandidateResult, ...]
    raw: wire.BatchResponse = field(repr=False)

    @classmethod
    def from_wire(cls, raw: wire.BatchResponse) -> BatchResult:
        return cls(tuple(CandidateResult.from_wire(r) for r in raw.results), raw)

    def candidate(self, id: str) -> CandidateResult:
        """The candidate with this ``id`` (KeyError naming the ids there are)."""
        result: CandidateResult = _lookup("candidate", id, self.results)
        return result

    def __len__(self) -> int:
        return len(self.results)

    def __iter__(self) -> Iterator[CandidateResult]:
        return iter(self.results)


@dataclass(frozen=True)
class Health:
    """Answer of ``health``: ``status`` (``"ok"``) and the service ``version``."""

    status: str
    version: str
