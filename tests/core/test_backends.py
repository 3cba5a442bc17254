"""Solver backends: agreement with a high-accuracy reference, row-type switching,
warm starts, infeasibility, input checks and the registry."""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import example, given
from hypothesis import strategies as st

from hybrid_deepc.backends import (
    BackendError,
    QPBackend,
    SolveStatus,
    available_backends,
    make_backend,
)
from hybrid_deepc.backends.rows import row_types

# Tight tolerances: every backend must match the reference to 1e-5 relative.
TIGHT = {
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 100_000},
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10},
    "daqp": {},
    "cvxpy": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "cvxpy:OSQP": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 100_000},
    "highs": {"qp_regularization_value": 0.0},
    "qpsolvers:scs": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iters": 200_000},
}
BACKENDS = list(TIGHT)
#: OSQP's ADMM may stall on a draw (an answer it does not claim): its documented limits.
ADMM, ADMM_LIMITS = (
    {"osqp", "cvxpy:OSQP"},
    {SolveStatus.MAX_ITERATIONS, SolveStatus.SOLVED_INACCURATE},
)
# Backends that certify infeasibility; qpsolvers only says "not found".
CERTIFYING = ["osqp", "clarabel", "piqp", "daqp", "cvxpy", "cvxpy:OSQP"]
#: Backends whose solver passes an infeasibility certificate on (checked by the backend).
INFEASIBILITY_CERTIFIED = ["osqp", "clarabel", "piqp", "cvxpy", "cvxpy:OSQP"]
NOT_CERTIFYING = ["highs", "qpsolvers:scs"]


@dataclass
class QP:
    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray


def feasible_bounds(
    A: sp.csc_matrix, kinds: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the given row kinds (0 free, 1 lower, 2 upper, 3 range, 4 equal) around a
    random point, so that the problem is feasible."""
    ax = A @ rng.standard_normal(A.shape[1])
    l = np.full(A.shape[0], -np.inf)
    u = np.full(A.shape[0], np.inf)
    lower, upper, equal = np.isin(kinds, (1, 3)), np.isin(kinds, (2, 3)), kinds == 4
    l[lower] = ax[lower] - rng.uniform(0.0, 1.0, lower.sum())
    u[upper] = ax[upper] + rng.uniform(0.0, 1.0, upper.sum())
    l[equal] = u[equal] = ax[equal]
    return l, u


def random_matrices(n: int, m: int, rng: np.random.Generator) -> tuple[sp.csc_matrix, ...]:
    """``P = M'M + 0.1 I`` and ``A`` mixing sparse rows with unit rows (scaled, either sign)."""
    M = sp.random(n, n, density=0.4, random_state=rng)
    P = (M.T @ M + 0.1 * sp.eye(n)).tocsc()
    n_unit = min(m // 3, n)
    unit = sp.csr_matrix(
        (
            rng.choice([-1.0, 1.0], n_unit) * rng.uniform(0.5, 2.0, n_unit),
            (np.arange(n_unit), rng.integers(0, n, n_unit)),  # repeats: a second unit row
        ),
        shape=(n_unit, n),
    )
    general = sp.random(m - n_unit, n, density=0.5, random_state=rng).tocsr()
    general = general + sp.csr_matrix(  # no empty rows
        (np.ones(m - n_unit), (np.arange(m - n_unit), rng.integers(0, n, m - n_unit))),
        shape=(m - n_unit, n),
    )
    return P, sp.vstack([unit, general]).tocsc()


def random_kinds(m: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """Random row kinds with fewer equality rows than variables (independent equalities)."""
    kinds = rng.integers(0, 4, m)
    kinds[rng.permutation(m)[: rng.integers(0, max(1, n // 2) + 1)]] = 4
    return kinds


def random_qp(n: int, m: int, seed: int) -> QP:
    rng = np.random.default_rng(seed)
    P, A = random_matrices(n, m, rng)
    l, u = feasible_bounds(A, random_kinds(m, n, rng), rng)
    return QP(P, 3.0 * rng.standard_normal(n), A, l, u)


def reference(qp: QP) -> tuple[np.ndarray, float]:
    """High-accuracy solution: CVXPY + Clarabel with tight tolerances, masks written here."""
    x = cp.Variable(qp.q.size)
    A = qp.A.tocsr()
    equal = qp.l == qp.u
    lower = np.isfinite(qp.l) & ~equal
    upper = np.isfinite(qp.u) & ~equal
    constraints = []
    if equal.any():
        constraints.append(A[equal] @ x == qp.l[equal])
    if lower.any():
        constraints.append(A[lower] @ x >= qp.l[lower])
    if upper.any():
        constraints.append(A[upper] @ x <= qp.u[upper])
    objective = 0.5 * cp.quad_form(x, cp.psd_wrap(qp.P)) + qp.q @ x
    problem = cp.Problem(cp.Minimize(objective), constraints)
    problem.solve(solver="CLARABEL", tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    assert problem.status == cp.OPTIMAL
    return x.value, float(problem.value)


def assert_matches(backend: QPBackend, qp: QP, solution, expected: tuple[np.ndarray, float]):
    """Solution equals the reference (1e-5 relative) and satisfies the KKT conditions with y."""
    x_ref, f_ref = expected
    assert solution.status is SolveStatus.SOLVED, (backend.name, solution.info)
    scale = max(1.0, np.abs(x_ref).max(initial=0.0))
    assert np.abs(solution.x - x_ref).max(initial=0.0) <= 1e-5 * scale, backend.name
    assert abs(solution.objective - f_ref) <= 1e-5 * max(1.0, abs(f_ref)), backend.name
    y = solution.y
    assert y is not None, backend.name
    gradient_scale = max(1.0, np.abs(qp.q).max(), np.abs(qp.P @ x_ref).max(initial=0.0))
    stationarity = qp.P @ solution.x + qp.q + qp.A.T @ y
    assert np.abs(stationarity).max(initial=0.0) <= 1e-4 * gradient_scale, backend.name
    ax = qp.A @ solution.x
    tol = 1e-5 * max(1.0, np.abs(ax).max(initial=0.0))
    assert (ax >= qp.l - tol).all() and (ax <= qp.u + tol).all(), backend.name
    # A multiplier may only push where its bound is finite and (nearly) active.
    y_tol = 1e-4 * max(1.0, np.abs(y).max(initial=0.0))
    assert np.all(np.abs(ax - qp.u)[y > y_tol] <= 1e-4 * scale), backend.name
    assert np.all(np.abs(ax - qp.l)[y < -y_tol] <= 1e-4 * scale), backend.name


def solved_by(name: str, qp: QP) -> tuple[QPBackend, object]:
    backend = make_backend(name, **TIGHT[name])
    backend.setup(qp.P, qp.q, qp.A, qp.l, qp.u)
    return backend, backend.solve()


@given(
    n=st.integers(1, 12),
    m=st.integers(0, 18),
    seed=st.integers(0, 2**32 - 1),
)
@example(n=2, m=5, seed=583028245)  # OSQP stalls (ADMM_LIMITS); every other backend matches
def test_every_backend_matches_reference(n: int, m: int, seed: int) -> None:
    qp = random_qp(n, m, seed)
    expected = reference(qp)
    unconstrained = not (np.isfinite(qp.l) | np.isfinite(qp.u)).any()
    for name in BACKENDS:
        if unconstrained and name == "qpsolvers:scs":
            continue  # qpsolvers solves it by LSQR itself, with an absolute 1e-8 residual check
        backend, solution = solved_by(name, qp)
        if name in ADMM and solution.status in ADMM_LIMITS:
            continue
        assert_matches(backend, qp, solution, expected)


def pattern_sequence(seed: int) -> tuple[sp.csc_matrix, sp.csc_matrix, list, list[int]]:
    """Fixed P, A and a sequence of (q, l, u) over 4 row-type patterns, revisited."""
    rng = np.random.default_rng(seed)
    n, m = 10, 15
    P, A = random_matrices(n, m, rng)
    patterns = [random_kinds(m, n, rng) for _ in range(4)]
    patterns[1][:4] = 0  # a schedule switching rows off ...
    patterns[2][:4] = 4  # ... and on as equalities
    order = [0, 1, 2, 0, 3, 1, 2, 0, 3]
    steps = [(3.0 * rng.standard_normal(n), *feasible_bounds(A, patterns[k], rng)) for k in order]
    return P, A, steps, order


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_row_type_switching(seed: int) -> None:
    P, A, steps, order = pattern_sequence(seed)
    expected = [reference(QP(P, q, A, l, u)) for q, l, u in steps]
    full = {row_types(l, u).tobytes() for _, l, u in steps}
    merged = {row_types(l, u, merge_inequalities=True).tobytes() for _, l, u in steps}
    for name in BACKENDS:
        backend = make_backend(name, **TIGHT[name])
        q, l, u = steps[0]
        backend.setup(P, q, A, l, u)
        for index, (q, l, u) in enumerate(steps):
            if index:
                backend.update(q, l, u)
            assert_matches(backend, QP(P, q, A, l, u), backend.solve(), expected[index])
            if index == len(set(order)):  # every pattern seen once, revisits follow
                calls_after_first_visits = backend.setup_calls
        expected_calls = {
            "osqp": 1,
            "daqp": 1,
            "piqp": len(merged),
            "clarabel": len(full),
            "cvxpy": len(full),
            "cvxpy:OSQP": len(full),
        }.get(name, len(steps))  # qpsolvers: stateless, one setup per solve
        assert backend.setup_calls == expected_calls, name
        if name not in NOT_CERTIFYING:
            assert backend.setup_calls == calls_after_first_visits, name


def test_pattern_cache_evicts_least_recently_used() -> None:
    P, A, steps, _ = pattern_sequence(0)
    backend = make_backend("clarabel", max_patterns=2)
    q, l, u = steps[0]
    backend.setup(P, q, A, l, u)
    for q, l, u in steps[1:]:
        backend.update(q, l, u)
        assert backend.solve().status is SolveStatus.SOLVED
    assert backend.patterns_cached == 2
    # order 0 1 2 0 3 1 2 0 3 with room for two: every visit misses
    assert backend.setup_calls == len(steps)


def shifted_q_sequence(backend: QPBackend, steps: int = 30) -> list[int]:
    qp = random_qp(20, 25, seed=5)
    direction = np.random.default_rng(1).standard_normal(qp.q.size)
    backend.setup(qp.P, qp.q, qp.A, qp.l, qp.u)
    iterations = []
    for step in range(steps):
        backend.update(qp.q + 0.01 * step * direction, qp.l, qp.u)
        solution = backend.solve()
        assert solution.status is SolveStatus.SOLVED
        iterations.append(solution.iterations)
    return iterations


def test_osqp_warm_start_reduces_iterations() -> None:
    settings = {"eps_abs": 1e-6, "eps_rel": 1e-6}
    warm = shifted_q_sequence(make_backend("osqp", **settings))
    cold = shifted_q_sequence(make_backend("osqp", warm_starting=False, **settings))
    assert sum(warm[1:]) < 0.7 * sum(cold[1:])
    assert make_backend("osqp").settings["verbose"] is False


@pytest.mark.parametrize("name", ["osqp", "daqp"])
def test_explicit_warm_start_from_previous_solution(name: str) -> None:
    qp = random_qp(15, 20, seed=3)
    _, cold = solved_by(name, qp)
    second = make_backend(name, **TIGHT[name])
    second.setup(qp.P, qp.q, qp.A, qp.l, qp.u)
    warm = second.solve(x0=cold.x, y0=cold.y)
    assert warm.status is SolveStatus.SOLVED
    assert warm.iterations < cold.iterations
    np.testing.assert_allclose(warm.x, cold.x, atol=1e-6)


def test_solutions_are_not_aliased_across_solves() -> None:
    qp = random_qp(6, 6, seed=9)
    backend, first = solved_by("osqp", qp)
    kept = first.x.copy()
    backend.update(qp.q + 1.0, qp.l, qp.u)
    second = backend.solve()
    np.testing.assert_array_equal(first.x, kept)
    assert not np.allclose(second.x, kept)


def infeasible_qp() -> QP:
    """x0 + x1 >= 2 and x0 + x1 <= 1 (general rows), x2 = 0.5 (unit row)."""
    A = sp.csc_matrix(np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    return QP(
        sp.eye(3, format="csc"),
        np.zeros(3),
        A,
        np.array([2.0, -np.inf, 0.5]),
        np.array([np.inf, 1.0, 0.5]),
    )


def unbounded_qp() -> QP:
    """min 1/2 x0^2 - x1 with -1 <= x0 <= 1: x1 grows without bound."""
    return QP(
        sp.csc_matrix(np.diag([1.0, 0.0])),
        np.array([0.0, -1.0]),
        sp.csc_matrix(np.array([[1.0, 0.0]])),
        np.array([-1.0]),
        np.array([1.0]),
    )


@pytest.mark.parametrize("name", INFEASIBILITY_CERTIFIED)
def test_infeasibility_is_certified(name: str) -> None:
    _, solution = solved_by(name, infeasible_qp())
    assert solution.status is SolveStatus.PRIMAL_INFEASIBLE
    assert solution.x is None and np.isnan(solution.objective)
    assert solution.info["certificate"]["radius"] >= solution.info["certificate"]["required"]


@pytest.mark.parametrize("name", ["osqp", "clarabel", "piqp"])
def test_unboundedness_is_certified(name: str) -> None:
    _, solution = solved_by(name, unbounded_qp())
    assert solution.status is SolveStatus.DUAL_INFEASIBLE
    assert solution.x is None


@pytest.mark.parametrize(
    ("name", "problem", "verdict"),
    [
        ("daqp", infeasible_qp, "primal_infeasible"),
        ("daqp", unbounded_qp, "dual_infeasible"),
        ("cvxpy", unbounded_qp, "dual_infeasible"),
        ("cvxpy:OSQP", unbounded_qp, "dual_infeasible"),
    ],
)
def test_a_verdict_without_certificate_is_a_numerical_error(name: str, problem, verdict) -> None:
    """DAQP passes no certificate on, CVXPY no unbounded direction: nothing can be checked."""
    _, solution = solved_by(name, problem())
    assert solution.status is SolveStatus.NUMERICAL_ERROR
    assert solution.info["reported"] == verdict and solution.x is None


@pytest.mark.parametrize("name", NOT_CERTIFYING)
@pytest.mark.parametrize("problem", [infeasible_qp, unbounded_qp])
def test_qpsolvers_reports_not_found(name: str, problem) -> None:
    _, solution = solved_by(name, problem())
    assert not solution.status.found
    assert solution.x is None


@pytest.mark.parametrize("name", CERTIFYING)
def test_recovers_after_infeasible_step(name: str) -> None:
    qp = random_qp(8, 10, seed=11)
    A = sp.vstack([qp.A, qp.A[0], qp.A[0]]).tocsc()  # two copies of row 0, free ...
    good = QP(qp.P, qp.q, A, np.r_[qp.l, -np.inf, -np.inf], np.r_[qp.u, np.inf, np.inf])
    backend, _ = solved_by(name, good)
    backend.update(good.q, np.r_[qp.l, 1.0, -np.inf], np.r_[qp.u, np.inf, 0.0])  # ... >= 1, <= 0
    infeasible = backend.solve()
    if name in INFEASIBILITY_CERTIFIED:
        assert infeasible.status is SolveStatus.PRIMAL_INFEASIBLE
    else:
        assert infeasible.status is SolveStatus.NUMERICAL_ERROR
        assert infeasible.info["reported"] == "primal_infeasible"
    backend.update(good.q, good.l, good.u)
    assert_matches(backend, good, backend.solve(), reference(good))


@pytest.mark.parametrize(
    ("vector", "index", "value", "message"),
    [
        ("q", 2, np.nan, r"vector 'q' has a non-finite entry at index 2"),
        ("q", 1, np.inf, r"vector 'q' has a non-finite entry at index 1"),
        ("l", 3, np.nan, r"vector 'l' has NaN at index 3"),
        ("u", 4, np.nan, r"vector 'u' has NaN at index 4"),
        ("u", 0, -np.inf, r"vector 'u' is -inf at index 0"),
        ("l", 5, np.inf, r"vector 'l' is inf at index 5"),
    ],
)
@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.filterwarnings("ignore:invalid value encountered in subtract")  # l = u = inf
def test_bad_vectors_raise_before_the_solver(name, vector, index, value, message) -> None:
    qp = random_qp(6, 8, seed=4)
    backend, before = solved_by(name, qp)
    vectors = {"q": qp.q.copy(), "l": qp.l.copy(), "u": qp.u.copy()}
    vectors[vector][index] = value
    if vector == "l" and value == np.inf:
        vectors["u"][index] = np.inf
    with pytest.raises(BackendError, match=message):
        backend.update(**vectors)
    after = backend.solve()  # the rejected update left the backend as it was
    np.testing.assert_allclose(after.x, before.x, atol=1e-6)


@pytest.mark.parametrize("name", BACKENDS)
def test_unchecked_update_solves_the_same_and_every_solve_times_its_solver_calls(
    name: str,
) -> None:
    qp = random_qp(6, 8, seed=5)
    backend, first = solved_by(name, qp)
    q = qp.q + 0.5
    backend.update(q, qp.l, qp.u)
    checked = backend.solve()
    backend.update(q, qp.l, qp.u, validate=False)
    unchecked = backend.solve()
    np.testing.assert_allclose(unchecked.x, checked.x, atol=1e-6)
    for solution in (first, checked, unchecked):
        assert 0.0 < solution.call_time < 10.0


@pytest.mark.parametrize("name", ["osqp", "daqp", "clarabel"])
def test_bad_matrices_raise(name: str) -> None:
    qp = random_qp(4, 5, seed=2)
    backend = make_backend(name)
    P = qp.P.toarray()
    P[1, 0] = P[0, 1] = np.nan
    with pytest.raises(BackendError, match=r"matrix 'P' has a non-finite entry nan at row 1, colu"):
        backend.setup(P, qp.q, qp.A, qp.l, qp.u)
    A = qp.A.toarray()
    A[3, 2] = np.inf
    with pytest.raises(BackendError, match=r"matrix 'A' has a non-finite entry inf at row 3, colu"):
        backend.setup(qp.P, qp.q, A, qp.l, qp.u)
    asymmetric = qp.P.toarray()
    asymmetric[0, 1] += 1.0
    with pytest.raises(BackendError, match=r"'P' must be symmetric"):
        backend.setup(asymmetric, qp.q, qp.A, qp.l, qp.u)
    l, u = qp.l.copy(), qp.u.copy()
    l[1], u[1] = 1.0, 0.0
    with pytest.raises(BackendError, match=r"lower bound above upper bound at row 1"):
        backend.setup(qp.P, qp.q, qp.A, l, u)
    with pytest.raises(BackendError, match=r"call setup\(\) before solve\(\)"):
        backend.solve()


@pytest.mark.parametrize("name", ["osqp", "clarabel", "piqp", "daqp"])
def test_unknown_settings_raise(name: str) -> None:
    qp = random_qp(3, 3, seed=1)
    with pytest.raises(BackendError, match="bogus_setting"):
        make_backend(name, bogus_setting=1).setup(qp.P, qp.q, qp.A, qp.l, qp.u)


def test_registry_names_and_forms() -> None:
    names = available_backends()
    for name in ["osqp", "clarabel", "piqp", "daqp", "cvxpy", "cvxpy:OSQP", "qpsolvers:highs"]:
        assert name in names
    assert "highs" in names and "scs" in names
    assert make_backend("daqp").form == "dense"
    assert make_backend("osqp").form == "sparse"
    assert make_backend("highs").name == "qpsolvers:highs"
    assert make_backend("cvxpy").name == "cvxpy:CLARABEL"
    for unknown in ["gurobi-ish", "cvxpy:NOPE", "qpsolvers:nope"]:
        with pytest.raises(BackendError, match=r"available: (osqp|cvxpy:|qpsolvers:)"):
            make_backend(unknown)


def test_dense_input_is_converted() -> None:
    qp = random_qp(5, 6, seed=8)
    expected = reference(qp)
    for name in ["osqp", "daqp", "piqp"]:
        backend = make_backend(name, **TIGHT[name])
        backend.setup(qp.P.toarray(), qp.q, qp.A.toarray(), qp.l, qp.u)
        assert_matches(backend, qp, backend.solve(), expected)


@pytest.mark.parametrize("name", ["osqp", "daqp", "cvxpy", "highs"])
def test_bad_warm_starts_raise(name: str) -> None:
    qp = random_qp(4, 5, seed=6)
    backend, solution = solved_by(name, qp)
    with pytest.raises(BackendError, match="warm start 'x0'"):
        backend.solve(x0=np.full(4, np.nan))
    with pytest.raises(BackendError, match="warm start 'y0'"):
        backend.solve(y0=np.zeros(3))
    assert backend.solve(x0=solution.x, y0=solution.y).status is SolveStatus.SOLVED


class _FailingOnce:
    """A ``daqp.Model`` stand-in whose first solve ends with DAQP's infeasibility flag."""

    def __init__(self, model) -> None:
        self.model, self.calls = model, 0

    def update(self, *args, **kwargs):
        return self.model.update(*args, **kwargs)

    def solve(self):
        self.calls += 1
        x, objective, _, info = self.model.solve()
        return x, objective, -1, {**info, "iterations": 7}


def test_daqp_retries_a_failed_solve_once_on_a_new_model() -> None:
    """A failed solve from the kept workspace is repeated cold on a fresh model, and says so."""
    P = sp.csc_matrix(np.diag([2.0, 1.0]))
    A = sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 0.0]]))
    backend = make_backend("daqp")
    backend.setup(P, np.array([-2.0, -1.0]), A, np.array([-np.inf, 0.0]), np.array([1.0, 5.0]))
    assert backend.solve().status == SolveStatus.SOLVED
    failing = _FailingOnce(backend._model)
    backend._model = failing
    solution = backend.solve()
    assert failing.calls == 1 and backend._model is not failing
    assert solution.status == SolveStatus.SOLVED
    assert solution.info["cold_retry"] is True and solution.iterations >= 7
    # min x1^2 + x2^2/2 - 2 x1 - x2 s.t. x1 + x2 <= 1: x = (2/3, 1/3)
    np.testing.assert_allclose(solution.x, [2.0 / 3.0, 1.0 / 3.0], atol=1e-9)
    assert "cold_retry" not in backend.solve().info


def test_daqp_warm_started_schedule_switch_ends_as_the_schedule_alone() -> None:
    """The fuzzer's DAQP case: every run of the same schedules ends solved or at the documented
    limit of a singular H (``solved_inaccurate``), as the switched-to schedule solved alone."""
    from hybrid_deepc import MPCSolver
    from hybrid_deepc.compile import compile_problem
    from tests.core import fuzz_cases
    from tests.differential.library import declare, fit_predictor

    spec = fuzz_cases.DAQP_WARM_SCHEDULE_SWITCH
    declared = declare(spec, fit_predictor(spec))
    compiled = compile_problem(declared.mpc)
    statuses = set()
    for _ in range(100):  # DAQP's failure of the kept workspace comes in a few runs of 100
        solver = MPCSolver(compiled, "daqp", form="sparse")
        solver.set(declared.values)
        for schedule in spec.schedules:
            solution = solver.solve([compiled.modes[code] for code in schedule])
            statuses.add(solution.status)
    assert statuses <= {SolveStatus.SOLVED, SolveStatus.SOLVED_INACCURATE}


def test_piqp_sets_up_afresh_an_updated_instance_that_fails() -> None:
    """The fuzzer's PIQP case: solved after a setup, ``max_iterations`` after setup + update
    with the same vectors; the backend sets the instance up again and solves it."""
    from hybrid_deepc.compile import compile_problem
    from tests.core import fuzz_cases
    from tests.differential.library import declare, fit_predictor

    spec = fuzz_cases.PIQP_UPDATED_FEASIBILITY
    declared = declare(spec, fit_predictor(spec))
    compiled, values = compile_problem(declared.mpc), declared.values
    q, l, u = compiled.vectors(compiled.pack_parameters(values), np.array(spec.schedules[0]))
    backend = make_backend("piqp")
    backend.setup(compiled.P, q, compiled.A, l, u)
    alone = backend.solve()
    assert alone.status == SolveStatus.SOLVED
    assert alone.info["fresh_retry"] is False
    backend.update(q, l, u)
    solution = backend.solve()
    assert solution.status == SolveStatus.SOLVED
    assert solution.info["fresh_retry"] is True and backend.setup_calls == 2
    assert abs(solution.objective - alone.objective) <= 1e-9
    np.testing.assert_allclose(
        compiled.A @ solution.x, np.clip(compiled.A @ solution.x, l, u), atol=1e-7
    )
