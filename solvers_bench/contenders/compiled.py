"""hybrid_deepc contenders: the compiled QP through :class:`~hybrid_deepc.control.MPCSolver`.

Per step: ``solver.set(values)`` (parameter update), ``solver.solve(schedule=codes)``
(vectors, backend update, warm-started solve) and the case's read-out signal
(:attr:`Case.readout <solvers_bench.runner.Case>`; the whole decision vector
without one); the whole decision vector is read after the timed step. In a cold case the solve is
started cold (``warm_start=False``). The outcome carries the solver's reported
time and the wall time of the solver library's calls (``MPCSolution.call_time``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.control import MPCSolver
from hybrid_deepc.control.solver import Form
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

    def __init__(self, name: str, backend: str, form: Form, settings: dict[str, Any]) -> None:
        self.name, self.backend, self.form, self.settings = name, backend, form, dict(settings)
        self.solver: MPCSolver | None = None
        self.warm_start = True

    def prepare(self, case: Case) -> None:
        """A new :class:`MPCSolver` on the case's compiled QP (set up on its first solve)."""
        self.solver = MPCSolver(case.compiled, self.backend, form=self.form, **self.settings)
        self.warm_start = not case.cold
        self.readout_name = case.readout

    def step(self, step: Step) -> Outcome:
        """``set``, ``solve``; the read-out signal (or the whole decision vector)."""
        if self.solver is None:
            raise RuntimeError(f"{self.name}: prepare(case) before the first step")
        self.solver.set(step.values)
        solution = self.solver.solve(schedule=step.codes, warm_start=self.warm_start)
        found = solution.found
        if found:
            value = solution[self.readout_name] if self.readout_name else solution.x
        else:
            value = None
        return Outcome(
            found,
            (solution, value),
            solution.solver_time,
            solution.iterations,
            solution.call_time,
        )

    def decision_vector(self, outcome: Outcome) -> FloatArray | None:
        """The solution's ``x`` (None unless found)."""
        return outcome.payload[0].x if outcome.solved else None

    def readout(self, outcome: Outcome) -> FloatArray | None:
        """The read-out signal of the step, flat (None unless found)."""
        return np.ravel(outcome.payload[1]) if outcome.solved else None
