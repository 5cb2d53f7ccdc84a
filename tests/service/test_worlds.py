"""The world cache: bounded by bytes, least recently used evicted first."""

from __future__ import annotations

import numpy as np
import pytest

from occrisk_service.engine import risk
from occrisk_service.engine.errors import LimitExceededError, WorldNotFoundError
from occrisk_service.engine.grid import OccupancyGrid
from occrisk_service.service.worlds import WorldCache, world_bytes


def world(cells: int) -> risk.World:
    grid = OccupancyGrid(np.zeros(2), 0.1, cells, 1, np.zeros(cells))
    return risk.World((), (risk.Grid("g", grid),))


def test_least_recently_used_goes_first():
    size = world_bytes(world(100))
    cache = WorldCache(3 * size)
    for ref in "abc":
        cache.put(ref, world(100))
    cache.get("a")  # now b is the least recently used
    cache.put("d", world(100))
    assert "b" not in cache and all(r in cache for r in "acd")
    assert cache.bytes == 3 * size
    with pytest.raises(WorldNotFoundError, match="'b'"):
        cache.get("b")


def test_a_world_larger_than_the_cache_is_refused():
    cache = WorldCache(1000)
    with pytest.raises(LimitExceededError, match="world_cache_bytes"):
        cache.put("big", world(1000))
    assert len(cache) == 0


def test_storing_a_ref_twice_keeps_one_copy():
    cache = WorldCache(10**6)
    cache.put("a", world(10))
    cache.put("a", world(10))
    assert len(cache) == 1 and cache.bytes == world_bytes(world(10))
