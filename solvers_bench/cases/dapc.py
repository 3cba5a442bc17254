"""The PogoX DAPC cases: a recorded closed loop replayed sequentially, cold, and per horizon.

Recording: the DAPC (thesis weights, ``t_ini = 30``, predictor fitted on 1000
samples of the mattress dataset, collected first if missing) tracks the
recorded PD hop at 1.3 m (:func:`problems.pogox.control.reference.recorded_hop`,
no trajectory optimisation at benchmark time) on the MuJoCo mattress with the
oracle estimator for a few hops; the controller's solver is wrapped by
:class:`~solvers_bench.cases.recording.RecordingSolver`, so every step's
``x0``, ``x_ref``, history windows and encoded contact schedule are kept. The
recording of the ``dapc`` cases must cover the four contact-sequence types.

Cases:

* ``dapc``: horizon 20, the sequence replayed in order, warm-started, after
  an untimed warm-up that visits every schedule once (as a controller that
  has hopped once has);
* ``dapc-cold``: the same steps in shuffled order, each solved cold (no warm
  start; one set-up problem, as a fresh solve would be after setup);
* ``dapc-horizon-N``: horizons 10, 20, 40, 80, each with its own predictor and
  recording, for the scaling curve.

The usual ways write the same problem (:func:`dapc_writer`): the mode
schedule enters as 0/1 parameters multiplying the flight and ground
constraints (a gated row is ``0 == 0`` when its mode is off), so one
parametrised problem serves every schedule, as the compiled QP does.
"""

from __future__ import annotations

import functools
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.compile.sparse import CompiledQP
from hybrid_deepc.predictors import DataTransitionMatrix
from problems.pogox.control.controllers import fit_models, make_controller
from problems.pogox.control.dapc import DapcConfig, HybridMPCController
from problems.pogox.control.loop import run_closed_loop
from problems.pogox.control.reference import recorded_hop
from problems.pogox.control.schedule import FLIGHT, GROUND, SequenceType, sequence_type
from problems.pogox.data.collect import ensure_dataset
from problems.pogox.estimation.simple import OracleEstimator
from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import make_terrain
from solvers_bench.cases.recording import RecordingSolver, warmup_length
from solvers_bench.modelling import Modeller, Writer
from solvers_bench.runner import Case, Step

TERRAIN = "mattress"
SAMPLES = 1000  # data samples of the predictor (thesis: 1000 at 200 Hz)
LAMBDA_G, LAMBDA_Y = 1.0, 1e4
RECORDING_SOLVER = "piqp"  # drives the recorded closed loop (accurate, no per-schedule setup)


@dataclass(frozen=True)
class Recording:
    """A recorded DAPC closed loop."""

    compiled: CompiledQP
    steps: list[Step]
    predictor: DataTransitionMatrix
    config: DapcConfig
    log: dict[str, np.ndarray]
    reference_source: str


@functools.cache
def record(horizon: int, cycles: int, out: Path) -> Recording:
    """Run and record the DAPC closed loop (cached per horizon, cycles and folder)."""
    robot, sim = RobotParams(), SimulationParams()
    terrain = make_terrain(TERRAIN)
    dataset = ensure_dataset(terrain, progress=False)
    config = DapcConfig(horizon=horizon, solver=RECORDING_SOLVER)
    models = fit_models(dataset, config, SAMPLES, LAMBDA_G, LAMBDA_Y)
    reference = recorded_hop(dataset, 1.3)
    controller = make_controller("dapc", robot, sim, reference, models, config)
    if not isinstance(controller, HybridMPCController):
        raise TypeError(f"the dapc controller is a {type(controller).__name__}")
    controller.solver = RecordingSolver.wrap(controller.solver)
    recorder = RecordingSolver.of(controller.solver)
    with make_plant(robot, terrain, sim) as plant:
        result = run_closed_loop(
            controller,
            plant,
            OracleEstimator(plant),
            reference,
            robot,
            cycles,
            out / f"dapc_recording_N{horizon}.csv",
            progress=False,
        )
    return Recording(
        controller.compiled,
        recorder.steps,
        models.data_augmented.predictor(horizon),
        config,
        result.samples,
        getattr(reference, "source", type(reference).__name__),
    )


def dapc_writer(predictor: DataTransitionMatrix, config: DapcConfig) -> Writer:
    """The DAPC of :mod:`problems.pogox.control.dapc` written variable by variable."""
    robot, sim = RobotParams(), SimulationParams()
    N, dt, g = config.horizon, sim.dt, sim.gravity
    foot_load = robot.foot_mass / robot.mass
    G_z, G_zdot = predictor.G_future[:, 0::2], predictor.G_future[:, 1::2]

    def write(m: Modeller) -> None:
        z, zdot, u = m.variable("z", N + 1), m.variable("zdot", N + 1), m.variable("u", N)
        F, zg, zdotg, Fg = (m.variable(name, N) for name in ("F", "zg", "zdotg", "Fg"))
        x0 = m.parameter("x0", 2)
        z_ref, zdot_ref = m.parameter("z_ref", N + 1), m.parameter("zdot_ref", N + 1)
        history = m.parameter("history", predictor.G_ini.shape[1])
        u_plan = m.parameter("u_plan", N)
        flight, ground = m.parameter("flight", N), m.parameter("ground", N)
        # exact for an acceleration held over each step, as problems.pogox.control.dapc writes it
        m.equal(
            z[1:]
            - z[:-1]
            - dt * zdot[:-1]
            - (dt**2 / (2 * robot.body_mass)) * (u + F)
            + (dt**2 / 2) * g
        )
        m.equal(zdot[1:] - zdot[:-1] - (dt / robot.body_mass) * (u + F) + dt * g)
        m.equal(z[0] - x0[0])
        m.equal(zdot[0] - x0[1])
        m.box(u, robot.thrust_min, robot.thrust_max(g))
        m.equal(m.gate(flight, F + foot_load * u))
        m.equal(m.gate(flight, zg))
        m.equal(m.gate(flight, zdotg))
        m.equal(m.gate(ground, F - Fg))
        m.equal(m.gate(ground, zg - z[:-1] + robot.z_nominal))
        m.equal(m.gate(ground, zdotg - zdot[:-1]))
        m.equal(Fg - G_z @ zg - G_zdot @ zdotg - predictor.G_ini @ history)
        m.squares(z - z_ref, config.Q[0])
        m.squares(zdot - zdot_ref, config.Q[1])
        # the effort term: the deviation from the plan's thrust (u_plan = 0: the thesis's)
        m.squares(u - u_plan, config.R)

    return write


def dapc_parameters(step: Step) -> dict[str, FloatArray]:
    """The writer's parameters of a recorded step."""
    values, codes = step.values, step.codes
    return {
        "x0": values["x0"].ravel(),
        "z_ref": values["x_ref"][:, 0],
        "zdot_ref": values["x_ref"][:, 1],
        "history": np.concatenate([values["ground.u_ini"].ravel(), values["ground.y_ini"].ravel()]),
        "u_plan": values["u_plan"].ravel() if "u_plan" in values else np.zeros(codes.size),
        "flight": (codes == FLIGHT).astype(float),
        "ground": (codes == GROUND).astype(float),
    }


def sequence_counts(steps: list[Step], require_all: bool) -> dict[str, int]:
    """Steps per contact-sequence type; raises when one of the four is missing and required.

    Horizons longer than the ground phase (40 and 80 steps of 5 ms against a
    stance of about 0.1 s) never see a horizon entirely on the ground.
    """
    counts = Counter(sequence_type(step.codes).value for step in steps)
    missing = [kind.value for kind in SequenceType if kind.value not in counts]
    if missing and require_all:
        raise RuntimeError(f"the recorded DAPC sequence lacks the sequence types {missing}")
    return dict(counts)


def dapc_case(
    name: str,
    recording: Recording,
    contenders: list[str],
    cold: bool = False,
    group: str = "",
) -> Case:
    """A case of the recorded sequence (see the module docstring)."""
    steps = recording.steps
    N = recording.config.horizon
    mode = "cold, shuffled" if cold else "sequential, warm-started"
    return Case(
        name=name,
        description=(
            f"PogoX DAPC on the mattress, horizon {N}, t_ini {recording.config.t_ini}: "
            f"{len(steps)} recorded closed-loop steps ({mode}), reference "
            f"{recording.reference_source}"
        ),
        compiled=recording.compiled,
        steps=steps,
        writer=dapc_writer(recording.predictor, recording.config),
        parameters=dapc_parameters,
        contenders=contenders,
        warmup=warmup_length(steps),
        cold=cold,
        group=group,
        scale=float(N),
        readout="u",
        extra={
            "sequence_types": sequence_counts(steps, require_all=not group),
            "schedules": len({step.codes.tobytes() for step in steps}),
            "variables": recording.compiled.n,
            "rows": recording.compiled.m,
        },
    )
