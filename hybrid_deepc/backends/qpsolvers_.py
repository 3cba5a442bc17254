"""qpsolvers backend: any solver qpsolvers knows, one stateless call per solve.

qpsolvers poses ``min 1/2 x'Px + q'x`` s.t. ``G x <= h``, ``A x = b``; the
rows are regrouped once per row-type pattern
(:class:`~hybrid_deepc.backends.base.StackedRows`, cached), and every
:meth:`QpsolversBackend.solve` is a full ``qpsolvers.solve_problem`` call:
the solver is set up from scratch each time, so ``setup_calls`` counts solves.

Timing: ``solver_time`` is qpsolvers' ``solve_time``, the wall time of the
solver call including the solver's own setup; ``iterations`` is -1.

Warm start: ``x0`` is passed as ``initvals`` (what a solver does with it is up
to the solver and qpsolvers); ``y0`` is ignored.

Statuses: qpsolvers only says whether a solution was found. ``found`` maps to
``SOLVED``; anything else (infeasible, unbounded, iteration limit, error) to
``SOLVER_ERROR``: this backend cannot certify infeasibility. Solver warnings
are collected in ``info["warnings"]`` instead of being emitted.

Caveats: with every row free, qpsolvers' wrappers of Clarabel and SCS do not
call the solver but LSQR, and call the problem unbounded when the residual
exceeds an absolute 1e-8 (seen on well-posed problems with ``|x| ~ 30``).
HiGHS regularises QPs by default (``qp_regularization_value=1e-7``, errors
around 1e-6); pass ``qp_regularization_value=0.0`` for accurate solutions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp
from numpy.typing import NDArray

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.backends.base import (
    BackendError,
    PatternCachedBackend,
    QPSolution,
    SolveStatus,
    StackedRows,
    collected_warnings,
)


@dataclass
class _Pattern:
    """The regrouped rows of one pattern, as matrices in the solver's form."""

    rows: StackedRows
    equality: sp.csc_matrix | FloatArray | None
    inequality: sp.csc_matrix | FloatArray | None


class QpsolversBackend(PatternCachedBackend[_Pattern]):
    """One qpsolvers solver, called through ``qpsolvers.solve_problem``.

    Parameters
    ----------
    solver : str
        A name in ``qpsolvers.available_solvers`` (e.g. ``"highs"``, ``"scs"``).
    max_patterns : int
        Most regrouped row patterns kept.
    **settings
        Keyword arguments of the solver as qpsolvers forwards them (e.g.
        ``eps_abs`` for SCS, ``time_limit`` for HiGHS).
    """

    def __init__(self, solver: str = "highs", max_patterns: int = 128, **settings: Any) -> None:
        if solver not in qpsolvers.available_solvers:
            raise BackendError(
                f"qpsolvers solver '{solver}' is not installed; "
                "available: "
                + ", ".join(f"qpsolvers:{name}" for name in sorted(qpsolvers.available_solvers))
            )
        super().__init__(max_patterns, **settings)
        self.solver = solver
        self.name = f"qpsolvers:{solver}"
        self.form = "sparse" if solver in qpsolvers.sparse_solvers else "dense"

    def _prepare(self, P: sp.csc_matrix, A: sp.csc_matrix) -> None:
        self._P = P if self.form == "sparse" else P.toarray()
        self._A = A

    def _in_form(self, matrix: sp.csc_matrix) -> sp.csc_matrix | FloatArray | None:
        if matrix.shape[0] == 0:
            return None
        return matrix if self.form == "sparse" else matrix.toarray()

    def _build(
        self, pattern: NDArray[np.int8], q: FloatArray, l: FloatArray, u: FloatArray
    ) -> _Pattern:
        rows = StackedRows(self._A, pattern)
        rows.fill(l, u)
        return _Pattern(
            rows, self._in_form(rows.matrix[: rows.n_eq]), self._in_form(rows.matrix[rows.n_eq :])
        )

    def _refresh(self, entry: _Pattern, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        entry.rows.fill(l, u)

    def _solve(self, x0: FloatArray | None, y0: FloatArray | None) -> QPSolution:
        """Solve from scratch (``x0`` passed as ``initvals``, ``y0`` ignored)."""
        entry = self._current
        rhs = entry.rows.rhs
        n_eq = entry.rows.n_eq
        problem = qpsolvers.Problem(
            self._P,
            self._q,
            entry.inequality,
            rhs[n_eq:] if entry.inequality is not None else None,
            entry.equality,
            rhs[:n_eq] if entry.equality is not None else None,
        )
        self.setup_calls += 1
        with collected_warnings() as messages:
            try:
                solution = self._call(
                    qpsolvers.solve_problem, problem, self.solver, initvals=x0, **self.settings
                )
            except (qpsolvers.QPError, ValueError) as error:
                return QPSolution.failed(SolveStatus.SOLVER_ERROR, error=repr(error))
        solver_time = float("nan") if solution.solve_time is None else solution.solve_time
        if not solution.found:
            return QPSolution.failed(
                SolveStatus.SOLVER_ERROR, solver_time=solver_time, warnings=messages
            )
        y = entry.rows.block_multipliers(
            [
                dual
                for dual, matrix in ((solution.y, entry.equality), (solution.z, entry.inequality))
                if matrix is not None
            ]
        )
        return self._result(
            SolveStatus.SOLVED, np.array(solution.x), y, -1, solver_time, warnings=messages
        )
