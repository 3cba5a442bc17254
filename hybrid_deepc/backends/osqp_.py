"""OSQP backend: ADMM, native vector updates and warm starts.

Setup: once per :meth:`OsqpBackend.setup` (one KKT factorisation); new
values of ``A`` on its pattern (:meth:`~hybrid_deepc.backends.QPBackend.update_matrix`)
go in place (``update_data_mat``, a refactorisation, no setup). Row types
may change freely between updates: OSQP takes ``l``/``u`` with infinite entries
as they are, so equality, inequality and free rows are switched by
``update(l=..., u=...)`` alone and ``setup_calls`` stays 1.

Warm start: from the previous solution by default (OSQP's ``warm_starting``);
``solve(x0, y0)`` starts from the given primal/dual point instead.

Defaults: ``eps_abs = eps_rel = 1e-5`` with polishing (CVXPY's tolerances
for OSQP; OSQP's own 1e-3 returned "solved" points 7e-4 outside an input
bound). Whatever the tolerances, every point OSQP calls solved is
residual-checked (:mod:`.residuals`, the default tier, relative 1e-6;
:attr:`~hybrid_deepc.backends.QPBackend.certifies` is False) and reported
``solved_inaccurate`` outside it: an unpolished point is only as accurate as
``eps``, and a polished one can be wrong at any ``eps`` (seen: polishing
"successful", objective 3.2e-3 below the optimum, caught by the gap of the
equality rows; at ``eps`` 1e-9, polishing "successful" at a point 4.2e-4
above an optimum of 0 with a dual residual of 0.02; osqp/osqp#790). The
check uses OSQP's own multipliers (a certificate,
:func:`~hybrid_deepc.backends.residuals.residuals`) and costs two products
with ``A`` per solve; only ``verify_residuals`` given by the caller turns it
off (or on for every backend).

Statuses: OSQP's ``*_inaccurate`` infeasibility verdicts are reported as the
plain ones (the raw status is in ``info["raw_status"]``), and every
infeasibility verdict is checked by its certificate (``prim_inf_cert``,
``dual_inf_cert``) on the QP's own data
(:mod:`~hybrid_deepc.backends.certificates`): OSQP's own tests run on its
scaled problem to ``eps_prim_inf``/``eps_dual_inf`` (1e-5, 1e-4) and fire
on feasible problems with large solutions (seen: ``primal_infeasible`` on
DeePC problems whose optimum is 1.8e7) and on bounded problems with a
singular cost (``dual_infeasible``). A certificate that fails is reported
``numerical_error`` (``info["reported"]``, ``info["certificate"]`` its
measures); a true one that OSQP found only to its tolerance is reported
``numerical_error`` too.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import osqp
import scipy.sparse as sp

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.backends.base import QPBackend
from hybrid_deepc.backends.solution import BackendError, QPSolution, SolveStatus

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


#: Settings of an :class:`OsqpBackend` unless the caller gives them.
DEFAULTS: dict[str, Any] = {"verbose": False, "eps_abs": 1e-5, "eps_rel": 1e-5, "polishing": True}


class OsqpBackend(QPBackend):
    """OSQP through its Python interface (``osqp.OSQP``).

    The per-step calls go to the extension object behind ``osqp.OSQP``
    (``update_data_vec``, ``warm_start``, ``solve``, ``info``, ``solution``):
    the wrapper's ``update`` and ``solve`` add tens of microseconds of Python
    per step (constant lookups, derivative caches, namespace copies). Bounds
    are clipped to ``±OSQP_INFTY`` as the wrapper does.

    Parameters
    ----------
    **settings
        OSQP settings, e.g. ``eps_abs``, ``eps_rel``, ``max_iter``, ``polishing``,
        ``time_limit`` (s), ``warm_starting``; defaults :data:`DEFAULTS`
        (see the module docstring).
    """

    name = "osqp"
    form = "sparse"
    certifies: ClassVar[bool] = False  # see the module docstring
    checks_with_duals: ClassVar[bool] = True
    _solver: Any  # the extension's OSQPSolver (untyped), set by setup

    def __init__(self, **settings: Any) -> None:
        super().__init__(**{**DEFAULTS, **settings})

    def _setup(
        self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray, u: FloatArray
    ) -> None:
        interface = osqp.OSQP()
        try:
            interface.setup(sp.triu(P, format="csc"), q, A, l, u, **self.settings)
        except (ValueError, osqp.OSQPException) as error:
            raise BackendError(f"OSQP rejected the problem or settings: {error!r}") from error
        self._infinity = interface.constant("OSQP_INFTY")
        self._l = np.maximum(l, -self._infinity)
        self._u = np.minimum(u, self._infinity)
        self._solver = interface._solver
        self.setup_calls += 1

    def _update_matrix(self, A: sp.csc_matrix, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """New values of ``A`` in place (``update_data_mat``: OSQP refactors its KKT matrix)."""
        self._call(self._solver.update_data_mat, P_x=None, P_i=None, A_x=A.data, A_i=None)
        self._matrix_replaced(A)
        self.update(q, l, u, validate=False)

    def _update(self, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        np.maximum(l, -self._infinity, out=self._l)
        np.minimum(u, self._infinity, out=self._u)
        self._call(self._solver.update_data_vec, q=q, l=self._l, u=self._u)

    def _solve(self, x0: FloatArray | None, y0: FloatArray | None) -> QPSolution:
        """Solve, warm-started from ``x0``/``y0`` when given, else from the last solution."""
        if x0 is not None or y0 is not None:
            self._call(self._solver.warm_start, x=x0, y=y0)
        self._call(self._solver.solve)
        info = self._solver.info
        solution = self._solver.solution  # each access of .x / .y returns a new array
        status = _STATUS.get(info.status_val, SolveStatus.SOLVER_ERROR)
        certificate = None
        if status is SolveStatus.PRIMAL_INFEASIBLE:
            certificate = np.array(solution.prim_inf_cert)
        elif status is SolveStatus.DUAL_INFEASIBLE:
            certificate = np.array(solution.dual_inf_cert)
        return self._result(
            status,
            solution.x,
            solution.y,
            info.iter,
            info.solve_time + info.polish_time,
            raw_status=info.status,
            polish_status=info.status_polish,
            certificate=certificate,
        )
