"""``monte_carlo.return_samples``: the first K sampled trajectories through the service,
with their first collisions; bounded and validated."""

from __future__ import annotations

import numpy as np
import pytest

from occrisk import wire
from occrisk_service.engine.errors import InvalidInputError, LimitExceededError
from occrisk_service.service.evaluate import RiskService
from occrisk_service.service.settings import Settings

from ..api.conftest import lab_request


def lab(**monte_carlo) -> wire.RiskRequest:
    body = lab_request()
    body["monte_carlo"] = {**body["monte_carlo"], **monte_carlo}
    return wire.RiskRequest.model_validate(body)


def test_the_first_k_trajectories_and_where_they_first_collided():
    service = RiskService()
    plain = service.risk(lab(samples=1000, seed=3))
    answer = service.risk(lab(samples=1000, seed=3, return_samples=40))
    sampled = answer.monte_carlo.trajectories
    assert len(sampled) == 40
    assert np.shape(sampled[0].states) == (len(answer.times), 3)
    # Returning samples changes no number.
    assert answer.trajectory == plain.trajectory
    assert answer.obstacles == plain.obstacles and answer.grids == plain.grids
    ids = {o.id for o in answer.obstacles} | {g.id for g in answer.grids}
    hits = [s.first_collision for s in sampled if s.first_collision is not None]
    assert hits, "the lab's trajectories collide about half the time"
    for hit in hits:
        assert hit.object in ids
        assert hit.time == pytest.approx(answer.times[hit.state])
    states = np.array([s.states for s in sampled])
    assert np.all(np.isfinite(states))
    np.testing.assert_array_equal(states[:, 0], np.zeros((40, 3)))  # the lab starts certain


def test_more_than_the_samples_is_refused():
    with pytest.raises(InvalidInputError) as info:
        RiskService().risk(lab(samples=10, return_samples=11))
    assert info.value.loc == ("body", "monte_carlo", "return_samples")


def test_more_than_the_limit_is_refused():
    service = RiskService(Settings(max_return_samples=5))
    with pytest.raises(LimitExceededError) as info:
        service.risk(lab(samples=100, return_samples=6))
    assert str(info.value).startswith("max_return_samples = 6 exceeds")
