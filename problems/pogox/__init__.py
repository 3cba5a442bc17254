"""PogoX restricted to vertical motion in MuJoCo: robot, terrains, data, planning, control.

Sub-packages, each with one job:

* ``types``: the error and the types shared by the sub-packages;
* ``robot``: parameters, terrains, the MJCF model and the plants (MuJoCo, PX4);
* ``data``: datasets (storage), their collection under the PD controller, and
  the signals of the data-augmented interaction dynamics;
* ``ground``: the ground-force models (data-augmented, spring-damper) behind
  one interface, used by the planner and the MPC;
* ``planning``: DAMP, the hop NLP, the search over its ground-phase length,
  the plan files, the open-loop replay and the planning pipeline;
* ``control``: the hop clock and contact schedules, the references, the
  hybrid MPC (DAPC, sd-mpc), the PD controller, the closed loop, its log and
  its scores;
* ``estimation``: the MHE of state, bias and leg force and the simple
  estimators;
* ``checks``: the prediction and estimation checks against ground truth;
* ``commands``: the ``hybrid-deepc pogox`` command group (the only place
  with argparse); ``plotting`` loads matplotlib for the ``plots`` modules.

Dependencies: ``robot`` uses ``types`` only; ``data`` uses ``robot`` and the PD
controller (``control.pd``, which collects the data); ``ground`` uses ``data``;
``planning`` uses ``ground``, ``data`` and ``robot``; ``control`` uses all of
these (``control.reference`` plans a hop when none is cached); ``estimation``
uses ``robot``; ``checks`` and ``commands`` use whatever they check or run.
"""
