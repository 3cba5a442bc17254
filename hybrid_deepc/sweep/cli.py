"""``hybrid-deepc sweep``: a grid of command cells on Ray or serially, and its report.

::

    hybrid-deepc sweep [--spec FILE.toml] [--grid KEY=V1,V2,...]... [--backend ray|serial]
                       [--num-cpus N] [--address ADDR] [--out DIR] [--force] [--dry-run]
                       [--json] -- COMMAND [ARGS]
    hybrid-deepc sweep report DIR [--metric NAME]... [--by AXIS] [--against AXIS]
                       [--baseline VALUE] [--no-plots]

Exit status: 0 when every cell is ok, 1 when some cell is an error row, 130
after Ctrl-C (the finished rows are kept; the same command finishes the rest).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hybrid_deepc.sweep.backends import make_backend
from hybrid_deepc.sweep.engine import plan_sweep, run_sweep
from hybrid_deepc.sweep.grid import build_spec
from hybrid_deepc.sweep.report import make_report
from hybrid_deepc.sweep.store import ResultStore

INTERRUPTED = 130
RERUN = "interrupted: rerun the same command to finish the sweep"


def dry_run(args: argparse.Namespace) -> int:
    """List the cells (to run or finished) and the shared work, run nothing."""
    spec = build_spec(args.spec, args.grid, args.command)
    store = ResultStore(args.out)
    plan = plan_sweep(spec, store, args.force)
    pending = {planned.cell.key for planned in plan.to_run}
    cells = spec.cells()
    if args.json:
        listing = [
            {"cell": cell.key, **cell.axes, "repeat": cell.repeat, "command": list(cell.command)}
            | {"finished": cell.key not in pending}
            for cell in cells
        ]
        print(json.dumps(listing))
        return 0
    for cell in cells:
        state = "run " if cell.key in pending else "done"
        print(f"{state} {cell.key} {cell.label()}: hybrid-deepc {' '.join(cell.command)}")
    for stage, works in enumerate(plan.shared):
        for work in works:
            print(f"shared work (stage {stage}): {work.description} -> {work.target}")
    print(f"{len(cells)} cells, {len(pending)} to run, {len(plan.skipped)} finished")
    return 0


def sweep(args: argparse.Namespace) -> int:
    """Handler of ``hybrid-deepc sweep``."""
    if args.command[:1] == ["--"]:
        args.command = args.command[1:]
    if args.command[:1] == ["report"]:
        return report(report_parser().parse_args(args.command[1:]))
    if args.dry_run:
        return dry_run(args)
    spec = build_spec(args.spec, args.grid, args.command)
    try:  # Ctrl-C before the cells, or as they end, as Ctrl-C among them
        backend = make_backend(args.backend, args.address, args.num_cpus, args.ray_temp_dir)
        try:
            outcome = run_sweep(spec, args.out, backend, args.force, progress=not args.no_progress)
        finally:
            backend.close()
    except KeyboardInterrupt:
        print(RERUN, file=sys.stderr)
        return INTERRUPTED
    if args.json:
        print(json.dumps(outcome.rows))
    total = len(spec.cells())
    print(
        f"sweep: {outcome.ran} cells run, {outcome.skipped} finished before, "
        f"{len(outcome.rows)} of {total} rows in {Path(args.out) / 'results.parquet'} "
        f"({outcome.wall_s:.1f} s on {backend.name})",
        file=sys.stderr,
    )
    for error in outcome.errors:
        print(f"error row {error}", file=sys.stderr)
    if outcome.interrupted:
        print(RERUN, file=sys.stderr)
        return INTERRUPTED
    return 1 if outcome.errors else 0


def report(args: argparse.Namespace) -> int:
    """Handler of ``hybrid-deepc sweep report``."""
    result = make_report(
        args.folder, args.metric, args.by, args.against, args.baseline, not args.no_plots
    )
    print(result.text)
    if result.plots:
        print(f"plots: {', '.join(map(str, result.plots))}")
    return 0


def report_parser() -> argparse.ArgumentParser:
    """The options of ``hybrid-deepc sweep report``."""
    parser = argparse.ArgumentParser(
        prog="hybrid-deepc sweep report", description="grouped medians, ratios and plots"
    )
    parser.add_argument("folder", help="the sweep's --out folder")
    parser.add_argument(
        "--metric",
        action="append",
        default=[],
        help="column to report (repeatable; default: "
        "wall_s and every top-level numeric metric that varies)",
    )
    parser.add_argument("--by", help="axis to group by (default the first)")
    parser.add_argument("--against", help="second axis of the heatmaps (default the next)")
    parser.add_argument("--baseline", help="value of --by the ratios divide by (default first)")
    parser.add_argument("--no-plots", action="store_true", help="text only")
    return parser


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` command (entry point of ``hybrid_deepc.commands``)."""
    parser = subparsers.add_parser(
        "sweep",
        help="run a grid of command cells on Ray (or serially) into one result table; "
        "'sweep report DIR' reports one",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--spec", type=Path, help="TOML spec file: command, [axes], repeats")
    parser.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="an axis: option --KEY of the command takes each value (repeatable)",
    )
    parser.add_argument("--backend", choices=("ray", "serial"), default="ray")
    parser.add_argument("--num-cpus", type=int, help="CPUs of the local Ray (default all cores)")
    parser.add_argument(
        "--address", help="join a running Ray cluster: auto, or ray://host:port (default: local)"
    )
    parser.add_argument(
        "--ray-temp-dir", type=Path, help="session folder of the local Ray (a short path)"
    )
    parser.add_argument("--out", default="runs/sweep", help="results folder (default runs/sweep)")
    parser.add_argument("--force", action="store_true", help="rerun the finished cells too")
    parser.add_argument("--dry-run", action="store_true", help="list the cells, run nothing")
    parser.add_argument("--json", action="store_true", help="print the rows as a JSON list")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "command", nargs=argparse.REMAINDER, help="-- COMMAND [ARGS]: the hybrid-deepc command"
    )
    parser.set_defaults(handler=sweep)
