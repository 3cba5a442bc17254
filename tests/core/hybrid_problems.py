"""Random hybrid MPC problems, declared with hybrid_deepc and written directly in CVXPY.

The CVXPY formulation is built from the same random numbers but without the
library's expressions or compiler, so it is an independent reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from hypothesis import assume
from hypothesis import strategies as st

from hybrid_deepc.data import Trajectory
from hybrid_deepc.errors import NotPersistentlyExcitingError
from hybrid_deepc.model import HybridMPC
from hybrid_deepc.predictors import DataTransitionMatrix
from tests.differential.spec import grid_array, grid_floats

#: The modes of a :class:`RandomHybrid` schedule.
MODES = ("free", "coupled")


@dataclass
class RandomHybrid:
    """A random two-mode MPC with a data-augmented block and its parameter values.

    Dynamics ``x+ = A x + B u + E y``; mode "free": ``y = 0``; mode "coupled":
    ``y = w`` and ``u[0] >= -u_floor`` (always feasible inside the input box);
    ``w`` comes from a data transition matrix driven by ``(x[0], u[0])``.
    """

    horizon: int
    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    u_max: np.ndarray
    u_floor: float
    Q: np.ndarray
    R: np.ndarray
    predictor: DataTransitionMatrix
    values: dict[str, np.ndarray]

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return int(self.B.shape[1])

    @classmethod
    def draw(cls, seed: int, horizon: int = 6, nx: int = 2, nu: int = 2) -> RandomHybrid:
        rng = np.random.default_rng(seed)
        A = rng.standard_normal((nx, nx))
        A *= 0.95 / max(1e-9, max(abs(np.linalg.eigvals(A))))
        B = rng.standard_normal((nx, nu))
        E = rng.standard_normal((nx, 1))
        t_ini = 3
        steps = 12 * (t_ini + horizon) + 40
        data = Trajectory(rng.standard_normal((steps, 2)), rng.standard_normal((steps, 1)))
        predictor = DataTransitionMatrix.fit(data, t_ini, horizon, lambda_g=0.5, lambda_y=10.0)
        values = {
            "x0": rng.uniform(-1, 1, (1, nx)),
            "x_ref": rng.uniform(-1, 1, (horizon + 1, nx)),
            "w.u_ini": rng.standard_normal((t_ini, 2)),
            "w.y_ini": rng.standard_normal((t_ini, 1)),
        }
        return cls(
            horizon=horizon,
            A=A,
            B=B,
            E=E,
            u_max=rng.uniform(0.3, 2.0, nu),
            u_floor=float(rng.uniform(0.0, 0.3)),
            Q=np.diag(rng.uniform(0.5, 5.0, nx)),
            R=np.diag(rng.uniform(0.1, 1.0, nu)),
            predictor=predictor,
            values=values,
        )

    def declare(self) -> HybridMPC:
        """The problem written with hybrid_deepc's declarative layer."""
        nx, nu = self.B.shape
        mpc = HybridMPC(horizon=self.horizon, modes=("free", "coupled"))
        x = mpc.state("x", dim=nx)
        u = mpc.input("u", dim=nu, lb=-self.u_max, ub=self.u_max)
        y = mpc.auxiliary("y")
        w = mpc.auxiliary("w")
        x0 = mpc.parameter("x0", dim=nx)
        x_ref = mpc.parameter("x_ref", dim=nx, steps=self.horizon + 1)
        mpc.constrain(x[1:] == self.A @ x[:-1] + self.B @ u + self.E @ y, name="dynamics")
        mpc.constrain(x[:1] == x0, name="initial")
        mpc.constrain(y == 0, when="free", name="free_force")
        mpc.constrain(y == w, when="coupled", name="coupled_force")
        mpc.constrain(u[:, 0] >= -self.u_floor, when="coupled", name="floor")
        mpc.data_dynamics("w", self.predictor, inputs=[x[:-1, 0], u[:, 0]], output=w)
        mpc.minimize(x - x_ref, self.Q, name="tracking")
        mpc.minimize(u, self.R, name="effort")
        return mpc

    def reference(self, schedule: list[str]) -> tuple[float, np.ndarray]:
        """Optimal cost and inputs ``(horizon, nu)`` from a direct CVXPY model (Clarabel)."""
        nx, nu = self.B.shape
        N = self.horizon
        X = cp.Variable((N + 1, nx))
        U = cp.Variable((N, nu))
        Y = cp.Variable(N)
        W = cp.Variable(N)
        layout = self.predictor.layout
        future = cp.vec(cp.hstack([X[:-1, 0:1], U[:, 0:1]]).T, order="F")
        history = np.concatenate([self.values["w.u_ini"].ravel(), self.values["w.y_ini"].ravel()])
        constraints = [
            X[0] == self.values["x0"][0],
            W == self.predictor.G_future @ future + self.predictor.G_ini @ history,
            U <= np.tile(self.u_max, (N, 1)),
            U >= -np.tile(self.u_max, (N, 1)),
        ]
        assert layout.horizon == N
        for k in range(N):
            constraints.append(X[k + 1] == self.A @ X[k] + self.B @ U[k] + self.E[:, 0] * Y[k])
            if schedule[k] == "free":
                constraints.append(Y[k] == 0)
            else:
                constraints += [Y[k] == W[k], U[k, 0] >= -self.u_floor]
        cost = sum(cp.quad_form(X[k] - self.values["x_ref"][k], self.Q) for k in range(N + 1))
        cost += sum(cp.quad_form(U[k], self.R) for k in range(N))
        problem = cp.Problem(cp.Minimize(cost), constraints)
        problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
        assert problem.status == cp.OPTIMAL, problem.status
        return float(problem.value), np.asarray(U.value)


@st.composite
def random_hybrids(draw: st.DrawFn) -> tuple[RandomHybrid, list[str]]:
    """A :class:`RandomHybrid` drawn entry by entry, and a mode schedule over its horizon.

    Dimensions (horizon 1-6, 1-3 states, 1-3 inputs, history 1-3 samples),
    the matrices, bounds, weights, data and parameter values are drawn on the
    grid of :func:`~tests.differential.spec.grid_floats`, so a failing case
    shrinks to a short horizon, few states and simple numbers.
    """
    horizon, nx, nu = draw(st.integers(1, 6)), draw(st.integers(1, 3)), draw(st.integers(1, 3))
    t_ini = draw(st.integers(1, 3))
    A = draw(grid_array((nx, nx), -1.0, 1.0))
    radius = max(abs(np.linalg.eigvals(A)))
    if radius > 0.95:
        A = A * (0.95 / radius)
    steps = 12 * (t_ini + horizon) + 40
    data = Trajectory(
        draw(grid_array((steps, 2), -1.0, 1.0)), draw(grid_array((steps, 1), -1.0, 1.0))
    )
    try:
        predictor = DataTransitionMatrix.fit(data, t_ini, horizon, lambda_g=0.5, lambda_y=10.0)
    except NotPersistentlyExcitingError:
        assume(False)  # shrinking keeps the data exciting (a zero input cannot be fitted)
    case = RandomHybrid(
        horizon=horizon,
        A=A,
        B=draw(grid_array((nx, nu), -1.0, 1.0)),
        E=draw(grid_array((nx, 1), -1.0, 1.0)),
        u_max=draw(grid_array((nu,), 0.3, 2.0)),
        u_floor=draw(grid_floats(0.0, 0.3)),
        Q=np.diag(draw(grid_array((nx,), 0.5, 5.0))),
        R=np.diag(draw(grid_array((nu,), 0.1, 1.0))),
        predictor=predictor,
        values={
            "x0": draw(grid_array((1, nx), -1.0, 1.0)),
            "x_ref": draw(grid_array((horizon + 1, nx), -1.0, 1.0)),
            "w.u_ini": draw(grid_array((t_ini, 2), -2.0, 2.0)),
            "w.y_ini": draw(grid_array((t_ini, 1), -2.0, 2.0)),
        },
    )
    schedule = draw(st.lists(st.sampled_from(MODES), min_size=horizon, max_size=horizon))
    return case, schedule
