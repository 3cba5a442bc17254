"""Soak benchmark: one long PogoX closed loop, its memory and its step times early and late.

``hybrid-deepc bench-soak`` runs ``pogox run`` (the same options; by default
950 hop cycles, about 205k control steps of the DAPC with the MHE on the
MuJoCo mattress) and reports what a long run must keep steady: the steps
made, the resident memory at the start and the end of the loop and its
growth, the step-time percentiles over the whole run and over its first and
last tenth, the steps over the control period, the steps with a non-finite
value, the fallbacks, the apex garbage collections, the wall time and the
load average of the machine (a loaded machine's step times are not a quiet
one's). Every figure is the run's own (:mod:`problems.pogox.control.metrics`
and :func:`problems.pogox.control.loop.run_closed_loop`); this module only
selects them. The report is printed and written to ``soak.json`` in
``--out`` (default ``runs/bench/soak``), next to the run's log.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

from hybrid_deepc.io import atomic_write
from problems.pogox.commands.run import add_run_arguments, execute, summary
from solvers_bench.commands import BENCH_SOAK

#: Cycles of a soak by default: 950 hops of about 1.08 s at 200 Hz, over 200k steps.
SOAK_CYCLES = 950

#: The run's figures the soak reports (keys of ``pogox run --json``).
REPORTED = (
    "controller",
    "solver",
    "estimator",
    "plant",
    "terrain",
    "cycles",
    "steps",
    "rss_mb",
    "solve_ms",
    "step_ms_first_tenth",
    "step_ms_last_tenth",
    "steps_over_period",
    "nonfinite_steps",
    "fallbacks",
    "fell",
    "gc",
)


def soak_report(
    run: dict[str, Any], wall_s: float, load_start: tuple[float, ...]
) -> dict[str, Any]:
    """The soak's report from the JSON object of the run (:func:`summary`).

    Parameters
    ----------
    run : dict
        The run's JSON object.
    wall_s : float
        Wall time of the whole command (s), data and plan preparation included.
    load_start : tuple of float
        ``os.getloadavg()`` before the run (1, 5 and 15 minutes).
    """
    return {key: run[key] for key in REPORTED} | {
        "rss_growth_mb": run["rss_mb"]["end"] - run["rss_mb"]["start"],
        "wall_s": wall_s,
        "load_average": {"start": list(load_start), "end": list(os.getloadavg())},
    }


def table(report: dict[str, Any]) -> str:
    """The report as a short markdown table (ms, MB)."""
    rows = ["| figure | value |", "|---|---|"]
    rss = report["rss_mb"]
    rows.append(f"| steps | {report['steps']} |")
    rows.append(
        f"| RSS start / end / growth (MB) | {rss['start']:.2f} / {rss['end']:.2f} / "
        f"{report['rss_growth_mb']:+.2f} |"
    )
    for key, name in (
        ("solve_ms", "step"),
        ("step_ms_first_tenth", "step, first tenth"),
        ("step_ms_last_tenth", "step, last tenth"),
    ):
        tail = report[key]
        rows.append(
            f"| {name} p50 / p99 / p99.9 / max (ms) | {tail['p50']:.3f} / {tail['p99']:.3f} / "
            f"{tail['p99.9']:.3f} / {tail['max']:.3f} |"
        )
    for key in ("steps_over_period", "nonfinite_steps", "fallbacks", "fell", "gc"):
        rows.append(f"| {key} | {report[key]} |")
    load = report["load_average"]
    rows.append(f"| load average start / end | {load['start']} / {load['end']} |")
    rows.append(f"| wall time (s) | {report['wall_s']:.0f} |")
    return "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    """Run the soak, print and save its report."""
    load_start, start = os.getloadavg(), time.perf_counter()
    result, _, out = execute(args)
    report = soak_report(summary(result), time.perf_counter() - start, load_start)
    atomic_write(Path(out) / "soak.json", json.dumps(report, indent=2))
    print(json.dumps(report) if args.json else f"{table(report)}\n\nreport: {out / 'soak.json'}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench-soak`` subcommand."""
    parser = subparsers.add_parser("bench-soak", help=BENCH_SOAK.help)
    add_run_arguments(parser)
    parser.set_defaults(handler=run, cycles=SOAK_CYCLES, out="runs/bench/soak")
