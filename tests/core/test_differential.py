"""Differential tests: random hybrid problems, every backend and form, an independent CVXPY model.

The generator (:mod:`tests.differential`) draws the problem's structure and
numbers; each draw is declared through the public API, solved under 1-3 mode
schedules on one :class:`~hybrid_deepc.MPCSolver` per backend and form, and
every answer is judged by plugging it into a CVXPY model written from the
same draw (:mod:`tests.differential.judge` lists the verdicts and the
tolerances). Infeasible draws must end in a failure status. The examples are
derandomized (``tests/conftest.py``); ``python -m tests.fuzz`` runs the same
generator for as long as asked, with an example database.
"""

from __future__ import annotations

from hypothesis import assume, given, settings

from tests.budget import examples
from tests.differential.judge import GENERIC, NATIVE, Outcome, run_spec
from tests.differential.spec import ProblemSpec, problem_specs


def _report(outcome: Outcome) -> str:
    lines = [outcome.spec.describe()]
    lines += [
        f"{v.backend}/{v.form} schedule {v.schedule}: {v.kind}: {v.detail}"
        for v in outcome.failures
    ]
    return "\n".join(lines)


@settings(max_examples=examples(60))
@given(problem_specs(max_schedules=2))
def test_native_backends_in_both_forms_agree_with_the_reference(spec: ProblemSpec) -> None:
    outcome = run_spec(spec, NATIVE)
    assume(not outcome.skipped)
    assert not outcome.failures, _report(outcome)


@settings(max_examples=examples(20))
@given(problem_specs(horizon=(2, 8), max_schedules=2))
def test_cvxpy_and_qpsolvers_backends_agree_or_say_inaccurate(spec: ProblemSpec) -> None:
    outcome = run_spec(spec, GENERIC)
    assume(not outcome.skipped)
    assert not outcome.failures, _report(outcome)
