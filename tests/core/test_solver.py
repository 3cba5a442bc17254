"""Compiled hybrid MPCs solved through every backend, sparse and condensed."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings

from hybrid_deepc import MPCSolver
from hybrid_deepc.backends import BackendError, SolveStatus, make_backend
from hybrid_deepc.compile import ParameterError, compile_problem
from hybrid_deepc.control import CacheThrashWarning
from hybrid_deepc.model import HybridMPC, ModelError
from problems.compliant.landing import build_landing_mpc
from tests.budget import examples
from tests.core.hybrid_problems import RandomHybrid, random_hybrids
from tests.core.test_backends import TIGHT

SOLVERS = [
    ("osqp", "sparse"),
    ("osqp", "condensed"),
    ("clarabel", "sparse"),
    ("piqp", "sparse"),
    ("daqp", "condensed"),
    ("cvxpy", "sparse"),
    ("qpsolvers:piqp", "sparse"),
]
SETTINGS = TIGHT | {"qpsolvers:piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10}}


@pytest.mark.parametrize(("solver", "form"), SOLVERS)
@settings(max_examples=examples(12))
@given(drawn=random_hybrids())
def test_every_backend_matches_the_direct_cvxpy_model(
    solver: str, form: str, drawn: tuple[RandomHybrid, list[str]]
) -> None:
    case, schedule = drawn
    mpc_solver = MPCSolver(compile_problem(case.declare()), solver, form=form, **SETTINGS[solver])
    mpc_solver.set(case.values)
    solution = mpc_solver.solve(schedule=schedule)
    reference_objective, reference_u = case.reference(schedule)
    assert solution.status == SolveStatus.SOLVED
    assert solution.objective == pytest.approx(reference_objective, rel=1e-5, abs=1e-6)
    np.testing.assert_allclose(solution["u"], reference_u, rtol=1e-5, atol=1e-5)
    assert solution["u"].shape == (case.horizon, case.nu)
    assert solution.total_time >= solution.solver_time or np.isnan(solution.solver_time)
    assert 0.0 < solution.call_time <= solution.total_time


@pytest.mark.parametrize(
    ("solver", "expected_setups"),
    [("osqp", 1), ("piqp", 7), ("clarabel", 7)],  # OSQP natively; the others once per row pattern
)
def test_switching_schedules_does_not_set_the_solver_up_again(
    solver: str, expected_setups: int
) -> None:
    case = RandomHybrid.draw(11)
    mpc_solver = MPCSolver(compile_problem(case.declare()), solver, **SETTINGS[solver])
    mpc_solver.set(case.values)
    switches = [0, 3, 6, 1, 5, 2, 4]  # 7 distinct schedules, then revisited
    for switch in switches + switches[::-1]:
        schedule = ["free"] * switch + ["coupled"] * (case.horizon - switch)
        solution = mpc_solver.solve(schedule=schedule)
        assert solution.found
        objective, _ = case.reference(schedule)
        assert solution.objective == pytest.approx(objective, rel=1e-5, abs=1e-6)
    assert mpc_solver.setup_calls == expected_setups


def test_daqp_on_the_sparse_form_takes_each_schedules_row_types_when_it_changes() -> None:
    case = RandomHybrid.draw(14)
    mpc_solver = MPCSolver(compile_problem(case.declare()), "daqp", form="sparse")
    mpc_solver.set(case.values)
    for switch in [0, 3, 6, 3, 3, 0, 6]:  # the row types change with the schedule
        schedule = ["free"] * switch + ["coupled"] * (case.horizon - switch)
        solution = mpc_solver.solve(schedule=schedule)
        objective, u = case.reference(schedule)
        assert solution.form == "sparse"
        assert solution.objective == pytest.approx(objective, rel=1e-6, abs=1e-7)
        np.testing.assert_allclose(solution["u"], u, rtol=1e-5, atol=1e-5)


def test_new_schedules_are_solved_on_the_sparse_form_while_condensing_in_the_background() -> None:
    case = RandomHybrid.draw(15)
    compiled = compile_problem(case.declare())
    mpc_solver = MPCSolver(compiled, "daqp", new_schedules="background")
    mpc_solver.set(case.values)
    for switch in [0, 4, 2]:
        schedule = ["free"] * switch + ["coupled"] * (case.horizon - switch)
        objective, u = case.reference(schedule)
        first = mpc_solver.solve(schedule=schedule)  # not condensed yet: never waits for it
        assert first.form == "sparse" and first.found
        assert first.objective == pytest.approx(objective, rel=1e-6, abs=1e-7)
        mpc_solver.wait_for_schedules()
        ready = mpc_solver.solve(schedule=schedule)
        assert ready.form == "condensed"
        assert ready.objective == pytest.approx(objective, rel=1e-6, abs=1e-7)
        np.testing.assert_allclose(ready["u"], u, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(ready.x, first.x, rtol=1e-6, atol=1e-6)
    with pytest.raises(BackendError, match="pass the solver name"):
        MPCSolver(compiled, make_backend("daqp"), new_schedules="background")


def test_schedule_evictions_are_counted_and_a_thrashing_cache_is_warned_about() -> None:
    case = RandomHybrid.draw(16)
    mpc_solver = MPCSolver(compile_problem(case.declare()), "daqp", max_cached_schedules=2)
    mpc_solver.set(case.values)
    cycle = [["free"] * k + ["coupled"] * (case.horizon - k) for k in (0, 2, 4)]
    for schedule in cycle:
        mpc_solver.solve(schedule=schedule)
    assert (mpc_solver.evictions, mpc_solver.returns) == (1, 0)
    mpc_solver.solve(schedule=cycle[0])  # evicted, back: set up again
    assert (mpc_solver.evictions, mpc_solver.returns) == (2, 1)
    mpc_solver.solve(schedule=cycle[0])  # kept: nothing evicted
    assert (mpc_solver.evictions, mpc_solver.returns) == (2, 1)
    with pytest.warns(CacheThrashWarning, match="2 schedules condensed and set up again"):
        mpc_solver.solve(schedule=cycle[1])  # the second to come back: a cache's worth
    assert (mpc_solver.evictions, mpc_solver.returns) == (3, 2)
    new = ["coupled"] * 3 + ["free"] * (case.horizon - 3)
    mpc_solver.solve(schedule=new)  # a new schedule evicts, but nothing came back
    assert (mpc_solver.evictions, mpc_solver.returns) == (4, 2)


def test_condensed_form_sets_up_once_per_distinct_schedule() -> None:
    case = RandomHybrid.draw(12)
    mpc_solver = MPCSolver(compile_problem(case.declare()), "daqp")
    assert mpc_solver.form == "condensed"
    mpc_solver.set(case.values)
    for switch in [0, 3, 6, 3, 0, 6, 3]:
        mpc_solver.solve(schedule=["free"] * switch + ["coupled"] * (case.horizon - switch))
    assert mpc_solver.setup_calls == 3


def test_warm_start_reduces_osqp_iterations_on_a_shifted_reference() -> None:
    compiled = compile_problem(build_landing_mpc(20, 10))

    def iterations(warm: bool) -> int:
        solver = MPCSolver(compiled, "osqp", warm_starting=warm, eps_abs=1e-6, eps_rel=1e-6)
        solver.set({"surface.u_ini": np.zeros((10, 1)), "surface.y_ini": np.zeros((10, 1))})
        total = 0
        for k in range(40):
            solver.set(x0=[0.05, -0.5], z_ref=np.full(21, -0.01 + 1e-4 * k))
            solution = solver.solve(schedule=["air"] * 5 + ["contact"] * 15)
            assert solution.found
            total += solution.iterations if k else 0
        return total

    assert iterations(warm=True) < 0.7 * iterations(warm=False)


@pytest.mark.parametrize(("solver", "form"), [("osqp", "sparse"), ("daqp", "condensed")])
def test_cold_solves_start_from_zero_and_give_the_same_answer(solver: str, form: str) -> None:
    compiled = compile_problem(build_landing_mpc(20, 10))
    mpc_solver = MPCSolver(compiled, solver, form=form, **SETTINGS[solver])
    mpc_solver.set({"surface.u_ini": np.zeros((10, 1)), "surface.y_ini": np.zeros((10, 1))})
    schedule = ["air"] * 5 + ["contact"] * 15
    counts = {True: [], False: []}
    for k in range(6):
        mpc_solver.set(x0=[0.05, -0.5], z_ref=np.full(21, -0.01 + 1e-4 * k))
        warm = mpc_solver.solve(schedule=schedule)
        cold = mpc_solver.solve(schedule=schedule, warm_start=False)
        assert warm.found and cold.found
        assert cold.objective == pytest.approx(warm.objective, rel=1e-6)
        counts[True].append(warm.iterations)
        counts[False].append(cold.iterations)
    # warm solves start from the previous step's solution, cold ones from zero
    assert sum(counts[False][1:]) > sum(counts[True][1:])


def _infeasible_problem() -> HybridMPC:
    mpc = HybridMPC(horizon=4, modes=("a", "b"))
    x = mpc.state("x")
    u = mpc.input("u", lb=-1.0, ub=1.0)
    mpc.constrain(x[1:] == x[:-1] + u)
    mpc.constrain(x[:1] == 0.0 * u[:1] + mpc.parameter("x0"))
    mpc.constrain(x[-1:] >= 10.0, name="unreachable")
    mpc.minimize(u)
    return mpc


@pytest.mark.parametrize(("solver", "form"), SOLVERS)
def test_infeasible_problem_reports_infeasible(solver: str, form: str) -> None:
    mpc_solver = MPCSolver(compile_problem(_infeasible_problem()), solver, form=form)
    solution = mpc_solver.solve(parameters={"x0": 0.0})
    assert not solution.found
    assert solution.x is None
    assert np.isnan(solution.objective)
    if solver == "daqp":  # DAQP gives no certificate to check: not said infeasible
        assert solution.status == SolveStatus.NUMERICAL_ERROR
        assert solution.raw.info["reported"] == "primal_infeasible"
    elif not solver.startswith("qpsolvers"):  # qpsolvers only reports "no solution"
        assert solution.status == SolveStatus.PRIMAL_INFEASIBLE
    with pytest.raises(KeyError, match="no values"):
        solution["u"]


def test_parameter_never_set_raises_at_solve() -> None:
    case = RandomHybrid.draw(13)
    mpc_solver = MPCSolver(compile_problem(case.declare()), "osqp")
    values = dict(case.values)
    values.pop("w.y_ini")
    mpc_solver.set(values)
    with pytest.raises(ParameterError, match=r"parameters never set: \['w.y_ini'\]"):
        mpc_solver.solve(schedule="free")
    with pytest.raises(ParameterError, match="'x0' has a non-finite value"):
        mpc_solver.set(x0=[np.nan, 0.0])


def test_parameter_view_writes_are_what_the_next_solve_uses() -> None:
    case = RandomHybrid.draw(17)
    by_set = MPCSolver(compile_problem(case.declare()), "clarabel", **SETTINGS["clarabel"])
    by_view = MPCSolver(compile_problem(case.declare()), "clarabel", **SETTINGS["clarabel"])
    by_set.set(case.values)
    for name, value in case.values.items():
        view = by_view.parameter_view(name)
        view[...] = np.reshape(value, view.shape)
    np.testing.assert_array_equal(by_view.theta, by_set.theta)
    expected = by_set.solve(schedule="coupled")["u"]
    np.testing.assert_allclose(by_view.solve(schedule="coupled")["u"], expected, atol=1e-8)
    by_view.parameter_view("x0")[0, 0] += 0.5  # the view stays bound to the parameter vector
    by_set.set(x0=by_view.theta[by_view.compiled.parameters["x0"].indices])
    np.testing.assert_allclose(
        by_view.solve(schedule="coupled")["u"], by_set.solve(schedule="coupled")["u"], atol=1e-8
    )
    with pytest.raises(ParameterError, match="unknown parameter 'nope'"):
        by_view.parameter_view("nope")


@pytest.mark.parametrize(("solver", "form"), [("osqp", "sparse"), ("daqp", "condensed")])
@pytest.mark.filterwarnings("ignore:overflow encountered in matmul")  # the 1e200 products
def test_non_finite_values_never_reach_the_solver(solver: str, form: str) -> None:
    case = RandomHybrid.draw(18)
    mpc_solver = MPCSolver(compile_problem(case.declare()), solver, form=form)
    mpc_solver.set(case.values)
    assert mpc_solver.solve(schedule="coupled").found
    x0 = mpc_solver.parameter_view("x0")
    good = x0.copy()
    x0[0, 1] = np.nan  # written past set()'s checks
    with pytest.raises(ParameterError, match="'x0' has a non-finite value at step 0, channel 1"):
        mpc_solver.solve(schedule="coupled")
    x0[0, 1] = 1e200  # finite, but its products are not meaningful QP data
    with pytest.raises(ParameterError, match="larger than 1e\\+150"):
        mpc_solver.solve(schedule="coupled")
    x0[...] = good
    assert mpc_solver.solve(schedule="coupled").found


@pytest.mark.parametrize(("solver", "form"), [("osqp", "sparse"), ("daqp", "condensed")])
def test_a_non_finite_float_array_given_to_set_is_named_by_the_next_solve(
    solver: str, form: str
) -> None:
    case = RandomHybrid.draw(20)
    mpc_solver = MPCSolver(compile_problem(case.declare()), solver, form=form, **TIGHT[solver])
    mpc_solver.set(case.values)
    expected = mpc_solver.solve(schedule="coupled")["u"]
    x_ref = np.array(mpc_solver.parameter_view("x_ref"))
    bad = x_ref.copy()
    bad[2, 1] = np.inf
    mpc_solver.set(x_ref=bad)  # an exactly shaped float array: written as it is
    with pytest.raises(ParameterError, match="'x_ref' has a non-finite value at step 2, channel 1"):
        mpc_solver.solve(schedule="coupled")
    with pytest.raises(ParameterError, match="'x_ref' has a non-finite value at step 2, channel 1"):
        mpc_solver.set(x_ref=bad.tolist())  # anything else is checked by set() itself
    mpc_solver.set(x_ref=x_ref)
    np.testing.assert_allclose(mpc_solver.solve(schedule="coupled")["u"], expected, atol=1e-6)


def test_an_encoded_schedule_of_any_integer_type_is_one_schedule() -> None:
    case = RandomHybrid.draw(19)
    mpc_solver = MPCSolver(compile_problem(case.declare()), "daqp")
    mpc_solver.set(case.values)
    codes = mpc_solver.compiled.encode_schedule(["free"] * 2 + ["coupled"] * (case.horizon - 2))
    for dtype in (np.int64, np.int32, np.uint8, np.int64):
        assert mpc_solver.solve(schedule=codes.astype(dtype)).found
    assert mpc_solver.setup_calls == 1
    with pytest.raises(ModelError, match="encoded schedule must be shaped"):
        mpc_solver.solve(schedule=np.full(case.horizon, 7))


def test_landing_example_runs() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "problems.compliant.landing"], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("solved")


def test_prepare_does_the_setup_work_before_the_loop() -> None:
    case = RandomHybrid.draw(14)
    mpc_solver = MPCSolver(compile_problem(case.declare()), "daqp")
    schedules = [["free"] * k + ["coupled"] * (case.horizon - k) for k in range(case.horizon + 1)]
    mpc_solver.prepare(schedules)
    assert mpc_solver.setup_calls == case.horizon + 1
    mpc_solver.set(case.values)
    for schedule in schedules:
        solution = mpc_solver.solve(schedule=schedule)
        objective, _ = case.reference(schedule)
        assert solution.objective == pytest.approx(objective, rel=1e-5, abs=1e-6)
    assert mpc_solver.setup_calls == case.horizon + 1


def test_a_backend_instance_serves_one_condensed_schedule_only() -> None:
    case = RandomHybrid.draw(15)
    mpc_solver = MPCSolver(compile_problem(case.declare()), make_backend("daqp"), form="condensed")
    mpc_solver.set(case.values)
    assert mpc_solver.solve(schedule="free").found
    with pytest.raises(BackendError, match="pass the solver name 'daqp'"):
        mpc_solver.solve(schedule="coupled")


def _rate_limited_tracking() -> HybridMPC:
    """Inputs only, no equality row: ``min sum (u - ref)^2``, ``|u| <= 1``, ``u+ - u <= 0.5``."""
    mpc = HybridMPC(horizon=4, modes=("only",), dt=0.1)
    u = mpc.input("u", lb=-1.0, ub=1.0)
    reference = mpc.parameter("ref", steps=4)
    mpc.parameter("unused")  # enters no QP vector
    mpc.constrain(u[1:] - u[:-1] <= 0.5, name="rate")
    mpc.minimize(u - reference, 1.0)
    return mpc


@pytest.mark.parametrize(("solver", "form"), [("daqp", "condensed"), ("osqp", "sparse")])
@pytest.mark.parametrize("dense_max_entries", [250_000, 0])  # dense and sparse parameter maps
def test_problem_without_equality_rows_and_a_nan_in_an_unused_parameter(
    solver: str, form: str, dense_max_entries: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("hybrid_deepc.numerics.DENSE_MAX_ENTRIES", dense_max_entries)
    compiled = compile_problem(_rate_limited_tracking())
    mpc_solver = MPCSolver(compiled, solver, form=form, **TIGHT[solver])
    mpc_solver.set(ref=[[2.0], [0.0], [-3.0], [0.2]], unused=[0.0])
    solution = mpc_solver.solve()
    # clipped to the bounds, then the rate limit holds the last step at u_3 + 0.5
    np.testing.assert_allclose(solution["u"][:, 0], [1.0, 0.0, -1.0, -0.5], atol=1e-6)
    assert 0.0 < solution.call_time <= solution.total_time
    mpc_solver.parameter_view("unused")[...] = np.nan
    with pytest.raises(ParameterError, match="'unused' has a non-finite value"):
        mpc_solver.solve()


def test_call_time_is_this_solves_own_after_preparing_schedules() -> None:
    case = RandomHybrid.draw(21)
    mpc_solver = MPCSolver(compile_problem(case.declare()), "clarabel")
    mpc_solver.set(case.values)
    mpc_solver.prepare(
        [["free"] * k + ["coupled"] * (case.horizon - k) for k in range(case.horizon + 1)]
    )
    solution = mpc_solver.solve(schedule="coupled")
    assert solution.found and 0.0 < solution.call_time <= solution.total_time


def test_a_failed_first_setup_leaves_the_solver_usable() -> None:
    class FailsOnce(type(make_backend("osqp"))):  # type: ignore[misc]
        failures = 1

        def _setup(self, *args: object) -> None:
            if self.failures:
                self.failures -= 1
                raise BackendError("the solver rejected the problem once")
            super()._setup(*args)

    case = RandomHybrid.draw(22)
    compiled = compile_problem(case.declare())
    mpc_solver = MPCSolver(compiled, FailsOnce(**TIGHT["osqp"]), form="sparse")
    mpc_solver.set(case.values)
    with pytest.raises(BackendError, match="rejected the problem once"):
        mpc_solver.solve(schedule="coupled")
    solution = mpc_solver.solve(schedule="coupled")
    objective, _ = case.reference(["coupled"] * case.horizon)
    assert solution.objective == pytest.approx(objective, rel=1e-5, abs=1e-6)
    assert mpc_solver.setup_calls == 1


@pytest.mark.parametrize("backend", ["daqp", "clarabel", "osqp", "piqp"])
def test_condensed_form_certifies_a_row_the_parameters_fix_out_of_bounds(backend: str) -> None:
    """x[0] = x0 = 2 against x <= 1: the condensed QP cannot enforce the row; its certificate."""
    mpc = HybridMPC(horizon=3)
    x = mpc.state("x", ub=1.0)
    u = mpc.input("u", lb=-1.0, ub=1.0)
    x0 = mpc.parameter("x0")
    mpc.constrain(x[1:] == 0.5 * x[:-1] + u)
    mpc.constrain(x[:1] == x0)
    mpc.minimize(u, 1.0)
    solver = MPCSolver(compile_problem(mpc), backend, form="condensed")
    solver.set(x0=2.0)
    solution = solver.solve()
    assert solution.status == SolveStatus.PRIMAL_INFEASIBLE
    assert solution.raw.info["reason"] == "a row the condensed QP cannot enforce is violated"
    solver.set(x0=0.5)  # inside the bound: the same rows checked, satisfied
    assert solver.solve().status == SolveStatus.SOLVED


def test_a_checked_row_without_a_valid_certificate_is_a_numerical_error() -> None:
    """The Farkas certificate of a violated checked row is verified before it is believed."""
    from hybrid_deepc.backends.solution import QPSolution
    from hybrid_deepc.compile.condensed import Condenser
    from hybrid_deepc.control.solver import _checked_row_failure

    mpc = HybridMPC(horizon=2)
    x = mpc.state("x", ub=1.0)
    u = mpc.input("u", lb=-1.0, ub=1.0)
    x0 = mpc.parameter("x0")
    mpc.constrain(x[1:] == x[:-1] + u)
    mpc.constrain(x[:1] == x0)
    mpc.minimize(u, 1.0)
    qp = compile_problem(mpc)
    condensed = Condenser(qp).condense(qp.encode_schedule(None))
    assert condensed.check_rows.size
    raw = QPSolution.failed(SolveStatus.SOLVED)
    inside = qp.pack_parameters({"x0": 0.5})
    # a point violating the fixed row while its equalities say x[0] = 0.5: no certificate
    point = np.zeros(qp.n)
    point[condensed.check_A[0] != 0] = 3.0
    failed = _checked_row_failure(raw, condensed, point, inside)
    assert failed.status == SolveStatus.NUMERICAL_ERROR
    assert failed.info["reported"] == "primal_infeasible"
    outside = qp.pack_parameters({"x0": 2.0})
    failed = _checked_row_failure(raw, condensed, point, outside)
    assert failed.status == SolveStatus.PRIMAL_INFEASIBLE
