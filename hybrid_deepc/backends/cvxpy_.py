"""CVXPY backend: the correctness reference, one parametrised problem per row pattern.

The QP is written in CVXPY with ``cp.Parameter`` objects for ``q`` and the
right-hand sides. Parameters cannot hold ``inf`` and a row is an equality,
an inequality or absent depending on its bounds, so the constraints are those
of :class:`~hybrid_deepc.backends.rows.StackedRows` (``E x == b``,
``G x <= h``) for the current row-type pattern, and one ``cp.Problem`` is kept
per pattern (:class:`~hybrid_deepc.backends.pattern_cached.PatternCachedBackend`).
Setup: building a pattern's problem (canonicalised by CVXPY on its first
solve); within a pattern only parameter values change and CVXPY re-uses its
canonicalisation. Revisiting a pattern never builds again unless it was
evicted (``max_patterns``).

Warm start: ``warm_start=True`` is passed to CVXPY (solvers that support it
start from the previous solution of the same pattern); ``x0`` sets the
variable's value before solving; ``y0`` is ignored.

Statuses: CVXPY's ``infeasible`` (and ``infeasible_inaccurate``) is checked
by the certificate CVXPY passes on as the constraints' dual values
(:mod:`~hybrid_deepc.backends.certificates`; Clarabel, OSQP and SCS give
one, PIQP through CVXPY none); ``unbounded`` comes without a direction (CVXPY
returns no primal values), so it is never a certificate. Either without a
passing certificate is ``numerical_error`` (``info["reported"]`` the
verdict; seen: OSQP through CVXPY ``unbounded`` on bounded problems with a
singular cost); ``user_limit`` maps to
``MAX_ITERATIONS``; a ``cp.SolverError`` to ``SOLVER_ERROR``. CVXPY's
warnings (e.g. "Solution may be inaccurate") go to ``info["warnings"]``.
A solved point is residual-checked (:mod:`hybrid_deepc.backends.residuals`,
relative 1e-6 by default): outside the tier the status is
``solved_inaccurate`` and no values are returned.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.backends.pattern_cached import PatternCachedBackend
from hybrid_deepc.backends.rows import StackedRows
from hybrid_deepc.backends.solution import (
    BackendError,
    QPSolution,
    SolveStatus,
    collected_warnings,
)
from hybrid_deepc.extras import requires_extra

with requires_extra("cvxpy", "the CVXPY backend"):
    import cvxpy as cp

_STATUS = {
    cp.OPTIMAL: SolveStatus.SOLVED,
    cp.OPTIMAL_INACCURATE: SolveStatus.SOLVED_INACCURATE,
    cp.INFEASIBLE: SolveStatus.PRIMAL_INFEASIBLE,
    cp.INFEASIBLE_INACCURATE: SolveStatus.PRIMAL_INFEASIBLE,
    cp.UNBOUNDED: SolveStatus.DUAL_INFEASIBLE,
    cp.UNBOUNDED_INACCURATE: SolveStatus.DUAL_INFEASIBLE,
    cp.USER_LIMIT: SolveStatus.MAX_ITERATIONS,
    cp.SOLVER_ERROR: SolveStatus.SOLVER_ERROR,
}


def qp_solvers() -> list[str]:
    """Installed CVXPY solvers that accept a QP (natively or through its conic form)."""
    from cvxpy.constraints import SOC
    from cvxpy.reductions.solvers.defines import SOLVER_MAP_CONIC, SOLVER_MAP_QP

    def accepts_qp(solver: str) -> bool:
        if solver in SOLVER_MAP_QP:
            return True
        conic = SOLVER_MAP_CONIC.get(solver)
        return conic is not None and (
            conic.supports_quad_obj() or SOC in conic.SUPPORTED_CONSTRAINTS
        )

    return [solver for solver in cp.installed_solvers() if accepts_qp(solver)]


@dataclass
class _Instance:
    """One pattern's parametrised problem."""

    rows: StackedRows
    problem: cp.Problem
    x: cp.Variable
    q: cp.Parameter
    rhs: list[tuple[cp.Parameter, slice]]
    constraints: list[cp.Constraint]


class CvxpyBackend(PatternCachedBackend[_Instance]):
    """The QP in CVXPY, solved by any installed CVXPY solver that accepts QPs.

    Not certifying (:attr:`QPBackend.certifies` is False): CVXPY's solvers
    stop at their own, differently scaled tolerances (SCS at its defaults
    calls points with equalities broken by 1e-3 optimal), so every solved
    point is residual-checked and reported ``solved_inaccurate`` outside the
    tier.

    Parameters
    ----------
    solver : str
        CVXPY solver name (e.g. ``"CLARABEL"``, ``"OSQP"``, ``"SCS"``).
    max_patterns : int
        Most parametrised problems kept (least recently used evicted).
    **settings
        Keyword arguments of ``cp.Problem.solve`` for that solver (e.g.
        ``tol_gap_abs`` for Clarabel, ``eps_abs`` for OSQP).
    """

    certifies: ClassVar[bool] = False

    def __init__(self, solver: str = "CLARABEL", max_patterns: int = 128, **settings: Any) -> None:
        available = qp_solvers()
        if solver not in available:
            raise BackendError(
                f"CVXPY solver '{solver}' is not available for QPs; available: "
                + ", ".join(f"cvxpy:{name}" for name in available)
            )
        super().__init__(max_patterns, **settings)
        self.solver = solver
        self.name = f"cvxpy:{solver}"

    def _prepare(self, P: sp.csc_matrix, A: sp.csc_matrix) -> None:
        self._P = cp.psd_wrap(P)
        self._A = A

    def _build(
        self, pattern: NDArray[np.int8], q: FloatArray, l: FloatArray, u: FloatArray
    ) -> _Instance:
        rows = StackedRows(self._A, pattern)
        rhs = rows.fill(l, u)
        x = cp.Variable(self.n)
        q_parameter = cp.Parameter(self.n, value=q)
        parameters: list[tuple[cp.Parameter, slice]] = []
        constraints: list[cp.Constraint] = []
        for block, is_equality in ((slice(0, rows.n_eq), True), (slice(rows.n_eq, None), False)):
            matrix = rows.matrix[block]
            if matrix.shape[0] == 0:
                continue
            parameter = cp.Parameter(matrix.shape[0], value=rhs[block])
            parameters.append((parameter, block))
            constraints.append(matrix @ x == parameter if is_equality else matrix @ x <= parameter)
        objective = cp.Minimize(0.5 * cp.quad_form(x, self._P) + q_parameter @ x)
        self.setup_calls += 1
        return _Instance(
            rows, cp.Problem(objective, constraints), x, q_parameter, parameters, constraints
        )

    def _refresh(self, entry: _Instance, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        entry.q.value = q
        rhs = entry.rows.fill(l, u)
        for parameter, block in entry.rhs:
            parameter.value = rhs[block]

    def _solve(self, x0: FloatArray | None, y0: FloatArray | None) -> QPSolution:
        """Solve the current pattern's problem (``x0`` sets the variable's value)."""
        instance = self._current
        if x0 is not None:
            instance.x.value = x0
        with collected_warnings() as messages:
            try:
                self._call(
                    instance.problem.solve, solver=self.solver, warm_start=True, **self.settings
                )
            except cp.SolverError as error:
                return QPSolution.failed(SolveStatus.SOLVER_ERROR, error=repr(error))
        stats = instance.problem.solver_stats
        iterations = -1 if stats.num_iters is None else int(stats.num_iters)
        solver_time = float("nan") if stats.solve_time is None else float(stats.solve_time)
        status = _STATUS.get(instance.problem.status, SolveStatus.SOLVER_ERROR)
        multipliers = instance.rows.block_multipliers(
            [con.dual_value for con in instance.constraints]
        )
        return self._result(
            status,
            np.array(instance.x.value) if status.found else None,
            multipliers,
            iterations,
            solver_time,
            raw_status=instance.problem.status,
            warnings=messages,
            certificate=multipliers if status is SolveStatus.PRIMAL_INFEASIBLE else None,
        )
