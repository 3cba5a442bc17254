"""Refreshing condensed schedules after a predictor update: the rank-r correction and setup_like.

References: the condensation of the updated QP from scratch (``Condenser.condense``),
a fresh compile solved on the sparse form, and CVXPY on the dense QPs.
"""

from __future__ import annotations

from dataclasses import replace

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybrid_deepc import MPCSolver, compile_problem
from hybrid_deepc.backends import BackendError, SolveStatus, make_backend
from hybrid_deepc.compile.condensed import CondensedQP, Condenser, _reciprocal_conditions

from .test_predictor_updates import Case, cases, small_case, solutions


def updated(case: Case):
    """The case's QP compiled with its first predictors, then updated to its second."""
    plant, law = case.predictors(1)
    qp = compile_problem(case.problem(0), case.scaling)
    return qp, qp.with_predictor("plant", plant).with_predictor("law", law)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=cases(), theta_scale=st.floats(0.1, 3.0), full_assembly=st.booleans())
def test_a_schedule_condensed_again_from_its_basis_equals_its_condensation_from_scratch(
    case: Case, theta_scale: float, full_assembly: bool
) -> None:
    """Both ways of the correction: the compact map changed in place, or assembled anew."""
    qp, new = updated(case)
    before, after = Condenser(qp), Condenser(new)
    theta = theta_scale * np.cos(np.arange(qp.n_theta))
    corrected = 0
    for schedule in case.schedules:
        codes = qp.encode_schedule(schedule)
        old = before.condense(codes)
        assert old.basis is None  # made at the first update, not by condense()
        eligible = old.basis_source is not None
        expected = after.condense(codes)
        got = after.recondense(old, codes)
        if eligible and full_assembly:
            assert old.basis is not None
            old.basis = replace(old.basis, U=None, U_base=None)  # as when a zero row changes
            got = after.recondense(old, codes)
        if eligible and expected.method == "inputs":
            assert got.basis is old.basis  # the correction, not a condensation from scratch
            corrected += 1
        assert_same_condensation(got, expected, theta)


def assert_same_condensation(got: CondensedQP, expected: CondensedQP, theta: np.ndarray) -> None:
    """The same method, checked rows, ``H``, ``G``, vectors at ``theta``, expansion, to rounding."""
    assert got.method == expected.method
    np.testing.assert_array_equal(got.check_rows, expected.check_rows)
    scale = 1.0 + np.abs(expected.H).max()
    np.testing.assert_allclose(got.H, expected.H, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(
        got.G, expected.G, rtol=0, atol=1e-10 * (1 + np.abs(expected.G).max(initial=0))
    )
    for g, e in zip(got.vectors(theta), expected.vectors(theta), strict=True):
        finite = np.isfinite(e)
        np.testing.assert_array_equal(np.isfinite(g), finite)
        np.testing.assert_allclose(
            g[finite], e[finite], rtol=0, atol=1e-9 * (1 + np.abs(e[finite]).max(initial=0))
        )
    w = np.sin(np.arange(expected.n))
    np.testing.assert_allclose(got.expand(w, theta), expected.expand(w, theta), rtol=0, atol=1e-9)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=cases(), theta_scale=st.floats(0.1, 3.0), data=st.data())
def test_schedules_condensed_again_together_equal_their_condensations_from_scratch(
    case: Case, theta_scale: float, data: st.DataObject
) -> None:
    """Every schedule at once (repeated, some assembled anew): each as condensed from scratch.

    The stack of corrections holds schedules of different groups (bases
    whose maps are assembled anew beside ones changed in place) and the
    same schedule more than once; each result is also the one schedule's
    correction on its own.
    """
    qp, new = updated(case)
    before, after = Condenser(qp), Condenser(new)
    theta = theta_scale * np.cos(np.arange(qp.n_theta))
    chosen = data.draw(
        st.lists(st.sampled_from(range(len(case.schedules))), min_size=1, max_size=6),
        label="schedules",
    )
    codes = [qp.encode_schedule(case.schedules[i]) for i in chosen]
    olds = [before.condense(c) for c in codes]
    assembled = data.draw(st.lists(st.booleans(), min_size=len(olds), max_size=len(olds)))
    for old, anew in zip(olds, assembled, strict=True):
        if old.basis_source is not None:
            old.basis = before._basis(old, old.basis_source)
            old.basis_source = None
            if anew:
                old.basis = replace(old.basis, U=None, U_base=None)
    together = after.recondense_all(list(zip(olds, codes, strict=True)))
    assert len(together) == len(codes)
    for old, c, got in zip(olds, codes, together, strict=True):
        expected = after.condense(c)
        if old.basis is not None and expected.method == "inputs":
            assert got.basis is old.basis  # corrected, not condensed from scratch
        assert_same_condensation(got, expected, theta)
        assert_same_condensation(got, after.recondense(old, c), theta)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=cases())
def test_refreshed_daqp_condensed_schedules_solve_like_the_sparse_form_of_a_fresh_compile(
    case: Case,
) -> None:
    """Two updates in a row (each from the first condensation), against PIQP on the sparse form."""
    solver = MPCSolver(compile_problem(case.problem(0), case.scaling), "daqp", "condensed")
    solver.set(case.values)
    solver.prepare(case.schedules)
    plant, law = case.predictors(1)
    _, first_law = case.predictors(0)
    for block, predictor in (("plant", plant), ("law", law), ("law", first_law), ("law", law)):
        solver.update_predictor(block, predictor)
    fresh = MPCSolver(compile_problem(case.problem(1), case.scaling), "piqp", "sparse")
    fresh.set(case.values)
    for got, expected in zip(solutions(solver, case), solutions(fresh, case), strict=True):
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-7 * (1 + np.abs(expected).max()))


def dense_qp(seed: int, n: int = 6, m: int = 8):
    """A strictly convex dense QP with simple bounds (unit rows) and general rows."""
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, n))
    G = np.vstack([np.eye(n)[: n // 2], rng.standard_normal((m - n // 2, n))])
    return M @ M.T + 0.5 * np.eye(n), rng.standard_normal(n), G, -np.ones(m), np.ones(m)


def cvxpy_solution(H, f, G, lo, hi) -> np.ndarray:
    x = cp.Variable(H.shape[0])
    cp.Problem(
        cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(H)) + f @ x), [G @ x >= lo, G @ x <= hi]
    ).solve(solver=cp.CLARABEL)
    return x.value


def changed(G: np.ndarray, pattern: str) -> np.ndarray:
    """``G`` of :func:`dense_qp` with other values: on its pattern or off it."""
    bounds = G.shape[1] // 2
    new = G.copy()
    new[bounds:] = 0.5 * G[bounds:] + 0.1  # the general rows, other values (no entry zero)
    if pattern == "a general row becomes a simple bound":  # zeros inside the pattern
        new[bounds] = 0.0
        new[bounds, 0] = 2.0
    elif pattern == "a simple bound becomes a general row":  # non-zeros outside it
        new[0, 1] = 0.5
    return new


@pytest.mark.parametrize("name", ["daqp", "piqp", "osqp"])
@pytest.mark.parametrize(
    "pattern",
    ["the same", "a general row becomes a simple bound", "a simple bound becomes a general row"],
)
def test_a_backend_set_up_like_another_solves_its_own_problem_and_leaves_the_other(
    name: str, pattern: str
) -> None:
    options = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 100000} if name == "osqp" else {}
    H1, f1, G1, lo, hi = dense_qp(1)
    H2, f2, _, _, _ = dense_qp(2)
    G2 = changed(G1, pattern)
    first = make_backend(name, **options)
    first.setup(H1, f1, G1, lo, hi)
    before = first.solve().x.copy()
    second = make_backend(name, **options)
    second.setup_like(first, H2, f2, G2, lo, hi)
    if name == "daqp":  # what it derived from the unit rows is reused exactly when they stay
        assert (second._perm is first._perm) == (pattern == "the same")
    solution = second.solve()
    assert solution.status == SolveStatus.SOLVED
    np.testing.assert_allclose(solution.x, cvxpy_solution(H2, f2, G2, lo, hi), atol=1e-6)
    np.testing.assert_allclose(first.solve().x, before, atol=1e-9)


@pytest.mark.parametrize("name", ["daqp", "osqp"])
def test_setup_like_checks_what_setup_checks(name: str) -> None:
    H, f, G, lo, hi = dense_qp(3)
    first = make_backend(name)
    first.setup(H, f, G, lo, hi)
    before = first.solve().x.copy()
    broken = H.copy()
    broken[1, 2] = broken[2, 1] = np.inf
    with pytest.raises(
        BackendError, match=r"matrix 'P' has a non-finite entry inf at row 2, column 1"
    ):
        make_backend(name).setup_like(first, broken, f, G, lo, hi)
    concave = -H
    with pytest.raises(BackendError, match=r"matrix 'P' is not positive semi-definite"):
        make_backend(name).setup_like(first, concave, f, G, lo, hi)
    asymmetric = H.copy()
    asymmetric[0, 1] += 1.0
    with pytest.raises(BackendError, match=r"matrix 'P' must be symmetric"):
        make_backend(name).setup_like(first, asymmetric, f, G, lo, hi)
    bad_G = G.copy()
    bad_G[3, 0] = np.nan
    with pytest.raises(
        BackendError, match=r"matrix 'A' has a non-finite entry nan at row 3, column 0"
    ):
        make_backend(name).setup_like(first, H, f, bad_G, lo, hi)
    np.testing.assert_allclose(first.solve().x, before, atol=1e-12)


def test_schedules_condensed_in_the_background_are_condensed_again_from_their_basis() -> None:
    """A second update starts from the worker's condensations of the first (not from scratch)."""
    case = small_case()
    solver = MPCSolver(compile_problem(case.problem(0)), "daqp", new_schedules="background")
    solver.set(case.values)
    solver.prepare(case.schedules)
    plant, law = case.predictors(1)
    _, first_law = case.predictors(0)
    solver.update_predictor("plant", plant)
    solver.wait_for_schedules()
    bases = {id(future.result().condensed.basis) for future in solver._pending.values()}
    for block, predictor in (("law", first_law), ("law", law)):
        solver.update_predictor(block, predictor)
        solver.wait_for_schedules()
    condensed = [future.result().condensed for future in solver._pending.values()]
    assert condensed and {id(c.basis) for c in condensed} <= bases
    fresh = MPCSolver(compile_problem(case.problem(1)), "piqp", "sparse")
    fresh.set(case.values)
    for got, expected in zip(solutions(solver, case), solutions(fresh, case), strict=True):
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-7 * (1 + np.abs(expected).max()))


@settings(max_examples=30, deadline=None)
@given(
    size=st.integers(1, 5),
    matrices=st.integers(1, 5),
    singular=st.lists(st.integers(0, 4), max_size=3),
    data=st.data(),
)
def test_reciprocal_conditions_of_a_stack_are_numpys_one_norm_conditions(
    size: int, matrices: int, singular: list[int], data: st.DataObject
) -> None:
    """Each matrix's ``1 / cond_1``; zero for a singular one (a zero row), the others unspoilt."""
    entries = st.floats(-10, 10, allow_nan=False).filter(lambda v: v == 0 or abs(v) > 1e-3)
    C = np.array(
        data.draw(
            st.lists(
                st.lists(
                    st.lists(entries, min_size=size, max_size=size), min_size=size, max_size=size
                ),
                min_size=matrices,
                max_size=matrices,
            ),
            label="C",
        )
    )
    for index in singular:
        if index < matrices:
            C[index, 0] = 0.0
    got = _reciprocal_conditions(C)
    assert got.shape == (matrices,)
    for matrix, value in zip(C, got, strict=True):
        expected = 1.0 / np.linalg.cond(matrix, 1) if np.linalg.matrix_rank(matrix) == size else 0.0
        if expected == 0.0 or not np.isfinite(expected):
            assert value < 1e-12
        else:
            np.testing.assert_allclose(value, expected, rtol=1e-6)
