"""One schedule's per-step plan: the backend's own vectors from the parameter vector, fused.

A backend keeps its vectors in its own order and scaling
(:meth:`QPBackend.layout <hybrid_deepc.backends.QPBackend.layout>`: entry
``k`` is ``scale[k] * [q; l; u][source[k]]``; DAQP permutes its variables,
puts its simple bounds first, gathers and scales them). A
:class:`StepPlan` folds that layout into the schedule's
:class:`~hybrid_deepc.compile.sparse.VectorMap` (which already holds
whatever the compiled problem folds in, such as its scaling), so that per step

    vectors = matrix @ theta + offset

is one product (``ndarray.dot`` with ``out=``: at these sizes half the
overhead of ``np.matmul``'s ufunc machinery) into a buffer that the plan
owns and the backend reads
(:meth:`QPBackend.update_vectors <hybrid_deepc.backends.QPBackend.update_vectors>`).
A plan whose map is shared by every schedule (the sparse form, one
compacted map for all of them) keeps it shared: the product goes into a
buffer, then one gather and one scaled offset give the backend's vectors.

The finiteness of the product is checked by one reduction; when it fails
the schedule's :meth:`VectorMap.products
<hybrid_deepc.compile.sparse.VectorMap.products>` names the parameter. The
offset's infinite entries (absent bounds) multiply zero rows of the matrix,
so they are added after the check.
"""

from __future__ import annotations

from typing import NoReturn

import numpy as np
import scipy.sparse as sp

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.compile.sparse import MAX_VECTOR_MAGNITUDE, ParameterError, VectorMap
from hybrid_deepc.numerics import all_finite

_LIMIT = MAX_VECTOR_MAGNITUDE**2


class StepPlan:
    """The backend's vectors of one schedule as one affine map of ``theta``; module docstring.

    Parameters
    ----------
    vector_map : VectorMap
        The schedule's map of ``[q; l; u]`` (and any rows after them, unused here).
    source : numpy.ndarray of int, shape (k,)
        Entry of ``[q; l; u]`` behind each entry of the backend's vectors.
    scale : numpy.ndarray, shape (k,)
        Factor of each entry.
    fuse : bool
        Fold the map into one dense matrix of ``k`` rows (the map is this
        schedule's own, as in the condensed form). Otherwise the map's product
        is kept shared and gathered (a sparse map is never folded).

    Attributes
    ----------
    vectors : numpy.ndarray, shape (k,)
        The buffer :meth:`evaluate` writes (the same array every step).
    fused : bool
        The map is folded: :attr:`matrix` (dense, ``k`` rows) and :attr:`offset`
        give the vectors, ``matrix @ theta + offset``, as a backend's
        :meth:`~hybrid_deepc.backends.QPBackend.solve_affine` takes them
        (:attr:`limit` its bound on the product's squared norm, :meth:`reject`
        the error when it is exceeded).
    """

    limit = _LIMIT

    def __init__(
        self, vector_map: VectorMap, source: IntArray, scale: FloatArray, fuse: bool
    ) -> None:
        self.vector_map = vector_map
        rows = vector_map.sources[source]
        self.offset = vector_map.base[source] * scale
        self.vectors = np.empty(source.size)
        matrix = vector_map.matrix
        self.fused = self._fused = fuse and isinstance(matrix, np.ndarray)
        if self._fused:
            self._matrix = self.matrix = np.ascontiguousarray(matrix[rows] * scale[:, None])
        else:
            self._matrix = matrix
            self._products = np.empty(matrix.shape[0])
            self._rows = rows
            self._scale = None if np.all(scale == 1.0) else scale
        self._sparse = sp.issparse(matrix)

    def evaluate(self, theta: FloatArray) -> FloatArray:
        """The backend's vectors for ``theta``, in :attr:`vectors`.

        Raises
        ------
        ParameterError
            When ``theta`` has a non-finite entry (naming the parameter, step
            and channel) or the products are out of range.
        """
        if self._fused:
            products = self._matrix.dot(theta, out=self.vectors)
        elif self._sparse:
            products = self._products
            products[...] = self._matrix @ theta
        else:
            products = self._matrix.dot(theta, out=self._products)
        if not products.dot(products) <= _LIMIT or (self._sparse and not all_finite(theta)):
            self.reject(theta)
        if not self._fused:
            products.take(self._rows, out=self.vectors)
            if self._scale is not None:
                self.vectors *= self._scale
        self.vectors += self.offset
        return self.vectors

    def reject(self, theta: FloatArray) -> NoReturn:
        """Raise the error of a product out of range (:meth:`evaluate`).

        Raises
        ------
        ParameterError
            Naming the parameter, step and channel of a non-finite entry of
            ``theta`` (:meth:`VectorMap.products
            <hybrid_deepc.compile.sparse.VectorMap.products>`), else saying
            that the vectors are too large.
        """
        self.vector_map.products(theta)  # raises, naming what is wrong
        raise ParameterError(
            f"the parameter values make the solver's vectors larger than "
            f"{MAX_VECTOR_MAGNITUDE:g} in norm: scale the problem"
        )
