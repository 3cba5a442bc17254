"""ShiftedPlanFallback: the shifted plan after a failed solve, then the safe input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hybrid_deepc.compile.sparse import ParameterError
from hybrid_deepc.control import ShiftedPlanFallback

pytestmark = pytest.mark.core  # needs only the core install

finite = st.floats(-1e3, 1e3, allow_nan=False)


@st.composite
def plans(draw: st.DrawFn) -> tuple[int, np.ndarray, np.ndarray]:
    horizon = draw(st.integers(1, 8))
    inputs = draw(st.integers(1, 3))
    plan = draw(arrays(float, (horizon, inputs), elements=finite))
    safe = draw(arrays(float, (inputs,), elements=finite))
    return horizon, plan, safe


@given(plans(), st.integers(1, 12))
def test_failures_walk_the_accepted_plan_then_apply_the_safe_input(
    case: tuple[int, np.ndarray, np.ndarray], failures: int
) -> None:
    horizon, plan, safe = case
    fallback = ShiftedPlanFallback(horizon, safe)
    fallback.accept(plan)
    applied = [fallback.fail("max_iterations") for _ in range(failures)]
    expected = [plan[k] if k < horizon else safe for k in range(1, failures + 1)]
    np.testing.assert_array_equal(np.array(applied), np.array(expected))
    assert fallback.fallbacks == failures
    assert fallback.failures == {"max_iterations": failures}


@given(plans())
def test_a_new_plan_restarts_the_shift_and_counts_go_on(
    case: tuple[int, np.ndarray, np.ndarray],
) -> None:
    horizon, plan, safe = case
    fallback = ShiftedPlanFallback(horizon, safe)
    np.testing.assert_array_equal(fallback.fail("infeasible"), safe)  # no plan yet
    fallback.accept(plan)
    np.testing.assert_array_equal(fallback.plan, plan)
    first = fallback.fail("max_iterations")
    np.testing.assert_array_equal(first, plan[1] if horizon > 1 else safe)
    assert fallback.failures == {"infeasible": 1, "max_iterations": 1}
    fallback.reset()
    assert (fallback.fallbacks, fallback.failures) == (0, {})


def test_bad_arguments_name_what_is_wrong() -> None:
    with pytest.raises(ParameterError, match="horizon must be a positive integer"):
        ShiftedPlanFallback(0, [0.0])
    with pytest.raises(ParameterError, match="safe_input must be a finite vector"):
        ShiftedPlanFallback(3, [np.nan])
    fallback = ShiftedPlanFallback(3, [0.0])
    with pytest.raises(ParameterError, match=r"plan must have shape \(3, 1\), got \(2, 1\)"):
        fallback.accept(np.zeros((2, 1)))
