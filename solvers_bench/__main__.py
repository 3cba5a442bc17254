"""``python -m solvers_bench``: the benchmark command (:mod:`solvers_bench.cli`)."""

import sys

from solvers_bench.cli import main

sys.exit(main())
