"""The benchmark runner: replay a case's sequence of steps on every contender.

A :class:`Case` is one compiled problem (:class:`~hybrid_deepc.compile.CompiledQP`),
a sequence of :class:`Step` objects (parameter values by name and the encoded
mode schedule, recorded from a closed loop), the same problem written the
usual way (a :data:`~solvers_bench.modelling.Writer` and the map from a step to
its parameters) and the contenders to run. :func:`run_case` solves every step
once offline with the high-accuracy reference, then for each contender: set it
up (untimed), replay ``warmup`` steps (untimed), replay the whole sequence
timing each :meth:`Contender.step` (parameter update + solve + unpacking of
the decision variables), and scores every step against the reference
(:mod:`solvers_bench.metrics`).
"""

from __future__ import annotations

import gc
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.compile.sparse import CompiledQP
from solvers_bench.metrics import Tier, score_steps
from solvers_bench.modelling import Writer


@dataclass(frozen=True)
class Step:
    """One control step: parameter values by name (as ``MPCSolver.set`` takes them), schedule."""

    values: dict[str, FloatArray]
    codes: IntArray


@dataclass
class Case:
    """A benchmark case; see the module docstring.

    Attributes
    ----------
    name : str
        Case name in the JSON and the tables (``dapc``, ``dapc-horizon-40``, ...).
    description : str
        One line for the report.
    compiled : CompiledQP
    steps : list of Step
        The sequence replayed on every contender.
    writer : Writer
        The same problem written against :class:`~solvers_bench.modelling.Modeller`.
    parameters : callable
        Step -> the writer's parameter values.
    contenders : list of str
        Names in :data:`solvers_bench.contenders.CONTENDERS`.
    warmup : int
        Untimed steps replayed first.
    cold : bool
        Solve every step from a cold start (no warm start, steps shuffled).
    group : str
        Cases with the same group form one scaling curve or one plot panel.
    scale : float or None
        The scaling variable of the case (horizon, data length).
    extra : dict
        Case-level facts for the report (fit time, sequence composition, ...).
    """

    name: str
    description: str
    compiled: CompiledQP
    steps: list[Step]
    writer: Writer
    parameters: Callable[[Step], dict[str, FloatArray]]
    contenders: list[str]
    warmup: int = 20
    cold: bool = False
    group: str = ""
    scale: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Outcome:
    """What one timed :meth:`Contender.step` returned.

    Attributes
    ----------
    solved : bool
        The contender's own verdict.
    payload : object
        Whatever :meth:`Contender.decision_vector` needs (a vector, a dict).
    solver_time : float
        The solver's own reported time (s), NaN if not reported.
    iterations : int
    call_time : float
        Wall time (s) of the solver library's own update and solve calls,
        measured around them by the backend (NaN where not measured).
    """

    solved: bool
    payload: Any
    solver_time: float
    iterations: int
    call_time: float = float("nan")


class Contender(ABC):
    """One way of solving a case's problem at every step.

    Attributes
    ----------
    name : str
    family : str
        ``"hybrid_deepc"`` or ``"usual"`` (CVXPY, CasADi, rebuild).
    settings : dict
        Solver settings, reported with the results.
    max_steps : int or None
        At most this many timed steps for contenders too slow to replay all of
        them: the first ones of a sequential case (the warm start stays
        sequential), evenly spread over a cold one.
    """

    name: str = ""
    family: str = ""
    settings: dict[str, Any]
    max_steps: int | None = None

    @abstractmethod
    def prepare(self, case: Case) -> None:
        """Build and set up for ``case`` (untimed)."""

    @abstractmethod
    def step(self, step: Step) -> Outcome:
        """Update the parameters, solve and unpack the decision variables (timed)."""

    @abstractmethod
    def decision_vector(self, outcome: Outcome) -> FloatArray | None:
        """The compiled QP's decision vector of a solved outcome (untimed), else None."""


@dataclass
class Reference:
    """High-accuracy objectives of every step, the formulations' agreement, the fallbacks."""

    objective: FloatArray
    formulation_gap: float
    fallbacks: int = 0


def timed_steps(indices: Sequence[int], count: int | None, spread: bool) -> list[int]:
    """At most ``count`` of ``indices`` (all when None): the first ones, or evenly spread."""
    if count is None or count >= len(indices):
        return list(indices)
    if not spread:
        return list(indices[:count])
    picks = np.unique(np.linspace(0, len(indices) - 1, count).round().astype(int))
    return [indices[i] for i in picks]


def run_contender(
    case: Case, contender: Contender, reference: Reference, tier: Tier, seed: int
) -> dict[str, Any]:
    """Set up, warm up, replay and score one contender; one result row."""
    order = list(range(len(case.steps)))
    if case.cold:
        order = list(np.random.default_rng(seed).permutation(order))
    order = timed_steps(order, contender.max_steps, spread=case.cold)
    start = time.perf_counter()
    contender.prepare(case)
    setup_s = time.perf_counter() - start
    for step in case.steps[: min(case.warmup, len(order))]:
        contender.step(step)
    outcomes: list[Outcome] = []
    wall = np.empty(len(order))
    gc.collect()
    for position, index in enumerate(order):
        step = case.steps[index]
        begin = time.perf_counter()
        outcome = contender.step(step)
        wall[position] = time.perf_counter() - begin
        outcomes.append(outcome)
    vectors = [contender.decision_vector(outcome) for outcome in outcomes]
    scores = score_steps(
        case.compiled,
        [case.steps[i] for i in order],
        vectors,
        [reference.objective[i] for i in order],
        tier,
    )
    solver = np.array([outcome.solver_time for outcome in outcomes])
    call = np.array([outcome.call_time for outcome in outcomes])
    claimed = np.array([outcome.solved for outcome in outcomes])
    return {
        "case": case.name,
        "contender": contender.name,
        "family": contender.family,
        "settings": contender.settings,
        "steps": len(order),
        "setup_ms": setup_s * 1e3,
        "wall_s": wall,
        "solver_s": solver,
        "call_s": call,
        "iterations": float(np.median([outcome.iterations for outcome in outcomes])),
        "claimed_rate": float(claimed.mean()),
        **scores,
    }


def run_case(
    case: Case,
    contenders: Sequence[Contender],
    reference: Callable[[Case], Reference],
    tier: Tier,
    seed: int = 0,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Every contender on ``case``, against ``reference(case)``; one row each."""
    solved_reference = reference(case)
    case.extra["reference_fallbacks"] = solved_reference.fallbacks
    case.extra["formulation_gap"] = solved_reference.formulation_gap
    rows = []
    bar = tqdm(contenders, desc=case.name, unit="contender", disable=not progress, leave=False)
    for contender in bar:
        bar.set_postfix_str(contender.name)
        rows.append(run_contender(case, contender, solved_reference, tier, seed))
    return rows
