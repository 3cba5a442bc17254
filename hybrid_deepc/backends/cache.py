"""A least-recently-used cache of set-up solver instances keyed by an integer pattern."""

from __future__ import annotations

from collections import OrderedDict
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from hybrid_deepc.backends.solution import BackendError

Entry = TypeVar("Entry")


class PatternCache(Generic[Entry]):
    """Set-up solver instances keyed by an integer pattern, least recently used evicted.

    Backends key it by row-type pattern; :class:`~hybrid_deepc.control.MPCSolver`
    by encoded mode schedule (one condensation and backend each).

    A backend whose solver structure depends on the row types keeps one set-up
    instance per distinct pattern: revisiting a pattern re-uses its instance
    (vectors only), a new pattern costs one setup. At most ``capacity``
    instances are kept; beyond that the least recently used one is dropped and
    set up again if its pattern returns.

    Parameters
    ----------
    capacity : int
        Maximum number of patterns kept (at least 1).

    Attributes
    ----------
    evictions : int
        How many instances were dropped to make room so far.
    returns : int
        How many of the patterns stored were among the last ``capacity``
        evicted ones: set up again after an eviction (a cache that thrashes).
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise BackendError(
                f"cache capacity (max_patterns, max_cached_schedules) must be at least 1, "
                f"got {capacity}"
            )
        self.capacity = capacity
        self.evictions = 0
        self.returns = 0
        self._evicted: OrderedDict[bytes, None] = OrderedDict()
        self._entries: OrderedDict[bytes, Entry] = OrderedDict()

    def __len__(self) -> int:
        return len(self._entries)

    def values(self) -> list[Entry]:
        """Every instance kept, least recently used first."""
        return list(self._entries.values())

    def items(self) -> list[tuple[NDArray[np.int64], Entry]]:
        """Every ``int64`` pattern (a copy) and its instance, least recently used first."""
        return [
            (np.frombuffer(key, dtype=np.int64).copy(), entry)
            for key, entry in self._entries.items()
        ]

    def lookup(self, pattern: NDArray[np.integer]) -> Entry | None:
        """The instance set up for ``pattern``, or ``None``."""
        key = pattern.tobytes()
        entry = self._entries.get(key)
        if entry is not None:
            self._entries.move_to_end(key)
        return entry

    def store(self, pattern: NDArray[np.integer], entry: Entry) -> Entry:
        """Keep ``entry`` for ``pattern`` (evicting the oldest beyond capacity) and return it."""
        key = pattern.tobytes()
        self._entries[key] = entry
        if self._evicted.pop(key, False) is None:
            self.returns += 1
        if len(self._entries) > self.capacity:
            evicted, _ = self._entries.popitem(last=False)
            self.evictions += 1
            self._evicted[evicted] = None
            if len(self._evicted) > self.capacity:
                self._evicted.popitem(last=False)
        return entry

    def clear(self) -> None:
        """Forget every instance (on a new :meth:`~hybrid_deepc.backends.QPBackend.setup`)."""
        self._entries.clear()
        self._evicted.clear()
