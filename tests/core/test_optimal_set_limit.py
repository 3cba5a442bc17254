"""The rule by which the judge calls an interior-point failure the unbounded-optimal-set limit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from tests.core import fuzz_cases
from tests.differential.judge import GENERIC, NATIVE, run_spec
from tests.differential.limits import optimal_set_ray

INF = np.inf


def qp(P, q, A, l, u):
    """The arguments of :func:`optimal_set_ray` from dense lists."""
    return (
        sp.csc_matrix(np.array(P, dtype=float)),
        np.array(q, dtype=float),
        sp.csc_matrix(np.array(A, dtype=float).reshape(len(l), -1)),
        np.array(l, dtype=float),
        np.array(u, dtype=float),
    )


BOUNDED = {
    # strictly convex: a single optimum
    "positive definite": qp([[2, 0], [0, 2]], [0, 0], [[1, 1]], [1], [1]),
    # x2 costless but boxed
    "costless, boxed": qp([[2, 0], [0, 0]], [0, 0], [[0, 1]], [0], [1]),
    # x2 costless direction leaves the half-space x2 >= 0 ... and q prices it
    "ray priced by q": qp([[2, 0], [0, 0]], [0, 1], [[0, 1]], [0], [INF]),
    "ray priced by q, upper side": qp([[2, 0], [0, 0]], [0, -1], [[0, 1]], [-INF], [5]),
    # x1 - x2 = 0 couples the costless x2 to the priced x1
    "coupled to a cost": qp([[2, 0], [0, 0]], [0, 0], [[1, -1]], [0], [0]),
}
UNBOUNDED = {
    # every cost zero, x2 free: a pure feasibility problem with a free signal
    "free costless variable": qp([[0, 0], [0, 0]], [0, 0], [[1, 0]], [-1], [1]),
    # x2 >= 0 costless: the ray (0, 1)
    "costless half-line": qp([[2, 0], [0, 0]], [0, 0], [[0, 1]], [0], [INF]),
    # x1 + x2 = 1, both costless beyond x1 - x2 (unpriced): the line (1, -1)
    "costless line in an equality": qp([[0, 0], [0, 0]], [0, 0], [[1, 1]], [1], [1]),
}


@pytest.mark.parametrize("name", sorted(BOUNDED))
def test_no_ray_in_a_bounded_optimal_set(name: str) -> None:
    assert optimal_set_ray(*BOUNDED[name]) is None


@pytest.mark.parametrize("name", sorted(UNBOUNDED))
def test_the_ray_of_an_unbounded_optimal_set(name: str) -> None:
    P, q, A, l, u = UNBOUNDED[name]
    d = optimal_set_ray(P, q, A, l, u)
    assert d is not None and np.abs(d).max() >= 1e-6
    # x* + t d stays optimal: no curvature, no cost, feasible for every t >= 0
    np.testing.assert_allclose(P @ d, 0.0, atol=1e-12)
    assert abs(q @ d) <= 1e-12
    Ad = A @ d
    assert np.all(Ad[np.isfinite(u)] <= 1e-12) and np.all(Ad[np.isfinite(l)] >= -1e-12)


def test_the_judge_calls_an_interior_point_failure_on_such_a_draw_the_limit() -> None:
    """Clarabel and CVXPY fail on the fuzzer's draw with a ray: the limit, by the rule."""
    spec = fuzz_cases.UNBOUNDED_OPTIMAL_SET
    clarabel = next(b for b in NATIVE if b.name == "clarabel")
    cvxpy = next(b for b in GENERIC if b.name == "cvxpy")
    outcome = run_spec(spec, (clarabel, cvxpy))
    failed = [v for v in outcome.verdicts if v.kind != "agree"]
    assert failed, "the interior-point solvers now solve this draw: pick another"
    for verdict in failed:
        assert verdict.kind == "limit", verdict
        assert verdict.detail.endswith(": unbounded optimal set")
    # the same failures from a backend not declared interior-point stay unexpected
    plain = dataclasses.replace(clarabel, interior_point=False, relaxed=None)
    kinds = {v.kind for v in run_spec(spec, (plain,)).verdicts if v.kind != "agree"}
    assert kinds == {"unexpected_status"}
