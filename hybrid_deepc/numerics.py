"""Numeric helpers of the per-step hot paths, shared by the compiler and the backends.

At the size of a DAPC step (vectors of a few hundred entries) the cost of a
numpy call is its overhead, not its arithmetic: these helpers keep the common
case to one or two C calls.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from hybrid_deepc.arrays import FloatArray

#: Matrices with at most this many entries are kept dense for the per-step
#: products (a dense matrix-vector product of this size is faster than scipy's
#: sparse one, whose call overhead dominates small problems).
DENSE_MAX_ENTRIES = 250_000


def evaluation_copy(matrix: sp.spmatrix | sp.sparray) -> sp.spmatrix | FloatArray:
    """``matrix`` as a dense array when it has at most :data:`DENSE_MAX_ENTRIES` entries.

    Parameters
    ----------
    matrix : scipy.sparse matrix or array, shape (rows, columns)

    Returns
    -------
    numpy.ndarray or the sparse ``matrix`` itself, shape (rows, columns)
    """
    rows, columns = matrix.shape
    return matrix.toarray() if rows * columns <= DENSE_MAX_ENTRIES else matrix


def all_finite(vector: FloatArray) -> bool:
    """Whether every entry of the 1-D float ``vector`` is finite.

    One reduction in the common case (``vector.dot(vector)`` is finite: the
    method, a BLAS call, costs half of ``vector @ vector``'s ufunc machinery
    at these sizes); the entry-wise test runs only when it is not (a NaN or inf, or entries above
    about 1e154 whose squares overflow, which numpy warns about).

    Parameters
    ----------
    vector : numpy.ndarray, shape (k,)
    """
    return math.isfinite(vector.dot(vector)) or bool(np.isfinite(vector).all())
