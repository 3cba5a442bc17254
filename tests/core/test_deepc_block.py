"""The classic DeePC block (g as a decision variable) against a direct CVXPY DeePC."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from hybrid_deepc import HybridMPC, MPCSolver, Trajectory
from hybrid_deepc.compile import compile_problem
from hybrid_deepc.errors import NotPersistentlyExcitingError
from tests.conftest import LTISystem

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
