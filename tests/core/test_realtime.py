"""The collector of a real-time loop: frozen and off inside, collecting young garbage when asked."""

from __future__ import annotations

import gc
import weakref

import pytest

from hybrid_deepc.realtime import CollectorAtSafePoints, resident_mb

pytestmark = pytest.mark.core


class Node:
    """An object that can be part of a reference cycle."""

    def __init__(self) -> None:
        self.other: Node | None = None


def cycle() -> weakref.ref[Node]:
    """A two-node reference cycle nothing else refers to; a weak reference to one node."""
    a, b = Node(), Node()
    a.other, b.other = b, a
    return weakref.ref(a)


@pytest.mark.parametrize("generation", [0, 1, 2])
def test_the_loop_runs_without_the_collector_and_a_safe_point_reclaims_its_cycles(
    generation: int,
) -> None:
    was_enabled = gc.isenabled()
    with CollectorAtSafePoints(generation) as collector:
        assert not gc.isenabled()
        garbage = [cycle() for _ in range(1000)]  # more than the collector's threshold
        assert all(ref() is not None for ref in garbage)  # no automatic collection
        collector.collect()
        assert all(ref() is None for ref in garbage)
        assert (collector.collections, collector.generation) == (1, generation)
        assert collector.longest_ms > 0.0
    assert gc.isenabled() == was_enabled
    assert gc.get_freeze_count() == 0


def test_a_young_collection_leaves_the_frozen_setup_alone() -> None:
    was_enabled = gc.isenabled()
    gc.disable()  # no automatic collection before the freeze
    try:
        before = cycle()  # made during setup: frozen, out of every collection in the loop
        with CollectorAtSafePoints() as collector:
            collector.collect()
            assert before() is not None
        gc.collect()
        assert before() is None
    finally:
        if was_enabled:
            gc.enable()


def test_an_unknown_generation_is_refused() -> None:
    with pytest.raises(ValueError, match="generation 3 is not 0, 1 or 2"):
        CollectorAtSafePoints(3)


def test_resident_memory_is_a_positive_number_of_megabytes() -> None:
    assert 1.0 < resident_mb() < 1e6
