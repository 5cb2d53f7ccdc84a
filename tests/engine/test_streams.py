"""Random streams: one SeedSequence per role, blocks independent of chunking."""

from __future__ import annotations

import numpy as np
import pytest

from occrisk_service.engine import streams
from occrisk_service.engine.streams import BLOCK_SAMPLES, StepNoise, Streams


def test_a_run_drawn_in_chunks_equals_the_run_drawn_whole():
    s = Streams(7)
    n = 3 * BLOCK_SAMPLES + 17
    whole = s.standard_normal(streams.OBSTACLE, 0, n, 2, "person")
    parts = [
        s.standard_normal(streams.OBSTACLE, start, min(n, start + BLOCK_SAMPLES), 2, "person")
        for start in range(0, n, BLOCK_SAMPLES)
    ]
    assert np.array_equal(whole, np.concatenate(parts))


def test_step_noise_of_a_chunk_equals_that_of_the_whole_run():
    s = Streams(11)
    n = 2 * BLOCK_SAMPLES
    whole = StepNoise.of(s, streams.PROCESS_NOISE, 0, n)
    second = StepNoise.of(s, streams.PROCESS_NOISE, BLOCK_SAMPLES, n)
    for _ in range(3):  # three steps
        assert np.array_equal(whole.next(3)[BLOCK_SAMPLES:], second.next(3))


@pytest.mark.parametrize(
    ("a", "b"),
    [
        ((streams.INITIAL_STATE, None), (streams.PARAMETERS, None)),
        ((streams.CONTROL_NOISE, None), (streams.PROCESS_NOISE, None)),
        ((streams.OBSTACLE, "a"), (streams.OBSTACLE, "b")),
        ((streams.OBSTACLE, "a"), (streams.GRID, "a")),
    ],
)
def test_roles_and_ids_have_independent_streams(a, b):
    s = Streams(3)
    x = s.standard_normal(a[0], 0, 4096, 1, a[1]).ravel()
    y = s.standard_normal(b[0], 0, 4096, 1, b[1]).ravel()
    assert not np.array_equal(x, y)
    # Independent standard normals: the sample correlation is ~N(0, 1/4096).
    assert abs(np.corrcoef(x, y)[0, 1]) < 4 / np.sqrt(4096)


def test_an_id_keeps_its_stream_whatever_else_the_world_holds():
    assert np.array_equal(
        Streams(5).standard_normal(streams.OBSTACLE, 0, 10, 2, "cart"),
        Streams(5).standard_normal(streams.OBSTACLE, 0, 10, 2, "cart"),
    )
    assert Streams(5).grid_seed("map") == Streams(5).grid_seed("map")
    assert Streams(5).grid_seed("map") != Streams(6).grid_seed("map")
    assert Streams(5).grid_seed("map") != Streams(5).grid_seed("map2")


def test_draws_are_standard_normal():
    z = Streams(1).standard_normal(streams.PROCESS_NOISE, 0, 40_000, 1).ravel()
    se = 1 / np.sqrt(z.size)
    assert abs(z.mean()) < 4 * se
    assert abs(z.var() - 1) < 4 * np.sqrt(2) * se


def test_a_start_inside_a_block_is_refused():
    with pytest.raises(ValueError, match="multiple of"):
        Streams(1).standard_normal(streams.OBSTACLE, 3, 10, 2, "x")


def test_all_steps_at_once_equal_the_steps_one_by_one():
    """A block's per-step noise drawn in one call is its stream split step by step."""
    s = Streams(13)
    start, stop, steps = BLOCK_SAMPLES, 3 * BLOCK_SAMPLES + 40, 7
    every = s.step_normals(streams.CONTROL_NOISE, start, stop, steps, 2)
    assert every.shape == (steps, stop - start, 2)
    one_by_one = StepNoise.of(s, streams.CONTROL_NOISE, start, stop)
    for t in range(steps):
        assert np.array_equal(every[t], one_by_one.next(2))
