"""Conversion of user input to real numbers and arrays, with typed errors.

Every public boundary (trajectories, bounds, weights, parameter values,
predictor arguments, backend vectors) converts through these helpers, so that
strings, ragged nested lists, complex numbers and other non-numbers raise the
caller's error type with a message that names what was given, instead of
numpy's ValueError/TypeError or a silently dropped imaginary part.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.errors import HybridDeepcError


def real_array(value: object, what: str, error: type[HybridDeepcError]) -> FloatArray:
    """``value`` as a float array; anything that is not real numbers raises ``error``.

    Parameters
    ----------
    value : array_like
        Numbers, nested sequences of numbers (rectangular) or an array of a
        real or boolean dtype.
    what : str
        What the value is, for the message (e.g. ``"parameter 'x0'"``).
    error : type
        The error class to raise (a :class:`~hybrid_deepc.errors.HybridDeepcError`).

    Raises
    ------
    error
        On strings, ragged sequences, complex or object entries.
    """
    if isinstance(value, np.ndarray) and value.dtype.kind in "fiub":
        return value.astype(float, copy=False)
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as caught:
        raise error(f"{what} must be an array of real numbers ({caught})") from None
    if array.dtype.kind not in "fiub":
        kind = {"c": "complex numbers", "U": "text", "S": "bytes"}.get(
            array.dtype.kind, f"values of type {array.dtype}"
        )
        raise error(f"{what} must be real numbers, got {kind}")
    return array.astype(float, copy=False)


def real_scalar(value: Any, what: str, error: type[HybridDeepcError]) -> float:
    """``value`` as a Python float (a real number, not a string or complex), else ``error``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise error(f"{what} must be a real number, got {value!r}")
    return float(value)


def positive_scalar(value: Any, what: str, error: type[HybridDeepcError]) -> float:
    """``value`` as a finite positive float, else ``error`` naming ``what``."""
    number = real_scalar(value, what, error)
    if not (math.isfinite(number) and number > 0):
        raise error(f"{what} must be a positive finite number, got {value!r}")
    return number
