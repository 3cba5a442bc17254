"""``hybrid-deepc pogox plan``: DAMP and the spring-damper plan for one apex, from a dataset.

See :mod:`problems.pogox.planning.pipeline` for what is planned and written.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from problems.pogox.commands.options import add_terrain_arguments, dataset_from_args
from problems.pogox.control.reference import default_plan_folder
from problems.pogox.ground.data_augmented import DEFAULT_LAMBDA_G, DEFAULT_LAMBDA_Y, DEFAULT_T_INI
from problems.pogox.planning.pipeline import (
    DEFAULT_APEX,
    DEFAULT_EVALUATIONS,
    DEFAULT_INITIAL,
    DEFAULT_N2_RANGE,
    DEFAULT_PERIOD,
    PlanningResult,
    SearchOptions,
    plan_hops,
    write_outputs,
)
from problems.pogox.planning.search import parse_n2_range
from problems.pogox.types import PogoXError


def parse_period(text: str) -> tuple[float, float]:
    """Parse ``T_MIN:T_MAX`` (s)."""
    low, sep, high = text.partition(":")
    try:
        bounds = (float(low), float(high))
    except ValueError as error:
        raise PogoXError(f"--period expects T_MIN:T_MAX in seconds, got {text!r}") from error
    if not sep or not 0 < bounds[0] <= bounds[1]:
        raise PogoXError(f"--period expects 0 < T_MIN <= T_MAX, got {text!r}")
    return bounds


def plan_from_args(args: argparse.Namespace) -> tuple[PlanningResult, dict[str, Any], Path]:
    """Plan as ``pogox plan``'s options say and write the outputs: the result, report and folder."""
    options = SearchOptions(
        n2_range=parse_n2_range(args.n2_range),
        evaluations=args.evaluations,
        initial=args.initial,
        seed=args.seed,
        extrapolate=args.extrapolate,
        exhaustive=args.check_exhaustive,
        progress=not args.no_progress,
    )
    period_bounds = parse_period(args.period)
    dataset, folder = dataset_from_args(args, progress=not args.no_progress)
    result = plan_hops(
        dataset,
        apex=args.apex,
        options=options,
        period_bounds=period_bounds,
        t_ini=args.t_ini,
        lambda_g=args.lambda_g,
        lambda_y=args.lambda_y,
    )
    if args.out:
        out = Path(args.out)
    else:
        out = default_plan_folder(result.terrain, dataset.settings_key, result.apex)
    return result, write_outputs(result, out, folder), out


def run(args: argparse.Namespace) -> int:
    """Handler of ``hybrid-deepc pogox plan``."""
    result, report, out = plan_from_args(args)
    damp, spring = result.damp, result.spring_damper
    low, high = result.n2_range
    print(
        f"{result.terrain}, apex {result.apex} m, N2 in {low}:{high}: DAMP N2 = "
        f"{damp.plan.n_ground}, period {damp.plan.period:.3f} s, effort "
        f"{damp.plan.effort:.2f} N^2 s ({len(damp.search.evaluations)} NLPs, "
        f"{damp.search.seconds:.1f} s); spring-damper "
        f"N2 = {spring.plan.n_ground}, effort {spring.plan.effort:.2f} N^2 s"
    )
    print(
        f"residuals: dynamics {damp.residuals.dynamics:.1e}, predictor "
        f"{damp.residuals.predictor:.1e} N, periodicity {damp.residuals.periodicity:.1e} m; "
        f"open-loop apex error in MuJoCo: DAMP {damp.replay.apex_error:+.4f} m, spring-damper "
        f"{spring.replay.apex_error:+.4f} m"
    )
    if damp.exhaustive is not None:
        best = damp.exhaustive.best
        print(
            f"exhaustive check: best N2 = {best.n2} (cost {best.cost:.1f} N^2) over "
            f"{len(damp.exhaustive.evaluations)} NLPs"
        )
    print(f"plan: {out}/plan.csv, plan.json  plots: trajectory.png, cost_n2.png")
    if args.json:
        print(json.dumps(report))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``pogox plan`` subcommand."""
    parser = subparsers.add_parser(
        "plan",
        help="DAMP: plan one periodic hop with the data-augmented ground model (BO over N2)",
    )
    parser.add_argument("--apex", type=float, default=DEFAULT_APEX, help="apex height (m)")
    add_terrain_arguments(parser, default=None)
    parser.add_argument(
        "--data",
        help="dataset folder (default runs/pogox/<terrain>/<key>, collected with the default "
        "settings and --terrain-param if missing)",
    )
    parser.add_argument(
        "--n2-range",
        default=DEFAULT_N2_RANGE,
        help="ground samples LOW:HIGH searched (capped at the data's support)",
    )
    parser.add_argument(
        "--evaluations", type=int, default=DEFAULT_EVALUATIONS, help="BO budget (NLP solves)"
    )
    parser.add_argument(
        "--initial", type=int, default=DEFAULT_INITIAL, help="evenly spaced initial N2 values"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the BO")
    parser.add_argument(
        "--period", default=DEFAULT_PERIOD, help="period bounds T_MIN:T_MAX of the hop (s)"
    )
    parser.add_argument("--t-ini", type=int, default=DEFAULT_T_INI, help="DTM history (samples)")
    parser.add_argument("--lambda-g", type=float, default=DEFAULT_LAMBDA_G, help="weight of |g|^2")
    parser.add_argument(
        "--lambda-y", type=float, default=DEFAULT_LAMBDA_Y, help="weight of the y_ini slack"
    )
    parser.add_argument(
        "--extrapolate",
        action="store_true",
        help="let N2 exceed the data's support",
    )
    parser.add_argument(
        "--check-exhaustive",
        action="store_true",
        help="also solve every N2 of the range and report the exhaustive optimum",
    )
    parser.add_argument(
        "--out", help="output folder (default runs/pogox-plan/<terrain>/<key>/apex-<apex>)"
    )
    parser.add_argument("--json", action="store_true", help="print the report as one JSON line")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    parser.set_defaults(handler=run)
