"""The service function: batch = single calls bit for bit, common random numbers,
streams that do not depend on unrelated objects or on chunking, worlds by ref, and
every refusal before any engine work."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from occrisk import wire
from occrisk_service.engine import risk
from occrisk_service.engine.errors import InvalidInputError, LimitExceededError, WorldNotFoundError
from occrisk_service.service.evaluate import RiskService
from occrisk_service.service.settings import Settings

from ..api.conftest import lab_request


@pytest.fixture(scope="module")
def service() -> RiskService:
    return RiskService()


def single(body: dict) -> wire.RiskRequest:
    return wire.RiskRequest.model_validate(body)


def batch_of(body: dict, candidates: list[dict], **extra) -> wire.BatchRequest:
    return wire.BatchRequest.model_validate(
        {
            "world": {"obstacles": body["obstacles"], "grids": body["grids"]},
            "robot": body["robot"],
            "sensors": body["sensors"],
            "monte_carlo": body["monte_carlo"],
            "candidates": candidates,
            **extra,
        }
    )


FANS = [[[1.0, w]] * 20 for w in (0.2, 0.0, -0.3)]


def test_each_candidate_equals_its_single_call_bit_for_bit(service):
    body = lab_request()
    other_robot = copy.deepcopy(body["robot"])
    other_robot["shape"] = {"type": "rectangle", "length": 0.5, "width": 0.3}
    candidates = [{"id": f"c{k}", "controls": c} for k, c in enumerate(FANS)]
    candidates.append({"id": "box", "controls": FANS[0], "robot": other_robot})
    results = service.risk_batch(batch_of(body, candidates)).results
    assert [r.id for r in results] == ["c0", "c1", "c2", "box"]
    for candidate, result in zip(candidates, results, strict=True):
        alone = service.risk(
            single(
                {
                    **body,
                    "controls": candidate["controls"],
                    "robot": candidate.get("robot", body["robot"]),
                }
            )
        )
        assert isinstance(result, wire.CandidateRisk)
        assert result.model_dump(exclude={"id", "peaks", "detail"}) == alone.model_dump()


def test_a_summary_holds_the_peaks_of_the_full_answer(service):
    body = lab_request()
    candidates = [{"id": "a", "controls": FANS[0]}]
    full = service.risk_batch(batch_of(body, candidates)).results[0]
    summary = service.risk_batch(batch_of(body, candidates, detail="summary")).results[0]
    assert isinstance(full, wire.CandidateRisk) and isinstance(summary, wire.CandidateSummary)
    assert summary.trajectory == full.trajectory and summary.peaks == full.peaks
    series = {o.id: o.p_collision for o in full.obstacles} | {
        g.id: g.p_collision for g in full.grids
    }
    for peak in summary.peaks:
        p = series[peak.id]
        assert peak.peak.analytic == max(p.analytic)
        assert peak.peak.monte_carlo == max(p.monte_carlo or [])
        assert full.times[p.analytic.index(peak.peak.analytic)] == peak.peak.analytic_time


def _series(response: wire.RiskResponse) -> dict[str, list[float] | None]:
    out = {o.id: o.p_collision.monte_carlo for o in response.obstacles}
    return out | {g.id: g.p_collision.monte_carlo for g in response.grids}


def test_removing_or_adding_an_unrelated_object_leaves_every_other_number(service):
    body = lab_request()
    body["obstacles"][0]["mean"] = [0.8, 0.2]  # near enough to be hit
    base = _series(service.risk(single(body)))
    without = copy.deepcopy(body)
    without["obstacles"] = []
    assert _series(service.risk(single(without)))["map"] == base["map"]
    more = copy.deepcopy(body)
    more["obstacles"].insert(0, {**body["obstacles"][0], "id": "o0", "mean": [1.2, 0.9]})
    widened = _series(service.risk(single(more)))
    assert widened["o1"] == base["o1"] and widened["map"] == base["map"]


def test_candidates_share_their_noise_while_their_controls_agree(service):
    """Common random numbers: the same seed gives every candidate the same initial
    state, parameters, noise and world draws, so states agree until the controls part."""
    body = lab_request()
    body["grids"] = []
    shared = 8
    straight = [[1.0, 0.0]] * 20
    turning = [[1.0, 0.0]] * shared + [[1.0, 1.5]] * (20 - shared)
    a, b = service.risk_batch(
        batch_of(body, [{"id": "a", "controls": straight}, {"id": "b", "controls": turning}])
    ).results
    assert isinstance(a, wire.CandidateRisk) and isinstance(b, wire.CandidateRisk)
    assert a.belief.monte_carlo is not None and b.belief.monte_carlo is not None
    # The state after control t depends on controls 0..t-1 only.
    assert a.belief.monte_carlo.mean[: shared + 1] == b.belief.monte_carlo.mean[: shared + 1]
    assert a.belief.monte_carlo.mean[shared + 2] != b.belief.monte_carlo.mean[shared + 2]
    pa, pb = (r.obstacles[0].p_collision.monte_carlo for r in (a, b))
    assert pa is not None and pb is not None and pa[: shared + 1] == pb[: shared + 1]


def test_results_do_not_depend_on_how_the_run_is_chunked(service, monkeypatch):
    body = lab_request()
    body["monte_carlo"]["samples"] = 1500
    whole = service.risk(single(body))
    monkeypatch.setattr(risk, "CHUNK_STATES", 1)  # one generator block per chunk
    assert risk.chunk_samples(20) < 1500
    chunked = service.risk(single(body))
    assert _series(chunked) == _series(whole)
    assert chunked.trajectory == whole.trajectory
    assert chunked.belief.monte_carlo is not None and whole.belief.monte_carlo is not None
    # Moments combine chunk by chunk: equal up to rounding.
    a, b = chunked.belief.monte_carlo, whole.belief.monte_carlo
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a.cov, b.cov, rtol=1e-9, atol=1e-15)


def test_a_stored_world_answers_as_the_inline_one(service):
    body = lab_request()
    world = wire.World.model_validate({"obstacles": body["obstacles"], "grids": body["grids"]})
    stored = service.put_world(world)
    assert stored.ref == wire.world_ref(world) and stored.obstacles == 1 and stored.grids == 1
    by_ref = {**body, "obstacles": [], "grids": [], "world": {"ref": stored.ref}}
    assert service.risk(single(by_ref)) == service.risk(single(body))
    inline = {**body, "obstacles": [], "grids": [], "world": world.model_dump()}
    assert service.risk(single(inline)) == service.risk(single(body))


def test_the_ref_is_the_content_not_the_spelling():
    body = lab_request()
    a = {"obstacles": body["obstacles"], "grids": body["grids"]}
    b = copy.deepcopy(a)
    b["obstacles"][0] = dict(reversed(list(b["obstacles"][0].items())))  # key order
    b["grids"][0]["resolution"] = 0.2000000000000000  # same float
    b["grids"][0]["unknown_probability"] = 0.5  # the default, spelled out
    c = copy.deepcopy(a)
    c["obstacles"][0]["mean"] = [1.5, 0.61]
    ref = wire.world_ref
    assert ref(wire.World.model_validate(a)) == ref(wire.World.model_validate(b))
    assert ref(wire.World.model_validate(a)) != ref(wire.World.model_validate(c))


@pytest.mark.parametrize(
    ("mutate", "loc"),
    [
        (lambda r: r.pop("robot"), ["body", "candidates", 0, "robot"]),
        (
            lambda r: r["candidates"][1].update(controls=[[1.0]]),
            ["body", "candidates", 1, "controls"],
        ),
        (lambda r: r["candidates"][1].update(id="a"), ["body", "candidates", 1, "id"]),
        (
            lambda r: r["world"]["obstacles"][0].update(cov=[[1, 2], [2, 1]]),
            ["body", "world", "obstacles", 0, "cov"],
        ),
        (
            lambda r: r["candidates"][1].update(
                robot={**r["robot"], "belief": {"mean": [0], "cov": [[0]]}}
            ),
            ["body", "candidates", 1, "robot", "belief", "mean"],
        ),
    ],
)
def test_batch_errors_name_the_candidate_and_field(service, mutate, loc):
    body = lab_request()
    raw = batch_of(body, [{"id": "a", "controls": FANS[0]}, {"id": "b", "controls": FANS[1]}])
    data = raw.model_dump(exclude_none=True)
    mutate(data)
    with pytest.raises(InvalidInputError) as info:
        service.risk_batch(wire.BatchRequest.model_validate(data))
    assert ["body", *info.value.loc[1:]] == loc


def test_world_inline_and_as_world_at_once_is_refused(service):
    body = lab_request()
    body["world"] = {"obstacles": body["obstacles"]}
    with pytest.raises(InvalidInputError) as info:
        service.risk(single(body))
    assert info.value.loc == ("body", "world")


def test_an_unknown_ref_is_world_not_found(service):
    body = lab_request()
    request = batch_of(body, [{"id": "a", "controls": FANS[0]}], world={"ref": "sha256:00"})
    with pytest.raises(WorldNotFoundError, match="sha256:00"):
        service.risk_batch(request)


def test_the_cost_model_sums_a_batch_before_any_work(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the engine ran although the batch is over its limit")

    body = lab_request()
    one = [{"id": "a", "controls": FANS[0]}]
    # About 10 ms of estimated work per candidate: one passes, fifty do not.
    service = RiskService(Settings(max_work_seconds=0.1))
    service.risk_batch(batch_of(body, one, detail="summary"))
    monkeypatch.setattr(risk, "assess", refuse)
    many = [{"id": f"c{k}", "controls": FANS[0]} for k in range(50)]
    with pytest.raises(LimitExceededError, match="max_work_seconds"):
        service.risk_batch(batch_of(body, many, detail="summary"))
    with pytest.raises(LimitExceededError, match="max_candidates"):
        RiskService(Settings(max_candidates=10)).risk_batch(batch_of(body, many))


def test_a_batch_in_many_chunks_and_passes_equals_its_single_calls(service, monkeypatch):
    """Candidates of several horizons and robots, simulated a few at a time over many
    chunks of samples: each still equals its single call bit for bit."""
    body = lab_request()
    body["monte_carlo"]["samples"] = 1100
    other_robot = copy.deepcopy(body["robot"])
    other_robot["shape"] = {"type": "rectangle", "length": 0.5, "width": 0.3}
    candidates = [{"id": f"c{k}", "controls": c} for k, c in enumerate(FANS)]
    candidates += [
        {"id": "short", "controls": FANS[2][:12]},
        {"id": "box", "controls": FANS[1], "robot": other_robot},
        {"id": "late", "controls": FANS[0]},
    ]
    monkeypatch.setattr(risk, "CHUNK_STATES", 1)  # one generator block (256 samples) per chunk
    monkeypatch.setattr(risk, "BATCH_CHUNK_FACTOR", 2 * 256 * 21)  # two candidates per pass
    results = service.risk_batch(batch_of(body, candidates)).results
    robots = [c.get("robot", body["robot"]) for c in candidates]
    singles = [
        service.risk(single({**body, "controls": c["controls"], "robot": robot}))
        for c, robot in zip(candidates, robots, strict=True)
    ]
    assert all(isinstance(r, wire.CandidateRisk) for r in results)
    batch = [r.model_dump(exclude={"id", "peaks", "detail"}) for r in results]
    assert batch == [s.model_dump() for s in singles]


def test_an_engine_error_names_the_candidate(service):
    body = lab_request()
    body["sensors"] = []
    exploding = copy.deepcopy(body["robot"])  # the belief overflows: covariance x 1e30 a step
    exploding["motion"] = {
        "model": "linear",
        "dt": 0.1,
        "A": [[1e15, 0], [0, 1e15]],
        "B": [[1, 0], [0, 1]],
    }
    exploding["belief"] = {"mean": [0, 0], "cov": [[0.01, 0], [0, 0.01]]}
    exploding.update(process_noise=[[1e-4, 0], [0, 1e-4]], control_noise=[[0, 0], [0, 0]])
    exploding.pop("parameters")
    candidates = [
        {"id": "a", "controls": FANS[0]},
        {"id": "b", "controls": [[0.0, 0.0]] * 20, "robot": exploding},
    ]
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(InvalidInputError) as info:
        service.risk_batch(batch_of(body, candidates))
    assert info.value.loc == ("body", "candidates", 1, "controls")
    assert "overflowed" in info.value.message  # found by the engine, not the converter
