"""Every contender of the benchmark by name, with the settings it runs with.

Names: ``hd:<backend>/<form>`` are hybrid_deepc's compiled QP on a backend in
the sparse or condensed form; ``cvxpy:<SOLVER>`` and ``casadi:<plugin>`` the
same problem written with parameters in CVXPY or CasADi ``Opti``;
``rebuild:<tool>:<solver>`` a fresh CVXPY or CasADi problem every step;
``hand:daqp`` and ``hand:osqp`` the anchors, loops written by hand on the
compiled matrices (:mod:`solvers_bench.contenders.hand`). A ``:default``
suffix means the solver's default tolerances; ``:unchecked`` that the
residual check of every solved point (:mod:`hybrid_deepc.backends.residuals`,
on by default for OSQP) is turned off, to show what that check costs.

Settings (chosen to reach the accuracy goal, objective error below 1e-4):
OSQP everywhere (hybrid_deepc, CVXPY, CasADi) runs with :data:`OSQP_ACCURATE`
(``eps = 1e-8``, polishing; the tighter infeasibility tolerances stop false
"primal infeasible" verdicts seen through CVXPY at the default 1e-4);
Clarabel, PIQP and DAQP keep their defaults (already about 1e-8). The
``:default`` variants show what OSQP's default ``eps = 1e-3`` gives.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from hybrid_deepc.control.solver import Form
from solvers_bench.contenders.compiled import CompiledContender
from solvers_bench.contenders.hand import HandDaqp, HandOsqp
from solvers_bench.contenders.modelled import ModelledContender
from solvers_bench.runner import Contender

OSQP_ACCURATE: dict[str, Any] = {
    "eps_abs": 1e-8,
    "eps_rel": 1e-8,
    "eps_prim_inf": 1e-10,
    "eps_dual_inf": 1e-10,
    "polishing": True,
    "max_iter": 20000,
}
OSQP_DEFAULT: dict[str, Any] = {}
#: Timed steps of the contenders that take tens of milliseconds or more per step:
#: rebuilding every step, and CVXPY + OSQP (about 10^4 ADMM iterations at eps 1e-8).
SLOW_STEPS = 250

ACCURATE = {"osqp": OSQP_ACCURATE, "clarabel": {}, "piqp": {}, "daqp": {}}


#: The forms every backend is timed in.
FORMS: tuple[Form, ...] = ("sparse", "condensed")


def _compiled(
    backend: str, form: Form, settings: dict[str, Any], checked: bool = True
) -> Callable[[], Contender]:
    suffix = (":default" if settings is OSQP_DEFAULT else "") + ("" if checked else ":unchecked")
    if not checked:
        settings = {**settings, "verify_residuals": False}
    return lambda: CompiledContender(f"hd:{backend}/{form}{suffix}", backend, form, settings)


def _modelled(
    tool: str, solver: str, settings: dict[str, Any], rebuild: bool = False, slow: bool = False
) -> Callable[[], Contender]:
    suffix = ":default" if settings is OSQP_DEFAULT else ""
    name = f"{'rebuild:' if rebuild else ''}{tool}:{solver}{suffix}"
    steps = SLOW_STEPS if rebuild or slow else None
    return lambda: ModelledContender(name, tool, solver, settings, rebuild, steps)


CONTENDERS: dict[str, Callable[[], Contender]] = {
    **{
        f"hd:{backend}/{form}": _compiled(backend, form, settings)
        for backend, settings in ACCURATE.items()
        for form in FORMS
    },
    "hd:osqp/sparse:default": _compiled("osqp", "sparse", OSQP_DEFAULT),
    "hd:osqp/condensed:default": _compiled("osqp", "condensed", OSQP_DEFAULT),
    "hd:osqp/sparse:unchecked": _compiled("osqp", "sparse", OSQP_ACCURATE, checked=False),
    "cvxpy:CLARABEL": _modelled("cvxpy", "CLARABEL", {}),
    "cvxpy:OSQP": _modelled("cvxpy", "OSQP", OSQP_ACCURATE, slow=True),
    "casadi:osqp": _modelled("casadi", "osqp", OSQP_ACCURATE),
    "casadi:osqp:default": _modelled("casadi", "osqp", OSQP_DEFAULT),
    "rebuild:cvxpy:CLARABEL": _modelled("cvxpy", "CLARABEL", {}, rebuild=True),
    "rebuild:casadi:osqp": _modelled("casadi", "osqp", OSQP_ACCURATE, rebuild=True),
    "hand:daqp": HandDaqp,
    "hand:osqp": lambda: HandOsqp(OSQP_ACCURATE),
}

#: The hybrid_deepc contenders (every backend in both forms, plus OSQP's defaults and
#: OSQP without its residual check).
HYBRID = [name for name in CONTENDERS if name.startswith("hd:")]
#: The hand-written anchors (warm-started sequential cases only).
ANCHORS = [name for name in CONTENDERS if name.startswith("hand:")]
#: The usual ways of writing the problem.
USUAL = [name for name in CONTENDERS if not name.startswith(("hd:", "hand:"))]


def make_contender(name: str) -> Contender:
    """A new contender by name.

    Raises
    ------
    KeyError
        For an unknown name (the message lists the known ones).
    """
    factory = CONTENDERS.get(name)
    if factory is None:
        raise KeyError(f"unknown contender '{name}'; known: {', '.join(CONTENDERS)}")
    return factory()
