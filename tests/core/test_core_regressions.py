"""Regression tests of the core: the optimum or a failure status, typed errors at the boundaries.

Each test reproduces a defect found by differential testing and fails on the
code before its fix.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp

from hybrid_deepc import MPCSolver
from hybrid_deepc.backends import BackendError, SolveStatus, make_backend
from hybrid_deepc.compile import ParameterError, compile_problem
from hybrid_deepc.data import Trajectory
from hybrid_deepc.errors import DataError, PredictorError
from hybrid_deepc.model import HybridMPC, ModelError
from hybrid_deepc.predictors import DataTransitionMatrix

NATIVE = ("osqp", "clarabel", "piqp", "daqp")
HORIZON = 12


def _coupled_data_problem() -> tuple[HybridMPC, dict[str, np.ndarray], np.ndarray]:
    """1 state, 3 inputs, horizon 12, a data block on the next states, a capped input.

    The predictor (exact LTI data, ``lambda_g / lambda_y = 1e-3``) ties ``w`` to
    ``x[1:]`` while ``w`` drives ``x``: eliminating the states through the
    inputs has ``cond(T)`` in the thousands. Returns the problem, its values
    and the samples the predictor was fitted on.
    """
    rng = np.random.default_rng(0)
    u = rng.standard_normal((300, 2))
    y = np.zeros((300, 1))
    state = 0.0
    for k in range(300):
        y[k, 0] = state
        state = 0.5 * state + u[k, 0] + 0.3 * u[k, 1]
    predictor = DataTransitionMatrix.fit(Trajectory(u, y), 2, HORIZON, lambda_g=1e-3)
    mpc = HybridMPC(horizon=HORIZON, modes=("free", "capped"))
    x = mpc.state("x")
    v = mpc.input("u", dim=3)
    w = mpc.auxiliary("w")
    x0 = mpc.parameter("x0")
    umax = mpc.parameter("umax")
    mpc.constrain(x[1:] == 0.9 * x[:-1] + v[:, 0] + w)
    mpc.data_dynamics("w", predictor, inputs=[x[1:], v[:, 1]], output=w)
    mpc.constrain(x[:1] == x0)
    mpc.constrain(v[:, 1] <= umax, when="capped")
    mpc.minimize(x - 1.0, 1.0)
    mpc.minimize(v, 0.1)
    values = {
        "x0": np.array([0.5]),
        "umax": np.array([0.2]),
        "w.u_ini": np.full((2, 2), 0.1),
        "w.y_ini": np.zeros((2, 1)),
    }
    return mpc, values, predictor


def _coupled_data_reference(
    predictor: DataTransitionMatrix, values: dict[str, np.ndarray], schedule: list[str]
) -> float:
    """The optimum of :func:`_coupled_data_problem` written directly in CVXPY."""
    X = cp.Variable(HORIZON + 1)
    V = cp.Variable((HORIZON, 3))
    W = cp.Variable(HORIZON)
    future = cp.vec(cp.vstack([X[1:], V[:, 1]]), order="F")  # time-major
    history = np.concatenate([values["w.u_ini"].ravel(), values["w.y_ini"].ravel()])
    capped = [k for k, mode in enumerate(schedule) if mode == "capped"]
    constraints = [
        X[1:] == 0.9 * X[:-1] + V[:, 0] + W,
        W == predictor.G_future @ future + predictor.G_ini @ history,
        X[0] == values["x0"][0],
        V[capped, 1] <= values["umax"][0],
    ]
    cost = cp.sum_squares(X - 1.0) + 0.1 * cp.sum_squares(V)
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    assert problem.status == cp.OPTIMAL
    return float(problem.value)


@pytest.mark.parametrize("backend", NATIVE)
def test_condensed_form_stays_optimal_through_an_ill_conditioned_elimination(
    backend: str,
) -> None:
    """Was: the inputs were kept through a badly conditioned elimination and the
    condensed data grew by 1e8; Clarabel stopped 0.2 % above the optimum and
    OSQP 32 % above it, both reporting solved, with feasible points."""
    mpc, values, predictor = _coupled_data_problem()
    schedule = ["free", "capped"] * (HORIZON // 2)
    optimum = _coupled_data_reference(predictor, values, schedule)
    solver = MPCSolver(compile_problem(mpc), backend, form="condensed")
    solver.set(values)
    solution = solver.solve(schedule)
    assert solution.status is SolveStatus.SOLVED
    # default tolerances: OSQP's eps 1e-3, the others' 1e-8
    assert solution.objective == pytest.approx(optimum, rel=1e-3 if backend == "osqp" else 1e-6)


def test_daqp_solves_a_qp_without_constraint_rows() -> None:
    backend = make_backend("daqp")
    backend.setup(
        sp.eye(2, format="csc"), np.ones(2), sp.csc_matrix((0, 2)), np.zeros(0), np.zeros(0)
    )
    assert backend.solve().status is SolveStatus.SOLVED
    backend.update(np.array([2.0, -4.0]), np.zeros(0), np.zeros(0))
    solution = backend.solve()
    assert solution.status is SolveStatus.SOLVED
    np.testing.assert_allclose(solution.x, [-2.0, 4.0])
    assert solution.y.shape == (0,)


def test_condensed_daqp_solves_a_problem_with_only_equalities_and_costs() -> None:
    mpc = HybridMPC(horizon=3)
    u = mpc.input("u")
    r = mpc.parameter("r")
    mpc.minimize(u - r, 1.0)
    solver = MPCSolver(compile_problem(mpc), "daqp", form="condensed")
    solver.set(r=1.0)
    solution = solver.solve()
    assert solution.status is SolveStatus.SOLVED
    np.testing.assert_allclose(solution["u"], np.ones((3, 1)))


def test_daqp_reports_vectors_infeasible_from_the_start_and_recovers() -> None:
    """Was: DAQP's setup found the first vectors infeasible and BackendError was raised."""
    A = sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 1.0]]))
    backend = make_backend("daqp")
    backend.setup(
        sp.eye(2, format="csc"), np.zeros(2), A, np.array([1.0, -np.inf]), np.array([1.0, 0.0])
    )
    infeasible = backend.solve()  # DAQP gives no certificate: not said infeasible
    assert infeasible.status is SolveStatus.NUMERICAL_ERROR
    assert infeasible.info["reported"] == "primal_infeasible"
    backend.update(np.zeros(2), np.array([1.0, -np.inf]), np.array([1.0, 2.0]))
    solution = backend.solve()
    assert solution.status is SolveStatus.SOLVED
    np.testing.assert_allclose(solution.x, [0.5, 0.5])


@pytest.mark.parametrize("declare", ["state_ub", "input_lb", "variable_ub", "constraint"])
def test_a_bound_on_the_wrong_side_of_infinity_is_a_model_error(declare: str) -> None:
    mpc = HybridMPC(horizon=3)
    with pytest.raises(ModelError, match="'x'"):
        if declare == "state_ub":
            mpc.state("x", ub=-np.inf)
        elif declare == "input_lb":
            mpc.input("x", dim=2, lb=[0.0, np.inf])
        elif declare == "variable_ub":
            mpc.variable("x", steps=2, ub=-np.inf)
        else:
            mpc.constrain(mpc.state("x") >= np.inf)


@pytest.mark.parametrize(
    "backend", [*NATIVE, "cvxpy", "qpsolvers:osqp", "qpsolvers:clarabel", "qpsolvers:piqp"]
)
def test_a_non_convex_cost_is_rejected_at_setup(backend: str) -> None:
    qp = make_backend(backend)
    with pytest.raises(BackendError, match=r"not positive semi-definite.*-1"):
        qp.setup(
            sp.diags([1.0, -1.0], format="csc"),
            np.ones(2),
            sp.eye(2, format="csc"),
            -np.ones(2),
            np.ones(2),
        )
    with pytest.raises(BackendError, match="setup"):
        qp.solve()  # nothing was set up


def test_a_singular_positive_semidefinite_cost_is_accepted() -> None:
    direction = np.array([[1.0], [2.0], [-1.0]])
    P = direction @ direction.T  # rank one, eigenvalues 6, 0, 0
    qp = make_backend("clarabel")
    qp.setup(P, np.zeros(3), sp.eye(3, format="csc"), -np.ones(3), np.ones(3))
    assert qp.solve().status is SolveStatus.SOLVED


@pytest.mark.parametrize("backend", [*NATIVE, "cvxpy", "qpsolvers:osqp"])
def test_a_qp_without_variables_is_solved_or_infeasible(backend: str) -> None:
    qp = make_backend(backend)
    qp.setup(
        sp.csc_matrix((0, 0)), np.zeros(0), sp.csc_matrix((1, 0)), np.array([-1.0]), np.array([1.0])
    )
    solution = qp.solve()
    assert solution.status is SolveStatus.SOLVED and solution.x.shape == (0,)
    qp.update(np.zeros(0), np.array([0.5]), np.array([1.0]))
    assert qp.solve().status is SolveStatus.PRIMAL_INFEASIBLE


def _exciting_data() -> Trajectory:
    rng = np.random.default_rng(3)
    return Trajectory(rng.standard_normal((60, 1)), rng.standard_normal((60, 1)))


BAD_ARRAYS = {"text": ["a", "b"], "ragged": [[1.0], [2.0, 3.0]], "complex": [1.0 + 2.0j, 1.0]}


@pytest.mark.parametrize("kind", BAD_ARRAYS)
def test_non_real_arrays_raise_typed_errors_naming_what_was_given(kind: str) -> None:
    bad = BAD_ARRAYS[kind]
    with pytest.raises(DataError, match="signal 'u'"):
        Trajectory(bad, [1.0, 2.0])
    data = _exciting_data()
    predictor = DataTransitionMatrix.fit(data, 2, 1)
    with pytest.raises(PredictorError, match="'u_ini'"):
        predictor.predict(bad, [1.0, 2.0], [1.0])
    with pytest.raises(ModelError, match="signal 'x': lb"):
        HybridMPC(horizon=1).state("x", lb=bad)
    mpc = HybridMPC(horizon=1)
    mpc.minimize(mpc.input("u") - mpc.parameter("r", steps=2, dim=1)[:1], 1.0)
    solver = MPCSolver(compile_problem(mpc), "osqp")
    with pytest.raises(ParameterError, match="parameter 'r'"):
        solver.set(r=bad)
    qp = make_backend("osqp")
    with pytest.raises(BackendError, match="vector 'q'"):
        qp.setup(sp.eye(2, format="csc"), bad, sp.eye(2, format="csc"), np.zeros(2), np.ones(2))
    with pytest.raises(BackendError, match="matrix 'P'"):
        qp.setup(bad, np.zeros(2), sp.eye(2, format="csc"), np.zeros(2), np.ones(2))


def test_complex_values_are_not_silently_made_real() -> None:
    with pytest.raises(DataError, match="complex"):
        Trajectory(np.array([1.0 + 1.0j, 2.0]), [1.0, 2.0])
    mpc = HybridMPC(horizon=2)
    mpc.minimize(mpc.input("u") - mpc.parameter("r"), 1.0)
    solver = MPCSolver(compile_problem(mpc), "osqp")
    with pytest.raises(ParameterError, match="complex"):
        solver.set(r=np.array([1.0 + 2.0j]))


@pytest.mark.parametrize("value", ["0.1", 1j, None])
def test_text_or_complex_scalars_are_typed_errors(value: object) -> None:
    data = _exciting_data()
    if value is not None:
        with pytest.raises(DataError, match="dt"):
            Trajectory([1.0, 2.0], [1.0, 2.0], dt=value)
        with pytest.raises(ModelError, match="dt"):
            HybridMPC(horizon=2, dt=value)
    bad = "1" if value is None else value
    with pytest.raises(DataError, match="lambda_g"):
        DataTransitionMatrix.fit(data, 2, 1, lambda_g=bad)
    mpc = HybridMPC(horizon=2)
    with pytest.raises(ModelError, match="lambda_g"):
        mpc.deepc("dc", data, 2, mpc.input("u"), mpc.auxiliary("y"), lambda_g=bad)


def test_huge_data_is_a_data_error() -> None:
    rng = np.random.default_rng(1)
    data = Trajectory(rng.standard_normal((100, 1)), rng.standard_normal((100, 1)))
    with pytest.raises(DataError, match="overflow"):
        DataTransitionMatrix.fit(Trajectory(data.u * 1e300, data.y * 1e300), 2, 3)
    predictor = DataTransitionMatrix.fit(data, 2, 3)
    G = predictor.G.copy()
    with pytest.raises(DataError, match="overflow"):
        predictor.update(Trajectory(data.u[:20] * 1e200, data.y[:20] * 1e200))
    np.testing.assert_array_equal(predictor.G, G)  # the failed update changed nothing


def test_modes_must_be_a_sequence_of_names_not_one_string() -> None:
    with pytest.raises(ModelError, match="'air'"):
        HybridMPC(horizon=3, modes="air")


def test_an_unknown_form_is_a_backend_error() -> None:
    mpc = HybridMPC(horizon=2)
    mpc.minimize(mpc.input("u"), 1.0)
    with pytest.raises(BackendError, match="'dense'"):
        MPCSolver(compile_problem(mpc), "osqp", form="dense")


def test_a_rejected_set_call_changes_no_parameter() -> None:
    mpc = HybridMPC(horizon=2)
    mpc.minimize(mpc.input("u") - mpc.parameter("x0") - mpc.parameter("z_ref"), 1.0)
    solver = MPCSolver(compile_problem(mpc), "osqp")
    solver.set(x0=1.0, z_ref=0.0)
    before = solver.theta.copy()
    with pytest.raises(ParameterError, match="'z_ref'"):
        solver.set({"x0": 5.0, "z_ref": np.nan})
    np.testing.assert_array_equal(solver.theta, before)


def _scs_test_problem() -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray]:
    """An equality-constrained QP, cost weights 1e-3 to 1e4, rows scaled 1e-2 to 1e2."""
    rng = np.random.default_rng(14)
    n = 40
    P = sp.diags(10.0 ** rng.uniform(-3, 4, n), format="csc")
    A = sp.csc_matrix(rng.standard_normal((15, n)) * 10.0 ** rng.uniform(-2, 2, (15, 1)))
    return P, rng.standard_normal(n) * 100, A, rng.standard_normal(15)


@pytest.mark.parametrize("backend", ["cvxpy:SCS", "qpsolvers:scs"])
def test_scs_at_its_defaults_is_not_reported_solved_outside_the_residual_tier(backend: str) -> None:
    """Was: SCS's point was reported solved whatever its residuals (eps 1e-4 by default)."""
    P, q, A, b = _scs_test_problem()
    unchecked = make_backend(backend, verify_residuals=False)
    unchecked.setup(P, q, A, b, b)
    loose = unchecked.solve()
    assert loose.status is SolveStatus.SOLVED  # SCS's own verdict
    Ax = A @ loose.x
    scale = max(1.0, float(np.abs(Ax).max()), float(np.abs(b).max()))
    assert float(np.abs(Ax - b).max()) > 1e-6 * scale  # outside the tier
    checked = make_backend(backend)
    checked.setup(P, q, A, b, b)
    solution = checked.solve()
    assert solution.status is SolveStatus.SOLVED_INACCURATE
    assert solution.x is None and solution.info["residuals"]["primal"] > 1e-6
