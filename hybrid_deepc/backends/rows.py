"""Row types of ``l <= A x <= u`` and their regrouping into equalities and inequalities.

A row is free (``l = -inf``, ``u = +inf``: switched off, how mode-conditional
constraints are), lower-, upper- or two-sided, or an equality (``l == u``).
Solvers whose problem structure depends on these types (Clarabel's cones,
CVXPY's constraints, qpsolvers' ``A``/``G``) take the rows as
:class:`StackedRows`.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from hybrid_deepc.arrays import FloatArray


class RowType(IntEnum):
    """Type of one row of ``l <= A x <= u``, read off its bounds."""

    FREE = 0  # l = -inf, u = +inf: switched off
    LOWER = 1  # only l finite
    UPPER = 2  # only u finite
    RANGE = 3  # both finite, l < u
    EQUAL = 4  # l == u


def row_types(
    l: FloatArray, u: FloatArray, *, merge_inequalities: bool = False
) -> NDArray[np.int8]:
    """The :class:`RowType` of every row, shape (m,), dtype int8.

    Parameters
    ----------
    l, u : numpy.ndarray, shape (m,)
        Validated bounds (no NaN, ``l < +inf``, ``u > -inf``).
    merge_inequalities : bool
        Report every inequality row (lower, upper or range) as ``RANGE``, for
        solvers that take two-sided inequalities with infinite sides natively.
    """
    # In-place bit operations on the comparisons' own buffers (bool is one byte).
    if merge_inequalities:
        bounded = np.greater(l, -np.inf)
        bounded |= np.less(u, np.inf)
        types = bounded.view(np.int8)
        types *= np.int8(RowType.RANGE)
    else:
        types = np.less(u, np.inf).view(np.int8)
        types <<= 1  # UPPER = 2
        types |= np.greater(l, -np.inf).view(np.int8)  # LOWER = 1, RANGE = 3
    np.copyto(types, np.int8(RowType.EQUAL), where=l == u)
    return types


class StackedRows:
    """The rows of ``l <= A x <= u`` for one row-type pattern, as ``E x = b``, ``G x <= h``.

    For solvers whose problem structure depends on the row types (Clarabel's
    cones, CVXPY's constraints, qpsolvers' ``A``/``G``), the constraint block is
    ``S = [A_eq; -A_lower; A_upper]`` with right-hand side
    ``[l_eq; -l_lower; u_upper]``: its first ``n_eq`` rows are equalities, the
    others ``<=`` inequalities. Lower rows are lower-bounded and range rows,
    upper rows are upper-bounded and range rows; free rows are left out.

    Parameters
    ----------
    A : scipy.sparse.csc_matrix, shape (m, n)
    types : numpy.ndarray of int8, shape (m,)
        From :func:`row_types`.

    Attributes
    ----------
    matrix : scipy.sparse.csc_matrix, shape (k, n)
        ``S``.
    n_eq : int
        Number of equality rows at the top of ``matrix``.
    rhs : numpy.ndarray, shape (k,)
        Right-hand side, rewritten in place by :meth:`fill`.
    """

    def __init__(self, A: sp.csc_matrix, types: NDArray[np.int8]) -> None:
        csr = A.tocsr()
        self._eq = np.flatnonzero(types == RowType.EQUAL)
        self._lower = np.flatnonzero((types == RowType.LOWER) | (types == RowType.RANGE))
        self._upper = np.flatnonzero((types == RowType.UPPER) | (types == RowType.RANGE))
        self.n_eq = self._eq.size
        self._split = (self.n_eq, self.n_eq + self._lower.size)
        self.matrix = sp.vstack([csr[self._eq], -csr[self._lower], csr[self._upper]], format="csc")
        rows = np.concatenate((self._eq, self._lower, self._upper))
        signs = np.ones(rows.size)
        signs[self._split[0] : self._split[1]] = -1.0
        self._to_rows = sp.csr_matrix(
            (signs, (rows, np.arange(rows.size))), shape=(A.shape[0], rows.size)
        )
        self.rhs = np.empty(rows.size)

    def fill(self, l: FloatArray, u: FloatArray) -> FloatArray:
        """Write ``[l_eq; -l_lower; u_upper]`` into :attr:`rhs` and return it."""
        eq_end, lower_end = self._split
        np.take(l, self._eq, out=self.rhs[:eq_end])
        np.negative(l[self._lower], out=self.rhs[eq_end:lower_end])
        np.take(u, self._upper, out=self.rhs[lower_end:])
        return self.rhs

    def multipliers(self, z: FloatArray) -> FloatArray:
        """Row multipliers ``y``, shape (m,), from those of ``S``, shape (k,).

        ``P x + q + S' z = 0`` becomes ``P x + q + A' y = 0`` (OSQP convention:
        ``y > 0`` on an active upper bound, ``y < 0`` on an active lower one).
        """
        return self._to_rows @ z

    def block_multipliers(self, duals: list[FloatArray | None]) -> FloatArray | None:
        """Row multipliers from those of the non-empty blocks (equalities, then inequalities).

        ``None`` when the solver gave no multipliers for one of the blocks.
        """
        if any(dual is None for dual in duals):
            return None
        return self.multipliers(np.concatenate([np.zeros(0), *duals]))
