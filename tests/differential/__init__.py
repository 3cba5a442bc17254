"""Differential testing of hybrid_deepc against an independent CVXPY model.

:mod:`.spec` draws random hybrid MPC problems as plain data (hypothesis
strategies over dimensions, features and values); :mod:`.library` declares a
drawn problem through hybrid_deepc's public API and solves it on every backend
and form; :mod:`.reference` writes the same problem directly in CVXPY (not
through the library's expressions, compiler or CVXPY backend) and judges what
each backend returned (:mod:`.judge`). ``tests/test_differential.py`` runs the
generator in the suite, ``python -m tests.fuzz`` for long runs.
"""
