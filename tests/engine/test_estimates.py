"""The noise layout of the estimators drives the same simulation as the streams."""

from __future__ import annotations

import numpy as np
import pytest

from occrisk_service.engine.estimates import NoiseLayout
from occrisk_service.engine.motion import Unicycle
from occrisk_service.engine.sampling import StreamDraws, simulate_many
from occrisk_service.engine.streams import CONTROL_NOISE, PROCESS_NOISE, Streams

from ..conftest import uncertainty


@pytest.mark.parametrize("process", [True, False])
def test_layout_draws_reproduce_the_stream_simulation(process: bool) -> None:
    model = Unicycle(dt=0.1)
    unc = uncertainty(
        3,
        2,
        cov0=np.diag([0.01, 0.02, 0.003]),
        process_noise=np.diag([1e-4, 1e-4, 1e-3]) if process else np.zeros((3, 3)),
        control_noise=np.diag([0.01, 0.002]),
        parameter_mean=np.ones(2),
        parameter_cov=np.diag([0.01, 0.0]),
    )
    controls = np.column_stack([np.ones(6), np.linspace(-1, 1, 6)])[None]
    draws = StreamDraws(Streams(7), 0, 300, 6)
    expected, _ = simulate_many(model, unc, controls, draws)
    layout = NoiseLayout.of(unc, 6)
    steps = [draws.all_steps(CONTROL_NOISE, 2)]
    if process:
        steps.append(draws.all_steps(PROCESS_NOISE, 3))
    z = np.concatenate(
        [
            draws.once(1, 3),
            draws.once(2, 2),
            np.concatenate(steps, axis=2).transpose(1, 0, 2).reshape(300, -1),
        ],
        axis=1,
    )
    assert z.shape[1] == layout.dim == 3 + 2 + 6 * (2 + 3 * process)
    found, _ = simulate_many(model, unc, controls, layout.draws(z))
    np.testing.assert_array_equal(found, expected)


def test_layout_rejects_a_wrong_width() -> None:
    unc = uncertainty(3, 2, parameter_mean=np.ones(2), parameter_cov=np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"\(N, "):
        NoiseLayout.of(unc, 4).draws(np.zeros((5, 3)))
