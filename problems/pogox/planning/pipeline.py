"""``hybrid-deepc pogox plan``: DAMP, its spring-damper twin, and their open-loop replays.

For one apex, each ground model (:mod:`problems.pogox.ground.data_augmented`)
gets the same treatment: Bayesian optimisation of ``J(N2)``
(:mod:`problems.pogox.planning.search`) over the hop NLP (:mod:`problems.pogox.planning.nlp`),
residuals of the best plan recomputed in numpy, and the best plan's thrust
replayed open loop on the terrain the data came from
(:mod:`problems.pogox.planning.replay`). The data-augmented (DAMP) plan is the
product; the spring-damper plan is the conventional comparison.

The ``N2`` range is capped at the data's support, the longest ground phase
that at least five contacts of the data last
(:func:`~problems.pogox.ground.data_augmented.contact_support`), for both models
unless ``--extrapolate`` is given: beyond it the data transition matrix
is asked for forces at horizon steps no data window supports, and the
cheapest plans there are the ones that exploit that extrapolation (on the
default mattress data: N2 = 33 against a support of 30, open-loop
apex error 0.14 m instead of 0.06 m).

Outputs in the output folder: the DAMP plan (``plan.csv``, ``plan.json``,
see :mod:`problems.pogox.planning.hop_plan`), the spring-damper plan in
``spring_damper/``, ``summary.json`` (the ``--json`` report),
``trajectory.png`` (both plans and their replays) and ``cost_n2.png``
(``J(N2)`` at the evaluated points).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from problems.pogox.data.collect import dataset_from_args
from problems.pogox.data.dataset import PogoXDataset, dataset_fingerprint
from problems.pogox.ground.data_augmented import (
    DEFAULT_LAMBDA_G,
    DEFAULT_LAMBDA_Y,
    DEFAULT_T_INI,
    DataAugmentedGround,
)
from problems.pogox.ground.model import GroundModel
from problems.pogox.ground.spring_damper import SpringDamperGround
from problems.pogox.ground.support import contact_support
from problems.pogox.planning.hop_plan import HopPlan, save_plan
from problems.pogox.planning.nlp import (
    HopPlanner,
    HopSettings,
    PlanError,
    PlanResiduals,
    check_apex,
    period_floor_message,
    plan_residuals,
)
from problems.pogox.planning.replay import OpenLoopReplay, replay_open_loop
from problems.pogox.planning.search import (
    SearchResult,
    bayesian_search,
    exhaustive_search,
    parse_n2_range,
)
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import (
    TERRAINS,
    Terrain,
    add_terrain_arguments,
)
from problems.pogox.types import PogoXError

DEFAULT_APEX = 1.3
DEFAULT_N2_RANGE = "10:80"
DEFAULT_EVALUATIONS = 12
DEFAULT_INITIAL = 4
DEFAULT_PERIOD = "0.3:1.5"


@dataclass(frozen=True)
class SearchOptions:
    """How ``N2`` is searched.

    Attributes
    ----------
    n2_range : tuple of int
        Requested inclusive range.
    evaluations : int
        BO budget (distinct ``N2``).
    initial : int
        Evenly spaced initial design.
    seed : int
        Seed of the BO.
    extrapolate : bool
        Allow ``N2`` beyond the data's support.
    exhaustive : bool
        Also evaluate every ``N2`` of the range for the DAMP plan (the check).
    progress : bool
        Progress bars.
    """

    n2_range: tuple[int, int] = (10, 80)
    evaluations: int = DEFAULT_EVALUATIONS
    initial: int = DEFAULT_INITIAL
    seed: int = 0
    extrapolate: bool = False
    exhaustive: bool = False
    progress: bool = True


@dataclass(frozen=True)
class VariantResult:
    """The outcome for one ground model.

    Attributes
    ----------
    plan : HopPlan
        The best plan found (its ``info`` records the search and the replay).
    search : SearchResult
        The BO evaluations.
    residuals : PlanResiduals
        Of the best plan, recomputed in numpy.
    replay : OpenLoopReplay
        The best plan's thrust replayed open loop.
    exhaustive : SearchResult or None
        Every ``N2`` of the range, when asked for.
    """

    plan: HopPlan
    search: SearchResult
    residuals: PlanResiduals
    replay: OpenLoopReplay
    exhaustive: SearchResult | None


@dataclass(frozen=True)
class PlanningResult:
    """Both variants for one apex.

    Attributes
    ----------
    apex : float
        Apex height (m).
    terrain : str
        Terrain of the dataset (and of the replays).
    n2_range : tuple of int
        The range searched (after the data-support cap).
    n2_support : int
        Longest contact in the dataset (samples).
    damp, spring_damper : VariantResult
    """

    apex: float
    terrain: str
    n2_range: tuple[int, int]
    n2_support: int
    damp: VariantResult
    spring_damper: VariantResult

    def report(self) -> dict[str, Any]:
        """The JSON report of ``pogox plan --json``."""

        def variant(result: VariantResult) -> dict[str, Any]:
            return {
                "n2": result.plan.n_ground,
                "period_s": result.plan.period,
                "cost": result.plan.cost,
                "evaluations": len(result.search.evaluations),
                "bo_seconds": result.search.seconds,
                "max_dynamics_residual": result.residuals.dynamics,
                "max_predictor_residual": result.residuals.predictor,
                "periodicity_error_m": result.residuals.periodicity,
                "open_loop_apex_error_m": result.replay.apex_error,
            }

        report = {"apex": self.apex, **variant(self.damp)}
        if self.damp.exhaustive is not None:
            best = self.damp.exhaustive.best
            report["exhaustive_best_n2"] = best.n2
            report["exhaustive_best_cost"] = best.cost
            report["exhaustive_evaluations"] = len(self.damp.exhaustive.evaluations)
        return report | {
            "terrain": self.terrain,
            "n2_range": list(self.n2_range),
            "n2_support": self.n2_support,
            "spring_damper": variant(self.spring_damper),
        }


def hop_settings(
    dataset: PogoXDataset, period_bounds: tuple[float, float], n_flight: int = 20
) -> HopSettings:
    """NLP settings from the dataset's robot, gravity and sampling period."""
    return HopSettings(
        n_descent=n_flight,
        n_ascent=n_flight,
        period_bounds=period_bounds,
        dt_ground=dataset.dt,
        robot=RobotParams(**dataset.meta["robot"]),
        gravity=float(dataset.meta["simulation"]["gravity"]),
    )


def dataset_terrain(dataset: PogoXDataset) -> Terrain:
    """The terrain (with its parameters) the dataset was collected on."""
    parameters = dict(dataset.meta["terrain"])
    name = parameters.pop("name")
    if name not in TERRAINS:
        raise PogoXError(f"the dataset's terrain '{name}' is unknown")
    return TERRAINS[name](**parameters)


def capped_range(requested: tuple[int, int], support: int, extrapolate: bool) -> tuple[int, int]:
    """The ``N2`` range to search: the requested one, capped at the data support.

    Raises
    ------
    PogoXError
        If the requested range lies entirely beyond the support.
    """
    low, high = requested
    if extrapolate or high <= support:
        return low, high
    if low > support:
        raise PogoXError(
            f"N2 range {low}:{high} lies beyond the data's support ({support} "
            "samples): the ground models would extrapolate; lower the range or pass --extrapolate"
        )
    return low, support


def plan_variant(
    ground: GroundModel,
    settings: HopSettings,
    apex: float,
    n2_range: tuple[int, int],
    options: SearchOptions,
    terrain: Terrain,
    sim: SimulationParams,
) -> VariantResult:
    """BO over ``N2`` for one ground model, then residuals and the open-loop replay.

    Raises
    ------
    PlanError
        If no ``N2`` of the range gives a hop (the message says which bound
        is in the way, see :meth:`HopPlanner.diagnose`).
    """
    planner = HopPlanner(ground, settings, apex)
    low, high = n2_range
    search = bayesian_search(
        planner.cost,
        low,
        high,
        options.evaluations,
        bound=planner.cost_bound,
        initial=options.initial,
        seed=options.seed,
        progress=options.progress,
        label=f"({ground.name})",
    )
    if not any(e.feasible for e in search.evaluations):
        raise PlanError(
            f"no N2 in {low}:{high} gives a hop ({ground.name} ground): {planner.diagnose(high)}"
        )
    exhaustive = (
        exhaustive_search(
            planner.cost, low, high, progress=options.progress, label=f"({ground.name})"
        )
        if options.exhaustive
        else None
    )
    plan = planner.plan(search.best.n2)
    residuals = plan_residuals(plan, ground.force_matrix(plan.n_ground))
    replay = replay_open_loop(plan, terrain, settings.robot, sim)
    info = plan.info | {
        "terrain": terrain.name,
        "search": {
            "method": "bayesian (bayes_opt GP, expected improvement)",
            "n2_range": [low, high],
            "n2_requested": list(options.n2_range),
            "seed": options.seed,
            "seconds": search.seconds,
            "evaluations": [
                {"n2": e.n2, "cost": e.cost if e.feasible else None} for e in search.evaluations
            ],
        },
        "residuals": dataclasses.asdict(residuals),
        "open_loop_apex_error_m": replay.apex_error,
    }
    return VariantResult(
        dataclasses.replace(plan, info=info), search, residuals, replay, exhaustive
    )


def plan_hops(
    dataset: PogoXDataset,
    apex: float = DEFAULT_APEX,
    options: SearchOptions | None = None,
    period_bounds: tuple[float, float] = (0.3, 1.5),
    t_ini: int = DEFAULT_T_INI,
    lambda_g: float = DEFAULT_LAMBDA_G,
    lambda_y: float = DEFAULT_LAMBDA_Y,
) -> PlanningResult:
    """DAMP and the spring-damper plan for one apex, from a dataset.

    Parameters
    ----------
    dataset : PogoXDataset
    apex : float
        Apex height (m).
    options : SearchOptions, optional
    period_bounds : tuple of float
        ``(T_min, T_max)`` (s).
    t_ini, lambda_g, lambda_y
        Data transition matrix settings.

    Returns
    -------
    PlanningResult

    Raises
    ------
    PogoXError
        On an empty or unsupported ``N2`` range, or an apex no hop can have
        (the message names the cause).
    """
    options = options or SearchOptions()
    settings = hop_settings(dataset, period_bounds)
    check_apex(apex, settings)
    support = contact_support(dataset)
    low, high = capped_range(options.n2_range, support, options.extrapolate)
    too_long = period_floor_message(apex, settings, low, settings.period_bounds[1])
    if too_long is not None:
        raise PlanError(too_long)
    terrain = dataset_terrain(dataset)
    sim = SimulationParams(**dataset.meta["simulation"])
    damp = plan_variant(
        DataAugmentedGround.from_dataset(dataset, t_ini, lambda_g, lambda_y),
        settings,
        apex,
        (low, high),
        options,
        terrain,
        sim,
    )
    spring_damper = plan_variant(
        SpringDamperGround.from_dataset(dataset),
        settings,
        apex,
        (low, high),
        dataclasses.replace(options, exhaustive=False),
        terrain,
        sim,
    )
    return PlanningResult(apex, terrain.name, (low, high), support, damp, spring_damper)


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


def plot_trajectories(path: Path, result: PlanningResult) -> None:
    """Save both plans and their open-loop replays: z, u and F over one hop (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True)
    variants = (
        ("DAMP (data-augmented)", result.damp, "tab:red"),
        ("spring-damper", result.spring_damper, "tab:green"),
    )
    for label, variant, color in variants:
        plan, replay = variant.plan, variant.replay
        fine = np.linspace(0.0, plan.period, 600)
        reference = plan.reference_at(fine)
        fine[-1] = plan.period
        n2 = plan.n_ground
        axes[0].plot(fine, reference.z, color=color, lw=1.8, label=f"{label} plan, N2 = {n2}")
        axes[0].plot(
            replay.time,
            replay.z,
            ":",
            color=color,
            lw=1.5,
            label=f"{label} open loop: apex error {replay.apex_error:+.3f} m",
        )
        axes[1].plot(fine, reference.u, color=color, lw=1.5, label=f"{label} plan")
        axes[1].step(replay.time, replay.thrust, ":", where="post", color=color, lw=1)
        axes[2].plot(plan.t[plan.ground], plan.F[plan.ground], "o-", color=color, ms=3, lw=1.2)
        axes[2].plot(replay.time, replay.force, ":", color=color, lw=1.2)
        for axis in axes:
            axis.axvspan(plan.touchdown_time, plan.liftoff_time, color=color, alpha=0.07)
    axes[0].axhline(result.apex, color="k", lw=0.6)
    axes[0].set_ylabel("z (m)")
    axes[0].legend(fontsize=8, loc="upper center")
    axes[1].set_ylabel("thrust u (N)")
    axes[1].legend(fontsize=8)
    axes[2].set_ylabel("leg force F (N)")
    axes[2].set_xlabel("time since the apex (s)")
    axes[2].set_xlim(0, max(result.damp.plan.period, result.spring_damper.plan.period) * 1.05)
    axes[0].set_title(
        f"{result.terrain}: planned hops to {result.apex} m (solid), their thrust replayed open "
        "loop in MuJoCo (dotted)\nshading: planned ground phases",
        fontsize=10,
    )
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_costs(path: Path, result: PlanningResult) -> None:
    """Save ``J(N2)`` at the evaluated points of both searches (PNG, log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(9, 5))
    if result.damp.exhaustive is not None:
        points = [e for e in result.damp.exhaustive.evaluations if e.feasible]
        axis.plot(
            [e.n2 for e in points],
            [e.cost for e in points],
            "-",
            color="tab:red",
            lw=0.8,
            alpha=0.5,
            label="DAMP, every N2",
        )
    for label, variant, color in (
        ("DAMP BO", result.damp, "tab:red"),
        ("spring-damper BO", result.spring_damper, "tab:green"),
    ):
        evaluations = variant.search.evaluations
        feasible = [e for e in evaluations if e.feasible]
        axis.plot(
            [e.n2 for e in feasible],
            [e.cost for e in feasible],
            "o",
            color=color,
            label=f"{label}: best N2 = {variant.plan.n_ground}",
        )
        for order, e in enumerate(evaluations, start=1):
            if e.feasible:
                axis.annotate(str(order), (e.n2, e.cost), fontsize=7, color=color)
        infeasible = [e.n2 for e in evaluations if not e.feasible]
        if infeasible:
            top = max((e.cost for e in feasible), default=1.0)
            axis.plot(infeasible, [top] * len(infeasible), "x", color=color, label="infeasible")
    axis.set_yscale("log")
    axis.set_xlabel("N2 (ground samples)")
    axis.set_ylabel("J(N2) = sum u^2 (N^2)")
    low, high = result.n2_range
    axis.set_title(
        f"{result.terrain}, apex {result.apex} m: J(N2) over {low}:{high}\n(data support: "
        f"{result.n2_support} samples; numbers give the BO order)",
        fontsize=10,
    )
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def write_outputs(result: PlanningResult, out: Path, dataset_folder: Path) -> dict[str, Any]:
    """Write both plans, the summary and the plots; returns the report."""
    out.mkdir(parents=True, exist_ok=True)
    for folder, variant in ((out, result.damp), (out / "spring_damper", result.spring_damper)):
        info = variant.plan.info | {
            "dataset": str(dataset_folder),
            "dataset_sha256": dataset_fingerprint(dataset_folder),
        }
        save_plan(dataclasses.replace(variant.plan, info=info), folder)
    report = result.report()
    (out / "summary.json").write_text(json.dumps(report, indent=2))
    plot_trajectories(out / "trajectory.png", result)
    plot_costs(out / "cost_n2.png", result)
    return report


def run(args: argparse.Namespace) -> int:
    """Handler of ``hybrid-deepc pogox plan``."""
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
    out = Path(args.out) if args.out else Path("runs") / "pogox-plan" / result.terrain
    report = write_outputs(result, out, folder)
    damp, spring = result.damp, result.spring_damper
    low, high = result.n2_range
    print(
        f"{result.terrain}, apex {result.apex} m, N2 in {low}:{high}: DAMP N2 = "
        f"{damp.plan.n_ground}, period {damp.plan.period:.3f} s, cost {damp.plan.cost:.1f} N^2 "
        f"({len(damp.search.evaluations)} NLPs, {damp.search.seconds:.1f} s); spring-damper "
        f"N2 = {spring.plan.n_ground}, cost {spring.plan.cost:.1f} N^2"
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
        help="dataset folder (default runs/pogox/<terrain>, collected with the default settings "
        "and --terrain-param if missing)",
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
    parser.add_argument("--out", help="output folder (default runs/pogox-plan/<terrain>)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON line")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    parser.set_defaults(handler=run)
