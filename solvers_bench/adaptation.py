"""``bench --case adapt``: the cost of online adaptation on the PogoX DAPC.

On the recorded DAPC loop of the ``dapc`` case (horizon 20, ``t_ini`` 30,
:func:`solvers_bench.cases.dapc.record`) and the mattress interaction data:

* **Gram update**: one sample of ``(z - z_nominal, zdot, F)`` into a
  :class:`~hybrid_deepc.predictors.adaptation.GuardedRefit` of the DAPC's
  data transition matrix (residual gate, held set, Gram sums with forgetting),
  timed per call over the interaction samples;
* **model refresh**: :meth:`GuardedRefit.refresh
  <hybrid_deepc.predictors.adaptation.GuardedRefit.refresh>` (the refit from
  the sums, its conditioning and the held-out test);
* **solver refresh**: :meth:`MPCSolver.update_predictor
  <hybrid_deepc.control.MPCSolver.update_predictor>` with a refitted predictor
  on a DAQP condensed solver that has prepared every schedule of the
  recording (each condensed again from its basis, a rank-r correction, and
  its backend set up like the old one, in the call); the same with
  ``new_schedules="background"`` (the call, and the call until the worker
  has condensed every schedule again); for comparison OSQP sparse (matrix
  values in place).

Goals (the adaptation issue): Gram update p95 < 0.2 ms, refresh of all
prepared DAPC schedules < 20 ms p95 (DAQP condensed).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_deepc import MPCSolver
from hybrid_deepc.control.solver import Form
from hybrid_deepc.predictors.adaptation import GuardedRefit
from hybrid_deepc.threads import single_blas_thread
from hybrid_deepc.timing import percentiles
from problems.pogox.data.collect import ensure_dataset
from problems.pogox.data.interaction import interaction_trajectories
from problems.pogox.robot.terrains import make_terrain
from solvers_bench.cases.dapc import TERRAIN, record

GRAM_GOAL_MS = 0.2
REFRESH_GOAL_MS = 20.0
#: The solvers whose refresh is timed (backend, form, new schedules condensed in the background).
SOLVERS: list[tuple[str, Form, bool]] = [
    ("daqp", "condensed", False),
    ("daqp", "condensed", True),
    ("osqp", "sparse", False),
]


def _timed(function: Callable[[], object], repeats: int) -> dict[str, float]:
    """p50, p95, max (ms) of ``repeats`` calls after one untimed call."""
    function()
    durations = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        durations.append(time.perf_counter() - start)
    return percentiles(np.asarray(durations) * 1e3)


def measure_adaptation(out: Path, quick: bool) -> list[dict[str, Any]]:
    """The entries of the ``adapt`` case (one per measurement), timings in ms.

    BLAS runs on one thread, as in the other cases.
    """
    with single_blas_thread():
        return _measure(out, quick)


def _measure(out: Path, quick: bool) -> list[dict[str, Any]]:
    recording = record(20, 1 if quick else 3, out)
    predictor = recording.predictor
    trajectories = interaction_trajectories(ensure_dataset(make_terrain(TERRAIN), progress=False))
    u = np.vstack([item.u for item in trajectories])
    y = np.vstack([item.y for item in trajectories])
    samples = min(u.shape[0], 1000 if quick else 4000)

    refit = GuardedRefit(predictor, forgetting=0.999, held=100)
    durations = np.empty(samples)
    for k in range(samples):
        start = time.perf_counter()
        refit.add(u[k : k + 1], y[k : k + 1])
        durations[k] = time.perf_counter() - start
    first = predictor.sample_depth - 1  # the first sample that completes a column
    gram = percentiles(durations[first:] * 1e3)
    entries: list[dict[str, Any]] = [
        {
            "case": "adapt",
            "contender": "gram-update",
            **{f"{key}_ms": value for key, value in gram.items()},
            "samples": samples - first,
            "accepted": refit.counts["accepted samples"],
            "rejected": refit.counts["rejected samples"],
            "goal_ms": GRAM_GOAL_MS,
        }
    ]
    model = _timed(refit.refresh, 10 if quick else 30)
    entries.append(
        {"case": "adapt", "contender": "model-refresh", **{f"{k}_ms": v for k, v in model.items()}}
    )

    candidate = refit.refresh().candidate  # the refit from the sums, accepted or not
    if candidate is None:
        raise RuntimeError("the refit of the interaction samples could not be solved")
    fits = [candidate, predictor]  # the solver alternates between the two
    schedules = list({step.codes.tobytes(): step.codes for step in recording.steps}.values())
    repeats = 5 if quick else 20
    for name, form, background in SOLVERS:
        solver = MPCSolver(
            recording.compiled,
            name,
            form,
            max_cached_schedules=256,
            new_schedules="background" if background else "wait",
        )
        solver.set(recording.steps[0].values)
        solver.prepare(schedules)
        turns = iter(range(10**9))

        def refresh(s: MPCSolver = solver, turn: Iterator[int] = turns) -> None:
            s.update_predictor("ground", fits[next(turn) % 2])

        label = f"solver-refresh hd:{name}/{form}" + (" background" if background else "")
        timed = {label: _timed(refresh, repeats)}
        if background:

            def condensed(s: MPCSolver = solver) -> None:
                refresh(s)
                s.wait_for_schedules()

            timed[f"{label}, until condensed"] = _timed(condensed, repeats)
        for contender, summary in timed.items():
            entries.append(
                {
                    "case": "adapt",
                    "contender": contender,
                    **{f"{key}_ms": value for key, value in summary.items()},
                    "schedules": len(schedules),
                    "goal_ms": REFRESH_GOAL_MS if name == "daqp" else None,
                }
            )
    return entries


def adapt_markdown(entries: list[dict[str, Any]]) -> str:
    """The ``adapt`` section of the report."""
    lines = [
        "## adapt: online adaptation of the PogoX DAPC (horizon 20, t_ini 30)",
        "",
        "| measurement | p50 ms | p95 ms | max ms | goal (p95) | facts |",
        "|---|---|---|---|---|---|",
    ]
    for entry in entries:
        goal = entry.get("goal_ms")
        verdict = (
            ""
            if goal is None
            else f"< {goal:g} ms: {'met' if entry['p95_ms'] < goal else 'NOT met'}"
        )
        facts = ", ".join(
            f"{key} {entry[key]}"
            for key in ("samples", "accepted", "rejected", "schedules")
            if key in entry
        )
        lines.append(
            f"| {entry['contender']} | {entry['p50_ms']:.3f} | {entry['p95_ms']:.3f} | "
            f"{entry['max_ms']:.3f} | {verdict} | {facts} |"
        )
    return "\n".join(lines)
