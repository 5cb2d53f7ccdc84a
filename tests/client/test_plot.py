"""``occrisk.plot.plot_risk``: the artists it draws, checked against the request and
the response (closed-form geometry: rotations, Mahalanobis contours), and the files it
writes. Agg backend; no pyplot state."""

from __future__ import annotations

import copy
import importlib
import json
import sys

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PathCollection, PolyCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.patches import Circle, Ellipse, Polygon

from occrisk import LocalRiskClient, RiskResult, wire
from occrisk import plot as occplot

from .conftest import ROOT, small_scenario

#: Lesson-lab samples here: enough for Monte Carlo bands, quick in process.
LAB_SAMPLES = 1000


@pytest.fixture(scope="module")
def small() -> tuple[dict, RiskResult]:
    request = small_scenario()
    return request, LocalRiskClient().risk(request)


@pytest.fixture(scope="module")
def lab() -> tuple[dict, RiskResult]:
    request = json.loads((ROOT / "examples" / "lesson_lab.json").read_text())
    request["monte_carlo"]["samples"] = LAB_SAMPLES
    return request, LocalRiskClient().risk(request)


def panels(figure: Figure) -> tuple[Axes, Axes]:
    top, prob = figure.axes[:2]
    return top, prob


def labelled(ax: Axes, prefix: str) -> list:
    return [line for line in ax.get_lines() if line.get_label().startswith(prefix)]


def data_vertices(patch) -> np.ndarray:
    """A patch's outline in data coordinates (m)."""
    return patch.get_patch_transform().transform(patch.get_path().vertices)


def closed_form_rectangle(center, length, width, angle) -> np.ndarray:
    """The corners (4, 2) of a length x width rectangle turned by ``angle`` about its centre."""
    c, s = np.cos(angle), np.sin(angle)
    corners = []
    for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        x, y = a * length / 2, b * width / 2
        corners.append((center[0] + c * x - s * y, center[1] + s * x + c * y))
    return np.array(corners)


def on_ellipse(ellipse: Ellipse) -> np.ndarray:
    """Points (k, 2) in m on the drawn outline: the ends of its Bezier segments (their
    other control points lie off the curve)."""
    ends = [b.control_points[-1] for b, _ in ellipse.get_path().iter_bezier()]
    assert len(ends) >= 8
    return ellipse.get_patch_transform().transform(np.array(ends))


def same_corners(actual: np.ndarray, expected: np.ndarray) -> bool:
    actual = np.unique(np.round(actual, 12), axis=0)
    return actual.shape == (4, 2) and np.allclose(
        np.sort(actual, axis=0), np.sort(expected, axis=0), atol=1e-12
    )


# --------------------------------------------------------------------- probabilities


def test_one_analytic_and_one_monte_carlo_line_per_object_on_a_log_axis(lab):
    request, result = lab
    _, prob = panels(occplot.plot_risk(request, result))
    assert prob.get_yscale() == "log"
    for obj in [*result.obstacles, *result.grids]:
        p = obj.p_collision
        kind = p.analytic_kind.replace("_", " ")
        (analytic,) = labelled(prob, f"{obj.id}: analytic ({kind})")
        shown = np.asarray(analytic.get_ydata(), dtype=float)
        positive = p.analytic > 0
        assert np.array_equal(shown[positive], p.analytic[positive])
        assert np.all(np.isnan(shown[~positive]))  # no place for 0 on a log axis
        assert np.array_equal(analytic.get_xdata(), result.times)
        (mc,) = labelled(prob, f"{obj.id}: Monte Carlo, 95% band")
        seen = p.monte_carlo > 0
        assert np.array_equal(np.asarray(mc.get_ydata(), dtype=float)[seen], p.monte_carlo[seen])
        lower = labelled(prob, f"{obj.id}: analytic lower bound")
        assert len(lower) == (p.analytic_lower_bound is not None)
    # cart is a rectangle: an upper bound with its lower bound
    assert result.obstacle("cart").p_collision.analytic_kind == "upper_bound"
    assert len(labelled(prob, "cart: analytic lower bound")) == 1


def test_the_monte_carlo_bands_are_the_wilson_intervals(lab):
    request, result = lab
    _, prob = panels(occplot.plot_risk(request, result))
    bands = [c for c in prob.collections if isinstance(c, PolyCollection)]
    # one per object, and the trajectory's
    assert len(bands) == len(result.obstacles) + len(result.grids) + 1
    person = result.obstacle("person").p_collision
    color = to_rgba(occplot.OBJECT_COLORS[0], 0.2)
    (band,) = [b for b in bands if np.allclose(b.get_facecolor()[0], color)]
    top = max(path.vertices[:, 1].max() for path in band.get_paths())
    assert top == pytest.approx(person.monte_carlo_ci95[person.monte_carlo > 0, 1].max())


def test_the_trajectory_probabilities_and_the_threshold_are_drawn(lab):
    request, result = lab
    _, prob = panels(occplot.plot_risk(request, result, threshold=0.05))
    levels = {
        c.get_label(): c.get_segments()[0][0][1]
        for c in prob.collections
        if isinstance(c, LineCollection)
    }
    t = result.trajectory.p_collision
    assert levels["threshold 0.05"] == 0.05
    assert levels[f"trajectory: Monte Carlo, 95% band {occplot.fmt_p(t.monte_carlo)}"] == (
        t.monte_carlo
    )
    upper = f"trajectory: analytic upper bound (union) {occplot.fmt_p(t.upper_bound)}"
    assert levels[upper] == t.upper_bound
    assert "UNSAFE" in prob.get_title()


def test_zero_monte_carlo_fractions_show_their_upper_end_only(lab):
    request, result = lab
    _, prob = panels(occplot.plot_risk(request, result))
    carets = labelled(prob, "Monte Carlo saw none")
    assert len(carets) == 1  # one legend entry for every object's carets
    p = result.obstacle("person").p_collision
    none = p.monte_carlo == 0
    assert none.any()
    (o1_carets,) = [
        line
        for line in prob.get_lines()
        if line.get_marker() == "v" and line.get_color() == occplot.OBJECT_COLORS[0]
    ]
    assert np.array_equal(o1_carets.get_xdata(), result.times[none])
    assert np.array_equal(o1_carets.get_ydata(), p.monte_carlo_ci95[none, 1])


# ------------------------------------------------------------------------- top view


def test_the_top_view_has_equal_axes_and_holds_the_robot_and_obstacles(lab):
    request, result = lab
    top, _ = panels(occplot.plot_risk(request, result))
    assert top.get_aspect() == 1.0
    (x0, x1), (y0, y1) = top.get_xlim(), top.get_ylim()
    path = result.belief.mean[:, :2]
    assert np.all((path[:, 0] > x0) & (path[:, 0] < x1) & (path[:, 1] > y0) & (path[:, 1] < y1))
    for o in request["obstacles"]:
        assert x0 < o["mean"][0] < x1 and y0 < o["mean"][1] < y1
    (mean_line,) = labelled(top, "robot mean path")
    assert np.array_equal(np.column_stack(mean_line.get_data()), path)


def test_the_grid_image_spans_the_grids_metric_bounds(lab):
    request, result = lab
    top, _ = panels(occplot.plot_risk(request, result))
    (image,) = [a for a in top.get_images() if isinstance(a, AxesImage)]
    g = request["grids"][0]
    (ox, oy), h = g["origin"], g["resolution"]
    assert image.get_extent() == pytest.approx(
        [ox, ox + g["width"] * h, oy, oy + g["height"] * h], abs=1e-12
    )
    assert image.origin == "lower"
    cells = np.asarray(g["probabilities"]).reshape(g["height"], g["width"])
    assert np.array_equal(image.get_array(), cells)  # row 0 is the row at the origin


def test_unknown_cells_get_their_own_colour(small):
    request, result = small
    request = copy.deepcopy(request)
    grid = request["grids"][0]
    occupancy = [round(100 * p) for p in grid.pop("probabilities")]
    occupancy[3] = occupancy[17] = -1
    grid["occupancy"] = occupancy
    top, _ = panels(occplot.plot_risk(request, result))
    (image,) = top.get_images()
    data = image.get_array()
    assert np.flatnonzero(np.ma.getmaskarray(data)).tolist() == [3, 17]
    assert np.allclose(image.get_cmap().get_bad(), to_rgba(occplot.UNKNOWN_COLOR))
    assert "unknown cell" in [t.get_text() for t in top.get_legend().get_texts()]
    known = np.ma.getdata(data).reshape(-1)
    assert known[0] == occupancy[0] / 100 and known[59] == occupancy[59] / 100


def test_a_rotated_grid_is_turned_about_its_origin(small):
    request, result = small
    request = copy.deepcopy(request)
    yaw = 0.5
    grid = request["grids"][0]
    grid["yaw"] = yaw
    top, _ = panels(occplot.plot_risk(request, result))
    (image,) = top.get_images()
    (ox, oy), h = grid["origin"], grid["resolution"]
    to_data = image.get_transform() - top.transData
    far = (ox + grid["width"] * h, oy + grid["height"] * h)  # the opposite corner
    dx, dy = far[0] - ox, far[1] - oy
    expected = (ox + np.cos(yaw) * dx - np.sin(yaw) * dy, oy + np.sin(yaw) * dx + np.cos(yaw) * dy)
    assert to_data.transform(far) == pytest.approx(expected, abs=1e-12)
    assert to_data.transform((ox, oy)) == pytest.approx((ox, oy), abs=1e-12)
    (border,) = [p for p in top.patches if p.get_label() == "grid map border"]
    assert any(np.allclose(v, expected, atol=1e-12) for v in data_vertices(border))


def test_each_obstacle_has_its_mean_shape_and_a_2_sigma_ellipse(lab):
    request, result = lab
    top, _ = panels(occplot.plot_risk(request, result))
    by_label = {p.get_label(): p for p in top.patches}
    person = request["obstacles"][0]
    circle = by_label["obstacle person (mean)"]
    assert isinstance(circle, Circle)
    assert circle.get_radius() == 0.3 and circle.center == tuple(person["mean"])
    cart = request["obstacles"][1]
    rect = by_label["obstacle cart (mean)"]
    assert isinstance(rect, Polygon)
    expected = closed_form_rectangle(cart["mean"], 0.6, 0.4, 0.3)
    assert same_corners(data_vertices(rect), expected)
    for o in request["obstacles"]:
        ellipse = by_label[f"obstacle {o['id']} centre, 2 sigma"]
        assert isinstance(ellipse, Ellipse)
        r = on_ellipse(ellipse) - np.asarray(o["mean"])
        mahalanobis2 = np.einsum("ki,ij,kj->k", r, np.linalg.inv(o["cov"]), r)
        assert mahalanobis2 == pytest.approx(np.full(len(r), 4.0), rel=1e-9)


def test_an_obstacle_without_uncertainty_has_no_ellipse(small):
    request, result = small
    request = copy.deepcopy(request)
    request["obstacles"][0]["cov"] = [[0, 0], [0, 0]]
    top, _ = panels(occplot.plot_risk(request, result))
    assert not [p for p in top.patches if "sigma" in p.get_label()]


def test_the_robot_footprint_turns_with_the_heading_and_its_ellipses_are_2_sigma(small):
    request, result = small
    request = copy.deepcopy(request)
    request["robot"]["shape"] = {"type": "rectangle", "length": 0.5, "width": 0.3}
    top, _ = panels(occplot.plot_risk(request, result))
    blue = to_rgba(occplot.ROBOT_COLOR)
    robot = [p for p in top.patches if np.allclose(p.get_edgecolor(), blue)]
    footprints = [p for p in robot if isinstance(p, Polygon)]
    ellipses = [p for p in robot if isinstance(p, Ellipse)]
    states = occplot.footprint_states(result.times.size)
    assert states.tolist() == [0, 1, 2, 3, 4, 5]  # 6 states: all of them
    assert len(footprints) == len(states)
    # t = 0 has a covariance too (1e-4 I), so every state has an ellipse
    assert len(ellipses) == len(states)
    for t, footprint, ellipse in zip(states, footprints, ellipses, strict=True):
        x, y, heading = result.belief.mean[t]
        assert same_corners(
            data_vertices(footprint), closed_form_rectangle((x, y), 0.5, 0.3, heading)
        )
        r = on_ellipse(ellipse) - (x, y)
        cov = result.belief.cov[t, :2, :2]
        mahalanobis2 = np.einsum("ki,ij,kj->k", r, np.linalg.inv(cov), r)
        assert mahalanobis2 == pytest.approx(np.full(len(r), 4.0), rel=1e-9)


@pytest.mark.parametrize(("states", "expected"), [(1, [0]), (6, [0, 1, 2, 3, 4, 5]), (21, None)])
def test_footprints_are_spread_over_the_states(states, expected):
    chosen = occplot.footprint_states(states)
    if expected is not None:
        assert chosen.tolist() == expected
    else:
        assert chosen[0] == 0 and chosen[-1] == states - 1 and len(chosen) == occplot.FOOTPRINTS
        assert np.all(np.diff(chosen) >= 3)


def with_samples(result: RiskResult, hits: dict[int, int], count: int = 8) -> dict:
    """The response JSON with ``count`` sampled trajectories (the mean path, shifted
    by k cm), sample k colliding first at state ``hits[k]``."""
    raw = result.raw.model_dump()
    mean = np.asarray(raw["belief"]["mean"])
    raw["monte_carlo"]["trajectories"] = [
        {
            "states": (mean + np.array([0.0, 0.01 * k, 0.0])).tolist(),
            "first_collision": None
            if k not in hits
            else {"state": hits[k], "time": raw["times"][hits[k]], "object": "o1"},
        }
        for k in range(count)
    ]
    return raw


def test_sampled_trajectories_collided_ones_in_red_with_the_first_collision(small):
    request, result = small
    response = with_samples(result, {2: 3, 5: 1})
    top, _ = panels(occplot.plot_risk(request, response))
    lines = {c.get_label(): c for c in top.collections if isinstance(c, LineCollection)}
    free, hit = lines["sampled, no collision (6)"], lines["sampled, collided (2)"]
    assert len(free.get_segments()) == 6 and len(hit.get_segments()) == 2
    assert np.allclose(hit.get_colors()[0][:3], to_rgba(occplot.COLLIDED_COLOR)[:3])
    (marks,) = [c for c in top.collections if isinstance(c, PathCollection)]
    states = response["monte_carlo"]["trajectories"]
    expected = [states[2]["states"][3][:2], states[5]["states"][1][:2]]
    assert np.allclose(marks.get_offsets(), expected)


def test_the_services_sampled_trajectories_are_drawn(lab):
    request = copy.deepcopy(lab[0])
    request["monte_carlo"]["return_samples"] = 10
    result = LocalRiskClient().risk(request)
    top, _ = panels(occplot.plot_risk(request, result))
    drawn = [c for c in top.collections if isinstance(c, LineCollection)]
    assert sum(len(c.get_segments()) for c in drawn) == 10
    hits = [s for s in result.sampled_trajectories if s.first_collision is not None]
    marks = [c for c in top.collections if isinstance(c, PathCollection)]
    assert sum(len(m.get_offsets()) for m in marks) == len(hits)


def test_samples_false_draws_none(small):
    request, result = small
    top, _ = panels(occplot.plot_risk(request, with_samples(result, {0: 2}), samples=False))
    assert not [c for c in top.collections if isinstance(c, LineCollection | PathCollection)]


# ------------------------------------------------------------------------ arguments


def test_the_result_may_be_a_riskresult_the_wire_model_or_json(small):
    request, result = small

    def analytic(figure: Figure) -> np.ndarray:
        (line,) = labelled(panels(figure)[1], "o1: analytic")
        return np.asarray(line.get_ydata(), dtype=float)

    forms = [result, result.raw, json.loads(result.raw.model_dump_json())]
    drawn = [analytic(occplot.plot_risk(request, r)) for r in forms]
    for other in drawn[1:]:
        assert np.array_equal(drawn[0], other, equal_nan=True)
    model = wire.RiskRequest.model_validate(request)
    assert np.array_equal(analytic(occplot.plot_risk(model, result)), drawn[0], equal_nan=True)


def test_it_draws_into_a_given_pair_of_axes(small):
    request, result = small
    figure = Figure()
    pair = figure.subplots(2, 1)
    assert occplot.plot_risk(request, result, ax=pair) is figure
    assert pair[1].get_yscale() == "log" and pair[0].get_aspect() == 1.0


def test_a_world_given_inline_is_drawn(small):
    request, result = small
    request = copy.deepcopy(request)
    request["world"] = {"obstacles": request.pop("obstacles"), "grids": request.pop("grids")}
    top, _ = panels(occplot.plot_risk(request, result))
    assert len(top.get_images()) == 1
    assert "obstacle o1 (mean)" in [p.get_label() for p in top.patches]


def test_a_world_by_ref_draws_the_robot_and_says_the_geometry_is_not_here(small):
    request, result = small
    request = copy.deepcopy(request)
    del request["obstacles"], request["grids"]
    request["world"] = {"ref": "sha256:" + "0" * 64}
    top, prob = panels(occplot.plot_risk(request, result))
    assert not top.get_images() and labelled(top, "robot mean path")
    assert any("geometry not drawn" in t.get_text() for t in top.texts)
    assert labelled(prob, "o1: analytic")


@pytest.mark.parametrize(
    ("change", "error", "message"),
    [
        (lambda r, res: (r, res, {"threshold": 0.0}), ValueError, "threshold must be"),
        (lambda r, res: (r, res, {"threshold": 1.5}), ValueError, "threshold must be"),
        (lambda r, res: (r, res, {"ax": [Figure().subplots()]}), ValueError, "ax must be two"),
        (lambda r, res: ({**r, "controls": r["controls"][:3]}, res, {}), ValueError, "6 states"),
        (
            lambda r, res: ({**r, "obstacles": [{**r["obstacles"][0], "id": "x"}]}, res, {}),
            ValueError,
            "obstacle ids ['o1'] are not the request's ['x']",
        ),
        (
            lambda r, res: ({**r, "robot": {**r["robot"], "belief": {}}}, res, {}),
            ValueError,
            "body.robot.belief.mean: Field required",
        ),
        (lambda r, res: (r, {"times": []}, {}), ValueError, "result is not a valid"),
        (lambda r, res: (r, [1, 2], {}), TypeError, "result is a RiskResult"),
        (lambda r, res: ("scenario.json", res, {}), TypeError, "a request is a wire.RiskRequest"),
    ],
)
def test_bad_arguments_are_refused_naming_them(small, change, error, message):
    request, result = small
    request, result, options = change(copy.deepcopy(request), result)
    with pytest.raises(error) as info:
        occplot.plot_risk(request, result, **options)
    assert message in str(info.value)


# ---------------------------------------------------------------------------- files


@pytest.mark.parametrize(("suffix", "magic"), [(".png", b"\x89PNG"), (".pdf", b"%PDF")])
def test_savefig_writes_the_format_of_the_suffix(lab, tmp_path, suffix, magic):
    request, result = lab
    path = tmp_path / f"risk{suffix}"
    occplot.plot_risk(request, result).savefig(path)
    assert path.read_bytes().startswith(magic)


def test_savefig_svg_holds_the_labels(lab, tmp_path):
    request, result = lab
    path = tmp_path / "risk.svg"
    occplot.plot_risk(request, result).savefig(path)
    text = path.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text
    assert "robot mean path" in text and "threshold 0.01" in text


def test_without_matplotlib_the_import_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # None: "not installed"
    for name in [m for m in sys.modules if m.startswith("matplotlib.")]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.delitem(sys.modules, "occrisk.plot")
    with pytest.raises(ImportError) as info:
        importlib.import_module("occrisk.plot")
    assert 'pip install "occrisk[plot]"' in str(info.value)
