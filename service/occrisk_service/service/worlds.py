"""Stored worlds: preprocessed obstacles and grids by content hash, in a bounded LRU cache."""

from __future__ import annotations

import threading
from collections import OrderedDict

from ..engine import risk
from ..engine.errors import LimitExceededError, WorldNotFoundError

#: Bytes charged per obstacle (shape, mean, covariance, bookkeeping).
_OBSTACLE_BYTES = 2048


def world_bytes(world: risk.World) -> int:
    """Memory a preprocessed world holds: its grids' arrays and a fixed charge per obstacle."""
    # Per cell: probability and log survival (float64), occupied-cell sums (int32) and,
    # for ROS grids, the unknown-cell mask (bool).
    grids = sum(g.grid.n_cells * (8 + 8 + 4 + (g.unknown is not None)) for g in world.grids)
    return grids + _OBSTACLE_BYTES * len(world.obstacles)


class WorldCache:
    """Preprocessed worlds by ref, least recently used evicted first once the total of
    :func:`world_bytes` would exceed ``max_bytes``. Safe to share between threads."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._worlds: OrderedDict[str, tuple[risk.World, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._worlds)

    @property
    def bytes(self) -> int:
        """Bytes held now."""
        return self._bytes

    def get(self, ref: str) -> risk.World:
        """The world stored under ``ref``; WorldNotFoundError (404) if none is."""
        with self._lock:
            entry = self._worlds.get(ref)
            if entry is None:
                raise WorldNotFoundError(ref)
            self._worlds.move_to_end(ref)
            return entry[0]

    def __contains__(self, ref: str) -> bool:
        with self._lock:
            return ref in self._worlds

    def put(self, ref: str, world: risk.World) -> None:
        """Store ``world`` under ``ref``, evicting the least recently used as needed.

        Raises
        ------
        LimitExceededError
            If the world alone is larger than the cache (``world_cache_bytes``).
        """
        size = world_bytes(world)
        if size > self.max_bytes:
            raise LimitExceededError("world_cache_bytes", size, self.max_bytes)
        with self._lock:
            if ref in self._worlds:
                self._worlds.move_to_end(ref)
                return
            while self._worlds and self._bytes + size > self.max_bytes:
                _, (_, evicted) = self._worlds.popitem(last=False)
                self._bytes -= evicted
            self._worlds[ref] = (world, size)
            self._bytes += size
