"""``python -m solvers_bench ARGS``: ``hybrid-deepc bench ARGS`` (:mod:`solvers_bench.cli`).

Run through :func:`hybrid_deepc.cli.main`, so a missing extra is the same one-line
error (exit status 2) as on the ``hybrid-deepc`` command.
"""

import sys

from hybrid_deepc.cli import main

sys.exit(main(["bench", *sys.argv[1:]]))
