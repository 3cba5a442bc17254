"""Compile-time scaling: same solutions, multipliers and objectives in the signals' units.

References are CVXPY problems written from the problem statement in SI units
(never from the compiled matrices), solved by Clarabel at tight tolerances.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import event, given, reject, settings
from hypothesis import strategies as st

from hybrid_deepc import HybridMPC, ModelError, MPCSolver, compile_problem
from hybrid_deepc.compile.scaling import ScalingMode, equilibrate, signal_magnitudes
from tests.budget import examples
from tests.differential.reference import solve_checked

SCALED: list[ScalingMode] = ["signals", "equilibrate"]
BACKENDS = [
    (name, form)
    for name in ("osqp", "clarabel", "piqp", "daqp")
    for form in ("sparse", "condensed")
]
TIGHT = {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11}


@dataclass
class UnitsProblem:
    """A linear system in mixed units: ``x+ = A x + B u``, ``|u| <= u_max``, quadratic costs.

    Built from a system in normalised coordinates by the unit scales
    ``x = S_x x_n``, ``u = S_u u_n`` (10^-3 .. 10^3), so the matrix entries of
    the compiled QP span many orders of magnitude.
    """

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    u_max: np.ndarray
    x0: np.ndarray
    x_ref: np.ndarray
    horizon: int
    state_units: np.ndarray

    def declare(self, hinted: bool = False) -> HybridMPC:
        n, m = self.B.shape
        mpc = HybridMPC(horizon=self.horizon)
        x = mpc.state("x", dim=n, scale=self.state_units if hinted else None)
        u = mpc.input("u", dim=m, lb=-self.u_max, ub=self.u_max)
        x0, x_ref = mpc.parameter("x0", dim=n), mpc.parameter("x_ref", dim=n)
        mpc.constrain(x[:1] == x0)
        mpc.constrain(x[1:] == self.A @ x[:-1] + self.B @ u)
        mpc.minimize(x[1:] - x_ref, self.Q)
        mpc.minimize(u, self.R)
        return mpc

    @property
    def values(self) -> dict[str, np.ndarray]:
        return {"x0": self.x0, "x_ref": self.x_ref}

    def input_curvature(self) -> np.ndarray:
        """``M`` with ``cost(u* + d) = cost* + g'd + d'Md`` (``d``, ``u`` flattened step-major).

        Written from the problem statement: ``x_{t+1} = A^(t+1) x0 + sum_k A^(t-k) B u_k``.
        """
        n, m = self.B.shape
        N = self.horizon
        gamma = np.zeros((N * n, N * m))  # x_1..x_N from u_0..u_{N-1}
        for t in range(N):
            for k in range(t + 1):
                block = np.linalg.matrix_power(self.A, t - k) @ self.B
                gamma[t * n : (t + 1) * n, k * m : (k + 1) * m] = block
        return gamma.T @ np.kron(np.eye(N), self.Q) @ gamma + np.kron(np.eye(N), self.R)

    def reference(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        """Optimal cost, inputs ``(N, m)``, multipliers of ``u <= u_max`` minus ``u >= -u_max``.

        As the differential test's reference (:func:`tests.differential.reference.solve_checked`):
        solved by Clarabel and PIQP, a point counted only where it satisfies every
        constraint to 1e-8 of the largest constant, the lowest objective of those;
        ``None`` when neither solver gives such a point.
        """
        n, m = self.B.shape
        N = self.horizon
        x, u = cp.Variable((N + 1, n)), cp.Variable((N, m))
        upper = [u[t] <= self.u_max for t in range(N)]
        lower = [u[t] >= -self.u_max for t in range(N)]
        constraints = [x[0] == self.x0, *upper, *lower]
        constraints += [x[t + 1] == self.A @ x[t] + self.B @ u[t] for t in range(N)]
        cost = sum(
            cp.quad_form(x[t + 1] - self.x_ref, self.Q) + cp.quad_form(u[t], self.R)
            for t in range(N)
        )
        reference = solve_checked(cp.Problem(cp.Minimize(cost), constraints), {"u": u})
        if not reference.feasible:
            return None
        multipliers = reference.duals[1 : 1 + 2 * N]
        duals = np.array(multipliers[:N]) - np.array(multipliers[N:])
        return reference.objective, np.asarray(u.value), duals


@st.composite
def units_problems(draw: st.DrawFn) -> UnitsProblem:
    n, m = draw(st.integers(1, 3)), draw(st.integers(1, 2))
    horizon = draw(st.integers(2, 6))
    entries = st.floats(-0.9, 0.9, allow_nan=False)
    A_n = np.array(draw(st.lists(entries, min_size=n * n, max_size=n * n))).reshape(n, n) / n
    A_n += np.eye(n) * draw(st.floats(0.3, 1.0))
    B_n = np.array(draw(st.lists(entries, min_size=n * m, max_size=n * m))).reshape(n, m)
    B_n[np.arange(min(n, m)), np.arange(min(n, m))] += 1.0  # every input acts
    exponents = st.integers(-3, 3)
    S_x = 10.0 ** np.array(draw(st.lists(exponents, min_size=n, max_size=n)))
    S_u = 10.0 ** np.array(draw(st.lists(exponents, min_size=m, max_size=m)))
    x0_n = np.array(draw(st.lists(st.floats(-2, 2), min_size=n, max_size=n)))
    x_ref_n = np.array(draw(st.lists(st.floats(-2, 2), min_size=n, max_size=n)))
    u_max_n = draw(st.floats(0.2, 2.0))  # often active
    weight = draw(st.floats(1e-3, 1.0))
    return UnitsProblem(
        A=S_x[:, None] * A_n / S_x[None, :],
        B=S_x[:, None] * B_n / S_u[None, :],
        Q=np.diag(1.0 / S_x**2),
        R=np.diag(weight / S_u**2),
        u_max=u_max_n * S_u,
        x0=x0_n * S_x,
        x_ref=x_ref_n * S_x,
        horizon=horizon,
        state_units=S_x,
    )


#: Relative objective error each backend's defaults reach: OSQP's ``eps`` 1e-5 with
#: polishing leaves equalities violated by about 1e-8 (its polishing's regularisation),
#: worth up to 1e-5 of a small objective; the others are at 1e-8 or exact.
OBJECTIVE_RTOL = {"osqp": 1e-4, "clarabel": 1e-6, "piqp": 1e-6, "daqp": 1e-6, "cvxpy": 1e-6}


def assert_matches(
    solution, problem: UnitsProblem, objective: float, u: np.ndarray, name: str
) -> None:
    rtol = OBJECTIVE_RTOL[name]
    tolerance = rtol * abs(objective) + 1e-9 * (1 + objective)
    assert solution.objective == pytest.approx(objective, rel=rtol, abs=1e-9 * (1 + objective))
    # inputs within their bounds to 1e-6 of the bound (in the input's units)
    assert np.all(np.abs(solution["u"]) <= problem.u_max * (1 + 1e-6))
    # and near the optimum in the cost's own metric: for a feasible u, cost(u) - cost* is at
    # least d'Md (d = u - u*), so the objective's accuracy bounds exactly that, not |d| along
    # directions the cost hardly curves (an input weighted 2e-7: OSQP condensed 0.18 off of a
    # bound of 100 with the objective 9.5e-9 relative off); plus 1e-6 for a bound held to 1e-6
    d = (np.asarray(solution["u"]) - u).ravel()
    assert d @ problem.input_curvature() @ d <= tolerance + 1e-6 * (1 + objective), name


@settings(max_examples=examples(12))
@given(problem=units_problems(), hinted=st.booleans(), scaling=st.sampled_from(SCALED))
def test_every_backend_and_form_solves_the_scaled_qp_in_the_signals_units(
    problem: UnitsProblem, hinted: bool, scaling: ScalingMode
) -> None:
    reference = problem.reference()
    if reference is None:  # neither reference solver certified a point: counted, skipped
        event("no trustworthy reference")
        reject()
    objective, u, duals = reference
    compiled = compile_problem(problem.declare(hinted), scaling=scaling)
    bounds = compiled.constraints["u.bounds"].indices
    for name, form in BACKENDS:
        solution = MPCSolver(compiled, name, form=form).solve(parameters=problem.values)
        if name in ("osqp", "daqp") and not solution.found:
            continue  # may fail (max_iterations, a residual check), never be wrong
        assert solution.found, (name, form, solution.status)
        assert_matches(solution, problem, objective, u, name)
        polished = solution.raw.info.get("polish_status", 1) == 1
        if form == "sparse" and name != "daqp" and polished:
            # multipliers agree in objective units (multiplier times the bound it holds)
            difference = np.abs(solution.duals[bounds].reshape(u.shape) - duals) * problem.u_max
            assert difference.max() <= 1e-6 * (1 + objective), (name, form)


@settings(max_examples=10)
@given(problem=units_problems(), scaling=st.sampled_from(SCALED))
def test_unscaled_kkt_conditions_hold_for_the_returned_point_and_multipliers(
    problem: UnitsProblem, scaling: ScalingMode
) -> None:
    """KKT of the unscaled QP (compiled without scaling), row by row in each row's own units.

    Row by row, because a residual relative to the largest bound of a problem in
    mixed units (kN next to mm) says nothing about its small rows.
    """
    plain = compile_problem(problem.declare(), scaling="off")
    theta = plain.pack_parameters(problem.values)
    q, l, u = plain.vectors(theta, plain.encode_schedule(None))
    for name in ("clarabel", "piqp", "osqp"):
        compiled = compile_problem(problem.declare(), scaling=scaling)
        solution = MPCSolver(compiled, name).solve(parameters=problem.values)
        polished = solution.raw.info.get("polish_status") == 1
        if name == "osqp" and not (polished and solution.found):
            continue  # only a polished OSQP point has multipliers of this accuracy; it may
            # also fail its residual check (solved_inaccurate), never be wrong
        assert solution.found, (name, solution.status)
        x, y = solution.x, solution.duals
        Ax = plain.A @ x
        # each row's magnitude: of its terms, its bounds, and (a floor) its terms at unit size
        units = np.concatenate(
            [
                np.tile(problem.state_units, problem.horizon + 1),
                np.tile(problem.u_max, problem.horizon),
            ]
        )
        row_scale = np.maximum.reduce(
            [
                np.abs(plain.A) @ np.abs(x),
                np.abs(np.where(np.isfinite(l), l, 0)),
                np.abs(np.where(np.isfinite(u), u, 0)),
                np.abs(plain.A) @ units,
            ]
        )
        violation = np.maximum(np.maximum(l - Ax, Ax - u), 0.0) / row_scale
        assert violation.max() <= 1e-6, name
        # stationarity per variable, relative to its terms or, where they are small, to the
        # gradient that moves the cost by the objective over the variable's unit: 1e-6 of it
        # is the objective accuracy the backends document (a floor of 1e-9 of that gradient
        # asked 1e-15 of the objective of a costless state: PIQP's 6.3e-13 at eps 1e-12 failed)
        terms = np.abs(plain.P) @ np.abs(x) + np.abs(q) + np.abs(plain.A.T) @ np.abs(y)
        floor = (1 + abs(solution.objective)) / units
        stationarity = np.abs(plain.P @ x + q + plain.A.T @ y) / (terms + floor)
        assert stationarity.max() <= 1e-6, name
        # a multiplier pushes only from a bound the row has: upper for y > 0, lower for y < 0
        # (unless negligible in objective units, |y_i| times the row's magnitude)
        bound = np.where(y > 0, u, np.where(y < 0, l, np.nan))
        pushes = np.isfinite(bound)
        negligible = np.abs(y) * row_scale <= 1e-9 * (1 + abs(solution.objective))
        assert np.all(pushes | negligible), name
        # complementarity in objective units (|y_i| times the row's distance from the bound it
        # pushes from), summed over the inequality rows: within 1e-6 of the objective (an
        # interior point leaves y_i s_i of its gap tolerance on inactive rows)
        rows = pushes & (l != u)
        complementarity = float(np.sum(np.abs(y[rows] * (Ax[rows] - bound[rows]))))
        assert complementarity <= 1e-6 * (1 + abs(solution.objective)), name


@given(problem=units_problems(), scaling=st.sampled_from(SCALED))
def test_unscaled_recovers_the_unscaled_compilation(
    problem: UnitsProblem, scaling: ScalingMode
) -> None:
    plain = compile_problem(problem.declare(), scaling="off")
    recovered = compile_problem(problem.declare(True), scaling=scaling).unscaled()
    assert recovered.scaling is None
    for name in ("P", "A", "Q_theta", "L_theta", "U_theta"):
        difference = abs(getattr(recovered, name) - getattr(plain, name)).max()
        assert difference <= 1e-12 * max(1.0, abs(getattr(plain, name)).max()), name
    for name in ("q0", "l0", "u0"):
        np.testing.assert_allclose(getattr(recovered, name), getattr(plain, name), rtol=1e-12)


@given(problem=units_problems())
def test_equilibration_evens_out_the_kkt_norms(problem: UnitsProblem) -> None:
    plain = compile_problem(problem.declare(), scaling="off")
    scaled = compile_problem(problem.declare(), scaling="equilibrate")

    def spread(P: sp.spmatrix, A: sp.spmatrix) -> float:
        kkt = sp.bmat([[P, A.T], [A, None]]).tocsc()
        norms = abs(kkt).max(axis=0).toarray().ravel()
        norms = norms[norms > 0]
        return float(norms.max() / norms.min())

    assert spread(scaled.P, scaled.A) <= max(10.0, spread(plain.P, plain.A))


def test_scale_hints_and_box_bounds_give_the_starting_variable_scaling() -> None:
    mpc = HybridMPC(horizon=3)
    mpc.state("p", dim=2, scale=[1e-3, 5.0])
    mpc.input("F", lb=-200.0, ub=100.0)
    mpc.input("free_input")
    mpc.auxiliary("one_sided", lb=0.0)
    magnitudes = signal_magnitudes(mpc)
    np.testing.assert_array_equal(magnitudes[mpc.signals["p"].indices], [1e-3, 5.0] * 4)
    np.testing.assert_array_equal(magnitudes[mpc.signals["F"].indices], 200.0)
    np.testing.assert_array_equal(magnitudes[mpc.signals["free_input"].indices], 1.0)
    np.testing.assert_array_equal(magnitudes[mpc.signals["one_sided"].indices], 1.0)
    P, A = sp.identity(mpc.n_variables, format="csc"), sp.csc_matrix((0, mpc.n_variables))
    np.testing.assert_array_equal(equilibrate(P, A, magnitudes, iterations=0).variables, magnitudes)


@pytest.mark.parametrize(
    ("scale", "message"),
    [
        (0.0, "positive and finite"),
        (-1.0, "positive and finite"),
        (np.inf, "positive and finite"),
        (np.nan, "positive and finite"),
        (1e-300, "between"),
        ([1.0, 2.0, 3.0], "does not broadcast"),
        ("big", "signal 'thrust'"),
    ],
)
def test_a_bad_scale_hint_is_a_model_error_naming_the_signal(scale: object, message: str) -> None:
    mpc = HybridMPC(horizon=4)
    with pytest.raises(ModelError, match="signal 'thrust'") as error:
        mpc.input("thrust", dim=2, scale=scale)
    assert message in str(error.value)
    with pytest.raises(ModelError, match="signal 'z'"):
        mpc.state("z", scale=[[1.0], [2.0]])  # 2 steps, the state has 5


def badly_scaled_press() -> tuple[HybridMPC, dict[str, list[float]]]:
    """A 1000 kg press table on a 1e6 N/m mount, in SI units (matrix entries 1e-5 .. 1e6).

    Without scaling, OSQP on the sparse form ends at max_iterations after
    100000 iterations at eps 1e-5 and its "solved" at 1e-4 is inaccurate.
    """
    N, dt, mass, stiffness, damping = 40, 1e-2, 1000.0, 1e6, 20.0
    mpc = HybridMPC(horizon=N)
    p = mpc.state("p", lb=-5e-3, ub=5e-3)  # m
    v = mpc.state("v", lb=-0.5, ub=0.5)  # m/s
    F = mpc.input("F", lb=-1e3, ub=1e3)  # N
    x0, ref = mpc.parameter("x0", dim=2), mpc.parameter("ref")
    mpc.constrain(p[:1] == x0[:, :1])
    mpc.constrain(v[:1] == x0[:, 1:])
    mpc.constrain(p[1:] == p[:-1] + dt * v[:-1])
    mpc.constrain(v[1:] == v[:-1] + dt / mass * (F - stiffness * p[:-1] - damping * v[:-1]))
    mpc.minimize(p - ref, 1e6)
    mpc.minimize(v, 1.0)
    mpc.minimize(F, 1e-6)
    return mpc, {"x0": [0.0, 0.0], "ref": [4e-3]}


def press_reference() -> float:
    N, dt, mass, stiffness, damping = 40, 1e-2, 1000.0, 1e6, 20.0
    p, v, F = cp.Variable(N + 1), cp.Variable(N + 1), cp.Variable(N)
    constraints = [p[0] == 0, v[0] == 0, cp.abs(p) <= 5e-3, cp.abs(v) <= 0.5, cp.abs(F) <= 1e3]
    constraints += [p[1:] == p[:-1] + dt * v[:-1]]
    constraints += [v[1:] == v[:-1] + dt / mass * (F - stiffness * p[:-1] - damping * v[:-1])]
    cost = 1e6 * cp.sum_squares(p - 4e-3) + cp.sum_squares(v) + 1e-6 * cp.sum_squares(F)
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(solver=cp.CLARABEL, **TIGHT)
    return float(problem.value)


@pytest.mark.parametrize("scaling", SCALED)
@pytest.mark.parametrize(("name", "form"), [*BACKENDS, ("cvxpy", "sparse")])
def test_the_badly_scaled_press_solves_accurately_everywhere(
    name: str, form: str, scaling: ScalingMode
) -> None:
    mpc, values = badly_scaled_press()
    compiled = compile_problem(mpc, scaling=scaling)
    solution = MPCSolver(compiled, name, form=form).solve(parameters=values)
    assert solution.found, solution.status  # OSQP sparse too, at its default eps 1e-5
    assert solution.objective == pytest.approx(press_reference(), rel=1e-6)
    assert np.all(np.abs(solution["F"]) <= 1e3 * (1 + 1e-9))


def test_an_unknown_scaling_is_a_model_error() -> None:
    mpc, _ = badly_scaled_press()
    with pytest.raises(ModelError, match="scaling must be one of"):
        compile_problem(mpc, scaling="ruiz")  # type: ignore[arg-type]


@settings(max_examples=10)
@given(
    problem=units_problems(),
    scaling=st.sampled_from([*SCALED, "off"]),
    form=st.sampled_from(["sparse", "condensed"]),
)
def test_the_residual_check_scales_the_objective_bound_by_the_reported_objective(
    problem: UnitsProblem, scaling: ScalingMode, form: str
) -> None:
    """The backend's ``(1/2 x'Px + q'x + offset) / unit`` (its objective frame) is the reported
    objective: the scaled QP's cost over ``c`` plus the dropped constants (was: the bound was
    relative to the backend's own value, which misses them)."""
    compiled = compile_problem(problem.declare(False), scaling=scaling)
    solver = MPCSolver(compiled, "clarabel", form=form, verify_residuals=True)
    solution = solver.solve(parameters=problem.values)
    if not solution.found:
        reject()
    backend = solver._cache.lookup(solution.schedule).backend
    frame = backend.objective_frame
    assert frame is not None
    framed = (solution.raw.objective + frame.offset()) / frame.unit
    assert framed == pytest.approx(solution.objective, rel=1e-9, abs=1e-9)
