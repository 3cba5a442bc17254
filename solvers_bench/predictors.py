"""Benchmark of predictor fitting and online updates.

``hybrid-deepc bench-predictors`` fits the data transition matrix on 1k, 10k
and 100k samples (m=2, p=1, t_ini=30, horizon=20), times one ``update()`` with
a single new sample, prints medians and the growth of the fit time with the
data length, and saves a plot.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator, Sequence
from functools import partial
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hybrid_deepc.data import Trajectory
from hybrid_deepc.io import atomic_write
from hybrid_deepc.predictors import DataTransitionMatrix
from problems.lti.system import DiscreteLTI
from solvers_bench.commands import BENCH_PREDICTORS
from solvers_bench.timing import TimingSummary, time_calls

T_INI, HORIZON = 30, 20


def _update_next(predictor: DataTransitionMatrix, feed: Iterator[Trajectory]) -> None:
    """One online update of ``predictor`` with the next sample of ``feed``."""
    predictor.update(next(feed))


def benchmark(sizes: Sequence[int], repeats: int, seed: int = 0) -> list[dict[str, float]]:
    """Fit and update timings for each data length in ``sizes``."""
    rng = np.random.default_rng(seed)
    system = DiscreteLTI.random(n=4, m=2, p=1, seed=seed)
    rows = []
    for size in tqdm(sizes, desc="predictor benchmark", unit="size"):
        data, _ = system.experiment(size, rng, noise=0.01)
        fit = TimingSummary.of(
            time_calls(partial(DataTransitionMatrix.fit, data, T_INI, HORIZON), repeats)
        )
        predictor = DataTransitionMatrix.fit(data, T_INI, HORIZON)
        samples = [system.experiment(1, rng, noise=0.01)[0] for _ in range(200)]
        feed = iter(samples * 2)
        update = TimingSummary.of(time_calls(partial(_update_next, predictor, feed), 200, warmup=5))
        rows.append(
            {
                "samples": size,
                "fit_p50_s": fit.p50,
                "fit_p95_s": fit.p95,
                "update_p50_ms": update.p50 * 1e3,
                "update_p95_ms": update.p95 * 1e3,
                "method": predictor.method,
            }
        )
    return rows


def report(rows: list[dict[str, float]]) -> str:
    """Markdown table with the fit-time growth ratio between consecutive sizes."""
    lines = [
        "| samples | fit p50 (s) | fit p95 (s) | growth vs previous (time ratio / size ratio) "
        "| update p50 (ms) | update p95 (ms) |",
        "|---|---|---|---|---|---|",
    ]
    for index, row in enumerate(rows):
        growth = "-"
        if index:
            previous = rows[index - 1]
            time_ratio = row["fit_p50_s"] / previous["fit_p50_s"]
            size_ratio = row["samples"] / previous["samples"]
            growth = f"{time_ratio:.1f} / {size_ratio:.0f}"
        lines.append(
            f"| {row['samples']} | {row['fit_p50_s']:.4f} | {row['fit_p95_s']:.4f} | {growth} "
            f"| {row['update_p50_ms']:.3f} | {row['update_p95_ms']:.3f} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict[str, float]], path: Path) -> None:
    """Log-log plot of fit time against data length, with a linear reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = np.array([row["samples"] for row in rows], dtype=float)
    times = np.array([row["fit_p50_s"] for row in rows])
    figure, axis = plt.subplots(figsize=(6, 4))
    axis.loglog(sizes, times, "o-", label="DataTransitionMatrix.fit (median)")
    axis.loglog(sizes, times[0] * sizes / sizes[0], "k--", lw=1, label="linear growth")
    axis.set_xlabel("samples")
    axis.set_ylabel("fit time (s)")
    axis.set_title(f"Fit time, m=2, p=1, t_ini={T_INI}, horizon={HORIZON}")
    axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def run(args: argparse.Namespace) -> int:
    """Run the benchmark, print the table, save JSON and the plot."""
    rows = benchmark(args.sizes, args.repeats)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(report(rows))
    plot(rows, out / "predictor_fit_scaling.png")
    atomic_write(out / "predictors.json", json.dumps(rows, indent=2))
    print(f"plot: {out / 'predictor_fit_scaling.png'}  json: {out / 'predictors.json'}")
    if args.json:
        print(json.dumps(rows))
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the predictor benchmark."""
    parser.add_argument(
        "--sizes", type=int, nargs="+", default=[1000, 10000, 100000], help="data lengths"
    )
    parser.add_argument("--repeats", type=int, default=5, help="fits timed per size")
    parser.add_argument("--out", default="runs/bench", help="output folder")
    parser.add_argument("--json", action="store_true", help="also print the rows as JSON")
    parser.set_defaults(handler=run)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench-predictors`` subcommand."""
    add_arguments(subparsers.add_parser("bench-predictors", help=BENCH_PREDICTORS.help))
