"""DAPC and its baselines: contact schedules, reference, fallback, short closed loops."""

from __future__ import annotations

import dataclasses
import gc
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hybrid_deepc.cli import main
from problems.pogox.commands.options import parse_settings
from problems.pogox.control.controllers import diverse_cycles, fit_models, make_controller
from problems.pogox.control.dapc import DapcConfig, HybridMPCController
from problems.pogox.control.loop import RunResult, run_closed_loop
from problems.pogox.control.metrics import ForcePredictions
from problems.pogox.control.recorder import LOG_FIELDS, LogRow, RunRecorder, read_log
from problems.pogox.control.reference import SampledHop, recorded_hop
from problems.pogox.control.schedule import HopClock, SequenceType, contact_schedule, sequence_type
from problems.pogox.data.dataset import PogoXDataset, load_dataset
from problems.pogox.estimation.mhe import PogoXEstimator
from problems.pogox.estimation.model import SENSOR_NOISE
from problems.pogox.estimation.simple import OracleEstimator
from problems.pogox.planning.hop_plan import load_plan
from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import make_terrain
from problems.pogox.types import EstimatedState, PogoXError

pytestmark = pytest.mark.integration

ROBOT, SIM = RobotParams(), SimulationParams()


@pytest.fixture(scope="module")
def dataset(mattress_folder_14: Path) -> PogoXDataset:
    return load_dataset(mattress_folder_14)


@pytest.fixture(scope="module")
def reference(dataset: PogoXDataset) -> SampledHop:
    return recorded_hop(dataset, 1.3)


def test_schedules_cover_the_four_contact_sequence_types() -> None:
    cases = {
        (True, 25): (SequenceType.GROUND, [1] * 20),
        (True, 5): (SequenceType.GROUND_TO_FLIGHT, [1] * 5 + [0] * 15),
        (False, 40): (SequenceType.FLIGHT, [0] * 20),
        (False, 7): (SequenceType.FLIGHT_TO_GROUND, [0] * 7 + [1] * 13),
        (True, -3): (SequenceType.GROUND_TO_FLIGHT, [1] + [0] * 19),  # overdue liftoff
    }
    for (contact, steps), (kind, expected) in cases.items():
        codes = contact_schedule(contact, steps, 20)
        assert codes.tolist() == expected
        assert sequence_type(codes) is kind


def test_hop_clock_resynchronises_at_contact_events() -> None:
    clock = HopClock(period=1.0, touchdown_time=0.4, liftoff_time=0.55, dt=0.01)
    clock.reset(0.0, in_contact=False)
    for _ in range(30):
        assert clock.advance(False) is None
    assert clock.time == pytest.approx(0.30)
    assert clock.steps_to_event() == 10
    assert clock.schedule(20).tolist() == [0] * 10 + [1] * 10
    assert clock.advance(True) == "touchdown"  # early touchdown: plan time jumps to 0.4
    assert clock.time == pytest.approx(0.4)
    assert clock.steps_to_event() == 15
    for _ in range(20):
        clock.advance(True)  # contact lasts past the planned liftoff
    assert clock.steps_to_event() == 0
    assert clock.schedule(20).tolist() == [1] + [0] * 19
    assert clock.advance(False) == "liftoff"
    assert clock.time == pytest.approx(0.55)
    assert (clock.touchdowns, clock.liftoffs) == (1, 1)
    with pytest.raises(PogoXError, match="touchdown < liftoff < period"):
        HopClock(period=1.0, touchdown_time=0.6, liftoff_time=0.5, dt=0.01)


def test_reference_interpolates_linearly_and_periodically() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.3])
    hop = SampledHop(
        t,
        np.array([1.0, 0.8, 0.6, 0.9]),
        np.array([0.0, -1.0, 1.0, 2.0]),
        0.4,
        0.15,
        0.25,
        "test",
        thrust=np.array([2.0, 4.0, 6.0, 8.0]),
    )
    times = np.array([0.05, 0.2, 0.35, 0.45, -0.05])
    z, zdot = hop.state_at(times)
    np.testing.assert_allclose(z, [0.9, 0.6, 0.95, 0.9, 0.95])
    np.testing.assert_allclose(zdot, [-0.5, 1.0, 1.0, -0.5, 1.0])
    np.testing.assert_allclose(hop.thrust_at(times), [3.0, 6.0, 5.0, 3.0, 5.0])
    with pytest.raises(PogoXError, match="increasing times"):
        SampledHop(t[::-1], t, t, 0.4, 0.15, 0.25, "bad", thrust=t)


def test_recorded_hop_is_an_apex_to_apex_cycle(reference: SampledHop) -> None:
    assert reference.apex == pytest.approx(1.3, abs=0.05)
    z_end, _ = reference.state_at(np.array([reference.period - 1e-9]))
    assert z_end[0] == pytest.approx(reference.apex, abs=0.02)
    touchdown_z, _ = reference.state_at(np.array([reference.touchdown_time]))
    assert touchdown_z[0] == pytest.approx(ROBOT.z_nominal, abs=0.03)


def test_failed_solves_apply_the_shifted_plan_then_hover(
    dataset: PogoXDataset, reference: SampledHop
) -> None:
    models = fit_models(dataset, DapcConfig(), 1000, 1.0, 1e4)
    ground = models.ground("dapc")
    controller = HybridMPCController(ROBOT, SIM, reference, ground, DapcConfig())
    clock = HopClock(reference.period, reference.touchdown_time, reference.liftoff_time, SIM.dt)
    clock.reset(0.0, False)
    state = EstimatedState(0.0, reference.apex, 0.0, 0.0, False)
    good = controller.step(state, clock)
    assert not good.fallback and good.status == "solved"
    plan = controller.fallback.plan
    broken = HybridMPCController(
        ROBOT,
        SIM,
        reference,
        ground,
        DapcConfig(solver="osqp", solver_settings={"max_iter": 1, "warm_starting": False}),
    )
    broken.fallback.accept(plan)
    thrusts = [broken.step(state, clock) for _ in range(25)]
    assert all(step.fallback for step in thrusts)
    assert broken.fallbacks == 25
    assert [step.thrust for step in thrusts[:19]] == pytest.approx(plan[1:20, 0].tolist())
    hover = ROBOT.body_mass * SIM.gravity
    assert all(step.thrust == pytest.approx(hover) for step in thrusts[19:])
    assert set(broken.failures) == {"max_iterations"}


def test_the_mpc_refuses_a_ground_model_of_another_history_length(
    dataset: PogoXDataset, reference: SampledHop
) -> None:
    models = fit_models(dataset, DapcConfig(t_ini=10), 1000, 1.0, 1e4)
    assert models.ground("dapc").history_length == 10
    assert models.ground("sd-mpc").history_length == 0
    with pytest.raises(PogoXError, match="reads 10 history samples; the MPC has t_ini=30"):
        HybridMPCController(ROBOT, SIM, reference, models.ground("dapc"), DapcConfig())
    with pytest.raises(PogoXError, match="unknown hybrid MPC controller 'mpc'"):
        models.ground("mpc")


@pytest.mark.parametrize("effort", ["plan-deviation", "thrust"])
def test_a_heavy_effort_weight_pulls_the_thrust_to_its_effort_target(
    dataset: PogoXDataset, reference: SampledHop, effort: str
) -> None:
    # with R dominating the tracking, the first thrust is the effort term's target:
    # the plan's thrust (plan-deviation) or zero (thrust), up to the tracking's pull
    config = DapcConfig(R=1e9, effort=effort)
    models = fit_models(dataset, config, 1000, 1.0, 1e4)
    controller = HybridMPCController(ROBOT, SIM, reference, models.ground("sd-mpc"), config)
    time = 0.3 * reference.touchdown_time
    clock = HopClock(reference.period, reference.touchdown_time, reference.liftoff_time, SIM.dt)
    clock.reset(time, False)
    z, zdot = reference.state_at(np.array([time]))
    step = controller.step(EstimatedState(0.0, float(z[0]), float(zdot[0]), 0.0, False), clock)
    target = float(reference.thrust_at(np.array([time]))[0]) if effort == "plan-deviation" else 0.0
    assert abs(float(reference.thrust_at(np.array([time]))[0])) > 1.0  # the two targets differ
    assert step.status == "solved" and step.thrust == pytest.approx(target, abs=0.05)
    with pytest.raises(PogoXError, match="unknown effort term 'none'"):
        DapcConfig(effort="none")


def short_run(name: str, dataset: PogoXDataset, reference: SampledHop, log: Path) -> RunResult:
    """Three plan periods of controller ``name`` on the mattress with the oracle estimator."""
    models = fit_models(dataset, DapcConfig(), 1000, 1.0, 1e4)
    controller = make_controller(name, ROBOT, SIM, reference, models, DapcConfig())
    with make_plant(ROBOT, make_terrain("mattress"), SIM) as plant:
        return run_closed_loop(
            controller, plant, OracleEstimator(plant), reference, ROBOT, 3, log, progress=False
        )


@pytest.mark.parametrize("name", ["dapc", "sd-mpc", "pd"])
def test_short_closed_loop_keeps_hopping(
    name: str, dataset: PogoXDataset, reference: SampledHop, tmp_path: Path
) -> None:
    result = short_run(name, dataset, reference, tmp_path / "log.csv")
    metrics = result.metrics
    assert not metrics["fell"]
    assert metrics["touchdowns"] >= 3
    assert metrics["fallbacks"] == 0
    assert metrics["height_rmse_m"] < 0.02
    assert metrics["apex_error_m"] < 0.02
    logged = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True, dtype=None)
    assert logged.size == result.samples["time"].size == metrics["steps"]
    # the running accumulators agree with the whole log read back after the run
    error = logged["z"] - logged["z_ref"]
    assert metrics["height_rmse_m"] == pytest.approx(np.sqrt(np.mean(error**2)), rel=1e-12)
    stance = logged["contact"] == 1
    assert metrics["height_rmse_stance_m"] == pytest.approx(np.sqrt(np.mean(error[stance] ** 2)))
    np.testing.assert_array_equal(result.step_ms, logged["step_ms"])
    assert metrics["solve_ms"]["p99.9"] == pytest.approx(np.percentile(logged["step_ms"], 99.9))
    assert metrics["steps_over_period"] == np.count_nonzero(logged["step_ms"] > 5.0)
    # the collector ran at the apexes only, and is back on after the run
    assert metrics["gc"]["collections"] >= metrics["touchdowns"] - 1
    assert gc.isenabled()


def test_dapc_tracks_better_than_sd_mpc(
    dataset: PogoXDataset, reference: SampledHop, tmp_path: Path
) -> None:
    metrics = {
        name: short_run(name, dataset, reference, tmp_path / f"{name}.csv").metrics
        for name in ("dapc", "sd-mpc")
    }
    assert metrics["dapc"]["height_rmse_m"] < metrics["sd-mpc"]["height_rmse_m"]
    # the data-augmented ground model predicts the force it meets in the loop far better
    force_error = {name: m["ground_force_prediction_rmse_n"] for name, m in metrics.items()}
    assert 0 < force_error["dapc"] < 0.5 * force_error["sd-mpc"]


def batch_prediction_rmse(
    plans: list[np.ndarray | None], force: np.ndarray, contact: np.ndarray
) -> float:
    """Reference: every (plan made at k, step k + j) pair of a whole run, at once."""
    errors = [
        plan[j] - force[k + j]
        for k, plan in enumerate(plans)
        if plan is not None
        for j in range(min(plan.size, force.size - k))
        if np.isfinite(plan[j]) and contact[k + j] and np.isfinite(force[k + j])
    ]
    return float(np.sqrt(np.mean(np.square(errors)))) if errors else float("nan")


def streamed(
    plans: list[np.ndarray | None], force: np.ndarray, contact: np.ndarray, lookahead: int
) -> tuple[ForcePredictions, list[float]]:
    scorer = ForcePredictions(lookahead)
    predicted = [scorer.step(p, f, bool(c)) for p, f, c in zip(plans, force, contact, strict=True)]
    return scorer, predicted


def test_ground_force_prediction_rmse_pairs_predictions_with_later_contact_steps() -> None:
    force = np.array([0.0, 10.0, 20.0, 30.0, np.nan])
    contact = np.array([False, True, True, True, True])
    plans = [
        np.array([np.nan, 11.0, 22.0]),  # errors 1 (step 1) and 2 (step 2)
        None,  # a fallback step: no prediction
        np.array([20.0, 27.0, 5.0]),  # error 0, -3; step 4's force is unknown
        np.array([30.0, 9.0, 9.0]),  # error 0; the rest lies past the run
        np.array([np.nan]),
    ]
    expected = np.sqrt(np.mean(np.square([1.0, 2.0, 0.0, -3.0, 0.0])))
    assert streamed(plans, force, contact, 2)[0].error.value == pytest.approx(expected)
    # the logged prediction: made `lookahead` steps before, NaN without one
    assert streamed(plans, force, contact, 2)[1][2] == 22.0
    assert streamed(plans, force, contact, 1)[1][3] == 27.0
    assert np.isnan(streamed(plans, force, contact, 2)[1][1])  # before the first step
    assert np.isnan(streamed(plans, force, contact, 1)[1][2])  # step 1 made no prediction
    assert np.isnan(streamed(plans, force, contact, 4)[1][4])  # plan 0 is 3 steps long
    assert np.isnan(streamed([None] * 5, force, contact, 1)[0].error.value)
    assert np.isnan(streamed(plans, force, np.zeros(5, dtype=bool), 1)[0].error.value)


@given(st.data())
def test_streamed_force_prediction_score_matches_the_whole_run_at_once(data: st.DataObject) -> None:
    steps = data.draw(st.integers(1, 30), label="steps")
    value = st.one_of(st.floats(-50, 50), st.just(np.nan))
    plan = st.lists(value, min_size=1, max_size=8).map(np.array)
    plans = data.draw(st.lists(st.one_of(st.none(), plan), min_size=steps, max_size=steps))
    force = np.array(data.draw(st.lists(value, min_size=steps, max_size=steps)))
    contact = np.array(data.draw(st.lists(st.booleans(), min_size=steps, max_size=steps)))
    lookahead = data.draw(st.integers(0, 8), label="lookahead")
    scorer, predicted = streamed(plans, force, contact, lookahead)
    expected = batch_prediction_rmse(plans, force, contact)
    if np.isnan(expected):
        assert np.isnan(scorer.error.value)
    else:
        assert scorer.error.value == pytest.approx(expected, rel=1e-9, abs=1e-9)
    for k in range(steps):
        made = k - lookahead
        plan_k = plans[made] if made >= 0 else None
        want = plan_k[lookahead] if plan_k is not None and lookahead < plan_k.size else np.nan
        np.testing.assert_equal(predicted[k], want)


def test_diverse_cycles_spread_over_the_levels(dataset: PogoXDataset) -> None:
    chosen = diverse_cycles(dataset, 1000)
    levels = {dataset.cycle_levels[c] for c in chosen}
    assert len(levels) == min(len(chosen), len(set(dataset.cycle_levels.values())))
    counts = np.bincount(dataset.samples["cycle"].astype(int))
    assert sum(counts[c] for c in chosen) >= 1000


def test_solver_settings_parse_numbers_and_words() -> None:
    assert parse_settings(["eps_abs=1e-6", "polishing=true", "linsys=qdldl"]) == {
        "eps_abs": 1e-6,
        "polishing": True,
        "linsys": "qdldl",
    }
    with pytest.raises(PogoXError, match="KEY=VALUE"):
        parse_settings(["eps_abs"])


def test_run_command_prints_the_issue_json(
    mattress_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(
        [
            "pogox",
            "run",
            "--controller",
            "sd-mpc",
            "--cycles",
            "2",
            "--json",
            "--data",
            str(mattress_folder),
            "--plan",
            str(tmp_path / "plan"),
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert status == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(report) >= {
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
    }
    assert report["controller"] == "sd-mpc" and report["fallbacks"] == 0
    assert set(report["solve_ms"]) == {"p50", "p95", "p99", "p99.9", "max"}
    assert (tmp_path / "out" / "sd-mpc_log.csv").is_file()
    assert (tmp_path / "out" / "sd-mpc_tracking.png").stat().st_size > 0
    assert (tmp_path / "out" / "sd-mpc_force_prediction.png").stat().st_size > 0
    assert report["ground_force_prediction_rmse_n"] > 0
    assert report["height_rmse_stance_m"] > 0 and report["height_rmse_flight_m"] > 0
    assert report["plan"] == "damp"
    assert report["plan_effort_n2s"] == pytest.approx(load_plan(tmp_path / "plan").effort)
    assert report["effort"] == "plan-deviation" and report["spring_damper_fit"] == "offset"


def test_compare_pipelines_runs_each_mpc_on_each_plan(
    mattress_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plans = tmp_path / "plan"
    arguments = ["pogox", "compare", "--pipelines", "--cycles", "1", "--json"]
    arguments += ["--data", str(mattress_folder), "--plan", str(plans)]
    assert main([*arguments, "--out", str(tmp_path / "out")]) == 0
    reports = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [(r["plan"], r["controller"]) for r in reports] == [
        ("damp", "dapc"),
        ("spring-damper", "sd-mpc"),
        ("spring-damper", "dapc"),
        ("damp", "sd-mpc"),
    ]
    efforts = {
        "damp": load_plan(plans).effort,
        "spring-damper": load_plan(plans / "spring_damper").effort,
    }
    assert efforts["damp"] != efforts["spring-damper"]
    for report in reports:
        assert report["plan_effort_n2s"] == pytest.approx(efforts[report["plan"]])
        assert not report["fell"] and report["fallbacks"] == 0
    assert (tmp_path / "out" / "spring-damper_sd-mpc_log.csv").is_file()
    assert main([*arguments, "--reference", "recorded", "--out", str(tmp_path / "out2")]) == 2
    assert "--pipelines compares planned hops" in capsys.readouterr().err


def test_dapc_keeps_hopping_on_the_mhe_with_noisy_sensors(
    dataset: PogoXDataset, reference: SampledHop, tmp_path: Path
) -> None:
    models = fit_models(dataset, DapcConfig(), 1000, 1.0, 1e4)
    controller = make_controller("dapc", ROBOT, SIM, reference, models, DapcConfig())
    with make_plant(ROBOT, make_terrain("mattress"), SIM, SENSOR_NOISE) as plant:
        result = run_closed_loop(
            controller,
            plant,
            PogoXEstimator(ROBOT, SIM),
            reference,
            ROBOT,
            3,
            tmp_path / "log.csv",
            progress=False,
            seed=1,
        )
    metrics = result.metrics
    assert not metrics["fell"] and metrics["touchdowns"] >= 3
    assert metrics["fallbacks"] == 0
    assert np.isfinite(metrics["height_rmse_m"]) and metrics["height_rmse_m"] < 0.02


NAN = float("nan")


def test_a_log_reads_back_as_it_was_written(tmp_path: Path) -> None:
    rows = [
        LogRow(
            0.0,
            0.0,
            1.3,
            -0.1,
            1.3,
            0.0,
            2.5,
            0,
            float("nan"),
            0.0,
            float("nan"),
            "",
            "solved",
            0,
            0.2,
        ),
        LogRow(
            0.005,
            0.005,
            1.2,
            0.3,
            1.25,
            1e-300,
            -3.0,
            1,
            12.5,
            11.0,
            12.0,
            "ground",
            "max_iter",
            1,
            7.5,
        ),
    ]
    with RunRecorder(tmp_path / "log.csv"):
        pass
    assert all(column.size == 0 for column in read_log(tmp_path / "log.csv").values())
    with RunRecorder(tmp_path / "log.csv") as recorder:
        for row in rows:
            recorder.add(row)
    columns = read_log(tmp_path / "log.csv")
    assert list(columns) == list(LOG_FIELDS)
    for k, row in enumerate(rows):
        for name, value in zip(LOG_FIELDS, dataclasses.astuple(row), strict=True):
            np.testing.assert_equal(columns[name][k], value)
    assert columns["contact"].dtype == np.int64 and columns["status"].dtype.kind == "U"


def test_both_mpcs_hop_on_the_air_mattress_from_its_own_data(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = tmp_path / "air"
    assert (
        main(
            [
                "pogox",
                "collect",
                "--terrain",
                "air-mattress",
                "--cycles",
                "7",
                "--out",
                str(data),
                "--no-progress",
            ]
        )
        == 0
    )
    capsys.readouterr()
    common = ["--terrain", "air-mattress", "--data", str(data), "--cycles", "2", "--json"]
    common += ["--plan", str(tmp_path / "plan"), "--out", str(tmp_path / "out")]
    assert main(["pogox", "compare", *common]) == 0
    reports = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [r["controller"] for r in reports] == ["dapc", "sd-mpc", "pd"]
    for report in reports[:2]:
        assert report["terrain"] == "air-mattress"
        assert not report["fell"] and report["fallbacks"] == 0
        assert report["height_rmse_m"] < 0.02
        assert report["ground_force_prediction_rmse_n"] > 0
