"""Warnings that catch a wrong scenario: the numbers are right for the request as sent,
but the request is probably not what its author meant.

Every check reads the engine's report (and the converted request); none changes a number.

==========================  =========================================================
code                        when
==========================  =========================================================
``start_in_collision``      an object's probability at t = 0 exceeds 0.5
``implausible_variance``    a heading standard deviation above pi, or a position
                            standard deviation above the scenario's extent (initial
                            belief, per-step process noise, an obstacle's centre)
``unknown_cells_dominate``  at a grid's peak state, more than half of its probability
                            comes from unknown (ROS -1) cells
``monte_carlo_inconclusive`` the Monte Carlo estimate is below the threshold but its
                            one-sided 95% upper bound is not (with the samples needed)
``analytic_disagrees``      an analytic value lies outside the Monte Carlo's 4-sigma
                            Wilson interval widened by the analytic's own error
``feedback_unstable``,      the closed loop's findings (engine/feedback.py): a gain
``feedback_without_...``    that amplifies deviations, feedback with nothing measured
==========================  =========================================================
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Mapping

import numpy as np

from occrisk import wire

from ..engine import grid as grid_mod
from ..engine import risk
from ..engine.feedback import ClosedLoopBelief
from ..engine.intervals import clopper_pearson_upper, wilson_interval
from ..engine.moving import centre_moments
from ..engine.shapes import bounding_radius

Loc = tuple[str | int, ...]

#: Above this, the robot already overlaps the object at t = 0.
START_PROBABILITY = 0.5
#: Wilson interval width (in standard deviations) for the agreement check: over ~10^3
#: (state, object) comparisons a false alarm stays near 6e-5 each.
AGREEMENT_Z = 4.0
#: Below this an analytic/Monte Carlo difference is not worth a warning.
AGREEMENT_FLOOR = 1e-3
#: Unknown cells "dominate" a grid's risk when the known cells alone give under this share.
UNKNOWN_SHARE = 0.5
#: The grid's analytic estimate below this is treated as zero for the unknown-cells check.
UNKNOWN_FLOOR = 1e-4


def _warning(code: str, msg: str, loc: Loc) -> wire.ScenarioWarning:
    return wire.ScenarioWarning(code=code, msg=msg, loc=list(loc))


def _object_loc(paths: Mapping[str, Loc], kind: str, k: int) -> Loc:
    return (*paths.get(kind, ("body", kind)), k)


# ----------------------------------------------------------------- variances


def _extent(robot: risk.Robot, world: risk.World, path: np.ndarray) -> float:
    """The scenario's size (m): the larger side of the box holding the mean path, the
    obstacles (a moving one along its mean track) and the grids, at least the robot's
    diameter."""
    low, high = _world_box(world, path.shape[0] - 1, robot.model.dt)
    low = np.minimum(low, path[:, :2].min(axis=0))
    high = np.maximum(high, path[:, :2].max(axis=0))
    return max(float(np.max(high - low)), 2.0 * bounding_radius(robot.shape))


#: The world's boxes by (world, steps, dt): the candidates of a batch share them.
_WORLD_BOXES: weakref.WeakKeyDictionary[risk.World, dict[tuple[int, float], tuple]] = (
    weakref.WeakKeyDictionary()
)


def _world_box(world: risk.World, steps: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Corners (low, high) of the box holding the obstacles (a moving one along its mean
    track over ``steps`` of ``dt``) and the grids; infinite when the world is empty."""
    known = _WORLD_BOXES.setdefault(world, {})
    if (steps, dt) in known:
        return known[steps, dt]
    points = [np.empty((0, 2))]
    for o in world.obstacles:
        r = bounding_radius(o.shape)
        track = centre_moments(o.mean, o.cov, o.motion, steps, dt)[0]
        points += [track - r, track + r]
    for g in world.grids:
        grid = g.grid
        w, h = grid.width * grid.resolution, grid.height * grid.resolution
        yaw = float(getattr(grid, "yaw", 0.0))
        c, s = math.cos(yaw), math.sin(yaw)
        corners = np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])
        points.append(grid.origin + corners @ np.array([[c, s], [-s, c]]))
    box = np.concatenate(points)
    found = (
        (box.min(axis=0), box.max(axis=0))
        if box.size
        else (np.full(2, np.inf), np.full(2, -np.inf))
    )
    known[steps, dt] = found
    return found


def _position_sd(cov: np.ndarray) -> float:
    """Largest standard deviation of the position block: sqrt of the 2 x 2 block's larger
    eigenvalue (a + d) / 2 + hypot((a - d) / 2, b), in closed form (called per candidate
    and object: an ``eigvalsh`` call took most of the warnings' time in a batch)."""
    a, b, d = float(cov[0, 0]), 0.5 * float(cov[0, 1] + cov[1, 0]), float(cov[1, 1])
    return math.sqrt(max(0.0, 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)))


def variance_warnings(
    robot: risk.Robot,
    world: risk.World,
    path: np.ndarray,
    paths: Mapping[str, Loc],
    noise_field: str = "process_noise",
) -> list[wire.ScenarioWarning]:
    """Variances no real robot or obstacle has: usually degrees given for radians, or a
    variance given for a standard deviation.

    Parameters
    ----------
    path : array (T+1, n)
        The mean states, for the scenario's extent.
    noise_field : str
        The robot field that gave the process noise: ``process_noise`` (per step) or
        ``process_noise_rate`` (per second; the per-step Q = rate x dt is judged).
    """
    robot_loc = paths.get("robot", ("body", "robot"))
    extent = _extent(robot, world, path)
    h = robot.model.heading_index
    unc = robot.uncertainty
    out = []
    for field, cov, what in (
        ("belief", unc.cov0, "the initial belief's"),
        (
            noise_field,
            unc.process_noise,
            "the per-step process noise's"
            + (" (process_noise_rate x dt)" if noise_field == "process_noise_rate" else ""),
        ),
    ):
        loc = (*robot_loc, field, "cov") if field == "belief" else (*robot_loc, field)
        if h is not None and cov[h, h] > math.pi**2:
            out.append(
                _warning(
                    "implausible_variance",
                    f"{what} heading standard deviation is {math.sqrt(cov[h, h]):.3g} rad, "
                    "more than pi: a variance in degrees squared given as radians squared?",
                    loc,
                )
            )
        sd = _position_sd(cov)
        if sd > extent:
            out.append(
                _warning(
                    "implausible_variance",
                    f"{what} position standard deviation is {sd:.3g} m, larger than the "
                    f"whole scenario ({extent:.3g} m): a standard deviation given as a "
                    "variance, or the wrong unit?",
                    loc,
                )
            )
    for k, o in enumerate(world.obstacles):
        sd = _position_sd(o.cov)
        if sd > extent:
            out.append(
                _warning(
                    "implausible_variance",
                    f"obstacle {o.id!r}'s centre standard deviation is {sd:.3g} m, larger "
                    f"than the whole scenario ({extent:.3g} m)",
                    (*_object_loc(paths, "obstacles", k), "cov"),
                )
            )
    return out


# ----------------------------------------------------------------- collisions


def _series(report: risk.RiskReport) -> list[tuple[str, int, str, risk.CollisionSeries]]:
    """(kind, index, id, series) of every object, obstacles then grids."""
    out: list[tuple[str, int, str, risk.CollisionSeries]] = [
        ("obstacles", k, o.id, o.p_collision) for k, o in enumerate(report.obstacles)
    ]
    out += [("grids", k, g.id, g.p_collision) for k, g in enumerate(report.grids)]
    return out


def _start_probability(s: risk.CollisionSeries) -> float | None:
    """The best available value of P(collision at t = 0): Monte Carlo, else an exact or
    estimated analytic value, else an analytic lower bound."""
    if s.monte_carlo is not None:
        return float(s.monte_carlo[0])
    if s.analytic_kind != "upper_bound":
        return float(s.analytic[0])
    if s.analytic_lower_bound is not None:
        return float(s.analytic_lower_bound[0])
    return None


def _start_warnings(
    report: risk.RiskReport, paths: Mapping[str, Loc]
) -> list[wire.ScenarioWarning]:
    out = []
    for kind, _, object_id, s in _series(report):
        p = _start_probability(s)
        if p is not None and p > START_PROBABILITY:
            noun = "obstacle" if kind == "obstacles" else "grid"
            out.append(
                _warning(
                    "start_in_collision",
                    f"the start pose already collides with {noun} {object_id!r} "
                    f"(probability {p:.3g} at t = 0): is the belief's mean or the "
                    f"{noun}'s position wrong?",
                    (*paths.get("robot", ("body", "robot")), "belief", "mean"),
                )
            )
    return out


def _agreement_warnings(
    report: risk.RiskReport, paths: Mapping[str, Loc]
) -> list[wire.ScenarioWarning]:
    mc = report.monte_carlo
    if mc is None:
        return []
    out = []
    sampled = [entry for entry in _series(report) if entry[3].monte_carlo is not None]
    if not sampled:
        return []
    # Every object's intervals in one call (they are elementwise).
    fractions = [entry[3].monte_carlo for entry in sampled]
    counts = np.rint(np.stack([f for f in fractions if f is not None]) * mc.samples)
    intervals = wilson_interval(counts.reshape(-1), mc.samples, AGREEMENT_Z)
    for (kind, k, object_id, s), (lo, hi) in zip(
        sampled, intervals.reshape(len(sampled), -1, 2).transpose(0, 2, 1), strict=True
    ):
        assert s.monte_carlo is not None
        # An estimate with true bounds (a grid) disagrees only outside them.
        top = s.analytic if s.analytic_upper_bound is None else s.analytic_upper_bound
        bottom = s.analytic if s.analytic_upper_bound is None else s.analytic_lower_bound
        assert bottom is not None
        below = top + AGREEMENT_FLOOR < lo
        above = (bottom - AGREEMENT_FLOOR > hi) & (s.analytic_kind != "upper_bound")
        bad = np.nonzero(below | above)[0]
        if bad.size == 0:
            continue
        t = int(bad[np.argmax(np.abs(s.analytic[bad] - s.monte_carlo[bad]))])
        cause = (
            "the linearized Gaussian belief no longer describes the sampled states"
            if not report.belief.exact
            else "the sampled states are not those of the Gaussian belief"
        )
        out.append(
            _warning(
                "analytic_disagrees",
                f"{'obstacle' if kind == 'obstacles' else 'grid'} {object_id!r}: the analytic "
                f"{s.analytic_kind} {s.analytic[t]:.3g} and the Monte Carlo "
                f"{s.monte_carlo[t]:.3g} ({AGREEMENT_Z:g}-sigma interval [{lo[t]:.3g}, "
                f"{hi[t]:.3g}]) disagree at t = {report.times[t]:g} s "
                f"({bad.size} states in all): {cause}; trust the Monte Carlo",
                _object_loc(paths, kind, k),
            )
        )
    return out


def samples_needed(p_hat: float, threshold: float, level: float) -> int | None:
    """Fewest samples (within 1%) whose one-sided ``level`` exact upper bound falls below
    ``threshold`` if the estimate stays at ``p_hat``; None when ``p_hat >= threshold``.

    The bound for m samples is the Clopper-Pearson quantile with k = p_hat m hits (a
    real k: the Beta quantile is then monotone in m).
    """
    if p_hat >= threshold:
        return None

    def settled(m: int) -> bool:
        return float(clopper_pearson_upper(p_hat * m, m, level)) < threshold

    hi = 1
    while not settled(hi):
        hi *= 2
        if hi > 10**15:
            return None
    lo = hi // 2
    while hi - lo > max(1, lo // 100):
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if settled(mid) else (mid, hi)
    return hi


def _inconclusive_warnings(
    report: risk.RiskReport, threshold: float, paths: Mapping[str, Loc]
) -> list[wire.ScenarioWarning]:
    t, mc = report.trajectory, report.monte_carlo
    if mc is None or t.monte_carlo is None or t.monte_carlo_upper_bound is None:
        return []
    if not t.monte_carlo < threshold <= t.monte_carlo_upper_bound:
        return []
    needed = samples_needed(t.monte_carlo, threshold, risk.DECISION_LEVEL)
    seen = "saw no collision" if t.monte_carlo == 0 else f"estimates {t.monte_carlo:.3g}"
    advice = (
        f"about {needed:,} samples would resolve it at this rate"
        if needed is not None
        else "more samples are needed"
    )
    return [
        _warning(
            "monte_carlo_inconclusive",
            f"the Monte Carlo {seen} in {mc.samples:,} trajectories, but its one-sided "
            f"{risk.DECISION_LEVEL:.0%} upper bound {t.monte_carlo_upper_bound:.3g} is above "
            f"the threshold {threshold:g}: {advice}",
            (*paths.get("monte_carlo", ("body", "monte_carlo")), "samples"),
        )
    ]


#: The crop around a pose belief for the unknown-cells check reaches this many standard
#: deviations (plus the footprint): every point of the Gaussian rule lies inside it.
CROP_SIGMAS = 8.0


def _window(
    grid: grid_mod.OccupancyGrid, mean: np.ndarray, reach: float
) -> tuple[tuple[slice, slice], np.ndarray]:
    """The cells of ``grid`` within ``reach`` (m) of the position ``mean``: their
    (rows, columns) slices and the world position of the window's corner."""
    h = grid.resolution
    c, s = math.cos(grid.yaw), math.sin(grid.yaw)
    dx, dy = mean[:2] - grid.origin
    local = np.array([c * dx + s * dy, -s * dx + c * dy])  # R(-yaw) (mean - origin)
    size = np.array([grid.width, grid.height])
    first = np.clip(np.floor((local - reach) / h).astype(int), 0, size - 1)
    last = np.maximum(np.clip(np.ceil((local + reach) / h).astype(int), 0, size), first + 1)
    (i0, j0), (i1, j1) = first, last
    corner = grid.origin + np.array([c * i0 * h - s * j0 * h, s * i0 * h + c * j0 * h])
    return (slice(j0, j1), slice(i0, i1)), corner


def _crop(
    grid: grid_mod.OccupancyGrid, cells: np.ndarray, window: tuple[tuple[slice, slice], np.ndarray]
) -> grid_mod.OccupancyGrid:
    """A grid of the window's ``cells`` (probabilities, the window's shape) in the
    window's place: the same cells as ``grid`` there, at a cost set by the window."""
    (rows, cols), corner = window
    height, width = rows.stop - rows.start, cols.stop - cols.start
    return grid_mod.OccupancyGrid(corner, grid.resolution, width, height, cells, yaw=grid.yaw)


def _unknown_warnings(
    robot: risk.Robot, world: risk.World, report: risk.RiskReport, paths: Mapping[str, Loc]
) -> list[wire.ScenarioWarning]:
    out = []
    pose_mean, pose_cov = risk.pose_moments(robot, report.belief)
    for k, (g, result) in enumerate(zip(world.grids, report.grids, strict=True)):
        if g.unknown is None:  # no unknown cell (convert keeps no mask then)
            continue
        values = result.p_collision.analytic
        t = int(np.argmax(values))
        if values[t] < UNKNOWN_FLOOR:
            continue
        # Both values on the same window about state t's belief, so they differ only by
        # the unknown cells; the window holds every point of the Gaussian rule.
        sd = math.sqrt(max(0.0, float(np.linalg.eigvalsh(pose_cov[t, :2, :2])[-1])))
        reach = CROP_SIGMAS * sd + bounding_radius(robot.shape) + g.grid.resolution
        window = _window(g.grid, pose_mean[t], reach)
        p = g.grid.probabilities.reshape(g.grid.height, g.grid.width)[window[0]]
        unknown = g.unknown[window[0]]
        if not unknown.any():
            continue
        with_unknown, known_only = (
            float(
                grid_mod.p_collision_gaussian(
                    _crop(g.grid, cells, window),
                    robot.shape,
                    pose_mean[t : t + 1],
                    pose_cov[t : t + 1],
                )[0]
            )
            for cells in (p, np.where(unknown, 0.0, p))
        )
        if known_only < UNKNOWN_SHARE * with_unknown:
            prior = float(p[unknown][0])
            out.append(
                _warning(
                    "unknown_cells_dominate",
                    f"grid {g.id!r}: unknown cells carry most of the risk; at its peak "
                    f"(t = {report.times[t]:g} s) P = {with_unknown:.3g} with unknown cells "
                    f"occupied with probability {prior:g}, {known_only:.3g} if they were "
                    "free: map the area or set unknown_probability deliberately",
                    (*_object_loc(paths, "grids", k), "unknown_probability"),
                )
            )
    return out


def _feedback_warnings(
    closed: ClosedLoopBelief | None, paths: Mapping[str, Loc]
) -> list[wire.ScenarioWarning]:
    """The closed loop's own findings (a gain that destabilises the loop, feedback with
    nothing measured), located at ``robot.feedback``."""
    if closed is None:
        return []
    loc = (*paths.get("robot", ("body", "robot")), "feedback")
    return [_warning(code, msg, loc) for code, msg in closed.warnings]


def risk_warnings(
    robot: risk.Robot,
    world: risk.World,
    report: risk.RiskReport,
    *,
    threshold: float,
    paths: Mapping[str, Loc],
    noise_field: str = "process_noise",
) -> list[wire.ScenarioWarning]:
    """Every warning of a risk report, in the order of the table above.

    ``paths`` gives request paths for ``robot``, ``obstacles``, ``grids`` and
    ``monte_carlo`` (defaults ``("body", name)``).
    """
    return [
        *_start_warnings(report, paths),
        *variance_warnings(robot, world, report.belief.mean, paths, noise_field),
        *_feedback_warnings(report.closed_loop, paths),
        *_unknown_warnings(robot, world, report, paths),
        *_inconclusive_warnings(report, threshold, paths),
        *_agreement_warnings(report, paths),
    ]


def propagate_warnings(
    robot: risk.Robot, report: risk.PropagationReport, noise_field: str = "process_noise"
) -> list[wire.ScenarioWarning]:
    """The warnings of a propagation: variances and the closed loop (there is no world
    to collide with)."""
    return [
        *variance_warnings(robot, risk.World(), report.belief.mean, {}, noise_field),
        *_feedback_warnings(report.closed_loop, {}),
    ]
