"""Residuals of a returned point on ``min 1/2 x'Px + q'x  s.t.  l <= Ax <= u``.

One measure, used by the backends whose solver cannot certify its answer at
the accuracy a caller expects (:attr:`QPBackend.certifies
<hybrid_deepc.backends.QPBackend>`) and by the benchmark's scoring
(``solvers_bench.metrics``), after qpbenchmark: a solve succeeds when the
solver says solved *and* the residuals of the returned point are below a
tolerance tier.

* primal residual: the largest violation of a row, ``v_i = max(l_i - a_i x,
  a_i x - u_i, 0)``, relative to that row's own data, ``v_i / (1 + s_i)`` with
  ``s_i = max(|a_i x|, |finite bounds of row i|)`` (absolute for rows of
  small data; never relative to the largest value of another row, which
  let SCS break rows of unit data by 1e-5 to 1e-3 where other rows held 1e3);
* multipliers are *recovered* from ``x`` (solvers report duals in their own
  layouts, or not at all): the rows near-active at ``x`` (equalities, and
  inequalities within :data:`NEAR_ACTIVE` ``(1 + s_i)`` of a bound) get the
  multipliers ``y_S`` of least squares on ``Px + q + A_S' y_S = 0``, weighted
  by the inverse curvature (below), with the sign of their bound (a row whose
  multiplier comes out with the wrong sign is dropped and the rest refitted);
  ``r = Px + q + A_S' y_S`` is the stationarity residual;
* dual residual ``||r||_inf`` relative to ``max(1, ||Px||_inf, ||q||_inf,
  ||A_S' y_S||_inf)``;
* duality gap of that dual point: ``sum_i |y_i| |a_i x - b_i|`` over the
  near-active rows (``b_i`` the bound it is near; equalities included, so a
  broken equality is priced by its multiplier: OSQP, polishing failed, primal
  residual 2.4e-7 and objective 3.2e-3 below the optimum, its gap term 1e-3),
  relative to ``max(1, |x'Px|, |q'x|)``;
* objective bound and null-space stationarity, from the curvature of ``P``.

A solver's own multipliers ``y`` (OSQP's convention, ``Px + q + A'y = 0``,
positive at an upper bound) can be given instead of recovering them: a
certificate that does not depend on guessing the active rows (recovery counts
a row within :data:`NEAR_ACTIVE` of its bound as active, and its multiplier
of the wrong sign at an exact point can fail the check). Entries that push
from a bound the row does not have are set to zero (the rest stays
sign-correct, so the bound below holds), and the gap is
``sum_i |y_i| |a_i x - b_i|`` with ``b_i`` the bound the sign of ``y_i`` names.

The objective bound is sound on a convex QP. With sign-correct multipliers,
for the optimum ``x*`` and ``d = x* - x``:
``f(x) - f* <= -r'd - 1/2 d'Pd + gap``. Split ``r = r_R + r_N`` along the
eigenvectors of ``P`` (:class:`Curvature`, per connected block of ``P``;
eigenvalues below :data:`NULL_RTOL` times the largest are its null space).
The range part is bounded for every ``d``,
``-r_R'd - 1/2 d'Pd <= 1/2 r_R' P^+ r_R``, so
:attr:`Residuals.objective` is ``(1/2 r_R' P^+ r_R + gap) / max(1, |f(x)|)``,
with no distance to the optimum in it. ``f`` there is the objective the caller
reads, which may differ from ``1/2 x'Px + q'x`` by a constant and a unit
(:class:`ObjectiveFrame`): a condensed QP drops the value at its particular
solution and the cost's parameter-only constant. DAQP's condensed point 1.6e-6
above the optimum had a bound of 1.6e-6: 3.3e-7 relative to the condensed QP's
own ``|1/2 w'Hw + f'w|`` (4.86), it passed; relative to the objective the
controller reports (0.756) it is 2.1e-6 and fails. The null part is not: along a direction
without curvature ``f`` is linear and the optimum can be arbitrarily far (a
data-block output without a cost driven by a predictor with a singular value
of 2e-5 put it at ``|u| ~ 1e4`` while a solver stopped near the origin with
``|r|`` of 1e-7: objective off by 3.6e-5 relative, the residuals of the old
measure, which priced ``r`` by ``||x||_1``, within 1e-6). Only a null-space
component that vanishes certifies: :attr:`Residuals.null_space` is
``||r_N||_inf / max(1, ||q||_inf, ||A_S' y_S||_inf)`` (``r_N`` does not depend
on ``x``: ``Px`` has none, so it measures how well the active set and its
multipliers balance ``q`` where ``P`` does not curve), and
:meth:`Residuals.within` requires it below ``Tier.null_space`` (1e-9: a
rounding-level residual of the data). The weights of the least squares are
those of the bound (``1 / lambda_i`` along eigenvalue ``lambda_i``, the null
directions at ``1 / (NULL_RTOL lambda_max)``), so the multipliers are the ones
that make the bound and the null-space residual smallest.

The default :class:`Tier` is qpbenchmark's *mid accuracy* (1e-6) made
relative, as OSQP's stopping test is, and 1e-9 in the null space of ``P``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.csgraph

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.numerics import all_finite

#: Inequality rows this close to a bound (relative to ``1 + s_i``) may carry a multiplier.
NEAR_ACTIVE = 1e-4
#: Eigenvalues of ``P`` at most this times its largest are its null space.
NULL_RTOL = 1e-10
#: ``P`` counts as singular (:attr:`Curvature.singular`) below this ratio of its
#: smallest to its largest eigenvalue.
SINGULAR_RTOL = 1e-10
#: Up to this many variables :meth:`Curvature.singular_of` takes the eigenvalues of
#: the whole ``P`` at once (well under a millisecond), whatever its sparsity.
DENSE_EIGENVALUES_MAX = 100
#: Singular values of ``Z' A_S'`` (the active rows seen in the null space of ``P``)
#: above this times the largest (and 1) cancel the null-space residual exactly.
CANCEL_RTOL = 1e-12
#: Refits of the multipliers after dropping the rows whose sign is wrong.
SIGN_REFITS = 3


@dataclass(frozen=True)
class Tier:
    """Tolerances of an accepted solution (see the module docstring)."""

    name: str = "mid accuracy, relative"
    primal: float = 1e-6
    dual: float = 1e-6
    gap: float = 1e-6
    null_space: float = 1e-9


@dataclass(frozen=True)
class ObjectiveFrame:
    """The caller's objective of a point: ``(1/2 x'Px + q'x + offset()) / unit``.

    Attributes
    ----------
    unit : float
        The cost scaling ``c`` of a scaled QP (1 without one).
    offset : callable, () -> float
        The constant the QP leaves out (in its units): the cost's
        parameter-only part, and in a condensed QP the cost at its
        particular solution; called only when it matters (:func:`residuals`).
    """

    unit: float
    offset: Callable[[], float]


@dataclass(frozen=True)
class Residuals:
    """Relative residuals of one point (see the module docstring).

    Attributes
    ----------
    primal, dual, gap : float
    objective : float
        Bound on ``(f(x) - f*) / max(1, |f(x)|)`` from the part of the
        stationarity residual that ``P`` curves, and the gap.
    null_space : float
        The stationarity residual in the null space of ``P``, relative.
    value : float
        The point's ``1/2 x'Px + q'x`` (NaN where not computed); not a residual.
    """

    primal: float
    dual: float
    gap: float
    objective: float = 0.0
    null_space: float = 0.0
    value: float = math.nan

    def within(self, tier: Tier) -> bool:
        """Whether every residual is within the tier (``objective`` against ``dual``)."""
        return (
            self.primal <= tier.primal
            and self.dual <= tier.dual
            and self.gap <= tier.gap
            and self.objective <= tier.dual
            and self.null_space <= tier.null_space
        )

    def as_dict(self) -> dict[str, float]:
        """The residuals by name (for ``QPSolution.info``)."""
        return {
            "primal": self.primal,
            "dual": self.dual,
            "gap": self.gap,
            "objective": self.objective,
            "null_space": self.null_space,
        }


@dataclass(frozen=True)
class Curvature:
    """``P = Q diag(eigenvalues) Q'``, from one eigendecomposition per connected block of ``P``.

    Attributes
    ----------
    basis : scipy.sparse.csc_matrix, shape (n, n)
        ``Q``: orthonormal eigenvectors (block diagonal up to a permutation).
    eigenvalues : numpy.ndarray, shape (n,)
        Zero where at most :data:`NULL_RTOL` times the largest (the null space).
    null : numpy.ndarray of bool, shape (n,)
        Which eigenvectors span the null space.
    weights : numpy.ndarray, shape (n,)
        ``1 / sqrt(lambda_i)`` of the least squares, ``1 / sqrt(NULL_RTOL
        lambda_max)`` (or 1 for ``P = 0``) in the null space.
    transposed : scipy.sparse.csr_matrix, shape (n, n), or None
        ``Q'``, kept for the products of every check (``basis.T`` made anew
        costs more than the product); ``None`` where ``Q`` is the identity
        (``P`` diagonal: :meth:`along` is then the vector itself).
    curved, flat : numpy.ndarray of int
        The eigenvectors outside and inside the null space.
    inverse : numpy.ndarray, shape (len(curved),)
        ``1 / lambda_i`` of the curved eigenvectors.
    """

    basis: sp.csc_matrix
    eigenvalues: FloatArray
    null: np.ndarray
    weights: FloatArray
    transposed: sp.csr_matrix | None
    curved: np.ndarray
    flat: np.ndarray
    inverse: FloatArray

    def along(self, vectors: FloatArray) -> FloatArray:
        """``Q' vectors``: the coordinates along the eigenvectors, shape (n,) or (n, k)."""
        return vectors if self.transposed is None else self.transposed @ vectors

    @property
    def singular(self) -> bool:
        """Whether ``P`` is singular or nearly so: costless directions.

        Singular means a smallest eigenvalue at most :data:`SINGULAR_RTOL` times the largest.
        """
        if self.eigenvalues.size == 0:
            return False
        return bool(self.eigenvalues.min() <= SINGULAR_RTOL * self.eigenvalues.max())

    @staticmethod
    def singular_of(P: sp.spmatrix | sp.sparray | FloatArray) -> bool:
        """:attr:`singular` of ``Curvature.of(P)`` from the eigenvalues alone (no eigenvectors).

        A small or mostly filled ``P`` (a condensed QP's ``H``) is one dense
        eigenvalue problem: its eigenvalues are those of its blocks, and one
        LAPACK call on a few dozen variables costs less than finding the blocks.
        A dense array is taken as it is (no sparse conversion).
        """
        if isinstance(P, np.ndarray):
            n, filled = P.shape[0], np.count_nonzero(P)
        else:
            matrix = sp.csr_matrix(P)
            n, filled = matrix.shape[0], matrix.nnz
        if n > 1 and (n <= DENSE_EIGENVALUES_MAX or 2 * filled >= n * n):
            dense = P if isinstance(P, np.ndarray) else matrix.toarray()
            eigenvalues = scipy.linalg.eigvalsh(dense, check_finite=False)
        else:
            matrix = sp.csr_matrix(P)
            eigenvalues = np.empty(n)
            for indices in _blocks(matrix):
                if indices.size == 1:
                    eigenvalues[indices] = matrix[indices[0], indices[0]]
                else:
                    block = matrix[indices][:, indices].toarray()
                    eigenvalues[indices] = scipy.linalg.eigvalsh(block)
        largest = float(eigenvalues.max(initial=0.0))
        eigenvalues = np.where(eigenvalues <= NULL_RTOL * largest, 0.0, eigenvalues)
        return bool(eigenvalues.size) and bool(eigenvalues.min() <= SINGULAR_RTOL * largest)

    @classmethod
    def of(cls, P: sp.spmatrix | sp.sparray | FloatArray) -> Curvature:
        """The curvature of the symmetric positive semi-definite ``P``, shape (n, n)."""
        matrix = sp.csr_matrix(P)
        n = matrix.shape[0]
        rows: list[np.ndarray] = [np.zeros(0, dtype=int)]
        columns: list[np.ndarray] = [np.zeros(0, dtype=int)]
        values: list[np.ndarray] = [np.zeros(0)]
        eigenvalues = np.empty(n)
        for indices in _blocks(matrix):
            if indices.size == 1:
                eigenvalues[indices] = matrix[indices[0], indices[0]]
                rows.append(indices)
                columns.append(indices)
                values.append(np.ones(1))
                continue
            lam, vectors = scipy.linalg.eigh(matrix[indices][:, indices].toarray())
            eigenvalues[indices] = lam
            rows.append(np.repeat(indices, indices.size))
            columns.append(np.tile(indices, indices.size))
            values.append(vectors.ravel())
        largest = float(eigenvalues.max(initial=0.0))
        null = eigenvalues <= NULL_RTOL * largest
        floor = NULL_RTOL * largest if largest > 0 else 1.0
        basis = sp.csc_matrix(
            (np.concatenate(values), (np.concatenate(rows), np.concatenate(columns))), (n, n)
        )
        eigenvalues = np.where(null, 0.0, eigenvalues)
        curved = np.flatnonzero(~null)
        return cls(
            basis,
            eigenvalues,
            null,
            1.0 / np.sqrt(np.where(null, floor, eigenvalues)),
            None if _identity(basis) else sp.csr_matrix(basis.T),
            curved,
            np.flatnonzero(null),
            1.0 / eigenvalues[curved],
        )


def _identity(matrix: sp.csc_matrix) -> bool:
    """Whether the square CSC ``matrix`` is the identity (no stored entry off its diagonal)."""
    n = matrix.shape[0]
    return (
        matrix.nnz == n
        and np.array_equal(matrix.indptr, np.arange(n + 1))
        and np.array_equal(matrix.indices, np.arange(n))
        and bool((matrix.data == 1.0).all())
    )


def _blocks(matrix: sp.csr_matrix) -> Iterator[np.ndarray]:
    """The variables of each connected block of ``matrix``'s sparsity pattern."""
    count, labels = scipy.sparse.csgraph.connected_components(matrix, directed=False)
    order = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[order], np.arange(count + 1))
    for label in range(count):
        yield order[starts[label] : starts[label + 1]]


def residuals(
    P: sp.spmatrix | FloatArray,
    q: FloatArray,
    A: sp.spmatrix | FloatArray,
    l: FloatArray,
    u: FloatArray,
    x: FloatArray,
    curvature: Curvature | None = None,
    y: FloatArray | None = None,
    frame: ObjectiveFrame | None = None,
    tolerance: float = 0.0,
    transposed: sp.spmatrix | FloatArray | None = None,
) -> Residuals:
    """The residuals of ``x`` (see the module docstring).

    With the solver's multipliers ``y`` they are used as given (a certificate:
    any multipliers that satisfy the tier certify ``x``) instead of recovered
    on the near-active rows; recovery can count a row within
    :data:`NEAR_ACTIVE` of its bound but free at the optimum as active and
    report a gap for an exact point.

    Parameters
    ----------
    P : sparse or dense, shape (n, n)
    q : numpy.ndarray, shape (n,)
    A : sparse or dense, shape (m, n)
    l, u : numpy.ndarray, shape (m,)
        Bounds, ``-inf``/``+inf`` where absent.
    x : numpy.ndarray, shape (n,)
    curvature : Curvature, optional
        ``Curvature.of(P)``, computed here when not given (pass it when
        checking many points on one ``P``).
    y : numpy.ndarray, shape (m,), optional
        The solver's row multipliers in OSQP's convention (``P x + q + A' y = 0``,
        positive at an upper bound); recovered from ``x`` when not given. A
        non-finite ``y`` certifies nothing (every residual but the primal one
        is infinite).
    frame : ObjectiveFrame, optional
        How the caller's objective differs from ``1/2 x'Px + q'x`` (a dropped
        constant, a cost scaling): :attr:`Residuals.objective` is then the
        bound relative to ``max(1, |the caller's objective|)``, in its units.
        Its offset is computed only when the bound in those units exceeds
        ``tolerance`` (below it the point passes whatever the objective; the
        measure given is then the bound itself, an upper estimate).
    tolerance : float, optional
        See ``frame``.
    transposed : sparse or dense, shape (n, m), optional
        ``A'`` (pass it with ``y`` when checking many points on one ``A``: a
        sparse ``A.T`` made anew costs more than its product).
    """
    curvature = curvature or Curvature.of(P)
    Ax = _product(A, x)
    finite_l, finite_u = np.isfinite(l), np.isfinite(u)
    l_finite, u_finite = np.where(finite_l, l, 0.0), np.where(finite_u, u, 0.0)
    row_scale = np.abs(Ax)
    np.maximum(row_scale, np.abs(l_finite), out=row_scale)
    np.maximum(row_scale, np.abs(u_finite), out=row_scale)
    row_scale += 1.0
    # l - Ax is -inf where l is absent and Ax - u where u is: those rows add no violation
    violation = np.maximum(l - Ax, Ax - u)
    violation /= row_scale
    primal = float(violation.max(initial=0.0))
    Px = _product(P, x)
    gradient = Px + q
    if y is None:
        near = NEAR_ACTIVE * row_scale
        equal = finite_l & finite_u & (l == u)
        at_upper = finite_u & ~equal & (np.abs(Ax - u) <= near)
        at_lower = finite_l & ~equal & ~at_upper & (np.abs(Ax - l) <= near)
        active = np.flatnonzero(equal | at_upper | at_lower)
        y, pull = _multipliers(curvature, gradient, A, active, at_upper, at_lower)
        slack = np.where(at_upper, Ax - u, np.where(finite_l, Ax - l, 0.0))[active]
        terms = y * slack
    elif not all_finite(y):  # non-finite multipliers certify nothing
        return Residuals(primal, math.inf, math.inf, math.inf, math.inf)
    else:
        # a push from a bound the row does not have is dropped; the rest is priced at its bound
        pushes_down = y > 0
        y = np.where(np.where(pushes_down, finite_u, finite_l), y, 0.0)
        pull = _product(A.T if transposed is None else transposed, y)
        terms = y * np.where(pushes_down, Ax - u_finite, Ax - l_finite)
    r = gradient + pull
    gap = float(np.abs(terms).sum())
    along = curvature.along(r)
    bent = along[curvature.curved]
    bound = 0.5 * float((bent * bent) @ curvature.inverse) + gap
    balance = max(1.0, float(np.abs(q).max(initial=0.0)), float(np.abs(pull).max(initial=0.0)))
    dual_scale = max(balance, float(np.abs(Px).max(initial=0.0)))
    curving, linear = float(x @ Px), float(q @ x)
    value = 0.5 * curving + linear
    return Residuals(
        primal=primal,
        dual=float(np.abs(r).max(initial=0.0)) / dual_scale,
        gap=gap / max(1.0, abs(curving), abs(linear)),
        objective=_relative_bound(bound, value, frame, tolerance),
        null_space=float(np.abs(along[curvature.flat]).max(initial=0.0)) / balance,
        value=value,
    )


def _product(matrix: sp.spmatrix | FloatArray, vector: FloatArray) -> FloatArray:
    """``matrix @ vector`` as a 1-D array (``ndarray.dot`` for a dense matrix)."""
    if isinstance(matrix, np.ndarray):
        return matrix.dot(vector)
    return np.asarray(matrix @ vector).ravel()


def _relative_bound(
    bound: float, value: float, frame: ObjectiveFrame | None, tolerance: float
) -> float:
    """The objective bound relative to the caller's objective (see :func:`residuals`)."""
    if frame is None:
        return bound / max(1.0, abs(value))
    if bound <= tolerance * frame.unit:
        return bound / frame.unit
    return bound / max(frame.unit, abs(value + frame.offset()))


def _multipliers(
    curvature: Curvature,
    gradient: FloatArray,
    A: sp.spmatrix | FloatArray,
    active: np.ndarray,
    at_upper: np.ndarray,
    at_lower: np.ndarray,
) -> tuple[FloatArray, FloatArray]:
    """Sign-correct multipliers of the ``active`` rows and ``A_S' y`` (see the module docstring).

    Two stages: the null-space part of ``Px + q + A_S' y`` is cancelled exactly
    where the active rows can (minimum-norm solution over the singular values
    of ``Z' A_S'`` above :data:`CANCEL_RTOL`), and the remaining freedom in
    ``y`` minimises the curvature-weighted range part (the objective bound).
    Returns ``y`` (shape ``(len(active),)``, zero for dropped rows) and ``A_S' y``.
    """
    y = np.zeros(active.size)
    if not active.size:
        return y, np.zeros_like(gradient)
    rows = A[active]
    columns = (rows if isinstance(rows, np.ndarray) else rows.toarray()).T
    along = curvature.basis.T @ columns
    toward = curvature.basis.T @ gradient
    null, curved = curvature.null, ~curvature.null
    cancel, cancel_target = along[null], -toward[null]
    weights = curvature.weights[curved]
    weighted, weighted_target = weights[:, None] * along[curved], -weights * toward[curved]
    upper, lower = at_upper[active], at_lower[active]
    kept = np.ones(active.size, dtype=bool)
    for _ in range(SIGN_REFITS + 1):
        y[:] = 0.0
        if kept.any():
            y[kept] = _fit(cancel[:, kept], cancel_target, weighted[:, kept], weighted_target)
        wrong = (upper & (y < 0)) | (lower & (y > 0))
        if not wrong.any():
            break
        kept &= ~wrong
    y[(upper & (y < 0)) | (lower & (y > 0))] = 0.0  # still wrong after the refits
    return y, columns @ y


def _fit(M: FloatArray, b: FloatArray, W: FloatArray, c: FloatArray) -> FloatArray:
    """``y`` with ``M y = b`` in the least-squares sense and, of those, ``||W y - c||`` least."""
    if M.shape[0] == 0:
        return scipy.linalg.lstsq(W, c, lapack_driver="gelsy", check_finite=False)[0]
    U, sigma, Vt = scipy.linalg.svd(M, full_matrices=True, check_finite=False)
    rank = int(np.count_nonzero(sigma > CANCEL_RTOL * max(1.0, float(sigma.max(initial=0.0)))))
    particular = Vt[:rank].T @ ((U[:, :rank].T @ b) / sigma[:rank])
    free = Vt[rank:].T
    if free.shape[1] == 0 or W.shape[0] == 0:
        return particular
    step = scipy.linalg.lstsq(
        W @ free, c - W @ particular, lapack_driver="gelsy", check_finite=False
    )[0]
    return particular + free @ step
