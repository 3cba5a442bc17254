"""Entry points of the benchmark commands (group ``hybrid_deepc.commands``) and sweep cells.

Each names the module whose ``register(subparsers)`` adds the command and its
help line (the sub-parser's); all need the ``bench`` extra (see
:class:`hybrid_deepc.cli.Command`).
"""

from hybrid_deepc.cli import Command
from hybrid_deepc.sweep.cells import CellCommand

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

#: ``bench`` as the cells of a sweep (group ``hybrid_deepc.sweep_cells``): each
#: reserves a whole node, so that no other cell disturbs its timings.
BENCH_CELL = CellCommand("solvers_bench.cli", "sweep_cell", extra="bench", whole_node=True)
