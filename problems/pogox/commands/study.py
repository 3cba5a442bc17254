"""``hybrid-deepc pogox study``: the evidence table over terrains, apexes and noise seeds.

Cells one after another (:func:`study_cell` is the plain function a sweep
engine can call); see :mod:`problems.pogox.checks.study` for what is measured.
Outputs in ``--out`` (default ``runs/pogox-study``): ``cells.csv`` (every
cell, comparison and metric), ``table.csv`` and ``table.md`` (seeds pooled
per terrain and apex), ``ratios.png`` (a heatmap of the pooled ratios) and
``runs.csv`` (each run's own metrics: fell, fallbacks, ...) and
``ground_law.csv`` (per terrain and apex, how far the leg force in the runs'
contacts is from an affine law: :mod:`problems.pogox.checks.ground_law`). Each cell's
folder ``logs/<terrain>-<apex>-<seed>`` keeps its runs' logs and the saved
cell (:func:`~problems.pogox.checks.study.save_cell`); with ``--reuse`` a
cell saved there with the same cycles is read back instead of run again, so
that a study cut short goes on where it stopped and a table over more cells
reuses the cells already run. A saved cell does not know the code that ran
it: after a change to the controllers, the plans or the plant, study into a
new ``--out`` (or drop ``--reuse``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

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
from problems.pogox.types import Record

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


def cell_name(terrain: str, apex: float, seed: int) -> str:
    """The folder of a cell's logs and saved results, e.g. ``mattress-1.30-0``."""
    return f"{terrain}-{apex:.2f}-{seed}"


def study_cell(
    terrain: str,
    apex: float,
    seed: int,
    cycles: int = 10,
    out: Path | None = None,
    reuse: bool = False,
) -> tuple[dict[tuple[str, str], Hops], list[Record]]:
    """The three runs of one cell: their hops and their own metrics.

    Every option but the terrain, apex, noise seed and cycles is at ``pogox
    compare``'s default (MHE, sensor noise on); the dataset and the plans are
    collected and planned when not cached. The cell is saved in its folder
    under ``out``; with ``reuse`` a cell saved there for the same settings is
    read back instead of run.
    """
    out = out or Path("runs") / "pogox-study" / "logs"
    folder = out / cell_name(terrain, apex, seed)
    settings: dict[str, object] = {"terrain": terrain, "apex": apex, "seed": seed, "cycles": cycles}
    saved = load_cell(folder, settings) if reuse else None
    if saved is not None:
        return saved
    parser = argparse.ArgumentParser()
    run_command.register_compare(parser.add_subparsers())
    arguments = ["compare", "--terrain", terrain, "--apex", str(apex), "--noise"]
    arguments += ["--seed", str(seed), "--cycles", str(cycles), "--json", "--out", str(folder)]
    args = parser.parse_args(arguments)
    references, models, folder = run_command.prepare(args)
    dt = SimulationParams().dt
    hops, reports = {}, []
    for plan, controller in RUNS:
        reference = references[plan]
        result = run_command.run_one(controller, args, reference, models, folder, plan)
        hops[(plan, controller)] = split_hops(result.samples, apex, reference.touchdown_time, dt)
        reports.append(
            {"terrain": terrain, "apex": apex, "seed": seed}
            | {k: v for k, v in run_command.summary(result).items() if k != "solve_ms"}
        )
    save_cell(folder, settings, hops, reports)
    return hops, reports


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


def run(args: argparse.Namespace) -> int:
    """Handler of ``pogox study``."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.bootstrap_seed)
    cell_rows: list[Record] = []
    pooled_rows: list[Record] = []
    reports: list[Record] = []
    law_rows: list[Record] = []
    for terrain in args.terrains:
        for apex in args.apexes:
            seeds: list[dict[tuple[str, str], Hops]] = []
            for seed in args.seeds:
                hops, cell_reports = study_cell(
                    terrain, apex, seed, args.cycles, out / "logs", args.reuse
                )
                seeds.append(hops)
                reports += cell_reports
                cell = {"terrain": terrain, "apex": apex, "seed": seed}
                cell_rows += comparison_rows(cell, hops, rng)
                write_csv(cell_rows, out / "cells.csv")
                write_csv(reports, out / "runs.csv")
                print(json.dumps({"cell": cell, "runs": cell_reports}), flush=True)
            pooled = {key: merge([s[key] for s in seeds]) for key in RUNS}
            pooled_rows += comparison_rows({"terrain": terrain, "apex": apex}, pooled, rng)
            write_csv(pooled_rows, out / "table.csv")
            (out / "table.md").write_text(markdown(pooled_rows, reports) + "\n")
            heatmap(pooled_rows, out / "ratios.png")
            logs = [
                read_log(path)
                for seed in args.seeds
                for path in sorted(
                    (out / "logs" / cell_name(terrain, apex, seed)).glob("*_log.csv")
                )
            ]
            if logs:
                law_rows.append({"terrain": terrain, "apex": apex} | ground_law(logs))
                write_csv(law_rows, out / "ground_law.csv")
            else:
                print(
                    f"no run logs of {terrain} {apex} m: left out of ground_law.csv",
                    file=sys.stderr,
                )
    print(markdown(pooled_rows, reports))
    return 0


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
    parser.add_argument(
        "--reuse",
        action="store_true",
        help="read back the cells saved in --out for the same cycles instead of running them",
    )
    parser.set_defaults(handler=run)
