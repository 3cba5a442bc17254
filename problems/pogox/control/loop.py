"""Closed-loop runs of PogoX controllers on a plant, with a log written as the run goes.

Every controller tracks the same periodic hop plan through the same
:class:`~problems.pogox.control.schedule.HopClock` (event-synchronised plan time), so
their tracking errors are measured against the same reference:

The metrics are those of :mod:`problems.pogox.control.metrics`; the log is
written row by row (:mod:`problems.pogox.control.recorder`).

A run stops early as ``fell`` when the robot stops hopping: no touchdown for
three plan periods, or the body below the foot radius.

Time: the plan time and the logged ``time`` start at 0 at the first controlled
step, whatever the plant's clock (MuJoCo starts at 0, PX4 reports its boot
time); the estimator and the controller see measurements on that time base.

Ground truth (the logged ``z``, ``zdot``, ``force_true``, and so the metrics)
comes from a :data:`TruthSource`: the MuJoCo plant's own ``ground_truth`` when
it is driven directly, the physics core's behind the loopback autopilot, or
:class:`MeasuredTruth` (the measurement, forces unknown) on a real vehicle.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hybrid_deepc.plants.base import GroundTruth, Measurement
from problems.pogox.control.metrics import FORCE_LOOKAHEAD, HopEvents, predicted_force, score
from problems.pogox.control.recorder import LogRow, RunRecorder
from problems.pogox.control.schedule import HopClock, event_lag, plan_apex
from problems.pogox.robot.params import RobotParams
from problems.pogox.types import (
    ControlledPlant,
    Controller,
    ControlStep,
    EstimatedState,
    PogoXError,
    StateEstimator,
    TrackedHop,
    TruthSource,
)


@dataclass
class RunResult:
    """Metrics and where the log went."""

    controller: str
    metrics: dict[str, object]
    log_path: Path
    samples: dict[str, np.ndarray] = field(repr=False)


def run_closed_loop(
    controller: Controller,
    plant: ControlledPlant,
    estimator: StateEstimator,
    reference: TrackedHop,
    robot: RobotParams,
    cycles: int,
    log_path: Path,
    progress: bool = True,
    truth: TruthSource | None = None,
    seed: int | None = None,
) -> RunResult:
    """Run ``cycles`` plan periods from the plan's apex at rest; see the module docstring.

    Parameters
    ----------
    controller : Controller
    plant : ControlledPlant
        ``plant.reset(z0=apex)`` starts it (a real vehicle, or the loopback
        autopilot, must already be at the apex).
    estimator : StateEstimator
    reference : TrackedHop
        The plan tracked.
    robot : RobotParams
        The robot (for the fall check).
    cycles : int
        Plan periods to run.
    log_path : pathlib.Path
        CSV log, written row by row.
    progress : bool
        Show a progress bar.
    truth : TruthSource, optional
        Ground truth for the log; default ``plant.ground_truth`` (a simulator).
    seed : int, optional
        Seed of the plant's measurement noise.

    Raises
    ------
    PogoXError
        Without ``truth``, if the plant has no ``ground_truth``.
    """
    truth = truth if truth is not None else _simulator_truth(plant)
    dt = plant.dt
    clock = HopClock(reference.period, reference.touchdown_time, reference.liftoff_time, dt)
    apex = plan_apex(reference)
    guards, _ = reference.state_at(np.array([reference.touchdown_time, reference.liftoff_time]))
    measurement = plant.reset(z0=apex, seed=seed)
    start_time = measurement.time
    measurement = dataclasses.replace(measurement, time=0.0)
    clock.reset(0.0, measurement.contact)
    state = estimator.update(None, measurement)
    steps = round(cycles * reference.period / dt)
    force_plans: list[np.ndarray | None] = []
    events = HopEvents(reference.touchdown_time)
    since_touchdown, fell = 0, False
    wall_start = time.perf_counter()
    with RunRecorder(log_path) as recorder, _progress_bar(steps, controller.name, progress) as bar:
        for k in range(steps):
            out = controller.step(state, clock)
            force_plans.append(out.force_plan)
            actual = truth()
            predicted = predicted_force(force_plans, k, FORCE_LOOKAHEAD)
            recorder.add(log_row(measurement, clock.time, actual, out, state, predicted))
            events.height(actual.z)
            plant.step(out.thrust)
            raw = plant.observe()
            measurement = dataclasses.replace(raw, time=raw.time - start_time)
            state = estimator.update(out.thrust, measurement)
            event, cycle_time_before = advance_clock(clock, measurement.contact, state, guards)
            events.event(event, cycle_time_before, clock.touchdowns)
            since_touchdown = 0 if event == "touchdown" else since_touchdown + 1
            _show_progress(bar, measurement.time, wall_start)
            if since_touchdown * dt > 3 * reference.period or actual.z < robot.foot_radius:
                fell = True
                break
    wall = time.perf_counter() - wall_start
    samples = recorder.samples()
    metrics = (
        {"controller": controller.name, "cycles": cycles}
        | score(samples, force_plans, events, apex)
        | {
            "fallbacks": int(controller.fallbacks),
            "touchdowns": clock.touchdowns,
            "fell": fell,
            "real_time_factor": float(samples["time"][-1] / wall) if wall > 0 else float("nan"),
        }
    )
    return RunResult(controller.name, metrics, log_path, samples)


def _progress_bar(steps: int, name: str, progress: bool) -> tqdm:
    """The run's progress bar (disabled without ``progress``)."""
    return tqdm(
        total=steps, desc=f"{name} closed loop", unit="step", disable=not progress, mininterval=0.5
    )


def _show_progress(bar: tqdm, plant_time: float, wall_start: float) -> None:
    """One step more on ``bar``; every 100 steps the real-time factor (plant over wall time)."""
    bar.update()
    if bar.n % 100 == 0:
        elapsed = time.perf_counter() - wall_start
        bar.set_postfix(rtf=f"{plant_time / max(elapsed, 1e-9):.2f}", refresh=False)


def advance_clock(
    clock: HopClock, contact: bool, state: EstimatedState, guards: np.ndarray
) -> tuple[str | None, float]:
    """Advance the hop clock one step on the measured contact and the estimated state.

    Parameters
    ----------
    clock : HopClock
    contact : bool
        The newest measured contact.
    state : EstimatedState
        The newest estimate (finite on dropouts, unlike the measurement).
    guards : numpy.ndarray, shape (2,)
        The plan's touchdown and liftoff heights (m).

    Returns
    -------
    event : str or None
        ``"touchdown"``, ``"liftoff"`` or None.
    cycle_time_before : float
        The plan time at which the event happened (s).
    """
    height = float(guards[0] if contact else guards[1])
    lag = event_lag(height, state.z, state.zdot, clock.dt)
    cycle_time_before = clock.time + clock.dt - lag
    return clock.advance(contact, lag), cycle_time_before


def _simulator_truth(plant: ControlledPlant) -> TruthSource:
    """A simulated plant's ``ground_truth`` method.

    Raises
    ------
    PogoXError
        If the plant has none.
    """
    truth = getattr(plant, "ground_truth", None)
    if truth is None:
        raise PogoXError(
            f"run_closed_loop: {type(plant).__name__} has no ground_truth(); "
            "pass truth= (e.g. MeasuredTruth(plant))"
        )
    return truth


def log_row(
    measurement: Measurement,
    cycle_time: float,
    actual: GroundTruth,
    out: ControlStep,
    state: EstimatedState,
    predicted: float,
) -> LogRow:
    """The log row of one step: what was measured, true, estimated, commanded and predicted."""
    return LogRow(
        time=measurement.time,
        cycle_time=cycle_time,
        z=actual.z,
        zdot=actual.zdot,
        z_ref=out.z_ref,
        zdot_ref=out.zdot_ref,
        thrust=out.thrust,
        contact=int(measurement.contact),
        force_true=actual.leg_force,
        force_estimate=state.force,
        force_predicted=predicted,
        sequence=out.sequence.value if out.sequence else "",
        status=out.status,
        fallback=int(out.fallback),
        step_ms=out.solve_time * 1e3,
    )
