"""The drawn problem written directly in CVXPY, and the judge of the library's answers.

Independent of the library: the constraints are written per step from the
spec (no expressions, no compiled matrices, no CVXPY backend); the DeePC
Hankel matrices are built here from the samples. Only the data block's
predictor matrices ``G_future``, ``G_ini`` come from the library's fit (the
predictor is tested against exact LTI systems elsewhere); how they enter the
QP (time-major stacking of the inputs and the history) is written here.

The reference solves with two independent interior-point solvers (Clarabel
and PIQP) at tolerances far below those of the backends judged, and checks
each answer on the model itself: a point counts only if it satisfies every
constraint to :data:`REFERENCE_VIOLATION` times the data's magnitude, an
absolute measure (relative tolerances let Clarabel report "optimal" at a
point of magnitude 2.6e9, 27 % below the optimum, whose dynamics were broken
by 3e-7: a draw whose states grow twelvefold per step). The reference's
optimum is the lowest objective of a checked point (one solver stopping
1.5e-4 short is then overruled by the other). Without a checked point, a
solver's infeasibility verdict stands; else the schedule has no reference
(status ``unverified``: the draw is skipped).

A library point is judged by plugging it into the reference's variables: its
constraint violations and objective are evaluated by CVXPY.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

from hybrid_deepc.predictors import DataTransitionMatrix
from tests.differential.spec import ProblemSpec

#: The reference's solvers and their tolerances (CVXPY names and settings).
REFERENCE_SOLVERS = (
    ("CLARABEL", {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}),
    ("PIQP", {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 500}),
)
#: A reference point counts when no constraint is violated by more than this
#: times ``max(1, largest |constant| of the model)``.
REFERENCE_VIOLATION = 1e-8


def hankel_depth(samples: np.ndarray, depth: int) -> np.ndarray:
    """Block-Hankel matrix, column ``j`` = samples ``j .. j + depth - 1`` stacked time-major."""
    steps, channels = samples.shape
    columns = steps - depth + 1
    matrix = np.empty((depth * channels, columns))
    for j in range(columns):
        matrix[:, j] = samples[j : j + depth].reshape(-1)
    return matrix


@dataclass(frozen=True)
class Evaluation:
    """A point evaluated by the reference.

    Attributes
    ----------
    objective : float
    violation : float
        Largest constraint violation.
    magnitude : float
        ``max(1, |point|_inf)``.
    priced_violation : float
        ``sum_i |lambda*_i| violation_i`` with the reference's multipliers: by
        Lagrangian duality no point's objective is below ``f* - priced_violation``,
        so a point may undercut the optimum by that much (it is that infeasible).
    """

    objective: float
    violation: float
    magnitude: float
    priced_violation: float


@dataclass
class Reference:
    """The CVXPY problem of one schedule and its variables by library signal name."""

    problem: cp.Problem
    variables: dict[str, cp.Variable]
    status: str
    objective: float
    #: The multipliers of ``problem.constraints`` at the reference's point.
    duals: list = field(default_factory=list)
    #: Each solver's status, objective and violation (for the record).
    tried: list = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return self.status == cp.OPTIMAL

    @property
    def infeasible(self) -> bool:
        return self.status == cp.INFEASIBLE

    def evaluate(self, values: dict[str, np.ndarray]) -> Evaluation:
        """The reference's view of a library point (see :class:`Evaluation`)."""
        magnitude = 1.0
        for name, variable in self.variables.items():
            value = np.asarray(values[name], dtype=float).reshape(variable.shape)
            variable.value = value
            magnitude = max(magnitude, float(np.abs(value).max(initial=0.0)))
        violation, priced = 0.0, 0.0
        for constraint, dual in zip(self.problem.constraints, self.duals, strict=True):
            excess = np.asarray(constraint.violation(), dtype=float)
            violation = max(violation, float(excess.max(initial=0.0)))
            if dual is not None:
                priced += float(np.abs(np.asarray(dual)).ravel() @ excess.ravel())
        return Evaluation(float(self.problem.objective.value), violation, magnitude, priced)


def _violation(problem: cp.Problem) -> float:
    """The largest constraint violation at the variables' current values (inf without values)."""
    if any(variable.value is None for variable in problem.variables()):
        return float("inf")
    return max(
        float(np.asarray(con.violation(), dtype=float).max(initial=0.0))
        for con in problem.constraints
    )


def solve_checked(problem: cp.Problem, variables: dict[str, cp.Variable]) -> Reference:
    """``problem`` solved by each of :data:`REFERENCE_SOLVERS`; the point chosen (module doc)."""
    scale = max([1.0] + [float(np.abs(c.value).max(initial=0.0)) for c in problem.constants()])
    allowed = REFERENCE_VIOLATION * scale
    best: tuple | None = None
    tried, infeasible = [], False
    for solver, settings in REFERENCE_SOLVERS:
        try:
            problem.solve(solver=solver, **settings)
            status = problem.status
        except cp.SolverError:
            status = "solver_error"
        violation = _violation(problem) if status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) else None
        objective = float(problem.value) if violation is not None else float("nan")
        tried.append((solver, status, objective, violation))
        infeasible = infeasible or status == cp.INFEASIBLE
        if violation is not None and violation <= allowed and (best is None or objective < best[0]):
            best = (
                objective,
                {name: variable.value.copy() for name, variable in variables.items()},
                [
                    None if c.dual_value is None else np.copy(c.dual_value)
                    for c in problem.constraints
                ],
            )
    if best is None:
        status = cp.INFEASIBLE if infeasible else "unverified"
        return Reference(
            problem, variables, status, float("nan"), [None] * len(problem.constraints), tried
        )
    objective, values, duals = best
    for name, variable in variables.items():
        variable.value = values[name]
    return Reference(problem, variables, cp.OPTIMAL, objective, duals, tried)


def build(
    spec: ProblemSpec, predictor: DataTransitionMatrix | None, schedule: tuple[int, ...]
) -> Reference:
    """The CVXPY model of ``spec`` under ``schedule``, solved."""
    N, nx, nu = spec.horizon, spec.nx, spec.nu
    X = cp.Variable((N + 1, nx))
    U = cp.Variable((N, nu))
    Y = cp.Variable((N, 1))
    variables: dict[str, cp.Variable] = {"x": X, "u": U, "y": Y}
    constraints = [
        X[0] == spec.x0,
        X[1:] == X[:-1] @ spec.A.T + U @ spec.B.T + Y @ spec.e[None, :],
    ]
    if spec.x_box is not None:
        constraints += [X >= spec.x_box[0][None, :], X <= spec.x_box[1][None, :]]
    if spec.u_box is not None:
        constraints += [U >= spec.u_box[0][None, :], U <= spec.u_box[1][None, :]]
    W = None
    if spec.data_block is not None:
        block = spec.data_block
        W = cp.Variable((N, 1))
        variables["w"] = W
        columns = [U[:, c : c + 1] for c in block.channels]
        if block.state_input == "current":
            columns.insert(0, X[:-1, 0:1])
        elif block.state_input == "next":
            columns.insert(0, X[1:, 0:1])
        # the inputs stacked time-major: all channels of step 0, then step 1, ...
        future_vec = cp.vec(cp.hstack(columns).T, order="F")
        history = np.concatenate([block.u_ini.reshape(-1), block.y_ini.reshape(-1)])
        constraints.append(W[:, 0] == predictor.G_future @ future_vec + predictor.G_ini @ history)
    steps = np.arange(N)
    codes = np.asarray(schedule)
    for index, mode in enumerate(spec.modes):
        here = steps[codes == index]  # the steps in this mode
        if here.size == 0:
            continue
        if mode.coupling == "zero":
            constraints.append(Y[here, 0] == 0)
        elif mode.coupling == "data":
            constraints.append(Y[here, 0] == W[here, 0])
        elif mode.coupling == "affine":
            constraints.append(Y[here, 0] == X[here] @ mode.k + mode.r)
        if mode.cap_channel is not None:
            constraints.append(U[here, mode.cap_channel] <= spec.umax[mode.cap_channel])
        if mode.mixed is not None:
            a, b, h = mode.mixed
            constraints.append(X[here] @ a + U[here] @ b <= h)
    # the floor's rows refer to step min(k, N - 1) for the states k = 1..N
    floored = [k for k in range(1, N + 1) if spec.modes[schedule[min(k, N - 1)]].floor]
    if floored:
        constraints.append(X[floored, 0] >= spec.xmin)
    cost = cp.sum(cp.multiply(spec.q[None, :], cp.square(X - spec.x_ref)))
    cost += cp.sum(cp.multiply(spec.r[None, :], cp.square(U)))
    cost += spec.wy * cp.sum_squares(Y)
    if spec.deepc is not None:
        dc = spec.deepc
        depth = dc.t_ini + dc.steps
        hu = hankel_depth(dc.data.u, depth)
        hy = hankel_depth(dc.data.outputs(), depth)
        g = cp.Variable((1, hu.shape[1]))
        sigma = cp.Variable((1, dc.t_ini))
        V = cp.Variable((dc.steps, 1))
        variables.update({"dc.g": g, "dc.sigma": sigma, "v": V})
        split = dc.t_ini
        constraints += [
            hu[:split] @ g[0] == dc.u_ini[:, 0],
            hy[:split] @ g[0] - sigma[0] == dc.y_ini[:, 0],
            hu[split:] @ g[0] == U[: dc.steps, 0],
            hy[split:] @ g[0] == V[:, 0],
        ]
        cost += dc.lambda_g * cp.sum_squares(g) + dc.lambda_y * cp.sum_squares(sigma)
        cost += dc.weight * cp.sum_squares(V - dc.v_ref)
    return solve_checked(cp.Problem(cp.Minimize(cost), constraints), variables)
