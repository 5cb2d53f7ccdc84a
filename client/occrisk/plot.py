"""Plots of a collision-risk answer: :func:`plot_risk` (``occrisk plot`` on the command line).

Needs matplotlib, an optional extra of the client: ``pip install "occrisk[plot]"``.
Importing this module without it raises an :class:`ImportError` that says so.

>>> from occrisk.plot import plot_risk                           # doctest: +SKIP
>>> figure = plot_risk(request, client.risk(request))            # doctest: +SKIP
>>> figure.savefig("risk.png")                                   # doctest: +SKIP

One figure, two panels. Left, the top view in metres with equal axes: occupancy grids
as grey levels (black = certainly occupied, unknown cells in :data:`UNKNOWN_COLOR`),
each obstacle's mean shape with the 2-sigma ellipse of its centre, the robot's mean
path with its footprint and 2-sigma position ellipse at a few states, and the sampled
trajectories the service returned (``monte_carlo.return_samples``), those that
collided in :data:`COLLIDED_COLOR` with their first collision marked. Right, per
state, each object's collision probability on a log scale: the analytic value
(labelled with its kind) and the Monte Carlo fraction with its Wilson 95% band, the
trajectory-level probabilities as horizontal lines, and the threshold.

"2-sigma ellipse" means the contour at Mahalanobis distance 2, {r : r^T C^-1 r = 4}:
it holds 86.5% of a 2-D Gaussian (not 95%).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from . import wire
from ._base import validated
from .cli import fmt_p
from .errors import InvalidRequestError
from .results import CollisionSeries, RiskResult, SampledTrajectory

#: How to get matplotlib, named by every message about it missing.
PLOT_EXTRA = 'pip install "occrisk[plot]"'

try:
    from matplotlib import colormaps
    from matplotlib.axes import Axes
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Ellipse, Patch
    from matplotlib.patches import Polygon as PolygonPatch
    from matplotlib.transforms import Affine2D
except ImportError as exc:  # pragma: no cover - exercised with matplotlib hidden
    raise ImportError(
        f"occrisk.plot needs matplotlib, an optional extra of the client: {PLOT_EXTRA} [{exc}]"
    ) from exc

__all__ = ["PLOT_EXTRA", "plot_risk"]

FloatArray = NDArray[np.float64]

#: Mahalanobis radius of the drawn ellipses.
SIGMAS = 2.0
#: The robot's footprint and position ellipse are drawn at about this many states.
FOOTPRINTS = 6
#: Colours: the robot, sampled trajectories that collided, unknown grid cells, and
#: one per obstacle or grid (the same in both panels), cycled.
ROBOT_COLOR = "tab:blue"
COLLIDED_COLOR = "tab:red"
THRESHOLD_COLOR = "crimson"
UNKNOWN_COLOR = "#f2c14e"
OBJECT_COLORS = ("tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:cyan")
#: Models whose state holds a heading, and its index; the others have position only.
HEADING_INDEX = {"unicycle": 2, "bicycle": 2}
#: A grid counts into the top view's limits unless it is this many times larger, in
#: x or y, than everything else drawn (a whole building's map around a short path).
GRID_VIEW_FACTOR = 4.0
#: Lowest probability shown on the log axis (zeros cannot be drawn on it).
MIN_SHOWN_P = 1e-8


def plot_risk(
    request: wire.RiskRequest | Mapping[str, Any],
    result: RiskResult | wire.RiskResponse | Mapping[str, Any],
    *,
    ax: Sequence[Axes] | None = None,
    threshold: float = 0.01,
    samples: bool = True,
) -> Figure:
    """Draw a scenario and its collision risk: the top view and the probabilities.

    Parameters
    ----------
    request : wire.RiskRequest or mapping
        The ``/v1/risk`` request body that was evaluated (its geometry is drawn). A
        world given by ``ref`` has no geometry here: only the robot is drawn.
    result : RiskResult, wire.RiskResponse or mapping
        Its answer: what :meth:`occrisk.RiskClient.risk` returns, the wire model, or
        the response JSON parsed.
    ax : pair of matplotlib Axes, optional
        (top view, probabilities) to draw into; default a new figure of two panels.
    threshold : float
        The risk budget drawn on the probability panel, in (0, 1].
    samples : bool
        Draw the sampled trajectories of ``result.monte_carlo.trajectories`` when
        the response has them (``"monte_carlo": {"return_samples": K}``).

    Returns
    -------
    matplotlib.figure.Figure
        The figure of the axes drawn into. A new one (``ax`` None) is made without
        pyplot, so no global state keeps it; its ``savefig`` picks the format by the
        file's suffix (``.png``, ``.svg``, ``.pdf``).

    Raises
    ------
    ValueError
        Naming the argument or field: an invalid request or response, a threshold
        outside (0, 1], ``ax`` not two Axes, or a result that is not this request's
        answer (another number of states, other object ids).
    TypeError
        If ``request`` or ``result`` is of none of the accepted types.
    """
    req = _request(request)
    res = _result(result)
    if not (isinstance(threshold, int | float) and 0.0 < threshold <= 1.0):
        raise ValueError(f"threshold must be a probability in (0, 1], got {threshold!r}")
    _check_pair(req, res)
    top, prob = _axes(ax)
    obstacles, grids = _world(req)
    colors = _colors([o.id for o in res.obstacles] + [g.id for g in res.grids])
    _draw_top(top, req, res, obstacles, grids, colors, samples)
    _draw_probabilities(prob, res, colors, threshold)
    figure = top.get_figure()
    assert isinstance(figure, Figure)
    return figure


# ------------------------------------------------------------------------ arguments


def _request(request: Any) -> wire.RiskRequest:
    try:
        return validated(request, wire.RiskRequest)
    except InvalidRequestError as exc:
        raise ValueError(f"request is not a valid /v1/risk body: {exc}") from exc


def _result(result: Any) -> RiskResult:
    if isinstance(result, RiskResult):
        return result
    if not isinstance(result, wire.RiskResponse | Mapping):
        raise TypeError(
            "result is a RiskResult (what RiskClient.risk returns), a wire.RiskResponse "
            f"or a mapping (the response JSON), not {type(result).__name__}"
        )
    try:
        return RiskResult.from_wire(validated(result, wire.RiskResponse))
    except InvalidRequestError as exc:
        raise ValueError(f"result is not a valid /v1/risk response: {exc}") from exc


def _check_pair(req: wire.RiskRequest, res: RiskResult) -> None:
    """The result answers this request: one state per control and one more, same ids."""
    if res.times.size != len(req.controls) + 1:
        raise ValueError(
            f"result has {res.times.size} states but the request has {len(req.controls)} "
            f"controls ({len(req.controls) + 1} states): it is not this request's answer"
        )
    obstacles, grids = _world(req)
    if req.world is not None and isinstance(req.world, wire.WorldRef):
        return  # the geometry is on the service: nothing to compare the ids with
    for kind, asked, answered in (
        ("obstacle", [o.id for o in obstacles], [o.id for o in res.obstacles]),
        ("grid", [g.id for g in grids], [g.id for g in res.grids]),
    ):
        if asked != answered:
            raise ValueError(
                f"result's {kind} ids {answered} are not the request's {asked}: "
                "it is not this request's answer"
            )


def _axes(ax: Sequence[Axes] | None) -> tuple[Axes, Axes]:
    if ax is None:
        figure = Figure(figsize=(13.0, 7.0), layout="constrained")
        top, prob = figure.subplots(1, 2, width_ratios=[1.0, 1.1])
        return top, prob
    pair = list(ax) if isinstance(ax, Sequence | np.ndarray) else [ax]
    if len(pair) != 2 or not all(isinstance(a, Axes) for a in pair):
        raise ValueError(
            "ax must be two matplotlib Axes (top view, probabilities), "
            f"got {type(ax).__name__} of {len(pair)}"
        )
    return pair[0], pair[1]


def _world(req: wire.RiskRequest) -> tuple[list[wire.Obstacle], list[wire.Grid]]:
    if isinstance(req.world, wire.World):
        return list(req.world.obstacles), list(req.world.grids)
    return list(req.obstacles), list(req.grids)


def _colors(ids: list[str]) -> dict[str, str]:
    return {key: OBJECT_COLORS[k % len(OBJECT_COLORS)] for k, key in enumerate(ids)}


# ------------------------------------------------------------------------- geometry


def rotation(angle: float) -> FloatArray:
    """The 2 x 2 matrix turning a vector by ``angle`` (rad) counter-clockwise."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def outline(shape: wire.Circle | wire.Rectangle | wire.Polygon) -> FloatArray | None:
    """The vertices (k, 2) in m of a rectangle or polygon in its body frame, its fixed
    ``yaw`` applied; None for a circle (drawn as one)."""
    if isinstance(shape, wire.Circle):
        return None
    if isinstance(shape, wire.Rectangle):
        half = np.array([shape.length, shape.width]) / 2.0
        body = half * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    else:
        body = np.array(shape.vertices, dtype=np.float64)
    return body @ rotation(shape.yaw).T


def shape_patch(
    shape: wire.Circle | wire.Rectangle | wire.Polygon,
    position: FloatArray,
    heading: float = 0.0,
    **style: Any,
) -> Patch:
    """The patch of ``shape`` posed at ``position`` (2,) in m, turned by ``heading`` (rad)."""
    if isinstance(shape, wire.Circle):
        return Circle((float(position[0]), float(position[1])), shape.radius, **style)
    body = outline(shape)
    assert body is not None
    return PolygonPatch(body @ rotation(heading).T + position, closed=True, **style)


def _reach(shape: wire.Circle | wire.Rectangle | wire.Polygon) -> float:
    """The largest distance (m) of the shape from its body origin."""
    if isinstance(shape, wire.Circle):
        return shape.radius
    body = outline(shape)
    assert body is not None
    return float(np.max(np.hypot(body[:, 0], body[:, 1])))


def sigma_ellipse(mean: FloatArray, cov: FloatArray, **style: Any) -> Ellipse | None:
    """The ellipse {p : (p - mean)^T cov^-1 (p - mean) = SIGMAS^2} of a 2-D Gaussian
    (mean (2,) in m, cov (2, 2) in m^2); None when cov is zero (a point)."""
    values, vectors = np.linalg.eigh(np.asarray(cov, dtype=np.float64))
    values = np.clip(values, 0.0, None)
    if values[-1] <= 0.0:
        return None
    # eigh sorts ascending: the last eigenvector is the major axis.
    angle = float(np.degrees(np.arctan2(vectors[1, -1], vectors[0, -1])))
    width, height = 2.0 * SIGMAS * np.sqrt(values[::-1])
    return Ellipse(
        (float(mean[0]), float(mean[1])), float(width), float(height), angle=angle, **style
    )


def grid_cells(grid: wire.Grid) -> np.ma.MaskedArray:
    """Cell probabilities (height, width), row 0 at the origin's side; unknown (-1)
    cells of ``occupancy`` masked."""
    if grid.probabilities is not None:
        values = np.asarray(grid.probabilities, dtype=np.float64)
        unknown = np.zeros(values.shape, dtype=bool)
    else:
        occupancy = np.asarray(grid.occupancy, dtype=np.float64)
        unknown = occupancy < 0
        values = np.where(unknown, grid.unknown_probability, occupancy / 100.0)
    shape = (grid.height, grid.width)
    if values.size != grid.width * grid.height:
        raise ValueError(
            f"grid {grid.id!r} has {values.size} cells, not width * height = "
            f"{grid.width * grid.height}"
        )
    return np.ma.MaskedArray(values.reshape(shape), mask=unknown.reshape(shape))


def grid_extent(grid: wire.Grid) -> tuple[float, float, float, float]:
    """(left, right, bottom, top) in m of the grid in its own frame, whose corner is
    ``origin`` (its axes are turned by ``yaw`` about that corner)."""
    x, y = grid.origin[0], grid.origin[1]
    return (x, x + grid.width * grid.resolution, y, y + grid.height * grid.resolution)


def grid_corners(grid: wire.Grid) -> FloatArray:
    """The grid's four corners (4, 2) in world metres, yaw applied."""
    left, right, bottom, top = grid_extent(grid)
    origin = np.array([left, bottom])
    local = np.array(
        [[0.0, 0.0], [right - left, 0.0], [right - left, top - bottom], [0, top - bottom]]
    )
    return local @ rotation(grid.yaw).T + origin


# ------------------------------------------------------------------------- top view


#: White (free) to black (occupied); masked (unknown) cells in UNKNOWN_COLOR.
_GREYS = colormaps["Greys"].with_extremes(bad=UNKNOWN_COLOR)


def _draw_grid(ax: Axes, grid: wire.Grid) -> None:
    image = ax.imshow(
        grid_cells(grid),
        cmap=_GREYS,
        vmin=0.0,
        vmax=1.0,
        origin="lower",
        extent=grid_extent(grid),
        interpolation="nearest",
        zorder=0,
        alpha=0.85,
    )
    image.set_label(f"grid {grid.id}")
    if grid.yaw != 0.0:
        left, _, bottom, _ = grid_extent(grid)
        image.set_transform(Affine2D().rotate_around(left, bottom, grid.yaw) + ax.transData)
    border = PolygonPatch(grid_corners(grid), closed=True, fill=False, edgecolor="0.55", lw=0.8)
    border.set_label(f"grid {grid.id} border")
    ax.add_patch(border)


def _draw_top(
    ax: Axes,
    req: wire.RiskRequest,
    res: RiskResult,
    obstacles: list[wire.Obstacle],
    grids: list[wire.Grid],
    colors: dict[str, str],
    samples: bool,
) -> None:
    points: list[FloatArray] = []  # what the view must hold, grids aside
    legend: list[Any] = []
    for grid in grids:
        _draw_grid(ax, grid)
    if any(g.occupancy is not None and min(g.occupancy, default=0) < 0 for g in grids):
        legend.append(Patch(facecolor=UNKNOWN_COLOR, label="unknown cell"))

    for obstacle in obstacles:
        color = colors.get(obstacle.id, OBJECT_COLORS[0])
        mean = np.array(obstacle.mean, dtype=np.float64)
        patch = shape_patch(
            obstacle.shape, mean, facecolor=color, edgecolor=color, alpha=0.45, zorder=2
        )
        patch.set_label(f"obstacle {obstacle.id} (mean)")
        ax.add_patch(patch)
        ellipse = sigma_ellipse(
            mean, np.array(obstacle.cov), fill=False, edgecolor=color, linestyle="--", zorder=2
        )
        reach = _reach(obstacle.shape)
        if ellipse is not None:
            ellipse.set_label(f"obstacle {obstacle.id} centre, {SIGMAS:g} sigma")
            ax.add_patch(ellipse)
            reach += max(ellipse.width, ellipse.height) / 2.0
        ax.annotate(obstacle.id, (mean[0], mean[1]), ha="center", va="center", fontsize=8, zorder=4)
        points.append(mean + reach * np.array([[-1.0, -1.0], [1.0, 1.0]]))
    if obstacles:
        legend.append(Patch(facecolor="0.6", alpha=0.45, label="obstacle (mean shape)"))
        legend.append(
            Line2D([], [], color="0.4", ls="--", label=f"obstacle centre, {SIGMAS:g} sigma")
        )

    path, cov = res.belief.mean[:, :2], res.belief.cov[:, :2, :2]
    heading_at = HEADING_INDEX.get(req.robot.motion.model)
    (mean_line,) = ax.plot(path[:, 0], path[:, 1], color=ROBOT_COLOR, lw=1.6, zorder=3)
    mean_line.set_label("robot mean path")
    legend.append(mean_line)
    reach = _reach(req.robot.shape)
    for t in footprint_states(path.shape[0]):
        heading = 0.0 if heading_at is None else float(res.belief.mean[t, heading_at])
        ax.add_patch(
            shape_patch(
                req.robot.shape, path[t], heading, fill=False, edgecolor=ROBOT_COLOR, zorder=3
            )
        )
        ellipse = sigma_ellipse(
            path[t], cov[t], fill=False, edgecolor=ROBOT_COLOR, linestyle=":", zorder=3
        )
        grow = reach
        if ellipse is not None:
            ax.add_patch(ellipse)
            grow += max(ellipse.width, ellipse.height) / 2.0
        points.append(path[t] + grow * np.array([[-1.0, -1.0], [1.0, 1.0]]))
    legend.append(Patch(fill=False, edgecolor=ROBOT_COLOR, label="robot footprint (mean)"))
    legend.append(
        Line2D([], [], color=ROBOT_COLOR, ls=":", label=f"robot position, {SIGMAS:g} sigma")
    )

    if samples and res.sampled_trajectories:
        legend += _draw_samples(ax, res.sampled_trajectories, points)

    _set_view(ax, points, [grid_corners(g) for g in grids])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("top view")
    if isinstance(req.world, wire.WorldRef):
        ax.text(
            0.02,
            0.02,
            f"world {req.world.ref[:19]}...: geometry not drawn",
            transform=ax.transAxes,
            fontsize=8,
        )
    ax.legend(handles=legend, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncols=3, fontsize=7)


def footprint_states(states: int) -> FloatArray:
    """The indices (k,) of about :data:`FOOTPRINTS` states spread evenly over 0..states-1,
    the first and last included."""
    return np.unique(np.linspace(0, states - 1, min(states, FOOTPRINTS)).round().astype(int))


def _draw_samples(
    ax: Axes, trajectories: Sequence[SampledTrajectory], points: list[FloatArray]
) -> list[Any]:
    """The sampled paths (free and collided as two line collections) and the first
    collisions (one scatter); their legend entries."""
    free, hit, marks = [], [], []
    for sample in trajectories:
        xy = sample.states[:, :2]
        points.append(xy)
        if sample.first_collision is None:
            free.append(xy)
        else:
            hit.append(xy)
            marks.append(xy[sample.first_collision.state])
    handles: list[Any] = []
    if free:
        lines = LineCollection(free, colors=ROBOT_COLOR, linewidths=0.6, alpha=0.3, zorder=1)
        lines.set_label(f"sampled, no collision ({len(free)})")
        ax.add_collection(lines)
        handles.append(
            Line2D([], [], color=ROBOT_COLOR, lw=0.8, alpha=0.5, label=lines.get_label())
        )
    if hit:
        lines = LineCollection(hit, colors=COLLIDED_COLOR, linewidths=0.7, alpha=0.55, zorder=1)
        lines.set_label(f"sampled, collided ({len(hit)})")
        ax.add_collection(lines)
        handles.append(Line2D([], [], color=COLLIDED_COLOR, lw=0.8, label=lines.get_label()))
        at = np.array(marks)
        first = ax.scatter(at[:, 0], at[:, 1], marker="x", s=22, color=COLLIDED_COLOR, zorder=4)
        first.set_label("first collision")
        handles.append(first)
    return handles


def _set_view(ax: Axes, points: list[FloatArray], grids: list[FloatArray]) -> None:
    """Limits holding every point, and each grid not :data:`GRID_VIEW_FACTOR` times
    larger than them; a 5% margin."""
    core = np.concatenate(points)
    low, high = core.min(axis=0), core.max(axis=0)
    span = np.maximum(high - low, 1e-6)
    for corners in grids:
        if np.all(np.ptp(corners, axis=0) <= GRID_VIEW_FACTOR * span):
            low, high = np.minimum(low, corners.min(axis=0)), np.maximum(high, corners.max(axis=0))
    margin = 0.05 * np.maximum(high - low, 1e-3)
    ax.set_xlim(low[0] - margin[0], high[0] + margin[0])
    ax.set_ylim(low[1] - margin[1], high[1] + margin[1])


# -------------------------------------------------------------------- probabilities


def _positive(values: Iterable[float | None]) -> list[float]:
    return [float(v) for v in values if v is not None and v > 0 and np.isfinite(v)]


def _shown(values: FloatArray) -> FloatArray:
    """``values`` with zeros as NaN: a log axis has no place for them (a gap)."""
    return np.where(values > 0, values, np.nan)


def _draw_series(
    ax: Axes,
    times: FloatArray,
    name: str,
    p: CollisionSeries,
    color: str,
    floor: float,
) -> bool:
    """One object's lines, band and carets; whether it drew a caret."""
    style = {"exact": "-", "upper_bound": "--", "estimate": "-."}.get(p.analytic_kind, "-")
    kind = p.analytic_kind.replace("_", " ")
    ax.plot(
        times, _shown(p.analytic), color=color, ls=style, lw=1.6, label=f"{name}: analytic ({kind})"
    )
    if p.analytic_lower_bound is not None:
        ax.plot(
            times,
            _shown(p.analytic_lower_bound),
            color=color,
            ls=":",
            lw=1.0,
            label=f"{name}: analytic lower bound",
        )
    if p.monte_carlo is not None and p.monte_carlo_ci95 is not None:
        ax.plot(
            times,
            _shown(p.monte_carlo),
            color=color,
            ls="none",
            marker="o",
            ms=3,
            label=f"{name}: Monte Carlo, 95% band",
        )
        low, high = p.monte_carlo_ci95[:, 0], p.monte_carlo_ci95[:, 1]
        seen = p.monte_carlo > 0
        # The band where collisions were seen; where none were, only its upper end
        # (a "below this" caret): a band from the axis floor would hide the lines.
        ax.fill_between(
            times, np.maximum(low, floor), high, where=seen, color=color, alpha=0.2, lw=0
        )
        if not seen.all():
            ax.plot(
                times[~seen],
                high[~seen],
                color=color,
                ls="none",
                marker="v",
                ms=3.5,
                alpha=0.6,
                label="_nolegend_",  # one grey entry stands for every object's carets
            )
            return True
    return False


def _draw_probabilities(
    ax: Axes, res: RiskResult, colors: dict[str, str], threshold: float
) -> None:
    times = res.times
    named = [(o.id, o.p_collision) for o in res.obstacles] + [
        (g.id, g.p_collision) for g in res.grids
    ]
    trajectory = res.trajectory.p_collision
    values: list[float | None] = [
        threshold,
        trajectory.upper_bound,
        trajectory.lower_bound,
        trajectory.monte_carlo,
    ]
    for _, p in named:
        values += [*p.analytic, *(p.monte_carlo if p.monte_carlo is not None else ())]
        if p.monte_carlo_ci95 is not None:
            values += list(p.monte_carlo_ci95[:, 1])
    floor = max(min(_positive(values)) / 2.0, MIN_SHOWN_P)
    carets = [_draw_series(ax, times, name, p, colors[name], floor) for name, p in named]
    if any(carets):
        ax.plot(
            [],
            [],
            color="0.45",
            ls="none",
            marker="v",
            ms=3.5,
            label="Monte Carlo saw none: 95% upper end",
        )

    span = (float(times[0]), float(times[-1]) if times.size > 1 else float(times[0]) + 1.0)
    levels: list[tuple[float | None, Literal["--", ":", "-"], str]] = [
        (trajectory.upper_bound, "--", f"trajectory: analytic {_bound_name(trajectory)}"),
        (trajectory.lower_bound, ":", "trajectory: analytic lower bound"),
        (trajectory.monte_carlo, "-", "trajectory: Monte Carlo, 95% band"),
    ]
    for value, style, label in levels:
        if value is not None and value > 0:
            ax.hlines(
                value,
                *span,
                colors="black",
                linestyles=style,
                lw=1.1,
                label=f"{label} {fmt_p(value)}",
            )
    if trajectory.monte_carlo_ci95 is not None:
        low, high = trajectory.monte_carlo_ci95
        ax.fill_between(span, max(low, floor), max(high, floor), color="black", alpha=0.08, lw=0)
    ax.hlines(
        threshold,
        *span,
        colors=THRESHOLD_COLOR,
        linestyles="-.",
        lw=1.4,
        label=f"threshold {threshold:g}",
    )

    ax.set_yscale("log")
    ax.set_ylim(floor, 1.5)
    ax.set_xlim(*span)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("P(collision at the state)")
    value, source = trajectory.decision_bound()
    verdict = "SAFE" if value < threshold else "UNSAFE"
    basis = "Monte Carlo exact 95% bound" if source == "monte_carlo_upper_bound" else "upper bound"
    ax.set_title(
        f"collision probability per state; {verdict}: {basis} {fmt_p(value)} "
        f"{'<' if value < threshold else '>='} {threshold:g}",
        fontsize=10,
    )
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncols=2, fontsize=7)


def _bound_name(trajectory: Any) -> str:
    """The trajectory upper bound's name for a legend: Hunter's or the union bound."""
    method = str(getattr(trajectory, "upper_bound_method", ""))
    return "upper bound (Hunter)" if method.startswith("Hunter") else "upper bound (union)"
