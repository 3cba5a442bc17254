"""hybrid_deepc contenders: the compiled QP through :class:`~hybrid_deepc.control.MPCSolver`.

Per step: ``solver.set(values)`` (parameter update), ``solver.solve(schedule=codes)``
(vectors, backend update, warm-started solve) and the decision vector of the
solution (its named signals are views of it). In a cold case the solve is
started cold (``warm_start=False``). The outcome carries the solver's reported
time and the wall time of the solver library's calls (``MPCSolution.call_time``).
"""

from __future__ import annotations

from typing import Any

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.control import MPCSolver
from solvers_bench.runner import Case, Contender, Outcome, Step


class CompiledContender(Contender):
    """One backend in one form (``"sparse"`` or ``"condensed"``) with fixed settings.

    Parameters
    ----------
    name : str
        Label in the results.
    backend : str
        Backend name (``hybrid_deepc.backends.available_backends()``).
    form : {"sparse", "condensed"}
    settings : dict
        Backend settings.
    """

    family = "hybrid_deepc"

    def __init__(self, name: str, backend: str, form: str, settings: dict[str, Any]) -> None:
        self.name, self.backend, self.form, self.settings = name, backend, form, dict(settings)
        self.solver: MPCSolver | None = None
        self.warm_start = True

    def prepare(self, case: Case) -> None:
        """A new :class:`MPCSolver` on the case's compiled QP (set up on its first solve)."""
        self.solver = MPCSolver(case.compiled, self.backend, form=self.form, **self.settings)
        self.warm_start = not case.cold

    def step(self, step: Step) -> Outcome:
        """``set``, ``solve``; the solution's decision vector."""
        self.solver.set(step.values)
        solution = self.solver.solve(schedule=step.codes, warm_start=self.warm_start)
        return Outcome(
            solution.found,
            solution.x,
            solution.solver_time,
            solution.iterations,
            solution.call_time,
        )

    def decision_vector(self, outcome: Outcome) -> FloatArray | None:
        """The solution's ``x`` (None unless found)."""
        return outcome.payload if outcome.solved else None
