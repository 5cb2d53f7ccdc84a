"""Wire-model rules that need no server: ROS grid origins, thresholds, return_samples."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from occrisk import wire


def grid(**fields) -> dict:
    return {
        "id": "map",
        "origin": [1.0, 2.0],
        "resolution": 0.5,
        "width": 2,
        "height": 1,
        "occupancy": [0, 100],
        **fields,
    }


def test_a_ros_origin_is_origin_and_yaw():
    g = wire.Grid.model_validate(grid(origin=[1.0, 2.0, 0.3]))
    assert g.origin == [1.0, 2.0]
    assert g.yaw == 0.3


def test_both_spellings_of_a_rotated_grid_are_one_world():
    a = wire.World(grids=[wire.Grid.model_validate(grid(origin=[1.0, 2.0, 0.3]))])
    b = wire.World(grids=[wire.Grid.model_validate(grid(yaw=0.3))])
    c = wire.World(grids=[wire.Grid.model_validate(grid())])
    assert wire.world_ref(a) == wire.world_ref(b) != wire.world_ref(c)


@pytest.mark.parametrize(
    "fields",
    [
        {"origin": [1.0, 2.0, 0.3], "yaw": 0.2},  # two different yaws
        {"origin": [1.0]},
        {"origin": [1.0, 2.0, 3.0, 4.0]},
    ],
)
def test_bad_origins_are_refused(fields):
    with pytest.raises(ValidationError):
        wire.Grid.model_validate(grid(**fields))


def test_the_same_yaw_given_twice_is_accepted():
    assert wire.Grid.model_validate(grid(origin=[1.0, 2.0, 0.3], yaw=0.3)).yaw == 0.3


@pytest.mark.parametrize("threshold", [0, -0.1, 1.5, True, "0.01"])
def test_a_threshold_is_a_probability_above_zero(threshold):
    body = {
        "robot": {
            "motion": {"model": "point", "dt": 0.1},
            "belief": {"mean": [0, 0], "cov": [[0, 0], [0, 0]]},
            "shape": {"type": "circle", "radius": 0.1},
        },
        "controls": [[1.0, 0.0]],
        "threshold": threshold,
    }
    with pytest.raises(ValidationError):
        wire.RiskRequest.model_validate(body)


def test_return_samples_is_a_count():
    for bad in (-1, 1.5, True):
        with pytest.raises(ValidationError):
            wire.MonteCarlo.model_validate({"samples": 10, "return_samples": bad})
    assert wire.MonteCarlo.model_validate({"samples": 10, "return_samples": 3}).return_samples == 3
