"""Long differential fuzzing runs: ``python -m tests.fuzz --seconds N`` (``make fuzz``).

The generator and judge of the differential test (:mod:`tests.differential`),
not derandomized, for as long as asked: every backend (native ones in both
forms, the CVXPY and qpsolvers ones in the sparse form) on every drawn
problem. Printed: progress lines, every failure (with hypothesis' shrunk
spec), and a final summary of problems, solves, verdicts by backend, form
and kind, the documented solver limits met, and the untyped exceptions.
Failing examples are kept in an example database (``.hypothesis/fuzz`` by
default) and replayed first by the next run.

Only critical verdicts (a wrong optimum, objective or infeasible point
reported solved, an infeasibility verdict on a problem the reference solves,
an untyped exception: :data:`tests.differential.judge.CRITICAL`)
are shrunk; the other disagreements (failure statuses on feasible draws, the
documented solver limits) are counted and listed.

Exit status: 1 when a critical verdict was found, else 0.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
import unittest
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.database import DirectoryBasedExampleDatabase

from tests.differential.judge import CRITICAL, GENERIC, NATIVE, Backend, Outcome, Verdict, run_spec
from tests.differential.spec import ProblemSpec, problem_specs

#: Examples per hypothesis run; a run ends early at its first failure (then shrinks).
EXAMPLES_PER_ROUND = 40
#: Details listed per backend, form and kind of non-critical disagreement.
EXAMPLES_SHOWN = 3


@dataclass
class Tally:
    """Counts over the whole fuzzing run (shrinking replays not counted)."""

    problems: int = 0
    skipped: int = 0
    solves: int = 0
    verdicts: Counter = field(default_factory=Counter)
    limits: Counter = field(default_factory=Counter)
    failures: list[str] = field(default_factory=list)
    harness_errors: int = 0
    #: The first details of each non-critical disagreement (backend, form, kind).
    examples: dict = field(default_factory=dict)

    def line(self, elapsed: float) -> str:
        disagreements = sum(
            count
            for (_, _, kind), count in self.verdicts.items()
            if kind not in ("agree", "infeasible")
        )
        failed = sum(count for (_, _, kind), count in self.verdicts.items() if kind in CRITICAL)
        return (
            f"[{elapsed:7.0f} s] problems {self.problems}, skipped {self.skipped}, solves "
            f"{self.solves}, disagreements {disagreements}, critical {failed}"
        )


def summary(tally: Tally, elapsed: float) -> str:
    """The final report (see the module docstring)."""
    lines = ["", "=== fuzz summary ===", tally.line(elapsed)]
    lines.append("verdicts by backend / form / kind:")
    for (backend, form, kind), count in sorted(tally.verdicts.items()):
        lines.append(f"  {backend:18s} {form:10s} {kind:22s} {count}")
    by_kind = Counter()
    for (_, _, kind), count in tally.verdicts.items():
        by_kind[kind] += count
    lines.append("verdicts by kind: " + ", ".join(f"{k} {c}" for k, c in sorted(by_kind.items())))
    lines.append(
        "disagreements (verdicts other than agree / infeasible) by backend, form and kind:"
    )
    for (backend, form, kind), count in sorted(tally.verdicts.items()):
        if kind not in ("agree", "infeasible"):
            lines.append(f"  {backend}/{form} {kind}: {count}")
            lines.extend(f"      {text}" for text in tally.examples.get((backend, form, kind), []))
    lines.append("documented solver limits (counted, not failures):")
    for (backend, form, status), count in sorted(tally.limits.items()):
        lines.append(f"  {backend}/{form} {status}: {count}")
    crashes = sum(count for (_, _, kind), count in tally.verdicts.items() if kind == "crash")
    wrong = sum(
        count
        for (_, _, kind), count in tally.verdicts.items()
        if kind in ("wrong_optimum", "wrong_objective", "solved_infeasible")
    )
    lines.append(f"untyped exceptions: {crashes}; harness errors: {tally.harness_errors}")
    lines.append(f"wrong optima reported solved: {wrong}")
    lines.append(f"failures (shrunk): {len(tally.failures)}")
    lines.extend(tally.failures)
    return "\n".join(lines)


def _write_spec(path: Path, spec: ProblemSpec, failures: list[Verdict]) -> None:
    """``spec`` as text (summary, verdicts, full-precision repr) and as a pickle next to it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with np.printoptions(precision=17, threshold=100000):
        lines = [f"--- {spec.describe()}"]
        lines += [
            f"  {v.backend}/{v.form} schedule {v.schedule} {v.kind}: {v.detail}" for v in failures
        ]
        lines.append(f"  spec: {spec!r}")
    path.with_suffix(".txt").write_text("\n".join(lines) + "\n")
    path.with_suffix(".pickle").write_bytes(pickle.dumps(spec))


def run(
    seconds: float,
    backends: tuple[Backend, ...],
    folder: str | Path,
    check: Callable[[ProblemSpec, tuple[Backend, ...]], Outcome] = run_spec,
    max_rounds: int | None = None,
) -> Tally:
    """Fuzz for ``seconds``; returns the tally.

    ``folder`` receives the example database (``database/``) and every failure
    (``failures/NNN-first.*``: the spec as first drawn, written before
    shrinking; ``failures/NNN-shrunk.*``: after) and the first
    :data:`EXAMPLES_SHOWN` specs of each other disagreement (``listed/NNN.*``,
    not shrunk). ``check`` judges one spec
    (the differential judge; replaceable for testing the harness). At most
    ``max_rounds`` hypothesis runs after the replay of the database (no limit
    by default).
    """
    folder = Path(folder)
    database = DirectoryBasedExampleDatabase(str(folder / "database"))
    tally = Tally()
    start = time.monotonic()
    deadline = start + seconds
    last_report = [start]
    state: dict = {"shrinking": False, "failed": None, "found": 0, "replaying": True}

    def body(spec: ProblemSpec) -> None:
        if time.monotonic() > deadline and not (state["shrinking"] or state["replaying"]):
            return
        outcome = check(spec, backends)
        failures = [verdict for verdict in outcome.verdicts if verdict.kind in CRITICAL]
        if not state["shrinking"]:
            tally.problems += 1
            tally.skipped += bool(outcome.skipped)
            tally.solves += outcome.solves
            for verdict in outcome.verdicts:
                tally.verdicts[(verdict.backend, verdict.form, verdict.kind)] += 1
                if verdict.kind == "limit":
                    tally.limits[(verdict.backend, verdict.form, verdict.detail)] += 1
                elif verdict.kind not in ("agree", "infeasible"):
                    shown = tally.examples.setdefault(
                        (verdict.backend, verdict.form, verdict.kind), []
                    )
                    if len(shown) < EXAMPLES_SHOWN:
                        listed = folder / "listed" / f"{sum(map(len, tally.examples.values())):03d}"
                        _write_spec(listed, spec, [verdict])
                        shown.append(f"{verdict.detail} ({spec.describe()}; {listed}.pickle)")
            now = time.monotonic()
            if now - last_report[0] > 60:
                last_report[0] = now
                print(tally.line(now - start), flush=True)
        if failures:
            if not state["shrinking"]:
                state["found"] += 1
                first = folder / "failures" / f"{state['found']:03d}-first"
                _write_spec(first, spec, failures)
                print(f"failure found ({first}.txt), shrinking: {spec.describe()}", flush=True)
                for verdict in failures:
                    print(f"  {verdict.backend}/{verdict.form} {verdict.kind}: {verdict.detail}")
            state["shrinking"] = True
            state["failed"] = (spec, failures)
            raise AssertionError("differential failure")

    def round_(phases: list[Phase]) -> None:
        # hypothesis writes a database only without a fixed seed (seed() switches
        # it off); the rounds leave out the reuse phase, which would replay the
        # stored failures in every round: the first call below replays them once
        state["shrinking"], state["failed"] = False, None
        test = settings(
            max_examples=EXAMPLES_PER_ROUND,
            deadline=None,
            derandomize=False,
            database=database,
            phases=phases,
            suppress_health_check=list(HealthCheck),
            report_multiple_bugs=False,
            print_blob=False,
        )(given(problem_specs())(body))
        try:
            test()
        except AssertionError:
            spec, failures = state["failed"] or (None, [])
            if spec is None:
                tally.harness_errors += 1
                return
            shrunk = folder / "failures" / f"{state['found']:03d}-shrunk"
            _write_spec(shrunk, spec, failures)
            text = shrunk.with_suffix(".txt").read_text().rstrip()
            tally.failures.append(text)
            print(text, flush=True)
        except unittest.SkipTest:  # the database holds nothing to replay
            return
        except Exception as error:  # the harness itself (reference model, generator)
            tally.harness_errors += 1
            print(f"harness error: {type(error).__name__}: {error}", flush=True)

    round_([Phase.explicit, Phase.reuse, Phase.shrink])  # replay stored failures
    state["replaying"] = False
    rounds = 0
    while time.monotonic() < deadline and (max_rounds is None or rounds < max_rounds):
        round_([Phase.generate, Phase.target, Phase.shrink])
        rounds += 1
    print(f"{rounds} hypothesis runs of up to {EXAMPLES_PER_ROUND} examples", flush=True)
    return tally


def replay(path: str | Path, backends: tuple[Backend, ...]) -> Outcome:
    """Judge a saved spec (``failures/`` or ``listed/`` pickle) again and print the verdicts."""
    spec = pickle.loads(Path(path).read_bytes())
    outcome = run_spec(spec, backends)
    print(spec.describe())
    for v in outcome.verdicts:
        print(f"  {v.backend}/{v.form} schedule {v.schedule} {v.kind}: {v.detail}")
    return outcome


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m tests.fuzz", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--seconds", type=float, default=600.0, help="how long to fuzz")
    parser.add_argument(
        "--backends",
        choices=("all", "native", "generic"),
        default="all",
        help="native: OSQP, Clarabel, PIQP, DAQP in both forms; generic: CVXPY and qpsolvers",
    )
    parser.add_argument(
        "--folder",
        default=".hypothesis/fuzz",
        help="where the example database and the failing specs go (default git-ignored)",
    )
    parser.add_argument("--replay", help="judge a saved failures/ or listed/ spec again and exit")
    args = parser.parse_args(argv)
    backends = {"all": NATIVE + GENERIC, "native": NATIVE, "generic": GENERIC}[args.backends]
    if args.replay:
        return 1 if replay(args.replay, backends).failures else 0
    start = time.monotonic()
    print(
        f"fuzzing {args.seconds:.0f} s on {', '.join(b.name for b in backends)}",
        flush=True,
    )
    tally = run(args.seconds, backends, args.folder)
    print(summary(tally, time.monotonic() - start), flush=True)
    failed = any(kind in CRITICAL for (_, _, kind) in tally.verdicts) or tally.failures
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
