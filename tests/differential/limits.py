"""Solver limits the judge decides from the problem itself: the unbounded optimal set.

An interior-point method follows the central path to the analytic centre of
the optimal set; when that set is unbounded the path has no limit and the
iterates drift off (PIQP ends ``max_iterations`` or ``numerical_error``,
Clarabel ``numerical_error``, CVXPY's Clarabel ``solver_error``), though the
problem has optimal points. This happens on convex QPs

    min 1/2 x'Px + q'x   s.t.  l <= Ax <= u

whose optimal set contains a ray: a direction ``d != 0`` with ``P d = 0``,
``q'd = 0`` and ``A d`` in the recession cone of the bounds (``a_i d = 0``
on two-sided rows, ``<= 0`` on upper-only ones, ``>= 0`` on lower-only ones),
for then ``x* + t d`` is optimal for every ``t >= 0``. Seen in the fuzzer on
draws with costless signals: every cost zero (a pure feasibility problem)
or a DeePC block whose ``g`` has directions no cost prices.

:func:`optimal_set_ray` finds such a direction with linear programs
(``scipy.optimize.linprog``): over the cone cut by the box ``|d_j| <= 1``, it
maximises ``d_j`` and ``-d_j`` for each ``j`` in turn and stops at the first
positive optimum. The cone is a polyhedron, so it holds a nonzero direction
if and only if one of these LPs is positive.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

#: A direction counts when its largest entry is at least this (``|d|_inf <= 1``)
#: and it satisfies the cone's constraints to :data:`RAY_TOL` times the largest
#: entry of the row of ``[P; q'; A]`` it is checked on.
RAY_MIN = 1e-6
RAY_TOL = 1e-9


def optimal_set_ray(
    P: sp.spmatrix, q: np.ndarray, A: sp.spmatrix, l: np.ndarray, u: np.ndarray
) -> np.ndarray | None:
    """A direction along which the optimal set of the QP is unbounded, or ``None``.

    Parameters
    ----------
    P : scipy.sparse matrix, shape (n, n)
        Positive semidefinite.
    q : numpy.ndarray, shape (n,)
    A : scipy.sparse matrix, shape (m, n)
    l, u : numpy.ndarray, shape (m,)
        ``-inf`` / ``+inf`` where absent.

    Returns
    -------
    numpy.ndarray, shape (n,), or None
        ``d`` with ``|d|_inf <= 1``, ``|d|_inf >= RAY_MIN``, ``P d = 0``,
        ``q'd = 0`` and ``A d`` in the recession cone of ``[l, u]`` (each
        checked to :data:`RAY_TOL`); ``None`` when the LPs find none (the
        optimal set, if not empty, is bounded).
    """
    n = P.shape[1]
    P, A = sp.csr_matrix(P), sp.csr_matrix(A)
    lower, upper = np.isfinite(l), np.isfinite(u)
    two_sided = lower & upper
    equalities = sp.vstack([P, sp.csr_matrix(q.reshape(1, -1)), A[two_sided]]).tocsr()
    inequalities = sp.vstack([A[upper & ~lower], -A[lower & ~upper]]).tocsr()
    for j in range(n):
        for sign in (1.0, -1.0):
            cost = np.zeros(n)
            cost[j] = -sign
            result = linprog(
                cost,
                A_ub=inequalities if inequalities.shape[0] else None,
                b_ub=np.zeros(inequalities.shape[0]) if inequalities.shape[0] else None,
                A_eq=equalities,
                b_eq=np.zeros(equalities.shape[0]),
                bounds=(-1.0, 1.0),
                method="highs",
            )
            if result.status == 0 and -result.fun >= RAY_MIN:
                d = np.asarray(result.x)
                if _in_cone(d, equalities, inequalities):
                    return d
    return None


def _in_cone(d: np.ndarray, equalities: sp.csr_matrix, inequalities: sp.csr_matrix) -> bool:
    """Whether ``d`` satisfies the cone's rows to :data:`RAY_TOL` of each row's largest entry."""

    def scale(rows: sp.csr_matrix) -> np.ndarray:
        return np.maximum(abs(rows).max(axis=1).toarray().ravel(), 1.0) if rows.shape[0] else 0.0

    equal = np.abs(equalities @ d) <= RAY_TOL * scale(equalities)
    below = inequalities @ d <= RAY_TOL * scale(inequalities)
    return bool(np.all(equal) and np.all(below))
