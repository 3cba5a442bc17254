"""Array type aliases used across the package (annotations only).

Attributes
----------
FloatArray
    A ``numpy.ndarray`` of ``float64``, any shape (the docstrings give it).
IntArray
    A ``numpy.ndarray`` of ``int64``, any shape (indices, encoded schedules).
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

FloatArray: TypeAlias = NDArray[np.float64]
IntArray: TypeAlias = NDArray[np.int64]

__all__ = ["FloatArray", "IntArray"]
