"""The benchmark of compiled problems across solvers and against the usual ways of writing them.

``hybrid-deepc bench`` / ``python -m solvers_bench`` (:mod:`solvers_bench.cli`):
cases in :mod:`solvers_bench.cases`, contenders in
:mod:`solvers_bench.contenders` (the usual ways written through
:mod:`solvers_bench.modelling`), one runner (:mod:`solvers_bench.runner`),
scoring (:mod:`solvers_bench.metrics`, :mod:`solvers_bench.reference`) and one
report (:mod:`solvers_bench.report`).
"""
