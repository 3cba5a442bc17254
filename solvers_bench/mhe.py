"""Benchmark of one PogoX MHE update per QP backend.

``hybrid-deepc bench-mhe`` records one
run of the estimation check (``pogox estimate``: PD-driven hops on the
mattress with realistic sensors, lost readings included) and replays its
thrusts and measurements through a fresh :class:`PogoXEstimator` per
backend. Each update is timed as a whole: shift the window, update the
parameters (measurements, inputs, arrival mean, mode schedule), solve and
unpack. After ``--warmup`` untimed updates it reports the median and 95th
percentile, the part spent in ``MPCSolver.solve`` (vectors, backend update,
solve), the force RMSE of the replayed estimates (every backend must give
the same estimates) and the solver set-ups. Results are printed as a
markdown table and saved as JSON and a PNG bar chart. The goal is an update
under 300 us.

Shared machines: other processes stretch single updates. The run is
replayed ``--repeats`` times per backend (a fresh estimator each time, the
backends taking turns), and the table gives the percentiles of every timed
update ("all") and of each update's fastest replay ("min"), which keeps what
the update itself costs, set-ups included, and drops the interference.

Backends that set up one solver per row pattern or schedule (PIQP,
Clarabel, DAQP on the condensed form) pay a set-up whenever a lost reading
puts a new pattern in the window; ``--dropout 0`` shows their steady state.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hybrid_deepc.io import atomic_write
from problems.pogox.checks.estimate import (
    EstimationConfig,
    EstimationRun,
    rmse,
    run_estimation,
    update_percentiles,
)
from problems.pogox.checks.estimate import replay as replay_run
from problems.pogox.estimation.mhe import PogoXEstimator
from problems.pogox.estimation.model import SENSOR_NOISE, MHETuning
from problems.pogox.robot.terrains import MattressTerrain
from solvers_bench.commands import BENCH_MHE

GOAL_US = 300.0


def run_backend(
    name: str, recorded: EstimationRun, tuning: MHETuning, warmup: int
) -> tuple[PogoXEstimator, np.ndarray]:
    """Replay the recorded run on a fresh estimator with backend ``name``.

    Returns the estimator and the wall time of each update after the warm-up (s).
    """
    estimator = PogoXEstimator(tuning=tuning, solver=name)
    seconds = replay_run(estimator, recorded.thrusts, recorded.measurements)
    return estimator, seconds[warmup:]


def summarize(
    name: str,
    estimator: PogoXEstimator,
    replays: list[np.ndarray],
    recorded: EstimationRun,
    warmup: int,
) -> dict[str, float | int | str]:
    """One table row from a backend's replays; times in microseconds."""
    history = estimator.history()
    fastest = np.min(replays, axis=0)
    solve = history.solve_time[warmup:]
    pooled = update_percentiles(np.concatenate(replays))
    best = update_percentiles(fastest)
    return {
        "backend": name,
        "form": estimator.solver.form,
        "updates": int(fastest.size),
        "repeats": len(replays),
        "update_p50_us": pooled["p50"],
        "update_p95_us": pooled["p95"],
        "min_update_p50_us": best["p50"],
        "min_update_p95_us": best["p95"],
        "solve_p50_us": float(np.median(solve) * 1e6),
        "outside_solve_p50_us": float(np.median(replays[-1] - solve) * 1e6),
        "force_rmse_n": rmse(history.force, recorded.truth.leg_force),
        "failed_solves": estimator.failed_solves,
        "setups": estimator.solver.setup_calls,
    }


def report(rows: list[dict[str, float | int | str]]) -> str:
    """Markdown table of the rows."""
    lines = [
        "| backend | form | update p50 / p95 (us), all | update p50 / p95 (us), min "
        "| of which solve p50 (us) | outside solve p50 (us) | force RMSE (N) | failed | setups |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['backend']} | {row['form']} | {row['update_p50_us']:.0f} / "
            f"{row['update_p95_us']:.0f} | {row['min_update_p50_us']:.0f} / "
            f"{row['min_update_p95_us']:.0f} | {row['solve_p50_us']:.0f} "
            f"| {row['outside_solve_p50_us']:.0f} | {row['force_rmse_n']:.3f} "
            f"| {row['failed_solves']} | {row['setups']} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict[str, float | int | str]], path: Path, title: str) -> None:
    """Bar chart of update p50 and p95 (fastest replay) per backend, with the 300 us goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(rows))
    figure, axis = plt.subplots(figsize=(7, 4))
    axis.bar(x - 0.2, [row["min_update_p50_us"] for row in rows], 0.4, label="update p50")
    axis.bar(x + 0.2, [row["min_update_p95_us"] for row in rows], 0.4, label="update p95")
    axis.axhline(GOAL_US, color="k", ls="--", lw=1, label=f"goal {GOAL_US:.0f} us")
    axis.set_xticks(x, [str(row["backend"]) for row in rows])
    axis.set_yscale("log")
    axis.set_ylabel("time per update (us)")
    axis.set_title(title)
    axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def run(args: argparse.Namespace) -> int:
    """Record a run, replay it on every backend, print, save JSON and PNG."""
    tuning = MHETuning(window=args.window)
    config = EstimationConfig(
        cycles=args.cycles,
        seed=args.seed,
        noise=dataclasses.replace(SENSOR_NOISE, dropout=args.dropout),
        tuning=tuning,
    )
    recorded = run_estimation(MattressTerrain(), config, progress=False)
    updates = len(recorded.measurements) - args.warmup
    if updates < 200:
        print(f"only {updates} timed updates; use more --cycles", file=sys.stderr)
    replays: dict[str, list[np.ndarray]] = {name: [] for name in args.backends}
    estimators: dict[str, PogoXEstimator] = {}
    rounds = tqdm(range(args.repeats), desc="MHE benchmark", unit="round", disable=args.json)
    for _ in rounds:
        for name in args.backends:
            estimators[name], seconds = run_backend(name, recorded, tuning, args.warmup)
            replays[name].append(seconds)
    rows = [
        summarize(name, estimators[name], replays[name], recorded, args.warmup)
        for name in args.backends
    ]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    title = (
        f"PogoX MHE update, window {tuning.window}, {updates} updates x {args.repeats}, "
        f"dropout {args.dropout:g}"
    )
    print(f"{title}\n{report(rows)}")
    plot(rows, out / "mhe_update.png", title)
    atomic_write(out / "mhe.json", json.dumps(rows, indent=2))
    print(f"plot: {out / 'mhe_update.png'}  json: {out / 'mhe.json'}")
    if args.json:
        print(json.dumps(rows))
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the MHE benchmark."""
    parser.add_argument(
        "--backends", nargs="+", default=["osqp", "piqp", "clarabel", "daqp"], help="backends"
    )
    parser.add_argument("--cycles", type=int, default=6, help="hop cycles of the recorded run")
    parser.add_argument("--warmup", type=int, default=50, help="untimed updates first")
    parser.add_argument("--repeats", type=int, default=3, help="replays per backend")
    parser.add_argument("--window", type=int, default=MHETuning.window, help="MHE window")
    parser.add_argument(
        "--dropout", type=float, default=SENSOR_NOISE.dropout, help="lost-reading probability"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    parser.add_argument("--out", default="runs/bench", help="output folder")
    parser.add_argument("--json", action="store_true", help="also print the rows as JSON")
    parser.set_defaults(handler=run)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench-mhe`` subcommand."""
    add_arguments(subparsers.add_parser("bench-mhe", help=BENCH_MHE.help))
