"""Parameter sweeps: a grid of ``hybrid-deepc`` command cells, run serially or on Ray.

A sweep is one command (``pogox run --cycles 3 --noise``) and its axes (option
name to values, ``controller=dapc,sd-mpc``): every combination is a *cell*.
Commands take part through a :class:`~hybrid_deepc.sweep.cells.CellCommand`
(entry point group ``hybrid_deepc.sweep_cells``): a Python function that runs
one cell and returns its JSON metrics, and the *shared work* (datasets, plans)
its cells need, produced once per fingerprint before them.

* :mod:`~hybrid_deepc.sweep.grid`: axes, spec files and the cells they expand to;
* :mod:`~hybrid_deepc.sweep.cells`: the command interface and its registry;
* :mod:`~hybrid_deepc.sweep.shared`: shared work, one producer per fingerprint;
* :mod:`~hybrid_deepc.sweep.store`: the result rows and table (Parquet and CSV);
* :mod:`~hybrid_deepc.sweep.backends`: where cells run (serial, Ray);
* :mod:`~hybrid_deepc.sweep.engine`: a whole sweep: shared work, cells, resume;
* :mod:`~hybrid_deepc.sweep.report` and :mod:`~hybrid_deepc.sweep.plots`: the report.

Nothing here imports Ray or pyarrow at import time; they come with the
``sweep`` extra and are imported where they are used.
"""

from hybrid_deepc.cli import Command

#: The entry point of ``hybrid-deepc sweep`` (group ``hybrid_deepc.commands``).
SWEEP = Command(
    "hybrid_deepc.sweep.cli",
    extra="sweep",
    help="run a grid of command cells on Ray (or serially) into one result table; "
    "'sweep report DIR' reports one",
)
