"""The core install: a hybrid MPC solved on every native backend, no extra needed.

The reference is the same problem condensed by hand (states eliminated with the
exact discrete dynamics) and solved as a bounded linear least-squares problem
by :func:`scipy.optimize.lsq_linear`, independent of the compiled matrices.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from hybrid_deepc import HybridMPC, MPCSolver, compile_problem, hstack
from hybrid_deepc.backends import available_backends

pytestmark = pytest.mark.core

DT = 0.1
U_MAX = 1.0  # acceleration bound (m/s^2)
RHO = 0.05  # input weight against the position error
NATIVE = ("osqp", "clarabel", "piqp", "daqp")
TIGHT = {  # the objective can be 0 at the optimum: absolute tolerances far below 1e-5 squared
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 100_000},
    "clarabel": {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-10},
    "piqp": {
        "eps_abs": 1e-12,
        "eps_rel": 1e-12,
        "eps_duality_gap_abs": 1e-12,
        "eps_duality_gap_rel": 1e-12,
    },
    "daqp": {},
}


def braking_mpc(horizon: int) -> HybridMPC:
    """Double integrator tracking a position; in mode ``braked`` it may only decelerate."""
    mpc = HybridMPC(horizon=horizon, modes=("free", "braked"), dt=DT)
    p, v = mpc.state("p"), mpc.state("v")
    u = mpc.input("u", lb=-U_MAX, ub=U_MAX)
    x0, ref = mpc.parameter("x0", dim=2), mpc.parameter("ref", steps=horizon + 1)
    mpc.constrain(p[1:] == p[:-1] + DT * v[:-1] + (0.5 * DT**2) * u)
    mpc.constrain(v[1:] == v[:-1] + DT * u)
    mpc.constrain(hstack([p[:1], v[:1]]) == x0)
    mpc.constrain(u <= 0.0, when="braked")
    mpc.minimize(p - ref, 1.0)
    mpc.minimize(u, RHO)
    return mpc


def condensed_reference(x0: np.ndarray, ref: np.ndarray, braked_from: int) -> np.ndarray:
    """The optimal inputs, shape (horizon,), by bounded least squares on the condensed problem."""
    horizon = ref.size - 1
    A = np.array([[1.0, DT], [0.0, 1.0]])
    B = np.array([0.5 * DT**2, DT])
    # p_k = c' A^k x0 + sum_{j<k} c' A^(k-1-j) B u_j,  c = (1, 0)
    free_response = np.array([np.linalg.matrix_power(A, k)[0] @ x0 for k in range(horizon + 1)])
    G = np.zeros((horizon + 1, horizon))
    for k in range(1, horizon + 1):
        for j in range(k):
            G[k, j] = (np.linalg.matrix_power(A, k - 1 - j) @ B)[0]
    matrix = np.vstack([G, np.sqrt(RHO) * np.eye(horizon)])
    target = np.concatenate([ref - free_response, np.zeros(horizon)])
    upper = np.where(np.arange(horizon) >= braked_from, 0.0, U_MAX)
    result = lsq_linear(matrix, target, bounds=(-U_MAX, upper), method="bvls", tol=1e-14)
    assert result.success
    return result.x


def test_every_native_backend_is_available_without_extras() -> None:
    assert set(NATIVE) <= set(available_backends())


@pytest.mark.parametrize("backend", NATIVE)
@given(
    horizon=st.integers(3, 14),
    braked_fraction=st.floats(0.0, 1.0),
    start=st.tuples(st.floats(-1.0, 1.0), st.floats(-2.0, 2.0)),
    target=st.floats(-3.0, 3.0),
)
def test_hybrid_mpc_matches_the_condensed_least_squares_solution(
    backend: str,
    horizon: int,
    braked_fraction: float,
    start: tuple[float, float],
    target: float,
) -> None:
    braked_from = round(braked_fraction * horizon)
    x0, ref = np.array(start), np.full(horizon + 1, target)
    solver = MPCSolver(compile_problem(braking_mpc(horizon)), backend, **TIGHT[backend])
    solution = solver.solve(
        schedule=["free"] * braked_from + ["braked"] * (horizon - braked_from),
        parameters={"x0": x0, "ref": ref},
    )
    assert solution.found, solution.status
    u = solution["u"].ravel()
    np.testing.assert_allclose(u, condensed_reference(x0, ref, braked_from), atol=1e-5)
    assert np.all(u[braked_from:] <= 1e-6)
    assert np.all(np.abs(u) <= U_MAX + 1e-6)
