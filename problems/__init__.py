"""Problem instantiations built on hybrid_deepc (PogoX, LTI demos)."""
