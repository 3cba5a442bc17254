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
