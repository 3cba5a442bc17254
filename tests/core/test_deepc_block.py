"""The classic DeePC block (g as a decision variable) against a direct CVXPY DeePC."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_deepc import HybridMPC, MPCSolver, Trajectory
from hybrid_deepc.backends import SolveStatus
from hybrid_deepc.compile import compile_problem
from hybrid_deepc.errors import NotPersistentlyExcitingError
from hybrid_deepc.model import ModelError
from tests.conftest import LTISystem
from tests.core.test_backends import TIGHT

T_INI, HORIZON = 4, 6
LAMBDA_G, LAMBDA_Y = 0.5, 1e3


def direct_deepc(
    data: Trajectory, u_ini: np.ndarray, y_ini: np.ndarray, y_ref: np.ndarray, u_max: float
) -> tuple[float, np.ndarray]:
    """Regularised DeePC (thesis eq. 2.11) written directly in CVXPY."""
    depth = T_INI + HORIZON
    columns = len(data) - depth + 1
    hu = np.column_stack([data.u[j : j + depth].ravel() for j in range(columns)])
    hy = np.column_stack([data.y[j : j + depth].ravel() for j in range(columns)])
    m, p = data.m, data.p
    g = cp.Variable(columns)
    sigma = cp.Variable(p * T_INI)
    u = hu[m * T_INI :] @ g
    y = hy[p * T_INI :] @ g
    problem = cp.Problem(
        cp.Minimize(
            cp.sum_squares(y - y_ref.ravel())
            + 0.1 * cp.sum_squares(u)
            + LAMBDA_G * cp.sum_squares(g)
            + LAMBDA_Y * cp.sum_squares(sigma)
        ),
        [
            hu[: m * T_INI] @ g == u_ini.ravel(),
            hy[: p * T_INI] @ g - sigma == y_ini.ravel(),
            cp.abs(u) <= u_max,
        ],
    )
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    assert problem.status == cp.OPTIMAL
    return float(problem.value), np.asarray(u.value).reshape(HORIZON, m)


@pytest.mark.parametrize(
    ("solver", "settings"),
    [
        ("clarabel", {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}),
        ("osqp", {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 100000}),
    ],
)
def test_deepc_block_equals_direct_cvxpy_deepc(lti: LTISystem, solver: str, settings: dict) -> None:
    rng = np.random.default_rng(3)
    u_data = rng.standard_normal((80, lti.m))
    data = Trajectory(u_data, lti.simulate(u_data) + 0.01 * rng.standard_normal((80, lti.p)))
    u_ini = rng.standard_normal((T_INI, lti.m))
    y_ini = lti.simulate(np.vstack([u_ini, np.zeros((1, lti.m))]))[:T_INI]
    y_ref = np.ones((HORIZON, lti.p))
    mpc = HybridMPC(horizon=HORIZON)
    u = mpc.input("u", dim=lti.m, lb=-0.8, ub=0.8)
    y = mpc.auxiliary("y", dim=lti.p)
    reference = mpc.parameter("y_ref", dim=lti.p, steps=HORIZON)
    block = mpc.deepc(
        "deepc", data, T_INI, inputs=u, outputs=y, lambda_g=LAMBDA_G, lambda_y=LAMBDA_Y
    )
    mpc.minimize(y - reference, 1.0)
    mpc.minimize(u, 0.1)
    assert block.g.shape == (1, len(data) - T_INI - HORIZON + 1)
    mpc_solver = MPCSolver(compile_problem(mpc), solver, **settings)
    solution = mpc_solver.solve(
        parameters={"y_ref": y_ref, "deepc.u_ini": u_ini, "deepc.y_ini": y_ini}
    )
    objective, u_direct = direct_deepc(data, u_ini, y_ini, y_ref, 0.8)
    assert solution.found
    assert solution.objective == pytest.approx(objective, rel=1e-5)
    np.testing.assert_allclose(solution["u"], u_direct, rtol=1e-4, atol=1e-5)


def test_deepc_block_needs_persistently_exciting_data() -> None:
    mpc = HybridMPC(horizon=HORIZON)
    u = mpc.input("u")
    y = mpc.auxiliary("y")
    constant = Trajectory(np.ones(100), np.arange(100.0))
    with pytest.raises(NotPersistentlyExcitingError, match="DeePC block 'd'"):
        mpc.deepc("d", constant, T_INI, inputs=u, outputs=y)


# -- L1 terms, a slack on u_ini, an exact history ---------------------------------------

EVERY_BACKEND = [
    *((s, f) for s in ("osqp", "clarabel", "piqp", "daqp") for f in ("sparse", "condensed")),
    ("cvxpy", "sparse"),
    ("qpsolvers:piqp", "sparse"),
]
SETTINGS = TIGHT | {"qpsolvers:piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10}}
PULLEY_T_INI, PULLEY_HORIZON = 4, 10


def pulley_data(samples: int, noise: float, seed: int) -> Trajectory:
    """The three-pulley system of PyDeePC's SISO example (sampled at 0.05 s), random input."""
    system = scipy.signal.TransferFunction(
        [0.28261, 0.50666], [1, -1.41833, 1.58939, -1.31608, 0.88642], dt=0.05
    ).to_ss()
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((samples, 1))
    _, y, _ = scipy.signal.dlsim(system, u)
    return Trajectory(
        u, np.asarray(y).reshape(samples, 1) + noise * rng.standard_normal((samples, 1))
    )


def pydeepc_formulation(
    data: Trajectory,
    u_ini: np.ndarray,
    y_ini: np.ndarray,
    lambda_g: float,
    lambda_y: float,
    lambda_u: float,
    u_max: float,
) -> float:
    """PyDeePC's ``DeePC.build_problem`` as shipped, written directly in CVXPY.

    ``A g == [u_ini + sigma_u; y_ini + sigma_y; u; y]`` with ``A = [U_p; Y_p; U_f; Y_f]``,
    the loss of its SISO example ``1e3 ||y - 1||^2 + 0.1 ||u||^2``, input bounds,
    and the regularisers ``lambda_g ||g||_1 + lambda_y ||sigma_y||_1 + lambda_u ||sigma_u||_1``.
    """
    depth = PULLEY_T_INI + PULLEY_HORIZON
    columns = len(data) - depth + 1
    hu = np.column_stack([data.u[j : j + depth].ravel() for j in range(columns)])
    hy = np.column_stack([data.y[j : j + depth].ravel() for j in range(columns)])
    up, uf = hu[:PULLEY_T_INI], hu[PULLEY_T_INI:]
    yp, yf = hy[:PULLEY_T_INI], hy[PULLEY_T_INI:]
    g = cp.Variable(columns)
    sigma_y, sigma_u = cp.Variable(PULLEY_T_INI), cp.Variable(PULLEY_T_INI)
    u, y = cp.Variable(PULLEY_HORIZON), cp.Variable(PULLEY_HORIZON)
    b = cp.hstack([u_ini.ravel() + sigma_u, y_ini.ravel() + sigma_y, u, y])
    loss = 1e3 * cp.sum_squares(y - 1) + 1e-1 * cp.sum_squares(u)
    regularisers = (
        lambda_g * cp.norm(g, 1) + lambda_y * cp.norm(sigma_y, 1) + lambda_u * cp.norm(sigma_u, 1)
    )
    problem = cp.Problem(
        cp.Minimize(loss + regularisers), [np.vstack([up, yp, uf, yf]) @ g == b, cp.abs(u) <= u_max]
    )
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert problem.status == cp.OPTIMAL
    return float(problem.value)


def pulley_deepc(data: Trajectory, **options: object) -> HybridMPC:
    mpc = HybridMPC(horizon=PULLEY_HORIZON)
    u = mpc.input("u", lb=-1.5, ub=1.5)
    y = mpc.auxiliary("y")
    mpc.deepc("d", data, PULLEY_T_INI, inputs=u, outputs=y, **options)  # type: ignore[arg-type]
    mpc.minimize(y - 1.0, 1e3)
    mpc.minimize(u, 1e-1)
    return mpc


@pytest.mark.parametrize(("solver", "form"), EVERY_BACKEND)
def test_l1_deepc_reproduces_pydeepcs_formulation(solver: str, form: str) -> None:
    data = pulley_data(50, 1e-2, seed=1)
    history = pulley_data(PULLEY_T_INI, 1e-2, seed=2)
    weights = {"lambda_g": 2.0, "lambda_y": 50.0, "lambda_u": 20.0}
    optimum = pydeepc_formulation(data, history.u, history.y, **weights, u_max=1.5)
    mpc = pulley_deepc(
        data,
        lambda_g=weights["lambda_g"],
        lambda_y=weights["lambda_y"],
        u_ini_slack=weights["lambda_u"],
        regularizer="l1",
        slack="l1",
    )
    mpc_solver = MPCSolver(compile_problem(mpc), solver, form=form, **SETTINGS[solver])
    solution = mpc_solver.solve(parameters={"d.u_ini": history.u, "d.y_ini": history.y})
    assert solution.status == SolveStatus.SOLVED
    assert solution.objective == pytest.approx(optimum, rel=1e-6)


def direct_deepc_with_norms(
    data: Trajectory,
    u_ini: np.ndarray,
    y_ini: np.ndarray,
    regularizer: str,
    slack: str,
    u_ini_slack: float | None,
    lambda_y: float,
    lambda_g: float = 0.5,
) -> float:
    """The pulley DeePC with the chosen norms written directly in CVXPY (``inf``: no slack)."""
    depth = PULLEY_T_INI + PULLEY_HORIZON
    columns = len(data) - depth + 1
    hu = np.column_stack([data.u[j : j + depth].ravel() for j in range(columns)])
    hy = np.column_stack([data.y[j : j + depth].ravel() for j in range(columns)])

    def penalty(v: cp.Expression, weight: float, norm: str) -> cp.Expression:
        return weight * (cp.sum_squares(v) if norm == "l2" else cp.norm(v, 1))

    g, u, y = cp.Variable(columns), cp.Variable(PULLEY_HORIZON), cp.Variable(PULLEY_HORIZON)
    cost = (
        1e3 * cp.sum_squares(y - 1) + 1e-1 * cp.sum_squares(u) + penalty(g, lambda_g, regularizer)
    )
    constraints = [hu[PULLEY_T_INI:] @ g == u, hy[PULLEY_T_INI:] @ g == y, cp.abs(u) <= 1.5]
    if np.isinf(lambda_y):
        constraints.append(hy[:PULLEY_T_INI] @ g == y_ini.ravel())
    else:
        sigma_y = cp.Variable(PULLEY_T_INI)
        constraints.append(hy[:PULLEY_T_INI] @ g == y_ini.ravel() + sigma_y)
        cost += penalty(sigma_y, lambda_y, slack)
    if u_ini_slack is None:
        constraints.append(hu[:PULLEY_T_INI] @ g == u_ini.ravel())
    else:
        sigma_u = cp.Variable(PULLEY_T_INI)
        constraints.append(hu[:PULLEY_T_INI] @ g == u_ini.ravel() + sigma_u)
        cost += penalty(sigma_u, u_ini_slack, slack)
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert problem.status == cp.OPTIMAL
    return float(problem.value)


@pytest.mark.parametrize(("solver", "form"), [("clarabel", "sparse"), ("daqp", "condensed")])
@pytest.mark.parametrize("regularizer", ["l2", "l1"])
@pytest.mark.parametrize("slack", ["l2", "l1"])
@pytest.mark.parametrize(("u_ini_slack", "lambda_y"), [(None, 30.0), (5.0, 30.0), (5.0, np.inf)])
def test_deepc_norm_choices_equal_the_direct_model(
    solver: str,
    form: str,
    regularizer: str,
    slack: str,
    u_ini_slack: float | None,
    lambda_y: float,
) -> None:
    noise = 0.0 if np.isinf(lambda_y) else 1e-2  # an exact history needs consistent data
    data = pulley_data(50, noise, seed=3)
    history = pulley_data(PULLEY_T_INI, noise, seed=4)
    mpc = pulley_deepc(
        data,
        lambda_g=0.5,
        lambda_y=lambda_y,
        u_ini_slack=u_ini_slack,
        regularizer=regularizer,
        slack=slack,
    )
    qp = compile_problem(mpc)
    assert ("d.sigma" in qp.variables) is not np.isinf(lambda_y)
    assert ("d.sigma_u" in qp.variables) is (u_ini_slack is not None)
    mpc_solver = MPCSolver(qp, solver, form=form, **SETTINGS[solver])
    solution = mpc_solver.solve(parameters={"d.u_ini": history.u, "d.y_ini": history.y})
    optimum = direct_deepc_with_norms(
        data, history.u, history.y, regularizer, slack, u_ini_slack, lambda_y
    )
    assert solution.status == SolveStatus.SOLVED
    assert solution.objective == pytest.approx(optimum, rel=1e-6)


@pytest.mark.parametrize(("solver", "form"), EVERY_BACKEND)
def test_an_infinite_lambda_y_matches_the_history_exactly(solver: str, form: str) -> None:
    data = pulley_data(50, 0.0, seed=5)
    history = pulley_data(PULLEY_T_INI, 0.0, seed=6)
    mpc = pulley_deepc(data, lambda_g=0.5, lambda_y=np.inf)
    qp = compile_problem(mpc)
    assert "d.sigma" not in qp.variables
    solution = MPCSolver(qp, solver, form=form, **SETTINGS[solver]).solve(
        parameters={"d.u_ini": history.u, "d.y_ini": history.y}
    )
    optimum = direct_deepc_with_norms(data, history.u, history.y, "l2", "l2", None, np.inf)
    assert solution.status == SolveStatus.SOLVED
    assert solution.objective == pytest.approx(optimum, rel=1e-6)


def test_deepc_weight_errors_say_what_is_accepted() -> None:
    data = pulley_data(50, 0.0, seed=7)
    with pytest.raises(ModelError, match=r"lambda_y must be positive.*numpy.inf matches"):
        pulley_deepc(data, lambda_y=0.0)
    with pytest.raises(ModelError, match=r"u_ini_slack must be positive.*numpy.inf matches"):
        pulley_deepc(data, u_ini_slack=0.0)
    with pytest.raises(ModelError, match=r"regularizer must be 'l2' or 'l1', got 'l3'"):
        pulley_deepc(data, regularizer="l3")
    with pytest.raises(ModelError, match=r"slack must be 'l2' or 'l1'"):
        pulley_deepc(data, slack="huber")
    with pytest.raises(ModelError, match=r"lambda_g must be a positive finite number"):
        pulley_deepc(data, lambda_g=np.inf)


@settings(max_examples=15)
@given(
    regularizer=st.sampled_from(["l2", "l1"]),
    slack=st.sampled_from(["l2", "l1"]),
    lambda_g=st.floats(0.01, 10.0),
    lambda_y=st.one_of(st.floats(1.0, 1e3), st.just(np.inf)),
    u_ini_slack=st.one_of(st.none(), st.floats(0.5, 100.0)),
    history_scale=st.floats(0.1, 2.0),
)
def test_deepc_options_equal_the_direct_model_property(
    regularizer: str,
    slack: str,
    lambda_g: float,
    lambda_y: float,
    u_ini_slack: float | None,
    history_scale: float,
) -> None:
    noise = 0.0 if np.isinf(lambda_y) else 1e-2
    data = pulley_data(50, noise, seed=9)
    history = pulley_data(PULLEY_T_INI, noise, seed=10)
    u_ini, y_ini = history_scale * history.u, history_scale * history.y  # a linear system
    mpc = pulley_deepc(
        data,
        lambda_g=lambda_g,
        lambda_y=lambda_y,
        u_ini_slack=u_ini_slack,
        regularizer=regularizer,
        slack=slack,
    )
    solution = MPCSolver(compile_problem(mpc), "clarabel", **SETTINGS["clarabel"]).solve(
        parameters={"d.u_ini": u_ini, "d.y_ini": y_ini}
    )
    optimum = direct_deepc_with_norms(
        data, u_ini, y_ini, regularizer, slack, u_ini_slack, lambda_y, lambda_g
    )
    assert solution.status == SolveStatus.SOLVED
    assert solution.objective == pytest.approx(optimum, rel=1e-6)
