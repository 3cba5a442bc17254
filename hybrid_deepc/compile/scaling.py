"""Scaling of a compiled QP: variables, rows and cost, folded into the QP's own data.

A problem in SI units mixes millimetres with kilonewtons: matrix entries
spanning six orders of magnitude, on which first-order solvers (OSQP) stall
and every solver's tolerances weigh rows unevenly. The compiler therefore
solves the equivalent QP in scaled variables ``x_hat`` with

    x = D x_hat,   rows scaled by E,   cost scaled by c:

    P_hat = c D P D,    q_hat = c D q,
    A_hat = E A D,      l_hat = E l,    u_hat = E u,

(``D``, ``E`` positive diagonal, ``c > 0``), which has the same solutions:
``x = D x_hat``, multipliers ``y = E y_hat / c`` (OSQP's convention,
``P x + q + A' y = 0``) and objective ``f(x) = f_hat(x_hat) / c``. The affine
maps of ``theta`` are scaled with their vectors (``Q_theta`` like ``q``,
``L_theta`` and ``U_theta`` like ``l`` and ``u``), so a control step computes
the scaled vectors with the same single product and nothing else; infinite
bounds stay infinite and equality rows stay bitwise equal.

Two scalings (:data:`ScalingMode`, :func:`scaling_for`):

``"signals"`` (the compiler's default)
    ``D`` = the signals' typical magnitudes (a ``scale=`` hint, or the larger
    magnitude of a two-sided box bound: :func:`signal_magnitudes`), ``E`` and
    ``c`` one.
``"equilibrate"``
    ``D`` from those magnitudes refined with ``E`` and ``c`` by a modified Ruiz
    equilibration of the KKT matrix ``[P A'; A 0]`` (:func:`equilibrate`, as
    OSQP scales internally, but at compile time and seen by every backend):
    each iteration divides every column and row of the KKT matrix by the
    square root of its infinity norm, then scales the cost so that the mean
    column norm of ``P`` is one. ``q`` depends on the parameters, so unlike
    OSQP's own cost scaling it does not enter ``c``.

Measured (``docs/backends.rst``): the magnitudes turn a press in SI units
that OSQP did not solve in 100000 iterations into 1725 and halve the PogoX
DAPC's iterations; the equilibration helps the press further (550) but made
a DeePC's ``eps`` 1e-7 unreachable and lowered the DAPC benchmark's success
rate, so it is not the default.

The unscaling happens in one place, :meth:`Scaling.unscale` (what
:class:`~hybrid_deepc.control.MPCSolver` applies to every solution), and
:meth:`Scaling.unscale_duals`; the objective of
:meth:`~hybrid_deepc.compile.sparse.CompiledQP.objective` is in the user's units.
A solver's tolerances (``eps_abs``, ``tol_feas``, ...) and the residual
checks of :mod:`hybrid_deepc.backends.residuals` apply to the scaled QP, the
one the backend is given.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import scipy.sparse as sp

from hybrid_deepc.arrays import FloatArray, IntArray

if TYPE_CHECKING:
    from hybrid_deepc.model.problem import HybridMPC

#: How :func:`~hybrid_deepc.compile.compile_problem` may scale (see :func:`scaling_for`).
ScalingMode = Literal["signals", "equilibrate", "off"]
SCALING_MODES: tuple[ScalingMode, ...] = ("signals", "equilibrate", "off")

#: Ruiz iterations of :func:`equilibrate` (OSQP's own default scaling also does 10).
RUIZ_ITERATIONS = 10
#: Norms below this are not scaled (an empty or nearly empty column or row).
MIN_NORM = 1e-4
#: Largest factor one iteration may divide by (limits the scaling of extreme rows).
MAX_NORM = 1e4


@dataclass(frozen=True)
class Scaling:
    """The scaling of a compiled QP (see the module docstring).

    Attributes
    ----------
    variables : numpy.ndarray, shape (n,)
        ``D``: ``x = variables * x_hat``.
    rows : numpy.ndarray, shape (m,)
        ``E``: row ``i`` of the scaled QP is ``rows[i]`` times row ``i``.
    cost : float
        ``c``: the scaled cost is ``cost`` times the cost.
    """

    variables: FloatArray
    rows: FloatArray
    cost: float

    @classmethod
    def identity(cls, n: int, m: int) -> Scaling:
        """No scaling of ``n`` variables and ``m`` rows."""
        return cls(np.ones(n), np.ones(m), 1.0)

    @property
    def is_identity(self) -> bool:
        """Whether this scaling changes nothing."""
        return bool(self.cost == 1.0 and np.all(self.variables == 1.0) and np.all(self.rows == 1.0))

    def inverse(self) -> Scaling:
        """The scaling that undoes this one."""
        return Scaling(1.0 / self.variables, 1.0 / self.rows, 1.0 / self.cost)

    def unscale(self, x_hat: FloatArray, indices: IntArray | slice | None = None) -> FloatArray:
        """The decision vector ``x = D x_hat`` (a new array, shape (n,)).

        With ``indices``, ``x_hat`` holds only those entries (shape ``(len(indices),)``).
        """
        return x_hat * (self.variables if indices is None else self.variables[indices])

    def unscale_duals(self, y_hat: FloatArray) -> FloatArray:
        """The row multipliers ``y = E y_hat / c`` (a new array, shape (m,))."""
        return y_hat * (self.rows / self.cost)

    def scaled_variables(self, x: FloatArray) -> FloatArray:
        """``x_hat = x / D`` (a new array, shape (n,))."""
        return x / self.variables

    def scale_matrices(
        self, P: sp.csc_matrix, A: sp.csc_matrix
    ) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        """``c D P D`` and ``E A D``, the same pattern as given (explicit zeros kept).

        The entries are scaled in place of a copy, so the pattern a solver is
        set up with does not depend on the values (a data block's rows keep
        their reserved entries, :mod:`hybrid_deepc.compile.data_rows`).
        """
        P_hat = _scaled_entries(P, self.variables, self.variables, self.cost)
        A_hat = _scaled_entries(A, self.rows, self.variables, 1.0)
        return P_hat, A_hat

    def scale_cost_map(
        self, q0: FloatArray, Q_theta: sp.csr_matrix
    ) -> tuple[FloatArray, sp.csr_matrix]:
        """``c D q0`` and ``c D Q_theta``."""
        factor = self.cost * self.variables
        return q0 * factor, sp.csr_matrix(sp.diags(factor) @ Q_theta)

    def scale_row_map(
        self, b0: FloatArray, B_theta: sp.csr_matrix
    ) -> tuple[FloatArray, sp.csr_matrix]:
        """``E b0`` and ``E B_theta`` for a bound and its map (infinite entries stay infinite)."""
        return b0 * self.rows, sp.csr_matrix(sp.diags(self.rows) @ B_theta)


def _scaled_entries(
    matrix: sp.spmatrix, rows: FloatArray, columns: FloatArray, factor: float
) -> sp.csc_matrix:
    """``factor * diag(rows) @ matrix @ diag(columns)`` as CSC on ``matrix``'s own pattern."""
    scaled = sp.csc_matrix(matrix, dtype=float, copy=True)
    entry_columns = np.repeat(np.arange(scaled.shape[1]), np.diff(scaled.indptr))
    scaled.data *= rows[scaled.indices] * columns[entry_columns] * factor
    return scaled


def _column_norms(matrix: sp.spmatrix, n: int) -> FloatArray:
    """Infinity norm of each column (zeros for empty columns)."""
    if matrix.nnz == 0:
        return np.zeros(n)
    return np.asarray(abs(matrix).max(axis=0).toarray()).ravel()


def _factors(norms: FloatArray) -> FloatArray:
    """``1 / sqrt(norm)`` within the limits, 1 for (nearly) empty columns and rows."""
    limited = np.where(norms < MIN_NORM, 1.0, np.minimum(norms, MAX_NORM))
    return 1.0 / np.sqrt(limited)


def equilibrate(
    P: sp.csc_matrix,
    A: sp.csc_matrix,
    magnitudes: FloatArray | None = None,
    iterations: int = RUIZ_ITERATIONS,
) -> Scaling:
    """The scaling of ``(P, A)``: ``magnitudes`` refined by a Ruiz equilibration.

    Parameters
    ----------
    P : scipy.sparse matrix, shape (n, n)
        Symmetric (both triangles).
    A : scipy.sparse matrix, shape (m, n)
    magnitudes : numpy.ndarray, shape (n,), optional
        Typical magnitude of each variable (the starting ``D``); ones if omitted.
    iterations : int
        Ruiz iterations (0: only ``magnitudes``).

    Returns
    -------
    Scaling
    """
    n, m = A.shape[1], A.shape[0]
    variables = np.ones(n) if magnitudes is None else np.asarray(magnitudes, dtype=float).copy()
    rows = np.ones(m)
    cost = 1.0
    P_hat, A_hat = Scaling(variables, rows, cost).scale_matrices(sp.csc_matrix(P), sp.csc_matrix(A))
    for _ in range(iterations):
        column = np.maximum(_column_norms(P_hat, n), _column_norms(A_hat, n))
        row = _column_norms(A_hat.T.tocsc(), m)
        delta, epsilon = _factors(column), _factors(row)
        D, E = sp.diags(delta), sp.diags(epsilon)
        P_hat = sp.csc_matrix(D @ P_hat @ D)
        A_hat = sp.csc_matrix(E @ A_hat @ D)
        variables *= delta
        rows *= epsilon
        mean = float(_column_norms(P_hat, n).mean()) if n else 0.0
        gamma = 1.0 / np.clip(mean, MIN_NORM, MAX_NORM) if mean >= MIN_NORM else 1.0
        P_hat = P_hat * gamma
        cost *= gamma
    return Scaling(variables, rows, float(cost))


def signal_magnitudes(problem: HybridMPC) -> FloatArray:
    """Typical magnitude of every decision variable, shape ``(n,)``, from the declarations.

    A signal's ``scale=`` hint where given; else, where both of its constant
    bounds are finite and not both zero, ``max(|lb|, |ub|)``; else 1.
    """
    magnitudes = np.ones(problem.n_variables)
    for signal in problem.signals.values():
        if signal.scale is not None:
            magnitudes[signal.indices] = signal.scale
        elif signal.bounds is not None:
            lower, upper = signal.bounds
            size = np.maximum(np.abs(lower), np.abs(upper))
            boxed = np.isfinite(size) & (size > 0)
            magnitudes[signal.indices] = np.where(boxed, size, 1.0)
    return magnitudes


def scaling_for(
    mode: ScalingMode, P: sp.csc_matrix, A: sp.csc_matrix, magnitudes: FloatArray
) -> Scaling | None:
    """The scaling of a QP for a :data:`ScalingMode` (``None``: none, or one that changes nothing).

    Parameters
    ----------
    mode : {"signals", "equilibrate", "off"}
        ``"signals"``: ``D`` = ``magnitudes``, rows and cost unscaled;
        ``"equilibrate"``: :func:`equilibrate` from ``magnitudes``.
    P, A : scipy.sparse matrix
        The unscaled QP's matrices.
    magnitudes : numpy.ndarray, shape (n,)
        :func:`signal_magnitudes`.
    """
    if mode == "off":
        return None
    if mode == "signals":
        scaling = Scaling(np.asarray(magnitudes, dtype=float), np.ones(A.shape[0]), 1.0)
    else:
        scaling = equilibrate(P, A, magnitudes)
    return None if scaling.is_identity else scaling
