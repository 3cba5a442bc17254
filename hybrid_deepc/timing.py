"""Summaries of measured durations, shared by the closed loops, estimators and benchmarks."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def percentiles(durations: ArrayLike) -> dict[str, float]:
    """Median, 95th percentile and maximum of ``durations``, in their own unit.

    Parameters
    ----------
    durations : array_like, shape (k,)
        At least one finite duration (any unit: s, ms, us).

    Returns
    -------
    dict
        ``{"p50", "p95", "max"}``.

    Raises
    ------
    ValueError
        When ``durations`` is empty.
    """
    values = np.asarray(durations, dtype=float).ravel()
    if values.size == 0:
        raise ValueError("no durations to summarise")
    p50, p95 = np.percentile(values, [50, 95])
    return {"p50": float(p50), "p95": float(p95), "max": float(values.max())}


def tail_percentiles(durations: ArrayLike) -> dict[str, float]:
    """:func:`percentiles` with the tail: ``{"p50", "p95", "p99", "p99.9", "max"}``.

    Raises
    ------
    ValueError
        When ``durations`` is empty.
    """
    values = np.asarray(durations, dtype=float).ravel()
    summary = percentiles(values)  # raises on no durations
    p99, p999 = np.percentile(values, [99, 99.9])
    return {"p50": summary["p50"], "p95": summary["p95"], "p99": float(p99)} | {
        "p99.9": float(p999),
        "max": summary["max"],
    }
