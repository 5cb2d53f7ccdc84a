"""The batch-first engine: every candidate of a batch gets, bit for bit, what it gets
alone (the pieces vectorized across candidates, then assess_batch end to end)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from occrisk_service.engine import risk
from occrisk_service.engine.disc import log_p_disc
from occrisk_service.engine.errors import InvalidInputError
from occrisk_service.engine.grid import OccupancyGrid
from occrisk_service.engine.motion import Bicycle, MotionModel, PointModel, Unicycle
from occrisk_service.engine.obstacles import (
    AnalyticCase,
    Obstacle,
    analytic_collisions,
    analytic_collisions_many,
)
from occrisk_service.engine.propagation import propagate, propagate_many
from occrisk_service.engine.sampling import StreamDraws, chunk_moments, simulate, simulate_many
from occrisk_service.engine.shapes import Circle, SimplePolygon, rectangle
from occrisk_service.engine.streams import BLOCK_SAMPLES, Streams

from ..conftest import uncertainty

MODELS = [Unicycle(dt=0.1), Bicycle(dt=0.1, wheelbase=2.0), PointModel(dt=0.1)]


def noisy(model: MotionModel) -> risk.Uncertainty:
    """Every source of randomness on: initial state, parameters, control and process noise."""
    n, m, p = model.n_state, model.n_control, model.nominal_parameters.size
    return uncertainty(
        n,
        m,
        cov0=np.diag(np.linspace(0.01, 0.02, n)),
        process_noise=1e-4 * np.eye(n),
        control_noise=np.diag(np.linspace(0.01, 0.001, m)),
        parameter_mean=model.nominal_parameters,
        parameter_cov=0.0025 * np.eye(p),
    )


def fan(model: MotionModel, count: int, steps: int) -> np.ndarray:
    """Controls (count, steps, m): forward speed 1 and a different second control each."""
    controls = np.zeros((count, steps, model.n_control))
    controls[..., 0] = 1.0
    controls[..., 1] = np.linspace(-0.3, 0.3, count)[:, None]
    return controls


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_simulate_many_gives_each_candidate_its_single_run(model: MotionModel):
    unc, controls = noisy(model), fan(model, 5, 12)
    start, stop = BLOCK_SAMPLES, BLOCK_SAMPLES + 700  # a chunk that is not the first
    states, parameters = simulate_many(
        model, unc, controls, StreamDraws(Streams(9), start, stop, 12)
    )
    assert states.shape == (5, 700, 13, model.n_state)
    for c in range(5):
        alone, p = simulate(model, unc, controls[c], StreamDraws(Streams(9), start, stop, 12))
        assert np.array_equal(states[c], alone) and np.array_equal(parameters, p)
    # Common random numbers: every candidate starts from the same sampled states.
    assert np.array_equal(states[0, :, 0], states[4, :, 0])
    assert not np.array_equal(states[0, :, 12], states[4, :, 12])


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_propagate_many_gives_each_candidate_its_single_belief(model: MotionModel):
    unc, controls = noisy(model), fan(model, 4, 9)
    for controls_c, belief in zip(controls, propagate_many(model, unc, controls), strict=True):
        alone = propagate(model, unc, controls_c)
        assert np.array_equal(belief.mean, alone.mean)
        assert np.array_equal(belief.cov, alone.cov)
        assert np.array_equal(belief.parameter_cross_cov, alone.parameter_cross_cov)


def test_chunk_moments_of_a_candidate_do_not_depend_on_the_others():
    states = np.random.default_rng(2).normal(size=(6, 333, 8, 3))
    mean, scatter = chunk_moments(states)
    for c in (0, 5):
        alone_mean, alone_scatter = chunk_moments(states[c : c + 1])
        assert np.array_equal(mean[c], alone_mean[0])
        assert np.array_equal(scatter[c], alone_scatter[0])
    centred = states[2] - states[2].mean(axis=0)
    np.testing.assert_allclose(
        scatter[2], np.einsum("sti,stj->tij", centred, centred), rtol=1e-12, atol=1e-12
    )


def random_discs(rng: np.random.Generator, count: int) -> tuple[np.ndarray, ...]:
    """Disc cases in every regime p_disc distinguishes: inside and far outside the disc,
    tiny and huge spreads, rank one and zero covariances."""
    radius = 10 ** rng.uniform(-1, 1, count)
    sx, sy = 10 ** rng.uniform(-4, 1, count), 10 ** rng.uniform(-4, 1, count)
    kind = rng.integers(0, 6, count)
    sy = np.where(kind == 0, 0.0, sy)  # rank one
    sx = np.where(kind == 1, 0.0, sx)
    sy = np.where(kind == 1, 0.0, sy)  # zero
    theta = rng.uniform(0, np.pi, count)
    c, s = np.cos(theta), np.sin(theta)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    cov = rot @ (np.eye(2) * np.stack([sx**2, sy**2], -1)[:, None, :]) @ rot.transpose(0, 2, 1)
    distance = radius * 10 ** rng.uniform(-2, 1.5, count)
    mean = distance[:, None] * np.stack([np.cos(3 * theta), np.sin(3 * theta)], -1)
    return mean, 0.5 * (cov + cov.transpose(0, 2, 1)), radius


def test_disc_rows_do_not_depend_on_the_rows_beside_them():
    rng = np.random.default_rng(11)
    mean, cov, radius = random_discs(rng, 1500)
    whole = log_p_disc(mean, cov, radius)
    assert np.isfinite(whole).mean() > 0.5 and (whole > -np.inf).any()
    for size in (1, 7, 300):
        for _ in range(4):
            rows = rng.permutation(mean.shape[0])[:size]
            part = log_p_disc(mean[rows], cov[rows], radius[rows])
            np.testing.assert_array_equal(part, whole[rows])


def test_analytic_collisions_of_many_cases_equal_each_case_alone():
    rng = np.random.default_rng(5)
    obstacles = [
        Obstacle("disc", Circle(0.3), np.array([1.0, 0.2]), np.diag([0.02, 0.01])),
        Obstacle("box", rectangle(0.6, 0.4, 0.3), np.array([0.5, -0.4]), 0.01 * np.eye(2)),
    ]
    cases = []
    for shape, turns in ((Circle(0.2), True), (rectangle(0.5, 0.3), True), (Circle(0.4), False)):
        means = [rng.normal(size=(15, 2)) for _ in obstacles]
        covs = [np.eye(2) * rng.uniform(0.01, 0.1, (15, 1, 1)) for _ in obstacles]
        cases.append(AnalyticCase(shape, means, covs, robot_turns=turns))
    many = analytic_collisions_many(cases, obstacles)
    for case, found in zip(cases, many, strict=True):
        alone = analytic_collisions(
            case.robot_shape,
            case.relative_means,
            case.relative_covs,
            obstacles,
            robot_turns=case.robot_turns,
        )
        for a, b in zip(found, alone, strict=True):
            assert a.kind == b.kind and a.method == b.method
            assert np.array_equal(a.value, b.value)


def assert_same(a: object, b: object, path: str = "report") -> None:
    """Dataclasses, lists and arrays equal bit for bit (NaN equal to NaN)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, list | tuple):
        assert isinstance(b, list | tuple) and len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{k}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and np.array_equal(a, b, equal_nan=True), path
    else:
        assert a == b, path


L_SHAPE = SimplePolygon(np.array([[0, 0], [0.6, 0], [0.6, 0.2], [0.2, 0.2], [0.2, 0.5], [0, 0.5]]))


def star(points: int, outer: float) -> SimplePolygon:
    """A star with many convex parts: its pairs with another star exceed the part-pair
    budget, so FCL decides some of them."""
    angle = np.pi * np.arange(2 * points) / points
    radius = np.where(np.arange(2 * points) % 2 == 0, outer, 0.5 * outer)
    return SimplePolygon(np.column_stack([radius * np.cos(angle), radius * np.sin(angle)]))


def mixed_world() -> risk.World:
    """Circle, rectangle and non-convex obstacles, and a grid with a wall, near a fan."""
    p = np.zeros((12, 20))
    p[8, :] = 0.9
    p[2, 14:] = 0.4
    grid = OccupancyGrid(np.array([-1.0, -1.0]), 0.2, 20, 12, p)
    return risk.World(
        (
            Obstacle("o1", Circle(0.3), np.array([1.2, 0.4]), 0.01 * np.eye(2)),
            Obstacle("box", rectangle(0.4, 0.3, 0.5), np.array([0.8, -0.3]), 0.005 * np.eye(2)),
            Obstacle("ell", L_SHAPE, np.array([1.6, -0.2]), 0.004 * np.eye(2)),
            Obstacle("star", star(20, 0.3), np.array([0.6, 0.3]), 0.004 * np.eye(2)),
        ),
        (risk.Grid("map", grid),),
    )


def test_a_batch_gives_each_candidate_its_single_report(monkeypatch):
    """Mixed robots (circle, rectangle, non-convex: FCL queries counted per candidate) and
    horizons, several chunks of samples and several candidates per chunk: every report,
    kept trajectories included, equals the candidate's alone."""
    model = Unicycle(dt=0.1)
    unc = noisy(model)
    robots = [
        risk.Robot(model, unc, Circle(0.2)),
        risk.Robot(model, unc, rectangle(0.5, 0.3)),
        risk.Robot(model, unc, star(20, 0.25)),
    ]
    controls = fan(model, 4, 14)
    candidates = [risk.Candidate(robots[0], c) for c in controls]
    candidates += [
        risk.Candidate(robots[1], controls[1]),
        risk.Candidate(robots[0], controls[2, :9]),
    ]
    candidates += [risk.Candidate(robots[2], controls[3])]
    monkeypatch.setattr(risk, "CHUNK_STATES", 1)  # one generator block per chunk
    monkeypatch.setattr(risk, "BATCH_CHUNK_FACTOR", 2 * BLOCK_SAMPLES * 15)  # two per pass
    options = risk.MonteCarloOptions(3 * BLOCK_SAMPLES + 50, 17, return_samples=300)
    world = mixed_world()
    reports = risk.assess_batch(candidates, world, monte_carlo=options)
    assert reports[-1].monte_carlo is not None and reports[-1].monte_carlo.fcl_queries > 0
    for candidate, report in zip(candidates, reports, strict=True):
        alone = risk.assess(candidate.robot, candidate.controls, world, monte_carlo=options)
        assert_same(report, alone)


def test_batch_errors_name_the_candidate():
    model = Unicycle(dt=0.1)
    robot = risk.Robot(model, noisy(model), Circle(0.2))
    fine, huge = fan(model, 2, 5)
    huge[:, 0] = 1e306  # the belief overflows
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(InvalidInputError) as info:
        risk.assess_batch([risk.Candidate(robot, fine), risk.Candidate(robot, huge)])
    assert info.value.loc == ("candidates", 1, "controls")
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(InvalidInputError) as alone:
        risk.assess(robot, huge)
    assert alone.value.loc == ("controls",)
