"""PogoX restricted to vertical motion in MuJoCo: robot, terrains, data, prediction check.

Modules, one job each: ``params`` (physical and simulation parameters),
``terrains`` (rigid / mattress / flex), ``mjcf`` (the MJCF model and its
MuJoCo plant), ``pd`` (PD height controller and hand-crafted height
trajectories), ``dataset`` (npz / CSV / JSON storage), ``interaction`` (the
signals of the data-augmented dynamics), ``collect``, ``spring_damper``,
``predict``, the hop planner (``ground_models``, ``damp``, ``bo``,
``hop_plan``, ``replay``, ``plan``) and ``cli`` (the ``hybrid-deepc pogox``
command group).
"""
