"""The condensed form: equality constraints eliminated, one dense QP per mode schedule.

For a schedule, the active equality rows ``E x = e(theta)`` (dynamics, initial
conditions, predictors, active mode equalities) are eliminated by writing

    x = T w + t0 + T_theta theta

and the QP becomes dense in ``w``:

    min 1/2 w'Hw + f'w   s.t.  lo <= G w <= hi,
    f = f0 + F_theta theta,  lo = lo0 + Lo_theta theta,  hi = hi0 + Hi_theta theta.

``G`` has the schedule's active inequality rows that have a finite bound
(a row without one, such as an unbounded component of a state bound,
constrains nothing and is left out).

Per step, ``f``, ``lo``, ``hi`` come from one product: the schedule's
:class:`~hybrid_deepc.compile.sparse.VectorMap` stacks their maps and, in its
last rows, ``T_theta`` (:attr:`CondensedQP.T_theta`, a view), which
:meth:`CondensedQP.expand` multiplies when ``x`` is read.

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

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.linalg

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.compile.sparse import CompiledQP, VectorMap, compact_map
from hybrid_deepc.threads import single_blas_thread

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
    equality_rows : numpy.ndarray of int
        The equality rows active under the schedule, when ``check_rows`` is
        not empty (else none); with ``equality_A``, ``equality_b0``,
        ``equality_B_theta`` (their rows of ``A`` and right-hand side maps)
        they make the Farkas certificate of a violated checked row
        (:meth:`infeasibility_certificate`).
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
    equality_rows: IntArray
    equality_A: FloatArray
    equality_b0: FloatArray
    equality_B_theta: FloatArray
    method: Literal["inputs", "nullspace"]
    vector_map: VectorMap
    _expansions: dict[tuple[int | None, int | None], tuple] = field(
        default_factory=dict, init=False, repr=False
    )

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

    @property
    def T_theta(self) -> FloatArray:
        """The map of ``theta`` into the offset of ``x``, shape (n, n_theta) (a view)."""
        matrix = self.vector_map.matrix
        return matrix[matrix.shape[0] - self.T.shape[0] :]

    def expand(self, w: FloatArray, theta: FloatArray, rows: slice | None = None) -> FloatArray:
        """The full decision vector ``x`` for condensed variables ``w`` (or its ``rows``).

        ``theta`` is the parameter vector the vectors of the solve came from
        (already checked by them). The pieces of a slice of rows are kept
        after its first expansion, the parts that are zero left out (a
        controller's inputs are, when the inputs are kept, a selection of
        ``w`` and nothing else).
        """
        key = (None, None) if rows is None else (rows.start, rows.stop)
        pieces = self._expansions.get(key)
        if pieces is None:
            pieces = self._expansions[key] = self.expansion(slice(*key))
        T, t0, T_theta = pieces
        x = T @ w
        if t0 is not None:
            x += t0
        if T_theta is not None:
            x += T_theta @ theta
        return x

    def expansion(self, rows: slice) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
        """``T``, ``t0``, ``T_theta`` restricted to ``rows`` (``None`` for zero parts)."""
        t0, T_theta = self.t0[rows], self.T_theta[rows]
        return (
            np.ascontiguousarray(self.T[rows]),
            t0.copy() if t0.any() else None,
            T_theta.copy() if T_theta.any() else None,
        )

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

    def infeasibility_certificate(
        self, x: FloatArray, theta: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """A Farkas certificate of the sparse QP from the checked row ``x`` violates most.

        A checked row ``a`` does not depend on ``w``: ``a`` lies in the row
        space of the active equalities ``E`` (``a T = 0``), so ``a = lambda' E``
        and every point satisfying them has ``a x = lambda' e(theta)``. With
        ``s = +1`` (upper bound violated) or ``-1`` (lower), ``y = s`` on
        that row and ``-s lambda`` on the equalities (a rank-deficient
        equality row itself: ``lambda`` over the others) has ``A'y = 0`` and
        a negative support when the value is out of bounds. Checked by the
        caller (:func:`hybrid_deepc.backends.certificates.certifies_infeasibility`)
        on the returned rows, as every backend's certificate is.

        Parameters
        ----------
        x : numpy.ndarray, shape (n,)
            The expanded point.
        theta : numpy.ndarray, shape (n_theta,)

        Returns
        -------
        y : numpy.ndarray, shape (r,)
            In OSQP's sign convention, over the rows below.
        A : numpy.ndarray, shape (r, n)
            The violated row and the active equality rows (dense).
        l, u : numpy.ndarray, shape (r,)
            Their bounds at ``theta``.
        """
        values = self.check_A @ x
        lower = self.check_l0 + self.check_L_theta @ theta
        upper = self.check_u0 + self.check_U_theta @ theta
        over, under = values - upper, lower - values
        row = int(np.argmax(np.maximum(over, under)))
        sign = 1.0 if over[row] >= under[row] else -1.0
        others = self.equality_rows != self.check_rows[row]
        E = self.equality_A[others]
        b = self.equality_b0[others] + self.equality_B_theta[others] @ theta
        multipliers = np.linalg.lstsq(E.T, self.check_A[row], rcond=None)[0]
        y = np.concatenate([[sign], -sign * multipliers])
        A = np.vstack([self.check_A[row], E])
        return y, A, np.concatenate([[lower[row]], b]), np.concatenate([[upper[row]], b])


class Condenser:
    """Condenses one compiled QP for any schedule; its dense matrices are made once and shared.

    Every schedule's elimination uses the same dense copies of ``A``, ``P``
    and the parameter maps, and solves for ``T``, ``t0`` and ``T_theta``
    together (one factorisation, one solve with every right-hand side):
    a few milliseconds per schedule for problems of a few hundred variables.

    Parameters
    ----------
    qp : CompiledQP
    """

    def __init__(self, qp: CompiledQP) -> None:
        self.qp = qp
        self.A = qp.A.toarray()
        self.P = qp.P.toarray()
        self.Q_theta = qp.Q_theta.toarray()
        self.L_theta = qp.L_theta.toarray()
        self.U_theta = qp.U_theta.toarray()
        inputs = np.zeros(qp.n, dtype=bool)
        for name, block in qp.variables.items():
            if qp.variable_kinds[name] == "input":
                inputs[block.indices] = True
        self.free, self.basic = np.flatnonzero(inputs), np.flatnonzero(~inputs)
        D = np.ones(qp.n) if qp.scaling is None else qp.scaling.variables
        # the factor of each entry of B (basic rows, input columns) to the signals' units
        self.unit_ratio = D[self.basic][:, None] / D[self.free][None, :]

    def _elimination(
        self, rows: IntArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, bool, Literal["inputs", "nullspace"]]:
        """``T``, ``t0``, ``T_theta`` (``x = T w + t0 + T_theta theta``), whether E is deficient.

        When deficient, ``t0 + T_theta theta`` satisfies a maximal independent
        subset of the rows (the others are checked after each solve, see
        :attr:`CondensedQP.check_rows`).
        """
        qp, n = self.qp, self.qp.n
        if rows.size == 0:  # no equality row under this schedule: every variable stays free
            return np.eye(n), np.zeros(n), np.zeros((n, qp.n_theta)), False, "inputs"
        E = self.A[rows]
        # the right-hand sides e(theta) = l0 + L_theta theta, as one block [l0, L_theta]
        e = np.hstack([qp.l0[rows, None], self.L_theta[rows]])
        free, basic = self.free, self.basic
        if basic.size == rows.size and free.size:
            E_B = E[:, basic]
            lu = scipy.linalg.lu_factor(E_B, check_finite=False)
            norm = np.abs(E_B).sum(axis=0).max()
            rcond = scipy.linalg.lapack.dgecon(lu[0], norm, norm="1")[0] if norm > 0 else 0.0
            if rcond >= ELIMINATION_MIN_RCOND:
                k = free.size
                solved = scipy.linalg.lu_solve(lu, np.hstack([E[:, free], e]), check_finite=False)
                T = np.zeros((n, k))
                T[free, np.arange(k)] = 1.0
                T[basic] = -solved[:, :k]
                # cond(T)^2 = cond(T'T), T'T = I + B'B: eigenvalues of a small matrix, no SVD;
                # T in the signals' units, B = D_basic B_hat D_inputs^-1 (see the module docstring)
                B = solved[:, :k] * self.unit_ratio
                eigenvalues = np.linalg.eigvalsh(np.eye(k) + B.T @ B)
                if eigenvalues[-1] <= ELIMINATION_MAX_COND**2 * eigenvalues[0]:
                    offset = np.zeros((n, e.shape[1]))
                    offset[basic] = solved[:, k:]
                    return T, offset[:, 0], offset[:, 1:], False, "inputs"
        # E' [:, pivots] = Q R: the first `rank` pivoted rows of E are independent, and
        # t = Q_r R_r^-T e[pivots[:rank]] solves them with the least norm (t in range(E'))
        Q, R, pivots = scipy.linalg.qr(E.T, pivoting=True, check_finite=False)
        diagonal = np.abs(np.diag(R)) if R.size else np.zeros(0)
        rank = int(np.count_nonzero(diagonal > diagonal.max(initial=0.0) * max(E.shape) * 1e-14))
        offset = Q[:, :rank] @ scipy.linalg.solve_triangular(
            R[:rank, :rank], e[pivots[:rank]], trans="T", check_finite=False
        )
        return Q[:, rank:], offset[:, 0], offset[:, 1:], rank < rows.size, "nullspace"

    @single_blas_thread()
    def condense(self, codes: IntArray) -> CondensedQP:
        """The condensed QP for the encoded schedule ``codes`` (shape ``(horizon,)``).

        BLAS runs on one thread meanwhile (:mod:`hybrid_deepc.threads`).
        """
        qp = self.qp
        active = np.ones(qp.m, dtype=bool)
        active[qp.conditional_rows[~qp.active_conditional(codes)]] = False
        equality_rows = np.flatnonzero(active & qp.equality)
        # rows without a finite bound constrain nothing: left out (a solver would carry them)
        bounded = np.isfinite(qp.l0) | np.isfinite(qp.u0)
        inequality_rows = np.flatnonzero(active & ~qp.equality & bounded)
        T, t0, T_theta, deficient, method = self._elimination(equality_rows)
        P = self.P
        PT = P @ T
        H = T.T @ PT
        H = 0.5 * (H + H.T)
        f0 = PT.T @ t0 + T.T @ qp.q0
        F_theta = PT.T @ T_theta + T.T @ self.Q_theta
        A_in = self.A[inequality_rows]
        G = A_in @ T
        norms = np.linalg.norm(G, axis=1) if G.size else np.zeros(inequality_rows.size)
        fixed = norms <= FIXED_ROW_RTOL * max(norms.max(initial=0.0), 1.0)
        kept = inequality_rows[~fixed]
        A_kept = self.A[kept]
        shift0 = A_kept @ t0
        shift_theta = A_kept @ T_theta

        def bound(constant: FloatArray, theta_map: FloatArray) -> tuple[FloatArray, FloatArray]:
            finite = np.isfinite(constant[kept])
            offset = np.where(finite, constant[kept] - shift0, constant[kept])
            mapping = np.where(finite[:, None], theta_map[kept] - shift_theta, 0.0)
            return offset, mapping

        lo0, Lo_theta = bound(qp.l0, self.L_theta)
        hi0, Hi_theta = bound(qp.u0, self.U_theta)
        check = inequality_rows[fixed]
        if deficient:
            check = np.concatenate([equality_rows, check])
        certifying = equality_rows if check.size else equality_rows[:0]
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
            G=G[~fixed],
            T=T,
            t0=t0,
            check_rows=check,
            check_A=self.A[check],
            check_l0=qp.l0[check],
            check_L_theta=self.L_theta[check],
            check_u0=qp.u0[check],
            check_U_theta=self.U_theta[check],
            equality_rows=certifying,
            equality_A=self.A[certifying],
            equality_b0=qp.l0[certifying],
            equality_B_theta=self.L_theta[certifying],
            method=method,
            vector_map=vector_map,
        )


def condense(qp: CompiledQP, codes: IntArray) -> CondensedQP:
    """Condense the compiled QP for the encoded schedule ``codes`` (shape ``(horizon,)``).

    For many schedules of one problem, :class:`Condenser` shares the work.
    """
    return Condenser(qp).condense(codes)
