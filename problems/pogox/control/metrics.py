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
* ``solve_ms``: controller step time (p50, p95, max) in milliseconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hybrid_deepc.timing import percentiles

#: How far ahead (steps) the logged ``force_predicted`` was predicted: the
#: controller's prediction, made this many steps earlier, of the leg force at
#: the logged step (NaN where there is none, or it was a flight step).
FORCE_LOOKAHEAD = 10


def rms(values: np.ndarray) -> float:
    """Root mean square of ``values``; NaN when empty."""
    return float(np.sqrt(np.mean(np.square(values)))) if values.size else float("nan")


def ground_force_prediction_rmse(
    plans: Sequence[np.ndarray | None], force: np.ndarray, contact: np.ndarray
) -> float:
    """RMS error (N) of a controller's ground-force predictions against the forces that came.

    Parameters
    ----------
    plans : sequence of numpy.ndarray or None, length K
        Per step ``k`` the predicted leg force of the steps ``k .. k + N - 1``
        (:attr:`~problems.pogox.types.ControlStep.force_plan`: NaN where the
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


def score(
    samples: dict[str, np.ndarray],
    force_plans: Sequence[np.ndarray | None],
    events: HopEvents,
    apex: float,
) -> dict[str, object]:
    """The tracking metrics of the module docstring (``fallbacks`` aside) from a run's log.

    Parameters
    ----------
    samples : dict of str to numpy.ndarray
        The log's columns (:meth:`~problems.pogox.control.recorder.RunRecorder.samples`).
    force_plans : sequence of numpy.ndarray or None
        The controller's force plan of each step.
    events : HopEvents
    apex : float
        The plan's apex height (m).
    """
    step_ms = samples["step_ms"].astype(float)
    height_error = samples["z"] - samples["z_ref"]
    in_contact = samples["contact"].astype(bool)
    apexes, touchdown_errors = events.apexes, events.touchdown_errors
    return {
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
        "solve_ms": percentiles(step_ms),
    }
