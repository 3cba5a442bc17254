"""The high-accuracy reference of every step: the independent CVXPY formulation, tight Clarabel.

Each step of a case is solved offline by the case's own CVXPY formulation
(never the compiled QP) with Clarabel at :data:`CLARABEL_TIGHT`. Its
decision vector is scored on the compiled QP like every contender's, and the
objective CVXPY reports is compared with the compiled QP's objective at the
same point: their largest relative difference (``formulation_gap``) says
whether the two formulations are the same problem. A step the reference
fails on is solved by the compiled QP with the same tight Clarabel instead
(counted in the case's ``reference_fallbacks``).
"""

from __future__ import annotations

import numpy as np

from hybrid_deepc.control import MPCSolver
from solvers_bench.modelling import CvxpyModeller
from solvers_bench.runner import Case, Reference

CLARABEL_TIGHT = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}


def high_accuracy_reference(case: Case) -> Reference:
    """Reference solutions of every step of ``case`` (see the module docstring)."""
    compiled = case.compiled
    model = CvxpyModeller("CLARABEL", {"warm_start": False, **CLARABEL_TIGHT})
    case.writer(model)
    model.finish()
    fallback = MPCSolver(compiled, "clarabel", **CLARABEL_TIGHT)
    objectives, gaps, fallbacks = [], [], 0
    for step in case.steps:
        model.set(case.parameters(step))
        solution = model.solve()
        theta = compiled.pack_parameters(step.values)
        if solution.solved:
            x = np.empty(compiled.n)
            for name, block in compiled.variables.items():
                x[block.indices] = np.ravel(solution.values[name])
            objective = compiled.objective(x, theta)
            gaps.append(abs(objective - solution.objective) / max(abs(objective), 1.0))
        else:
            fallbacks += 1
            fallback.set(step.values)
            objective = fallback.solve(schedule=step.codes).objective
        objectives.append(objective)
    case.extra["reference_fallbacks"] = fallbacks
    return Reference(np.array(objectives), float(max(gaps, default=np.nan)))
