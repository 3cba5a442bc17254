"""The problems' commands that ``hybrid-deepc sweep`` can run (group ``hybrid_deepc.sweep_cells``).

Each is a :class:`~hybrid_deepc.sweep.cells.CellCommand`: the function that
runs one cell through the Python API and, for PogoX, the shared work (dataset,
plans) its cells need.
"""

from hybrid_deepc.sweep.cells import CellCommand

LTI_DEMO = CellCommand("problems.lti.demo", "sweep_cell", extra="plot", out_option=None)
POGOX_RUN = CellCommand("problems.pogox.sweep", "run_cell", "run_shared", extra="pogox")
POGOX_PLAN = CellCommand("problems.pogox.sweep", "plan_cell", "plan_shared", extra="pogox")
POGOX_COLLECT = CellCommand("problems.pogox.sweep", "collect_cell", extra="pogox")
