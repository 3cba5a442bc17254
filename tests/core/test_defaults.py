"""Backend defaults: accurate on a two-tank DeePC or not ``solved``; a caller's settings win.

The reference is a CVXPY model of DeePC written from its definition (Hankel
matrices built here with numpy), solved by Clarabel at 1e-12.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from hybrid_deepc import HybridMPC, MPCSolver, Trajectory, compile_problem
from hybrid_deepc.backends import SolveStatus, make_backend
from hybrid_deepc.backends.osqp_ import DEFAULTS as OSQP_DEFAULTS
from hybrid_deepc.backends.piqp_ import DEFAULTS as PIQP_DEFAULTS

# the two-tank plant of PyDeePC's example: x+ = A x + B u, y = C x
A = np.array([[0.70469, 0.0], [0.24664, 0.70469]])
B = np.array([[0.75937], [0.12515]])
C = np.array([[0.0, 1.0]])
T_INI, N, T = 4, 10, 200
LAMBDA_G, LAMBDA_Y, Q, R, TARGET = 1e-1, 1e3, 1.0, 1e-2, 10.0  # the target needs u > 1


def simulate(u: np.ndarray) -> np.ndarray:
    x, y = np.zeros(2), np.empty((len(u), 1))
    for t, command in enumerate(u):
        y[t] = C @ x
        x = A @ x + B @ command
    return y


U_DATA = np.random.default_rng(0).uniform(-1, 1, (T, 1))
Y_DATA = simulate(U_DATA)
U_INI = np.full((T_INI, 1), 0.3)
Y_INI = simulate(np.full((50, 1), 0.3))[-T_INI:]
VALUES = {"r": [TARGET], "deepc.u_ini": U_INI, "deepc.y_ini": Y_INI}


def two_tank_deepc() -> HybridMPC:
    mpc = HybridMPC(horizon=N)
    u, y = mpc.input("u", lb=-1.0, ub=1.0), mpc.auxiliary("y")
    data = Trajectory(U_DATA, Y_DATA)
    mpc.deepc("deepc", data, T_INI, inputs=u, outputs=y, lambda_g=LAMBDA_G, lambda_y=LAMBDA_Y)
    r = mpc.parameter("r")
    mpc.minimize(y - r, Q)
    mpc.minimize(u, R)
    return mpc


def reference() -> tuple[float, np.ndarray]:
    depth, columns = T_INI + N, T - T_INI - N + 1
    Hu = np.array([U_DATA[i : i + columns, 0] for i in range(depth)])
    Hy = np.array([Y_DATA[i : i + columns, 0] for i in range(depth)])
    g, u, y, sigma = cp.Variable(columns), cp.Variable(N), cp.Variable(N), cp.Variable(T_INI)
    constraints = [
        Hu[:T_INI] @ g == U_INI[:, 0],
        Hy[:T_INI] @ g == Y_INI[:, 0] + sigma,
        Hu[T_INI:] @ g == u,
        Hy[T_INI:] @ g == y,
        cp.abs(u) <= 1,
    ]
    cost = Q * cp.sum_squares(y - TARGET) + R * cp.sum_squares(u)
    cost += LAMBDA_G * cp.sum_squares(g) + LAMBDA_Y * cp.sum_squares(sigma)
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    return float(problem.value), np.asarray(u.value)


@pytest.fixture(scope="module")
def optimum() -> tuple[float, np.ndarray]:
    return reference()


@pytest.mark.parametrize("form", ["sparse", "condensed"])
@pytest.mark.parametrize("name", ["osqp", "clarabel", "piqp", "daqp"])
def test_defaults_are_accurate_on_the_two_tank_deepc(
    name: str, form: str, optimum: tuple[float, np.ndarray]
) -> None:
    objective, u = optimum
    assert u.max() == pytest.approx(1.0, abs=1e-8)  # the input bound is active
    solution = MPCSolver(compile_problem(two_tank_deepc()), name, form=form).solve(
        parameters=VALUES
    )
    if name == "daqp" and form == "sparse" and not solution.found:
        return  # DAQP on a singular sparse H is residual-checked and may decline
    assert solution.found, solution.status  # OSQP too: its point is polished here
    assert solution.objective == pytest.approx(objective, rel=1e-6)
    assert solution["u"].max() <= 1.0 + 1e-6


def test_a_callers_settings_replace_the_defaults_one_by_one() -> None:
    osqp = make_backend("osqp", eps_abs=1e-3, max_iter=100)
    assert osqp.settings["eps_abs"] == 1e-3 and osqp.settings["max_iter"] == 100
    assert osqp.settings["eps_rel"] == OSQP_DEFAULTS["eps_rel"]
    piqp = make_backend("piqp", eps_abs=1e-6)
    assert piqp.settings["eps_abs"] == 1e-6
    assert piqp.settings["eps_duality_gap_rel"] == PIQP_DEFAULTS["eps_duality_gap_rel"]


def test_osqp_checks_its_points_at_any_accuracy_unless_the_caller_turns_the_check_off() -> None:
    """At OSQP's own eps 1e-3 its point is still checked (and turned down here, 0.43 % low).

    Only ``verify_residuals=False`` accepts OSQP's points as it reports them.
    """
    compiled = compile_problem(two_tank_deepc())
    loose = {"eps_abs": 1e-3, "eps_rel": 1e-3, "polishing": False}
    checked_loose = MPCSolver(compiled, "osqp", **loose).solve(parameters=VALUES)
    assert "residuals" in checked_loose.raw.info
    assert checked_loose.status is SolveStatus.SOLVED_INACCURATE
    unchecked = MPCSolver(compiled, "osqp", **loose, verify_residuals=False)
    solution = unchecked.solve(parameters=VALUES)
    assert solution.found and "residuals" not in solution.raw.info
    checked = MPCSolver(compiled, "osqp").solve(parameters=VALUES)
    assert checked.found and "residuals" in checked.raw.info
