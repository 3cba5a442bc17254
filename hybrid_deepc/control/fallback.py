"""What a receding-horizon controller applies when a solve fails.

Every MPC in a loop needs an input at every step, solved or not
(:class:`~hybrid_deepc.control.MPCSolution`'s ``found`` is False on a failed
or uncertified solve). :class:`ShiftedPlanFallback` is the usual policy:

1. after a successful solve, remember its input plan ``u_0 .. u_{N-1}``;
2. on the ``k``-th consecutive failure since then, apply ``u_k`` of that plan
   (the plan shifted by the steps since it was computed);
3. once the plan is used up (``k >= N``), apply a safe input (for a hovering
   robot its weight, for a regulator zero).

It counts every fallback step and the failure statuses seen.

>>> import numpy as np
>>> fallback = ShiftedPlanFallback(horizon=3, safe_input=[0.0])
>>> fallback.accept(np.array([[1.0], [2.0], [3.0]]))
>>> [float(fallback.fail("max_iterations")[0]) for _ in range(3)]
[2.0, 3.0, 0.0]
>>> fallback.fallbacks, fallback.failures
(3, {'max_iterations': 3})
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from hybrid_deepc.compile.sparse import ParameterError


class ShiftedPlanFallback:
    """The previous plan shifted, then a safe input; see the module docstring.

    Parameters
    ----------
    horizon : int
        Steps ``N`` of a plan.
    safe_input : array_like, shape (m,)
        Input applied once no plan is left (and before the first plan).

    Attributes
    ----------
    fallbacks : int
        Fallback steps since construction or :meth:`reset`.
    failures : dict of str to int
        Fallback steps per solver status.

    Raises
    ------
    ParameterError
        If ``horizon`` is not a positive integer or ``safe_input`` is not a
        finite vector.
    """

    def __init__(self, horizon: int, safe_input: ArrayLike) -> None:
        if not isinstance(horizon, int | np.integer) or horizon < 1:
            raise ParameterError(f"fallback horizon must be a positive integer, got {horizon!r}")
        safe = np.asarray(safe_input, dtype=float)
        if safe.ndim != 1 or not np.all(np.isfinite(safe)):
            raise ParameterError(
                f"fallback safe_input must be a finite vector, got shape {safe.shape}"
            )
        self.horizon = int(horizon)
        self.safe_input = safe
        self.reset()

    def reset(self) -> None:
        """Forget the plan and the counts."""
        self.fallbacks = 0
        self.failures: dict[str, int] = {}
        self._plan = np.zeros((self.horizon, self.safe_input.size))
        self._age = self.horizon  # no usable plan yet

    @property
    def plan(self) -> np.ndarray:
        """A copy of the last accepted plan, shape ``(N, m)`` (zeros before the first)."""
        return self._plan.copy()

    def accept(self, plan: ArrayLike) -> None:
        """Remember the input plan of a successful solve.

        Parameters
        ----------
        plan : array_like, shape (N, m)
            Inputs ``u_0 .. u_{N-1}`` of the solution.

        Raises
        ------
        ParameterError
            If ``plan`` has another shape.
        """
        plan = np.array(plan, dtype=float)
        if plan.shape != self._plan.shape:
            raise ParameterError(
                f"fallback plan must have shape {self._plan.shape}, got {plan.shape}"
            )
        self._plan = plan
        self._age = 0

    def fail(self, status: object) -> np.ndarray:
        """The input to apply after a failed solve with ``status``, shape ``(m,)``; counted."""
        self.fallbacks += 1
        self.failures[str(status)] = self.failures.get(str(status), 0) + 1
        self._age += 1
        return self._plan[self._age].copy() if self._age < self.horizon else self.safe_input.copy()
