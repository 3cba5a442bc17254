"""The benchmark runner: replay a case's sequence of steps on every contender.

A :class:`Case` is one compiled problem (:class:`~hybrid_deepc.compile.CompiledQP`),
a sequence of :class:`Step` objects (parameter values by name and the encoded
mode schedule, recorded from a closed loop), the same problem written the
usual way (a :data:`~solvers_bench.modelling.Writer` and the map from a step to
its parameters) and the contenders to run. :func:`run_case` solves every step
once offline with the high-accuracy reference, then for each contender: set it
up (untimed), replay ``warmup`` steps (untimed), replay the whole sequence
timing each :meth:`Contender.step` (parameter update + solve + unpacking of
the decision variables; the contenders take turns step by step,
:func:`run_contenders`), and scores every step against the reference
(:mod:`solvers_bench.metrics`).
"""

from __future__ import annotations

import gc
import math
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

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
    readout : str
        The signal a loop reads after every solve (``"u"`` for a controller);
        the compiled and hand-written contenders read it inside the timed step
        and the whole decision vector after it. Empty: the whole vector, timed.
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
    readout: str = ""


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
    anchors : str
        For a hand-written anchor, the hybrid_deepc contender it measures
        (compared in the report: p50 ratio, answer differences).
    max_steps : int or None
        At most this many timed steps for contenders too slow to replay all of
        them: the first ones of a sequential case (the warm start stays
        sequential), evenly spread over a cold one.
    """

    name: str = ""
    family: str = ""
    settings: dict[str, Any]
    max_steps: int | None = None
    anchors: str = ""

    @abstractmethod
    def prepare(self, case: Case) -> None:
        """Build and set up for ``case`` (untimed)."""

    @abstractmethod
    def step(self, step: Step) -> Outcome:
        """Update the parameters, solve and unpack the decision variables (timed)."""

    @abstractmethod
    def decision_vector(self, outcome: Outcome) -> FloatArray | None:
        """The compiled QP's decision vector of a solved outcome (untimed), else None."""

    def readout(self, outcome: Outcome) -> FloatArray | None:
        """The case's read-out signal as the timed step read it (None where not read)."""
        return None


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


def _replay_order(case: Case, contender: Contender, seed: int) -> list[int]:
    """The step indices ``contender`` replays timed, in order."""
    order = list(range(len(case.steps)))
    if case.cold:
        order = list(np.random.default_rng(seed).permutation(order))
    return timed_steps(order, contender.max_steps, spread=case.cold)


def run_contenders(
    case: Case, contenders: Sequence[Contender], reference: Reference, tier: Tier, seed: int
) -> list[dict[str, Any]]:
    """Set up, warm up, replay interleaved and score the contenders; one result row each.

    The timed replays are interleaved: in round ``r`` every contender that
    has an ``r``-th step solves it, in an order drawn afresh each round
    (seeded by ``seed``), so that a load on the machine stretches every
    contender alike and the ratios between them hold. The order is shuffled,
    not rotated: under a rotation every contender always follows the same
    one, and a step after a CasADi or CVXPY step finds the CPU caches
    emptied (measured: the same solver code 57 us after another DAQP step,
    123 us after ``casadi:osqp``), so a fixed neighbour, not the code, set
    the ratios. Each contender keeps its own state (its solver, its warm
    start), so its sequence is what it would be alone.
    """
    orders = [_replay_order(case, contender, seed) for contender in contenders]
    setup_ms = []
    for contender, order in zip(contenders, orders, strict=True):
        start = time.perf_counter()
        contender.prepare(case)
        setup_ms.append((time.perf_counter() - start) * 1e3)
        for step in case.steps[: min(case.warmup, len(order))]:
            contender.step(step)
    outcomes: list[list[Outcome]] = [[] for _ in contenders]
    walls = [np.empty(len(order)) for order in orders]
    count = len(contenders)
    gc.collect()
    turns = np.random.default_rng(seed)
    for position in range(max((len(order) for order in orders), default=0)):
        for which in turns.permutation(count).tolist():
            if position >= len(orders[which]):
                continue
            step = case.steps[orders[which][position]]
            begin = time.perf_counter()
            outcome = contenders[which].step(step)
            walls[which][position] = time.perf_counter() - begin
            outcomes[which].append(outcome)
    rows = []
    for contender, order, wall, found, setup in zip(
        contenders, orders, walls, outcomes, setup_ms, strict=True
    ):
        vectors = [contender.decision_vector(outcome) for outcome in found]
        scores = score_steps(
            case.compiled,
            [case.steps[i] for i in order],
            vectors,
            [reference.objective[i] for i in order],
            tier,
        )
        rows.append(
            {
                "case": case.name,
                "contender": contender.name,
                "family": contender.family,
                "settings": contender.settings,
                "steps": len(order),
                "setup_ms": setup,
                "wall_s": wall,
                "solver_s": np.array([outcome.solver_time for outcome in found]),
                "call_s": np.array([outcome.call_time for outcome in found]),
                "iterations": float(np.median([outcome.iterations for outcome in found])),
                "claimed_rate": float(np.mean([outcome.solved for outcome in found])),
                "readouts": [contender.readout(outcome) for outcome in found],
                "vectors": vectors,
                **scores,
            }
        )
    return rows


def compare_anchors(rows: Sequence[dict[str, Any]], anchors: dict[str, str]) -> None:
    """Add to each anchor's row its counterpart, the p50 ratio and the largest answer differences.

    Parameters
    ----------
    rows : list of dict
        One case's rows (:func:`run_contenders`), modified in place.
    anchors : dict of str to str
        Anchor name -> the contender it measures (``"hand:daqp"`` ->
        ``"hd:daqp/condensed"``).
    """
    by_name = {row["contender"]: row for row in rows}
    for anchor, measured in anchors.items():
        if anchor not in by_name or measured not in by_name:
            continue
        hand, hd = by_name[anchor], by_name[measured]
        both = [
            (a, b)
            for a, b in zip(hand["readouts"], hd["readouts"], strict=True)
            if a is not None and b is not None
        ]
        vectors = [
            (a, b)
            for a, b in zip(hand["vectors"], hd["vectors"], strict=True)
            if a is not None and b is not None
        ]
        hand["anchors"] = measured
        hand["anchor_ratio"] = float(np.median(hd["wall_s"]) / np.median(hand["wall_s"]))
        hand["anchor_readout_diff"] = max(
            (float(np.max(np.abs(a - b), initial=0.0)) for a, b in both), default=math.nan
        )
        hand["anchor_x_diff"] = max(
            (float(np.max(np.abs(a - b), initial=0.0)) for a, b in vectors), default=math.nan
        )
        hand["anchor_compared"] = len(both)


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
    if progress:
        print(f"{case.name}: {len(contenders)} contenders, interleaved", file=sys.stderr)
    rows = run_contenders(case, contenders, solved_reference, tier, seed)
    compare_anchors(rows, {c.name: c.anchors for c in contenders if c.anchors})
    return rows
