"""DAMP: the hop NLP against independent references, the N2 search, infeasibility, plan files."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hybrid_deepc.cli import main
from hybrid_deepc.errors import CacheError
from hybrid_deepc.io import commit_files
from hybrid_deepc.predictors import DataTransitionMatrix
from problems.pogox.control import reference as plan_reference
from problems.pogox.control.reference import damp_reference, default_plan_folder, planned_hops
from problems.pogox.data.collect import CollectionConfig, collect
from problems.pogox.data.dataset import PogoXDataset, load_dataset
from problems.pogox.data.interaction import interaction_trajectories
from problems.pogox.ground.data_augmented import DataAugmentedGround
from problems.pogox.ground.spring_damper import SpringDamperGround, SpringDamperModel
from problems.pogox.ground.support import contact_support
from problems.pogox.planning.hop_plan import (
    CSV_NAME,
    META_NAME,
    HopPhase,
    HopPlan,
    load_plan,
    save_plan,
)
from problems.pogox.planning.hop_plan import SCHEMA_VERSION as PLAN_SCHEMA
from problems.pogox.planning.nlp import HopNLP, HopSettings, PlanError
from problems.pogox.planning.pipeline import hop_settings
from problems.pogox.planning.planner import HopPlanner, plan_residuals
from problems.pogox.planning.search import bayesian_search, exhaustive_search, parse_n2_range
from problems.pogox.robot.params import RobotParams
from problems.pogox.robot.terrains import make_terrain
from problems.pogox.types import PogoXError

pytestmark = pytest.mark.integration

REPORT_KEYS = {
    "apex",
    "n2",
    "period_s",
    "cost",
    "effort_n2s",
    "evaluations",
    "bo_seconds",
    "exhaustive_best_n2",
    "max_dynamics_residual",
    "max_predictor_residual",
    "periodicity_error_m",
    "open_loop_apex_error_m",
}


@pytest.fixture(scope="module")
def dataset(mattress_folder: Path) -> PogoXDataset:
    return load_dataset(mattress_folder)


@pytest.fixture(scope="module")
def small_settings(dataset: PogoXDataset) -> HopSettings:
    """Few flight intervals: a small NLP."""
    return hop_settings(dataset, (0.3, 1.5), n_flight=10)


def trapezoid_defects(plan: HopPlan) -> np.ndarray:
    """Collocation defects, written out here independently of the library."""
    m_flight, m_ground, g = plan.flight_mass, plan.ground_mass, plan.gravity
    defects = []
    for i in range(plan.t.size - 1):
        h = plan.t[i + 1] - plan.t[i]
        ground = plan.phase[i + 1] == HopPhase.GROUND
        if ground:
            acc = [(plan.u[k] + plan.F[k]) / m_ground - g for k in (i, i + 1)]
        else:
            acc = [plan.u[k] / m_flight - g for k in (i, i + 1)]
        defects.append(plan.z[i + 1] - plan.z[i] - h / 2 * (plan.zdot[i] + plan.zdot[i + 1]))
        defects.append(plan.zdot[i + 1] - plan.zdot[i] - h / 2 * (acc[0] + acc[1]))
    return np.array(defects)


def test_contact_support_needs_enough_contacts_that_long() -> None:
    lengths = [3, 5, 9, 5, 6, 7]
    contact = np.concatenate([np.r_[np.ones(n), np.zeros(4)] for n in lengths])
    data = SimpleNamespace(samples={"contact": np.r_[1.0, contact]})  # one longer, first run
    # runs of 4, 5, 9, 5, 6, 7 samples: five of them last at least 5
    assert contact_support(data) == 5
    assert contact_support(data, min_contacts=2) == 7
    assert contact_support(data, min_contacts=1) == 9
    with pytest.raises(PogoXError, match="6 contacts"):
        contact_support(data, min_contacts=7)


def test_plan_satisfies_collocation_predictor_guards_and_bounds(
    dataset: PogoXDataset, small_settings: HopSettings
) -> None:
    n2 = contact_support(dataset)
    ground = DataAugmentedGround.from_dataset(dataset)
    plan = HopNLP(n2, ground, small_settings).solve(1.2)
    assert np.abs(trapezoid_defects(plan)).max() < 1e-6
    # predictor equation against an independent fit and its own predict(), zero history
    predictor = DataTransitionMatrix.fit(
        interaction_trajectories(dataset), 30, n2, lambda_g=1.0, lambda_y=1e4
    )
    inputs = np.column_stack([plan.z[plan.ground] - 0.5, plan.zdot[plan.ground]])
    expected = predictor.predict(np.zeros((30, 2)), np.zeros((30, 1)), inputs)[:, 0]
    np.testing.assert_allclose(plan.F[plan.ground], expected, atol=1e-6)
    residuals = plan_residuals(plan, ground.force_matrix(n2))
    assert residuals.dynamics < 1e-6 and residuals.predictor < 1e-6
    # periodic apex-to-apex, touchdown guard, liftoff guard, unilateral force
    assert abs(plan.z[0] - 1.2) < 1e-4 and abs(plan.z[-1] - 1.2) < 1e-4
    assert abs(plan.zdot[0]) < 1e-6 and abs(plan.zdot[-1]) < 1e-6
    assert plan.z[plan.touchdown_index] == pytest.approx(0.5, abs=1e-8)
    assert np.all(plan.z[: plan.touchdown_index] >= 0.5 - 1e-8)
    assert np.all(plan.z[plan.ground] <= 0.5 + 1e-8)
    assert abs(plan.F[plan.liftoff_index]) < 1e-6 and plan.F[plan.ground].min() > -1e-6
    assert plan.F[plan.ground].max() > 30.0  # a real bounce, not a hover
    flight = plan.phase != HopPhase.GROUND
    assert np.all(plan.F[flight] == 0.0)
    # phases, steps, period and thrust bounds
    assert np.bincount(plan.phase).tolist() == [11, n2, 10]
    steps = np.diff(plan.t)
    np.testing.assert_allclose(steps[:10], plan.dt_descent)
    np.testing.assert_allclose(steps[10 : 10 + n2], dataset.dt)
    np.testing.assert_allclose(steps[10 + n2 :], plan.dt_ascent)
    assert plan.period == pytest.approx(10 * plan.dt_descent + n2 * 0.005 + 10 * plan.dt_ascent)
    assert 0.3 - 1e-8 <= plan.period <= 1.5 + 1e-8
    thrust_max = RobotParams().thrust_max(9.81)
    assert plan.u.min() >= -1e-8 and plan.u.max() <= thrust_max + 1e-8
    assert plan.cost == pytest.approx(np.sum(plan.u**2))
    # interpolation passes through the knots and repeats with the period
    reference = plan.reference_at(plan.t[:-1])
    for name in ("z", "zdot", "u", "F"):
        np.testing.assert_allclose(getattr(reference, name), getattr(plan, name)[:-1], atol=1e-9)
    later = plan.reference_at(plan.t[5] + 3 * plan.period)
    assert later.z == pytest.approx(plan.z[5]) and later.phase == HopPhase.DESCENT


def test_spring_damper_plan_follows_the_static_law(
    dataset: PogoXDataset, small_settings: HopSettings
) -> None:
    model = SpringDamperModel.fit(interaction_trajectories(dataset))
    plan = HopNLP(30, SpringDamperGround(model), small_settings).solve(1.2)
    d, zdot = plan.z[plan.ground] - 0.5, plan.zdot[plan.ground]
    assert model.offset != 0.0  # the default fit has a free offset
    static = model.offset - model.stiffness * d - model.damping * zdot
    np.testing.assert_allclose(plan.F[plan.ground], static, atol=1e-6)
    assert np.abs(trapezoid_defects(plan)).max() < 1e-6
    ground = SpringDamperGround(model)
    residuals = plan_residuals(plan, ground.force_matrix(30), ground.force_offset)
    assert residuals.predictor < 1e-6
    assert plan_residuals(plan, ground.force_matrix(30)).predictor == pytest.approx(
        abs(model.offset), rel=1e-6
    )


@pytest.mark.parametrize(
    ("model", "n2_range", "budget"),
    [
        ("spring-damper", (22, 46), 8),
        pytest.param("data-augmented", (24, 44), 7, marks=pytest.mark.slow),
    ],
)
def test_bo_finds_the_exhaustive_optimum_with_a_third_of_the_evaluations(
    dataset: PogoXDataset,
    small_settings: HopSettings,
    model: str,
    n2_range: tuple[int, int],
    budget: int,
) -> None:
    # an interior minimum of J(N2), infeasible N2 at the top of the spring-damper range
    grounds = {"spring-damper": SpringDamperGround, "data-augmented": DataAugmentedGround}
    planner = HopPlanner(grounds[model].from_dataset(dataset), small_settings, 1.3)
    low, high = n2_range
    reference = exhaustive_search(planner.cost, low, high, progress=False)
    assert low < reference.best.n2 < high
    assert 3 * budget <= high - low + 1
    runs = [
        bayesian_search(
            planner.cost, low, high, budget, planner.cost_bound, seed=seed, progress=False
        )
        for seed in (0, 0, 3)
    ]
    for search in runs:
        assert len({e.n2 for e in search.evaluations}) == len(search.evaluations) == budget
        assert search.best.cost <= 1.01 * reference.best.cost
    assert [e.n2 for e in runs[0].evaluations] == [e.n2 for e in runs[1].evaluations]


def test_bo_never_repeats_an_n2_and_scores_infeasible_ones_at_the_bound() -> None:
    costs = {n2: float("inf") if n2 > 16 else (n2 - 13) ** 2 + 5.0 for n2 in range(10, 21)}
    search = bayesian_search(costs.__getitem__, 10, 20, 50, lambda n2: 1e3, progress=False)
    assert sorted(e.n2 for e in search.evaluations) == list(range(10, 21))  # budget clipped
    assert search.best.n2 == 13 and search.best.cost == 5.0
    assert [e.feasible for e in search.evaluations] == [
        costs[e.n2] < 1e3 for e in search.evaluations
    ]
    hopeless = bayesian_search(lambda n2: float("inf"), 5, 8, 3, lambda n2: 1.0, progress=False)
    with pytest.raises(PogoXError, match="no N2 of those evaluated"):
        _ = hopeless.best


def test_infeasible_requests_name_their_cause(
    dataset: PogoXDataset, small_settings: HopSettings
) -> None:
    ground = SpringDamperGround(SpringDamperModel(400.0, 5.0))
    with pytest.raises(PlanError, match="not above the touchdown height"):
        HopPlanner(ground, small_settings, 0.45)
    planner = HopPlanner(ground, small_settings, 3.0)
    assert planner.cost(30) == float("inf")
    assert "more than T_max = 1.5 s" in planner.diagnose(30)
    weak = HopSettings(robot=RobotParams(thrust_max_ratio=0.1), period_bounds=(0.3, 2.0))
    planner = HopPlanner(ground, weak, 1.3)
    assert planner.cost(30) == float("inf")
    assert "more than thrust_max = 1.03 N" in planner.diagnose(30)
    with pytest.raises(PogoXError, match="empty N2 range 20:10"):
        parse_n2_range("20:10")
    with pytest.raises(PogoXError, match="must start at 2"):
        parse_n2_range("1:10")


@pytest.mark.parametrize(
    ("arguments", "cause"),
    [
        (["--n2-range", "20:10"], "empty N2 range 20:10"),
        (["--n2-range", "40:60"], "beyond the data's support (30 samples)"),
        (["--apex", "3.0", "--n2-range", "25:40"], "more than T_max = 1.5 s"),
        (["--apex", "0.4"], "not above the touchdown height"),
    ],
)
def test_plan_command_reports_infeasible_requests_in_one_line(
    mattress_folder: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    arguments: list[str],
    cause: str,
) -> None:
    command = ["pogox", "plan", "--data", str(mattress_folder), "--out", str(tmp_path)]
    assert main([*command, "--no-progress", *arguments]) == 2
    error = capsys.readouterr().err.strip()
    assert cause in error and "Traceback" not in error and len(error.splitlines()) == 1


def test_plan_csv_round_trip(
    dataset: PogoXDataset, small_settings: HopSettings, tmp_path: Path
) -> None:
    plan = HopNLP(30, SpringDamperGround.from_dataset(dataset), small_settings).solve(1.1)
    save_plan(plan, tmp_path)
    lines = (tmp_path / CSV_NAME).read_text().splitlines()
    assert lines[0] == "t,phase,z,zdot,u,F" and len(lines) == plan.t.size + 1
    assert lines[1].split(",")[1] == "descent" and lines[-1].split(",")[1] == "ascent"
    loaded = load_plan(tmp_path)
    for name in ("t", "phase", "z", "zdot", "u", "F"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(plan, name))
    assert loaded.meta() == json.loads(json.dumps(plan.meta()))
    # each zero-order-hold command is the mean of the plan's thrust over its period
    schedule = loaded.thrust_schedule(0.005, 1.5 * loaded.period)
    assert schedule.size == int(np.ceil(1.5 * loaded.period / 0.005))
    for k in (0, 50, 150, schedule.size - 1):
        fine = np.linspace(k * 0.005, (k + 1) * 0.005, 4001)
        mean = np.trapezoid(loaded.reference_at(fine).u, fine) / 0.005
        assert schedule[k] == pytest.approx(mean, abs=1e-4)
    (tmp_path / CSV_NAME).write_text("time,z\n0,1\n")
    with pytest.raises(CacheError, match=r"plan\.csv does not match its SHA-256"):
        load_plan(tmp_path)
    meta = (tmp_path / META_NAME).read_bytes()
    commit_files(tmp_path, {CSV_NAME: b"time,z\n0,1\n", META_NAME: meta}, PLAN_SCHEMA)
    with pytest.raises(PogoXError, match="does not have the plan columns"):
        load_plan(tmp_path)
    with pytest.raises(PogoXError, match="no hop plan"):
        load_plan(tmp_path / "missing")


def test_plan_command_damp_is_more_trackable_than_spring_damper(
    mattress_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(
        [
            "pogox",
            "plan",
            "--data",
            str(mattress_folder),
            "--apex",
            "1.3",
            "--n2-range",
            "20:40",
            "--evaluations",
            "4",
            "--initial",
            "3",
            "--check-exhaustive",
            "--json",
            "--no-progress",
            "--out",
            str(tmp_path),
        ]
    )
    assert status == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert REPORT_KEYS <= set(report)
    assert report["n2_range"] == [20, 30] and report["n2_support"] == 30
    assert report["exhaustive_best_n2"] == report["n2"]
    assert report["evaluations"] <= (30 - 20 + 1) / 2
    assert report["max_dynamics_residual"] < 1e-6 and report["max_predictor_residual"] < 1e-6
    assert report["periodicity_error_m"] < 1e-4
    # the thesis's claim: the data-augmented plan is the more trackable one
    spring = report["spring_damper"]
    assert abs(report["open_loop_apex_error_m"]) < abs(spring["open_loop_apex_error_m"])
    plan = load_plan(tmp_path)
    assert report["effort_n2s"] == pytest.approx(plan.effort)
    assert load_plan(tmp_path / "spring_damper").effort == pytest.approx(spring["effort_n2s"])
    plan = load_plan(tmp_path)
    assert plan.n_ground == report["n2"] and plan.info["ground_model"]["name"] == "data-augmented"
    assert load_plan(tmp_path / "spring_damper").info["ground_model"]["name"] == "spring-damper"
    for picture in ("trajectory.png", "cost_n2.png"):
        assert (tmp_path / picture).stat().st_size > 10_000
    assert json.loads((tmp_path / "summary.json").read_text()) == report


def test_cached_plan_is_reused_only_for_the_same_data(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data, plans = tmp_path / "data", tmp_path / "plan"
    dataset = collect(
        make_terrain("mattress"), CollectionConfig(cycles=7), out=data, progress=False
    )
    first = damp_reference(dataset, data, 1.3, plans, progress=False)
    assert "planned now" in first.source
    both = planned_hops(dataset, data, 1.3, plans, progress=False)
    assert both["spring-damper"].plan.info["ground_model"]["name"] == "spring-damper"
    assert "planned now" not in both["spring-damper"].source
    key = dataset.settings_key
    assert default_plan_folder("mattress", key, 1.3) == Path(
        "runs/pogox-plan/mattress", key, "apex-1.30"
    )
    again = damp_reference(dataset, data, 1.3, plans, progress=False)
    assert "planned now" not in again.source
    np.testing.assert_array_equal(again.plan.z, first.plan.z)

    def planning_again(*args: object, **kwargs: object) -> None:
        raise RuntimeError("planned again")

    monkeypatch.setattr(plan_reference, "plan_hops", planning_again)
    with pytest.raises(RuntimeError, match="planned again"):  # another apex
        damp_reference(dataset, data, 1.2, plans, progress=False)
    # the same folder re-collected with another seed: the plan no longer fits its data
    other = collect(
        make_terrain("mattress"), CollectionConfig(cycles=7, seed=1), out=data, progress=False
    )
    with pytest.raises(RuntimeError, match="planned again"):
        damp_reference(other, data, 1.3, plans, progress=False)


@settings(max_examples=30, deadline=None)
@given(
    thrust=st.integers(2, 12).flatmap(
        lambda n: arrays(np.float64, n, elements=st.floats(-30.0, 30.0))
    ),
    data=st.data(),
)
def test_plan_effort_is_the_time_integral_of_the_squared_thrust(
    thrust: np.ndarray, data: st.DataObject
) -> None:
    steps = data.draw(arrays(np.float64, thrust.size - 1, elements=st.floats(1e-3, 0.1)))
    t = np.r_[0.0, np.cumsum(steps)]
    plan = HopPlan(
        t=t,
        phase=np.zeros(t.size, int),
        z=np.ones(t.size),
        zdot=np.zeros(t.size),
        u=thrust,
        F=np.zeros(t.size),
        apex=1.0,
        z_nominal=0.5,
        n_descent=t.size - 1,
        n_ground=0,
        n_ascent=0,
        dt_descent=float(steps[0]),
        dt_ground=0.005,
        dt_ascent=float(steps[0]),
        flight_mass=1.0,
        ground_mass=1.0,
        gravity=9.81,
        cost=float(np.sum(thrust**2)),
    )
    # Simpson's rule is exact for the quadratic u(t)^2 on every interval
    middle = (thrust[:-1] + thrust[1:]) / 2
    simpson = np.sum(steps / 6 * (thrust[:-1] ** 2 + 4 * middle**2 + thrust[1:] ** 2))
    assert plan.effort == pytest.approx(simpson, rel=1e-9, abs=1e-9)
