"""The benchmark cases by name, each a builder of :class:`~solvers_bench.runner.Case` objects.

``--quick`` shortens every case (one recorded hop for the DAPC cases, fewer
horizons and data lengths, fewer contenders, no rebuild-every-step
contenders) while keeping at least 200 timed steps per figure, and runs the
cases of :data:`QUICK_CASES` unless ``--case`` names others.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from solvers_bench.cases.dapc import dapc_case, record
from solvers_bench.cases.lti import data_case, deepc_case
from solvers_bench.cases.mhe import mhe_case
from solvers_bench.contenders import ANCHORS, HYBRID, USUAL
from solvers_bench.runner import Case


@dataclass(frozen=True)
class Options:
    """What every case builder needs.

    Attributes
    ----------
    quick : bool
    out : pathlib.Path
        Output folder (closed-loop logs of the recordings go there).
    seed : int
    """

    quick: bool
    out: Path
    seed: int = 0


FAST = ["hd:daqp/condensed", "hd:osqp/condensed", "hd:piqp/sparse", "hd:osqp/sparse"]
ACCURATE_USUAL = ["cvxpy:CLARABEL", "cvxpy:OSQP", "casadi:osqp"]
#: ``hd:osqp/sparse`` without its residual check, beside it and ``hand:osqp`` in the quick runs.
UNCHECKED = "hd:osqp/sparse:unchecked"


def _cycles(options: Options) -> int:
    return 1 if options.quick else 3


def dapc(options: Options) -> list[Case]:
    """The DAPC sequential case: every contender (quick: the fast ones and three usual ways)."""
    contenders = (
        [*FAST, UNCHECKED, *ANCHORS, "cvxpy:CLARABEL", "casadi:osqp"]
        if options.quick
        else [*HYBRID, *ANCHORS, *USUAL]
    )
    return [dapc_case("dapc", record(20, _cycles(options), options.out), contenders)]


def dapc_cold(options: Options) -> list[Case]:
    """The DAPC steps solved cold in shuffled order."""
    contenders = FAST[:2] if options.quick else [*HYBRID, *ACCURATE_USUAL]
    recording = record(20, _cycles(options), options.out)
    return [dapc_case("dapc-cold", recording, contenders, cold=True)]


def horizon(options: Options) -> list[Case]:
    """The DAPC at horizons 10, 20, 40, 80 (quick: 10, 20)."""
    horizons = (10, 20) if options.quick else (10, 20, 40, 80)
    contenders = FAST[:2] if options.quick else [*FAST, "casadi:osqp"]
    return [
        dapc_case(
            f"dapc-horizon-{N}",
            record(N, _cycles(options), options.out),
            contenders,
            group="horizon",
        )
        for N in horizons
    ]


def data(options: Options) -> list[Case]:
    """Data lengths 1k, 10k, 100k (quick: 1k, 10k) of the four-tank DTM tracking MPC."""
    sizes = (1000, 10000) if options.quick else (1000, 10000, 100000)
    contenders = FAST[:2] if options.quick else FAST[:3]
    return [data_case(size, contenders, 200, options.seed) for size in sizes]


def deepc(options: Options) -> list[Case]:
    """Classic DeePC on the four-tank system."""
    if options.quick:  # OSQP condensed: tens of ms per step here, and it misses the accuracy tier
        return [deepc_case(["hd:daqp/condensed"], 150, 200, options.seed)]
    contenders = [*HYBRID, "cvxpy:CLARABEL", "casadi:osqp"]  # CVXPY + OSQP: seconds per step
    return [deepc_case(contenders, 400, 300, options.seed)]


def mhe(options: Options) -> list[Case]:
    """The PogoX MHE."""
    contenders = (
        ["hd:daqp/condensed", "hd:piqp/sparse", "hd:osqp/sparse", UNCHECKED, *ANCHORS]
        if options.quick
        else [*HYBRID, *ANCHORS, *ACCURATE_USUAL]
    )
    if options.quick:  # two hops, about 400 window QPs
        return [mhe_case(contenders, 2, (1.2, 1.3), options.seed)]
    return [mhe_case(contenders, 6, (1.0, 1.4), options.seed)]


CASES: dict[str, Callable[[Options], list[Case]]] = {
    "dapc": dapc,
    "dapc-cold": dapc_cold,
    "horizon": horizon,
    "data": data,
    "deepc": deepc,
    "mhe": mhe,
}
#: The cases of a plain ``--quick`` run: all but ``deepc``, whose high-accuracy
#: reference alone (CVXPY + Clarabel at 1e-10, about 50 ms per step on a
#: 245-variable QP with dense Hankel blocks) takes 10 s of the 200 steps
#: (``--quick --case deepc`` runs it).
QUICK_CASES = [name for name in CASES if name != "deepc"]
