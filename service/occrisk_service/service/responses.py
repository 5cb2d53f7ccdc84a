"""Engine reports -> wire response models."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from occrisk import wire

from ..engine import risk
from ..engine.estimates import Estimate


def _list(a: np.ndarray | None) -> list | None:
    return None if a is None else np.asarray(a, dtype=float).tolist()


def _belief(report: risk.PropagationReport | risk.RiskReport) -> wire.BeliefOut:
    b = report.belief
    mc = getattr(report, "monte_carlo", None)
    closed = report.closed_loop
    return wire.BeliefOut(
        mean=b.mean.tolist(),
        cov=b.cov.tolist(),
        method="exact" if b.exact else "linearized",
        monte_carlo=None
        if mc is None or mc.mean is None or mc.cov is None
        else wire.Moments(mean=mc.mean.tolist(), cov=mc.cov.tolist()),
        estimator_cov=None if closed is None else closed.estimator_cov.tolist(),
        feedback_spectral_radius=None if closed is None else closed.spectral_radius.tolist(),
    )


def _measurements(report: risk.PropagationReport | risk.RiskReport) -> list[wire.MeasurementOut]:
    return [
        wire.MeasurementOut(
            sensor=m.sensor, landmark=m.landmark, mean=m.mean.tolist(), cov=m.cov.tolist()
        )
        for m in report.measurements
    ]


def _p_collision(s: risk.CollisionSeries) -> wire.PCollision:
    return wire.PCollision(
        analytic=s.analytic.tolist(),
        analytic_method=s.analytic_method,
        analytic_kind=s.analytic_kind,
        analytic_lower_bound=_list(s.analytic_lower_bound),
        analytic_upper_bound=_list(s.analytic_upper_bound),
        analytic_ci95=_list(s.analytic_ci95),
        analytic_bound_method=s.analytic_bound_method,
        monte_carlo=_list(s.monte_carlo),
        monte_carlo_ci95=_list(s.monte_carlo_ci95),
        estimates=[wire.StateEstimate(**_estimate_fields(e)) for e in s.estimates],
    )


def _estimate_fields(e: Estimate) -> dict[str, Any]:
    """An estimator's answer as wire fields: per state (value (T+1,) and ci95 (T+1, 2)
    become lists) or for the trajectory (a 0-d value a float, ci95 a pair)."""
    return dict(
        name=e.name,
        value=np.asarray(e.value, dtype=float).tolist(),
        ci95=np.asarray(e.ci95, dtype=float).tolist(),
        samples=e.samples,
        method=e.method,
        effective_samples=e.effective_samples,
    )


def propagate_response(
    report: risk.PropagationReport, warnings: Sequence[wire.ScenarioWarning] = ()
) -> wire.PropagateResponse:
    return wire.PropagateResponse(
        times=report.times.tolist(),
        belief=_belief(report),
        measurements=_measurements(report),
        warnings=list(warnings),
    )


def _monte_carlo(report: risk.RiskReport) -> wire.MonteCarloOut | None:
    mc = report.monte_carlo
    if mc is None:
        return None
    trajectories = None
    if mc.trajectories is not None:
        trajectories = [
            wire.SampledTrajectory(
                states=states.tolist(),
                first_collision=None
                if hit is None
                else wire.FirstCollision(
                    state=hit[0], time=float(report.times[hit[0]]), object=hit[1]
                ),
            )
            for states, hit in zip(mc.trajectories, mc.first_collisions, strict=True)
        ]
    return wire.MonteCarloOut(
        samples=mc.samples, seed=mc.seed, fcl_queries=mc.fcl_queries, trajectories=trajectories
    )


def risk_fields(
    report: risk.RiskReport, warnings: Sequence[wire.ScenarioWarning] = ()
) -> dict[str, Any]:
    """The fields of a /v1/risk response (also those of a full batch result)."""
    t = report.trajectory
    return dict(
        times=report.times.tolist(),
        belief=_belief(report),
        measurements=_measurements(report),
        obstacles=[
            wire.ObstacleRisk(
                id=o.id,
                relative=wire.Relative(mean=o.relative_mean.tolist(), cov=o.relative_cov.tolist()),
                p_collision=_p_collision(o.p_collision),
            )
            for o in report.obstacles
        ],
        grids=[
            wire.GridRisk(id=g.id, p_collision=_p_collision(g.p_collision)) for g in report.grids
        ],
        trajectory=_trajectory(t),
        monte_carlo=_monte_carlo(report),
        warnings=list(warnings),
    )


def _trajectory(t: risk.TrajectoryRisk) -> wire.TrajectoryRisk:
    return wire.TrajectoryRisk(
        p_collision=wire.TrajectoryPCollision(
            upper_bound=t.upper_bound,
            upper_bound_method=t.upper_bound_method,
            lower_bound=t.lower_bound,
            lower_bound_method=t.lower_bound_method,
            monte_carlo=t.monte_carlo,
            monte_carlo_ci95=None if t.monte_carlo_ci95 is None else list(t.monte_carlo_ci95),
            monte_carlo_upper_bound=t.monte_carlo_upper_bound,
            decision=wire.Decision(
                value=t.decision.value,
                source=t.decision.source,
                method=t.decision.method,
            ),
            estimates=[wire.TrajectoryEstimate(**_estimate_fields(e)) for e in t.estimates],
        )
    )


def risk_response(
    report: risk.RiskReport, warnings: Sequence[wire.ScenarioWarning] = ()
) -> wire.RiskResponse:
    return wire.RiskResponse(**risk_fields(report, warnings))


def _peak(times: np.ndarray, s: risk.CollisionSeries) -> wire.Peak:
    """Each method's largest per-state value, at the first state that attains it."""
    a = int(np.argmax(s.analytic))
    peak = wire.Peak(
        analytic=float(s.analytic[a]),
        analytic_kind=s.analytic_kind,
        analytic_time=float(times[a]),
    )
    if s.monte_carlo is not None and s.monte_carlo_ci95 is not None:
        k = int(np.argmax(s.monte_carlo))
        peak.monte_carlo = float(s.monte_carlo[k])
        peak.monte_carlo_ci95 = s.monte_carlo_ci95[k].tolist()
        peak.monte_carlo_time = float(times[k])
    return peak


def peaks(report: risk.RiskReport) -> list[wire.ObjectPeak]:
    """Each obstacle's and grid's peak per-state collision probability, in request order."""
    out = [
        wire.ObjectPeak(id=o.id, object="obstacle", peak=_peak(report.times, o.p_collision))
        for o in report.obstacles
    ]
    out += [
        wire.ObjectPeak(id=g.id, object="grid", peak=_peak(report.times, g.p_collision))
        for g in report.grids
    ]
    return out


def candidate_result(
    candidate_id: str,
    report: risk.RiskReport,
    detail: str,
    warnings: Sequence[wire.ScenarioWarning] = (),
) -> wire.CandidateRisk | wire.CandidateSummary:
    """A batch result: the whole response (``full``) or the summary."""
    if detail == "full":
        return wire.CandidateRisk(
            id=candidate_id, peaks=peaks(report), **risk_fields(report, warnings)
        )
    return wire.CandidateSummary(
        id=candidate_id,
        trajectory=_trajectory(report.trajectory),
        peaks=peaks(report),
        monte_carlo=_monte_carlo(report),
        warnings=list(warnings),
    )
