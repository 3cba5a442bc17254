"""Entry points of the benchmark commands (group ``hybrid_deepc.commands``) and sweep cells.

Each command names the module whose ``register(subparsers)`` adds the command;
all need the ``bench`` extra (see :class:`hybrid_deepc.cli.Command`).
"""

from hybrid_deepc.cli import Command
from hybrid_deepc.sweep.cells import CellCommand

BENCH = Command("solvers_bench.cli", extra="bench")
BENCH_MHE = Command("solvers_bench.mhe", extra="bench")
BENCH_PREDICTORS = Command("solvers_bench.predictors", extra="bench")

#: ``bench`` as the cells of a sweep (group ``hybrid_deepc.sweep_cells``): each
#: reserves a whole node, so that no other cell disturbs its timings.
BENCH_CELL = CellCommand("solvers_bench.cli", "sweep_cell", extra="bench", whole_node=True)
