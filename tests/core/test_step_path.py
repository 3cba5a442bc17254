"""The per-step path's shortcuts give what the general path gives, and keep every check."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_deepc import MPCSolver
from hybrid_deepc.backends import BackendError, make_backend, residuals
from hybrid_deepc.backends.residuals import Curvature
from hybrid_deepc.compile import ParameterError, compile_problem
from hybrid_deepc.compile.condensed import Condenser
from hybrid_deepc.model import HybridMPC
from tests.budget import examples
from tests.core.hybrid_problems import RandomHybrid

PAIRS = [("daqp", "condensed"), ("osqp", "condensed"), ("daqp", "sparse"), ("osqp", "sparse")]
schedules = st.lists(st.sampled_from(["free", "coupled"]), min_size=6, max_size=6)


@pytest.mark.parametrize(("solver", "form"), PAIRS)
@pytest.mark.parametrize("scaling", ["off", "equilibrate"])
@settings(max_examples=examples(6), deadline=None)
@given(seed=st.integers(0, 2**31), first=schedules, second=schedules)
def test_signals_read_by_name_equal_the_expanded_decision_vector(
    solver: str, form: str, scaling: str, seed: int, first: list[str], second: list[str]
) -> None:
    """A signal read straight from the solver's vector equals the slice of the full ``x``.

    Read before and after ``x``, on a solution kept while later solves (other
    parameters, the same and another schedule) reuse the plan's buffers.
    """
    case = RandomHybrid.draw(seed)
    compiled = compile_problem(case.declare(), scaling=scaling)
    solver_ = MPCSolver(compiled, solver, form=form)
    solver_.set(case.values)
    kept = solver_.solve(schedule=first)
    if not kept.found:
        return
    kept_u = kept["u"]  # lazily, from the solver's own vector
    x0 = solver_.parameter_view("x0")
    for schedule in (first, second, first):
        x0 += 0.1
        later = solver_.solve(schedule=schedule)
        if later.found:
            u_then_x = later["u"]
            np.testing.assert_allclose(u_then_x, compiled.unpack(later.x)["u"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(kept["u"], kept_u, rtol=0, atol=0)  # repeatable
    np.testing.assert_allclose(kept_u, kept.values()["u"], rtol=0, atol=1e-12)
    assert kept["u"].shape == (case.horizon, 2)
    for name, block in compiled.variables.items():  # every signal, x already expanded
        np.testing.assert_array_equal(kept[name], kept.x[block.indices].reshape(block.shape))


@pytest.mark.parametrize(("solver", "form"), PAIRS)
def test_a_bad_parameter_after_many_good_steps_raises_the_typed_error(
    solver: str, form: str
) -> None:
    case = RandomHybrid.draw(31)
    mpc_solver = MPCSolver(compile_problem(case.declare()), solver, form=form)
    rng = np.random.default_rng(31)
    codes = [mpc_solver.compiled.encode_schedule(s) for s in (["free"] * 6, ["coupled"] * 6)]
    x_ref = np.asarray(case.values["x_ref"], dtype=float)
    for step in range(60):  # the fast paths: exactly shaped float arrays, encoded schedules
        mpc_solver.set({**case.values, "x_ref": x_ref + 0.01 * rng.standard_normal(x_ref.shape)})
        assert mpc_solver.solve(schedule=codes[step % 2]).found
    before = mpc_solver.theta.copy()
    bad = x_ref.copy()
    bad[3, 0] = np.nan
    mpc_solver.set(x_ref=bad)
    with pytest.raises(ParameterError, match="'x_ref' has a non-finite value at step 3, channel 0"):
        mpc_solver.solve(schedule=codes[0])
    with pytest.raises(ParameterError, match="'x_ref' has a non-finite value at step 3, channel 0"):
        mpc_solver.solve(schedule=codes[1])
    mpc_solver.set(x_ref=x_ref)
    good = mpc_solver.theta.copy()
    with pytest.raises(ParameterError, match="unknown parameter 'x_rf'"):
        mpc_solver.set(x_ref=x_ref + 1.0, x_rf=x_ref)  # nothing of the call is stored
    np.testing.assert_array_equal(mpc_solver.theta, good)
    with pytest.raises(ParameterError, match="x_ref"):
        mpc_solver.set(x_ref=x_ref[:-1])  # a wrong shape is checked by set()
    with pytest.raises(ParameterError, match="x_ref"):
        mpc_solver.set(x_ref=x_ref.astype(np.float32) * np.float32(np.inf))
    np.testing.assert_array_equal(mpc_solver.theta, good)
    assert not np.array_equal(before, good)
    assert mpc_solver.solve(schedule=codes[0]).found


def _psd(blocks: list[tuple[int, int]], rng: np.random.Generator) -> sp.csc_matrix:
    """Block-diagonal PSD matrix: a block of size ``k`` and rank ``r`` per entry."""
    parts = []
    for size, rank in blocks:
        factor = rng.standard_normal((size, rank))
        parts.append(factor @ factor.T)
    return sp.csc_matrix(sp.block_diag(parts))


@settings(max_examples=examples(40), deadline=None)
@given(
    blocks=st.lists(
        st.integers(1, 6).flatmap(lambda k: st.tuples(st.just(k), st.integers(0, k))),
        min_size=1,
        max_size=5,
    ),
    seed=st.integers(0, 2**16),
    dense=st.booleans(),
    whole=st.booleans(),
)
def test_the_singularity_test_from_eigenvalues_is_the_curvatures(
    blocks: list[tuple[int, int]], seed: int, dense: bool, whole: bool
) -> None:
    """Both ways of :meth:`Curvature.singular_of`: one eigenvalue problem, or block by block."""
    P = _psd(blocks, np.random.default_rng(seed))
    given_P = P.toarray() if dense else P
    limit = residuals.DENSE_EIGENVALUES_MAX if whole else 0  # 0: the blocks, unless half filled
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(residuals, "DENSE_EIGENVALUES_MAX", limit)
        found = Curvature.singular_of(given_P)
    assert found == Curvature.of(given_P).singular
    assert found == any(rank < size for size, rank in blocks)


def test_a_condensed_solver_still_rejects_a_non_convex_cost() -> None:
    """The condensed setups skip the convexity check because the compiled P is checked once."""
    mpc = HybridMPC(horizon=3, modes=("only",))
    x, u = mpc.state("x"), mpc.input("u", lb=-1.0, ub=1.0)
    x0 = mpc.parameter("x0")
    mpc.constrain(x[:1] == x0)
    mpc.constrain(x[1:] == x[:-1] + u)
    mpc.minimize(x, 1.0)
    convex = compile_problem(mpc, scaling="off")
    compiled = dataclasses.replace(convex, P=sp.csc_matrix(-convex.P))  # concave
    for form in ("condensed", "sparse"):
        solver = MPCSolver(compiled, "daqp", form=form)
        solver.set(x0=[0.0])
        with pytest.raises(BackendError, match="not positive semi-definite"):
            solver.solve()
    backend = make_backend("daqp")
    with pytest.raises(BackendError, match="not positive semi-definite"):
        backend.setup(-np.eye(2), np.zeros(2), np.eye(2), -np.ones(2), np.ones(2))


def test_condensed_rows_without_a_finite_bound_are_left_out() -> None:
    mpc = HybridMPC(horizon=4, modes=("only",))
    # the first component's bound rows have no finite bound (as an estimator's state bounds)
    x = mpc.state("x", dim=2, lb=[-np.inf, -5.0], ub=[np.inf, 5.0])
    u = mpc.input("u", dim=2, lb=-1.0, ub=1.0)
    x0 = mpc.parameter("x0", dim=2)
    mpc.constrain(x[:1] == x0)
    mpc.constrain(x[1:] == x[:-1] + 0.5 * u)
    mpc.minimize(x, 1.0)
    mpc.minimize(u, 0.1)
    compiled = compile_problem(mpc, scaling="off")
    codes = compiled.encode_schedule(None)
    condensed = Condenser(compiled).condense(codes)
    bounded = np.isfinite(compiled.l0) | np.isfinite(compiled.u0)
    assert (~bounded).sum() > 0
    # every bounded inequality row is in G or, when fixed by the equalities (x_0), checked
    assert condensed.G.shape[0] + condensed.check_rows.size == (bounded & ~compiled.equality).sum()
    assert bounded[condensed.check_rows].all()
    answers = []
    for form in ("condensed", "sparse"):
        solver = MPCSolver(compiled, "daqp", form=form)
        solver.set(x0=[[1.0, -3.0]])
        solution = solver.solve()
        assert solution.found
        answers.append(solution["u"])
    np.testing.assert_allclose(answers[0], answers[1], atol=1e-8)
