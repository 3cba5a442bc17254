"""Compilation of declared problems into sparse (and condensed) QPs with fixed sparsity."""

from hybrid_deepc.compile.sparse import Block, CompiledQP, ParameterError, compile_problem

__all__ = ["Block", "CompiledQP", "ParameterError", "compile_problem"]
