"""Mode-conditional and linear cost terms against a direct CVXPY model, on every backend and form.

The CVXPY reference is written from the problem statement: a cost term of a
step counts when the schedule's mode at that step (the last input step's mode
for the terminal state) is one of the term's modes. It uses neither the
library's expressions nor its compiler.
"""

from __future__ import annotations

import runpy
from dataclasses import dataclass
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from hybrid_deepc import HybridMPC, MPCSolver, compile_problem
from hybrid_deepc.backends import SolveStatus
from hybrid_deepc.model import ModelError
from tests.core.test_backends import TIGHT

EVERY_BACKEND = [
    *(
        (solver, form)
        for solver in ("osqp", "clarabel", "piqp", "daqp")
        for form in ("sparse", "condensed")
    ),
    ("cvxpy", "sparse"),
    ("qpsolvers:piqp", "sparse"),
]
SETTINGS = TIGHT | {"qpsolvers:piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10}}
U_MAX = 1.0
ROOT = Path(__file__).resolve().parents[2]


def _values(low: float, high: float) -> st.SearchStrategy[float]:
    return st.floats(low, high, allow_nan=False, allow_infinity=False, width=64)


def _matrix(rows: int, columns: int, low: float, high: float) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, (rows, columns), elements=_values(low, high))


@dataclass
class CostCase:
    """A linear system ``x+ = A x + B u`` with mode-conditional quadratic and linear costs.

    ``tracking``: ``||x_t - x_ref_t||_Q^2`` in ``tracking_modes``; ``terminal``:
    ``w_N ||x_N - x_ref_N||^2`` in ``terminal_modes`` (the terminal step follows
    the last input step's mode); ``effort``: ``||u_t||_R^2`` always; ``pricing``:
    ``c_t' u_t`` (``c`` a parameter) in ``price_modes``; ``offset``: the
    constant-weight ``d' (x_t - x_ref_t)`` always (a constant term in the
    parameters); ``bilinear``: ``c_0' (u_t - v)`` with the parameter ``v``
    always (parameter weight times parameter expression).
    """

    modes: tuple[str, ...]
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: float
    terminal_weight: float
    d: np.ndarray
    tracking_modes: frozenset[str]
    terminal_modes: frozenset[str]
    price_modes: frozenset[str]
    schedule: list[str]
    x0: np.ndarray
    x_ref: np.ndarray
    price: np.ndarray
    v: np.ndarray

    @property
    def horizon(self) -> int:
        return len(self.schedule)

    def declare(self) -> HybridMPC:
        nx, nu = self.B.shape
        N = self.horizon
        mpc = HybridMPC(horizon=N, modes=self.modes)
        x = mpc.state("x", dim=nx)
        u = mpc.input("u", dim=nu, lb=-U_MAX, ub=U_MAX)
        x0 = mpc.parameter("x0", dim=nx)
        x_ref = mpc.parameter("x_ref", dim=nx, steps=N + 1)
        price = mpc.parameter("price", dim=nu, steps=N)
        v = mpc.parameter("v", dim=nu)
        mpc.constrain(x[1:] == self.A @ x[:-1] + self.B @ u, name="dynamics")
        mpc.constrain(x[:1] == x0, name="initial")
        mpc.minimize(x - x_ref, self.Q, when=sorted(self.tracking_modes), name="tracking")
        mpc.minimize(
            x[-1:] - x_ref[-1:],
            self.terminal_weight,
            when=sorted(self.terminal_modes),
            start=N,
            name="terminal",
        )
        mpc.minimize(u, self.R, name="effort")
        mpc.minimize_linear(u, price, when=sorted(self.price_modes), name="pricing")
        mpc.minimize_linear(x - x_ref, self.d, name="offset")
        mpc.minimize_linear(u - v, price[0], name="bilinear")
        return mpc

    @property
    def parameters(self) -> dict[str, np.ndarray]:
        return {"x0": self.x0, "x_ref": self.x_ref, "price": self.price, "v": self.v}

    def reference(self) -> tuple[float, np.ndarray]:
        """Optimal cost and inputs ``(horizon, nu)`` of the problem written directly in CVXPY."""
        nx, nu = self.B.shape
        N = self.horizon
        X, U = cp.Variable((N + 1, nx)), cp.Variable((N, nu))
        constraints = [X[0] == self.x0[0], cp.abs(U) <= U_MAX]
        constraints += [X[k + 1] == self.A @ X[k] + self.B @ U[k] for k in range(N)]
        cost = 0.0
        for k in range(N + 1):
            mode = self.schedule[min(k, N - 1)]
            error = X[k] - self.x_ref[k]
            if mode in self.tracking_modes:
                cost += cp.quad_form(error, self.Q)
            cost += self.d @ error
        if self.schedule[N - 1] in self.terminal_modes:
            cost += self.terminal_weight * cp.sum_squares(X[N] - self.x_ref[N])
        for k in range(N):
            cost += self.R * cp.sum_squares(U[k])
            if self.schedule[k] in self.price_modes:
                cost += self.price[k] @ U[k]
            cost += self.price[0] @ (U[k] - self.v[0])
        problem = cp.Problem(cp.Minimize(cost), constraints)
        problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
        assert problem.status == cp.OPTIMAL, problem.status
        return float(problem.value), np.asarray(U.value)


@st.composite
def cost_cases(draw: st.DrawFn) -> CostCase:
    """Structural draws: sizes, modes, which modes each term counts in, values."""
    n_modes = draw(st.integers(2, 3))
    modes = tuple(f"mode{index}" for index in range(n_modes))
    nx, nu, horizon = draw(st.integers(1, 2)), draw(st.integers(1, 2)), draw(st.integers(2, 5))
    subsets = st.frozensets(st.sampled_from(modes), min_size=1)
    factor = draw(_matrix(nx, nx, -1.5, 1.5))
    return CostCase(
        modes=modes,
        A=draw(_matrix(nx, nx, -1.0, 1.0)),
        B=draw(_matrix(nx, nu, -1.0, 1.0)),
        Q=factor @ factor.T + 0.1 * np.eye(nx),
        R=draw(_values(0.05, 2.0)),
        terminal_weight=draw(_values(0.0, 5.0)),
        d=draw(_matrix(1, nx, -1.0, 1.0))[0],
        tracking_modes=draw(subsets),
        terminal_modes=draw(subsets),
        price_modes=draw(subsets),
        schedule=draw(st.lists(st.sampled_from(modes), min_size=horizon, max_size=horizon)),
        x0=draw(_matrix(1, nx, -1.0, 1.0)),
        x_ref=draw(_matrix(horizon + 1, nx, -1.0, 1.0)),
        price=draw(_matrix(horizon, nu, -2.0, 2.0)),
        v=draw(_matrix(1, nu, -1.0, 1.0)),
    )


@given(case=cost_cases())
def test_compiled_qp_with_conditional_costs_equals_the_direct_model(case: CostCase) -> None:
    qp = compile_problem(case.declare())
    theta = qp.pack_parameters(case.parameters)
    q, l, u = qp.vectors(theta, qp.encode_schedule(case.schedule))
    x = cp.Variable(qp.n)
    lower, upper = np.isfinite(l), np.isfinite(u)
    problem = cp.Problem(
        cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(qp.P)) + q @ x),
        [qp.A[lower] @ x >= l[lower], qp.A[upper] @ x <= u[upper]],
    )
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    assert problem.status == cp.OPTIMAL
    objective, u_reference = case.reference()
    assert float(problem.value) + qp.objective_constant(theta) == pytest.approx(
        objective, rel=1e-6, abs=1e-7
    )
    assert qp.objective(np.asarray(x.value), theta) == pytest.approx(objective, rel=1e-6, abs=1e-7)
    np.testing.assert_allclose(qp.unpack(x.value)["u"], u_reference, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize(("solver", "form"), EVERY_BACKEND)
@settings(max_examples=8)
@given(case=cost_cases())
def test_every_backend_and_form_solves_conditional_costs(
    solver: str, form: str, case: CostCase
) -> None:
    mpc_solver = MPCSolver(compile_problem(case.declare()), solver, form=form, **SETTINGS[solver])
    solution = mpc_solver.solve(case.schedule, parameters=case.parameters)
    objective, u_reference = case.reference()
    assert solution.status == SolveStatus.SOLVED
    assert solution.objective == pytest.approx(objective, rel=1e-6, abs=1e-7)
    np.testing.assert_allclose(solution["u"], u_reference, rtol=1e-5, atol=1e-5)


@given(case=cost_cases())
def test_a_conditional_term_is_lifted_into_rows_the_schedule_switches(case: CostCase) -> None:
    qp = compile_problem(case.declare())
    theta = qp.pack_parameters(case.parameters)
    _, l, u = qp.vectors(theta, qp.encode_schedule(case.schedule))
    N = case.horizon
    terms = (("tracking", 0, case.tracking_modes), ("terminal", N, case.terminal_modes))
    for name, first, modes in (*terms, ("pricing", 0, case.price_modes)):
        if len(modes) == len(case.modes):  # counts in every mode: compiled directly
            assert f"{name}.lifted" not in qp.variables
            continue
        steps, dim = qp.variables[f"{name}.lifted"].shape
        active = np.arange(qp.m)[qp.constraints[f"{name}.active"].indices].reshape(steps, dim)
        inactive = np.arange(qp.m)[qp.constraints[f"{name}.inactive"].indices].reshape(steps, dim)
        for row in range(steps):
            on = case.schedule[min(first + row, N - 1)] in modes
            switched_on, switched_off = (active, inactive) if on else (inactive, active)
            assert np.all(l[switched_on[row]] == u[switched_on[row]])  # an equality
            assert np.isfinite(l[switched_on[row]]).all()
            assert np.all(l[switched_off[row]] == -np.inf) and np.all(
                u[switched_off[row]] == np.inf
            )
    # parameter weight times parameter expression: lifted with one always-active row
    assert "bilinear.lifted" in qp.variables and "bilinear.inactive" not in qp.constraints
    assert "offset.lifted" not in qp.variables  # a constant weight is compiled directly


def test_a_term_active_in_every_mode_is_not_lifted() -> None:
    mpc = HybridMPC(horizon=3, modes=("a", "b"))
    u = mpc.input("u")
    mpc.minimize(u, 2.0, when=("a", "b"), name="all")
    mpc.minimize_linear(u, 1.0, when=("b", "a"), name="all_linear")
    qp = compile_problem(mpc)
    assert set(qp.variables) == {"u"}
    assert qp.m == 0


def test_conditional_costs_keep_the_matrices_of_every_schedule() -> None:
    mpc = HybridMPC(horizon=4, modes=("a", "b"))
    x = mpc.state("x")
    u = mpc.input("u", lb=-1.0, ub=1.0)
    mpc.constrain(x[1:] == x[:-1] + u)
    mpc.minimize(x - 1.0, 3.0, when="a")
    mpc.minimize_linear(u, 0.5, when="b")
    qp = compile_problem(mpc)
    before = (qp.P.copy(), qp.A.copy())
    for schedule in (["a"] * 4, ["b"] * 4, ["a", "b", "b", "a"]):
        qp.vectors(np.zeros(qp.n_theta), qp.encode_schedule(schedule))
    assert (qp.P != before[0]).nnz == 0 and (qp.A != before[1]).nnz == 0
    # lifting: x (5 entries) and u (4) get 5 + 4 auxiliary entries and 2 * 9 switched rows
    assert qp.n == 5 + 4 + 5 + 4
    assert qp.conditional_rows.size == 2 * (5 + 4)


def test_cost_definition_errors_name_the_term_and_the_accepted_shapes() -> None:
    mpc = HybridMPC(horizon=3, modes=("a", "b"))
    x = mpc.state("x", dim=2)
    u = mpc.input("u")
    with pytest.raises(ModelError, match=r"cost 'c': mode 'z' is not declared"):
        mpc.minimize(u, when="z", name="c")
    with pytest.raises(ModelError, match="names no mode"):
        mpc.minimize(u, when=(), name="c")
    with pytest.raises(ModelError, match=r"start=2 with 3 steps leaves the horizon 0..3"):
        mpc.minimize(u, when="a", start=2, name="c")
    with pytest.raises(ModelError, match=r"give a scalar, shape \(2,\) or \(2, 2\)"):
        mpc.minimize(x, np.ones(3), name="c")
    with pytest.raises(ModelError, match="depends on decision variables"):
        mpc.minimize_linear(u, u, name="c")
    with pytest.raises(ModelError, match=r"give a scalar, shape \(2,\) or \(4, 2\)"):
        mpc.minimize_linear(x, np.ones(3), name="c")
    price = mpc.parameter("price", dim=2, steps=2)
    with pytest.raises(ModelError, match=r"shape \(2, 2\) does not fit 'x' of shape \(4, 2\)"):
        mpc.minimize_linear(x, price, name="c")


def test_the_finger_example_equals_its_direct_cvxpy_model() -> None:
    """examples/finger_press_hold.py against the problem its docstring states, in CVXPY."""
    example = runpy.run_path(str(ROOT / "examples" / "finger_press_hold.py"), run_name="example")
    model = example["fit_object_model"]()
    schedule, N, dt, mass = example["SCHEDULE"], example["HORIZON"], example["DT"], example["MASS"]
    z0, v0 = -0.004, 0.0
    z, v = cp.Variable(N + 1), cp.Variable(N + 1)
    u, F, d = cp.Variable(N), cp.Variable(N), cp.Variable(N)
    history = np.zeros(2 * example["T_INI"])
    force = model.G_future @ d + model.G_ini @ history
    constraints = [z[0] == z0, v[0] == v0, cp.abs(u) <= example["U_MAX"]]
    cost = 1e-3 * cp.sum_squares(u)
    for k in range(N):
        constraints += [
            z[k + 1] == z[k] + dt * v[k + 1],
            v[k + 1] == v[k] + dt * (u[k] - F[k]) / mass,
        ]
        if schedule[k] == "approach":
            constraints += [F[k] == 0, d[k] == 0, z[k] <= 0]
        else:
            constraints += [d[k] == z[k], d[k] >= 0, F[k] == force[k]]
        if schedule[k] == "hold":
            constraints += [F[k] >= example["HOLD_BAND"][0], F[k] <= example["HOLD_BAND"][1]]
            cost += 0.1 * F[k]
        if schedule[k] == "press":
            cost += cp.square(F[k] - example["PRESS_FORCE"])
    for k in range(1, N + 1):  # velocity terms refer to steps 1..N (step N: mode of N - 1)
        mode = schedule[min(k, N - 1)]
        if mode == "approach":
            cost += 10.0 * cp.square(v[k] - example["APPROACH_SPEED"])
        if mode == "hold":
            cost += 10.0 * cp.square(v[k])
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    assert problem.status == cp.OPTIMAL
    compiled = compile_problem(example["build_finger_mpc"](model))
    solution = MPCSolver(compiled, "clarabel", **SETTINGS["clarabel"]).solve(
        schedule,
        parameters={
            "x0": [z0, v0],
            "object.u_ini": history[: example["T_INI"]],
            "object.y_ini": history[example["T_INI"] :],
        },
    )
    assert solution.status == SolveStatus.SOLVED
    assert solution.objective == pytest.approx(problem.value, rel=1e-7)
    np.testing.assert_allclose(solution["u"][:, 0], u.value, atol=1e-6 * example["U_MAX"])
