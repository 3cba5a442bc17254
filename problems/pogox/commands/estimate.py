"""``hybrid-deepc pogox estimate``: the check of :mod:`problems.pogox.checks.estimate`."""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import asdict
from pathlib import Path

from problems.pogox.checks.estimate import (
    BIAS_TOLERANCE,
    FORCE_GOAL,
    EstimationConfig,
    run_estimation,
)
from problems.pogox.checks.plots import plot_estimates
from problems.pogox.commands.options import (
    add_terrain_arguments,
    parse_heights,
    terrain_from_args,
)
from problems.pogox.estimation.model import SENSOR_NOISE, MHETuning


def run(args: argparse.Namespace) -> int:
    """Handler of ``hybrid-deepc pogox estimate``: 0 when every goal holds, else 1."""
    terrain = terrain_from_args(args)
    noise = dataclasses.replace(SENSOR_NOISE, dropout=args.dropout)
    config = EstimationConfig(
        cycles=args.cycles,
        heights=parse_heights(args.heights),
        seed=args.seed,
        noise=noise,
        tuning=MHETuning(window=args.window),
        solver=args.solver,
    )
    result = run_estimation(terrain, config, progress=not args.json)
    report = result.report
    out = Path(args.out) if args.out else Path("runs") / "pogox-estimate" / terrain.name
    out.mkdir(parents=True, exist_ok=True)
    plot = out / "estimates.png"
    plot_estimates(plot, result)
    missed = result.goals_missed()
    details = asdict(report) | {
        "bias_error_late": result.bias_error_late,
        "force_rmse_stance_n": result.force_rmse_stance_n,
        "rejected_readings": result.rejected_readings,
        "failed_solves": result.failed_solves,
        "samples": len(result.measurements),
        "solver": config.solver,
        "window": config.tuning.window,
        "noise": asdict(noise),
        "tuning": asdict(config.tuning),
        "goals_missed": missed,
    }
    (out / "summary.json").write_text(json.dumps(details, indent=2))
    print(
        f"{report.terrain}, {len(result.measurements)} samples, seed {args.seed}, "
        f"{config.solver}, window {config.tuning.window}:\n"
        f"  force RMSE {report.force_rmse_n:.3f} N = "
        f"{report.force_rmse_n / report.force_peak_n:.2%} of the {report.force_peak_n:.1f} N "
        f"peak (goal <= {FORCE_GOAL:.0%}); in stance {result.force_rmse_stance_n:.3f} N\n"
        f"  height RMSE {1e3 * report.height_rmse_m:.3f} mm (goal <= 2 mm), velocity RMSE "
        f"{100 * report.velocity_rmse_mps:.2f} cm/s\n"
        f"  bias error {report.bias_error:.4f} m/s^2 at the end, at most "
        f"{result.bias_error_late:.4f} over the second half (tolerance {BIAS_TOLERANCE})\n"
        f"  {report.skipped_measurements} lost readings skipped, {result.rejected_readings} "
        f"leg-stop impacts rejected, {result.failed_solves} failed solves; update p50 "
        f"{report.update_us['p50']:.0f} us, p95 "
        f"{report.update_us['p95']:.0f} us\n"
        f"  {'all goals met' if not missed else 'goals missed: ' + '; '.join(missed)}"
    )
    print(f"plot: {plot}  summary: {out / 'summary.json'}")
    if args.json:
        print(json.dumps(asdict(report)))
    return 1 if missed else 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``pogox estimate`` subcommand."""
    parser = subparsers.add_parser(
        "estimate",
        help="MHE of height, velocity, accelerometer bias and leg force on a noisy PD run",
    )
    add_terrain_arguments(parser)
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    parser.add_argument("--cycles", type=int, default=8, help="hop cycles (apex to apex)")
    parser.add_argument("--heights", default="1.0:1.4", help="apex-target levels LOW:HIGH (m)")
    parser.add_argument(
        "--dropout",
        type=float,
        default=SENSOR_NOISE.dropout,
        help="probability that each sensor reading (z, zdot, accel_z) is lost (NaN)",
    )
    parser.add_argument("--window", type=int, default=MHETuning.window, help="MHE window")
    parser.add_argument("--solver", default="osqp", help="QP backend of the estimator")
    parser.add_argument("--out", help="output folder (default runs/pogox-estimate/<terrain>)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON line")
    parser.set_defaults(handler=run)
