"""DAQP backend: dual active-set solver on dense matrices, native updates.

DAQP solves ``min 1/2 x'Hx + f'x`` s.t. ``blower <= [x_s; A x] <= bupper``
where the first ``ms`` constraints are *simple bounds* on the first ``ms``
variables. Rows of ``A`` with a single nonzero ``a`` in column ``j`` become
simple bounds on ``x_j`` (bounds divided by ``a``, swapped when ``a < 0``; one
row per variable, the variables permuted so that bounded ones come first); the
other rows are general constraints. Equality rows (``l == u``) carry DAQP's
equality sense flag (5 = active and immutable); free rows have infinite bounds,
which DAQP ignores.

Setup: once per :meth:`DaqpBackend.setup` (``daqp.Model``: Cholesky of ``H``);
``setup_calls`` stays 1. The model is set up with every constraint switched
off and then given the real vectors by an update: DAQP's setup fails outright
(the model unusable) when it finds the first vectors infeasible, while an
update only reports it. A QP without constraint rows gets one free row (DAQP
needs at least one). Updates pass ``f``, ``bupper``, ``blower``; when the
row-type pattern changes they also pass the sense flags, which resets the
working set to the equality rows. DAQP's kept working set is wrong once row
types change (seen: NaN or non-optimal points reported optimal), so a pattern
change costs the warm start, not a setup.

A solve whose result is not ``solved`` is retried once on a freshly set-up
``daqp.Model`` (new workspace, working set of the equality rows), the retry
marked ``info["cold_retry"]``: with a singular ``H``, DAQP 0.11 given the same
sequence of identical updates ends differently from run to run, even within
one process (measured on a warm-started schedule switch: 26 iterations and
optimal in most runs, 20-29 iterations, a NaN point reported optimal, or a
``-1`` infeasibility verdict in 1 run of 10 to 40), so the failure of a kept
workspace is not the solver's last word; a fresh one ends as that schedule
solved alone does.

Warm start: from the previous working set within a pattern; ``solve(y0=...)``
activates the rows whose multiplier in ``y0`` is nonzero (on the side its sign
says, when that bound is finite). ``x0`` is ignored (``daqp.Model`` takes a
primal start only at setup).

Equality reduction is forced on (``eq_reduction=1``; DAQP's automatic choice
applies it to cold starts only): on the DAPC-size benchmark
(the former synthetic ``solvers_bench.backends`` QP, 200 steps) it cuts update + solve from 6.8 to
0.12 ms with a fixed schedule and from 12.6 to 1.0 ms when the schedule shifts
every step, with the same answers. Of that 1.0 ms, about 0.8 ms is DAQP's own
``update`` with new sense flags (outside its reported ``solve_time``).

Statuses: DAQP's infeasibility and unboundedness verdicts come without a
certificate (``lam`` holds none; its infeasibility test is on the dual of its
own scaled problem), so they are reported ``numerical_error`` with
``info["reported"]`` the verdict
(:meth:`~hybrid_deepc.backends.QPBackend._result`): this backend never says
infeasible. With
a positive definite ``H`` its ``solved`` is the exact optimum of the final
working set. A singular ``H`` (signals without a cost) is solved by DAQP's
proximal-point iterations (the default ``eps_prox < 0`` switches them on),
which can stop far from the optimum and still report it optimal (seen: 63.3
for an optimum of 34.4; 0.2007 for 0.1797 at a point whose gradient in the
null space of ``H`` was 1e-8): for such an ``H``
(:attr:`~hybrid_deepc.backends.QPBackend.certifies_singular` is False) every
solved point is residual-checked (:mod:`~hybrid_deepc.backends.residuals`,
as for the non-certifying backends) and reported ``solved_inaccurate``
outside the tier, unless ``verify_residuals`` was given explicitly.
"""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import daqp
import numpy as np
import scipy.sparse as sp

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.backends.base import QPBackend
from hybrid_deepc.backends.rows import RowType, row_types
from hybrid_deepc.backends.solution import BackendError, QPSolution, SolveStatus

_STATUS = {
    1: SolveStatus.SOLVED,
    2: SolveStatus.SOLVED,  # optimal with soft constraints (none are posed here)
    -1: SolveStatus.PRIMAL_INFEASIBLE,
    -2: SolveStatus.NUMERICAL_ERROR,  # cycling
    -3: SolveStatus.DUAL_INFEASIBLE,  # unbounded
    -4: SolveStatus.MAX_ITERATIONS,
    -5: SolveStatus.NUMERICAL_ERROR,  # non-convex (H not positive definite)
    -6: SolveStatus.SOLVER_ERROR,  # overdetermined initial working set
    -7: SolveStatus.TIME_LIMIT,
}
_ACTIVE, _LOWER, _EQUALITY = 1, 2, 5
_NAN = float("nan")
_SOLVED, _SOLVER_ERROR = SolveStatus.SOLVED, SolveStatus.SOLVER_ERROR  # module constants: hot path


class DaqpBackend(QPBackend):
    """DAQP (``daqp.Model``) on the dense problem, unit rows as simple bounds.

    Parameters
    ----------
    **settings
        ``daqp.Model.settings`` keys, e.g. ``primal_tol``, ``dual_tol``,
        ``iter_limit``, ``eps_prox``, ``time_limit`` (s); ``eq_reduction``
        defaults to 1 (forced on).
    """

    name = "daqp"
    form = "dense"
    certifies_singular: ClassVar[bool] = False  # proximal iterations (module docstring)
    _model: daqp.Model  # set by setup

    def __init__(self, **settings: Any) -> None:
        super().__init__(**{"eq_reduction": 1, **settings})

    def _setup(
        self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray, u: FloatArray
    ) -> None:
        if self.m == 0:  # one free row: DAQP's update cannot take empty bounds
            A, l, u = sp.csc_matrix((1, self.n)), np.full(1, -np.inf), np.full(1, np.inf)
        A_dense = A.toarray()
        n, m = self.n, A.shape[0]
        unit = np.count_nonzero(A_dense, axis=1) == 1
        unit_rows = np.flatnonzero(unit)
        unit_vars = np.argmax(A_dense[unit_rows] != 0, axis=1)
        bound_vars, first = np.unique(unit_vars, return_index=True)
        bound_rows = unit_rows[first]
        coefficient = A_dense[bound_rows, bound_vars]
        general = np.setdiff1d(np.arange(m), bound_rows)
        # what setup_like compares a new problem's A with (the unit rows and their entries)
        self._bound_structure = (unit, unit_vars, bound_rows, bound_vars, coefficient, general)
        self._perm = np.concatenate((bound_vars, np.setdiff1d(np.arange(n), bound_vars)))
        # DAQP constraint k is row order[k] of A, scaled by scale[k].
        self._order = np.concatenate((bound_rows, general))
        self._unpermute = np.argsort(self._perm)
        self._unorder = np.argsort(self._order)[: self.m]  # not the free row added for m = 0
        self._scale = np.concatenate((1.0 / coefficient, np.ones(general.size)))
        self._order_back = (self._unpermute, (self._unorder, self._scale))
        flip = np.concatenate((coefficient < 0, np.zeros(general.size, dtype=bool)))
        # [bupper; blower] = [l; u][source] * [scale; scale]: one gather, one product.
        self._source = np.concatenate(
            (
                np.where(flip, self._order, self._order + m),
                np.where(flip, self._order + m, self._order),
            )
        )
        self._scale2 = np.concatenate((self._scale, self._scale))
        self._scaled = bool((self._scale2 != 1.0).any())
        self._free = (l, u)
        unknown = set(self.settings) - set(daqp.Model().settings)
        if unknown:
            raise BackendError(f"daqp: unknown settings {sorted(unknown)}")
        self._set_model(P.toarray(), A_dense, q, l, u)

    def _setup_like(
        self,
        other: QPBackend,
        P: sp.csc_matrix,
        P_dense: FloatArray,
        q: FloatArray,
        A: sp.csc_matrix,
        A_dense: FloatArray,
        l: FloatArray,
        u: FloatArray,
    ) -> None:
        """Reuse ``other``'s simple bounds and permutation when ``A`` has the same unit rows.

        The same unit rows: the same rows with one non-zero each, in the
        same columns, with the same values on the rows taken as bounds;
        then everything :meth:`_setup` derives from ``A`` is ``other``'s.
        """
        if (
            not isinstance(other, DaqpBackend)
            or self.m == 0
            or other.settings != self.settings
            or other.m != self.m
        ):
            self._setup(P, q, A, l, u)
            return
        unit, unit_vars, bound_rows, bound_vars, coefficient, _ = other._bound_structure
        new_unit = np.count_nonzero(A_dense, axis=1) == 1
        if not (
            np.array_equal(new_unit, unit)
            and np.array_equal(np.argmax(A_dense[unit] != 0, axis=1), unit_vars)
            and np.array_equal(A_dense[bound_rows, bound_vars], coefficient)
        ):
            self._setup(P, q, A, l, u)
            return
        for name in (
            "_bound_structure",
            "_perm",
            "_order",
            "_unpermute",
            "_unorder",
            "_scale",
            "_order_back",
            "_source",
            "_scale2",
            "_scaled",
            "_free",
        ):
            setattr(self, name, getattr(other, name))
        self._set_model(P_dense, A_dense, q, l, u)

    def _set_model(
        self, P_dense: FloatArray, A_dense: FloatArray, q: FloatArray, l: FloatArray, u: FloatArray
    ) -> None:
        """The buffers and the ``daqp.Model`` of the permuted problem, then its first vectors."""
        n, m = self.n, self._order.size
        general = self._bound_structure[5]
        self._f = np.empty(n)
        self._lu = np.empty(2 * m)
        self._bounds = np.empty(2 * m)
        self._bu = self._bounds[:m]
        self._bl = self._bounds[m:]
        self._H = np.ascontiguousarray(P_dense[np.ix_(self._perm, self._perm)])
        self._A_general = np.ascontiguousarray(A_dense[general][:, self._perm])
        model = self._new_model()
        self._model = model
        self._pattern = b""  # the update below passes the sense flags
        self._key = -1
        self._views: tuple[FloatArray | None, ...] = ()
        self.setup_calls += 1
        self._update(q, l, u)

    def _new_model(self) -> daqp.Model:
        """A ``daqp.Model`` set up with every constraint switched off (module docstring)."""
        n, m = self.n, self._bu.size
        model = daqp.Model()
        model.settings = self.settings
        flag, _ = model.setup(
            self._H,
            np.zeros(n),
            self._A_general,
            np.full(m, np.inf),
            np.full(m, -np.inf),
            np.zeros(m, dtype=np.intc),
        )
        if flag < 0:
            raise BackendError(f"daqp: setup failed with exit flag {flag}")
        return model

    def _fill(self, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """Write ``f``, ``bupper``, ``blower`` (DAQP order and scaling) into their buffers."""
        q.take(self._perm, out=self._f)
        np.concatenate((l, u), out=self._lu)
        self._lu.take(self._source, out=self._bounds)
        if self._scaled:
            self._bounds *= self._scale2

    def _row_pattern(self) -> bytes:
        """What the row types depend on, as bytes: which bounds are finite, which are equal.

        Two ufuncs instead of :func:`row_types`, computed only when this changes.
        """
        return np.isfinite(self._bounds).tobytes() + np.equal(self._bu, self._bl).tobytes()

    def _sense(self, y: FloatArray | None = None) -> np.ndarray:
        """Sense flags: equalities, plus the rows a multiplier guess ``y`` activates."""
        sense = np.where(self._types == RowType.EQUAL, _EQUALITY, 0).astype(np.intc)
        if y is not None:
            lam = y[self._order] / self._scale
            upper = (lam > 0) & (self._bu < np.inf) & (sense == 0)
            lower = (lam < 0) & (self._bl > -np.inf) & (sense == 0)
            sense[upper] = _ACTIVE
            sense[lower] = _ACTIVE | _LOWER
        return sense

    def _native(self) -> bool:
        """Whether :meth:`update_vectors` takes DAQP's own vectors (no residual check to feed)."""
        return self.m > 0 and not self.verify_residuals

    def layout(self) -> tuple[np.ndarray, FloatArray]:
        """DAQP's ``[f; bupper; blower]``: ``q`` permuted, the bounds gathered and scaled."""
        if not self._native():
            return super().layout()
        n = self.n
        return (
            np.concatenate((self._perm, n + self._source)),
            np.concatenate((np.ones(n), self._scale2)),
        )

    def update_vectors(self, vectors: FloatArray, key: int) -> None:
        """DAQP's vectors handed over as views; the row types re-derived only on a new ``key``."""
        if key == self._key:  # the same schedule's buffer as the last call: its views
            self._call_s = 0.0
            self._update_flag = self._call(self._model.update, *self._views)
            return
        if not self._native():
            super().update_vectors(vectors, key)
            return
        n, m = self.n, self.m
        self._key = key
        # Model.update(H, f, A, bupper, blower), positionally
        f, bupper, blower = vectors[:n], vectors[n : n + m], vectors[n + m :]
        self._vector_views = (f, bupper, blower)
        self._views = (None, f, None, bupper, blower)
        self._call_s = 0.0
        np.copyto(self._f, vectors[:n])
        np.copyto(self._bounds, vectors[n:])
        self._update_types()

    def solve_vectors(self, vectors: FloatArray, key: int) -> QPSolution:
        """:meth:`solve_affine` on vectors made by the caller."""
        solution = self._step(vectors, key, None)
        assert solution is not None  # no product to check
        return solution

    def solve_affine(
        self,
        matrix: FloatArray,
        theta: FloatArray,
        offset: FloatArray,
        vectors: FloatArray,
        key: int,
        limit: float,
    ) -> QPSolution | None:
        """The product, its check, ``Model.update`` on the views and ``Model.solve``: one function.

        See :meth:`QPBackend.solve_affine <hybrid_deepc.backends.QPBackend.solve_affine>`
        and :meth:`_step`.
        """
        return self._step(vectors, key, (matrix, theta, offset, limit))

    def _step(
        self,
        vectors: FloatArray,
        key: int,
        affine: tuple[FloatArray, FloatArray, FloatArray, float] | None,
    ) -> QPSolution | None:
        """One step; with ``affine = (matrix, theta, offset, limit)`` the vectors made first.

        ``vectors = matrix @ theta + offset`` unless the product is out of
        range (``None``, :meth:`QPBackend.solve_affine`).

        A schedule seen last (``key``) is the step of a control loop:
        ``Model.update`` on its views and ``Model.solve``, timed together; a
        solved point with a finite ``x'x`` (then every entry is finite) is
        packaged here, in DAQP's order with DAQP's objective (as
        :meth:`_native_result` would). A new key, a failed update, anything
        but ``solved`` (retried once fresh, :meth:`_retried`) or a non-finite
        point take the general path.
        """
        if affine is not None:
            matrix, theta, offset, limit = affine
            products = matrix.dot(theta, out=vectors)
            if not products.dot(products) <= limit:
                return None
            vectors += offset
        if key != self._key:
            return super().solve_vectors(vectors, key)
        model = self._model
        start = time.perf_counter()
        self._update_flag = model.update(*self._views)
        if self._update_flag < 0:
            self._call_s = time.perf_counter() - start
            return self.solve()  # reports the failed update
        x, objective, flag, info = model.solve()
        call_time = time.perf_counter() - start
        if flag > 0 and math.isfinite(x.dot(x)):  # 1 and 2: solved (the native path's results)
            return QPSolution(
                _SOLVED,
                x,
                info["lam"],
                objective,
                info["iterations"],
                info["solve_time"],
                {"raw_status": flag},
                call_time,
                *self._order_back,
            )
        self._call_s = call_time
        solution = self._retried(self._result_of(x, objective, flag, info), *self._vector_views)
        solution.call_time, self._call_s = self._call_s, 0.0
        return solution

    def _update(self, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        if self.m == 0:
            l, u = self._free
        self._fill(q, l, u)
        self._key = -1  # the next update_vectors re-derives the row types and views
        self._update_types()

    def _update_types(self) -> None:
        """Pass the filled buffers to DAQP, with new sense flags when the row types changed."""
        pattern = self._row_pattern()
        if pattern == self._pattern:
            self._update_flag = self._call(
                self._model.update, f=self._f, bupper=self._bu, blower=self._bl
            )
        else:
            self._pattern = pattern
            self._types = row_types(self._bl, self._bu)
            self._update_flag = self._call(
                self._model.update, f=self._f, bupper=self._bu, blower=self._bl, sense=self._sense()
            )

    def _solve(self, x0: FloatArray | None, y0: FloatArray | None) -> QPSolution:
        """Solve from the kept working set, or from the rows ``y0`` activates (``x0`` ignored)."""
        if y0 is not None and self.m:
            self._update_flag = self._call(self._model.update, sense=self._sense(y0))
        if self._update_flag < 0:  # e.g. -1: the new vectors are infeasible
            status = _STATUS.get(self._update_flag, SolveStatus.SOLVER_ERROR)
            return self._result(status, None, None, -1, float("nan"), update_flag=self._update_flag)
        return self._solved(self._f, self._bu, self._bl)

    def _solved(self, f: FloatArray, bupper: FloatArray, blower: FloatArray) -> QPSolution:
        """``Model.solve``'s result; one that is not ``solved`` is retried once (:meth:`_retried`).

        ``f``, ``bupper``, ``blower``: the vectors of the last update.
        """
        return self._retried(self._result_of(*self._call(self._model.solve)), f, bupper, blower)

    def _retried(
        self, solution: QPSolution, f: FloatArray, bupper: FloatArray, blower: FloatArray
    ) -> QPSolution:
        """``solution``, or when it is not ``solved`` the solve again on a new model.

        The retry sets up a fresh ``daqp.Model`` (a new workspace; the working
        set of the equality rows) on the vectors ``f``, ``bupper``,
        ``blower`` of the last update and solves once more (module docstring:
        why); ``info["cold_retry"]`` says it happened, the iterations and
        solver time are those of both solves.
        """
        if solution.status == SolveStatus.SOLVED:
            return solution
        model = self._new_model()
        if self._call(model.update, f=f, bupper=bupper, blower=blower, sense=self._sense()) < 0:
            return solution
        self._model = model
        retried = self._result_of(*self._call(model.solve))
        retried.iterations += max(solution.iterations, 0)
        retried.solver_time += solution.solver_time
        retried.info["cold_retry"] = True
        return retried

    def _result_of(
        self, x_daqp: FloatArray, objective: float, flag: int, info: dict[str, Any]
    ) -> QPSolution:
        """The solution of ``Model.solve``'s outputs (residual-checked, or in DAQP's order)."""
        if self.verify_residuals:  # the residuals are computed in the QP's order
            x = x_daqp.take(self._unpermute)
            y = (info["lam"] * self._scale).take(self._unorder)
            return self._result(
                _STATUS.get(flag, SolveStatus.SOLVER_ERROR),
                x,
                y,
                int(info["iterations"]),
                float(info["solve_time"]),
                raw_status=int(flag),
            )
        return self._native_result(x_daqp, objective, flag, info)

    def _native_result(
        self,
        x_daqp: FloatArray,
        objective: float,
        flag: int,
        info: dict[str, Any],
        call_time: float = _NAN,
    ) -> QPSolution:
        """The solution of ``Model.solve``'s outputs: x and y stay in DAQP's order until read.

        The objective is DAQP's own. The native paths never residual-check
        (:meth:`_native`), so a solved point whose ``x'x`` is finite (then
        every entry is) is packaged here directly, as :meth:`_result` would;
        anything else goes through it (which tests entry by entry).
        """
        status = _STATUS.get(flag, _SOLVER_ERROR)
        if status is _SOLVED and math.isfinite(x_daqp.dot(x_daqp)):
            return QPSolution(
                status,
                x_daqp,
                info["lam"],
                float(objective),
                int(info["iterations"]),
                float(info["solve_time"]),
                {"raw_status": int(flag)},
                call_time,
                *self._order_back,
            )
        solution = self._result(
            status,
            x_daqp,
            info["lam"],
            int(info["iterations"]),
            float(info["solve_time"]),
            objective=float(objective),
            order=self._order_back,
            raw_status=int(flag),
        )
        solution.call_time = call_time
        return solution
