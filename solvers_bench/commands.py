"""Entry points of the benchmark commands (group ``hybrid_deepc.commands``).

Each names the module whose ``register(subparsers)`` adds the command; all
need the ``bench`` extra (see :class:`hybrid_deepc.cli.Command`).
"""

from hybrid_deepc.cli import Command

BENCH = Command("solvers_bench.cli", extra="bench")
BENCH_MHE = Command("solvers_bench.mhe", extra="bench")
BENCH_PREDICTORS = Command("solvers_bench.predictors", extra="bench")
