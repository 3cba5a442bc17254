"""PogoX restricted to vertical motion in MuJoCo: robot, terrains, data, planning, control.

Modules, one job each: ``params`` (physical and simulation parameters),
``terrains`` (rigid / mattress / flex), ``mjcf`` (the MJCF model and its
MuJoCo plant), ``pd`` (PD height controller and hand-crafted height
trajectories), ``dataset`` (npz / CSV / JSON storage), ``interaction`` (the
signals of the data-augmented dynamics), ``collect``, ``spring_damper``,
``predict``, the hop planner (``ground_models``, ``damp``, ``bo``,
``hop_plan``, ``replay``, ``plan``), ``mhe`` (moving horizon estimation of the
state, accelerometer bias and leg force) and ``estimate`` (its check against
ground truth), the online controllers (``schedule``, ``dapc``,
``plan_reference``, ``estimators``, ``closed_loop``, ``run``) and ``cli`` (the
``hybrid-deepc pogox`` command group).
"""
