"""Predicted measurements and innovation covariances (lesson, section 3).

For a range–bearing sensor and a landmark l, h(x) = (|l - p|, atan2(l_y - p_y,
l_x - p_x) - phi) with p the planar position and phi the heading (world-frame
bearing for models without a heading). Linearized at the belief mean,

    y_t ~ N(h(mu_t), S_t),   S_t = H_t Sigma_t H_t^T + R,   H_t = dh/dx at mu_t.

These describe what the sensor would report along an open-loop trajectory; they
do not change the distribution of the true state, so they do not change the
collision probabilities (only a filter that uses them in closed loop would).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class RangeBearingSensor:
    """Range (m) and bearing (rad) to known ``landmarks`` (L, 2) with noise ``noise`` R (2, 2).

    ``max_range`` (m) and ``field_of_view`` (rad, full width about the heading) limit
    which landmarks a closed-loop filter measures, judged on the nominal state
    (:mod:`feedback`); None (the default) is no limit: every landmark is measured,
    however far and whether ahead or behind. They do not change the predicted
    measurements below, which are reported for every landmark.
    """

    landmarks: FloatArray
    noise: FloatArray
    max_range: float | None = None
    field_of_view: float | None = None

    def __post_init__(self) -> None:
        if self.max_range is not None and not (np.isfinite(self.max_range) and self.max_range > 0):
            raise InvalidInputError("must be a finite number > 0 (m)", ("max_range",))
        fov = self.field_of_view
        if fov is not None and not (np.isfinite(fov) and 0 < fov <= 2 * np.pi):
            raise InvalidInputError("must be in (0, 2 pi] (rad)", ("field_of_view",))


def range_bearing(
    sensor: RangeBearingSensor, mean: FloatArray, cov: FloatArray, heading_index: int | None
) -> tuple[FloatArray, FloatArray]:
    """Predicted measurement means and innovation covariances.

    Parameters
    ----------
    sensor : RangeBearingSensor
    mean : array (T+1, n)
        Belief means; position is components 0 and 1.
    cov : array (T+1, n, n)
        Belief covariances.
    heading_index : int or None
        State index of the heading, or None for a world-frame bearing.

    Returns
    -------
    measurement_mean : array (T+1, L, 2)
        (range, bearing) with the bearing wrapped to [-pi, pi).
    innovation_cov : array (T+1, L, 2, 2)
        S = H Sigma H^T + R.

    Raises
    ------
    InvalidInputError
        If a belief mean coincides with a landmark (the bearing is undefined there).
    """
    values, h, r2 = range_bearing_jacobian(sensor.landmarks, mean, heading_index)
    if np.any(r2 <= 0):
        raise InvalidInputError(
            "a landmark coincides with the robot's mean position; bearing undefined",
            ("landmarks",),
        )
    s = np.einsum("tlij,tjk,tlmk->tlim", h, cov, h) + sensor.noise
    return values, 0.5 * (s + np.swapaxes(s, -1, -2))


def range_bearing_jacobian(
    landmarks: FloatArray, states: FloatArray, heading_index: int | None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Range-bearing measurements h(x) and their Jacobians at a batch of states.

    Parameters
    ----------
    landmarks : array (L, 2)
        Landmark positions (m).
    states : array (N, n)
        States; position is components 0 and 1.
    heading_index : int or None
        State index of the heading, or None for a world-frame bearing.

    Returns
    -------
    values : array (N, L, 2)
        (range m, bearing rad), the bearing wrapped to [-pi, pi).
    jacobian : array (N, L, 2, n)
        dh/dx.
    r2 : array (N, L)
        Squared ranges (m^2). Where one is 0 (a state on a landmark) the Jacobian is
        undefined; it is computed with r2 floored at the smallest normal float, so a
        sampled state there (probability 0) cannot fail a batch. Callers that must
        refuse it check ``r2``.
    """
    d = landmarks[None, :, :] - states[:, None, :2]  # (N, L, 2)
    r2 = np.einsum("tlk,tlk->tl", d, d)
    safe = np.maximum(r2, np.finfo(float).tiny)
    rng = np.sqrt(safe)
    heading = states[:, heading_index][:, None] if heading_index is not None else 0.0
    bearing = np.arctan2(d[..., 1], d[..., 0]) - heading
    bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
    count, n_marks, n = states.shape[0], d.shape[1], states.shape[1]
    h = np.zeros((count, n_marks, 2, n))
    h[..., 0, 0] = -d[..., 0] / rng
    h[..., 0, 1] = -d[..., 1] / rng
    h[..., 1, 0] = d[..., 1] / safe
    h[..., 1, 1] = -d[..., 0] / safe
    if heading_index is not None:
        h[..., 1, heading_index] = -1.0
    return np.stack([rng, bearing], axis=-1), h, r2
