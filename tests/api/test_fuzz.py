"""Schemathesis against the app's own OpenAPI, in process (ASGI), seeded and deterministic.

Every operation is run through three phases: the OpenAPI's request examples (the
``examples`` phase), the ``coverage`` phase (boundary and type mutations of every
field, positive and negative) and the ``fuzzing`` phase (Hypothesis, positive and
negative data). Every response is put through all of Schemathesis' checks (server
errors, documented statuses, content types, response schemas and headers, positive
and negative data, auth, unsupported methods) and through :func:`error_contract`:
every error is 4xx or a documented 503 with the one body ``{"detail": [{loc, msg,
type}]}``.

Schema-generated bodies almost never get past validation (dimensions, symmetric and
PSD covariances, a convex polygon: the OpenAPI cannot say that), so in positive fuzzing
of each ``POST`` two draws in three replace the body with one drawn from the strategies
below, which make sense to the engine (every motion model and shape, covariances from
zero and rank-deficient to large, grids in both encodings, sensors, stored world refs,
Monte Carlo); :func:`probabilities_make_sense` checks what the engine answers, and
every ``POST`` must answer 200 at least :data:`MIN_OK` times over its run (checked when
the run ends, by the ``answered_200`` fixture), so the engine itself is fuzzed, not
only the validation.

The limits are small to keep the run fast; the examples ask for 10,000 samples, over
``max_samples``, so the examples phase clamps them (a 413 would be conformant, but we
want the examples computed). ``FUZZ_MAX_EXAMPLES=5000 pytest tests/api/test_fuzz.py``
runs a longer hunt (``FUZZ_SEED=N`` another one).

The app is built with API keys, so the bearer scheme the OpenAPI declares on every
``/v1`` route is enforced and Schemathesis' auth checks (missing or wrong key: 401)
apply; without keys the service lets such requests in, as documented.
"""

from __future__ import annotations

import collections
import math
import os
from typing import Any

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from schemathesis import GenerationMode

from occrisk_service.api.app import create_app
from occrisk_service.service.settings import Settings

KEY = "fuzz-key"
SEED = int(os.environ.get("FUZZ_SEED", "20251215"))
#: Fuzzing-phase examples per operation (the coverage phase adds its own, ~300-1300).
MAX_EXAMPLES = int(os.environ.get("FUZZ_MAX_EXAMPLES", "150"))
#: Least number of 200 answers from every POST operation over the run. The generated
#: cases are not identical from run to run under load (POST /v1/propagate measured 29
#: alone, 20 inside a full parallel `make test`), hence a tenth, not a sixth.
MIN_OK = max(3, MAX_EXAMPLES // 10)
#: Monte Carlo samples the examples (and coverage cases built from them) are clamped to.
EXAMPLE_SAMPLES = 300

SETTINGS = Settings(
    max_samples=2000,
    max_steps=50,
    max_work_seconds=2,
    deadline_s=5,
    api_keys=KEY,  # with keys, the OpenAPI's bearer scheme is really enforced
)
app = create_app(SETTINGS)

#: The error types a 503 may have.
SERVICE_UNAVAILABLE_TYPES = {"overloaded", "deadline_exceeded"}

config = schemathesis.Config.from_dict(
    {
        "seed": SEED,
        "generation": {
            "mode": "all",  # positive and negative data
            "max-examples": MAX_EXAMPLES,
            "deterministic": True,
            "database": "none",
        },
        "phases": {
            "examples": {"enabled": True},
            "coverage": {"enabled": True},
            "fuzzing": {"enabled": True},
            "stateful": {"enabled": False},
        },
        "checks": {
            "enabled": True,
            # A schema-valid body can still be refused: wrong dimensions or a non-PSD
            # covariance (422), work over a limit (413), an unknown world ref (404), or
            # stopped at deadline_s on a slow machine (503; error_contract checks its type).
            "positive_data_acceptance": {
                "expected-statuses": ["2xx", "401", "404", "413", "422", "503"]
            },
            # 503 is documented (busy, or past the deadline); anything else 5xx is a bug.
            "not_a_server_error": {"expected-statuses": ["2xx", "4xx", "503"]},
            # A hang: deadline_s is 5 s, checked between chunks; a minute is far past it.
            "max_response_time": 60.0,
        },
        "auth": {"openapi": {"HTTPBearer": {"bearer": KEY}}},
    }
)
schema = schemathesis.openapi.from_asgi("/openapi.json", app, config=config)

COMPUTE = ("/v1/risk", "/v1/risk/batch", "/v1/propagate", "/v1/worlds")


# ------------------------------------------------------------------ the error contract


@schemathesis.check
def error_contract(ctx: Any, response: schemathesis.Response, case: schemathesis.Case) -> None:
    """Every error is 4xx, or 503 of a documented type, with ``{"detail": [{loc, msg,
    type}]}`` (1..50 items) as application/json; 401 names the scheme, an overloaded
    503 says when to retry."""
    status = response.status_code
    if status < 400:
        return
    assert status < 500 or status == 503, f"undocumented server status {status}"
    assert response.headers.get("content-type", [""])[0].startswith("application/json"), (
        f"{status} is not JSON: {response.headers.get('content-type')}"
    )
    body = response.json()
    assert isinstance(body, dict) and set(body) == {"detail"}, f"error body {body!r}"
    items = body["detail"]
    assert isinstance(items, list) and 1 <= len(items) <= 50, f"detail {items!r}"
    for item in items:
        assert set(item) == {"loc", "msg", "type"}, f"error item {item!r}"
        assert isinstance(item["loc"], list), f"loc {item['loc']!r}"
        assert all(isinstance(p, str | int) for p in item["loc"]), f"loc {item['loc']!r}"
        assert isinstance(item["msg"], str) and item["msg"], f"msg {item['msg']!r}"
        assert isinstance(item["type"], str) and item["type"], f"type {item['type']!r}"
    if status == 503:
        kinds = {item["type"] for item in items}
        assert kinds <= SERVICE_UNAVAILABLE_TYPES, f"503 of type {kinds}"
        if "overloaded" in kinds:
            assert "retry-after" in response.headers, "an overloaded 503 without Retry-After"
    if status == 401:
        assert response.headers.get("www-authenticate") == ["Bearer"], "401 without the scheme"
    if status == 413:
        assert all(item["loc"] for item in items), "a 413 must name the limit in loc"


@schemathesis.check
def probabilities_make_sense(
    ctx: Any, response: schemathesis.Response, case: schemathesis.Case
) -> None:
    """A 200 of /v1/risk and /v1/risk/batch: every probability in [0, 1], every Monte
    Carlo estimate inside its interval (per state, per object's peak, per trajectory),
    the lower bounds below the values they bound (a grid's estimate between its bounds),
    every other estimator's estimate inside its interval, and one belief per state."""
    if response.status_code != 200 or case.operation.path not in ("/v1/risk", "/v1/risk/batch"):
        return
    body = response.json()
    results = body["results"] if "results" in body else [body]
    for result in results:
        if "times" in result:
            n_states = len(result["times"])
            assert len(result["belief"]["mean"]) == n_states
            for series in [o["p_collision"] for o in result["obstacles"] + result["grids"]]:
                assert len(series["analytic"]) == n_states
                _check_probabilities(series["analytic"], series.get("analytic_lower_bound"))
                _check_estimates(series.get("monte_carlo"), series.get("monte_carlo_ci95"))
                if series.get("analytic_upper_bound") is not None:  # an estimate's bounds
                    _check_probabilities(series["analytic_upper_bound"], series["analytic"])
                    _check_estimates(series["analytic"], series["analytic_ci95"])
                for estimate in series.get("estimates", []):
                    _check_estimates(estimate["value"], estimate["ci95"])
        for peak in [p["peak"] for p in result.get("peaks", [])]:
            _check_probabilities([peak["analytic"]], None)
            mc = peak.get("monte_carlo")
            _check_estimates(None if mc is None else [mc], _listed(peak.get("monte_carlo_ci95")))
        trajectory = result["trajectory"]["p_collision"]
        lower, upper = trajectory.get("lower_bound"), trajectory["upper_bound"]
        _check_probabilities([upper], None if lower is None else [lower])
        mc = trajectory.get("monte_carlo")
        _check_estimates(None if mc is None else [mc], _listed(trajectory.get("monte_carlo_ci95")))
        for estimate in trajectory.get("estimates", []):
            _check_estimates([estimate["value"]], [estimate["ci95"]])


def _listed(interval: list[float] | None) -> list[list[float]] | None:
    return None if interval is None else [interval]


def _check_probabilities(values: list[float], lower: list[float] | None) -> None:
    for p in values:
        assert 0.0 <= p <= 1.0, f"probability {p} outside [0, 1]"
    if lower is None:
        return
    for lo, p in zip(lower, values, strict=True):
        assert 0.0 <= lo <= p + 1e-9, f"lower bound {lo} above the value {p}"


def _check_estimates(values: list[float] | None, intervals: list[list[float]] | None) -> None:
    if values is None:
        return
    assert intervals is not None and len(intervals) == len(values)
    for p, (lo, hi) in zip(values, intervals, strict=True):
        assert 0.0 <= lo <= p <= hi <= 1.0, f"estimate {p} outside its interval [{lo}, {hi}]"


# ------------------------------------------------------ bodies that make sense to the engine

UNIT = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
#: Covariance scales: zero (a point belief), tiny, ordinary, large.
SCALES = (0.0, 1e-10, 1e-6, 1e-4, 1e-2, 1.0, 1e4)


def coordinate(bound: float = 5.0) -> st.SearchStrategy[float]:
    return st.floats(-bound, bound, allow_nan=False, allow_infinity=False)


@st.composite
def psd(draw: st.DrawFn, n: int, scales: tuple[float, ...] = SCALES) -> list[list[float]]:
    """A symmetric PSD n x n matrix s * L L^T, of any rank 0..n (exactly symmetric: both
    halves sum the same products in the same order)."""
    rank = draw(st.integers(0, n))
    factor = [[draw(UNIT) if k < rank else 0.0 for k in range(n)] for _ in range(n)]
    scale = draw(st.sampled_from(scales))
    return [
        [scale * math.fsum(factor[i][k] * factor[j][k] for k in range(n)) for j in range(n)]
        for i in range(n)
    ]


@st.composite
def shape(draw: st.DrawFn) -> dict[str, Any]:
    size = st.floats(0.02, 2.0, allow_nan=False)
    yaw = st.floats(-math.pi, math.pi, allow_nan=False)
    kind = draw(st.sampled_from(["circle", "rectangle", "polygon"]))
    if kind == "circle":
        return {"type": "circle", "radius": draw(size)}
    if kind == "rectangle":
        return {"type": "rectangle", "length": draw(size), "width": draw(size), "yaw": draw(yaw)}
    # Convex: points on an ellipse at increasing angles, each within its own sector.
    k = draw(st.integers(3, 8))
    a, b, base = draw(size), draw(size), draw(yaw)
    cx, cy = draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5))
    vertices = []
    for i in range(k):
        angle = base + 2 * math.pi * (i + draw(st.floats(0.1, 0.9))) / k
        vertices.append([cx + a * math.cos(angle), cy + b * math.sin(angle)])
    return {"type": "polygon", "vertices": vertices, "yaw": draw(yaw)}


@st.composite
def robot(draw: st.DrawFn) -> dict[str, Any]:
    """A robot of any motion model; its ``"m"`` (the control size) and ``"model"`` are
    returned alongside under ``_m`` and ``_model`` (popped by the callers)."""
    model = draw(st.sampled_from(["unicycle", "bicycle", "point", "linear"]))
    dt = draw(st.sampled_from([0.01, 0.1, 0.5]))
    motion: dict[str, Any] = {"model": model, "dt": dt}
    out: dict[str, Any] = {}
    if model in ("unicycle", "bicycle"):
        n, m = 3, 2
    elif model == "point":
        n, m = 2, 2
    else:
        n, m = draw(st.integers(2, 4)), draw(st.integers(1, 3))
        motion["A"] = [
            [(1.0 if i == j else 0.0) + dt * draw(UNIT) for j in range(n)] for i in range(n)
        ]
        motion["B"] = [[dt * draw(UNIT) for _ in range(m)] for _ in range(n)]
    mean = [draw(coordinate()) for _ in range(n)]
    if model in ("unicycle", "bicycle"):
        mean[2] = draw(st.floats(-math.pi, math.pi))
    out["motion"] = motion
    out["belief"] = {"mean": mean, "cov": draw(psd(n))}
    if draw(st.booleans()):
        out["process_noise"] = draw(psd(n, (0.0, 1e-8, 1e-4, 1e-2)))
    # A bicycle's steering noise must stay 6 sd inside pi/2 with |steering| <= 0.8.
    control_scales = (0.0, 1e-6, 1e-4, 1e-3) if model == "bicycle" else (0.0, 1e-4, 1e-2)
    if draw(st.booleans()):
        out["control_noise"] = draw(psd(m, control_scales))
    if model == "unicycle" and draw(st.booleans()):
        names = draw(
            st.lists(
                st.sampled_from(["velocity_scale", "yaw_rate_scale"]),
                min_size=1,
                max_size=2,
                unique=True,
            )
        )
        out["parameters"] = {
            "names": names,
            "mean": [draw(st.floats(0.5, 1.5)) for _ in names],
            "cov": draw(psd(len(names), (0.0, 1e-4, 1e-2))),
        }
    if model == "bicycle":
        wheelbase = draw(st.floats(0.5, 4.0))
        if draw(st.booleans()):
            sd = draw(st.floats(0.0, wheelbase / 10))
            out["parameters"] = {"names": ["wheelbase"], "mean": [wheelbase], "cov": [[sd * sd]]}
        else:
            motion["parameters"] = {"wheelbase": wheelbase}
    out["shape"] = draw(shape())
    out["_m"], out["_model"] = m, model
    return out


def controls(draw: st.DrawFn, m: int, model: str) -> list[list[float]]:
    steps = draw(st.integers(0, 8))
    rows = []
    for _ in range(steps):
        row = [draw(st.floats(-2.0, 2.0)) for _ in range(m)]
        if model == "bicycle":
            row[1] = draw(st.floats(-0.8, 0.8))
        rows.append(row)
    return rows


@st.composite
def obstacles(draw: st.DrawFn) -> list[dict[str, Any]]:
    return [
        {
            "id": f"o{k}",
            "shape": draw(shape()),
            "mean": [draw(coordinate()), draw(coordinate())],
            "cov": draw(psd(2, (0.0, 1e-8, 1e-4, 1e-2, 1.0))),
        }
        for k in range(draw(st.integers(0, 3)))
    ]


@st.composite
def grids(draw: st.DrawFn) -> list[dict[str, Any]]:
    out = []
    for k in range(draw(st.integers(0, 2))):
        width, height = draw(st.integers(1, 10)), draw(st.integers(1, 10))
        grid: dict[str, Any] = {
            "id": f"g{k}",
            "origin": [draw(coordinate()), draw(coordinate())],
            "resolution": draw(st.sampled_from([0.05, 0.1, 0.25, 1.0])),
            "width": width,
            "height": height,
        }
        cells = width * height
        if draw(st.booleans()):
            cell = st.one_of(st.sampled_from([0.0, 0.5, 1.0]), st.floats(0.0, 1.0))
            grid["probabilities"] = draw(st.lists(cell, min_size=cells, max_size=cells))
        else:
            cell = st.one_of(st.sampled_from([-1, 0, 100]), st.integers(-1, 100))
            grid["occupancy"] = draw(st.lists(cell, min_size=cells, max_size=cells))
            if draw(st.booleans()):
                grid["unknown_probability"] = draw(st.floats(0.0, 1.0))
        out.append(grid)
    return out


@st.composite
def sensors(draw: st.DrawFn) -> list[dict[str, Any]]:
    return [
        {
            "id": f"s{k}",
            "type": "range_bearing",
            "landmarks": [
                [draw(coordinate(10)), draw(coordinate(10))] for _ in range(draw(st.integers(1, 3)))
            ],
            "noise": draw(psd(2, (0.0, 1e-4, 1e-2))),
        }
        for k in range(draw(st.integers(0, 2)))
    ]


def monte_carlo(draw: st.DrawFn) -> dict[str, Any] | None:
    if not draw(st.booleans()):
        return None
    return {"samples": draw(st.integers(1, 300)), "seed": draw(st.integers(0, 2**63 - 1))}


def _robot(draw: st.DrawFn) -> tuple[dict[str, Any], int, str]:
    spec = draw(robot())
    return spec, spec.pop("_m"), spec.pop("_model")


@st.composite
def world(draw: st.DrawFn) -> dict[str, Any]:
    return {"obstacles": draw(obstacles()), "grids": draw(grids())}


@st.composite
def risk_body(draw: st.DrawFn) -> dict[str, Any]:
    spec, m, model = _robot(draw)
    body: dict[str, Any] = {"robot": spec, "controls": controls(draw, m, model)}
    body["sensors"] = draw(sensors())
    where = draw(st.sampled_from(["top", "inline", "ref"]))
    if where == "top":
        body.update(draw(world()))
    elif where == "inline":
        body["world"] = draw(world())
    else:
        body["world"] = {"ref": draw(st.sampled_from(STORED_REFS))}
    mc = monte_carlo(draw)
    if mc is not None:
        body["monte_carlo"] = mc
    return body


@st.composite
def batch_body(draw: st.DrawFn) -> dict[str, Any]:
    default, m, model = _robot(draw)
    candidates = []
    for k in range(draw(st.integers(1, 4))):
        candidate: dict[str, Any] = {"id": f"c{k}"}
        own_m, own_model = m, model
        if draw(st.integers(0, 3)) == 0:
            candidate["robot"], own_m, own_model = _robot(draw)
        candidate["controls"] = controls(draw, own_m, own_model)
        candidates.append(candidate)
    body: dict[str, Any] = {"robot": default, "candidates": candidates}
    body["world"] = (
        {"ref": draw(st.sampled_from(STORED_REFS))} if draw(st.booleans()) else draw(world())
    )
    body["sensors"] = draw(sensors())
    body["detail"] = draw(st.sampled_from(["full", "summary"]))
    mc = monte_carlo(draw)
    if mc is not None:
        body["monte_carlo"] = mc
    return body


@st.composite
def propagate_body(draw: st.DrawFn) -> dict[str, Any]:
    spec, m, model = _robot(draw)
    return {"robot": spec, "controls": controls(draw, m, model), "sensors": draw(sensors())}


SEMANTIC = {
    "/v1/risk": risk_body(),
    "/v1/risk/batch": batch_body(),
    "/v1/propagate": propagate_body(),
    "/v1/worlds": world(),
}


def _store_worlds() -> list[str]:
    """Worlds stored in the app before the run, for bodies that refer to them by ref."""
    with TestClient(app) as client:
        refs = []
        for example in (
            schema["/v1/worlds"]["POST"]
            .definition.raw["requestBody"]["content"]["application/json"]["examples"]
            .values()
        ):
            response = client.post(
                "/v1/worlds", json=example["value"], headers={"authorization": f"Bearer {KEY}"}
            )
            assert response.status_code == 200, response.text
            refs.append(response.json()["ref"])
    return refs


STORED_REFS = _store_worlds()


# ------------------------------------------------------------------------------ hooks


def _clamp_samples(body: object) -> None:
    """Clamp the Monte Carlo sample count of a body (any int above EXAMPLE_SAMPLES)."""
    if not isinstance(body, dict):
        return
    mc = body.get("monte_carlo")
    if isinstance(mc, dict):
        samples = mc.get("samples")
        if isinstance(samples, int) and not isinstance(samples, bool) and samples > EXAMPLE_SAMPLES:
            mc["samples"] = EXAMPLE_SAMPLES


@schema.hook
def before_add_examples(context: Any, examples: list[schemathesis.Case]) -> None:
    for case in examples:
        _clamp_samples(case.body)


@schema.hook
def map_case(context: Any, case: schemathesis.Case) -> schemathesis.Case:
    # The coverage phase builds its cases from the examples: clamp those too, so that
    # their valid variants reach the engine instead of all being the examples' 413.
    if case.meta is not None and case.meta.phase.name == "coverage":
        _clamp_samples(case.body)
    return case


@schema.hook
def flatmap_case(context: Any, case: schemathesis.Case) -> st.SearchStrategy[schemathesis.Case]:
    """In positive fuzzing of a POST, two draws in three replace the schema-generated
    body with one that makes sense to the engine."""
    semantic = SEMANTIC.get(case.operation.path)
    if (
        semantic is None
        or case.operation.method.upper() != "POST"
        or case.meta is None
        or case.meta.generation.mode != GenerationMode.POSITIVE
        or not isinstance(case.body, dict)
    ):
        return st.just(case)

    def replaced(body: dict[str, Any]) -> schemathesis.Case:
        case.body = body  # the case revalidates its metadata: still positive
        return case

    return st.one_of(st.just(case), semantic.map(replaced), semantic.map(replaced))


# ------------------------------------------------------------------------------ the test

#: Statuses by operation over the whole run (one pytest item per operation).
STATUSES: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
#: Operations whose run already failed (no need to count their 200s then).
FAILED: set[str] = set()


@pytest.fixture
def answered_200(request: pytest.FixtureRequest):
    """After an operation's run: every POST answered 200 at least MIN_OK times."""
    yield
    label = request.node.name.partition("[")[2].rstrip("]")
    method, _, path = label.partition(" ")
    seen = STATUSES[label]
    print(f"\n{label}: {dict(sorted(seen.items()))}")
    if method == "POST" and path in COMPUTE and label not in FAILED:
        assert seen[200] >= MIN_OK, (
            f"{label} answered 200 only {seen[200]} times (at least {MIN_OK} wanted): {dict(seen)}"
        )


@schema.parametrize()
@settings(
    # answered_200 counts over the whole run on purpose; the engine bodies are big.
    suppress_health_check=[
        HealthCheck.function_scoped_fixture,
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.filter_too_much,
    ]
)
def test_openapi_conformance(case: schemathesis.Case, answered_200: None) -> None:
    try:
        response = case.call()
        STATUSES[case.operation.label][response.status_code] += 1
        case.validate_response(response)
    except BaseException:
        FAILED.add(case.operation.label)
        raise
