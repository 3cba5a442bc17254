"""``hybrid-deepc pogox predict``: the prediction check of :mod:`problems.pogox.checks.predict`."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

from hybrid_deepc.io import atomic_write
from problems.pogox.checks.plots import plot_forecast
from problems.pogox.checks.predict import DEFAULT_LAMBDA_G, DEFAULT_LAMBDA_Y, prediction_check
from problems.pogox.commands.options import (
    add_terrain_arguments,
    dataset_from_args,
    parse_heights,
)


def run(args: argparse.Namespace) -> int:
    """Handler of ``hybrid-deepc pogox predict``."""
    dataset, folder = dataset_from_args(args, progress=not args.json)
    result = prediction_check(
        dataset,
        t_ini=args.t_ini,
        horizon=args.horizon,
        train_levels=parse_heights(args.train),
        test_levels=parse_heights(args.test),
        lambda_g=args.lambda_g,
        lambda_y=args.lambda_y,
    )
    report = result.report
    out = Path(args.out) if args.out else Path("runs") / "pogox-predict" / report.terrain
    out.mkdir(parents=True, exist_ok=True)
    plot = out / "force_prediction.png"
    plot_forecast(plot, result)
    details = asdict(report) | {
        "dataset": str(folder),
        "lambda_g": args.lambda_g,
        "lambda_y": args.lambda_y,
        "spring_damper": asdict(result.model),
        "fit_method": result.predictor.method,
    }
    atomic_write(out / "summary.json", json.dumps(details, indent=2))
    print(
        f"{report.terrain}: NRMSE over contact samples, t_ini {report.t_ini}, horizon "
        f"{report.horizon}: data-augmented (DTM) {report.dac_nrmse:.4f}, spring-damper "
        f"{report.spring_damper_nrmse:.4f} (k = {result.model.stiffness:.1f} N/m, "
        f"c = {result.model.damping:.2f} N s/m); {report.samples_train} training and "
        f"{report.samples_test} test samples"
    )
    print(f"plot: {plot}  summary: {out / 'summary.json'}")
    if args.json:
        print(json.dumps(asdict(report)))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``pogox predict`` subcommand."""
    parser = subparsers.add_parser(
        "predict",
        help="fit the data transition matrix and the spring-damper model, compare forecasts",
    )
    add_terrain_arguments(parser, default=None)
    parser.add_argument(
        "--data",
        help="dataset folder (default runs/pogox/<terrain>/<key>, collected with the default "
        "settings and --terrain-param if missing)",
    )
    parser.add_argument("--t-ini", type=int, default=30, help="history length (samples)")
    parser.add_argument("--horizon", type=int, default=10, help="prediction horizon (samples)")
    parser.add_argument("--train", default="1.0:1.5", help="training levels LOW:HIGH (m)")
    parser.add_argument("--test", default="1.6", help="test levels LOW:HIGH or one level (m)")
    parser.add_argument("--lambda-g", type=float, default=DEFAULT_LAMBDA_G, help="weight of |g|^2")
    parser.add_argument(
        "--lambda-y", type=float, default=DEFAULT_LAMBDA_Y, help="weight of the y_ini slack"
    )
    parser.add_argument("--out", help="output folder (default runs/pogox-predict/<terrain>)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON line")
    parser.set_defaults(handler=run)
