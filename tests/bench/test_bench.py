"""The benchmark: its quick run's outputs, its scoring, and its independent formulations.

Times are never asserted.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hybrid_deepc.compile import compile_problem
from hybrid_deepc.control import MPCSolver
from hybrid_deepc.data import Trajectory
from hybrid_deepc.model import HybridMPC
from hybrid_deepc.predictors import DataTransitionMatrix
from problems.pogox.control.dapc import DapcConfig, build_hybrid_mpc
from problems.pogox.estimation.mhe import PogoXEstimator
from problems.pogox.ground.data_augmented import DataAugmentedGround
from problems.pogox.robot.params import RobotParams, SimulationParams
from solvers_bench.cases.dapc import dapc_parameters, dapc_writer
from solvers_bench.cases.mhe import mhe_parameters, mhe_writer
from solvers_bench.cases.recording import RecordingSolver, warmup_length
from solvers_bench.metrics import Scorer, Tier, shifted_geometric_mean
from solvers_bench.modelling import CasadiModeller, CvxpyModeller
from solvers_bench.reference import CLARABEL_TIGHT
from solvers_bench.runner import Case, Contender, Outcome, Reference, Step, run_contenders
from tests.pogox.test_mhe import synthetic_hops

pytestmark = pytest.mark.integration

KEYS = {
    "case": str,
    "contender": str,
    "p50_us": float,
    "p95_us": float,
    "max_us": float,
    "solver_us": float,
    "success_rate": float,
    "objective_rel_error": float,
}

#: CasADi's OSQP as an independent reference.
OSQP_TIGHT = {"eps_abs": 1e-9, "eps_rel": 1e-9, "verbose": False}


def test_quick_run_writes_the_json_table_and_plot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The whole ``--quick`` run, CI's smoke test of every case it runs."""
    from hybrid_deepc.cli import main

    monkeypatch.chdir(tmp_path)  # the DAPC case collects its dataset in runs/pogox/
    assert main(["bench", "--quick", "--json", "--out", str(tmp_path)]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert printed == saved
    assert {entry["case"] for entry in saved} == {
        "dapc",
        "dapc-cold",
        "dapc-horizon-10",
        "dapc-horizon-20",
        "data-1000",
        "data-10000",
        "mhe",
    }
    for entry in saved:
        for key, kind in KEYS.items():
            assert isinstance(entry[key], kind), key
        assert entry["p50_us"] <= entry["p95_us"] <= entry["max_us"]
        assert 0.0 <= entry["success_rate"] <= 1.0
        assert math.isfinite(entry["objective_rel_error"])
        assert entry["steps"] >= 196  # one recorded hop less the warm-up in --quick
        if entry["family"] == "hybrid_deepc":
            # the solver library's calls are timed by the backend, inside each timed step
            assert 0.0 < entry["solver_call_us"] <= entry["max_us"]
            assert math.isfinite(entry["call_overhead_us"]) and math.isfinite(entry["overhead_us"])
    best = {entry["contender"]: entry for entry in saved if entry["case"] == "dapc"}
    assert best["hd:daqp/condensed"]["success_rate"] == 1.0
    assert best["hd:daqp/condensed"]["objective_rel_error"] < 1e-4
    table = (tmp_path / "bench.md").read_text()
    assert "### data scaling" in table and "DataTransitionMatrix.fit" in table
    assert "## Goals (PogoX DAPC sequential case)" in table
    assert (tmp_path / "bench.png").stat().st_size > 0


@pytest.fixture(scope="module")
def dapc_problem() -> tuple[object, DataTransitionMatrix, DapcConfig]:
    """The DAPC compiled with a predictor fitted on random PogoX-shaped data."""
    rng = np.random.default_rng(3)
    data = Trajectory(rng.standard_normal((400, 2)) * 0.02, rng.standard_normal((400, 1)))
    ground = DataAugmentedGround([data], t_ini=30, lambda_g=1.0, lambda_y=1e4)
    config = DapcConfig()
    predictor = ground.predictor(config.horizon)
    mpc = build_hybrid_mpc(RobotParams(), SimulationParams(), ground, config)
    return compile_problem(mpc), predictor, config


def _step(compiled: object, codes: list[int]) -> object:
    recorder = RecordingSolver(MPCSolver(compiled, "clarabel", **CLARABEL_TIGHT))
    t = np.linspace(0.0, 0.1, 21)
    recorder.set(
        x0=[0.47, -0.8],
        x_ref=np.column_stack([0.47 - 0.8 * t, np.full(21, -0.8)]),
        u_plan=np.linspace(0.0, 8.0, 20)[:, None],
    )
    recorder.set({"ground.u_ini": np.full((30, 2), 0.01), "ground.y_ini": np.full((30, 1), 2.0)})
    solution = recorder.solve(schedule=np.array(codes))
    assert solution.found
    return recorder.steps[-1], solution


@pytest.mark.parametrize("tool", ["cvxpy", "casadi"])
def test_usual_way_dapc_is_the_compiled_problem(dapc_problem, tool: str) -> None:
    compiled, predictor, config = dapc_problem
    step, solution = _step(compiled, [0] * 6 + [1] * 14)
    modeller = (
        CvxpyModeller("CLARABEL", CLARABEL_TIGHT)
        if tool == "cvxpy"
        else CasadiModeller("osqp", {"osqp": OSQP_TIGHT})
    )
    dapc_writer(predictor, config)(modeller)
    modeller.finish()
    modeller.set(dapc_parameters(step))
    answer = modeller.solve()
    assert answer.solved
    assert answer.objective == pytest.approx(solution.objective, rel=1e-6)
    np.testing.assert_allclose(answer.values["u"], solution["u"][:, 0], atol=1e-4)


def test_scoring_accepts_the_optimum_and_rejects_a_perturbed_point(dapc_problem) -> None:
    compiled, _, _ = dapc_problem
    step, solution = _step(compiled, [1] * 4 + [0] * 16)
    scorer = Scorer(compiled, Tier())
    primal, dual, gap, objective = scorer.residuals(step, solution.x)
    assert primal < 1e-9 and dual < 1e-6 and gap < 1e-6
    assert objective == pytest.approx(solution.objective)
    moved = solution.x.copy()
    moved[compiled.variables["u"].indices] += 0.01
    primal, dual, _, worse = scorer.residuals(step, moved)
    assert primal > 1e-6 and worse > objective


def test_warmup_covers_every_schedule_and_shgm_charges_failures(dapc_problem) -> None:
    compiled, _, _ = dapc_problem
    steps = [_step(compiled, codes)[0] for codes in ([0] * 20, [1] * 20, [0] * 20, [1] * 20)]
    assert warmup_length(steps) == 2
    times = np.full(4, 1e-4)
    assert shifted_geometric_mean(times, np.ones(4, bool)) == pytest.approx(1e-4)
    assert shifted_geometric_mean(times, np.array([True, True, True, False])) > 1e-4


@pytest.mark.parametrize("tool", ["cvxpy", "casadi"])
def test_usual_way_mhe_is_the_compiled_window_qp(tool: str) -> None:
    """A window of the PogoX MHE with stance rows (no contact channel) and lost readings."""
    thrusts, measurements, _ = synthetic_hops(52, seed=6)
    measurements[45] = dataclasses.replace(measurements[45], z=np.nan, accel_z=np.nan)
    estimator = PogoXEstimator(solver="clarabel", solver_wrapper=RecordingSolver, **CLARABEL_TIGHT)
    window, recorder = estimator.window, estimator.solver
    for thrust, measurement in zip(thrusts, measurements, strict=True):
        estimator.update(thrust, measurement)
    step = recorder.steps[-1]  # rows 42..51: stance with a lost reading, then flight
    modes = {recorder.compiled.modes[code] for code in step.codes}
    assert len(modes) >= 3
    # the library's answer from DAQP (active set, exact on its working set)
    solver = MPCSolver(recorder.compiled, "daqp")
    solver.set(step.values)
    solution = solver.solve(schedule=step.codes)
    modeller = (
        CvxpyModeller("CLARABEL", CLARABEL_TIGHT)
        if tool == "cvxpy"
        else CasadiModeller("osqp", {"osqp": {**OSQP_TIGHT, "max_iter": 100_000}})
    )
    mhe_writer(window)(modeller)
    modeller.finish()
    modeller.set(mhe_parameters(window)(step))
    answer = modeller.solve()
    assert answer.solved
    assert answer.objective == pytest.approx(solution.objective, rel=1e-6)
    np.testing.assert_allclose(answer.values["x"], solution["x"].ravel(), atol=1e-5)


@pytest.mark.parametrize("scaling", ["off", "equilibrate"])
def test_hand_written_anchors_give_the_answers_of_the_contenders_they_measure(
    scaling: str,
) -> None:
    from hybrid_deepc.backends.residuals import Tier as ResidualTier
    from solvers_bench.contenders import make_contender
    from solvers_bench.runner import Case, Reference, Step, compare_anchors, run_contenders
    from tests.core.hybrid_problems import RandomHybrid

    problem = RandomHybrid.draw(23, horizon=5)
    compiled = compile_problem(problem.declare(), scaling=scaling)
    assert (compiled.scaling is None) == (scaling == "off")
    rng = np.random.default_rng(23)
    steps = []
    for k in range(40):  # a closed loop's drift of x0 and x_ref, schedules switching
        values = {name: np.asarray(value, dtype=float) for name, value in problem.values.items()}
        values["x0"] = values["x0"] + 0.05 * rng.standard_normal(values["x0"].shape)
        values["x_ref"] = values["x_ref"] + 0.02 * k
        switch = int(rng.integers(0, problem.horizon + 1))
        schedule = ["free"] * switch + ["coupled"] * (problem.horizon - switch)
        steps.append(Step(values, compiled.encode_schedule(schedule)))
    names = ["hd:daqp/condensed", "hand:daqp", "hd:osqp/sparse", "hand:osqp"]
    case = Case("anchors", "", compiled, steps, None, None, names, warmup=5, readout="u")
    contenders = [make_contender(name) for name in names]
    reference = Reference(np.zeros(len(steps)), 0.0)
    rows = run_contenders(case, contenders, reference, ResidualTier(), 0)
    compare_anchors(rows, {c.name: c.anchors for c in contenders if c.anchors})
    by_name = {row["contender"]: row for row in rows}
    for anchor in ("hand:daqp", "hand:osqp"):
        row = by_name[anchor]
        assert row["success_rate"] == 1.0 and by_name[row["anchors"]]["success_rate"] == 1.0
        assert row["anchor_compared"] == len(steps)
        assert row["anchor_readout_diff"] < 1e-8, anchor
        assert row["anchor_x_diff"] < 1e-8, anchor
        assert math.isfinite(row["anchor_ratio"]) and row["anchor_ratio"] > 0


def test_the_adapt_case_reports_every_measurement_against_its_goal(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``bench --case adapt --quick``: the entries and the report section (times not asserted)."""
    from hybrid_deepc.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--case", "adapt", "--quick", "--json", "--out", str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == saved
    assert [entry["contender"] for entry in saved] == [
        "gram-update",
        "model-refresh",
        "solver-refresh hd:daqp/condensed",
        "solver-refresh hd:daqp/condensed background",
        "solver-refresh hd:daqp/condensed background, until condensed",
        "solver-refresh hd:osqp/sparse",
    ]
    for entry in saved:
        assert entry["case"] == "adapt"
        assert 0 < entry["p50_ms"] <= entry["p95_ms"] <= entry["max_ms"]
    gram, _, daqp, *_ = saved
    assert gram["accepted"] + gram["rejected"] == gram["samples"]
    assert gram["goal_ms"] == 0.2 and daqp["goal_ms"] == 20.0
    assert daqp["schedules"] >= 4  # the four contact-sequence types at least
    report = (tmp_path / "bench.md").read_text()
    assert "## adapt: online adaptation" in report and "solver-refresh hd:daqp/condensed" in report


def test_contenders_take_turns_in_an_order_shuffled_every_round() -> None:
    """Every contender replays every step once, in order, behind every other contender in turn.

    Under a rotation each contender always followed the same one (whose step
    sets the CPU caches the next one finds).
    """
    mpc = HybridMPC(horizon=2, modes=("only",))
    x, u = mpc.state("x"), mpc.input("u", lb=-1.0, ub=1.0)
    mpc.constrain(x[:1] == mpc.parameter("x0", dim=1))
    mpc.constrain(x[1:] == x[:-1] + u)
    mpc.minimize(x, 1.0)
    compiled = compile_problem(mpc)
    log: list[tuple[str, float]] = []

    class Logged(Contender):
        def __init__(self, name: str) -> None:
            self.name, self.settings = name, {}

        def prepare(self, case: Case) -> None:
            pass

        def step(self, step: Step) -> Outcome:
            log.append((self.name, float(step.values["x0"][0, 0])))
            return Outcome(False, None, math.nan, 0)

        def decision_vector(self, outcome: Outcome) -> None:
            return None

    count = 30
    codes = compiled.encode_schedule(None)
    steps = [Step({"x0": np.full((1, 1), float(i))}, codes) for i in range(count)]
    case = Case("toy", "", compiled, steps, writer=None, parameters=None, contenders=[], warmup=0)
    names = ["a", "b", "c", "d"]
    reference = Reference(np.zeros(count), 0.0)
    rows = run_contenders(case, [Logged(name) for name in names], reference, Tier(), seed=0)
    assert [row["steps"] for row in rows] == [count] * len(names)
    for name in names:
        assert [value for who, value in log if who == name] == list(range(count))
    for name in names:
        behind = {log[i - 1][0] for i in range(1, len(log)) if log[i][0] == name}
        assert behind - {name} == set(names) - {name}
