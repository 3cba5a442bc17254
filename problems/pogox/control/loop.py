"""Closed-loop runs of PogoX controllers on a plant, with a log written as the run goes.

Every controller tracks the same periodic hop plan through the same
:class:`~problems.pogox.control.schedule.HopClock` (event-synchronised plan time), so
their tracking errors are measured against the same reference:

The metrics are those of :mod:`problems.pogox.control.metrics`, accumulated
as the run goes; the log is written row by row
(:mod:`problems.pogox.control.recorder`) and read back only when asked
(:attr:`RunResult.samples`), so the loop's memory does not grow with the run
(but for 8 bytes a step of step times).

Real-time hygiene: the garbage collector is frozen after setup and off during
the loop, collecting once a hop at the apex
(:class:`~hybrid_deepc.realtime.CollectorAtSafePoints`); the metrics carry
the resident memory at the start and end of the loop (``rss_mb``) and the
collections made (``gc``).

Apexes: the loop detects each apex (the estimated velocity turning
downward in flight); the apex that ends a hop starts the next cycle (cycle 0
starts at the run's first apex), so ``height_rmse_by_cycle_m`` holds the
height RMSE of each hop, apex to apex (``steps_by_cycle`` their steps; the few
steps after the last counted apex belong to the last cycle). At each apex the
loop calls its ``apex_hooks`` with the cycle starting (a scenario changing the
terrain, :mod:`problems.pogox.robot.terrain_change`) and then lets the
controller's :class:`~problems.pogox.types.Adaptation` refresh its model, off
the real-time step; the adaptation is fed every step's estimate after the
controller's step. When the adaptation has a new plan (a re-plan), the loop
tracks it from that apex on: the hop clock restarts at its cycle time 0 with
its event times, the touchdown and liftoff counts going on, and the cycles
left run at the new plan's period. The adaptation's
counts and the times of its sample updates and refreshes are the run's
``adaptation`` metrics.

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
import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.plants.base import GroundTruth, SteppedPlant
from hybrid_deepc.realtime import CollectorAtSafePoints, resident_mb
from hybrid_deepc.timing import tail_percentiles
from problems.pogox.control.metrics import RunScore
from problems.pogox.control.recorder import LogRow, RunRecorder, read_log
from problems.pogox.control.schedule import HopClock, event_lag, plan_apex
from problems.pogox.robot.params import RobotParams
from problems.pogox.types import (
    Adaptation,
    ApexHook,
    Controller,
    ControlStep,
    EstimatedState,
    PogoXError,
    Record,
    StateEstimator,
    TrackedHop,
    TruthSource,
    VerticalMeasurement,
)


@dataclass
class RunResult:
    """Metrics, the controller's step times and where the log went.

    Attributes
    ----------
    controller : str
    metrics : dict
    log_path : pathlib.Path
    step_ms : numpy.ndarray, shape (steps,)
        Controller step time of each step (ms).
    plans : tuple of (float, TrackedHop)
        Each plan tracked and the plant time (s) from which it was: the
        reference given at 0, then each re-plan from the apex it was taken
        at (log rows at or after that time track it). Empty when not recorded.
    """

    controller: str
    metrics: Record
    log_path: Path
    step_ms: np.ndarray = field(repr=False)
    plans: tuple[tuple[float, TrackedHop], ...] = field(default=(), repr=False)

    @functools.cached_property
    def samples(self) -> dict[str, np.ndarray]:
        """The log's columns, read back from :attr:`log_path` (:func:`read_log`)."""
        return read_log(self.log_path)


def run_closed_loop(
    controller: Controller,
    plant: SteppedPlant,
    estimator: StateEstimator,
    reference: TrackedHop,
    robot: RobotParams,
    cycles: int,
    log_path: Path,
    progress: bool = True,
    truth: TruthSource | None = None,
    seed: int | None = None,
    apex_hooks: Sequence[ApexHook] = (),
    adaptation: Adaptation | None = None,
) -> RunResult:
    """Run ``cycles`` plan periods from the plan's apex at rest; see the module docstring.

    Parameters
    ----------
    controller : Controller
    plant : SteppedPlant
        ``plant.reset({"z": apex})`` starts it (a real vehicle, or the loopback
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
    apex_hooks : sequence of ApexHook
        Called at each apex with the cycle it starts (1, 2, ...), before the
        adaptation refreshes.
    adaptation : Adaptation, optional
        The controller's online model adaptation: fed every step's estimate,
        refreshed at each apex.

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
    measurement = VerticalMeasurement.of(plant.reset({"z": apex}, seed=seed))
    start_time = measurement.time
    measurement = dataclasses.replace(measurement, time=0.0)
    clock.reset(0.0, measurement.contact)
    state = estimator.update(None, measurement)
    steps = round(cycles * reference.period / dt)
    score = RunScore(steps, reference.touchdown_time, cycles)
    timing = AdaptationTiming(steps)
    since_touchdown, fell, rising, cycle = 0, False, False, 0
    plans = [(0.0, reference)]
    rss_start = resident_mb()
    wall_start = time.perf_counter()
    with (
        RunRecorder(log_path) as recorder,
        _progress_bar(steps, controller.name, progress) as bar,
        CollectorAtSafePoints() as collector,
    ):
        step = 0
        while step < steps:
            step += 1
            out = controller.step(state, clock)
            actual = truth()
            predicted = score.forces.step(out.force_plan, actual.leg_force, measurement.contact)
            row = log_row(measurement, clock.time, actual, out, state, predicted)
            recorder.add(row)
            score.add(row)
            plant.step(out.thrust)
            raw = VerticalMeasurement.of(plant.observe())
            measurement = dataclasses.replace(raw, time=raw.time - start_time)
            state = estimator.update(out.thrust, measurement)
            if adaptation is not None:
                timing.sample(adaptation, state)
            event, cycle_time_before = advance_clock(clock, measurement.contact, state, guards)
            score.events.event(event, cycle_time_before, clock.touchdowns)
            since_touchdown = 0 if event == "touchdown" else since_touchdown + 1
            _show_progress(bar, measurement.time, wall_start)
            if rising and state.zdot <= 0.0 and not measurement.contact:
                cycle += 1  # the apex: the most slack of the hop
                score.next_cycle()
                for hook in apex_hooks:
                    hook(cycle)
                if adaptation is not None:
                    timing.refresh(adaptation)
                    if (replanned := adaptation.new_reference()) is not None:
                        reference = replanned
                        plans.append((measurement.time, reference))
                        clock.retime(reference)
                        guards, _ = reference.state_at(
                            np.array([reference.touchdown_time, reference.liftoff_time])
                        )
                        score.events.touchdown_time = reference.touchdown_time
                        steps = step + round((cycles - cycle) * reference.period / dt)
                        score.reserve(steps)
                        timing.reserve(steps)
                        bar.total = steps
                collector.collect()
            rising = state.zdot > 0.0 and not measurement.contact
            if since_touchdown * dt > 3 * reference.period or actual.z < robot.foot_radius:
                fell = True
                break
    wall = time.perf_counter() - wall_start
    metrics = (
        {"controller": controller.name, "cycles": cycles}
        | score.metrics(apex, dt * 1e3)
        | {
            "fallbacks": int(controller.fallbacks),
            "touchdowns": clock.touchdowns,
            "fell": fell,
            "real_time_factor": float(measurement.time / wall) if wall > 0 else float("nan"),
            "rss_mb": {"start": rss_start, "end": resident_mb()},
            "gc": {
                "generation": collector.generation,
                "collections": collector.collections,
                "longest_ms": collector.longest_ms,
            },
        }
    )
    if adaptation is not None:
        metrics["adaptation"] = adaptation.report() | timing.metrics()
    return RunResult(controller.name, metrics, log_path, score.step_ms.copy(), tuple(plans))


class AdaptationTiming:
    """Wall times of an adaptation's sample updates (one a step) and refreshes (one an apex).

    Parameters
    ----------
    steps : int
        The steps the run plans to make (the sample times are preallocated).
    """

    def __init__(self, steps: int) -> None:
        self._sample_ms = np.empty(steps)
        self._samples = 0
        self._refresh_ms: list[float] = []

    def reserve(self, steps: int) -> None:
        """Room for ``steps`` sample times in all (the run's length changed)."""
        if steps > self._sample_ms.size:
            self._sample_ms = np.resize(self._sample_ms, steps)

    def sample(self, adaptation: Adaptation, state: EstimatedState) -> None:
        """Feed ``state`` to ``adaptation``, timed."""
        start = time.perf_counter()
        adaptation.add_sample(state)
        self._sample_ms[self._samples] = (time.perf_counter() - start) * 1e3
        self._samples += 1

    def refresh(self, adaptation: Adaptation) -> None:
        """Let ``adaptation`` refresh its model, timed."""
        start = time.perf_counter()
        adaptation.refresh()
        self._refresh_ms.append((time.perf_counter() - start) * 1e3)

    def metrics(self) -> dict[str, object]:
        """``sample_ms`` and ``refresh_ms``: percentiles of the times (ms); None if none."""
        times: dict[str, FloatArray] = {
            "sample_ms": self._sample_ms[: self._samples],
            "refresh_ms": np.asarray(self._refresh_ms),
        }
        return {
            name: tail_percentiles(values) if len(values) else None
            for name, values in times.items()
        }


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


def _simulator_truth(plant: SteppedPlant) -> TruthSource:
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
    measurement: VerticalMeasurement,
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
