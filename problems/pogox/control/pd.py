"""PD height controller with hand-crafted height trajectories (thesis section 2.4.2).

For data collection the thesis tracks hand-crafted height trajectories with a
PD controller instead of an energy controller. Here each hop follows a
reference built from the measured contact events:

* **ascent** (from liftoff): the ballistic arc, under the reference gravity
  ``g_ref``, that leaves the liftoff height ``z_lo`` and peaks at the target
  apex ``h``: ``z_ref = h - g_ref / 2 (t - t_apex)^2`` with
  ``t_apex = t_lo + sqrt(2 (h - z_lo) / g_ref)``;
* **descent** (from the measured apex, ``zdot`` crossing zero): the ballistic
  arc from that apex at rest;
* **stance** (from touchdown at ``z_td``, ``v_td < 0``): half a period of a
  spring-mass bounce, ``z_ref = z_td + (v_td / w) sin(w tau)``, then a
  constant rise at ``-v_td`` if the contact lasts longer.

The thrust is ``u = u_nom + kp (z_ref - z) + kd (zdot_ref - zdot)``, clipped
to the thrust bounds, with stance gains in stance. The nominal thrust
``u_nom = m (g - g_ref)`` makes the reference arcs feasible with margin both
ways: the controller can brake (down to ``thrust_min``) as well as push.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass

import numpy as np

from problems.pogox.control.schedule import HopClock, plan_apex
from problems.pogox.types import (
    ControlStep,
    EstimatedState,
    PogoXError,
    TrackedHop,
    VerticalMeasurement,
)


class Phase(enum.IntEnum):
    """Hop phase as detected from the measurements (stored as integers in datasets)."""

    DESCENT = 0
    STANCE = 1
    ASCENT = 2


@dataclass(frozen=True)
class PDGains:
    """Gains and reference shape of the PD height controller.

    Attributes
    ----------
    kp, kd : float
        Flight gains (N/m, N s/m).
    stance_kp, stance_kd : float
        Stance gains (N/m, N s/m).
    reference_gravity_ratio : float
        ``g_ref / g`` of the reference arcs, in (0, 1].
    stance_frequency : float
        ``w`` of the stance reference (rad/s).
    """

    kp: float = 150.0
    kd: float = 25.0
    stance_kp: float = 30.0
    stance_kd: float = 3.0
    reference_gravity_ratio: float = 0.8
    stance_frequency: float = 25.0


@dataclass(frozen=True)
class ControlOutput:
    """One step of the controller.

    Attributes
    ----------
    thrust : float
        Clipped thrust command (N).
    z_ref, zdot_ref : float
        Reference height (m) and velocity (m/s).
    phase : Phase
        Phase after processing the measurement.
    apex : bool
        True at the step where the apex (end of an ascent) was detected.
    """

    thrust: float
    z_ref: float
    zdot_ref: float
    phase: Phase
    apex: bool


class PDHeightController:
    """Event-driven PD tracking of hand-crafted hop trajectories.

    Parameters
    ----------
    gains : PDGains
    mass : float
        Total robot mass (kg).
    gravity : float
        Gravitational acceleration (m/s^2).
    thrust_limits : tuple of float
        ``(thrust_min, thrust_max)`` (N).
    """

    def __init__(
        self,
        gains: PDGains,
        mass: float,
        gravity: float,
        thrust_limits: tuple[float, float],
    ) -> None:
        if not 0 < gains.reference_gravity_ratio <= 1:
            raise PogoXError(
                f"reference_gravity_ratio must be in (0, 1], got {gains.reference_gravity_ratio}"
            )
        self.gains = gains
        self.g_ref = gains.reference_gravity_ratio * gravity
        self.u_nominal = mass * (gravity - self.g_ref)
        self.thrust_limits = thrust_limits
        self.target = 0.0
        self.phase = Phase.DESCENT
        self._anchor = (0.0, 0.0, 0.0)  # (t0, z0, v0) of the current reference piece

    def reset(self, measurement: VerticalMeasurement, target: float) -> None:
        """Start in descent from the measured state, aiming the next apex at ``target`` (m)."""
        self.phase = Phase.DESCENT
        self._anchor = (measurement.time, measurement.z, min(measurement.zdot, 0.0))
        self.set_target(target)

    def set_target(self, target: float) -> None:
        """Set the apex height (m) the next ascent aims at."""
        if not np.isfinite(target):
            raise PogoXError(f"apex target must be finite, got {target}")
        self.target = float(target)

    def update(self, measurement: VerticalMeasurement) -> ControlOutput:
        """Process one measurement: detect events, build the reference, compute the thrust."""
        t, z, zdot = measurement.time, measurement.z, measurement.zdot
        apex = False
        if self.phase == Phase.DESCENT and measurement.contact:
            self.phase = Phase.STANCE
            self._anchor = (t, z, min(zdot, 0.0))
        elif self.phase == Phase.STANCE and not measurement.contact and zdot > 0:
            self.phase = Phase.ASCENT
            rise = max(self.target - z, 0.0)
            self._anchor = (t, z, float(np.sqrt(2.0 * self.g_ref * rise)))
        elif self.phase == Phase.ASCENT and zdot <= 0:
            self.phase = Phase.DESCENT
            self._anchor = (t, z, 0.0)
            apex = True
        z_ref, zdot_ref = self._reference(t)
        if self.phase == Phase.STANCE:
            kp, kd = self.gains.stance_kp, self.gains.stance_kd
        else:
            kp, kd = self.gains.kp, self.gains.kd
        thrust = self.u_nominal + kp * (z_ref - z) + kd * (zdot_ref - zdot)
        thrust = float(np.clip(thrust, *self.thrust_limits))
        return ControlOutput(thrust, z_ref, zdot_ref, self.phase, apex)

    def _reference(self, t: float) -> tuple[float, float]:
        t0, z0, v0 = self._anchor
        tau = t - t0
        if self.phase != Phase.STANCE:
            return z0 + v0 * tau - 0.5 * self.g_ref * tau**2, v0 - self.g_ref * tau
        w = self.gains.stance_frequency
        half = np.pi / w
        if tau <= half:
            return z0 + v0 / w * np.sin(w * tau), v0 * np.cos(w * tau)
        return z0 - v0 * (tau - half), -v0


def height_schedule(
    cycles: int,
    low: float,
    high: float,
    step: float = 0.1,
    jitter: float = 0.0,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Hand-crafted apex-height schedule: ascending levels, each held for a block of cycles.

    The levels are ``low, low + step, ..., high``; the cycles are split into
    consecutive blocks of (nearly) equal size, one per level, so every level
    is visited (at least one cycle per level is needed). Each cycle's target
    is its level plus a uniform jitter in ``[-jitter, jitter]``.

    Parameters
    ----------
    cycles : int
        Number of hop cycles (>= 1).
    low, high : float
        Lowest and highest level (m), ``low <= high``.
    step : float
        Level spacing (m).
    jitter : float
        Half width of the per-cycle jitter (m).
    rng : numpy.random.Generator, optional
        Source of the jitter (needed when ``jitter > 0``).

    Returns
    -------
    levels, targets : numpy.ndarray, shape (cycles,)
        Level and target apex height of each cycle (m).
    """
    if cycles < 1:
        raise PogoXError(f"need at least one cycle, got {cycles}")
    if not (np.isfinite(low) and np.isfinite(high) and low <= high):
        raise PogoXError(f"height range must satisfy low <= high, got {low}:{high}")
    if not step > 0:
        raise PogoXError(f"height step must be positive, got {step}")
    count = int(np.floor((high - low) / step + 1e-9)) + 1
    if cycles < count:
        raise PogoXError(
            f"{cycles} cycles cannot visit the {count} height levels {low}:{high} m in steps of "
            f"{step} m; collect at least {count} cycles or use a larger step"
        )
    grid = np.round(low + step * np.arange(count), 9)
    blocks = np.array_split(np.arange(cycles), count)
    levels = np.concatenate(
        [np.full(block.size, level) for block, level in zip(blocks, grid, strict=True)]
    )
    noise = np.zeros(cycles)
    if jitter > 0:
        if rng is None:
            raise PogoXError("a random generator is needed for a jittered height schedule")
        noise = rng.uniform(-jitter, jitter, cycles)
    return levels, levels + noise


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
        measurement = VerticalMeasurement(state.time, state.z, state.zdot, state.contact, 0.0, 0.0)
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
