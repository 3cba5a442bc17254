"""Every backend and form on one drawn problem, each answer judged against the reference.

Verdicts (those in :data:`FAILURES` make a test or a fuzz run fail; ``agree``,
``infeasible``, ``borderline`` and ``limit`` do not):

``agree``
    Solved; the point satisfies the reference's constraints and its objective
    (evaluated by the reference) is the reference's optimum, both within the
    backend's tolerance; the objective the library reports is that value.
``wrong_optimum``
    Solved, the reference is feasible, but the point is infeasible or not optimal.
``wrong_objective``
    Solved and optimal, but the library's reported objective is not the
    objective of its own point.
``solved_infeasible``
    Solved, the reference certifies infeasibility and the point violates it.
``borderline``
    Solved, the reference says infeasible, yet the point satisfies every
    constraint to tolerance (an almost infeasible draw): counted, not a failure.
``better_than_reference``
    Solved, feasible, and better than the reference's optimum by more than
    its violation can explain: the reference stopped early (counted, not a
    failure of the library).
``limit``
    Not solved with a status :class:`Backend` lists as the solver's
    documented limit (e.g. OSQP's ``max_iterations`` at ``eps = 1e-9``), or
    one that the same backend at its documented relaxed settings
    (:attr:`Backend.relaxed`: tolerances 10-100 times looser, more iterations)
    turns into an answer that agrees: the tight tolerances were out of the
    solver's reach on that draw (docs/backends.rst). The relaxed answer is
    judged like any other; its verdict, if not ``agree``, is the one counted.
    Also: a failure status of an interior-point backend
    (:attr:`Backend.interior_point`) on a draw whose optimal set is
    unbounded (:func:`tests.differential.limits.optimal_set_ray` finds a
    ray of it in the schedule's compiled QP): the central path has no limit
    (docs/backends.rst), detail ``"<status>: unbounded optimal set"``. And:
    ``numerical_error`` where the solver said infeasible and the library's
    check of its certificate failed (docs/backends.rst: solvers' own tests
    fire on feasible problems whose points are large), detail
    ``"numerical_error: uncertified <verdict>"``.
``infeasible``
    Not solved with a failure status on a draw the reference finds infeasible.
``false_infeasible``
    An infeasibility certificate on a draw the reference solves.
``unexpected_status``
    Any other failure status on a feasible draw (not one of the backend's
    documented limits).
``typed_error``
    The library raised one of its own errors on a valid problem (draws whose
    data the predictor or the DeePC block rejects are skipped before solving).
``crash``
    Any other exception (untyped): always a failure.
"""

from __future__ import annotations

import traceback
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from hybrid_deepc.compile import CompiledQP, compile_problem
from hybrid_deepc.errors import HybridDeepcError
from tests.differential import reference as ref
from tests.differential.library import (
    Declared,
    LibraryResult,
    declare,
    fit_predictor,
    solve_all,
)
from tests.differential.limits import optimal_set_ray
from tests.differential.spec import ProblemSpec

FAILURES = frozenset(
    {
        "wrong_optimum",
        "wrong_objective",
        "solved_infeasible",
        "false_infeasible",
        "unexpected_status",
        "typed_error",
        "crash",
    }
)
#: The verdicts a long fuzzing run stops and shrinks for: a wrong answer reported
#: solved, a certified infeasibility verdict on a problem the reference solves
#: (every such verdict carries a checked certificate, so it claims a proof), or
#: an untyped exception. The other FAILURES (a failure status on a feasible
#: draw, a typed error on a valid one) fail the suite's derandomized examples
#: but are only counted and listed by the fuzzer.
CRITICAL = frozenset(
    {"wrong_optimum", "wrong_objective", "solved_infeasible", "false_infeasible", "crash"}
)
INFEASIBLE_STATUSES = frozenset({"primal_infeasible", "dual_infeasible"})


@dataclass(frozen=True)
class Backend:
    """A backend as the differential test runs it.

    Attributes
    ----------
    name : str
    settings : dict
        Solver settings (tight where the solver's defaults are loose).
    rtol : float
        Relative objective tolerance ``|f - f*| <= rtol max(1, |f*|)``, and
        constraint tolerance ``rtol * max(1, |point|_inf)``, from the
        solver's stopping tolerances (comment at each entry).
    limits : frozenset of str
        Failure statuses that are the solver's documented limits on a
        feasible problem.
    forms : tuple of str
    relaxed : dict or None
        Settings (replacing ``settings``) at which a failure status on a
        feasible draw is solved again: an answer that agrees there makes the
        failure a documented limit of the tight tolerances (``None``: no
        retry).
    interior_point : bool
        An interior-point solver: a failure status on a draw with an
        unbounded optimal set is its documented limit.
    """

    name: str
    settings: dict = field(default_factory=dict)
    rtol: float = 1e-6
    limits: frozenset = frozenset()
    forms: tuple[str, ...] = ("sparse", "condensed")
    relaxed: dict | None = None
    interior_point: bool = False


#: Interior-point settings 10-100 times looser than the defaults, more iterations
#: (docs/backends.rst: where the defaults are out of reach, these still agree).
CLARABEL_RELAXED = {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7, "max_iter": 500}
PIQP_RELAXED = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-8,
    "eps_duality_gap_abs": 1e-7,
    "eps_duality_gap_rel": 1e-8,
    "max_iter": 500,
}

#: The native backends in both forms.
NATIVE = (
    # OSQP: ADMM at eps_abs = eps_rel = 1e-9; a first-order method
    # may stop at max_iter or solved_inaccurate first (documented).
    # Its dual infeasibility test (eps_dual_inf 1e-4) fires on bounded problems
    # with a singular cost (seen: condensed form, optima 0 and 0.48): the backend
    # checks the certificate and reports numerical_error when it fails.
    Backend(
        "osqp",
        {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000},
        rtol=1e-5,
        limits=frozenset({"max_iterations", "solved_inaccurate", "numerical_error"}),
    ),
    # Clarabel: the backend's tol_gap_abs = tol_gap_rel = 1e-10, tol_feas = 1e-8.
    Backend(
        "clarabel",
        rtol=1e-6,
        limits=frozenset({"solved_inaccurate"}),
        relaxed=CLARABEL_RELAXED,
        interior_point=True,
    ),
    # PIQP: the backend's eps_abs = eps_rel (and the gap's) = 1e-10.
    Backend(
        "piqp",
        rtol=1e-6,
        limits=frozenset({"solved_inaccurate"}),
        relaxed=PIQP_RELAXED,
        interior_point=True,
    ),
    # DAQP: active set, exact up to primal_tol = 1e-6 on the bounds; with a
    # singular H its proximal iterations are residual-checked (solved_inaccurate).
    Backend("daqp", rtol=1e-6, limits=frozenset({"solved_inaccurate"})),
)
#: The generic wrappers (sparse form; their answers are residual-checked).
GENERIC = (
    Backend(
        "cvxpy",
        rtol=1e-5,
        limits=frozenset({"solved_inaccurate"}),
        forms=("sparse",),
        relaxed=CLARABEL_RELAXED,
        interior_point=True,  # CVXPY's default QP solver is Clarabel
    ),
    # OSQP and SCS through CVXPY: "unbounded" is not a certificate (numerical_error).
    Backend(
        "cvxpy:OSQP",
        rtol=1e-5,
        limits=frozenset({"solved_inaccurate", "max_iterations", "numerical_error"}),
        forms=("sparse",),
    ),
    # SCS at its defaults (eps 1e-4): its answers fail the residual check.
    Backend(
        "cvxpy:SCS",
        rtol=1e-5,
        limits=frozenset({"solved_inaccurate", "max_iterations", "numerical_error"}),
        forms=("sparse",),
    ),
    Backend(
        "qpsolvers:osqp",
        rtol=1e-5,
        limits=frozenset({"solved_inaccurate", "solver_error"}),
        forms=("sparse",),
    ),
    Backend(
        "qpsolvers:scs",
        rtol=1e-5,
        limits=frozenset({"solved_inaccurate", "solver_error"}),
        forms=("sparse",),
    ),
    Backend(
        "qpsolvers:piqp",
        rtol=1e-5,
        limits=frozenset({"solved_inaccurate", "solver_error"}),
        forms=("sparse",),
        interior_point=True,
    ),
)


@dataclass
class Verdict:
    """The judgement of one backend, form and schedule."""

    backend: str
    form: str
    schedule: int
    kind: str
    detail: str = ""


@dataclass
class Outcome:
    """Everything one drawn problem gave."""

    spec: ProblemSpec
    references: list[ref.Reference] = field(default_factory=list)
    verdicts: list[Verdict] = field(default_factory=list)
    skipped: str = ""

    @property
    def failures(self) -> list[Verdict]:
        return [verdict for verdict in self.verdicts if verdict.kind in FAILURES]

    @property
    def solves(self) -> int:
        return len(self.verdicts)


def judge(backend: Backend, result: LibraryResult, reference: ref.Reference) -> tuple[str, str]:
    """The verdict kind and a detail line for one answer (see the module docstring)."""
    if result.status != "solved":
        if reference.infeasible:
            return "infeasible", result.status
        if result.status in backend.limits:
            return "limit", result.status
        if result.status == "numerical_error" and result.reported in INFEASIBLE_STATUSES:
            return "limit", f"numerical_error: uncertified {result.reported}"
        if result.status in INFEASIBLE_STATUSES:
            return (
                "false_infeasible",
                f"{result.status}, reference optimum {reference.objective:.9g}",
            )
        return "unexpected_status", result.status
    point = reference.evaluate(result.values)
    objective, violation = point.objective, point.violation
    feasible = violation <= backend.rtol * point.magnitude
    if reference.infeasible:
        if feasible:
            return "borderline", f"violation {violation:.3g}"
        return "solved_infeasible", f"violation {violation:.3g}, objective {objective:.9g}"
    tolerance = backend.rtol * max(1.0, abs(reference.objective))
    excess = objective - reference.objective
    error = abs(excess) / max(1.0, abs(reference.objective))
    if feasible and -excess > tolerance + point.priced_violation:
        return "better_than_reference", f"objective {objective:.9g} vs {reference.objective:.9g}"
    if not feasible or excess > tolerance or -excess > tolerance + point.priced_violation:
        return (
            "wrong_optimum",
            f"objective {objective:.9g} vs reference {reference.objective:.9g} "
            f"(rel. error {error:.3g}), violation {violation:.3g}, "
            f"priced violation {point.priced_violation:.3g}",
        )
    if abs(result.objective - objective) > backend.rtol * max(1.0, abs(objective)):
        return "wrong_objective", f"reported {result.objective:.9g}, point's {objective:.9g}"
    return "agree", f"rel. error {error:.3g}"


def run_spec(spec: ProblemSpec, backends: Iterable[Backend]) -> Outcome:
    """Declare, solve and judge ``spec`` on every backend and form."""
    outcome = Outcome(spec)
    try:
        predictor = fit_predictor(spec)
        declared: Declared = declare(spec, predictor)
        compiled = compile_problem(declared.mpc)
    except HybridDeepcError as error:  # e.g. data not persistently exciting
        outcome.skipped = f"{type(error).__name__}: {error}"
        return outcome
    outcome.references = [ref.build(spec, predictor, schedule) for schedule in spec.schedules]
    rays: dict[int, np.ndarray | None] = {}  # per schedule, decided once when needed
    if not all(r.feasible or r.infeasible for r in outcome.references):
        outcome.skipped = f"reference status {[r.status for r in outcome.references]}"
        return outcome
    for backend in backends:
        for form in backend.forms:
            try:
                results = solve_all(
                    compiled, declared.values, backend.name, form, spec.schedules, backend.settings
                )
            except HybridDeepcError as error:
                outcome.verdicts.append(
                    Verdict(
                        backend.name, form, -1, "typed_error", f"{type(error).__name__}: {error}"
                    )
                )
                continue
            except Exception:  # an untyped exception is what is looked for
                outcome.verdicts.append(
                    Verdict(backend.name, form, -1, "crash", traceback.format_exc(limit=8))
                )
                continue
            for index, (result, reference) in enumerate(
                zip(results, outcome.references, strict=True)
            ):
                kind, detail = judge(backend, result, reference)
                if kind == "unexpected_status" and backend.relaxed is not None:
                    kind, detail = _retry_relaxed(
                        backend,
                        form,
                        compiled,
                        declared.values,
                        spec.schedules[index],
                        result,
                        reference,
                    )
                if kind == "unexpected_status" and backend.interior_point:
                    if index not in rays:
                        rays[index] = _optimal_set_ray(compiled, declared.values, spec, index)
                    if rays[index] is not None:
                        kind, detail = "limit", f"{result.status}: unbounded optimal set"
                outcome.verdicts.append(Verdict(backend.name, form, index, kind, detail))
    return outcome


def _optimal_set_ray(
    compiled: CompiledQP, values: dict[str, np.ndarray], spec: ProblemSpec, index: int
) -> np.ndarray | None:
    """A ray of the optimal set of schedule ``index``'s compiled QP, or ``None``."""
    theta = compiled.pack_parameters(values)
    q, l, u = compiled.vectors(theta, np.asarray(spec.schedules[index]))
    return optimal_set_ray(compiled.P, q, compiled.A, l, u)


def _retry_relaxed(
    backend: Backend,
    form: str,
    compiled: CompiledQP,
    values: dict[str, np.ndarray],
    schedule: tuple[int, ...],
    failed: LibraryResult,
    reference: ref.Reference,
) -> tuple[str, str]:
    """The verdict of ``failed`` once the backend solved again at ``backend.relaxed``."""
    (result,) = solve_all(compiled, values, backend.name, form, (schedule,), backend.relaxed)
    if result.status != "solved":
        return "unexpected_status", f"{failed.status}; {result.status} at the relaxed settings"
    kind, detail = judge(backend, result, reference)
    if kind == "agree":
        return "limit", f"{failed.status}, agrees at the relaxed settings"
    return kind, f"{detail} (at the relaxed settings)"
