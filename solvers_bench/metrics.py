"""Scoring of returned solutions on the compiled QP, and summaries of timings.

Success follows qpbenchmark (a solve succeeds when the solver says solved
*and* the residuals of the returned point are below the tolerance tier),
computed here from the returned ``x`` on the compiled QP
``min 1/2 x'Px + q'x  s.t.  l <= Ax <= u`` of each step, never from solver
flags alone:

* primal residual ``r_p = ||max(l - Ax, Ax - u, 0)||_inf`` relative to
  ``s_p = max(1, ||Ax||_inf, ||finite bounds||_inf)``;
* dual residual: multipliers are *recovered* from ``x`` for every contender
  alike (solvers report duals in their own layouts, or not at all): the rows
  near-active at ``x`` (equalities, and inequalities within
  :data:`NEAR_ACTIVE` ``* s_p`` of a bound) get the least-squares multipliers
  of ``Px + q + A_S' y_S = 0``; ``r_d`` is the infinity norm of that residual
  or the largest multiplier of the wrong sign, relative to
  ``s_d = max(1, ||Px||_inf, ||q||_inf, ||A_S' y_S||_inf)``;
* duality gap of that dual point: ``sum_i |y_i| |a_i x - b_i|`` over the
  near-active inequality rows (zero for a point exactly on its bounds),
  relative to ``max(1, |x'Px|, |q'x|)``.

The recovered multipliers give the smallest dual residual any multipliers of
that active set could; the gap catches a row counted active that the point
does not touch.

The default :class:`Tier` is qpbenchmark's *mid accuracy* (1e-6) made
relative, as OSQP's stopping test is: the PogoX costs reach 1e7 (weights
``Q = diag(5e6, 5e5)``), so absolute residuals say little. The objective error
of a step is ``|f(x) - f*| / max(|f*|, 1)`` with ``f`` the full cost
(``CompiledQP.objective``, including the parameter-only constant) and ``f*``
that of the high-accuracy reference.

Timing summaries add qpbenchmark's shifted geometric mean with a shift of
10 us (qpbenchmark's 10 s shift is for solves of seconds), failed steps
counted at :data:`FAILURE_PENALTY_S`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.compile.sparse import CompiledQP

if TYPE_CHECKING:
    from solvers_bench.runner import Step

#: Inequality rows this close to a bound (relative to ``s_p``) may carry a multiplier.
NEAR_ACTIVE = 1e-4
#: Shift of the shifted geometric mean of step times (s).
SHIFT_S = 1e-5
#: Time charged to a failed step in the shifted geometric mean (s): one
#: control period of the 200 Hz PogoX loop, the budget a failure costs.
FAILURE_PENALTY_S = 5e-3


@dataclass(frozen=True)
class Tier:
    """Relative tolerances of a successful solve (see the module docstring)."""

    name: str = "mid accuracy, relative"
    primal: float = 1e-6
    dual: float = 1e-6
    gap: float = 1e-6


class Scorer:
    """Residuals and objectives of decision vectors on one compiled QP (dense copies kept)."""

    def __init__(self, compiled: CompiledQP, tier: Tier) -> None:
        self.compiled, self.tier = compiled, tier
        self.A = compiled.A.toarray()
        self.P = compiled.P.toarray()

    def residuals(self, step: Step, x: FloatArray) -> tuple[float, float, float, float]:
        """Relative primal and dual residuals and gap of ``x`` at ``step``, and its objective."""
        compiled, A = self.compiled, self.A
        theta = compiled.pack_parameters(step.values)
        q, l, u = compiled.vectors(theta, step.codes)
        Ax = A @ x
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
        Px = self.P @ x
        gradient = Px + q
        dual_scale = max(1.0, float(np.abs(Px).max()), float(np.abs(q).max()))
        residual = float(np.abs(gradient).max())
        gap = 0.0
        if active.size:
            A_active = A[active].T
            y = scipy.linalg.lstsq(A_active, -gradient, lapack_driver="gelsy", check_finite=False)[
                0
            ]
            pull = A_active @ y
            wrong_sign = np.concatenate(
                [np.minimum(y[at_upper[active]], 0.0), np.maximum(y[at_lower[active]], 0.0)]
            )
            residual = max(
                float(np.abs(gradient + pull).max()), float(np.abs(wrong_sign).max(initial=0.0))
            )
            dual_scale = max(dual_scale, float(np.abs(pull).max()))
            slack = np.where(at_upper, Ax - u, np.where(at_lower, Ax - l, 0.0))[active]
            gap = float(np.abs(y * slack).sum())
        gap_scale = max(1.0, abs(float(x @ Px)), abs(float(q @ x)))
        return primal, residual / dual_scale, gap / gap_scale, compiled.objective(x, theta)


def score_steps(
    compiled: CompiledQP,
    steps: Sequence[Step],
    vectors: Sequence[FloatArray | None],
    reference_objectives: Sequence[float],
    tier: Tier,
) -> dict[str, Any]:
    """Success rate, residuals and objective errors over the steps (NaN where nothing came back).

    A step without a returned vector fails; its residuals and objective error
    are left out of the maxima (they are counted in ``success_rate``).
    """
    scorer = Scorer(compiled, tier)
    primal, dual, gaps, error, success = [], [], [], [], []
    for step, x, f_ref in zip(steps, vectors, reference_objectives, strict=True):
        if x is None:
            success.append(False)
            continue
        r_p, r_d, gap, f = scorer.residuals(step, x)
        primal.append(r_p)
        dual.append(r_d)
        gaps.append(gap)
        error.append(abs(f - f_ref) / max(abs(f_ref), 1.0))
        success.append(r_p <= tier.primal and r_d <= tier.dual and gap <= tier.gap)

    def worst(values: list[float]) -> float:
        return float(np.max(values)) if values else float("nan")

    return {
        "success": np.array(success),
        "success_rate": float(np.mean(success)) if success else 0.0,
        "primal_residual": worst(primal),
        "dual_residual": worst(dual),
        "duality_gap": worst(gaps),
        "objective_rel_error": worst(error),
        "objective_rel_error_p50": float(np.median(error)) if error else float("nan"),
    }


def shifted_geometric_mean(seconds: FloatArray, success: FloatArray) -> float:
    """qpbenchmark's shifted geometric mean (s), failures at :data:`FAILURE_PENALTY_S`."""
    charged = np.where(success, seconds, np.maximum(seconds, FAILURE_PENALTY_S))
    return float(np.exp(np.mean(np.log(charged + SHIFT_S))) - SHIFT_S)
