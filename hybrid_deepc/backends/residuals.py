"""Residuals of a returned point on ``min 1/2 x'Px + q'x  s.t.  l <= Ax <= u``.

One measure, used by the backends whose solver cannot certify its answer at
the accuracy a caller expects (:attr:`QPBackend.certifies
<hybrid_deepc.backends.QPBackend>`) and by the benchmark's scoring
(``solvers_bench.metrics``), after qpbenchmark: a solve succeeds when the
solver says solved *and* the residuals of the returned point are below a
tolerance tier.

* primal residual ``r_p = ||max(l - Ax, Ax - u, 0)||_inf`` relative to
  ``s_p = max(1, ||Ax||_inf, ||finite bounds||_inf)``;
* dual residual: multipliers are *recovered* from ``x`` (solvers report duals
  in their own layouts, or not at all): the rows near-active at ``x``
  (equalities, and inequalities within :data:`NEAR_ACTIVE` ``* s_p`` of a
  bound) get the least-squares multipliers of ``Px + q + A_S' y_S = 0``;
  ``r_d`` is the infinity norm of that residual or the largest multiplier of
  the wrong sign, relative to ``s_d = max(1, ||Px||_inf, ||q||_inf, ||A_S' y_S||_inf)``;
* duality gap of that dual point: ``sum_i |y_i| |a_i x - b_i|`` over the
  equality rows and the near-active inequality rows (zero for a point exactly
  on its bounds), relative to ``max(1, |x'Px|, |q'x|)``. The equality rows
  count: a violation small relative to the largest row of a problem in mixed
  units can still move the objective far (OSQP, polishing failed: primal
  residual 2.4e-7, objective 3.2e-3 below the optimum; its gap term 1e-3).

The recovered multipliers give the smallest dual residual any multipliers of
that active set could; the gap catches a row counted active that the point
does not touch.

A dual residual small relative to large gradient terms (costs of 1e3 around an
optimum of 15) can still leave the objective far from optimal (cvxpy:OSQP at
its defaults: 0.6 % above the optimum within the 1e-6 tier). For a feasible
point and exact multipliers, ``f(x) - f* <= |r|_inf |x - x*|_1 + gap``, so
:attr:`Residuals.objective` measures the absolute dual residual and gap in
objective units, ``(|r|_inf ||x||_1 + gap) / max(1, |f(x)|)`` (with ``||x||_1``
for ``||x - x*||_1``); :meth:`Residuals.within` checks it against the tier's
``dual`` tolerance too. The default :class:`Tier` is qpbenchmark's *mid accuracy*
(1e-6) made relative, as OSQP's stopping test is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from hybrid_deepc.arrays import FloatArray

#: Inequality rows this close to a bound (relative to ``s_p``) may carry a multiplier.
NEAR_ACTIVE = 1e-4


@dataclass(frozen=True)
class Tier:
    """Relative tolerances of an accepted solution (see the module docstring)."""

    name: str = "mid accuracy, relative"
    primal: float = 1e-6
    dual: float = 1e-6
    gap: float = 1e-6


@dataclass(frozen=True)
class Residuals:
    """Relative primal and dual residuals and duality gap of one point."""

    primal: float
    dual: float
    gap: float
    objective: float = 0.0

    def within(self, tier: Tier) -> bool:
        """Whether every residual is at most the tier's tolerance (``objective``: ``dual``)."""
        return (
            self.primal <= tier.primal
            and self.dual <= tier.dual
            and self.gap <= tier.gap
            and self.objective <= tier.dual
        )

    def as_dict(self) -> dict[str, float]:
        """The residuals by name (for ``QPSolution.info``)."""
        return {
            "primal": self.primal,
            "dual": self.dual,
            "gap": self.gap,
            "objective": self.objective,
        }


def residuals(
    P: sp.spmatrix | FloatArray,
    q: FloatArray,
    A: sp.spmatrix | FloatArray,
    l: FloatArray,
    u: FloatArray,
    x: FloatArray,
    y: FloatArray | None = None,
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
    y : numpy.ndarray, shape (m,), optional
        Row multipliers in OSQP's convention (``P x + q + A' y = 0``, positive
        at an upper bound).
    """
    Ax = np.asarray(A @ x).ravel()
    finite_l, finite_u = np.isfinite(l), np.isfinite(u)
    bounds = np.concatenate([np.abs(l[finite_l]), np.abs(u[finite_u]), [1.0]])
    scale_p = max(float(np.abs(Ax).max(initial=0.0)), float(bounds.max()))
    violation = np.maximum(np.where(finite_l, l - Ax, 0.0), np.where(finite_u, Ax - u, 0.0))
    primal = float(violation.max(initial=0.0)) / scale_p
    near = NEAR_ACTIVE * scale_p
    equal = finite_l & finite_u & (l == u)
    at_upper = finite_u & ~equal & (np.abs(Ax - u) <= near)
    at_lower = finite_l & ~equal & ~at_upper & (np.abs(Ax - l) <= near)
    active = np.flatnonzero(equal | at_upper | at_lower)
    Px = np.asarray(P @ x).ravel()
    gradient = Px + q
    dual_scale = max(1.0, float(np.abs(Px).max(initial=0.0)), float(np.abs(q).max(initial=0.0)))
    residual = float(np.abs(gradient).max(initial=0.0))
    gap = 0.0
    if y is not None:
        wrong = ((y > 0) & ~finite_u) | ((y < 0) & ~finite_l)  # pushing from no bound
        pull = np.asarray(A.T @ y).ravel()
        residual = max(
            float(np.abs(gradient + pull).max(initial=0.0)),
            float(np.abs(y[wrong]).max(initial=0.0)),
        )
        dual_scale = max(dual_scale, float(np.abs(pull).max(initial=0.0)))
        slack = np.where(y > 0, Ax - u, np.where(y < 0, Ax - l, 0.0))
        gap = float(np.abs(y[~wrong] * slack[~wrong]).sum())
    elif active.size:
        rows = A[active]
        A_active = (rows if isinstance(rows, np.ndarray) else rows.toarray()).T
        y = scipy.linalg.lstsq(A_active, -gradient, lapack_driver="gelsy", check_finite=False)[0]
        pull = A_active @ y
        wrong_sign = np.concatenate(
            [np.minimum(y[at_upper[active]], 0.0), np.maximum(y[at_lower[active]], 0.0)]
        )
        residual = max(
            float(np.abs(gradient + pull).max(initial=0.0)),
            float(np.abs(wrong_sign).max(initial=0.0)),
        )
        dual_scale = max(dual_scale, float(np.abs(pull).max(initial=0.0)))
        slack = np.where(at_upper, Ax - u, np.where(at_lower | equal, Ax - l, 0.0))[active]
        gap = float(np.abs(y * slack).sum())
    gap_scale = max(1.0, abs(float(x @ Px)), abs(float(q @ x)))
    value = 0.5 * float(x @ Px) + float(q @ x)
    bound = residual * float(np.abs(x).sum()) + gap
    return Residuals(primal, residual / dual_scale, gap / gap_scale, bound / max(1.0, abs(value)))
