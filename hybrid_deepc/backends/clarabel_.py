"""Clarabel backend: interior point on the cone form, one set-up solver per row pattern.

Clarabel solves ``min 1/2 x'Px + q'x`` s.t. ``S x + s = b``, ``s`` in a product
of cones. Equality rows go to the zero cone and inequality rows to the
nonnegative cone (:class:`~hybrid_deepc.backends.rows.StackedRows`), so the
cone layout depends on which rows are equalities, one-sided, two-sided or
free. Setup: once per distinct row-type pattern (a
:class:`~hybrid_deepc.backends.pattern_cached.PatternCachedBackend`); within a pattern
only ``q`` and ``b`` are updated (``DefaultSolver.update``, which needs
``presolve_enable=False``, forced here). Revisiting a pattern never sets up
again unless it was evicted (``max_patterns``).

Warm start: none (interior point); ``x0``/``y0`` are ignored.

Statuses: Clarabel certifies primal and dual infeasibility; its
``Almost*`` infeasibility verdicts are reported as the plain ones (the raw
status is in ``info["raw_status"]``). Its ``Solved`` is no certificate when
``P`` is singular (seen: 22.52 for an optimum of 15.79, and 5.4e-3 for 0,
where the optimum lay at values of 1e8 along costless directions and its
multipliers were large enough to hide the residual):
:attr:`~hybrid_deepc.backends.QPBackend.certifies_singular` is False, so with
such a ``P`` every solved point is residual-checked
(:mod:`~hybrid_deepc.backends.residuals`) and ``solved_inaccurate`` outside
the tier, unless ``verify_residuals`` was given explicitly.

Timing: Clarabel's own ``solve_time`` of an updated solver also counts earlier
work of that instance (its setup at least; oxfordcontrol/Clarabel.rs#233, seen
here as a constant 0.3-4 ms above the wall time of ``solve()``), so
``solver_time`` is the wall time of ``DefaultSolver.solve()`` and the reported
value is kept in ``info["reported_solve_time"]``. The same issue makes
``time_limit`` count that earlier work.

Defaults (:data:`DEFAULTS`): the duality gap tolerances ``tol_gap_abs`` and
``tol_gap_rel`` at 1e-10 (Clarabel's own 1e-8; ``tol_feas`` keeps its 1e-8).
At 1e-8 the gap is measured on the QP the backend is given, whose value omits
the problem's constant terms: a user's objective of 0.0039 ended 8.8e-6
relative off in the condensed form (an absolute gap of 3.4e-8), 8.8e-8 at
1e-10, for one more iteration (11 -> 12). A caller's settings replace these
one by one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import clarabel
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.backends.pattern_cached import PatternCachedBackend
from hybrid_deepc.backends.rows import StackedRows
from hybrid_deepc.backends.solution import BackendError, QPSolution, SolveStatus

_STATUS = {
    "Solved": SolveStatus.SOLVED,
    "AlmostSolved": SolveStatus.SOLVED_INACCURATE,
    "PrimalInfeasible": SolveStatus.PRIMAL_INFEASIBLE,
    "AlmostPrimalInfeasible": SolveStatus.PRIMAL_INFEASIBLE,
    "DualInfeasible": SolveStatus.DUAL_INFEASIBLE,
    "AlmostDualInfeasible": SolveStatus.DUAL_INFEASIBLE,
    "MaxIterations": SolveStatus.MAX_ITERATIONS,
    "MaxTime": SolveStatus.TIME_LIMIT,
    "NumericalError": SolveStatus.NUMERICAL_ERROR,
    "InsufficientProgress": SolveStatus.NUMERICAL_ERROR,
}


#: Settings of a :class:`ClarabelBackend` unless the caller gives them.
DEFAULTS: dict[str, Any] = {"verbose": False, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10}


@dataclass
class _Instance:
    """A Clarabel solver set up for one row pattern."""

    rows: StackedRows
    solver: clarabel.DefaultSolver


class ClarabelBackend(PatternCachedBackend[_Instance]):
    """Clarabel (``clarabel.DefaultSolver``) with one instance per row-type pattern.

    Parameters
    ----------
    max_patterns : int
        Most set-up instances kept (least recently used evicted).
    **settings
        ``clarabel.DefaultSettings`` attributes, e.g. ``tol_gap_abs``,
        ``tol_gap_rel``, ``tol_feas``, ``max_iter``, ``time_limit`` (s);
        defaults :data:`DEFAULTS` (see the module docstring). ``presolve_enable=True`` is refused
        (it disables data updates).
    """

    certifies_singular: ClassVar[bool] = False  # see the module docstring
    checks_with_duals: ClassVar[bool] = True  # its own multipliers certify a point

    name = "clarabel"
    form = "sparse"

    def __init__(self, max_patterns: int = 128, **settings: Any) -> None:
        if settings.get("presolve_enable"):
            raise BackendError("clarabel: presolve_enable=True disables data updates; leave it off")
        super().__init__(max_patterns, **{**DEFAULTS, **settings})

    def _prepare(self, P: sp.csc_matrix, A: sp.csc_matrix) -> None:
        self._clarabel_settings = clarabel.DefaultSettings()
        for key, value in {**self.settings, "presolve_enable": False}.items():
            if not hasattr(self._clarabel_settings, key):
                raise BackendError(f"clarabel: unknown setting '{key}'")
            setattr(self._clarabel_settings, key, value)
        self._P_triu = sp.triu(P, format="csc")
        self._A = A

    def _build(
        self, pattern: NDArray[np.int8], q: FloatArray, l: FloatArray, u: FloatArray
    ) -> _Instance:
        rows = StackedRows(self._A, pattern)
        n_ineq = rows.matrix.shape[0] - rows.n_eq
        cones = [clarabel.ZeroConeT(rows.n_eq)] if rows.n_eq else []
        cones += [clarabel.NonnegativeConeT(n_ineq)] if n_ineq else []
        solver = self._call(
            clarabel.DefaultSolver,
            self._P_triu,
            q,
            rows.matrix,
            rows.fill(l, u),
            cones,
            self._clarabel_settings,
        )
        self.setup_calls += 1
        return _Instance(rows, solver)

    def _refresh(self, entry: _Instance, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        self._call(entry.solver.update, q=q, b=entry.rows.fill(l, u))

    def _solve(self, x0: FloatArray | None, y0: FloatArray | None) -> QPSolution:
        """Solve the current pattern's instance (``x0``/``y0`` are ignored)."""
        instance = self._current
        start = time.perf_counter()
        solution = self._call(instance.solver.solve)
        elapsed = time.perf_counter() - start
        raw = str(solution.status)
        return self._result(
            _STATUS.get(raw, SolveStatus.SOLVER_ERROR),
            np.array(solution.x),
            instance.rows.multipliers(np.array(solution.z)),
            int(solution.iterations),
            elapsed,
            raw_status=raw,
            reported_solve_time=float(solution.solve_time),
        )
