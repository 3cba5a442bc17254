"""``hybrid-deepc bench`` (and ``python -m solvers_bench``): every case, every contender.

Cases (``--case``; all by default, all but ``deepc`` with ``--quick``):
``dapc`` (the PogoX DAPC over a recorded closed loop, sequential and
warm-started), ``dapc-cold`` (the same steps, cold), ``horizon`` (horizons
10-80), ``data`` (data lengths 1k-100k), ``deepc`` (classic DeePC on the
four-tank system) and ``mhe`` (the PogoX MHE); see :mod:`solvers_bench.cases`.
``adapt`` (online adaptation of the DAPC: per-sample Gram update, model
refresh, refresh of every prepared schedule; :mod:`solvers_bench.adaptation`)
runs only when ``--case`` names it.
Prints a markdown table per case and the goals, and writes ``bench.md``,
``bench.json`` and ``bench.png`` to ``--out``. ``--json`` prints the JSON
entries instead of the tables.

BLAS runs on one thread during the run (the contenders' dense products are
small; extra threads only contend for a shared machine's cores).
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from hybrid_deepc.threads import single_blas_thread
from solvers_bench.adaptation import adapt_markdown, measure_adaptation
from solvers_bench.cases import CASES, QUICK_CASES, Options
from solvers_bench.commands import BENCH
from solvers_bench.contenders import make_contender
from solvers_bench.metrics import Tier
from solvers_bench.reference import high_accuracy_reference, shared_references
from solvers_bench.report import summarise, write_outputs
from solvers_bench.runner import Case, run_case


def measure(args: argparse.Namespace, tier: Tier) -> tuple[list[Case], list[dict[str, Any]]]:
    """Build the cases ``args`` name and run every contender: the cases and the result rows."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    options = Options(quick=args.quick, out=out, seed=args.seed)
    names = _solver_cases(args)
    reference = shared_references(high_accuracy_reference)
    cases, rows = [], []
    with single_blas_thread():
        for name in tqdm(names, desc="bench", unit="case", disable=args.json):
            for case in CASES[name](options):
                contenders = [make_contender(contender) for contender in case.contenders]
                rows += run_case(case, contenders, reference, tier, args.seed, not args.json)
                cases.append(case)
    return cases, rows


def _solver_cases(args: argparse.Namespace) -> list[str]:
    """The contender cases ``args`` name (all by default; ``adapt`` is no such case)."""
    if args.case:
        return [name for name in args.case if name in CASES]
    return QUICK_CASES if args.quick else list(CASES)


def sweep_cell(options: Sequence[str]) -> dict[str, object]:
    """One ``bench`` cell of a sweep: the JSON entries by case and contender (no report files).

    ``{"dapc": {"daqp-compiled": {"p50_us": ...}}}``: the sweep's row has a
    column per case, contender and key (``dapc.daqp-compiled.p50_us``).
    """
    parser = argparse.ArgumentParser(prog="hybrid-deepc bench")
    add_arguments(parser)
    args = parser.parse_args([*options, "--json"])
    cases, rows = measure(args, Tier())
    metrics: dict[str, dict[str, object]] = {}
    for entry in summarise(rows, cases):
        fields = {k: v for k, v in entry.items() if k not in ("case", "contender")}
        metrics.setdefault(entry["case"], {})[entry["contender"]] = fields
    return dict(metrics)


def run(args: argparse.Namespace) -> int:
    """Build the cases, run every contender, report."""
    import json
    import os

    start = time.perf_counter()
    out = Path(args.out)
    tier = Tier()
    names = _solver_cases(args)
    cases, rows = measure(args, tier) if names else ([], [])
    adapt = "adapt" in (args.case or [])
    adapt_entries = measure_adaptation(out, args.quick) if adapt else []
    elapsed = time.perf_counter() - start
    not_run = [
        name for name in [*CASES, "adapt"] if name not in names and not (adapt and name == "adapt")
    ]
    header = (
        f"# solvers_bench{' (--quick)' if args.quick else ''}\n\n"
        + (f"Cases not run: {', '.join(not_run)} (--case names them). " if not_run else "")
        + f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}; load average at the end "
        f"{', '.join(f'{value:.1f}' for value in os.getloadavg())}; {elapsed:.0f} s. "
        f"Success: solved and residuals under the '{tier.name}' tier "
        f"(primal {tier.primal:g}, dual {tier.dual:g}, gap {tier.gap:g}); objective error against "
        "CVXPY + Clarabel at 1e-10 on the independent formulation."
    )
    entries, text = write_outputs(out, cases, rows, header, adapt_entries, adapt_markdown)
    if args.json:
        print(json.dumps(entries))
    else:
        print(text)
        plotted = f"  plot: {out / 'bench.png'}" if cases else ""
        print(f"\nreport: {out / 'bench.md'}  json: {out / 'bench.json'}{plotted}")
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the benchmark."""
    parser.add_argument("--quick", action="store_true", help="short run (< 60 s), CI smoke test")
    parser.add_argument(
        "--case",
        action="append",
        choices=[*CASES, "adapt"],
        help="case to run (repeat; default all but adapt)",
    )
    parser.add_argument("--json", action="store_true", help="print the JSON entries")
    parser.add_argument("--out", default="runs/bench", help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="seed of noise and shuffling")
    parser.set_defaults(handler=run)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand."""
    add_arguments(subparsers.add_parser("bench", help=BENCH.help))
