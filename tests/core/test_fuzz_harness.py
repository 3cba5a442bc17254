"""The fuzzing harness (``python -m tests.fuzz``) keeps what it finds.

A stand-in judge calls every drawn problem with a horizon of 3 or more a wrong
optimum; no solver runs. Was: the spec of a failure was overwritten by each
shrinking step (the one first found was lost), and the example database was
never written (hypothesis switches it off under a fixed ``seed``).
"""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from tests import fuzz
from tests.core import fuzz_cases
from tests.differential import reference as ref
from tests.differential.judge import NATIVE, Backend, Outcome, Verdict, judge, run_spec
from tests.differential.library import LibraryResult
from tests.differential.spec import ProblemSpec

#: The stand-in judge's failure: horizons from this one on.
FAILING_HORIZON = 3


def _judge(spec: ProblemSpec, backends: tuple[Backend, ...]) -> Outcome:
    verdicts = [Verdict("stand-in", "sparse", 0, "agree")]
    if spec.horizon >= FAILING_HORIZON:
        verdicts.append(Verdict("stand-in", "sparse", 0, "wrong_optimum", "stand-in"))
    return Outcome(spec, verdicts=verdicts)


def _load(path: Path) -> ProblemSpec:
    return pickle.loads(path.read_bytes())


def test_the_first_failing_spec_is_saved_before_shrinking_and_the_shrunk_one_after(
    tmp_path: Path,
) -> None:
    tally = fuzz.run(3600, (), tmp_path, check=_judge, max_rounds=1)
    failures = tmp_path / "failures"
    first, shrunk = _load(failures / "001-first.pickle"), _load(failures / "001-shrunk.pickle")
    assert first.horizon >= FAILING_HORIZON
    assert shrunk.horizon == FAILING_HORIZON and shrunk.nx == 1 and len(shrunk.modes) == 2
    assert "wrong_optimum" in (failures / "001-first.txt").read_text()
    assert len(tally.failures) >= 1 and tally.verdicts[("stand-in", "sparse", "wrong_optimum")]


def test_failures_go_to_the_example_database_and_the_next_run_replays_them(
    tmp_path: Path,
) -> None:
    fuzz.run(3600, (), tmp_path, check=_judge, max_rounds=1)
    assert any(path.is_file() for path in (tmp_path / "database").rglob("*"))
    replayed = fuzz.run(0.0, (), tmp_path, check=_judge)  # no time for new examples
    assert replayed.failures
    assert _load(tmp_path / "failures" / "001-shrunk.pickle").horizon == FAILING_HORIZON


def test_a_reference_point_that_breaks_the_dynamics_is_no_reference() -> None:
    """Was: Clarabel's "optimal" 3.837 at states of 2.6e9 (dynamics broken by 3e-7, within its
    relative tolerance) was the reference of schedule 1, and every backend's 5.2645 (the
    optimum: schedule 1 only adds floors to schedule 0, whose optimum is 5.2645) a wrong optimum."""
    spec = fuzz_cases.REFERENCE_AT_2E9
    references = [ref.build(spec, None, schedule) for schedule in spec.schedules]
    assert references[0].feasible and references[0].objective == pytest.approx(5.2644986, rel=1e-7)
    clarabel = references[1].tried[0]
    assert clarabel[:2] == ("CLARABEL", "optimal") and clarabel[3] > ref.REFERENCE_VIOLATION
    assert not references[1].feasible and not references[1].infeasible
    outcome = run_spec(spec, NATIVE)
    assert outcome.skipped and not outcome.verdicts


def test_an_uncertified_infeasibility_verdict_is_a_documented_limit_and_nothing_else_is() -> None:
    """PIQP said ``primal_infeasible`` on a feasible condensed DeePC draw whose optimum is 8.3e7;
    its Farkas vector failed the library's check, so the status is ``numerical_error`` with the
    solver's verdict in ``info["reported"]`` (docs/backends.rst): the judge counts that as a
    limit. Was: ``unexpected_status``. A ``numerical_error`` without that verdict still is one."""
    piqp = next(backend for backend in NATIVE if backend.name == "piqp")
    feasible = ref.Reference(None, {}, "optimal", 8.25e7)  # type: ignore[arg-type]
    uncertified = LibraryResult("numerical_error", float("nan"), None, "primal_infeasible")
    assert judge(piqp, uncertified, feasible) == (
        "limit",
        "numerical_error: uncertified primal_infeasible",
    )
    assert judge(piqp, LibraryResult("numerical_error", float("nan"), None), feasible)[0] == (
        "unexpected_status"
    )
