"""``hybrid-deepc pogox run`` and ``pogox compare``: PogoX closed loops in MuJoCo or over PX4.

Pipeline: the dataset (collected if missing) -> the data transition matrix
and the spring-damper model fitted on the same data -> the DAMP hop plan and
its spring-damper twin for ``--apex`` (planned if missing, cached per terrain,
data and apex) -> the controller(s) tracking a plan on the plant (``--plant``,
see :mod:`problems.pogox.robot.plants`).

``pogox compare`` runs every controller on the DAMP plan; ``pogox compare
--pipelines`` runs the two whole pipelines, the data-augmented one (the DAMP
plan tracked by dapc) and the conventional one (the spring-damper plan tracked
by sd-mpc), and the cross pairs (each MPC on the other's plan), on the same
plant and estimator. Each JSON object names its ``"plan"`` (``"damp"``,
``"spring-damper"`` or ``"recorded"``) and, for a planned hop, its effort
``"plan_effort_n2s"`` (the time integral of the plan's squared thrust, N^2 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from hybrid_deepc.io import atomic_write
from problems.pogox.commands.options import (
    add_terrain_arguments,
    add_terrain_change_arguments,
    dataset_from_args,
    parse_settings,
    terrain_change_from_args,
    terrain_from_args,
)
from problems.pogox.control.adaptation import AdaptationConfig, GroundAdaptation
from problems.pogox.control.controllers import (
    CONTROLLERS,
    FittedModels,
    fit_models,
    make_controller,
)
from problems.pogox.control.dapc import EFFORTS, DapcConfig, HybridMPCController
from problems.pogox.control.loop import RunResult, run_closed_loop
from problems.pogox.control.pd import PDTracker
from problems.pogox.control.plots import plot_force_predictions, plot_step_times, plot_tracking
from problems.pogox.control.reference import PLANS, PlannedHop, planned_hops, recorded_hop
from problems.pogox.control.replan import BackgroundReplanner
from problems.pogox.control.schedule import plan_apex
from problems.pogox.estimation.faults import ForceSensorFault
from problems.pogox.estimation.model import SENSOR_NOISE
from problems.pogox.estimation.simple import ESTIMATORS, make_estimator
from problems.pogox.ground.spring_damper import DEFAULT_FIT, FITS
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.plants import DEFAULT_CONNECTION, PLANTS, open_plant, px4_config
from problems.pogox.robot.terrains import terrain_parameters
from problems.pogox.types import PogoXError, Record, StateEstimator, TrackedHop

#: The runs of ``pogox compare --pipelines``: (plan, controller), the two pipelines first.
PIPELINES = (
    ("damp", "dapc"),
    ("spring-damper", "sd-mpc"),
    ("spring-damper", "dapc"),
    ("damp", "sd-mpc"),
)


def run_one(
    name: str,
    args: argparse.Namespace,
    reference: TrackedHop,
    models: FittedModels,
    out: Path,
    plan: str = "damp",
) -> RunResult:
    """One closed loop of controller ``name`` on the plan ``plan`` as the ``args`` configure."""
    robot, sim = RobotParams(), SimulationParams()
    config = DapcConfig(
        horizon=args.horizon,
        t_ini=args.t_ini,
        effort=args.effort,
        solver=args.solver,
        solver_settings=parse_settings(args.solver_setting),
    )
    controller = make_controller(name, robot, sim, reference, models, config)
    adaptation = adaptation_from_args(args, controller, models, reference)
    true_robot = dataclasses.replace(robot, body_mass=robot.body_mass * (1.0 + args.mass_error))
    estimator_name = args.estimator or ("mhe" if args.plant == "mujoco" else "newton")
    px4 = px4_config(
        robot,
        sim,
        args.connection,
        connect_timeout_s=args.connect_timeout,
        origin_height_m=args.origin_height,
    )
    terrain = terrain_from_args(args)
    change = terrain_change_from_args(args)
    noise = SENSOR_NOISE if args.noise else None
    with (
        closing_adaptation(adaptation),
        open_plant(
            args.plant,
            robot,
            true_robot,
            terrain,
            sim,
            plan_apex(reference),
            px4,
            noise=noise,
            terrain_change=change,
        ) as session,
    ):
        result = run_closed_loop(
            controller,
            session.plant,
            with_fault(args, make_estimator(estimator_name, robot, session.simulator)),
            reference,
            robot,
            args.cycles,
            out / (f"{name}_log.csv" if plan == "damp" else f"{plan}_{name}_log.csv"),
            progress=not args.json,
            truth=session.truth,
            seed=args.seed,
            apex_hooks=session.apex_hooks,
            adaptation=adaptation,
        )
        result.metrics |= session.report()
        if change is not None:
            result.metrics["terrain_change"] = {
                "cycle": change.cycle,
                "to": terrain_parameters(change.terrain),
                "at_s": getattr(session.plant, "switched_at", None),
            }
    result.metrics |= {
        "terrain": args.terrain,
        "solver": args.solver if name != "pd" else "n/a",
        "mass_error": args.mass_error,
        "plant": args.plant,
        "estimator": estimator_name,
        "noise": bool(args.noise),
        "effort": args.effort if name != "pd" else "n/a",
        "spring_damper_fit": args.spring_damper_fit if name == "sd-mpc" else "n/a",
        "adapt": adaptation is not None,
        "force_fault": (
            {"at_s": args.force_fault_at, "gain": args.force_fault_gain}
            if args.force_fault_at is not None
            else None
        ),
        "plan": plan,
        "plan_effort_n2s": (
            reference.plan.effort if isinstance(reference, PlannedHop) else float("nan")
        ),
    }
    return result


def adaptation_from_args(
    args: argparse.Namespace,
    controller: HybridMPCController | PDTracker,
    models: FittedModels,
    reference: TrackedHop,
) -> GroundAdaptation | None:
    """The online adaptation ``--adapt`` and its options ask for.

    None without ``--adapt``, and for ``pd`` (which has no ground model).

    Raises
    ------
    PogoXError
        For ``--replan``, ``--window`` or ``--forgetting`` without ``--adapt``.
    """
    if not args.adapt:
        if args.replan or args.window is not None or args.forgetting is not None:
            raise PogoXError("--replan, --window and --forgetting need --adapt")
        return None
    if not isinstance(controller, HybridMPCController):
        return None
    config = AdaptationConfig(
        window=args.window,
        forgetting=args.forgetting,
        per_sample=args.adapt_per_sample,
        gate=args.adapt_gate,
        max_residual=args.adapt_max_residual,
        replan=args.replan,
        replan_threshold=args.replan_threshold,
        replan_wait=args.replan_swap == "next",
    )
    replanner = (
        BackgroundReplanner(models.hop_settings, plan_apex(reference), config.replan_wait)
        if args.replan
        else None
    )
    return GroundAdaptation(controller, models.trajectories, config, replanner)


@contextmanager
def closing_adaptation(adaptation: GroundAdaptation | None) -> Iterator[None]:
    """Close ``adaptation`` (its planner's process) on leaving, when there is one."""
    try:
        yield
    finally:
        if adaptation is not None:
            adaptation.close()


def with_fault(args: argparse.Namespace, estimator: StateEstimator) -> StateEstimator:
    """``estimator``, its force wrong from ``--force-fault-at`` on (when given)."""
    if args.force_fault_at is None:
        return estimator
    return ForceSensorFault(estimator, args.force_fault_at, args.force_fault_gain)


def prepare(
    args: argparse.Namespace,
) -> tuple[dict[str, TrackedHop], FittedModels, Path]:
    """The references by plan name, the fitted models and the output folder."""
    dataset, folder = dataset_from_args(args, progress=not args.json)
    config = DapcConfig(horizon=args.horizon, t_ini=args.t_ini)
    models = fit_models(
        dataset, config, args.samples, args.lambda_g, args.lambda_y, args.spring_damper_fit
    )
    references: dict[str, TrackedHop]
    if args.reference == "damp":
        plan_folder = Path(args.plan) if args.plan else None
        references = dict(planned_hops(dataset, folder, args.apex, plan_folder, not args.json))
    else:
        references = {"recorded": recorded_hop(dataset, args.apex)}
    out = Path(args.out) if args.out else Path("runs") / "pogox-run" / dataset.terrain
    out.mkdir(parents=True, exist_ok=True)
    return references, models, out


JSON_KEYS = (
    "controller",
    "terrain",
    "solver",
    "cycles",
    "height_rmse_m",
    "velocity_rmse_mps",
    "apex_error_m",
    "touchdown_timing_error_s",
    "fallbacks",
    "solve_ms",
)


#: Keys added to the JSON object of a run, when the run has them (the link's only over PX4).
EXTRA_KEYS = (
    "plan",
    "plan_effort_n2s",
    "height_rmse_stance_m",
    "height_rmse_flight_m",
    "ground_force_prediction_rmse_n",
    "fell",
    "mass_error",
    "plant",
    "estimator",
    "noise",
    "effort",
    "spring_damper_fit",
    "setpoint_rate_hz",
    "missed_deadlines",
    "overruns",
    "thrust_clamped",
    "max_setpoint_gap_s",
    "physics_skipped_ticks",
    "steps",
    "steps_over_period",
    "step_ms_first_tenth",
    "step_ms_last_tenth",
    "nonfinite_steps",
    "rss_mb",
    "gc",
    "height_rmse_by_cycle_m",
    "steps_by_cycle",
    "terrain_change",
    "adapt",
    "adaptation",
    "force_fault",
)


def summary(result: RunResult) -> Record:
    """The issue's JSON object for one run, plus :data:`EXTRA_KEYS` where present."""
    metrics = result.metrics
    return {key: metrics[key] for key in JSON_KEYS} | {
        key: metrics[key] for key in EXTRA_KEYS if key in metrics
    }


def table(results: list[RunResult]) -> str:
    """Markdown table of the metrics."""
    lines = [
        "| plan | controller | height RMSE (mm) | stance / flight (mm) | velocity RMSE (m/s) "
        "| apex error (mm) | touchdown timing (ms) | ground force prediction RMSE (N) "
        "| fallbacks | step p50 / p95 / max (ms) | fell |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for result in results:
        m = result.metrics
        solve = m["solve_ms"]
        lines.append(
            f"| {m['plan']} | {m['controller']} | {1e3 * m['height_rmse_m']:.2f} "
            f"| {1e3 * m['height_rmse_stance_m']:.2f} / {1e3 * m['height_rmse_flight_m']:.2f} "
            f"| {m['velocity_rmse_mps']:.3f} "
            f"| {1e3 * m['apex_error_m']:.1f} | {1e3 * m['touchdown_timing_error_s']:.1f} "
            f"| {m['ground_force_prediction_rmse_n']:.2f} "
            f"| {m['fallbacks']} | {solve['p50']:.2f} / {solve['p95']:.2f} / {solve['max']:.2f} "
            f"| {m['fell']} |"
        )
    return "\n".join(lines)


def link_line(result: RunResult) -> str | None:
    """One line on the real-time link of a run over PX4 (None for MuJoCo)."""
    m = result.metrics
    if "setpoint_rate_hz" not in m:
        return None
    return (
        f"{m['controller']} over {m['plant']}: setpoints {m['setpoint_rate_hz']:.1f} Hz, "
        f"missed deadlines {m['missed_deadlines']}, overruns {m['overruns']}, "
        f"thrust clamped {m['thrust_clamped']}, estimator {m['estimator']}"
    )


def execute(args: argparse.Namespace) -> tuple[RunResult, TrackedHop, Path]:
    """The closed loop of ``pogox run`` (the options of :func:`add_run_arguments`).

    Returns
    -------
    result : RunResult
    reference : TrackedHop
        The hop tracked.
    out : pathlib.Path
        The output folder.
    """
    references, models, out = prepare(args)
    plan = args.reference if args.reference == "recorded" else args.plan_model
    reference = references[plan]
    return run_one(args.controller, args, reference, models, out, plan), reference, out


def run(args: argparse.Namespace) -> int:
    """Handler of ``pogox run``."""
    result, reference, out = execute(args)
    plots = [out / f"{args.controller}_tracking.png", out / f"{args.controller}_step_times.png"]
    plot_tracking([result], {str(result.metrics["plan"]): reference}, plots[0])
    plot_step_times([result], SimulationParams().dt * 1e3, plots[1])
    if plot_force_predictions([result], out / f"{args.controller}_force_prediction.png"):
        plots.append(out / f"{args.controller}_force_prediction.png")
    if args.json:
        print(json.dumps(summary(result)))
    else:
        print(table([result]))
        if (line := link_line(result)) is not None:
            print(line)
        print(f"log: {result.log_path}  plots: {', '.join(map(str, plots))}")
    return 0


def compare(args: argparse.Namespace) -> int:
    """Handler of ``pogox compare``: every controller on one plan, or the pipelines."""
    references, models, out = prepare(args)
    if args.pipelines:
        if args.reference == "recorded":
            raise PogoXError("--pipelines compares planned hops; drop --reference recorded")
        runs = list(PIPELINES)
    else:
        runs = [(next(iter(references)), name) for name in CONTROLLERS]
    results = [run_one(name, args, references[plan], models, out, plan) for plan, name in runs]
    plot_tracking(results, references, out / "compare_tracking.png")
    plot_step_times(results, SimulationParams().dt * 1e3, out / "compare_step_times.png")
    plot_force_predictions(results, out / "force_prediction.png")
    objects = [summary(result) for result in results]
    atomic_write(out / "summary.json", json.dumps(objects, indent=2))
    if args.json:
        print(json.dumps(objects))
    else:
        print(table(results))
        for line in filter(None, map(link_line, results)):
            print(line)
        if args.pipelines:
            data_augmented, conventional = (r.metrics["height_rmse_m"] for r in results[:2])
            print(
                f"pipelines: data-augmented / conventional height RMSE "
                f"{data_augmented / conventional:.2f}"
            )
        print(
            f"plots: {out / 'compare_tracking.png'}, {out / 'force_prediction.png'}  "
            f"summary: {out / 'summary.json'}"
        )
    return 0


def _add_common(parser: argparse.ArgumentParser) -> None:
    add_terrain_arguments(parser)
    add_terrain_change_arguments(parser)
    parser.add_argument("--solver", default="daqp", help="QP backend of the MPC controllers")
    parser.add_argument(
        "--solver-setting",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="backend setting, repeatable (e.g. eps_abs=1e-6 for osqp)",
    )
    parser.add_argument("--cycles", type=int, default=10, help="plan periods to run")
    parser.add_argument("--horizon", type=int, default=20, help="MPC horizon (steps)")
    parser.add_argument("--t-ini", type=int, default=30, help="predictor history (steps)")
    parser.add_argument(
        "--samples", type=int, default=1000, help="data samples for the ground models"
    )
    parser.add_argument(
        "--effort",
        choices=EFFORTS,
        default=EFFORTS[0],
        help="MPC effort term: ||u - u_plan||_R (plan-deviation, default) or the thesis's "
        "||u||_R (thrust)",
    )
    parser.add_argument(
        "--spring-damper-fit",
        choices=FITS,
        default=DEFAULT_FIT,
        help="sd-mpc's least-squares fit: F = -k d - c d' + F0 (offset, default) or through "
        "zero force at the touchdown height (zero-offset)",
    )
    parser.add_argument("--lambda-g", type=float, default=1.0, help="DTM lambda_g")
    parser.add_argument("--lambda-y", type=float, default=1e4, help="DTM lambda_y")
    parser.add_argument(
        "--mass-error", type=float, default=0.0, help="relative body-mass error of the plant"
    )
    parser.add_argument(
        "--plant",
        choices=PLANTS,
        default="mujoco",
        help="mujoco (direct), px4-loopback (MuJoCo behind a loopback PX4 autopilot, real "
        "MAVLink, real time) or px4 (a vehicle or SITL at --connection)",
    )
    parser.add_argument(
        "--connection",
        default=DEFAULT_CONNECTION,
        help=f"MAVLink connection of --plant px4 (default {DEFAULT_CONNECTION})",
    )
    parser.add_argument(
        "--connect-timeout", type=float, default=5.0, help="wait for PX4 to answer (s)"
    )
    parser.add_argument(
        "--origin-height",
        type=float,
        default=0.0,
        help="height of PX4's local origin above the ground (m, --plant px4)",
    )
    parser.add_argument(
        "--estimator",
        choices=ESTIMATORS,
        help="state and force source: the MHE (default on mujoco), Newton's law on the IMU "
        "(newton, default over PX4) or the simulator's leg force (oracle, simulation only)",
    )
    parser.add_argument(
        "--noise", action="store_true", help="realistic sensor noise, bias and dropouts"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    parser.add_argument("--data", help="dataset folder (default runs/pogox/<terrain>/<key>)")
    parser.add_argument(
        "--reference",
        choices=("damp", "recorded"),
        default="damp",
        help="hop to track: the DAMP plan (planned if not cached) or a recorded PD hop",
    )
    parser.add_argument("--apex", type=float, default=1.3, help="apex height of the hop (m)")
    parser.add_argument(
        "--plan",
        help="plan folder (default runs/pogox-plan/<terrain>/<key>/apex-<apex>; the spring-damper "
        "plan in its spring_damper/)",
    )
    parser.add_argument("--out", help="output folder (default runs/pogox-run/<terrain>)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    _add_adaptation(parser)


def _add_adaptation(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("online adaptation (dapc, sd-mpc)")
    group.add_argument(
        "--adapt",
        action="store_true",
        help="refit the ground model online from the estimated contacts (guarded refits; "
        "sd-mpc: recursive least squares of k, c, F0)",
    )
    forget = group.add_mutually_exclusive_group()
    forget.add_argument("--window", type=int, help="refit on the last N accepted columns")
    forget.add_argument(
        "--forgetting",
        type=float,
        metavar="LAMBDA",
        help="forgetting factor per refit column (default 0.99 dapc, 0.97 sd-mpc)",
    )
    group.add_argument(
        "--adapt-per-sample",
        action="store_true",
        help="refresh the model after every contact sample instead of at each apex",
    )
    group.add_argument(
        "--adapt-gate", type=float, default=5.0, help="residual gate factor of the refit"
    )
    group.add_argument(
        "--adapt-max-residual",
        type=float,
        metavar="NEWTON",
        help="reject samples whose prediction error exceeds this (N)",
    )
    group.add_argument(
        "--replan",
        action="store_true",
        help="re-plan (DAMP, background process) when the adapted model has moved",
    )
    group.add_argument(
        "--replan-threshold",
        type=float,
        default=0.1,
        help="relative change of the plan's ground forces that triggers a re-plan",
    )
    group.add_argument(
        "--replan-swap",
        choices=("next", "ready"),
        default="next",
        help="take a re-plan at the next apex, waiting for it (next, reproducible), or at "
        "the first apex after it is ready (ready)",
    )
    group.add_argument(
        "--force-fault-at",
        type=float,
        metavar="SECONDS",
        help="inject a force-sensor fault from this time on (s)",
    )
    group.add_argument(
        "--force-fault-gain",
        type=float,
        default=0.0,
        help="the faulty force is this times the estimate (default 0: a dead sensor)",
    )


def register_run(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pogox run``."""
    parser = subparsers.add_parser(
        "run", help="closed loop of one controller in MuJoCo or over PX4"
    )
    add_run_arguments(parser)
    parser.set_defaults(handler=run)


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``pogox run`` (the controller, the plan, :func:`_add_common`'s)."""
    parser.add_argument("--controller", choices=CONTROLLERS, default="dapc")
    parser.add_argument(
        "--plan-model",
        choices=PLANS,
        default="damp",
        help="the plan to track: DAMP's (default) or the spring-damper plan",
    )
    _add_common(parser)


def register_compare(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pogox compare``."""
    parser = subparsers.add_parser("compare", help="DAPC, sd-mpc and PD on the same plan")
    parser.add_argument(
        "--pipelines",
        action="store_true",
        help="the data-augmented pipeline (DAMP plan + dapc), the conventional one "
        "(spring-damper plan + sd-mpc) and the cross pairs",
    )
    _add_common(parser)
    parser.set_defaults(handler=compare)
