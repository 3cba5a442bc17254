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
bound). At these defaults every point OSQP calls solved is residual-checked
(:mod:`.residuals`, the default tier, relative 1e-6) and reported
``solved_inaccurate`` outside it: an unpolished point is only as accurate as
``eps``, and a polished one can be wrong too (seen: polishing "successful",
objective 3.2e-3 below the optimum, caught by the gap of the equality rows;
osqp/osqp#790). The check uses OSQP's own multipliers (a certificate,
:func:`~hybrid_deepc.backends.residuals.residuals`) and costs two products with
``A`` per solve. Any of ``eps_abs``, ``eps_rel``, ``polishing`` or
``verify_residuals`` given by the caller replaces this policy: the caller's
settings decide.

Statuses: OSQP certifies primal infeasibility; its ``*_inaccurate``
infeasibility verdicts are reported as the plain ones (the raw status is in
``info["raw_status"]``). Its dual infeasibility test (a direction ``d`` with
``Pd``, ``q'd < 0`` and ``Ad`` in the recession cone of the bounds, to
``eps_dual_inf``, default 1e-4) fires on bounded problems with a singular
cost, so its certificate is checked here at :data:`CERTIFICATE_RTOL`
(:func:`certifies_unboundedness`): ``dual_infeasible`` only when it passes,
else ``numerical_error`` (``info["reported"] = "dual_infeasible"``,
``info["certificate"]`` its residuals). A bounded problem is never reported
unbounded; a true certificate that OSQP found only to its tolerance is
reported ``numerical_error`` too.
"""

from __future__ import annotations

from typing import Any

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
#: Settings that, given by the caller, replace the default accuracy policy.
ACCURACY_SETTINGS = frozenset({"eps_abs", "eps_rel", "polishing", "verify_residuals"})

#: A dual infeasibility certificate ``d`` (``||d||_inf = 1``) is accepted when
#: ``||Pd||_inf`` and the recession-cone violation of ``Ad`` are at most this
#: times the largest entry of ``P``, resp. of the row of ``A`` (and at least 1),
#: and ``q'd`` is negative by more than that times ``max(1, ||q||_inf)``.
CERTIFICATE_RTOL = 1e-9


def certifies_unboundedness(
    d: FloatArray, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray, u: FloatArray
) -> tuple[bool, dict[str, float]]:
    """Whether ``d`` proves ``min 1/2 x'Px + q'x, l <= Ax <= u`` unbounded.

    See :data:`CERTIFICATE_RTOL`; ``l``, ``u`` are ``-inf``/``+inf`` where absent.
    Returns the verdict and the residuals of ``d`` (normalised to ``||d||_inf = 1``):
    ``curvature`` (``||Pd||_inf``), ``recession`` (largest ``(Ad)_i`` past a finite
    bound, relative to the row's largest entry), ``descent`` (``q'd``).
    """
    size = float(np.abs(d).max(initial=0.0))
    if not np.isfinite(size) or size == 0.0:
        return False, {"curvature": float("nan"), "recession": float("nan"), "descent": 0.0}
    d = d / size
    Ad = A @ d
    row_size = np.maximum(1.0, abs(A).max(axis=1).toarray().ravel()) if A.shape[0] else Ad
    recession = np.maximum(np.where(u < np.inf, Ad, 0.0), np.where(l > -np.inf, -Ad, 0.0))
    found = {
        "curvature": float(np.abs(P @ d).max(initial=0.0)) / max(1.0, float(abs(P).max())),
        "recession": float((recession / row_size).max(initial=0.0)),
        "descent": float(q @ d),
    }
    proved = (
        found["curvature"] <= CERTIFICATE_RTOL
        and found["recession"] <= CERTIFICATE_RTOL
        and found["descent"] < -CERTIFICATE_RTOL * max(1.0, float(np.abs(q).max(initial=0.0)))
    )
    return proved, found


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
    checks_with_duals = True
    _solver: Any  # the extension's OSQPSolver (untyped), set by setup

    def __init__(self, **settings: Any) -> None:
        self._check_at_defaults = not (set(settings) & ACCURACY_SETTINGS)
        super().__init__(**{**DEFAULTS, **settings})

    def _keeps_residual_data(self) -> bool:
        return self.verify_residuals or self._check_at_defaults

    def _setup(
        self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray, u: FloatArray
    ) -> None:
        interface = osqp.OSQP()
        try:
            interface.setup(sp.triu(P, format="csc"), q, A, l, u, **self.settings)
        except (ValueError, osqp.OSQPException) as error:
            raise BackendError(f"OSQP rejected the problem or settings: {error!r}") from error
        self._infinity = interface.constant("OSQP_INFTY")
        self._P, self._A = P, A  # for checking dual infeasibility certificates
        self._l = np.maximum(l, -self._infinity)
        self._u = np.minimum(u, self._infinity)
        self._solver = interface._solver
        self.setup_calls += 1

    def _update_matrix(self, A: sp.csc_matrix, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """New values of ``A`` in place (``update_data_mat``: OSQP refactors its KKT matrix)."""
        self._call(self._solver.update_data_mat, P_x=None, P_i=None, A_x=A.data, A_i=None)
        self._A = A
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
        if status is SolveStatus.DUAL_INFEASIBLE:
            proved, found = certifies_unboundedness(
                np.array(solution.dual_inf_cert),
                self._P,
                self._q,
                self._A,
                np.where(self._l <= -self._infinity, -np.inf, self._l),
                np.where(self._u >= self._infinity, np.inf, self._u),
            )
            if not proved:
                return QPSolution.failed(
                    SolveStatus.NUMERICAL_ERROR,
                    info.iter,
                    info.solve_time,
                    reported=SolveStatus.DUAL_INFEASIBLE.value,
                    certificate=found,
                    raw_status=info.status,
                )
        return self._result(
            status,
            solution.x,
            solution.y,
            info.iter,
            info.solve_time + info.polish_time,
            verify=self.verify_residuals or self._check_at_defaults,
            raw_status=info.status,
            polish_status=info.status_polish,
        )
