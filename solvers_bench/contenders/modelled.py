"""The usual ways: the case's problem written in CVXPY or CasADi, parametrised or rebuilt.

* parametrised (``rebuild=False``): the problem is built once with parameters
  (``cp.Parameter`` / ``opti.parameter``); per step the parameter values are
  set and the problem solved (warm-started unless the case is cold);
* ``rebuild=True``: per step a fresh problem is written with the step's values
  as constants and solved (what a script that builds its QP in the control
  loop does).

The per-step time includes turning the step into the writer's parameters and
reading every variable's value back.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hybrid_deepc.arrays import FloatArray
from solvers_bench.modelling import CasadiModeller, CvxpyModeller, Modeller
from solvers_bench.runner import Case, Contender, Outcome, Step


class ModelledContender(Contender):
    """A CVXPY or CasADi formulation of the case.

    Parameters
    ----------
    name : str
        Label in the results.
    tool : {"cvxpy", "casadi"}
    solver : str
        CVXPY solver name or CasADi conic plugin.
    settings : dict
        Solver settings (CVXPY ``solve`` keywords; CasADi plugin options).
    rebuild : bool
        Build a new problem every step.
    max_steps : int, optional
        Cap on the timed steps (slow contenders).
    """

    family = "usual"

    def __init__(
        self,
        name: str,
        tool: str,
        solver: str,
        settings: dict[str, Any],
        rebuild: bool = False,
        max_steps: int | None = None,
    ) -> None:
        if tool not in ("cvxpy", "casadi"):
            raise ValueError(f"tool must be 'cvxpy' or 'casadi', got {tool!r}")
        self.name, self.tool, self.solver, self.settings = name, tool, solver, dict(settings)
        self.rebuild, self.max_steps = rebuild, max_steps
        self.case: Case | None = None
        self.model: Modeller | None = None

    def _modeller(self, values: dict[str, FloatArray] | None, warm: bool) -> Modeller:
        if self.tool == "cvxpy":
            return CvxpyModeller(self.solver, {"warm_start": warm, **self.settings}, values)
        plugin = {"verbose": False, **self.settings} if self.solver == "osqp" else self.settings
        options = {self.solver: plugin, "warm_start_primal": warm, "warm_start_dual": warm}
        return CasadiModeller(self.solver, options, values)

    def _case(self) -> Case:
        """The case of :meth:`prepare` (a contender steps only a prepared case)."""
        if self.case is None:
            raise RuntimeError(f"{self.name}: prepare(case) before the first step")
        return self.case

    def _build(self, values: dict[str, FloatArray] | None) -> Modeller:
        case = self._case()
        model = self._modeller(values, warm=not (self.rebuild or case.cold))
        case.writer(model)
        model.finish()
        return model

    def prepare(self, case: Case) -> None:
        """Build the parametrised problem (nothing to build ahead for ``rebuild``)."""
        self.case = case
        self.model = None if self.rebuild else self._build(None)

    def step(self, step: Step) -> Outcome:
        """Set (or build with) the step's parameters, solve, read the variables."""
        parameters = self._case().parameters(step)
        if self.rebuild or self.model is None:
            model = self._build(parameters)
        else:
            model = self.model
            model.set(parameters)
        solution = model.solve()
        return Outcome(solution.solved, solution.values, solution.solver_time, solution.iterations)

    def decision_vector(self, outcome: Outcome) -> FloatArray | None:
        """The variables laid out as the compiled QP's ``x`` (same signal names)."""
        if not outcome.solved:
            return None
        compiled = self._case().compiled
        x = np.empty(compiled.n)
        for name, block in compiled.variables.items():
            x[block.indices] = np.ravel(outcome.payload[name])
        return x
