"""Entry points of the benchmark commands (group ``hybrid_deepc.commands``).

Each names the module whose ``register(subparsers)`` adds the command and its
help line (the sub-parser's); all need the ``bench`` extra (see
:class:`hybrid_deepc.cli.Command`).
"""

from hybrid_deepc.cli import Command

BENCH = Command(
    "solvers_bench.cli", extra="bench", help="benchmark compiled QPs against the usual ways"
)
BENCH_MHE = Command(
    "solvers_bench.mhe", extra="bench", help="time one PogoX MHE update per backend"
)
BENCH_PREDICTORS = Command(
    "solvers_bench.predictors", extra="bench", help="time predictor fits/updates"
)
BENCH_SOAK = Command(
    "solvers_bench.soak",
    extra="bench",
    help="soak: one long PogoX closed loop, its memory and step times early and late",
)
