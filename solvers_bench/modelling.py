"""The usual ways of writing the benchmark problems: CVXPY and CasADi ``Opti``.

A benchmark case writes its problem once against :class:`Modeller`
(variables, parameters, equalities, boxes, weighted sums of squares, and
*gates*: a 0/1 parameter multiplying a constraint, which is how the mode
schedule is written with parameters). :class:`CvxpyModeller` and
:class:`CasadiModeller` turn that into a CVXPY ``Problem`` with
``cp.Parameter`` objects or a CasADi ``Opti('conic')`` with ``opti.parameter``
objects, as their users write them. With ``values`` given, parameters are
constants instead (the problem is built for one step: "rebuild every step").

None of this goes through :mod:`hybrid_deepc.model` or its compiler, so the
contenders built on it check the compiled QP as much as they compete with it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybrid_deepc.arrays import FloatArray


@dataclass
class ModelSolution:
    """What one solve of a written problem returned.

    Attributes
    ----------
    solved : bool
        The solver's own verdict (optimal).
    values : dict of str to numpy.ndarray
        Variable values by name, flat, when solved.
    solver_time : float
        The solver's own reported time (s), NaN if not reported.
    iterations : int
        Solver iterations (-1 if not reported).
    objective : float
        The objective value the modelling tool reports (NaN if not solved).
    """

    solved: bool
    values: dict[str, FloatArray]
    solver_time: float
    iterations: int
    objective: float


class Modeller(ABC):
    """A problem written variable by variable; see the module docstring.

    Parameters
    ----------
    values : mapping of str to array_like, optional
        Parameter values: parameters become these constants (one-step build).
    """

    def __init__(self, values: Mapping[str, FloatArray] | None = None) -> None:
        self.constants = values
        self.variables: dict[str, Any] = {}
        self.parameters: dict[str, Any] = {}

    def parameter(self, name: str, size: int) -> Any:
        """A parameter vector of ``size`` entries (a constant in a one-step build)."""
        if self.constants is not None:
            return np.asarray(self.constants[name], dtype=float)
        self.parameters[name] = self._parameter(size)
        return self.parameters[name]

    def variable(self, name: str, size: int) -> Any:
        """A decision vector of ``size`` entries, reported by ``name``."""
        self.variables[name] = self._variable(size)
        return self.variables[name]

    @abstractmethod
    def _parameter(self, size: int) -> Any: ...

    @abstractmethod
    def _variable(self, size: int) -> Any: ...

    def equal(self, expr: Any) -> None:
        """Add ``expr == 0`` (nothing for ``None``, a gate with every row off)."""
        if expr is not None:
            self._equal(expr)

    def gate(self, switch: Any, expr: Any) -> Any:
        """``switch * expr`` elementwise, ``switch`` a 0/1 parameter vector.

        In a one-step build the switch is known: only the rows it turns on are
        written (``None`` when there are none), as a script that builds its
        problem for the current schedule does.
        """
        if isinstance(switch, np.ndarray):
            rows = np.flatnonzero(switch).tolist()
            return expr[rows] if rows else None
        return self._gate(switch, expr)

    @abstractmethod
    def _equal(self, expr: Any) -> None: ...

    @abstractmethod
    def box(self, expr: Any, lower: float | FloatArray, upper: float | FloatArray) -> None:
        """Add ``lower <= expr <= upper``."""

    @abstractmethod
    def _gate(self, switch: Any, expr: Any) -> Any: ...

    @abstractmethod
    def squares(self, expr: Any, weights: float | FloatArray) -> None:
        """Add ``sum_i weights_i expr_i^2`` to the cost."""

    @abstractmethod
    def finish(self) -> None:
        """Build the problem after the last declaration."""

    @abstractmethod
    def set(self, values: Mapping[str, FloatArray]) -> None:
        """Give every parameter its value."""

    @abstractmethod
    def solve(self) -> ModelSolution:
        """Solve with the current parameter values."""


class CvxpyModeller(Modeller):
    """CVXPY: ``cp.Parameter`` objects, one ``cp.Problem`` (DPP, canonicalised once).

    Parameters
    ----------
    solver : str
        CVXPY solver name (``"OSQP"``, ``"CLARABEL"``).
    settings : dict
        Keyword arguments of ``Problem.solve`` (solver settings, ``warm_start``).
    values : mapping, optional
        See :class:`Modeller`.
    """

    def __init__(
        self,
        solver: str,
        settings: Mapping[str, Any],
        values: Mapping[str, FloatArray] | None = None,
    ) -> None:
        import cvxpy as cp

        super().__init__(values)
        self._cp = cp
        self.solver = solver
        self.settings = dict(settings)
        self._constraints: list[Any] = []
        self._cost: list[Any] = []
        self.problem: Any = None

    def _parameter(self, size: int) -> Any:
        return self._cp.Parameter(size)

    def _variable(self, size: int) -> Any:
        return self._cp.Variable(size)

    def _equal(self, expr: Any) -> None:
        self._constraints.append(expr == 0)

    def box(self, expr: Any, lower: float | FloatArray, upper: float | FloatArray) -> None:
        """Add ``lower <= expr <= upper``."""
        self._constraints += [expr >= lower, expr <= upper]

    def _gate(self, switch: Any, expr: Any) -> Any:
        # DPP: a parameter times an affine expression
        return self._cp.multiply(switch, expr)

    def squares(self, expr: Any, weights: float | FloatArray) -> None:
        """``cp.sum_squares(sqrt(w) * expr)``."""
        self._cost.append(self._cp.sum_squares(self._cp.multiply(np.sqrt(weights), expr)))

    def finish(self) -> None:
        """Build the ``cp.Problem`` (checked to be DPP when it has parameters)."""
        cp = self._cp
        self.problem = cp.Problem(cp.Minimize(cp.sum(self._cost)), self._constraints)
        if self.parameters and not self.problem.is_dcp(dpp=True):
            raise ValueError("the CVXPY problem is not DPP: every solve would re-canonicalise")

    def set(self, values: Mapping[str, FloatArray]) -> None:
        """``parameter.value = ...`` for every parameter."""
        for name, parameter in self.parameters.items():
            parameter.value = values[name]

    def solve(self) -> ModelSolution:
        """``Problem.solve``, then every variable's ``.value``."""
        cp = self._cp
        try:
            self.problem.solve(solver=self.solver, **self.settings)
        except cp.SolverError:
            return ModelSolution(False, {}, float("nan"), -1, float("nan"))
        stats = self.problem.solver_stats
        solved = self.problem.status == cp.OPTIMAL
        values = {name: np.asarray(v.value) for name, v in self.variables.items()} if solved else {}
        return ModelSolution(
            solved,
            values,
            float("nan") if stats.solve_time is None else float(stats.solve_time),
            -1 if stats.num_iters is None else int(stats.num_iters),
            float(self.problem.value) if solved else float("nan"),
        )


class CasadiModeller(Modeller):
    """CasADi ``Opti('conic')`` with ``opti.parameter`` objects and a QP plugin.

    Parameters
    ----------
    solver : str
        CasADi conic plugin (``"osqp"``).
    settings : dict
        Plugin options for ``opti.solver`` (e.g. ``{"osqp": {"eps_abs": 1e-6}}``).
    values : mapping, optional
        See :class:`Modeller`.
    """

    def __init__(
        self,
        solver: str,
        settings: Mapping[str, Any],
        values: Mapping[str, FloatArray] | None = None,
    ) -> None:
        import casadi

        super().__init__(values)
        self._ca = casadi
        self.opti = casadi.Opti("conic")
        self._cost: Any = 0
        self._solver = solver
        self._settings = {"print_time": False, "error_on_fail": False, **settings}

    def _parameter(self, size: int) -> Any:
        return self.opti.parameter(size)

    def _variable(self, size: int) -> Any:
        return self.opti.variable(size)

    def _equal(self, expr: Any) -> None:
        self.opti.subject_to(expr == 0)

    def box(self, expr: Any, lower: float | FloatArray, upper: float | FloatArray) -> None:
        """``opti.subject_to(opti.bounded(lower, expr, upper))``."""
        self.opti.subject_to(self.opti.bounded(lower, expr, upper))

    def _gate(self, switch: Any, expr: Any) -> Any:
        return switch * expr

    def squares(self, expr: Any, weights: float | FloatArray) -> None:
        """``sumsqr(sqrt(w) * expr)``."""
        self._cost = self._cost + self._ca.sumsqr(self._ca.DM(np.sqrt(weights)) * expr)

    def finish(self) -> None:
        """``opti.minimize`` and ``opti.solver``."""
        self.opti.minimize(self._cost)
        self.opti.solver(self._solver, self._settings)

    def set(self, values: Mapping[str, FloatArray]) -> None:
        """``opti.set_value`` for every parameter."""
        for name, parameter in self.parameters.items():
            self.opti.set_value(parameter, values[name])

    def solve(self) -> ModelSolution:
        """``opti.solve()``, then ``sol.value`` of every variable."""
        solution = self.opti.solve()
        stats = self.opti.stats()
        solved = bool(stats.get("success", False))
        values = (
            {name: np.atleast_1d(solution.value(v)) for name, v in self.variables.items()}
            if solved
            else {}
        )
        # Opti fills t_wall_solver and iter_count only for nlpsol plugins: 0 and -1 here.
        solver_time = float(stats.get("t_wall_solver", 0.0)) or float("nan")
        return ModelSolution(
            solved,
            values,
            solver_time,
            int(stats.get("iter_count", -1)),
            float(solution.value(self.opti.f)) if solved else float("nan"),
        )


#: A problem writer: declares a case's problem on a modeller.
Writer = Callable[[Modeller], None]
