"""Scores of a closed-loop run against the plan it tracked.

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
* ``solve_ms``: controller step time (p50, p95, p99, p99.9, max) in
  milliseconds; ``step_ms_first_tenth`` and ``step_ms_last_tenth`` the same
  over the first and last tenth of the steps (a slowdown over a long run);
  ``steps_over_period`` the steps longer than the control period;
* ``steps``, ``nonfinite_steps``: steps made, and those with a non-finite
  thrust, true state or force estimate;
* ``height_rmse_by_cycle_m``, ``steps_by_cycle``: the height RMS and the
  steps of each cycle, as the loop delimits them (:meth:`RunScore.next_cycle`).

:class:`RunScore` accumulates all of them step by step (running sums, the
force plans only while they still predict a coming step), so a run's memory
does not grow with its length but for its step times (8 bytes a step).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hybrid_deepc.timing import tail_percentiles
from problems.pogox.control.recorder import LogRow
from problems.pogox.types import Record

#: How far ahead (steps) the logged ``force_predicted`` was predicted: the
#: controller's prediction, made this many steps earlier, of the leg force at
#: the logged step (NaN where there is none, or it was a flight step).
FORCE_LOOKAHEAD = 10


def rms(values: np.ndarray) -> float:
    """Root mean square of ``values``; NaN when empty."""
    return float(np.sqrt(np.mean(np.square(values)))) if values.size else float("nan")


@dataclass
class RunningRms:
    """Root mean square of a stream of values, in constant memory."""

    total: float = 0.0
    count: int = 0

    def add(self, value: float) -> None:
        """Take one value."""
        self.total += value * value
        self.count += 1

    @property
    def value(self) -> float:
        """The RMS so far; NaN before the first value."""
        return float(np.sqrt(self.total / self.count)) if self.count else float("nan")


class ForcePredictions:
    """The controller's ground-force predictions, scored against the forces that come, as they come.

    Each step's force plan (:attr:`~problems.pogox.types.ControlStep.force_plan`:
    the predicted leg force of the steps ``k .. k + N - 1``, NaN where the
    prediction is in flight, or None) is kept until its last predicted step
    has passed, so memory is bounded by the horizon, not the run.

    Parameters
    ----------
    lookahead : int
        The offset of the prediction :meth:`step` returns (:data:`FORCE_LOOKAHEAD`).
    """

    def __init__(self, lookahead: int = FORCE_LOOKAHEAD) -> None:
        self.lookahead = lookahead
        self.error = RunningRms()
        self._plans: list[tuple[int, np.ndarray]] = []
        self._step = 0

    def step(self, plan: np.ndarray | None, force: float, contact: bool) -> float:
        """Take one step: its force plan, its true leg force (N; NaN if unknown) and contact.

        Every pair (plan made at step ``m``, this step ``k = m + j``) where the
        plan predicts a ground step, the robot is in contact and the force is
        known adds ``plan[j] - force`` to :attr:`error`.

        Returns
        -------
        float
            The force predicted for this step by the plan made ``lookahead``
            steps before it (N); NaN when that step made none, it is shorter,
            or it put this step in flight.
        """
        k = self._step
        if plan is not None and plan.size:
            self._plans.append((k, plan))
        predicted = float("nan")
        for made, values in self._plans:
            offset = k - made
            value = float(values[offset])
            if offset == self.lookahead:
                predicted = value
            if contact and np.isfinite(value) and np.isfinite(force):
                self.error.add(value - force)
        self._plans = [(made, values) for made, values in self._plans if made + values.size > k + 1]
        self._step += 1
        return predicted


@dataclass
class HopEvents:
    """The apexes and touchdown timing of a run, from its heights and the clock's events.

    Parameters
    ----------
    touchdown_time : float
        The plan's touchdown time (s).

    Attributes
    ----------
    apexes : list of float
        Highest true height between a liftoff and the next touchdown (m), from
        the second touchdown on (the first fall starts at the plan's apex).
    touchdown_errors : list of float
        ``|plan time of the touchdown - touchdown_time|`` per touchdown (s).
    """

    touchdown_time: float
    apexes: list[float] = field(default_factory=list)
    touchdown_errors: list[float] = field(default_factory=list)
    _highest: float = -np.inf

    def height(self, z: float) -> None:
        """Take the true height ``z`` (m) of a step."""
        self._highest = max(self._highest, z)

    def event(self, event: str | None, cycle_time_before: float, touchdowns: int) -> None:
        """Take the clock's event of a step (``"touchdown"``, ``"liftoff"`` or None).

        ``cycle_time_before`` is the plan time at which the event happened (s),
        ``touchdowns`` the clock's touchdown count after it.
        """
        if event == "touchdown":
            self.touchdown_errors.append(abs(cycle_time_before - self.touchdown_time))
            if touchdowns > 1:
                self.apexes.append(self._highest)
        if event == "liftoff":
            self._highest = -np.inf


class RunScore:
    """The metrics of a run, accumulated step by step in memory that does not grow with it.

    Only the step times are kept, in an array preallocated for ``steps`` (8
    bytes a step) for exact percentiles.

    Parameters
    ----------
    steps : int
        The steps the run plans to make.
    touchdown_time : float
        The plan's touchdown time (s).
    cycles : int
        The cycles the run plans to make: steps after the start of the last
        one count in it.
    """

    def __init__(self, steps: int, touchdown_time: float, cycles: int) -> None:
        self.height = RunningRms()
        self.height_by_cycle = [RunningRms()]
        self._cycles = max(1, cycles)
        self.height_stance = RunningRms()
        self.height_flight = RunningRms()
        self.velocity = RunningRms()
        self.forces = ForcePredictions(FORCE_LOOKAHEAD)
        self.events = HopEvents(touchdown_time)
        self._step_ms = np.empty(steps)
        self.steps = 0
        self.nonfinite = 0

    def add(self, row: LogRow) -> None:
        """Take the log row of one step."""
        error = row.z - row.z_ref
        self.height.add(error)
        self.height_by_cycle[-1].add(error)
        (self.height_stance if row.contact else self.height_flight).add(error)
        self.velocity.add(row.zdot - row.zdot_ref)
        self.events.height(row.z)
        if not all(np.isfinite((row.thrust, row.z, row.zdot, row.force_estimate))):
            self.nonfinite += 1
        self._step_ms[self.steps] = row.step_ms
        self.steps += 1

    def reserve(self, steps: int) -> None:
        """Room for ``steps`` step times in all (the run's length changed)."""
        if steps > self._step_ms.size:
            self._step_ms = np.resize(self._step_ms, steps)

    def next_cycle(self) -> None:
        """The next steps belong to a new cycle (until the planned cycles are all begun)."""
        if len(self.height_by_cycle) < self._cycles:
            self.height_by_cycle.append(RunningRms())

    @property
    def step_ms(self) -> np.ndarray:
        """The controller step times so far (ms), shape ``(steps,)``."""
        return self._step_ms[: self.steps]

    def metrics(self, apex: float, period_ms: float) -> Record:
        """The metrics of the module docstring (``fallbacks`` aside) and the step-time record.

        Parameters
        ----------
        apex : float
            The plan's apex height (m).
        period_ms : float
            The control period (ms): steps longer than it are counted.
        """
        apexes, touchdown_errors = self.events.apexes, self.events.touchdown_errors
        step_ms = self.step_ms
        tenth = max(1, step_ms.size // 10)
        return {
            "height_rmse_m": self.height.value,
            "height_rmse_stance_m": self.height_stance.value,
            "height_rmse_flight_m": self.height_flight.value,
            "ground_force_prediction_rmse_n": self.forces.error.value,
            "velocity_rmse_mps": self.velocity.value,
            "apex_error_m": (
                float(np.mean(np.abs(np.array(apexes) - apex))) if apexes else float("nan")
            ),
            "touchdown_timing_error_s": (
                float(np.mean(touchdown_errors)) if touchdown_errors else float("nan")
            ),
            "solve_ms": tail_percentiles(step_ms),
            "steps": int(step_ms.size),
            "steps_over_period": int(np.count_nonzero(step_ms > period_ms)),
            "step_ms_first_tenth": tail_percentiles(step_ms[:tenth]),
            "step_ms_last_tenth": tail_percentiles(step_ms[-tenth:]),
            "nonfinite_steps": self.nonfinite,
            "height_rmse_by_cycle_m": [cycle.value for cycle in self.height_by_cycle],
            "steps_by_cycle": [cycle.count for cycle in self.height_by_cycle],
        }
