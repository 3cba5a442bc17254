"""Scoring of returned solutions on the compiled QP, and summaries of timings.

Success follows qpbenchmark (a solve succeeds when the solver says solved
*and* the residuals of the returned point are below the tolerance tier),
computed from the returned ``x`` on the compiled QP
``min 1/2 x'Px + q'x  s.t.  l <= Ax <= u`` of each step, never from solver
flags alone, by the library's own measure
(:func:`hybrid_deepc.backends.residuals.residuals`, which the backends that
cannot certify their answers apply to every solve; its module docstring
defines the residuals and the default :class:`Tier`, qpbenchmark's *mid
accuracy* 1e-6 made relative: the PogoX costs reach 1e7, weights
``Q = diag(5e6, 5e5)``, so absolute residuals say little). The objective error
of a step is ``|f(x) - f*| / max(|f*|, 1)`` with ``f`` the full cost
(``CompiledQP.objective``, including the parameter-only constant) and ``f*``
that of the high-accuracy reference.

Timing summaries add qpbenchmark's shifted geometric mean with a shift of
10 us (qpbenchmark's 10 s shift is for solves of seconds), failed steps
counted at :data:`FAILURE_PENALTY_S`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.backends.residuals import Tier, residuals
from hybrid_deepc.compile.sparse import CompiledQP

if TYPE_CHECKING:
    from solvers_bench.runner import Step

#: Shift of the shifted geometric mean of step times (s).
SHIFT_S = 1e-5
#: Time charged to a failed step in the shifted geometric mean (s): one
#: control period of the 200 Hz PogoX loop, the budget a failure costs.
FAILURE_PENALTY_S = 5e-3


class Scorer:
    """Residuals and objectives of decision vectors on one compiled QP (dense copies kept).

    The residuals are those of the QP in the signals' own units
    (:meth:`CompiledQP.unscaled <hybrid_deepc.compile.CompiledQP.unscaled>`),
    the units every contender's decision vector is in, whatever scaling the
    compiled QP was solved with.
    """

    def __init__(self, compiled: CompiledQP, tier: Tier) -> None:
        self.compiled, self.tier = compiled.unscaled(), tier
        self.A = self.compiled.A.toarray()
        self.P = self.compiled.P.toarray()

    def residuals(self, step: Step, x: FloatArray) -> tuple[float, float, float, float]:
        """Relative primal and dual residuals and gap of ``x`` at ``step``, and its objective."""
        theta = self.compiled.pack_parameters(step.values)
        q, l, u = self.compiled.vectors(theta, step.codes)
        found = residuals(self.P, q, self.A, l, u, x)
        return found.primal, found.dual, found.gap, self.compiled.objective(x, theta)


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
    """The shifted geometric mean of qpbenchmark (s), failures at :data:`FAILURE_PENALTY_S`."""
    charged = np.where(success, seconds, np.maximum(seconds, FAILURE_PENALTY_S))
    return float(np.exp(np.mean(np.log(charged + SHIFT_S))) - SHIFT_S)
