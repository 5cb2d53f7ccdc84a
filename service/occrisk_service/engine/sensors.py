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
    """Range (m) and bearing (rad) to known ``landmarks`` (L, 2) with noise ``noise`` R (2, 2)."""

    landmarks: FloatArray
    noise: FloatArray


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
    d = sensor.landmarks[None, :, :] - mean[:, None, :2]  # (T+1, L, 2)
    r2 = np.einsum("tlk,tlk->tl", d, d)
    if np.any(r2 <= 0):
        raise InvalidInputError(
            "a landmark coincides with the robot's mean position; bearing undefined",
            ("landmarks",),
        )
    rng = np.sqrt(r2)
    heading = mean[:, heading_index][:, None] if heading_index is not None else 0.0
    bearing = np.arctan2(d[..., 1], d[..., 0]) - heading
    bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
    steps, landmarks, n = mean.shape[0], d.shape[1], mean.shape[1]
    h = np.zeros((steps, landmarks, 2, n))
    h[..., 0, 0] = -d[..., 0] / rng
    h[..., 0, 1] = -d[..., 1] / rng
    h[..., 1, 0] = d[..., 1] / r2
    h[..., 1, 1] = -d[..., 0] / r2
    if heading_index is not None:
        h[..., 1, heading_index] = -1.0
    s = np.einsum("tlij,tjk,tlmk->tlim", h, cov, h) + sensor.noise
    return np.stack([rng, bearing], axis=-1), 0.5 * (s + np.swapaxes(s, -1, -2))
