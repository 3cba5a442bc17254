"""Differential tests: random hybrid problems, every backend and form, an independent CVXPY model.

The generator (:mod:`tests.differential`) draws the problem's structure and
numbers; each draw is declared through the public API, solved under 1-2 mode
schedules on one :class:`~hybrid_deepc.MPCSolver`, and every answer is judged
by plugging it into a CVXPY model written from the same draw
(:mod:`tests.differential.judge` lists the verdicts and the tolerances).
Infeasible draws must end in a failure status.

Each example draws one backend and form too (the native backends in both
forms, the CVXPY and qpsolvers ones in the sparse form): the reference and
the compile are then paid once per solve judged instead of once per 16, so
a few hundred examples cover every backend and form in CI time. The
examples are derandomized (``tests/conftest.py``); ``python -m tests.fuzz``
runs every backend and form on every draw for as long as asked, with an
example database.
"""

from __future__ import annotations

from dataclasses import replace

from hypothesis import assume, given, settings
from hypothesis import strategies as st

from tests.budget import examples
from tests.differential.judge import GENERIC, NATIVE, Backend, Outcome, run_spec
from tests.differential.spec import ProblemSpec, problem_specs

#: Every (backend, form) pair, as single-form backends.
PAIRS = tuple(replace(backend, forms=(form,)) for backend in NATIVE for form in backend.forms)
GENERIC_PAIRS = tuple(GENERIC)


def _report(outcome: Outcome) -> str:
    lines = [outcome.spec.describe()]
    lines += [
        f"{v.backend}/{v.form} schedule {v.schedule}: {v.kind}: {v.detail}"
        for v in outcome.failures
    ]
    return "\n".join(lines)


@settings(max_examples=examples(240))
@given(problem_specs(horizon=(2, 10), max_schedules=2), st.sampled_from(PAIRS))
def test_native_backends_in_both_forms_agree_with_the_reference(
    spec: ProblemSpec, backend: Backend
) -> None:
    outcome = run_spec(spec, (backend,))
    assume(not outcome.skipped)
    assert not outcome.failures, _report(outcome)


@settings(max_examples=examples(60))
@given(problem_specs(horizon=(2, 8), max_schedules=2), st.sampled_from(GENERIC_PAIRS))
def test_cvxpy_and_qpsolvers_backends_agree_or_say_inaccurate(
    spec: ProblemSpec, backend: Backend
) -> None:
    outcome = run_spec(spec, (backend,))
    assume(not outcome.skipped)
    assert not outcome.failures, _report(outcome)
