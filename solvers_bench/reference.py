"""The high-accuracy reference of every step: the independent CVXPY formulation, tight Clarabel.

Each step of a case is solved offline by the case's own CVXPY formulation
(never the compiled QP) with Clarabel at :data:`CLARABEL_TIGHT`. Its
decision vector is scored on the compiled QP like every contender's, and the
objective CVXPY reports is compared with the compiled QP's objective at the
same point: their largest relative difference (``formulation_gap``) says
whether the two formulations are the same problem. A step the reference
fails on is solved by the compiled QP with the same tight Clarabel instead
(counted in the case's ``reference_fallbacks``).

Cases that replay the same recording (``dapc``, ``dapc-cold`` and the
horizon-20 case) share one reference: :func:`shared_references`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from hybrid_deepc.control import MPCSolver
from solvers_bench.modelling import CvxpyModeller
from solvers_bench.runner import Case, Reference

CLARABEL_TIGHT: dict[str, Any] = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}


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
    return Reference(np.array(objectives), float(max(gaps, default=np.nan)), fallbacks)


def shared_references(reference: Callable[[Case], Reference]) -> Callable[[Case], Reference]:
    """``reference`` computed once per compiled problem and step sequence.

    Keyed by the identity of the case's ``compiled`` and ``steps`` objects
    (cases built from one recording share both); the first case of each key
    is kept, so that the identities stay unique while the function lives.
    """
    computed: dict[tuple[int, int], tuple[Case, Reference]] = {}

    def shared(case: Case) -> Reference:
        key = (id(case.compiled), id(case.steps))
        if key not in computed:
            computed[key] = (case, reference(case))
        return computed[key][1]

    return shared
