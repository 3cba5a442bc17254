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

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numpy.typing import NDArray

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
    basis : PredictorBasis or None
        What a predictor update condenses this schedule again from
        (:meth:`Condenser.recondense`), made at the first update from
        ``basis_source`` (what the condensation left for it; so that
        :meth:`Condenser.condense` costs no more for it); ``None`` with no
        source either where an update condenses from scratch.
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
    basis: PredictorBasis | None = None
    basis_source: _BasisSource | None = field(default=None, repr=False)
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


@dataclass(frozen=True)
class PredictorBasis:
    """A schedule's condensation kept for predictor updates, in the low-rank form they take.

    A predictor update (:meth:`CompiledQP.with_predictor
    <hybrid_deepc.compile.CompiledQP.with_predictor>`) changes only the data
    blocks' rows ``D`` of the equalities: their values in ``A`` and their
    right-hand sides. When the inputs are kept, the elimination through the
    new ``E_B`` is this one plus a rank-``r`` correction (``r = |D|``): with
    ``Z`` the columns of ``E_B^-1`` at the rows ``D`` (zero on the inputs),
    ``a = A_new[D]`` and ``C = a Z`` (``r x r``), all of
    ``Y = [T, t0, T_theta]`` becomes

        Y_new = Y + Z W,   W = C^-1 ([0, e_new[D]] - a Y),

    since ``a Y_new`` meets the new rows' right-hand sides and ``E Z`` is
    zero on every other equality row (Woodbury's identity for
    ``E_B + S (a_B - a_B,old)``, ``S`` selecting ``D``). ``H``, ``f``, ``G``
    and the bound shifts are quadratic or linear in ``Y``, so they change by
    products of ``W`` with the ``r``-column pieces below (made once per
    schedule): ``r x r``, ``k x r`` and ``r x n_theta`` products instead of a
    factorisation of ``E_B`` and products with ``n`` rows (``H`` itself is
    made as ``T' P T`` of the new ``T``, which keeps it positive
    semi-definite to rounding). Every update
    starts from this basis (the first condensation), so none accumulates
    the rounding of the one before.

    Attributes
    ----------
    rows : numpy.ndarray of int, shape (r,)
        ``D``, rows of ``A``.
    columns : numpy.ndarray of int
        The columns those rows may have non-zeros in (their fixed pattern).
    Z : numpy.ndarray, shape (n, r)
    Y : numpy.ndarray, shape (len(columns), k + 1 + n_theta)
        ``[T, t0, T_theta]`` at ``columns``.
    T, t0, T_theta, f0, F_theta
        This condensation's (:class:`CondensedQP`, module docstring).
    G, shift0, shift_theta
        ``A_in T``, ``A_in t0``, ``A_in T_theta`` of every bounded active
        inequality row ``A_in`` (fixed ones included).
    TPZ, ZPZ : numpy.ndarray, shapes (k, r), (r, r)
        ``T' P Z`` and ``Z' P Z``.
    g, g_theta : numpy.ndarray, shapes (r,), (r, n_theta)
        ``Z' (P t0 + q0)`` and ``Z' (P T_theta + Q_theta)``.
    AZ : numpy.ndarray, shape (len(A_in), r)
        ``A_in Z``.
    fixed : numpy.ndarray of bool, shape (len(A_in),)
        Which of those rows are fixed (checked rows) here.
    U, U_base : numpy.ndarray or None
        When the fixed rows stay the same, the compact map of the vectors
        (:class:`~hybrid_deepc.compile.sparse.VectorMap`) keeps its rows and
        changes by ``U W_theta`` and its constant parts by ``U_base w_t``,
        plus the quadratic terms of ``f`` at ``f_rows`` (its rows in the
        map); ``None`` where a row the map leaves out as zero would change.
    f_rows : numpy.ndarray of int, shape (k,)
    """

    rows: IntArray
    columns: IntArray
    Z: FloatArray
    Y: FloatArray
    T: FloatArray
    t0: FloatArray
    T_theta: FloatArray
    f0: FloatArray
    F_theta: FloatArray
    G: FloatArray
    shift0: FloatArray
    shift_theta: FloatArray
    TPZ: FloatArray
    ZPZ: FloatArray
    g: FloatArray
    g_theta: FloatArray
    AZ: FloatArray
    fixed: NDArray[np.bool_]
    matrix: FloatArray | sp.csr_matrix
    vector_base: FloatArray
    U: FloatArray | None
    U_base: FloatArray | None
    f_rows: IntArray


@dataclass(frozen=True)
class _Elimination:
    """``x = T w + t0 + T_theta theta`` of one schedule; with the inputs kept, ``E_B``'s LU.

    The LU gives a :class:`PredictorBasis` its ``Z`` when one is made.
    """

    T: FloatArray
    t0: FloatArray
    T_theta: FloatArray
    deficient: bool
    method: Literal["inputs", "nullspace"]
    lu: tuple[FloatArray, IntArray] | None = None


@dataclass(frozen=True)
class _BasisSource:
    """What a condensation that keeps the inputs leaves for its :class:`PredictorBasis`."""

    equality_rows: IntArray
    elimination: _Elimination
    products: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
    A_in: FloatArray
    index: IntArray


class Condenser:
    """Condenses one compiled QP for any schedule; its dense matrices are made once and shared.

    Every schedule's elimination uses the same dense copies of ``A``, ``P``
    and the parameter maps, and solves for ``T``, ``t0`` and ``T_theta``
    together (one factorisation, one solve with every right-hand side):
    a few milliseconds per schedule for problems of a few hundred variables.
    After a predictor update, :meth:`recondense` condenses a schedule again
    from its :class:`PredictorBasis`.

    Parameters
    ----------
    qp : CompiledQP
    """

    def __init__(self, qp: CompiledQP) -> None:
        self.qp = qp
        self.A = qp.A.toarray()
        self.P = qp.P.toarray()
        self.P_sparse = sp.csr_matrix(qp.P)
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
        spans = [np.arange(rows.rows.start, rows.rows.stop) for rows in qp.data_rows.values()]
        self.data_rows = np.concatenate(spans) if spans else np.zeros(0, dtype=np.int64)
        # the columns of their fixed pattern (explicit zeros included)
        self.data_columns = np.unique(sp.csr_matrix(qp.A)[self.data_rows].indices)

    def _elimination(self, rows: IntArray) -> _Elimination:
        """``T``, ``t0``, ``T_theta`` (``x = T w + t0 + T_theta theta``), whether E is deficient.

        When deficient, ``t0 + T_theta theta`` satisfies a maximal independent
        subset of the rows (the others are checked after each solve, see
        :attr:`CondensedQP.check_rows`). With the inputs kept, the LU of
        ``E_B`` too (for a :class:`PredictorBasis`).
        """
        qp, n = self.qp, self.qp.n
        if rows.size == 0:  # no equality row under this schedule: every variable stays free
            return _Elimination(np.eye(n), np.zeros(n), np.zeros((n, qp.n_theta)), False, "inputs")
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
                if self._well_conditioned(T):
                    offset = np.zeros((n, e.shape[1]))
                    offset[basic] = solved[:, k:]
                    return _Elimination(T, offset[:, 0], offset[:, 1:], False, "inputs", lu)
        # E' [:, pivots] = Q R: the first `rank` pivoted rows of E are independent, and
        # t = Q_r R_r^-T e[pivots[:rank]] solves them with the least norm (t in range(E'))
        Q, R, pivots = scipy.linalg.qr(E.T, pivoting=True, check_finite=False)
        diagonal = np.abs(np.diag(R)) if R.size else np.zeros(0)
        rank = int(np.count_nonzero(diagonal > diagonal.max(initial=0.0) * max(E.shape) * 1e-14))
        offset = Q[:, :rank] @ scipy.linalg.solve_triangular(
            R[:rank, :rank], e[pivots[:rank]], trans="T", check_finite=False
        )
        return _Elimination(Q[:, rank:], offset[:, 0], offset[:, 1:], rank < rows.size, "nullspace")

    def _well_conditioned(self, T: FloatArray) -> NDArray[np.bool_]:
        """Whether the input elimination's ``T`` has ``cond(T) <= ELIMINATION_MAX_COND``.

        ``cond(T)^2 = cond(T'T)``, ``T'T = I + B'B``: eigenvalues of a small
        matrix, no SVD; ``T`` in the signals' units, ``B = D_basic B_hat
        D_inputs^-1`` (see the module docstring). ``T`` of shape ``(n, k)``
        or a stack ``(s, n, k)``: a bool or one per matrix of the stack.
        """
        B = T[..., self.basic, :] * self.unit_ratio
        with np.errstate(over="ignore", invalid="ignore"):
            gram = np.eye(B.shape[-1]) + B.swapaxes(-1, -2) @ B
        # entries beyond 1e154: as ill-conditioned as can be
        finite = np.asarray(np.isfinite(gram).all(axis=(-2, -1)))
        eigenvalues = np.linalg.eigvalsh(np.where(finite[..., None, None], gram, 1.0))
        return finite & (eigenvalues[..., -1] <= ELIMINATION_MAX_COND**2 * eigenvalues[..., 0])

    def _rows(self, codes: IntArray) -> tuple[IntArray, IntArray]:
        """The active equality rows and bounded active inequality rows under ``codes``."""
        qp = self.qp
        active = np.ones(qp.m, dtype=bool)
        active[qp.conditional_rows[~qp.active_conditional(codes)]] = False
        # rows without a finite bound constrain nothing: left out (a solver would carry them)
        bounded = np.isfinite(qp.l0) | np.isfinite(qp.u0)
        return np.flatnonzero(active & qp.equality), np.flatnonzero(active & ~qp.equality & bounded)

    @single_blas_thread()
    def condense(self, codes: IntArray) -> CondensedQP:
        """The condensed QP for the encoded schedule ``codes`` (shape ``(horizon,)``).

        BLAS runs on one thread meanwhile (:mod:`hybrid_deepc.threads`).
        """
        qp = self.qp
        equality_rows, inequality_rows = self._rows(codes)
        elimination = self._elimination(equality_rows)
        T, t0, T_theta = elimination.T, elimination.t0, elimination.T_theta
        PT = self.P @ T
        H = T.T @ PT
        H = 0.5 * (H + H.T)
        f0 = PT.T @ t0 + T.T @ qp.q0
        F_theta = PT.T @ T_theta + T.T @ self.Q_theta
        A_in = self.A[inequality_rows]
        G = A_in @ T
        shift0, shift_theta = A_in @ t0, A_in @ T_theta
        products = (H, f0, F_theta, G, shift0, shift_theta)
        condensed, index = self._assemble(equality_rows, inequality_rows, elimination, products)
        if elimination.lu is not None and not elimination.deficient:
            condensed.basis_source = _BasisSource(equality_rows, elimination, products, A_in, index)
        return condensed

    def _basis(self, condensed: CondensedQP, source: _BasisSource) -> PredictorBasis:
        """The :class:`PredictorBasis` of a condensation that keeps the inputs.

        Made by the condenser of this QP or of one that differs from it only
        in the data rows (what it reads, ``P``, ``q0``, ``Q_theta`` and where
        the data rows are, is the same).
        """
        qp = self.qp
        elimination, A_in, index = source.elimination, source.A_in, source.index
        equality_rows = source.equality_rows
        T, t0, T_theta = elimination.T, elimination.t0, elimination.T_theta
        assert elimination.lu is not None
        _, f0, F_theta, G, shift0, shift_theta = source.products
        # Z: the columns of E_B^-1 at the data rows among the equalities (zero on the inputs)
        data = np.flatnonzero(np.isin(equality_rows, self.data_rows))
        S = np.zeros((equality_rows.size, data.size))
        S[data, np.arange(data.size)] = 1.0
        Z = np.zeros((qp.n, data.size))
        Z[self.basic] = scipy.linalg.lu_solve(elimination.lu, S, check_finite=False)
        PZ = self.P @ Z
        TPZ, AZ, columns = T.T @ PZ, A_in @ Z, self.data_columns
        norms = np.linalg.norm(G, axis=1) if G.size else np.zeros(A_in.shape[0])
        fixed = norms <= FIXED_ROW_RTOL * max(norms.max(initial=0.0), 1.0)
        # the head rows [f; lo; hi] of the map change by [TPZ; -AZ; -AZ] (finite bounds only)
        vector_map, k, r = condensed.vector_map, condensed.n, condensed.G.shape[0]
        lo, hi = vector_map.base[k : k + r], vector_map.base[k + r :]
        AZ_kept = AZ[~fixed]
        U_head = np.vstack(
            [TPZ, -AZ_kept * np.isfinite(lo)[:, None], -AZ_kept * np.isfinite(hi)[:, None]]
        )
        own = np.bincount(index, minlength=vector_map.matrix.shape[0]) == 1
        shared = ~own[index]  # head rows mapped to the zero row the map keeps for them
        compact = not (shared[:k].any() or U_head[shared].any())
        U = U_base = None
        if compact and isinstance(vector_map.matrix, np.ndarray):
            U = np.zeros((vector_map.matrix.shape[0], Z.shape[1]))
            U[index[~shared]] = U_head[~shared]
            U[vector_map.matrix.shape[0] - T.shape[0] :] = Z
            U_base = U_head
        return PredictorBasis(
            rows=equality_rows[np.isin(equality_rows, self.data_rows)],
            columns=columns,
            Z=Z,
            Y=np.hstack([T[columns], t0[columns, None], T_theta[columns]]),
            T=T,
            t0=t0,
            T_theta=T_theta,
            f0=f0,
            F_theta=F_theta,
            G=G,
            shift0=shift0,
            shift_theta=shift_theta,
            TPZ=TPZ,
            ZPZ=Z.T @ PZ,
            g=PZ.T @ t0 + Z.T @ qp.q0,
            g_theta=PZ.T @ T_theta + Z.T @ self.Q_theta,
            AZ=AZ,
            fixed=fixed,
            matrix=vector_map.matrix,
            vector_base=vector_map.base,
            U=U,
            U_base=U_base,
            f_rows=index[:k],
        )

    @single_blas_thread()
    def recondense(self, condensed: CondensedQP, codes: IntArray) -> CondensedQP:
        """The schedule ``codes`` condensed again after a predictor update, from its basis.

        This condenser's QP must differ from the one ``condensed`` was made
        from only in its data blocks' rows (:meth:`CompiledQP.with_predictor
        <hybrid_deepc.compile.CompiledQP.with_predictor>`). With a
        :class:`PredictorBasis` the update is its rank-``r`` correction;
        the schedule is condensed from scratch (:meth:`condense`) instead
        when there is none, when the correction overflows, or when the new
        elimination would not keep the inputs: ``C`` with a reciprocal
        condition (1-norm) below :data:`ELIMINATION_MIN_RCOND` or a new ``T``
        conditioned worse than :data:`ELIMINATION_MAX_COND`. The result is
        the elimination through the new equalities, as :meth:`condense`
        would make it, to rounding; ``H`` is ``T' P T`` of the new ``T``, as
        there (positive semi-definite with ``P``). :meth:`recondense_all`
        with one schedule.
        """
        return self.recondense_all([(condensed, codes)])[0]

    @single_blas_thread()
    def recondense_all(
        self, schedules: Sequence[tuple[CondensedQP, IntArray]]
    ) -> list[CondensedQP]:
        """:meth:`recondense` of each ``(condensed, codes)``, the corrections made together.

        Schedules whose bases have the same data rows, pattern columns and
        shapes (those of one problem, usually all) are corrected as one
        stack: each product, factorisation and eigenvalue problem of the
        correction is one batched call over the stack instead of one small
        call per schedule. Each result is the one :meth:`recondense` gives
        (the same operations on each schedule's arrays).
        """
        results: list[CondensedQP | None] = [None] * len(schedules)
        groups: dict[tuple[object, ...], list[int]] = {}
        for i, (condensed, codes) in enumerate(schedules):
            basis = condensed.basis
            if basis is None and condensed.basis_source is not None:
                basis = condensed.basis = self._basis(condensed, condensed.basis_source)
                condensed.basis_source = None
            if basis is None:
                results[i] = self.condense(codes)
                continue
            key = (
                basis.rows.tobytes(),
                basis.columns.tobytes(),
                basis.Z.shape,
                basis.G.shape,
                None if basis.U is None or basis.U_base is None else basis.U.shape,
                basis.vector_base.shape,
            )
            groups.setdefault(key, []).append(i)
        for members in groups.values():
            corrected = self._corrected([schedules[i] for i in members])
            for i, result in zip(members, corrected, strict=True):
                results[i] = result
        return [result for result in results if result is not None]

    def _corrected(self, schedules: list[tuple[CondensedQP, IntArray]]) -> list[CondensedQP]:
        """The rank-``r`` corrections of schedules whose bases share rows, columns and shapes."""
        bases: list[PredictorBasis] = []
        for condensed, _ in schedules:
            assert condensed.basis is not None
            bases.append(condensed.basis)
        first = bases[0]
        qp, rows, columns, k = self.qp, first.rows, first.columns, schedules[0][0].n

        def stack(name: str) -> FloatArray:
            return np.stack([getattr(basis, name) for basis in bases])

        a = self.A[np.ix_(rows, columns)]
        target = np.hstack([np.zeros((rows.size, k)), qp.l0[rows, None], self.L_theta[rows]])
        Z = stack("Z")
        C = a @ Z[:, columns]
        usable = _reciprocal_conditions(C) >= ELIMINATION_MIN_RCOND
        W = np.zeros((len(bases), rows.size, target.shape[1]))
        with np.errstate(over="ignore", invalid="ignore"):
            residuals = np.stack([target - a @ basis.Y for basis in bases])
            W[usable] = np.linalg.solve(C[usable], residuals[usable])
        usable &= np.isfinite(W).all(axis=(1, 2))
        W[~usable] = 0.0  # condensed from scratch below; zero keeps the products finite
        W_T, w_t, W_theta = W[:, :, :k], W[:, :, k], W[:, :, k + 1 :]
        W_T_t = W_T.transpose(0, 2, 1)
        T = stack("T") + Z @ W_T
        usable &= self._well_conditioned(T)
        # H as condense() makes it (T' P T symmetrised: PSD as P, to rounding), not low-rank
        n = T.shape[1]  # P T of the whole stack as one product
        PT = (self.P_sparse @ T.transpose(1, 0, 2).reshape(n, -1)).reshape(n, len(bases), k)
        H = T.transpose(0, 2, 1) @ PT.transpose(1, 0, 2)
        H = 0.5 * (H + H.transpose(0, 2, 1))
        AZ = stack("AZ")
        G = stack("G") + AZ @ W_T
        t0 = stack("t0") + (Z @ w_t[:, :, None])[:, :, 0]
        ZPZ = stack("ZPZ")
        f_quadratic = (W_T_t @ (stack("g") + (ZPZ @ w_t[:, :, None])[:, :, 0])[:, :, None])[:, :, 0]
        F_quadratic = W_T_t @ (stack("g_theta") + ZPZ @ W_theta)
        norms = np.linalg.norm(G, axis=2)
        fixed = norms <= FIXED_ROW_RTOL * np.maximum(norms.max(axis=1, initial=0.0), 1.0)[:, None]
        compact = first.U is not None and first.U_base is not None
        if compact:  # the compact maps change in place of their rows (PredictorBasis)
            matrices = stack("U") @ W_theta  # plus each map's matrix below
            bases_vectors = (stack("U_base") @ w_t[:, :, None])[:, :, 0] + stack("vector_base")
        results = []
        for i, ((condensed, codes), basis) in enumerate(zip(schedules, bases, strict=True)):
            if not usable[i]:
                results.append(self.condense(codes))
            elif compact and np.array_equal(fixed[i], basis.fixed):
                matrix, base = matrices[i], bases_vectors[i]
                matrix += basis.matrix
                matrix[basis.f_rows] += F_quadratic[i]
                base[:k] += f_quadratic[i]
                vector_map = replace(condensed.vector_map, matrix=matrix, base=base)
                results.append(
                    replace(
                        condensed,
                        H=H[i],
                        G=G[i][~fixed[i]],
                        T=T[i],
                        t0=t0[i],
                        equality_A=self.A[condensed.equality_rows],
                        vector_map=vector_map,
                    )
                )
            else:
                f0 = basis.f0 + basis.TPZ @ w_t[i] + f_quadratic[i]
                F_theta = basis.F_theta + basis.TPZ @ W_theta[i] + F_quadratic[i]
                elimination = _Elimination(
                    T[i], t0[i], basis.T_theta + basis.Z @ W_theta[i], False, "inputs"
                )
                products = (
                    H[i],
                    f0,
                    F_theta,
                    G[i],
                    basis.shift0 + basis.AZ @ w_t[i],
                    basis.shift_theta + basis.AZ @ W_theta[i],
                )
                recondensed, _ = self._assemble(*self._rows(codes), elimination, products)
                recondensed.basis = basis
                results.append(recondensed)
        return results

    def _assemble(
        self,
        equality_rows: IntArray,
        inequality_rows: IntArray,
        elimination: _Elimination,
        products: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    ) -> tuple[CondensedQP, IntArray]:
        """The condensed QP from the elimination and ``H, f0, F_theta, G, shift0, shift_theta``.

        ``G`` and the shifts (``A_in t0``, ``A_in T_theta``) are over every
        bounded active inequality row; those that do not depend on ``w``
        become checked rows here. Also returns where each row of
        ``[f; lo; hi]`` went in the compact map (:func:`compact_map`).
        """
        qp = self.qp
        T, t0, T_theta = elimination.T, elimination.t0, elimination.T_theta
        H, f0, F_theta, G, shift0_all, shift_theta_all = products
        norms = np.linalg.norm(G, axis=1) if G.size else np.zeros(inequality_rows.size)
        fixed = norms <= FIXED_ROW_RTOL * max(norms.max(initial=0.0), 1.0)
        kept = inequality_rows[~fixed]
        shift0, shift_theta = shift0_all[~fixed], shift_theta_all[~fixed]

        def bound(constant: FloatArray, theta_map: FloatArray) -> tuple[FloatArray, FloatArray]:
            finite = np.isfinite(constant[kept])
            offset = np.where(finite, constant[kept] - shift0, constant[kept])
            mapping = np.where(finite[:, None], theta_map[kept] - shift_theta, 0.0)
            return offset, mapping

        lo0, Lo_theta = bound(qp.l0, self.L_theta)
        hi0, Hi_theta = bound(qp.u0, self.U_theta)
        check = inequality_rows[fixed]
        if elimination.deficient:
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
        condensed = CondensedQP(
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
            method=elimination.method,
            vector_map=vector_map,
        )
        return condensed, index


def _reciprocal_conditions(C: FloatArray) -> FloatArray:
    """The reciprocal 1-norm condition numbers of the square matrices of the stack ``C``.

    ``1 / (|C|_1 |C^-1|_1)`` per matrix, shape ``(s,)``; zero for a singular
    one (no inverse) and for a zero matrix, NaN where the inverse overflows.
    """
    norms = np.abs(C).sum(axis=-2).max(axis=-1, initial=0.0)
    try:
        inverses = np.linalg.inv(C)
    except np.linalg.LinAlgError:  # one of them singular: each on its own
        if C.shape[0] == 1:
            return np.zeros(1)
        return np.concatenate([_reciprocal_conditions(matrix[None]) for matrix in C])
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        inverse_norms = np.abs(inverses).sum(axis=-2).max(axis=-1, initial=0.0)
        return np.where(norms > 0, 1.0 / (norms * inverse_norms), 0.0)


def condense(qp: CompiledQP, codes: IntArray) -> CondensedQP:
    """Condense the compiled QP for the encoded schedule ``codes`` (shape ``(horizon,)``).

    For many schedules of one problem, :class:`Condenser` shares the work.
    """
    return Condenser(qp).condense(codes)
