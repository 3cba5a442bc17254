"""Declarative layer and compiler: definitions, errors, fixed sparsity, equivalence."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hybrid_deepc.compile import CompiledQP, ParameterError, compile_problem
from hybrid_deepc.compile.condensed import ELIMINATION_MAX_COND, condense
from hybrid_deepc.compile.scaling import SCALING_MODES, ScalingMode
from hybrid_deepc.model import HybridMPC, ModelError
from tests.core.hybrid_problems import RandomHybrid

schedules = st.lists(st.sampled_from(["free", "coupled"]), min_size=6, max_size=6)


def solve_compiled(
    qp: CompiledQP, theta: np.ndarray, codes: np.ndarray
) -> tuple[float, np.ndarray]:
    """Solve the compiled QP's matrices directly with CVXPY/Clarabel (no backend code).

    Returns the objective and the decision vector in the signals' units.
    """
    q, l, u = qp.vectors(theta, codes)
    x = cp.Variable(qp.n)
    lower, upper = np.isfinite(l), np.isfinite(u)
    problem = cp.Problem(
        cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(qp.P)) + q @ x),
        [qp.A[lower] @ x >= l[lower], qp.A[upper] @ x <= u[upper]],
    )
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    assert problem.status == cp.OPTIMAL
    cost = 1.0 if qp.scaling is None else qp.scaling.cost
    return float(problem.value) / cost + qp.objective_constant(theta), qp.unscale(x.value)


@given(seed=st.integers(0, 2**31), schedule=schedules, scaling=st.sampled_from(SCALING_MODES))
def test_compiled_qp_equals_direct_cvxpy_model(
    seed: int, schedule: list[str], scaling: ScalingMode
) -> None:
    case = RandomHybrid.draw(seed)
    qp = compile_problem(case.declare(), scaling=scaling)
    theta = qp.pack_parameters(case.values)
    objective, x = solve_compiled(qp, theta, qp.encode_schedule(schedule))
    reference_objective, reference_u = case.reference(schedule)
    assert objective == pytest.approx(reference_objective, rel=1e-6, abs=1e-7)
    np.testing.assert_allclose(qp.unpack(x)["u"], reference_u, rtol=1e-4, atol=1e-5)


@given(seed=st.integers(0, 2**31), schedule=schedules)
def test_condensed_qp_has_the_same_optimum(seed: int, schedule: list[str]) -> None:
    case = RandomHybrid.draw(seed)
    qp = compile_problem(case.declare())
    theta = qp.pack_parameters(case.values)
    codes = qp.encode_schedule(schedule)
    condensed = condense(qp, codes)
    # the inputs are kept only through a well-conditioned elimination (else an
    # orthonormal null-space basis), so the condensed QP is as well scaled
    assert np.linalg.cond(condensed.T) <= ELIMINATION_MAX_COND
    assert condensed.n == qp.variables["u"].shape[0] * qp.variables["u"].shape[1]
    f, lo, hi = condensed.vectors(theta)
    w = cp.Variable(condensed.n)
    lower, upper = np.isfinite(lo), np.isfinite(hi)
    problem = cp.Problem(
        cp.Minimize(0.5 * cp.quad_form(w, cp.psd_wrap(condensed.H)) + f @ w),
        [condensed.G[lower] @ w >= lo[lower], condensed.G[upper] @ w <= hi[upper]],
    )
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    x_hat = condensed.expand(np.asarray(w.value), theta)  # in the compiled QP's scaled variables
    q, _, _ = qp.vectors(theta, codes)
    cost = 1.0 if qp.scaling is None else qp.scaling.cost
    objective = (0.5 * x_hat @ (qp.P @ x_hat) + q @ x_hat) / cost
    objective += qp.objective_constant(theta)
    reference_objective, reference_u = case.reference(schedule)
    assert objective == pytest.approx(reference_objective, rel=1e-6, abs=1e-7)
    x = qp.unscale(x_hat)
    assert qp.objective(x, theta) == pytest.approx(objective, rel=1e-9, abs=1e-9)
    np.testing.assert_allclose(qp.unpack(x)["u"], reference_u, rtol=1e-4, atol=1e-5)
    assert condensed.satisfies_checked_rows(x_hat, theta, 1e-6)


def test_sparsity_is_identical_for_every_schedule() -> None:
    case = RandomHybrid.draw(3)
    qp = compile_problem(case.declare())
    theta = qp.pack_parameters(case.values)
    horizon = case.horizon
    patterns = set()
    bounds = set()
    for switch in range(horizon + 1):
        schedule = ["free"] * switch + ["coupled"] * (horizon - switch)
        codes = qp.encode_schedule(schedule)
        _, l, u = qp.vectors(theta, codes)
        bounds.add(tuple(np.isinf(l)) + tuple(np.isinf(u)))
        patterns.add((qp.A.indptr.tobytes(), qp.A.indices.tobytes(), qp.P.indices.tobytes()))
    assert len(patterns) == 1  # matrices do not depend on the schedule
    assert len(bounds) == horizon + 1  # only the bounds do


def test_mode_conditional_rows_switch_off_with_infinite_bounds() -> None:
    case = RandomHybrid.draw(4)
    qp = compile_problem(case.declare())
    theta = qp.pack_parameters(case.values)
    rows = qp.constraints["coupled_force"].indices
    _, l_free, u_free = qp.vectors(theta, qp.encode_schedule("free"))
    _, l_on, u_on = qp.vectors(theta, qp.encode_schedule("coupled"))
    assert np.all(l_free[rows] == -np.inf) and np.all(u_free[rows] == np.inf)
    np.testing.assert_array_equal(l_on[rows], u_on[rows])  # an equality when active
    assert np.isfinite(l_on[rows]).all()


def test_parameters_enter_bounds_linearly() -> None:
    case = RandomHybrid.draw(5)
    qp = compile_problem(case.declare())
    codes = qp.encode_schedule("coupled")
    theta_a = qp.pack_parameters(case.values)
    theta_b = qp.pack_parameters({k: 2 * v for k, v in case.values.items()})
    zero = np.zeros(qp.n_theta)
    for a, b, c in zip(
        qp.vectors(theta_a, codes), qp.vectors(theta_b, codes), qp.vectors(zero, codes), strict=True
    ):
        finite = np.isfinite(c)
        np.testing.assert_allclose(
            b[finite] - c[finite], 2 * (a[finite] - c[finite]), rtol=1e-10, atol=1e-10
        )


def test_definition_errors_name_the_item() -> None:
    mpc = HybridMPC(horizon=5, modes=("flight", "ground"))
    z = mpc.state("z")
    u = mpc.input("u", lb=0.0, ub=1.0)
    with pytest.raises(ModelError, match="name 'z' is already used"):
        mpc.state("z")
    with pytest.raises(ModelError, match=r"mode 'grund' is not declared.*\('flight', 'ground'\)"):
        mpc.constrain(u == 0, when="grund")
    with pytest.raises(
        ModelError, match=r"shape mismatch: 'z' has shape \(6, 1\), 'u' has shape \(5, 1\)"
    ):
        mpc.constrain(z == u)
    with pytest.raises(ModelError, match="not affine"):
        mpc.constrain(z[1:] * u == 0)
    with pytest.raises(ModelError, match="cost 'bad' is not convex"):
        mpc.minimize(u, -1.0, name="bad")
    with pytest.raises(ModelError, match="does not fit an expression with 1 channel"):
        mpc.minimize(u, np.eye(2))
    with pytest.raises(ModelError, match="matrix of shape \\(2, 3\\) cannot multiply 'z'"):
        mpc.constrain(np.ones((2, 3)) @ z == 0)
    with pytest.raises(ModelError, match="has no truth value"):
        bool(z[1:] <= u)
    other = HybridMPC(horizon=5)
    with pytest.raises(ModelError, match="different problems"):
        mpc.constrain(u == other.input("v"))
    with pytest.raises(ModelError, match="leaves the horizon"):
        mpc.constrain(u == 0, start=2)


def test_parameter_errors_name_the_parameter() -> None:
    mpc = HybridMPC(horizon=4)
    x = mpc.state("x", dim=2)
    x0 = mpc.parameter("x0", dim=2)
    mpc.constrain(x[:1] == x0)
    mpc.minimize(x)
    qp = compile_problem(mpc)
    with pytest.raises(
        ParameterError,
        match=r"'x0' must be shaped \(1, 2\) or flat \(2,\), time-major, got shape \(3,\)",
    ):
        qp.pack_parameters({"x0": [1.0, 2.0, 3.0]})
    np.testing.assert_array_equal(qp.pack_parameters({"x0": [1.0, 2.0]}), [1.0, 2.0])
    with pytest.raises(
        ParameterError, match="parameter 'x0' has a non-finite value at step 0, channel 1"
    ):
        qp.pack_parameters({"x0": [1.0, np.nan]})
    with pytest.raises(ParameterError, match="unknown parameter 'x1'"):
        qp.pack_parameters({"x1": [1.0, 2.0]})
    with pytest.raises(ModelError, match="mode schedule must have 4 entries"):
        qp.encode_schedule(["default"] * 3)


def test_data_block_checks_shapes_against_the_predictor() -> None:
    case = RandomHybrid.draw(6)
    mpc = HybridMPC(horizon=case.horizon)
    x = mpc.state("x")
    w = mpc.auxiliary("w")
    with pytest.raises(ModelError, match=r"inputs must be shaped \(6, 2\)"):
        mpc.data_dynamics("w", case.predictor, inputs=[x[:-1]], output=w)
    with pytest.raises(ModelError, match="predictor must be an AffinePredictor"):
        mpc.data_dynamics("w", object(), inputs=[x[:-1]], output=w)  # type: ignore[arg-type]


def test_expression_algebra_matches_numpy() -> None:
    mpc = HybridMPC(horizon=3)
    x = mpc.state("x", dim=2)
    p = mpc.parameter("p", dim=2)
    M = np.array([[1.0, 2.0], [3.0, -1.0], [0.5, 0.5]])
    expr = M @ (2.0 * x[1:] - p) + np.array([1.0, 2.0, 3.0])
    values = np.arange(8.0).reshape(4, 2)
    p_value = np.array([0.3, -0.7])
    theta = np.zeros(mpc.n_parameters)
    theta[p.indices] = p_value
    vec = expr.X @ values.ravel() + expr.Theta @ theta + expr.c
    expected = (2.0 * values[1:] - p_value) @ M.T + np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(vec.reshape(expr.shape), expected)
    channel = x[:, 1]
    np.testing.assert_allclose(channel.X @ values.ravel(), values[:, 1])


def test_every_error_type_of_the_library_is_exported_at_top_level() -> None:
    import hybrid_deepc
    import hybrid_deepc.plants.base  # the plant errors' module
    from hybrid_deepc.errors import HybridDeepcError

    def subclasses(cls: type) -> set[type]:
        direct = set(cls.__subclasses__())
        return direct.union(*(subclasses(sub) for sub in direct))

    library = {
        cls
        for cls in subclasses(HybridDeepcError)
        if cls.__module__.startswith("hybrid_deepc")
        and not cls.__module__.startswith("hybrid_deepc.plants.px4")  # the PX4 adapter's own
    }
    assert len(library) >= 11
    missing = sorted(
        cls.__name__ for cls in library if getattr(hybrid_deepc, cls.__name__, None) is not cls
    )
    assert not missing
