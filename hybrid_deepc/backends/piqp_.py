"""PIQP backend: proximal interior point, sparse interface, one instance per free/equality pattern.

PIQP solves ``min 1/2 x'Px + c'x`` s.t. ``A x = b``, ``h_l <= G x <= h_u``
with infinite entries of ``h_l``/``h_u`` allowed. Equality rows go to ``A``,
every other non-free row to ``G`` with its own bounds, so switching a row
between lower-, upper- and two-sided is a native vector update. Free rows are
left out of ``G``: PIQP zeroes the ``G`` rows whose two bounds are infinite
(and warns on every update), after which that row can no longer be switched
back on. Setup: once per distinct pattern of free and equality rows (a
:class:`~hybrid_deepc.backends.pattern_cached.PatternCachedBackend`); within a pattern
``update(c=, b=, h_l=, h_u=)`` only; new values of ``A`` on its pattern
(:meth:`~hybrid_deepc.backends.QPBackend.update_matrix`) go into every kept
instance in place (``update(A=, G=)``). (Equalities as ``h_l == h_u`` in ``G``
also converge, but PIQP's documented place for them is ``A``.)

Defaults (:data:`DEFAULTS`): ``eps_abs``, ``eps_rel`` and the duality gap
test at ``eps_duality_gap_abs``, ``eps_duality_gap_rel``, all 1e-10. The
residual tolerances alone do not bound the complementarity at active bounds:
without the gap test, at ``eps_abs = eps_rel = 1e-6``, a two-tank DeePC ended
6e-8 off in the objective and a badly scaled press 5e-7; with it, both 1e-11
at the same ``eps``. At PIQP 0.7's own values (1e-8 absolute, 1e-9 relative)
a small input-bounded MPC (objective 0.0039, inputs in units 1 and 100) ended
2.7e-7 relative off in the objective with the bound multipliers 2.0e-5 off in
objective units; at 1e-10, 2.7e-9 and 2.0e-7, for one more iteration (9 ->
10). A caller's settings replace these one by one.

Its ``solved`` is no certificate when ``P`` is singular (seen: at ``eps_abs``
1e-7 / ``eps_rel`` 1e-8, 22.52 for an optimum of 15.79 whose states are 3e8
along costless directions, as Clarabel did):
:attr:`~hybrid_deepc.backends.QPBackend.certifies_singular` is False, so with
such a ``P`` every solved point is residual-checked
(:mod:`~hybrid_deepc.backends.residuals`, PIQP's multipliers tried first) and
``solved_inaccurate`` outside the tier, unless ``verify_residuals`` was given
explicitly.

Warm start: none (interior point); ``x0``/``y0`` are ignored.

An instance that was updated since its setup and whose solve ends with any
status but ``solved`` is set up afresh with the same vectors and solved once
more (``info["fresh_retry"]``; the retry's setup is counted in
``setup_calls``, the iterations and solver time are those of both solves):
PIQP 0.7 solves a QP differently after ``update`` than after ``setup`` with
the same vectors (seen: a pure feasibility problem, every cost zero, solved
in 12 iterations after a setup and ending ``max_iterations`` at 250 after a
setup and an update with the setup's own ``c``, ``b``, ``h_l``, ``h_u``;
each of those updated alone, it solved).

Statuses: PIQP's infeasibility verdicts are checked by their certificates
(the multipliers ``y``, ``z_u - z_l`` for ``primal_infeasible``, ``x`` for
``dual_infeasible``) on the QP's own data
(:mod:`~hybrid_deepc.backends.certificates`): its own tests fire on feasible
problems (seen: ``primal_infeasible`` on DeePC problems whose optimum is
1.8e7, ``dual_infeasible`` on a bounded one), reported ``numerical_error``
(``info["reported"]``) when the certificate fails.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import piqp
import scipy.sparse as sp
from numpy.typing import NDArray

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.backends.pattern_cached import PatternCachedBackend
from hybrid_deepc.backends.rows import RowType
from hybrid_deepc.backends.solution import BackendError, QPSolution, SolveStatus

_STATUS = {
    piqp.Status.PIQP_SOLVED: SolveStatus.SOLVED,
    piqp.Status.PIQP_PRIMAL_INFEASIBLE: SolveStatus.PRIMAL_INFEASIBLE,
    piqp.Status.PIQP_DUAL_INFEASIBLE: SolveStatus.DUAL_INFEASIBLE,
    piqp.Status.PIQP_MAX_ITER_REACHED: SolveStatus.MAX_ITERATIONS,
    piqp.Status.PIQP_NUMERICS: SolveStatus.NUMERICAL_ERROR,
}


@dataclass
class _Instance:
    """A PIQP solver set up for one pattern, with its row indices and bound buffers."""

    pattern: NDArray[np.int8]
    eq: NDArray[np.intp]
    ineq: NDArray[np.intp]
    solver: piqp.SparseSolver
    #: The vectors of the last ``update`` since ``setup`` (None: none since).
    updated: tuple[FloatArray, FloatArray, FloatArray] | None = field(default=None, init=False)
    b: FloatArray = field(init=False)
    h_l: FloatArray = field(init=False)
    h_u: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.b = np.empty(self.eq.size)
        self.h_l = np.empty(self.ineq.size)
        self.h_u = np.empty(self.ineq.size)

    def fill(self, l: FloatArray, u: FloatArray) -> dict[str, FloatArray]:
        """Bounds of this pattern as keyword arguments of ``setup``/``update``."""
        vectors = {}
        if self.eq.size:
            vectors["b"] = np.take(l, self.eq, out=self.b)
        if self.ineq.size:
            vectors["h_l"] = np.take(l, self.ineq, out=self.h_l)
            vectors["h_u"] = np.take(u, self.ineq, out=self.h_u)
        return vectors


#: Accuracy settings of a :class:`PiqpBackend` unless the caller gives them.
DEFAULTS: dict[str, Any] = {
    "eps_abs": 1e-10,
    "eps_rel": 1e-10,
    "check_duality_gap": True,
    "eps_duality_gap_abs": 1e-10,
    "eps_duality_gap_rel": 1e-10,
}


class PiqpBackend(PatternCachedBackend[_Instance]):
    """PIQP (``piqp.SparseSolver``) with one instance per free/equality row pattern.

    Parameters
    ----------
    max_patterns : int
        Most set-up instances kept (least recently used evicted).
    **settings
        ``piqp.Settings`` attributes, e.g. ``eps_abs``, ``eps_rel``,
        ``max_iter``, ``verbose``; defaults :data:`DEFAULTS` (see the module
        docstring) and ``compute_timings=True`` (it provides ``solver_time``).
    """

    certifies_singular: ClassVar[bool] = False  # see the module docstring
    checks_with_duals: ClassVar[bool] = True  # its own multipliers certify a point

    name = "piqp"
    form = "sparse"
    merge_inequalities = True

    def __init__(self, max_patterns: int = 128, **settings: Any) -> None:
        super().__init__(max_patterns, **{"compute_timings": True, **DEFAULTS, **settings})

    def _prepare(self, P: sp.csc_matrix, A: sp.csc_matrix) -> None:
        probe = piqp.SparseSolver()
        for key in self.settings:
            if not hasattr(probe.settings, key):
                raise BackendError(f"piqp: unknown setting '{key}'")
        self._P_triu = sp.triu(P, format="csc")
        self._A_rows = A.tocsr()

    def _build(
        self, pattern: NDArray[np.int8], q: FloatArray, l: FloatArray, u: FloatArray
    ) -> _Instance:
        solver = piqp.SparseSolver()
        for key, value in self.settings.items():
            setattr(solver.settings, key, value)
        instance = _Instance(
            pattern,
            np.flatnonzero(pattern == RowType.EQUAL),
            np.flatnonzero(pattern == RowType.RANGE),
            solver,
        )
        matrices = {}
        if instance.eq.size:
            matrices["A"] = self._A_rows[instance.eq].tocsc()
        if instance.ineq.size:
            matrices["G"] = self._A_rows[instance.ineq].tocsc()
        self._call(solver.setup, self._P_triu, q, **matrices, **instance.fill(l, u))
        self.setup_calls += 1
        return instance

    def _update_matrix(self, A: sp.csc_matrix, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """New values of ``A`` in every kept instance (``update(A=, G=)``), then the vectors."""
        self._A_rows = A.tocsr()
        for instance in self._cache.values():
            matrices = {}
            if instance.eq.size:
                matrices["A"] = self._A_rows[instance.eq].tocsc()
            if instance.ineq.size:
                matrices["G"] = self._A_rows[instance.ineq].tocsc()
            self._call(instance.solver.update, **matrices)
        self._matrix_replaced(A)
        self.update(q, l, u, validate=False)

    def _refresh(self, entry: _Instance, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        self._call(entry.solver.update, c=q, **entry.fill(l, u))
        entry.updated = (q, l, u)

    def _solve(self, x0: FloatArray | None, y0: FloatArray | None) -> QPSolution:
        """Solve the current pattern's instance (``x0``/``y0`` are ignored)."""
        instance = self._current
        status = self._call(instance.solver.solve)
        iterations, solver_time, fresh_retry = 0, 0.0, False
        if status != piqp.Status.PIQP_SOLVED and instance.updated is not None:
            # an updated instance that fails is set up afresh with its vectors and solved once
            # more (module docstring: PIQP 0.7 after an update is not PIQP after a setup)
            iterations = int(instance.solver.result.info.iter)
            solver_time = float(instance.solver.result.info.solve_time)
            instance.solver = self._build(instance.pattern, *instance.updated).solver
            instance.updated, fresh_retry = None, True
            status = self._call(instance.solver.solve)
        result = instance.solver.result
        y = np.zeros(self.m)
        y[instance.eq] = result.y
        y[instance.ineq] = result.z_u - result.z_l
        verdict = _STATUS.get(status, SolveStatus.SOLVER_ERROR)
        x = np.array(result.x)
        return self._result(
            verdict,
            x,
            y,
            int(result.info.iter) + iterations,
            float(result.info.solve_time) + solver_time,
            raw_status=status.name,
            fresh_retry=fresh_retry,
            certificate=x if verdict is SolveStatus.DUAL_INFEASIBLE else y,
        )
