"""Online control of PogoX: the hybrid MPC, its baselines and the closed loop.

Modules: ``schedule`` (the hop clock, contact schedules), ``reference`` (the
hop to track: a DAMP plan or a recorded hop), ``dapc`` (the hybrid MPC, DAPC
or sd-mpc by its ground model), ``pd`` (the PD height controller),
``controllers`` (every controller by name, with the fitted ground models),
``loop`` (the closed loop), ``recorder`` (its log), ``metrics`` (its scores),
``plots``.
"""
