"""Closed-loop runs of PogoX controllers on a plant, with a log written as the run goes.

Every controller tracks the same periodic hop plan through the same
:class:`~problems.pogox.control.schedule.HopClock` (event-synchronised plan time), so
their tracking errors are measured against the same reference:

* ``height_rmse_m``, ``velocity_rmse_mps``: RMS of ``z - z_ref`` and
  ``zdot - zdot_ref`` over every step of the run;
* ``height_rmse_stance_m``, ``height_rmse_flight_m``: the height RMS over the
  steps with and without measured contact;
* ``ground_force_prediction_rmse_n``: how well the controller's ground model
  predicted the leg force it met (:func:`ground_force_prediction_rmse`; NaN
  for controllers without a model, and where the true force is unknown);
* ``apex_error_m``: mean absolute difference between each measured apex
  (highest point between a liftoff and the next touchdown) and the plan's apex;
* ``touchdown_timing_error_s``: mean absolute difference between the plan time
  at which each touchdown happened and the plan's touchdown time;
* ``fallbacks``: controller steps that used the documented fallback;
* ``solve_ms``: controller step time (p50, p95, max) in milliseconds.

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

import csv
import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hybrid_deepc.plants.base import GroundTruth, Measurement
from hybrid_deepc.timing import percentiles
from problems.pogox.control.pd import PDHeightController
from problems.pogox.control.schedule import HopClock, event_lag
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

#: How far ahead (steps) the logged ``force_predicted`` was predicted: the
#: controller's prediction, made this many steps earlier, of the leg force at
#: the logged step (NaN where there is none, or it was a flight step).
FORCE_LOOKAHEAD = 10

LOG_FIELDS = (
    "time",
    "cycle_time",
    "z",
    "zdot",
    "z_ref",
    "zdot_ref",
    "thrust",
    "contact",
    "force_true",
    "force_estimate",
    "force_predicted",
    "sequence",
    "status",
    "fallback",
    "step_ms",
)


@dataclass(frozen=True)
class MeasuredTruth:
    """The truth source of a plant without ground truth (a real vehicle).

    Height and velocity are the plant's measurement; the forces and the
    terrain deflection are unknown (NaN).
    """

    plant: ControlledPlant

    def __call__(self) -> GroundTruth:
        """The newest measurement as :class:`GroundTruth` (forces NaN)."""
        m = self.plant.observe()
        return GroundTruth(m.time, m.z, m.zdot, math.nan, math.nan, math.nan)


@dataclass
class PDTracker:
    """The data-collection PD height controller aiming at the plan's apex.

    It follows its own event-based arcs (thesis 2.4.2) towards the plan apex;
    its tracking error is measured against the plan like every controller's.
    """

    controller: PDHeightController
    reference: TrackedHop
    name: str = "pd"
    fallbacks: int = 0
    _started: bool = False

    def step(self, state: EstimatedState, clock: HopClock) -> ControlStep:
        """PD thrust from the estimated state; the reference reported is the plan's."""
        measurement = Measurement(state.time, state.z, state.zdot, state.contact, 0.0, 0.0)
        if not self._started:
            self.controller.reset(measurement, plan_apex(self.reference))
            self._started = True
        start = time.perf_counter()
        output = self.controller.update(measurement)
        elapsed = time.perf_counter() - start
        z_ref, zdot_ref = self.reference.state_at(np.array([clock.time]))
        return ControlStep(
            output.thrust, float(z_ref[0]), float(zdot_ref[0]), None, "n/a", False, elapsed
        )


@dataclass
class RunResult:
    """Metrics and where the log went."""

    controller: str
    metrics: dict[str, object]
    log_path: Path
    samples: dict[str, np.ndarray] = field(repr=False)


def ground_force_prediction_rmse(
    plans: Sequence[np.ndarray | None], force: np.ndarray, contact: np.ndarray
) -> float:
    """RMS error (N) of a controller's ground-force predictions against the forces that came.

    Parameters
    ----------
    plans : sequence of numpy.ndarray or None, length K
        Per step ``k`` the predicted leg force of the steps ``k .. k + N - 1``
        (:attr:`~problems.pogox.control.dapc.ControlStep.force_plan`: NaN where the
        prediction is in flight), or None.
    force : numpy.ndarray, shape (K,)
        True leg force on the body at each step (N); NaN where unknown.
    contact : numpy.ndarray of bool, shape (K,)
        Measured contact at each step.

    Returns
    -------
    float
        RMS over every pair (step ``k``, offset ``j``) where the prediction is a
        ground step, the robot was in contact at step ``k + j`` and the force
        there is known; NaN when there is no such pair.
    """
    errors = []
    for k, plan in enumerate(plans):
        if plan is None:
            continue
        offsets = np.arange(min(plan.size, force.size - k))
        target = k + offsets
        keep = np.isfinite(plan[offsets]) & contact[target] & np.isfinite(force[target])
        errors.append(plan[offsets][keep] - force[target][keep])
    return rms(np.concatenate(errors) if errors else np.empty(0))


def predicted_force(plans: Sequence[np.ndarray | None], step: int, lookahead: int) -> float:
    """The leg force (N) predicted for ``step`` by the plan made ``lookahead`` steps before it.

    NaN when that step has no plan (``pd``, a fallback, the first steps), the
    plan is shorter, or it put the step in flight.
    """
    made = step - lookahead
    plan = plans[made] if made >= 0 else None
    return float(plan[lookahead]) if plan is not None and lookahead < plan.size else float("nan")


def rms(values: np.ndarray) -> float:
    """Root mean square of ``values``; NaN when empty."""
    return float(np.sqrt(np.mean(np.square(values)))) if values.size else float("nan")


def plan_apex(reference: TrackedHop) -> float:
    """The plan's apex height (m): its height at cycle time 0."""
    z, _ = reference.state_at(np.array([0.0]))
    return float(z[0])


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
    if truth is None:
        truth = getattr(plant, "ground_truth", None)
        if truth is None:
            raise PogoXError(
                f"run_closed_loop: {type(plant).__name__} has no ground_truth(); "
                "pass truth= (e.g. MeasuredTruth(plant))"
            )
    dt = plant.dt
    clock = HopClock(reference.period, reference.touchdown_time, reference.liftoff_time, dt)
    apex = plan_apex(reference)
    event_heights, _ = reference.state_at(
        np.array([reference.touchdown_time, reference.liftoff_time])
    )
    touchdown_height, liftoff_height = (float(h) for h in event_heights)
    measurement = plant.reset(z0=apex, seed=seed)
    start_time = measurement.time
    measurement = dataclasses.replace(measurement, time=0.0)
    clock.reset(0.0, measurement.contact)
    state = estimator.update(None, measurement)
    steps = round(cycles * reference.period / dt)
    rows: list[tuple] = []
    force_plans: list[np.ndarray | None] = []
    apexes, touchdown_errors = [], []
    highest, since_touchdown, fell = -np.inf, 0, False
    wall_start = time.perf_counter()
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with log_path.open("w", newline="", buffering=1) as handle:
        writer = csv.writer(handle)
        writer.writerow(LOG_FIELDS)
        bar = tqdm(
            total=steps,
            desc=f"{controller.name} closed loop",
            unit="step",
            disable=not progress,
            mininterval=0.5,
        )
        for k in range(steps):
            out = controller.step(state, clock)
            force_plans.append(out.force_plan)
            actual = truth()
            row = (
                measurement.time,
                clock.time,
                actual.z,
                actual.zdot,
                out.z_ref,
                out.zdot_ref,
                out.thrust,
                int(measurement.contact),
                actual.leg_force,
                state.force,
                predicted_force(force_plans, k, FORCE_LOOKAHEAD),
                out.sequence.value if out.sequence else "",
                out.status,
                int(out.fallback),
                out.solve_time * 1e3,
            )
            writer.writerow(row)
            rows.append(row)
            highest = max(highest, actual.z)
            plant.step(out.thrust)
            raw = plant.observe()
            measurement = dataclasses.replace(raw, time=raw.time - start_time)
            state = estimator.update(out.thrust, measurement)
            height = touchdown_height if measurement.contact else liftoff_height
            lag = event_lag(height, state.z, state.zdot, dt)  # the estimate: finite on dropouts
            cycle_time_before = clock.time + dt - lag
            event = clock.advance(measurement.contact, lag)
            since_touchdown += 1
            if event == "touchdown":
                touchdown_errors.append(abs(cycle_time_before - reference.touchdown_time))
                if clock.touchdowns > 1:
                    apexes.append(highest)
                since_touchdown = 0
            if event == "liftoff":
                highest = -np.inf
            bar.update()
            if bar.n % 100 == 0:
                elapsed = time.perf_counter() - wall_start
                bar.set_postfix(rtf=f"{measurement.time / max(elapsed, 1e-9):.2f}", refresh=False)
            if since_touchdown * dt > 3 * reference.period or actual.z < robot.foot_radius:
                fell = True
                break
        bar.close()
    wall = time.perf_counter() - wall_start
    samples = {name: np.array([row[i] for row in rows]) for i, name in enumerate(LOG_FIELDS)}
    step_ms = samples["step_ms"].astype(float)
    height_error = samples["z"] - samples["z_ref"]
    in_contact = samples["contact"].astype(bool)
    metrics = {
        "controller": controller.name,
        "cycles": cycles,
        "height_rmse_m": rms(height_error),
        "height_rmse_stance_m": rms(height_error[in_contact]),
        "height_rmse_flight_m": rms(height_error[~in_contact]),
        "ground_force_prediction_rmse_n": ground_force_prediction_rmse(
            force_plans, samples["force_true"].astype(float), in_contact
        ),
        "velocity_rmse_mps": rms(samples["zdot"] - samples["zdot_ref"]),
        "apex_error_m": float(np.mean(np.abs(np.array(apexes) - apex))) if apexes else float("nan"),
        "touchdown_timing_error_s": (
            float(np.mean(touchdown_errors)) if touchdown_errors else float("nan")
        ),
        "fallbacks": int(controller.fallbacks),
        "solve_ms": percentiles(step_ms),
        "touchdowns": clock.touchdowns,
        "fell": fell,
        "real_time_factor": float(samples["time"][-1] / wall) if wall > 0 else float("nan"),
    }
    return RunResult(controller.name, metrics, log_path, samples)
