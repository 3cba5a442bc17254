"""OSQP backend: ADMM, native vector updates and warm starts.

Setup: once per :meth:`OsqpBackend.setup` (one KKT factorisation). Row types
may change freely between updates: OSQP takes ``l``/``u`` with infinite entries
as they are, so equality, inequality and free rows are switched by
``update(l=..., u=...)`` alone and ``setup_calls`` stays 1.

Warm start: from the previous solution by default (OSQP's ``warm_starting``);
``solve(x0, y0)`` starts from the given primal/dual point instead.

Statuses: OSQP certifies primal and dual infeasibility; its ``*_inaccurate``
infeasibility verdicts are reported as the plain ones (the raw status is in
``info["raw_status"]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from hybrid_deepc.backends.base import (
    BackendError,
    FloatArray,
    QPBackend,
    QPSolution,
    SolveStatus,
)

_STATUS = {
    osqp.SolverStatus.OSQP_SOLVED: SolveStatus.SOLVED,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE: SolveStatus.SOLVED_INACCURATE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE: SolveStatus.PRIMAL_INFEASIBLE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE: SolveStatus.PRIMAL_INFEASIBLE,
    osqp.SolverStatus.OSQP_DUAL_INFEASIBLE: SolveStatus.DUAL_INFEASIBLE,
    osqp.SolverStatus.OSQP_DUAL_INFEASIBLE_INACCURATE: SolveStatus.DUAL_INFEASIBLE,
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED: SolveStatus.MAX_ITERATIONS,
    osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED: SolveStatus.TIME_LIMIT,
    osqp.SolverStatus.OSQP_NON_CVX: SolveStatus.NUMERICAL_ERROR,
}


class OsqpBackend(QPBackend):
    """OSQP through its Python interface (``osqp.OSQP``).

    Parameters
    ----------
    **settings
        OSQP settings, e.g. ``eps_abs``, ``eps_rel``, ``max_iter``, ``polishing``,
        ``time_limit`` (s), ``warm_starting``; ``verbose`` defaults to False.
    """

    name = "osqp"
    form = "sparse"

    def __init__(self, **settings: Any) -> None:
        super().__init__(**{"verbose": False, **settings})
        self._solver: osqp.OSQP | None = None

    def _setup(
        self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray, u: FloatArray
    ) -> None:
        solver = osqp.OSQP()
        try:
            solver.setup(sp.triu(P, format="csc"), q, A, l, u, **self.settings)
        except (ValueError, osqp.OSQPException) as error:
            raise BackendError(f"OSQP rejected the problem or settings: {error!r}") from error
        self._solver = solver
        self.setup_calls += 1

    def _update(self, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        self._solver.update(q=q, l=l, u=u)

    def solve(self, x0: FloatArray | None = None, y0: FloatArray | None = None) -> QPSolution:
        """Solve, warm-started from ``x0``/``y0`` when given, else from the last solution."""
        self._require_setup()
        if x0 is not None or y0 is not None:
            self._solver.warm_start(x=x0, y=y0)
        result = self._solver.solve(raise_error=False)
        info = result.info
        status = _STATUS.get(info.status_val, SolveStatus.SOLVER_ERROR)
        return self._result(
            status,
            np.array(result.x),
            np.array(result.y),
            int(info.iter),
            float(info.solve_time + info.polish_time),
            raw_status=info.status,
            primal_residual=float(info.prim_res),
            dual_residual=float(info.dual_res),
        )
