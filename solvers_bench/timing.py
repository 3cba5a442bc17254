"""Timing helpers shared by the benchmarks: repeated measurements and summaries."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybrid_deepc.timing import percentiles


@dataclass(frozen=True)
class TimingSummary:
    """Median, 95th percentile and maximum of repeated measurements (s)."""

    p50: float
    p95: float
    max: float
    samples: int

    @classmethod
    def of(cls, seconds: np.ndarray) -> TimingSummary:
        """Summarise an array of durations in seconds."""
        summary = percentiles(seconds)
        return cls(summary["p50"], summary["p95"], summary["max"], int(np.size(seconds)))


def time_calls(function: Callable[[], object], repeats: int, warmup: int = 1) -> np.ndarray:
    """Durations (s) of ``repeats`` calls of ``function`` after ``warmup`` untimed calls."""
    for _ in range(warmup):
        function()
    durations = np.empty(repeats)
    for index in range(repeats):
        start = time.perf_counter()
        function()
        durations[index] = time.perf_counter() - start
    return durations
