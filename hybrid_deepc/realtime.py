"""Real-time hygiene of a control loop: no garbage-collector pause inside a step, memory readings.

:class:`CollectorAtSafePoints` freezes the objects made during setup
(``gc.freeze``: the collector never traverses them again) and disables the
automatic collector for the loop; the loop calls :meth:`~CollectorAtSafePoints.collect`
where a pause costs nothing (for a hopping robot: at the apex, in flight), so
the cyclic garbage made by the loop is still reclaimed. There is no
``gc.collect()`` before the freeze: on a large heap (a test session) it can
take 100 ms, a pause a real-time link would notice.

The collection at a safe point is of the two younger generations
(``gc.collect(1)``) by default: everything allocated since the previous one,
which is where a loop's garbage is. Measured at the apexes of ``pogox run``
(DAPC with the MHE, 100 hops each, Python 3.11, a 2-core machine at load
about 10), pause p50 / mean / max: ``gc.collect(0)`` 0.045 / 0.37 / 32 ms,
``gc.collect(1)`` 0.052 / 0.055 / 0.092 ms, the full ``gc.collect()`` 0.108 /
2.3 / 36 ms (a full collection also empties the interpreter's free lists;
the maxima of many milliseconds are the process preempted on the loaded
machine). No collection freed anything there (the loop makes no cyclic
garbage); after ``gc.collect(1)`` the old generation held as many objects
as after full ones (193,942 and 194,018), after ``gc.collect(0)`` 11,000
more (survivors pile up in the middle generation). Over 950 hops (205,360
steps, ``hybrid-deepc bench-soak``) the loop's resident memory grew 4.10 MB
with ``gc.collect(1)`` and 3.77 MB with full collections (1.6 MB of either
the step-time record); the longest apex collection was 40 ms in both runs
(preemption). A loop whose cycles outlive a safe point and die later (in the
old generation by then) needs ``generation=2``.
"""

from __future__ import annotations

import gc
import resource
import time
from pathlib import Path
from types import TracebackType
from typing import Self


def resident_mb() -> float:
    """Resident memory of this process now (MB; the peak where ``/proc`` is missing)."""
    statm = Path("/proc/self/statm")
    if statm.is_file():
        pages = int(statm.read_text().split()[1])
        return pages * resource.getpagesize() / 1e6
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


class CollectorAtSafePoints:
    """Context manager: the garbage collector frozen and off, collecting only when asked.

    Parameters
    ----------
    generation : int
        The oldest generation a safe-point collection collects: 0, 1 (the
        default: the young objects) or 2 (a full collection).

    Attributes
    ----------
    collections : int
        Collections made at safe points.
    longest_ms : float
        The longest of them (ms).

    Raises
    ------
    ValueError
        For a generation other than 0, 1 or 2.
    """

    def __init__(self, generation: int = 1) -> None:
        if generation not in (0, 1, 2):
            raise ValueError(f"CollectorAtSafePoints: generation {generation!r} is not 0, 1 or 2")
        self.generation = generation
        self.collections = 0
        self.longest_ms = 0.0
        self._was_enabled = False

    def __enter__(self) -> Self:
        self._was_enabled = gc.isenabled()
        gc.freeze()
        gc.disable()
        return self

    def collect(self) -> None:
        """Collect the young garbage (:attr:`generation`; call at a safe point of the loop)."""
        start = time.perf_counter()
        gc.collect(self.generation)
        self.longest_ms = max(self.longest_ms, (time.perf_counter() - start) * 1e3)
        self.collections += 1

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
