"""Range–bearing predictions: the Jacobian against central differences, wrapping."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.sensors import RangeBearingSensor, range_bearing

coordinate = st.floats(-5.0, 5.0, allow_nan=False)


def measurement(x, landmark):
    d = landmark - x[:2]
    bearing = np.arctan2(d[1], d[0]) - x[2]
    return np.array([np.hypot(*d), (bearing + np.pi) % (2 * np.pi) - np.pi])


@settings(max_examples=40, deadline=None)
@given(st.lists(coordinate, min_size=3, max_size=3), st.lists(coordinate, min_size=2, max_size=2))
def test_innovation_covariance_is_h_sigma_ht_plus_r(x, landmark):
    x, landmark = np.array(x), np.array(landmark)
    if np.linalg.norm(landmark - x[:2]) < 0.1:
        return
    g = np.random.default_rng(0).standard_normal((3, 3))
    sigma = 0.01 * g @ g.T
    r = np.diag([0.01, 0.002])
    mean, cov = range_bearing(
        RangeBearingSensor(landmark[None], r), x[None], sigma[None], heading_index=2
    )
    np.testing.assert_allclose(mean[0, 0], measurement(x, landmark), atol=1e-12)
    eps = 1e-6
    h = np.empty((2, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        diff = measurement(x + e, landmark) - measurement(x - e, landmark)
        diff[1] = (diff[1] + np.pi) % (2 * np.pi) - np.pi  # across the branch cut
        h[:, k] = diff / (2 * eps)
    np.testing.assert_allclose(cov[0, 0], h @ sigma @ h.T + r, rtol=1e-6, atol=1e-10)


def test_bearing_is_wrapped_and_world_frame_without_heading():
    sensor = RangeBearingSensor(np.array([[-1.0, -1e-9]]), np.eye(2))
    mean, _ = range_bearing(sensor, np.zeros((1, 3)), np.zeros((1, 3, 3)), heading_index=2)
    assert -np.pi <= mean[0, 0, 1] < np.pi
    mean2, _ = range_bearing(sensor, np.zeros((1, 2)), np.zeros((1, 2, 2)), heading_index=None)
    assert mean2[0, 0, 1] == pytest.approx(-np.pi, abs=1e-8)


def test_landmark_on_the_robot_is_an_input_error():
    sensor = RangeBearingSensor(np.array([[0.0, 0.0]]), np.eye(2))
    with pytest.raises(InvalidInputError):
        range_bearing(sensor, np.zeros((1, 2)), np.zeros((1, 2, 2)), heading_index=None)
