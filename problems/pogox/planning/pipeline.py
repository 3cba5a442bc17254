"""DAMP, its spring-damper twin, and their open-loop replays (``hybrid-deepc pogox plan``).

For one apex, each ground model (:mod:`problems.pogox.ground.data_augmented`)
gets the same treatment: Bayesian optimisation of ``J(N2)``
(:mod:`problems.pogox.planning.search`) over the hop NLP (:mod:`problems.pogox.planning.nlp`),
residuals of the best plan recomputed in numpy, and the best plan's thrust
replayed open loop on the terrain the data came from
(:mod:`problems.pogox.planning.replay`). The data-augmented (DAMP) plan is the
product; the spring-damper plan is the conventional comparison.

The ``N2`` range is capped at the data's support, the longest ground phase
that at least five contacts of the data last
(:func:`~problems.pogox.ground.support.contact_support`), for both models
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

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybrid_deepc.io import atomic_write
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
from problems.pogox.planning.nlp import HopSettings, PlanError, check_apex, period_floor_message
from problems.pogox.planning.planner import HopPlanner, PlanResiduals, plan_residuals
from problems.pogox.planning.plots import plot_costs, plot_trajectories
from problems.pogox.planning.replay import OpenLoopReplay, replay_open_loop
from problems.pogox.planning.search import (
    SearchResult,
    bayesian_search,
    exhaustive_search,
)
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import TERRAINS, Terrain
from problems.pogox.types import PogoXError

DEFAULT_APEX = 1.3
DEFAULT_N2_RANGE = "10:80"
DEFAULT_EVALUATIONS = 12
DEFAULT_INITIAL = 4
DEFAULT_PERIOD = "0.3:1.5"
#: The period bounds ``(T_min, T_max)`` (s) of :func:`plan_hops` by default.
PERIOD_BOUNDS = (0.3, 1.5)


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
                "effort_n2s": result.plan.effort,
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


def search_plan(
    ground: GroundModel,
    settings: HopSettings,
    apex: float,
    n2_range: tuple[int, int],
    options: SearchOptions,
) -> tuple[HopPlanner, SearchResult]:
    """DAMP's search: BO of ``J(N2)`` over ``n2_range`` for one ground model.

    Returns
    -------
    planner : HopPlanner
        Its plans solved (``planner.plan(search.best.n2)`` is the best).
    search : SearchResult

    Raises
    ------
    PlanError
        If no ``N2`` of the range gives a hop (naming the bound in the way).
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
    return planner, search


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
    planner, search = search_plan(ground, settings, apex, n2_range, options)
    low, high = n2_range
    exhaustive = (
        exhaustive_search(
            planner.cost, low, high, progress=options.progress, label=f"({ground.name})"
        )
        if options.exhaustive
        else None
    )
    plan = planner.plan(search.best.n2)
    residuals = plan_residuals(plan, ground.force_matrix(plan.n_ground), ground.force_offset)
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
    period_bounds: tuple[float, float] = PERIOD_BOUNDS,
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
    atomic_write(out / "summary.json", json.dumps(report, indent=2))
    plot_trajectories(out / "trajectory.png", result)
    plot_costs(out / "cost_n2.png", result)
    return report
