"""Linear and unicycle scenarios shared by the trajectory-bound tests, with their
whole-trajectory simulations (each obstacle centre drawn once per trajectory)."""

from __future__ import annotations

import numpy as np

from occrisk_service.engine.motion import LinearModel, PointModel, Unicycle
from occrisk_service.engine.obstacles import Obstacle
from occrisk_service.engine.propagation import Belief, Uncertainty, propagate
from occrisk_service.engine.shapes import Circle

from ..conftest import uncertainty


def point_scenario(
    rng: np.random.Generator, obstacles: int, steps: int = 15
) -> tuple[PointModel, Uncertainty, np.ndarray, list[Obstacle]]:
    """A point robot (dt 0.2 s) heading +x past ``obstacles`` random Gaussian circles."""
    model = PointModel(dt=0.2)
    unc = uncertainty(
        2,
        2,
        mean0=np.array([-1.5, rng.uniform(-0.4, 0.4)]),
        cov0=np.diag(rng.uniform(0.002, 0.03, 2)),
        process_noise=np.diag(rng.uniform(1e-4, 3e-3, 2)),
    )
    controls = np.column_stack([np.full(steps, 1.0), rng.normal(0.0, 0.3, steps)])
    obs = [
        Obstacle(
            f"o{k}",
            Circle(rng.uniform(0.15, 0.35)),
            np.array([rng.uniform(-1.0, 1.5), rng.uniform(-0.5, 0.5)]),
            np.diag(rng.uniform(0.001, 0.03, 2)),
        )
        for k in range(obstacles)
    ]
    return model, unc, controls, obs


def point_trajectory_mc(
    model: PointModel,
    unc: Uncertainty,
    controls: np.ndarray,
    obs: list[Obstacle],
    robot_radius: float,
    count: int,
    rng: np.random.Generator,
) -> float:
    """Whole trajectories of x' = x + dt u + w with each centre drawn once."""
    x = rng.multivariate_normal(unc.mean0, unc.cov0, size=count)
    centres = [rng.multivariate_normal(o.mean, o.cov, size=count) for o in obs]
    hit = np.zeros(count, dtype=bool)
    for t in range(controls.shape[0] + 1):
        for o, c in zip(obs, centres, strict=True):
            hit |= np.hypot(*(x - c).T) <= robot_radius + o.shape.radius
        if t < controls.shape[0]:
            noise = rng.multivariate_normal(np.zeros(2), unc.process_noise, size=count)
            x = x + model.dt * controls[t] + noise
    return hit.mean()


def simulated_linear_model(steps: int, seed: int, count: int) -> tuple[Belief, np.ndarray]:
    """A 4-state linear model (position, damped velocity) with process and control noise:
    its belief and the deviations from their mean of ``count`` simulated trajectories,
    (count, T+1, 4)."""
    dt = 0.2
    a = np.block([[np.eye(2), dt * np.eye(2)], [np.zeros((2, 2)), 0.9 * np.eye(2)]])
    b = np.vstack([0.5 * dt**2 * np.eye(2), dt * np.eye(2)])
    model = LinearModel(dt=dt, a=a, b=b)
    q = np.diag([1e-3, 2e-3, 4e-3, 3e-3])
    mc = np.array([[0.02, 0.005], [0.005, 0.01]])
    unc = uncertainty(
        4,
        2,
        mean0=np.array([0.0, 1.0, 0.5, 0.0]),
        cov0=np.diag([0.05, 0.02, 0.01, 0.01]) + 0.004,
        process_noise=q,
        control_noise=mc,
    )
    controls = np.column_stack([np.sin(0.3 * np.arange(steps)), np.ones(steps)])
    belief = propagate(model, unc, controls)
    rng = np.random.default_rng(seed)
    x = rng.multivariate_normal(unc.mean0, unc.cov0, size=count)
    xs = [x]
    for t in range(steps):
        u = controls[t] + rng.multivariate_normal(np.zeros(2), mc, size=count)
        x = x @ a.T + u @ b.T + rng.multivariate_normal(np.zeros(4), q, size=count)
        xs.append(x)
    d = np.stack(xs, axis=1)
    return belief, d - d.mean(axis=0)


def uncertain_unicycle() -> tuple[Unicycle, Uncertainty]:
    """A unicycle with process, control and parameter noise (both parameters uncertain)."""
    unc = uncertainty(
        3,
        2,
        mean0=np.array([0.0, 0.0, 0.3]),
        cov0=np.diag([0.01, 0.02, 0.01]),
        process_noise=np.diag([1e-4, 1e-4, 3e-4]),
        control_noise=np.diag([0.01, 0.004]),
        parameter_mean=np.ones(2),
        parameter_cov=np.diag([0.04, 0.01]),
    )
    return Unicycle(dt=0.1), unc
