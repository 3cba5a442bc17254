"""PogoX restricted to vertical motion in MuJoCo: robot, terrains, data, prediction check.

Modules: ``params`` (physical parameters), ``terrains`` (rigid / mattress /
flex), ``mjcf`` (the MJCF model), ``plant`` (the MuJoCo plant of PogoX),
``pd`` (PD height controller and hand-crafted height trajectories),
``dataset`` (npz / CSV / JSON storage), ``interaction`` (the
data-augmented dynamics signals), ``collect``, ``spring_damper``, ``predict``
and ``cli`` (the ``hybrid-deepc pogox`` command).
"""
