"""Ground-force models of PogoX: one :class:`~problems.pogox.ground.model.GroundModel` interface.

Modules: ``model`` (the interface), ``data_augmented`` (the data transition
matrix on the interaction data), ``spring_damper`` (the static law and its
least-squares fit), ``support`` (the longest ground phase the data support).
"""
