"""``hybrid-deepc pogox study``: the evidence table over terrains, apexes and noise seeds.

The cells (a terrain, an apex and a noise seed each: :func:`study_cell`) run
on the sweep engine (:func:`hybrid_deepc.sweep.engine.run_sweep`), serially by
default (``--backend serial``, as one process) or on Ray (``--backend ray``
with ``--num-cpus`` and ``--address``, as ``hybrid-deepc sweep``); the shared
work, a terrain's dataset and the DAMP and spring-damper plans of each
terrain and apex, is made once before the cells. See
:mod:`problems.pogox.checks.study` for what is measured.

``--out`` (default ``runs/pogox-study``) is the sweep's results folder
(``sweep.json``, ``rows/``, ``results.parquet`` and ``results.csv``: one row
per cell with its runs' own metrics) and holds the study's outputs:
``cells.csv`` (every cell, comparison and metric), ``table.csv`` and
``table.md`` (seeds pooled per terrain and apex), ``ratios.png`` (a heatmap
of the pooled ratios), ``runs.csv`` (each run's own metrics: fell,
fallbacks, ...) and ``ground_law.csv`` (per terrain and apex, how far the leg
force in the runs' contacts is from an affine law:
:mod:`problems.pogox.checks.ground_law`). Each cell's folder
``cells/<key>`` keeps its runs' logs and the saved cell
(:func:`~problems.pogox.checks.study.save_cell`), read back for the tables.

Resumable as any sweep: the same command into the same ``--out`` runs only
the cells without a finished row (a study cut short goes on where it stopped,
a table over more seeds runs only the new cells), ``--force`` runs them all
again. A finished cell does not know the code that ran it: after a change to
the controllers, the plans or the plant, study into a new ``--out`` or with
``--force``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hybrid_deepc.sweep.backends import make_backend
from hybrid_deepc.sweep.cells import CellCommand
from hybrid_deepc.sweep.engine import SweepOutcome, run_sweep
from hybrid_deepc.sweep.grid import Cell, SweepSpec
from hybrid_deepc.sweep.shared import SharedWork
from hybrid_deepc.sweep.store import ResultStore
from problems.pogox.checks.ground_law import ground_law
from problems.pogox.checks.study import (
    RUNS,
    Hops,
    comparison_rows,
    load_cell,
    merge,
    save_cell,
    split_hops,
    write_csv,
)
from problems.pogox.commands import run as run_command
from problems.pogox.control.recorder import read_log
from problems.pogox.robot.params import SimulationParams
from problems.pogox.types import PogoXError, Record

TERRAINS = ("mattress", "air-mattress", "flex")
APEXES = (1.0, 1.3, 1.6)
SEEDS = (0, 1, 2, 3)
#: The metrics of the markdown table: (comparison, metric).
TABLE = (
    ("same-plan", "force_prediction"),
    ("pipeline", "height"),
    ("same-plan", "height"),
    ("pipeline", "apex_error"),
    ("pipeline", "thrust_effort"),
    ("same-mpc", "height"),
)
#: The goals of the evidence: (comparison, metric, the largest ratio that meets it).
GOALS = (
    ("same-plan", "force_prediction", 0.5),
    ("pipeline", "height", 0.5),
    ("same-plan", "height", 1.1),
)


def verdict(row: Record, bound: float) -> str:
    """Whether a ratio row meets a goal of at most ``bound``.

    ``yes`` when its whole 95 % interval is at most ``bound``, ``no`` when all
    of it is above, ``open`` when the interval holds ``bound``.
    """
    if float(row["ratio_high"]) <= bound:
        return "yes"
    return "no" if float(row["ratio_low"]) > bound else "open"


#: The words of a study cell's command (the sweep's command; not a command of the CLI).
CELL_WORDS = ("pogox", "study")
#: A study cell as the sweep engine runs it (:func:`sweep_cell`, :func:`sweep_shared`).
STUDY_CELL = CellCommand("problems.pogox.commands.study", "sweep_cell", "sweep_shared", "pogox")


def study_cell(
    terrain: str,
    apex: float,
    seed: int,
    cycles: int,
    folder: Path,
    data: str | None = None,
    plan: str | None = None,
) -> tuple[dict[tuple[str, str], Hops], list[Record]]:
    """The three runs of one cell: their hops and their own metrics.

    Every option but the terrain, apex, noise seed and cycles (and the
    dataset and plan folders, when given) is at ``pogox compare``'s default
    (MHE, sensor noise on); the dataset and the plans are collected and
    planned when not cached. The runs' logs and the cell
    (:func:`~problems.pogox.checks.study.save_cell`) are saved in ``folder``.
    """
    parser = argparse.ArgumentParser()
    run_command.register_compare(parser.add_subparsers())
    options = compare_options(terrain, apex, seed, cycles, data, plan)
    args = parser.parse_args(["compare", *options, "--json", "--out", str(folder)])
    references, models, folder = run_command.prepare(args)
    dt = SimulationParams().dt
    hops, reports = {}, []
    for plan_name, controller in RUNS:
        reference = references[plan_name]
        result = run_command.run_one(controller, args, reference, models, folder, plan_name)
        hops[(plan_name, controller)] = split_hops(
            result.samples, apex, reference.touchdown_time, dt
        )
        reports.append(
            {"terrain": terrain, "apex": apex, "seed": seed}
            | {k: v for k, v in run_command.summary(result).items() if k != "solve_ms"}
        )
    save_cell(folder, cell_settings(terrain, apex, seed, cycles), hops, reports)
    return hops, reports


def cell_settings(terrain: str, apex: float, seed: int, cycles: int) -> dict[str, object]:
    """What a saved cell is checked against when it is read back."""
    return {"terrain": terrain, "apex": apex, "seed": seed, "cycles": cycles}


def compare_options(
    terrain: str, apex: float, seed: int, cycles: int, data: str | None, plan: str | None
) -> list[str]:
    """The ``pogox compare`` (and ``pogox run``) options of a cell's runs."""
    options = ["--terrain", terrain, "--apex", str(apex), "--noise", "--seed", str(seed)]
    options += ["--cycles", str(cycles)]
    options += ["--data", data] if data else []
    return options + (["--plan", plan] if plan else [])


def cell_parser() -> argparse.ArgumentParser:
    """The options of one study cell (the words after :data:`CELL_WORDS`)."""
    parser = argparse.ArgumentParser(prog="hybrid-deepc pogox study (cell)")
    parser.add_argument("--terrain", required=True, choices=TERRAINS)
    parser.add_argument("--apex", type=float, required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--cycles", type=int, required=True)
    parser.add_argument("--data")
    parser.add_argument("--plan")
    parser.add_argument("--out", type=Path, required=True, help="the cell's own folder")
    return parser


def sweep_cell(options: Sequence[str]) -> dict[str, object]:
    """One study cell as a sweep runs it: each run's own metrics, by ``plan/controller``."""
    args = cell_parser().parse_args(options)
    _, reports = study_cell(
        args.terrain, args.apex, args.seed, args.cycles, args.out, args.data, args.plan
    )
    axes = ("terrain", "apex", "seed")
    return {
        f"{report['plan']}/{report['controller']}": {
            k: v for k, v in report.items() if k not in axes
        }
        for report in reports
    }


def sweep_shared(options: Sequence[str]) -> list[SharedWork]:
    """What a study cell needs made first: those of a ``pogox run`` on its terrain and apex."""
    from problems.pogox.sweep import run_shared  # it imports this package's commands

    args = cell_parser().parse_args([*options, "--out", "."])
    return run_shared(
        compare_options(args.terrain, args.apex, args.seed, args.cycles, args.data, args.plan)
    )


def study_spec(args: argparse.Namespace) -> SweepSpec:
    """The study as a sweep: terrain x apex x seed (terrain slowest, seed fastest).

    Raises
    ------
    PogoXError
        For ``--data`` with several terrains, or ``--plan`` with several
        terrains or apexes (one folder cannot hold them).
    """
    if args.data and len(args.terrains) > 1:
        raise PogoXError(f"--data is one terrain's dataset: got terrains {args.terrains}")
    if args.plan and len(args.terrains) * len(args.apexes) > 1:
        raise PogoXError("--plan holds the plans of one terrain and one apex")
    command = [*CELL_WORDS, "--cycles", str(args.cycles)]
    command += ["--data", str(Path(args.data).resolve())] if args.data else []
    command += ["--plan", str(Path(args.plan).resolve())] if args.plan else []
    axes = {
        "terrain": tuple(args.terrains),
        "apex": tuple(str(float(apex)) for apex in args.apexes),
        "seed": tuple(str(seed) for seed in args.seeds),
    }
    return SweepSpec(tuple(command), axes)


def markdown(rows: list[Record], reports: list[Record]) -> str:
    """The pooled table: one line per terrain and apex.

    Columns: ratio [95 % interval] per :data:`TABLE` entry, the verdict on each
    of :data:`GOALS` (:func:`verdict`), and the falls and fallbacks of the
    cell's runs (``reports``).
    """
    header = " | ".join(f"{c} {m}" for c, m in TABLE)
    goals = " | ".join(f"{c} {m} <= {bound}" for c, m, bound in GOALS)
    columns = len(TABLE) + len(GOALS) + 2
    lines = [
        f"| terrain | apex (m) | {header} | {goals} | falls | fallbacks |",
        "|---|---|" + "---|" * columns,
    ]
    by_key = {(r["terrain"], r["apex"], r["comparison"], r["metric"]): r for r in rows}
    cells = sorted({(r["terrain"], r["apex"]) for r in rows}, key=lambda c: (c[0], c[1]))
    for terrain, apex in cells:
        entries = []
        for comparison, name in TABLE:
            row = by_key[(terrain, apex, comparison, name)]
            entries.append(f"{row['ratio']:.2f} [{row['ratio_low']:.2f}, {row['ratio_high']:.2f}]")
        entries += [verdict(by_key[(terrain, apex, c, m)], bound) for c, m, bound in GOALS]
        runs = [r for r in reports if (r["terrain"], r["apex"]) == (terrain, apex)]
        entries.append(str(sum(bool(r["fell"]) for r in runs)))
        entries.append(str(sum(int(r["fallbacks"]) for r in runs)))
        lines.append(f"| {terrain} | {apex} | " + " | ".join(entries) + " |")
    return "\n".join(lines)


def heatmap(rows: list[Record], path: Path) -> None:
    """One panel per table column: the pooled ratio per terrain (rows) and apex (columns)."""
    from problems.pogox.plotting import pyplot

    plt = pyplot()
    terrains = sorted({str(r["terrain"]) for r in rows})
    apexes = sorted({float(r["apex"]) for r in rows})
    figure, axes = plt.subplots(1, len(TABLE), figsize=(4 * len(TABLE), 3), squeeze=False)
    for axis, (comparison, name) in zip(axes[0], TABLE, strict=True):
        grid = np.full((len(terrains), len(apexes)), np.nan)
        for r in rows:
            if (r["comparison"], r["metric"]) == (comparison, name):
                grid[terrains.index(str(r["terrain"])), apexes.index(float(r["apex"]))] = r["ratio"]
        image = axis.imshow(grid, cmap="RdBu_r", vmin=0.0, vmax=2.0)
        for (i, j), value in np.ndenumerate(grid):
            axis.text(j, i, f"{value:.2f}", ha="center", va="center", fontsize=8)
        axis.set_xticks(range(len(apexes)), [f"{a:.1f}" for a in apexes])
        axis.set_yticks(range(len(terrains)), terrains if axis is axes[0][0] else [])
        axis.set_title(f"{comparison}: {name}", fontsize=9)
        axis.set_xlabel("apex (m)")
    figure.colorbar(image, ax=axes[0].tolist(), shrink=0.8, label="dapc side / baseline")
    figure.savefig(path, dpi=120)
    plt.close(figure)


def run_cells(args: argparse.Namespace, spec: SweepSpec) -> SweepOutcome:
    """The study's cells on the sweep engine, on the backend of ``args``."""
    backend = make_backend(args.backend, args.address, args.num_cpus, args.ray_temp_dir)
    try:
        return run_sweep(
            spec,
            args.out,
            backend,
            args.force,
            progress=not args.no_progress,
            commands={".".join(CELL_WORDS): STUDY_CELL},
        )
    finally:
        backend.close()


def run(args: argparse.Namespace) -> int:
    """Handler of ``pogox study``: the cells on the sweep engine, then the tables.

    Exit status 0, 1 when some cell is an error row (its terrain and apex are
    left out of the tables), 130 after Ctrl-C (the tables of the cells
    finished; the same command finishes the study).
    """
    spec = study_spec(args)
    out = Path(args.out)
    outcome: SweepOutcome | None = None
    try:
        outcome = run_cells(args, spec)
    except KeyboardInterrupt:
        pass
    else:
        print(
            f"study: {outcome.ran} cells run, {outcome.skipped} finished before "
            f"({outcome.wall_s:.1f} s on the {args.backend} backend)",
            file=sys.stderr,
        )
    finished = {row["cell"] for row in ResultStore(out).rows().values() if row["status"] == "ok"}
    tabulate(args, spec.cells(), ResultStore(out), finished)
    if outcome is None or outcome.interrupted:
        print("interrupted: rerun the same command to finish the study", file=sys.stderr)
        return 130
    for error in outcome.errors:
        print(f"error row {error}", file=sys.stderr)
    return 1 if outcome.errors else 0


def tabulate(
    args: argparse.Namespace, cells: list[Cell], store: ResultStore, finished: set[str]
) -> None:
    """The tables and plots of the study over the terrains and apexes whose cells all finished.

    Cells are read back in the sweep's order (terrain, apex, seed), so the
    bootstrap draws, and the tables, do not depend on the backend or on the
    order the cells finished in.
    """
    out = Path(args.out)
    rng = np.random.default_rng(args.bootstrap_seed)
    cell_rows: list[Record] = []
    pooled_rows: list[Record] = []
    reports: list[Record] = []
    law_rows: list[Record] = []
    for terrain in args.terrains:
        for apex in args.apexes:
            group = [c for c in cells if (c.axes["terrain"], c.axes["apex"]) == (terrain, apex)]
            loaded = [
                load_cell(store.cell_folder(cell), cell_settings(terrain, apex, seed, args.cycles))
                for cell, seed in zip(group, args.seeds, strict=True)
                if cell.key in finished
            ]
            saved = [cell for cell in loaded if cell is not None]
            if len(saved) < len(group):
                print(f"{terrain} {apex} m: not every cell finished; left out", file=sys.stderr)
                continue
            seeds: list[dict[tuple[str, str], Hops]] = []
            for seed, (hops, cell_reports) in zip(args.seeds, saved, strict=True):
                seeds.append(hops)
                reports += cell_reports
                cell = {"terrain": terrain, "apex": apex, "seed": seed}
                cell_rows += comparison_rows(cell, hops, rng)
                print(json.dumps({"cell": cell, "runs": cell_reports}), flush=True)
            pooled = {key: merge([s[key] for s in seeds]) for key in RUNS}
            pooled_rows += comparison_rows({"terrain": terrain, "apex": apex}, pooled, rng)
            logs = [
                read_log(path)
                for cell in group
                for path in sorted(store.cell_folder(cell).glob("*_log.csv"))
            ]
            if logs:
                law_rows.append({"terrain": terrain, "apex": apex} | ground_law(logs))
            else:
                print(
                    f"no run logs of {terrain} {apex} m: left out of ground_law.csv",
                    file=sys.stderr,
                )
    if cell_rows:
        write_csv(cell_rows, out / "cells.csv")
        write_csv(reports, out / "runs.csv")
        write_csv(pooled_rows, out / "table.csv")
        (out / "table.md").write_text(markdown(pooled_rows, reports) + "\n")
        heatmap(pooled_rows, out / "ratios.png")
        print(markdown(pooled_rows, reports))
    if law_rows:
        write_csv(law_rows, out / "ground_law.csv")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``pogox study`` subcommand."""
    parser = subparsers.add_parser(
        "study", help="the evidence table: pipelines and same-plan MPCs over terrains and apexes"
    )
    parser.add_argument("--terrains", nargs="+", default=list(TERRAINS), choices=TERRAINS)
    parser.add_argument("--apexes", nargs="+", type=float, default=list(APEXES))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(SEEDS))
    parser.add_argument("--cycles", type=int, default=10, help="plan periods per run")
    parser.add_argument("--bootstrap-seed", type=int, default=0)
    parser.add_argument("--out", default="runs/pogox-study", help="output folder")
    parser.add_argument("--data", help="the dataset folder (one terrain; default its cache)")
    parser.add_argument("--plan", help="the plan folder (one terrain, one apex; default its cache)")
    parser.add_argument(
        "--backend",
        choices=("serial", "ray"),
        default="serial",
        help="where the cells run: this process (default) or Ray",
    )
    parser.add_argument("--num-cpus", type=int, help="CPUs of the local Ray (default all cores)")
    parser.add_argument(
        "--address", help="join a running Ray cluster: auto, or ray://host:port (default: local)"
    )
    parser.add_argument(
        "--ray-temp-dir", type=Path, help="session folder of the local Ray (a short path)"
    )
    parser.add_argument(
        "--force", action="store_true", help="run the cells finished in --out again"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(handler=run)
