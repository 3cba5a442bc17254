"""The condensed form: equality constraints eliminated, one dense QP per mode schedule.

For a schedule, the active equality rows ``E x = e(theta)`` (dynamics, initial
conditions, predictors, active mode equalities) are eliminated by writing

    x = T w + t0 + T_theta theta

and the QP becomes dense in ``w``:

    min 1/2 w'Hw + f'w   s.t.  lo <= G w <= hi,
    f = f0 + F_theta theta,  lo = lo0 + Lo_theta theta,  hi = hi0 + Hi_theta theta.

Per step, ``f``, ``lo``, ``hi`` and the offset ``t0 + T_theta theta`` of ``x``
come from one product: the schedule's
:class:`~hybrid_deepc.compile.sparse.VectorMap` stacks the four maps
(``T_theta`` is a view of its matrix).

Elimination through the dynamics: when the non-input variables form a square
block ``E_B`` of the equalities (the usual MPC case: states and auxiliary
signals are determined by the inputs) and eliminating it keeps the problem
well conditioned, the inputs are kept (``w`` = the inputs, so input bounds
stay simple bounds) and everything else is eliminated. Otherwise ``w`` are
coordinates in an orthonormal basis ``Q`` of the null space of ``E`` and ``t``
the minimum-norm particular solution.

Conditioning: both bases span the null space of ``E``, so ``T = Q M`` for an
invertible ``M`` with ``cond(M) = cond(T)``, and the condensed Hessians are
related by ``H_inputs = M' H_null M``: keeping the inputs can make ``H`` up to
``cond(T)^2`` times worse conditioned than the orthonormal basis does (and
``f`` and the particular solution correspondingly larger). Through an
ill-conditioned ``E_B`` (unstable dynamics over a long horizon, a data block
whose predictor couples future states and outputs) the condensed data grow
by orders of magnitude while the optimum stays small; solvers that stop at
tolerances relative to their data then return feasible, clearly suboptimal
points and call them solved (seen: objective 7.68 instead of 7.52 on
Clarabel, 14.4 on OSQP). So the inputs are kept only when
``cond(T) <= ELIMINATION_MAX_COND``, with ``T`` measured in the signals'
own units (of a scaled compiled QP, :mod:`hybrid_deepc.compile.scaling`:
``D T_hat D_inputs^-1``), so the choice does not depend on the scaling: an
equilibration shrinks the states far more than the inputs, and the scaled
``T_hat`` of a well-conditioned elimination looked ill-conditioned (on the
soft-wall tutorial 17.8 became several hundred, and the null-space basis that
replaced it took OSQP 20800 iterations instead of 300). One condensation is
computed per distinct schedule and cached.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.compile.sparse import CompiledQP, VectorMap, compact_map

#: Reciprocal condition number of ``E_B`` below which it is treated as singular.
ELIMINATION_MIN_RCOND = 1e-10
#: Largest 2-norm condition number of the input elimination's ``T`` for which the
#: inputs are kept (``H`` at most ``ELIMINATION_MAX_COND**2`` times worse
#: conditioned than with the orthonormal null-space basis). Measured on random
#: problems solved by Clarabel and PIQP at their default tolerances: relative
#: objective errors of 1e-8 or less below 30, up to 5e-6 at 50-120, 1e-3 and
#: worse above 1e3. PogoX's DAPC eliminates with ``cond(T)`` of 1 to 2.
ELIMINATION_MAX_COND = 30.0
#: Rows of ``G`` with a norm below this fraction of the largest row norm are
#: "fixed" rows: their value does not depend on ``w`` and is only checked.
FIXED_ROW_RTOL = 1e-12


@dataclass
class CondensedQP:
    """The dense QP in ``w`` for one schedule; see the module docstring.

    Attributes
    ----------
    H : numpy.ndarray, shape (k, k)
    G : numpy.ndarray, shape (r, k)
        Remaining (inequality) rows; their bounds and the linear cost are in
        ``vector_map``.
    T : numpy.ndarray, shape (n, k)
    t0 : numpy.ndarray, shape (n,)
        The map back to ``x = T w + t0 + T_theta theta`` (``T_theta theta``: the
        last ``n`` products of ``vector_map``).
    check_rows : numpy.ndarray of int
        Rows of the sparse QP the condensed QP cannot enforce, verified after
        each solve: inequality rows that do not depend on ``w`` ("fixed"), and
        the equalities when they are rank deficient (possibly inconsistent).
    check_A, check_l0, check_L_theta, check_u0, check_U_theta
        Those rows of ``A`` (dense) and their bound maps.
    method : {"inputs", "nullspace"}
    vector_map : VectorMap
        ``[f; lo; hi]`` and, after them, the offset ``t0 + T_theta theta`` of ``x``.
    """

    H: FloatArray
    G: FloatArray
    T: FloatArray
    t0: FloatArray
    check_rows: IntArray
    check_A: FloatArray
    check_l0: FloatArray
    check_L_theta: FloatArray
    check_u0: FloatArray
    check_U_theta: FloatArray
    method: Literal["inputs", "nullspace"]
    vector_map: VectorMap

    @property
    def n(self) -> int:
        """Number of condensed variables."""
        return self.H.shape[0]

    def vectors(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``f``, ``lo``, ``hi`` for the parameter vector ``theta``.

        Raises
        ------
        ParameterError
            See :meth:`VectorMap.products`.
        """
        return self.vector_map.vectors(self.vector_map.products(theta))

    def expand(self, w: FloatArray, theta: FloatArray) -> FloatArray:
        """The full decision vector ``x`` for condensed variables ``w``."""
        return self.expand_from(w, self.vector_map.products(theta))

    def expand_from(self, w: FloatArray, products: FloatArray) -> FloatArray:
        """``x`` for ``w`` and the :meth:`VectorMap.products` of the same ``theta``."""
        x = self.T @ w
        x += self.t0
        x += products[products.size - x.size :]
        return x

    def satisfies_checked_rows(self, x: FloatArray, theta: FloatArray, rtol: float) -> bool:
        """Whether ``x`` satisfies the rows in ``check_rows`` (tolerance relative to the bounds)."""
        if self.check_rows.size == 0:
            return True
        values = self.check_A @ x
        lower = self.check_l0 + self.check_L_theta @ theta
        upper = self.check_u0 + self.check_U_theta @ theta
        scale = 1.0 + np.maximum(
            np.abs(np.where(np.isfinite(lower), lower, 0.0)),
            np.abs(np.where(np.isfinite(upper), upper, 0.0)),
        )
        return bool(
            np.all(values >= lower - rtol * scale) and np.all(values <= upper + rtol * scale)
        )


def _in_signal_units(qp: CompiledQP, T: FloatArray, free: IntArray) -> FloatArray:
    """``T`` of the scaled QP as the map of the inputs to ``x`` in the signals' units."""
    if qp.scaling is None:
        return T
    D = qp.scaling.variables
    return T * D[:, None] / D[free][None, :]


def _elimination(
    qp: CompiledQP, rows: IntArray
) -> tuple[FloatArray, FloatArray, bool, Literal["inputs", "nullspace"]]:
    """``T``, ``S`` with ``t(theta) = S e(theta)``, and whether ``E`` is rank deficient.

    When deficient, ``S e`` satisfies a maximal independent subset of the rows
    (the others are checked after each solve, see :attr:`CondensedQP.check_rows`).
    """
    n = qp.n
    if rows.size == 0:  # no equality row under this schedule: every variable stays free
        return np.eye(n), np.zeros((n, 0)), False, "inputs"
    E = qp.A[rows].toarray()
    inputs = np.zeros(n, dtype=bool)
    for name, block in qp.variables.items():
        if qp.variable_kinds[name] == "input":
            inputs[block.indices] = True
    free, basic = np.flatnonzero(inputs), np.flatnonzero(~inputs)
    if basic.size == rows.size and free.size:
        E_B = E[:, basic]
        lu = scipy.linalg.lu_factor(E_B, check_finite=False)
        norm = np.abs(E_B).sum(axis=0).max()
        rcond = scipy.linalg.lapack.dgecon(lu[0], norm, norm="1")[0] if norm > 0 else 0.0
        if rcond >= ELIMINATION_MIN_RCOND:
            T = np.zeros((n, free.size))
            T[free, np.arange(free.size)] = 1.0
            T[basic] = -scipy.linalg.lu_solve(lu, E[:, free], check_finite=False)
            if np.linalg.cond(_in_signal_units(qp, T, free)) <= ELIMINATION_MAX_COND:
                S = np.zeros((n, rows.size))
                S[basic] = scipy.linalg.lu_solve(lu, np.eye(rows.size), check_finite=False)
                return T, S, False, "inputs"
    # E' [:, pivots] = Q R: the first `rank` pivoted rows of E are independent, and
    # t = Q_r R_r^-T e[pivots[:rank]] solves them with the least norm (t in range(E'))
    Q, R, pivots = scipy.linalg.qr(E.T, pivoting=True)
    diagonal = np.abs(np.diag(R)) if R.size else np.zeros(0)
    rank = int(np.count_nonzero(diagonal > diagonal.max(initial=0.0) * max(E.shape) * 1e-14))
    S = np.zeros((n, rows.size))
    S[:, pivots[:rank]] = Q[:, :rank] @ scipy.linalg.solve_triangular(
        R[:rank, :rank], np.eye(rank), trans="T", check_finite=False
    )
    return Q[:, rank:], S, rank < rows.size, "nullspace"


def condense(qp: CompiledQP, codes: IntArray) -> CondensedQP:
    """Condense the compiled QP for the encoded schedule ``codes`` (shape ``(horizon,)``)."""
    active = np.ones(qp.m, dtype=bool)
    active[qp.conditional_rows[~qp.active_conditional(codes)]] = False
    equality_rows = np.flatnonzero(active & qp.equality)
    inequality_rows = np.flatnonzero(active & ~qp.equality)
    T, S, deficient, method = _elimination(qp, equality_rows)
    # t(theta) = S e(theta) with e = l0 + L_theta theta on the equality rows
    t0 = S @ qp.l0[equality_rows]
    T_theta = S @ qp.L_theta[equality_rows].toarray()
    P = qp.P.toarray()
    H = T.T @ P @ T
    H = 0.5 * (H + H.T)
    f0 = T.T @ (P @ t0 + qp.q0)
    F_theta = T.T @ (P @ T_theta + qp.Q_theta.toarray())
    A_in = qp.A[inequality_rows].toarray()
    G = A_in @ T
    norms = np.linalg.norm(G, axis=1) if G.size else np.zeros(inequality_rows.size)
    fixed = norms <= FIXED_ROW_RTOL * max(norms.max(initial=0.0), 1.0)
    kept = ~fixed
    shift0 = A_in @ t0
    shift_theta = A_in @ T_theta

    def bound(constant: FloatArray, theta_map: FloatArray) -> tuple[FloatArray, FloatArray]:
        finite = np.isfinite(constant[inequality_rows])
        offset = np.where(finite, constant[inequality_rows] - shift0, constant[inequality_rows])
        mapping = np.where(finite[:, None], theta_map - shift_theta, 0.0)
        return offset[kept], mapping[kept]

    lo0, Lo_theta = bound(qp.l0, qp.L_theta[inequality_rows].toarray())
    hi0, Hi_theta = bound(qp.u0, qp.U_theta[inequality_rows].toarray())
    check = inequality_rows[fixed]
    if deficient:
        check = np.concatenate([equality_rows, check])
    k, r = T.shape[1], lo0.size
    # one stacked map for f, lo, hi and, in its last rows, the offset of x
    matrix, index = compact_map(np.vstack([F_theta, Lo_theta, Hi_theta, T_theta]), k + 2 * r)
    vector_map = VectorMap.build(
        matrix,
        index,
        np.concatenate([f0, lo0, hi0]),
        k,
        np.isfinite(lo0),
        np.isfinite(hi0),
        qp.parameters,
    )
    return CondensedQP(
        H=H,
        G=G[kept],
        T=T,
        t0=t0,
        check_rows=check,
        check_A=qp.A[check].toarray(),
        check_l0=qp.l0[check],
        check_L_theta=qp.L_theta[check].toarray(),
        check_u0=qp.u0[check],
        check_U_theta=qp.U_theta[check].toarray(),
        method=method,
        vector_map=vector_map,
    )
