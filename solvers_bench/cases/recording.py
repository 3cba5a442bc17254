"""Record the parameter updates a controller makes, to replay them on every contender."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from hybrid_deepc.control import MPCSolution, MPCSolver
from solvers_bench.runner import Step


class RecordingSolver:
    """Stands in for an :class:`~hybrid_deepc.control.MPCSolver` and records every solve.

    Each :meth:`solve` appends a :class:`~solvers_bench.runner.Step` with copies
    of every parameter value in the wrapped solver's parameter vector (however
    it was written: :meth:`set` or a ``parameter_view``) and the encoded
    schedule, then delegates; everything else is the wrapped solver's.

    Parameters
    ----------
    solver : MPCSolver
    """

    def __init__(self, solver: MPCSolver) -> None:
        self._solver = solver
        self.steps: list[Step] = []

    @staticmethod
    def wrap(solver: MPCSolver) -> MPCSolver:
        """``solver`` in a recorder, typed as the solver it stands in for (for a solver slot)."""
        return cast(MPCSolver, RecordingSolver(solver))

    @staticmethod
    def of(solver: MPCSolver) -> RecordingSolver:
        """The recorder in a solver slot filled by :meth:`wrap`.

        Raises
        ------
        TypeError
            If the slot holds another solver.
        """
        if not isinstance(solver, RecordingSolver):
            raise TypeError(f"expected a RecordingSolver, got {type(solver).__name__}")
        return solver

    def set(self, values: Mapping[str, ArrayLike] | None = None, **kwargs: ArrayLike) -> None:
        """Forward the values."""
        self._solver.set(dict(values or {}) | kwargs)

    def solve(
        self,
        schedule: Sequence[str] | Sequence[int] | str | np.ndarray | None = None,
        parameters: Mapping[str, ArrayLike] | None = None,
        warm_start: bool = True,
    ) -> MPCSolution:
        """Record the step, then solve it."""
        if parameters:
            self.set(parameters)
        compiled, theta = self._solver.compiled, self._solver.theta
        values = {
            name: theta[block.indices].reshape(block.shape).copy()
            for name, block in compiled.parameters.items()
        }
        codes = compiled.encode_schedule(schedule).copy()
        self.steps.append(Step(values, codes))
        return self._solver.solve(schedule=codes, warm_start=warm_start)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._solver, name)


def warmup_length(steps: Sequence[Step]) -> int:
    """Steps until every distinct schedule of the sequence has been seen once."""
    first: dict[bytes, int] = {}
    for index, step in enumerate(steps):
        first.setdefault(step.codes.tobytes(), index)
    return max(first.values()) + 1
