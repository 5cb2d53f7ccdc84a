"""Shared fixtures and statistical assertions."""

from __future__ import annotations

import numpy as np
import pytest

from occrisk_service.engine.motion import Unicycle
from occrisk_service.engine.propagation import Uncertainty

#: Lesson lab (section 7): dt, process noise, constant control, 20 steps.
LAB_DT = 0.1
LAB_Q = np.diag([0.01**2, 0.01**2, np.deg2rad(1.0) ** 2])
LAB_U = np.array([1.0, 0.2])
LAB_STEPS = 20


def assert_within_se(estimate, truth, se, k: float = 4.0) -> None:
    """|estimate - truth| <= k standard errors, elementwise (k = 4: a false alarm has
    probability ~6e-5 per entry for a normal estimator)."""
    estimate, truth, se = (np.asarray(a, dtype=float) for a in (estimate, truth, se))
    bad = np.abs(estimate - truth) > k * se
    assert not bad.any(), (
        f"{int(bad.sum())} entries off by more than {k} SE; worst z = "
        f"{float(np.max(np.abs(estimate - truth) / np.where(se > 0, se, np.inf))):.2f}"
    )


def uncertainty(n: int, m: int, **kw) -> Uncertainty:
    """An Uncertainty with zeros everywhere except what ``kw`` sets."""
    defaults = dict(
        mean0=np.zeros(n),
        cov0=np.zeros((n, n)),
        process_noise=np.zeros((n, n)),
        control_noise=np.zeros((m, m)),
        parameter_mean=np.zeros(0),
        parameter_cov=np.zeros((0, 0)),
    )
    defaults.update(kw)
    return Uncertainty(**defaults)


@pytest.fixture
def lab():
    """The lesson's lab: model, uncertainty and controls."""
    model = Unicycle(dt=LAB_DT)
    unc = uncertainty(
        3,
        2,
        process_noise=LAB_Q,
        parameter_mean=np.ones(2),
        parameter_cov=np.zeros((2, 2)),
    )
    return model, unc, np.tile(LAB_U, (LAB_STEPS, 1))
