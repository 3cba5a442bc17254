"""Benchmarks of hybrid_deepc: predictors, compiled QPs across solvers."""
