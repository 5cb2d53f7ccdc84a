"""Engine reports -> wire response models."""

from __future__ import annotations

import numpy as np

from occrisk import wire

from ..engine import risk


def _list(a: np.ndarray | None) -> list | None:
    return None if a is None else np.asarray(a, dtype=float).tolist()


def _belief(report: risk.PropagationReport | risk.RiskReport) -> wire.BeliefOut:
    b = report.belief
    mc = getattr(report, "monte_carlo", None)
    return wire.BeliefOut(
        mean=b.mean.tolist(),
        cov=b.cov.tolist(),
        method="exact" if b.exact else "linearized",
        monte_carlo=None
        if mc is None
        else wire.Moments(mean=mc.mean.tolist(), cov=mc.cov.tolist()),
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
        monte_carlo=_list(s.monte_carlo),
        monte_carlo_ci95=_list(s.monte_carlo_ci95),
    )


def propagate_response(report: risk.PropagationReport) -> wire.PropagateResponse:
    return wire.PropagateResponse(
        times=report.times.tolist(), belief=_belief(report), measurements=_measurements(report)
    )


def risk_response(report: risk.RiskReport) -> wire.RiskResponse:
    t = report.trajectory
    mc = report.monte_carlo
    return wire.RiskResponse(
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
        trajectory=wire.TrajectoryRisk(
            p_collision=wire.TrajectoryPCollision(
                upper_bound=t.upper_bound,
                upper_bound_method=t.upper_bound_method,
                lower_bound=t.lower_bound,
                lower_bound_method=t.lower_bound_method,
                monte_carlo=t.monte_carlo,
                monte_carlo_ci95=None if t.monte_carlo_ci95 is None else list(t.monte_carlo_ci95),
            )
        ),
        monte_carlo=None
        if mc is None
        else wire.MonteCarloOut(samples=mc.samples, seed=mc.seed, fcl_queries=mc.fcl_queries),
    )
