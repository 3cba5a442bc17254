"""Predictor value updates without recompiling: every backend and form against a fresh compile."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybrid_deepc import HybridMPC, MPCSolver, compile_problem
from hybrid_deepc.compile.scaling import ScalingMode
from hybrid_deepc.data import Trajectory
from hybrid_deepc.errors import PredictorError
from hybrid_deepc.predictors import DataTransitionMatrix, StaticLaw

#: Backend, form and settings tight enough that two solves of one QP agree to 1e-8.
BACKENDS = [
    ("osqp", "sparse", {"eps_abs": 1e-11, "eps_rel": 1e-11, "max_iter": 200000}),
    ("piqp", "sparse", {}),
    ("clarabel", "sparse", {}),
    ("daqp", "sparse", {}),
    ("daqp", "condensed", {}),
    ("piqp", "condensed", {}),
    ("clarabel", "condensed", {}),
    ("osqp", "condensed", {"eps_abs": 1e-11, "eps_rel": 1e-11, "max_iter": 200000}),
    ("cvxpy", "sparse", {}),
    ("qpsolvers:clarabel", "sparse", {}),
]
T_INI = 2


def plant_data(pole: float, gain: float, samples: int = 120) -> Trajectory:
    """A first-order plant excited by a fixed multi-sine (exact data, persistently exciting
    of order 10)."""
    t = np.arange(samples)
    u = sum(np.sin(w * t + w) / (1 + i) for i, w in enumerate((0.4, 0.9, 1.5, 2.1, 2.7)))
    y = np.zeros(samples)
    for k in range(1, samples):
        y[k] = pole * y[k - 1] + gain * u[k - 1]
    return Trajectory(u[:, None], y[:, None], dt=0.1)


@dataclass
class Case:
    horizon: int
    plants: tuple[tuple[float, float], tuple[float, float]]
    laws: tuple[tuple[float, float, float], tuple[float, float, float]]
    u_max: float
    history: np.ndarray
    reference: np.ndarray
    scaling: ScalingMode

    def predictors(self, which: int) -> tuple[DataTransitionMatrix, StaticLaw]:
        pole, gain = self.plants[which]
        k, c, offset = self.laws[which]
        plant = DataTransitionMatrix.fit(plant_data(pole, gain), T_INI, self.horizon, 1e-3, 1.0)
        return plant, StaticLaw([[-k, -c]], [offset], self.horizon)

    def problem(self, which: int) -> HybridMPC:
        """A plant predictor, a mode-gated deformation and a spring-damper law on it."""
        plant, law = self.predictors(which)
        N = self.horizon
        mpc = HybridMPC(N, modes=("flight", "ground"))
        u = mpc.input("u", lb=-self.u_max, ub=self.u_max)
        y, d, F = mpc.auxiliary("y"), mpc.auxiliary("d"), mpc.auxiliary("F")
        mpc.data_dynamics("plant", plant, inputs=u, output=y)
        mpc.constrain(d == y, when="ground")
        mpc.constrain(d == 0, when="flight")
        mpc.data_dynamics("law", law, inputs=[d, u], output=F)
        r = mpc.parameter("r", steps=N)
        mpc.minimize(y - r, 1.0)
        mpc.minimize(u, 0.1)
        mpc.minimize(F, 0.01)
        return mpc

    @property
    def values(self) -> dict[str, np.ndarray]:
        return {
            "r": self.reference[:, None],
            "plant.u_ini": self.history[:T_INI, None],
            "plant.y_ini": self.history[T_INI:, None],
        }

    @property
    def schedules(self) -> list[list[str]]:
        N = self.horizon
        return [["flight"] * N, ["ground"] * N, ["flight"] * (N // 2) + ["ground"] * (N - N // 2)]


@st.composite
def cases(draw: st.DrawFn) -> Case:
    horizon = draw(st.integers(2, 5))
    plant = st.tuples(st.floats(0.2, 0.9), st.floats(0.3, 1.5))
    law = st.tuples(st.floats(0.5, 10.0), st.floats(0.0, 2.0), st.floats(-3.0, 3.0))
    values = st.floats(-1.0, 1.0)
    return Case(
        horizon=horizon,
        plants=(draw(plant), draw(plant)),
        laws=(draw(law), draw(law)),
        u_max=draw(st.floats(0.2, 2.0)),
        history=np.array(draw(st.lists(values, min_size=2 * T_INI, max_size=2 * T_INI))),
        reference=np.array(draw(st.lists(values, min_size=horizon, max_size=horizon))),
        scaling=draw(st.sampled_from(["signals", "equilibrate", "off"])),
    )


def solutions(solver: MPCSolver, case: Case) -> list[np.ndarray]:
    found = []
    for schedule in case.schedules:
        solution = solver.solve(schedule)
        assert solution.found, (solver.solver_name, solution.status)
        found.append(solution.x)
    return found


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=cases())
def test_an_updated_solver_solves_like_a_fresh_compile_with_the_new_predictors(case: Case) -> None:
    new_plant, new_law = case.predictors(1)
    for name, form, options in BACKENDS:
        solver = MPCSolver(compile_problem(case.problem(0), case.scaling), name, form, **options)
        solver.set(case.values)
        solver.prepare(case.schedules)
        solutions(solver, case)
        solver.update_predictor("plant", new_plant)
        solver.update_predictor("law", new_law)
        fresh = MPCSolver(compile_problem(case.problem(1), case.scaling), name, form, **options)
        fresh.set(case.values)
        for got, expected in zip(solutions(solver, case), solutions(fresh, case), strict=True):
            np.testing.assert_allclose(
                got, expected, rtol=0, atol=1e-8 * (1 + np.abs(expected).max())
            )


@settings(max_examples=10, deadline=None)
@given(case=cases())
def test_the_updated_compiled_qp_equals_a_fresh_compile_where_the_scaling_is_fixed(
    case: Case,
) -> None:
    """Same matrices, maps and bounds (scalings that do not depend on the values)."""
    if case.scaling == "equilibrate":
        case.scaling = "signals"
    new_plant, new_law = case.predictors(1)
    updated = compile_problem(case.problem(0), case.scaling)
    updated = updated.with_predictor("plant", new_plant).with_predictor("law", new_law)
    fresh = compile_problem(case.problem(1), case.scaling)
    np.testing.assert_array_equal(updated.A.indptr, compile_problem(case.problem(0)).A.indptr)
    np.testing.assert_allclose(updated.A.toarray(), fresh.A.toarray(), rtol=1e-12, atol=1e-12)
    for got, expected in [
        (updated.L_theta, fresh.L_theta),
        (updated.U_theta, fresh.U_theta),
    ]:
        np.testing.assert_allclose(got.toarray(), expected.toarray(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(updated.l0, fresh.l0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(updated.u0, fresh.u0, rtol=1e-12, atol=1e-12)


def small_case() -> Case:
    return Case(
        horizon=3,
        plants=((0.8, 0.5), (0.4, 1.2)),
        laws=((3.0, 0.5, 2.0), (6.0, 0.1, -1.0)),
        u_max=0.5,
        history=np.array([0.1, -0.2, 0.3, 0.0]),
        reference=np.array([0.5, 0.2, -0.1]),
        scaling="signals",
    )


@pytest.mark.parametrize(("name", "form", "options"), BACKENDS)
def test_a_rejected_update_leaves_the_solver_as_it_was(name: str, form: str, options: dict) -> None:
    case = small_case()
    solver = MPCSolver(compile_problem(case.problem(0)), name, form, **options)
    solver.set(case.values)
    before = solutions(solver, case)
    plant, law = case.predictors(1)
    longer = DataTransitionMatrix.fit(plant_data(0.5, 1.0), T_INI, case.horizon + 1)
    with pytest.raises(PredictorError, match=r"unknown data block 'ground'.*\['law', 'plant'\]"):
        solver.update_predictor("ground", plant)
    with pytest.raises(
        PredictorError, match=r"data block 'plant'.*\(1, 1, 2, 4\).*compiled for \(1, 1, 2, 3\)"
    ):
        solver.update_predictor("plant", longer)
    with pytest.raises(PredictorError, match=r"data block 'plant'.*\(2, 1, 0, 3\).*\(1, 1, 2, 3\)"):
        solver.update_predictor("plant", law)
    with pytest.raises(PredictorError, match=r"data block 'law'.*G\[0, 2\].*outside the structure"):
        solver.update_predictor("law", DenseLaw(law))
    broken = StaticLaw([[-1.0, 0.0]], [0.0], case.horizon)
    broken.gain[0, 1] = np.nan
    with pytest.raises(PredictorError, match=r"data block 'law'.*G has a non-finite entry at"):
        solver.update_predictor("law", broken)
    for got, expected in zip(solutions(solver, case), before, strict=True):
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)  # a re-solve, same QP


class DenseLaw(StaticLaw):
    """A law whose ``G`` reaches across steps (not the diagonal blocks compiled)."""

    def __init__(self, law: StaticLaw) -> None:
        super().__init__(law.gain, law.law_offset, law.horizon)

    @property
    def G(self) -> np.ndarray:
        dense = super().G.copy()
        dense[0, 2] = 0.5
        return dense


def test_an_update_before_the_first_solve_compiles_nothing_and_holds() -> None:
    case = small_case()
    plant, law = case.predictors(1)
    solver = MPCSolver(compile_problem(case.problem(0)), "daqp")
    solver.update_predictor("plant", plant)
    solver.update_predictor("law", law)
    solver.set(case.values)
    fresh = MPCSolver(compile_problem(case.problem(1)), "daqp")
    fresh.set(case.values)
    for got, expected in zip(solutions(solver, case), solutions(fresh, case), strict=True):
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10)


def test_schedules_condensing_in_the_background_follow_the_update() -> None:
    """The background's sparse stand-in and its pending condensations both take the new model."""
    case = small_case()
    plant, law = case.predictors(1)
    solver = MPCSolver(compile_problem(case.problem(0)), "daqp", new_schedules="background")
    solver.set(case.values)
    first = [solver.solve(schedule) for schedule in case.schedules]  # all on the stand-in
    assert {solution.form for solution in first} == {"sparse"}
    solver.update_predictor("plant", plant)  # the pending condensations start again
    solver.update_predictor("law", law)
    solver.wait_for_schedules()
    fresh = MPCSolver(compile_problem(case.problem(1)), "daqp")
    fresh.set(case.values)
    for schedule in case.schedules:
        got, expected = solver.solve(schedule), fresh.solve(schedule)
        assert got.form == "condensed"
        np.testing.assert_allclose(got.x, expected.x, rtol=0, atol=1e-10)


def test_a_background_solver_condenses_its_prepared_schedules_again_after_the_call() -> None:
    """Until a schedule is condensed again its solves run on the sparse form, with the new model."""
    case = small_case()
    plant, law = case.predictors(1)
    solver = MPCSolver(compile_problem(case.problem(0)), "daqp", new_schedules="background")
    solver.set(case.values)
    solver.prepare(case.schedules)  # condensed in the call
    assert {solver.solve(schedule).form for schedule in case.schedules} == {"condensed"}
    solver.update_predictor("plant", plant)
    solver.update_predictor("law", law)
    fresh = MPCSolver(compile_problem(case.problem(1)), "daqp")
    fresh.set(case.values)
    expected = solutions(fresh, case)
    for _ in range(2):  # before and after the worker is done (either form, the same answer)
        for schedule, reference in zip(case.schedules, expected, strict=True):
            np.testing.assert_allclose(solver.solve(schedule).x, reference, rtol=0, atol=1e-9)
        solver.wait_for_schedules()
    assert solver.solve(case.schedules[0]).form == "condensed"


def test_a_predictor_outside_its_own_structure_does_not_compile() -> None:
    case = small_case()
    mpc = HybridMPC(case.horizon)
    d, u, F = mpc.auxiliary("d"), mpc.input("u"), mpc.auxiliary("F")
    law = StaticLaw([[-3.0, -0.5]], [2.0], case.horizon)
    mpc.data_dynamics("law", DenseLaw(law), inputs=[d, u], output=F)
    mpc.minimize(F, 1.0)
    with pytest.raises(PredictorError, match=r"data block 'law'.*G\[0, 2\].*outside the structure"):
        compile_problem(mpc)
