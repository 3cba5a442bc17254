"""A backend says ``solved`` only for a point the library can vouch for.

Regression tests of the residual check (:mod:`hybrid_deepc.backends.residuals`)
and of the certificates the backends pass on. Each fails on the code before
its fix: a residual check whose objective bound priced the stationarity
residual by ``||x||_1`` (unsound when ``P`` is singular) and whose primal
tolerance was relative to the largest value of any row, Clarabel's ``solved``
taken as it came on singular costs, OSQP's dual infeasibility verdict
reported as a certificate, every other infeasibility verdict (OSQP's and
PIQP's primal, PIQP's dual) reported unchecked, and OSQP's points unchecked
whenever a caller set its tolerances.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hybrid_deepc.backends import SolveStatus, make_backend
from hybrid_deepc.backends.certificates import certifies_infeasibility, certifies_unboundedness
from hybrid_deepc.backends.residuals import Curvature, Tier, residuals
from tests.core import fuzz_cases
from tests.differential.judge import CRITICAL, GENERIC, NATIVE, run_spec

#: Settings of the reference solves (Clarabel far below the backends' tolerances).
TIGHT = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}


def _predictor_qp(seed: int) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray]:
    """A predictor output ``w = G u`` tracked, the inputs ``u`` free and costless.

    ``G`` (2 x 4) has singular values 1 and 2e-5, as a data transition matrix
    fitted on barely exciting data: ``P = 2 G'G`` has two null directions and
    one eigenvalue of 8e-10; two rows ``a_i u <= 1``. The optimum has
    ``|u|`` of 1e3 to 1e4 (returns ``P, q, A, u_bound``; no lower bounds).
    """
    rng = np.random.default_rng(seed)
    U, _, Vt = np.linalg.svd(rng.standard_normal((4, 4)))
    G = (U[:2, :2] * [2e-5, 1.0]) @ Vt[:2]
    target = rng.standard_normal(2)
    P = 2.0 * G.T @ G
    P = 0.5 * (P + P.T)
    return sp.csc_matrix(P), -2.0 * G.T @ target, sp.csc_matrix(rng.standard_normal((2, 4))), 1.0


def _optimum(P, q, A, l, u) -> tuple[float, np.ndarray]:
    reference = make_backend("clarabel", verify_residuals=False, **TIGHT)
    reference.setup(P, q, A, l, u)
    solution = reference.solve()
    assert solution.status is SolveStatus.SOLVED
    return solution.objective, solution.x


@pytest.mark.parametrize("seed", [49, 144, 211, 268, 368])
def test_daqp_on_a_singular_cost_does_not_call_a_point_short_of_the_optimum_solved(
    seed: int,
) -> None:
    """Was: DAQP stopped at |u| ~ 1 for an optimum at |u| ~ 1e3-1e4 and passed the check."""
    P, q, A, bound = _predictor_qp(seed)
    l, u = np.full(2, -np.inf), np.full(2, bound)
    optimum, x_star = _optimum(P, q, A, l, u)
    assert np.abs(x_star).max() > 1e3
    unchecked = make_backend("daqp", verify_residuals=False)
    unchecked.setup(P, q, A, l, u)
    raw = unchecked.solve()
    assert raw.status is SolveStatus.SOLVED and np.abs(raw.x).max() < 2.0  # the case is real
    assert raw.objective - optimum > 1e-5 * max(1.0, abs(optimum))
    checked = make_backend("daqp")
    checked.setup(P, q, A, l, u)
    solution = checked.solve()
    assert solution.status is SolveStatus.SOLVED_INACCURATE and solution.x is None
    assert residuals(P, q, A, l, u, x_star).within(Tier())  # the optimum passes


def test_the_objective_bound_holds_with_no_distance_to_the_optimum() -> None:
    """``f(x) - f* <= 1/2 r' P^+ r + gap`` on a positive definite cost, any distance."""
    rng = np.random.default_rng(3)
    M = rng.standard_normal((6, 6))
    P = sp.csc_matrix(M @ M.T + 0.1 * np.eye(6))
    q = rng.standard_normal(6) * 10
    A = sp.csc_matrix(rng.standard_normal((3, 6)))
    l, u = np.full(3, -np.inf), np.ones(3)
    optimum, x_star = _optimum(P, q, A, l, u)
    for scale in (1e-3, 1e-1, 1.0, 10.0):
        x = x_star + scale * rng.standard_normal(6)
        x -= np.linalg.lstsq(A.toarray(), np.maximum(A @ x - u, 0.0), rcond=None)[0]
        if (A @ x > u + 1e-12).any():
            continue
        found = residuals(P, q, A, l, u, x)
        value = 0.5 * x @ (P @ x) + q @ x
        assert value - optimum <= found.objective * max(1.0, abs(value)) * (1 + 1e-9) + 1e-12


def test_a_unit_row_broken_beside_a_large_row_is_outside_the_tier() -> None:
    """Was: the primal tolerance was relative to the largest value of any row (1e4 here)."""
    P = sp.identity(2, format="csc")
    q = np.array([-1e4, 0.0])
    A = sp.csc_matrix(np.array([[1.0, 0.0], [0.0, 1.0]]))
    l = u = np.array([1e4, 1.0])
    x = np.array([1e4, 1.0 + 5e-5])  # the unit row broken by 5e-5
    found = residuals(P, q, A, l, u, x)
    assert found.primal == pytest.approx(5e-5 / (2.0 + 5e-5))  # relative to 1 + its own data
    assert not found.within(Tier())
    assert residuals(P, q, A, l, u, np.array([1e4, 1.0])).within(Tier())


def test_a_broken_equality_is_priced_by_its_multiplier_in_the_objective_bound() -> None:
    """A point below the optimum through a broken equality: the gap counts it."""
    P = sp.csc_matrix(np.diag([1.0, 0.0]))
    q = np.array([0.0, -1e3])
    A = sp.csc_matrix(np.array([[1.0, 1.0]]))
    l = u = np.array([0.0])
    optimum, x_star = _optimum(P, q, A, l, u)
    x = x_star + np.array([0.0, 1e-5])  # objective below the optimum by 1e-2
    assert 0.5 * x @ (P @ x) + q @ x < optimum
    found = residuals(P, q, A, l, u, x)
    assert found.gap * max(1.0, abs(x @ (P @ x)), abs(q @ x)) == pytest.approx(1e-2, rel=1e-3)


def test_multipliers_with_a_nan_or_inf_certify_nothing_even_on_a_free_row() -> None:
    """The exact multipliers certify the optimum; with a NaN or inf anywhere, nothing."""
    P = sp.identity(2, format="csc")
    q = np.array([-2.0, 0.0])
    A = sp.csc_matrix(np.array([[1.0, 0.0], [0.0, 1.0]]))
    l, u = np.array([-np.inf, -np.inf]), np.array([1.0, np.inf])  # row 1 free
    x, y = np.array([1.0, 0.0]), np.array([1.0, 0.0])  # P x + q + A' y = 0
    assert residuals(P, q, A, l, u, x, y=y).within(Tier())
    for bad in (np.nan, np.inf):
        found = residuals(P, q, A, l, u, x, y=np.array([1.0, bad]))
        assert not found.within(Tier())


def test_a_diagonal_cost_is_checked_along_its_own_coordinates() -> None:
    """``Curvature.along``: ``Q' v`` for a coupled ``P``, ``v`` itself for a diagonal one."""
    diagonal = Curvature.of(sp.csc_matrix(np.diag([2.0, 0.0, 3.0])))
    coupled = Curvature.of(sp.csc_matrix(np.array([[2.0, 1.0], [1.0, 2.0]])))
    v = np.array([1.0, -2.0, 0.5])
    assert diagonal.transposed is None
    np.testing.assert_array_equal(diagonal.along(v), diagonal.basis.T @ v)
    w = np.array([1.0, 3.0])
    np.testing.assert_allclose(coupled.along(w), coupled.basis.T @ w, rtol=0, atol=0)
    np.testing.assert_allclose(np.abs(coupled.along(w)), [np.sqrt(2.0), 2 * np.sqrt(2.0)])


@pytest.mark.parametrize(
    "case",
    [
        "CLARABEL_CONDENSED_42_PERCENT",
        "NULL_SPACE_RESIDUAL_PRICED",
        "DAQP_CONDENSED_OBJECTIVE_OFFSET",
    ],
    ids=str,
)
def test_problems_the_fuzzer_found_get_no_wrong_optimum_reported_solved(case: str) -> None:
    """Was: Clarabel condensed solved at 22.52 for 15.79 (a certifying backend, unchecked);
    DAQP, cvxpy:OSQP and qpsolvers:osqp solved at 84.367 for 84.273 (null-space residual
    within the tier, the optimum far along it); DAQP condensed solved at 0.756410295 for
    0.756408691 (the objective bound relative to the condensed QP's value, -4.86, not to
    the reported one)."""
    spec = getattr(fuzz_cases, case)
    outcome = run_spec(spec, NATIVE + GENERIC)
    assert outcome.references[1].feasible
    critical = [v for v in outcome.verdicts if v.kind in CRITICAL]
    assert not critical, [(v.backend, v.form, v.schedule, v.kind, v.detail) for v in critical]
    agreeing = {(v.backend, v.form) for v in outcome.verdicts if v.kind == "agree"}
    assert ("clarabel", "sparse") in agreeing  # the check does not reject everything


def test_osqp_dual_infeasible_on_a_bounded_problem_is_not_reported_as_a_certificate() -> None:
    """Was: ``dual_infeasible``. The row bounds ``x1`` at 1e5 through a coefficient of 1e-5,
    below OSQP's ``eps_dual_inf``: its certificate's ``Ad`` is 1e-5, not 0."""
    P = sp.csc_matrix(np.diag([1.0, 0.0]))
    q = np.array([0.0, -1.0])
    A = sp.csc_matrix(np.array([[0.0, 1e-5]]))
    l, u = np.array([-np.inf]), np.array([1.0])
    _optimum(P, q, A, l, u)  # bounded: Clarabel finds x1 = 1e5
    backend = make_backend("osqp")
    backend.setup(P, q, A, l, u)
    solution = backend.solve()
    assert solution.status is SolveStatus.NUMERICAL_ERROR
    assert solution.info["reported"] == "dual_infeasible"
    assert solution.info["certificate"]["recession"] == pytest.approx(1e-5)


def test_osqp_still_certifies_a_truly_unbounded_problem() -> None:
    P = sp.csc_matrix(np.diag([1.0, 0.0]))
    backend = make_backend("osqp")
    backend.setup(P, np.array([0.0, -1.0]), sp.csc_matrix(np.array([[1.0, 0.0]])), [-1.0], [1.0])
    assert backend.solve().status is SolveStatus.DUAL_INFEASIBLE


def _far_feasible(
    gain: float,
) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
    """``min 1/2 x1^2  s.t.  x1 >= 1, x1 - gain x2 <= 0``: feasible exactly for ``x2 >= 1/gain``."""
    P = sp.csc_matrix(np.diag([1.0, 0.0]))
    A = sp.csc_matrix(np.array([[1.0, 0.0], [1.0, -gain]]))
    return P, np.zeros(2), A, np.array([1.0, -np.inf]), np.array([np.inf, 0.0])


@pytest.mark.parametrize("name", ["osqp", "piqp", "clarabel", "cvxpy", "cvxpy:OSQP"])
def test_a_feasible_problem_whose_points_are_all_large_is_never_reported_infeasible(
    name: str,
) -> None:
    """Was: OSQP and PIQP ``primal_infeasible`` (their own tests, on their scaled data, accept
    ``y = (-1, 1)``: ``A'y = (0, -1e-6)``, support -1; it only proves ``|x| >= 1e6``)."""
    P, q, A, l, u = _far_feasible(1e-6)
    _optimum(P, q, A, l, u)  # feasible: Clarabel solves it
    backend = make_backend(name)
    backend.setup(P, q, A, l, u)
    solution = backend.solve()
    assert solution.status is not SolveStatus.PRIMAL_INFEASIBLE
    if solution.status is SolveStatus.NUMERICAL_ERROR:
        assert solution.info["reported"] == "primal_infeasible"
        assert solution.info["certificate"]["radius"] < solution.info["certificate"]["required"]


def test_a_farkas_vector_proves_only_what_its_radius_says() -> None:
    y = np.array([-1.0, 1.0])
    _, _, A, l, u = _far_feasible(1e-6)
    proved, found = certifies_infeasibility(y, A, l, u)
    assert not proved and found["radius"] == pytest.approx(1e6)  # feasible at x2 = 1e6
    _, _, A, l, u = _far_feasible(0.0)  # x1 >= 1 and x1 <= 0: infeasible
    proved, found = certifies_infeasibility(y, A, l, u)
    assert proved and found["radius"] == np.inf and found["support"] == -1.0
    # an entry pricing a bound the row does not have is dropped, not trusted
    proved, _ = certifies_infeasibility(np.array([1.0, 1.0]), A, l, u)
    assert not proved


def test_piqp_dual_infeasible_on_a_bounded_problem_is_not_reported_as_a_certificate() -> None:
    """Was: ``dual_infeasible`` on ``min 1e-8/2 x1^2 - x1 - x2, x2 <= 1e6`` (optimum at
    ``x1 = 1e8``); no direction with ``Pd = 0`` and ``q'd < 0`` stays in the bounds."""
    P = sp.csc_matrix(np.diag([1e-8, 0.0]))
    q, A = np.array([-1.0, -1.0]), sp.csc_matrix(np.array([[0.0, 1.0]]))
    l, u = np.array([-np.inf]), np.array([1e6])
    optimum, _ = _optimum(P, q, A, l, u)
    assert optimum == pytest.approx(-5.1e7)
    backend = make_backend("piqp")
    backend.setup(P, q, A, l, u)
    solution = backend.solve()
    assert solution.status is not SolveStatus.DUAL_INFEASIBLE
    if solution.status is SolveStatus.NUMERICAL_ERROR:
        assert solution.info["reported"] == "dual_infeasible"


def test_osqp_at_tolerances_the_caller_set_is_residual_checked() -> None:
    """Was: at eps 1e-9 (the differential settings) OSQP's polished point, 4.2e-4 above the
    optimum of 0 with a dual residual of 0.02, was reported solved: a caller's ``eps``
    switched the residual check off."""
    outcome = run_spec(fuzz_cases.OSQP_POLISHED_AT_TIGHT_EPS, NATIVE)
    assert outcome.references[0].feasible
    critical = [v for v in outcome.verdicts if v.kind in CRITICAL]
    assert not critical, [(v.backend, v.form, v.schedule, v.kind, v.detail) for v in critical]
    agreeing = {(v.backend, v.form) for v in outcome.verdicts if v.kind == "agree"}
    assert ("osqp", "condensed") in agreeing or ("piqp", "sparse") in agreeing


@pytest.mark.parametrize(("curvature", "unbounded"), [(1e-14, False), (1e-18, True), (0.0, True)])
def test_a_direction_is_no_unboundedness_proof_unless_the_objective_falls_far_along_it(
    curvature: float, unbounded: bool
) -> None:
    """``min 1/2 (x1^2 + e x2^2) - 1e-6 x2``: bounded for ``e > 0``, its optimum at
    ``x2 = 1e-6 / e``; ``d = (0, 1)`` has ``||Pd||`` below 1e-9 and ``q'd < 0`` for any
    small ``e``. It proves unboundedness only when the reach ``-q'd / d'Pd`` is beyond the
    radius (1e9): ``e = 1e-14`` (optimum at 1e8) is no proof (was: accepted)."""
    P = sp.csc_matrix(np.diag([1.0, curvature]))
    q, A = np.array([0.0, -1e-6]), sp.csc_matrix((0, 2))
    proved, found = certifies_unboundedness(np.array([0.0, 1.0]), P, q, A, np.zeros(0), np.zeros(0))
    assert proved is unbounded
    assert found["curvature"] <= 1e-9 and found["descent"] < 0
    assert found["reach"] == pytest.approx(1e-6 / curvature if curvature else np.inf)
