"""DAMP, the hop planner: one periodic hop per apex with a data-augmented ground model.

Modules: ``hop_plan`` (the plan and its files), ``nlp`` (the hop NLP for one
ground-phase length ``N2``), ``planner`` (``J(N2)`` and plan residuals),
``search`` (Bayesian and exhaustive search over ``N2``), ``replay`` (a plan's
thrust open loop in MuJoCo), ``pipeline`` (both ground models for one apex,
and the outputs), ``plots``.
"""
