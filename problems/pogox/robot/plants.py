"""Where a PogoX closed loop runs: MuJoCo directly, or over PX4/MAVLink.

* ``mujoco``: the MuJoCo plant stepped directly, as fast as it computes.
* ``px4-loopback``: the same MuJoCo plant as the physics core of the
  :class:`~hybrid_deepc.plants.px4.LoopbackAutopilot`, driven by the
  :class:`~hybrid_deepc.plants.px4.Px4Plant` adapter through real MAVLink
  packets on 127.0.0.1, in real time. The core is held at the plan apex until
  it is armed in OFFBOARD (``hold_until_offboard``: held by hand), then hovers
  on the thrust streamed until the first controlled step.
* ``px4``: a PX4 vehicle (or SITL) at a MAVLink connection string. It must be
  hovering at the plan apex when the loop takes over.

Over PX4 the controller sees only telemetry: height and velocity from
LOCAL_POSITION_NED, the accelerometer from HIGHRES_IMU, and contact and leg
compression from the downward range sensor (DISTANCE_SENSOR, whole
centimetres) through a :class:`~hybrid_deepc.plants.px4.RangeContactModel`
whose touchdown range is the robot's geometry. The adapter paces the loop at
the control period; :meth:`PlantSession.report` gives the setpoint rate and
the missed deadlines of the run.

Ground truth over the loopback is the core's at the physics tick the newest
measurement came from (:class:`TickTruth`), so that the logged truth and the
measurement describe the same instant, as in the direct run; the core's
current state would be up to a tick (at 3 m/s, 15 mm) newer, by an amount
that depends on the phase between the two real-time loops.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from hybrid_deepc.plants.base import GroundTruth, SteppedPlant
from hybrid_deepc.plants.mujoco import MeasurementNoise, MujocoPlant
from hybrid_deepc.plants.px4 import (
    LoopbackAutopilot,
    LoopbackConfig,
    Px4Config,
    Px4Plant,
    RangeContactModel,
    ThrustModel,
    loopback_plant,
)
from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrain_change import TerrainChange, TerrainSwitchingPlant
from problems.pogox.robot.terrains import Terrain
from problems.pogox.types import ApexHook, PogoXError, TruthSource

#: Plant kinds of :func:`open_plant`.
PLANTS = ("mujoco", "px4-loopback", "px4")

#: PX4 SITL's offboard API port, where the adapter listens by default.
DEFAULT_CONNECTION = "udpin:0.0.0.0:14540"

#: Contact as soon as the range reads below the touchdown range. Exact without noise, since
#: ``RobotParams.touchdown_range`` lies midway between two centimetre readings.
CONTACT_THRESHOLD_M = 0.0


@dataclass(frozen=True)
class MeasuredTruth:
    """The truth source of a plant without ground truth (a real vehicle).

    Height and velocity are the plant's measurement; the forces and the
    terrain deflection are unknown (NaN).
    """

    plant: SteppedPlant

    def __call__(self) -> GroundTruth:
        """The newest measurement as :class:`GroundTruth` (forces NaN)."""
        m = self.plant.observe()
        return GroundTruth(m.time, m.scalar("z"), m.scalar("zdot"), math.nan, math.nan, math.nan)


def thrust_model(robot: RobotParams, sim: SimulationParams) -> ThrustModel:
    """Normalised thrust 1.0 = the robot's maximum thrust, linear (PX4 linearises)."""
    return ThrustModel(robot.thrust_max(sim.gravity))


def px4_config(
    robot: RobotParams,
    sim: SimulationParams,
    connection: str = DEFAULT_CONNECTION,
    **overrides: Any,
) -> Px4Config:
    """The adapter settings for PogoX.

    Control and telemetry at the control rate ``1 / sim.dt``, thrust 0 to
    ``robot.thrust_max``, the hover thrust (N) streamed from the pre-stream
    until the first step, contact from the range sensor at
    ``robot.touchdown_range``. ``overrides`` replace any :class:`Px4Config` field.
    """
    settings: dict[str, Any] = {
        "thrust_model": thrust_model(robot, sim),
        "connection": connection,
        "dt": sim.dt,
        "telemetry_rate_hz": 1.0 / sim.dt,
        "initial_thrust_n": robot.mass * sim.gravity,
        "contact_model": RangeContactModel(robot.touchdown_range, CONTACT_THRESHOLD_M),
    }
    return Px4Config(**(settings | overrides))


def loopback_config(robot: RobotParams, sim: SimulationParams, apex: float) -> LoopbackConfig:
    """The loopback autopilot for PogoX: core held at ``apex`` (m) until armed in OFFBOARD."""
    return LoopbackConfig(
        thrust_model=thrust_model(robot, sim), initial_height_m=apex, hold_until_offboard=True
    )


class TickTruth:
    """The loopback core's ground truth per physics tick, looked up by sample time.

    Its :meth:`record` is the autopilot's ``on_tick``. Only the newest
    ``history`` ticks are kept.

    Parameters
    ----------
    core : MujocoPlant
        The loopback's physics core.
    history : int
        Ticks kept.
    """

    def __init__(self, core: MujocoPlant, history: int = 64) -> None:
        self._core = core
        self._ticks: deque[tuple[float, GroundTruth]] = deque(maxlen=history)

    def record(self, boot_time: float) -> None:
        """Keep the core's ground truth at the tick of time ``boot_time`` (s since boot)."""
        self._ticks.append((boot_time, self._core.ground_truth()))

    def at(self, boot_time: float) -> GroundTruth:
        """The ground truth of the tick nearest ``boot_time`` (s since boot).

        The core's current one before the first tick is recorded.
        """
        ticks = list(self._ticks)  # one C-level copy: safe against the recording thread
        if not ticks:
            return self._core.ground_truth()
        return min(ticks, key=lambda tick: abs(tick[0] - boot_time))[1]


@dataclass
class LinkReport:
    """Real-time counters of one run over PX4, from :meth:`start` to the call.

    Parameters
    ----------
    plant : Px4Plant
    autopilot : LoopbackAutopilot or None
        The loopback autopilot, whose received setpoints are counted; None on a
        vehicle (then the setpoints sent are counted).
    """

    plant: Px4Plant
    autopilot: LoopbackAutopilot | None = None
    _start: tuple[float, int] = field(default=(0.0, 0), init=False)

    def _setpoints(self) -> int:
        if self.autopilot is not None:
            return self.autopilot.stats.setpoints
        return self.plant.stats.setpoints_sent

    def start(self) -> None:
        """Engage the vehicle (pre-stream, OFFBOARD, arm) and start counting."""
        self.plant.reset()
        self._start = (time.monotonic(), self._setpoints())

    def __call__(self) -> dict[str, object]:
        """The counters since :meth:`start`, as run metrics.

        ``setpoint_rate_hz`` (setpoints received by the loopback, or sent to a
        vehicle, per second), ``missed_deadlines``, ``overruns``,
        ``thrust_clamped``; over the loopback also ``max_setpoint_gap_s`` and
        ``physics_skipped_ticks``.
        """
        started, setpoints = self._start
        elapsed = time.monotonic() - started
        stats = self.plant.stats
        report: dict[str, object] = {
            "setpoint_rate_hz": (self._setpoints() - setpoints) / elapsed,
            "missed_deadlines": stats.missed_deadlines,
            "overruns": stats.overruns,
            "thrust_clamped": stats.thrust_clamped,
        }
        if self.autopilot is not None:
            pilot = self.autopilot.stats
            report |= {
                "max_setpoint_gap_s": pilot.max_setpoint_gap_s,
                "physics_skipped_ticks": pilot.skipped_ticks,
            }
        return report


@dataclass(frozen=True)
class PlantSession:
    """A plant ready for :func:`~problems.pogox.control.loop.run_closed_loop`.

    Attributes
    ----------
    plant : SteppedPlant
        What the loop drives.
    truth : TruthSource
        Ground truth for the log.
    simulator : object or None
        The simulated robot (``ground_truth()``), for the oracle estimator; None
        on a vehicle.
    report : callable
        Extra metrics of the run (empty for MuJoCo; :class:`LinkReport` over PX4).
    apex_hooks : tuple of ApexHook
        The loop's apex hooks of the scenario (the terrain change; empty without one).
    """

    plant: SteppedPlant
    truth: TruthSource
    simulator: Any | None
    report: Callable[[], dict[str, object]]
    apex_hooks: tuple[ApexHook, ...] = ()


@contextmanager
def open_plant(
    kind: str,
    robot: RobotParams,
    true_robot: RobotParams,
    terrain: Terrain,
    sim: SimulationParams,
    apex: float,
    px4: Px4Config | None = None,
    loopback: LoopbackConfig | None = None,
    noise: MeasurementNoise | None = None,
    terrain_change: TerrainChange | None = None,
) -> Iterator[PlantSession]:
    """Open the plant ``kind`` (one of :data:`PLANTS`); over PX4, engaged and at ``apex``.

    Parameters
    ----------
    kind : str
    robot : RobotParams
        The controller's model (thrust scaling, contact geometry).
    true_robot : RobotParams
        The simulated robot (``mujoco``, ``px4-loopback``).
    terrain : Terrain
        The simulated terrain.
    sim : SimulationParams
    apex : float
        Start height (m) of the simulated robot.
    px4 : Px4Config, optional
        Adapter settings; default :func:`px4_config` (its connection is
        replaced for ``px4-loopback``).
    loopback : LoopbackConfig, optional
        Loopback autopilot settings; default :func:`loopback_config` at ``apex``.
    noise : MeasurementNoise, optional
        Sensor noise of the simulated robot (``mujoco``, ``px4-loopback``).
    terrain_change : TerrainChange, optional
        The terrain changes at an apex (``mujoco`` only): the plant is a
        :class:`~problems.pogox.robot.terrain_change.TerrainSwitchingPlant`
        and the session's ``apex_hooks`` make the change.

    Raises
    ------
    PogoXError
        Unknown kind, a terrain the range sensor cannot see over PX4, or a
        terrain change on a plant other than ``mujoco``.
    hybrid_deepc.plants.PlantError
        The PX4 link failed (e.g. :class:`~hybrid_deepc.plants.px4.MessageTimeout`
        naming the PX4 HEARTBEAT when nothing answers).
    """
    if kind not in PLANTS:
        raise PogoXError(f"unknown plant '{kind}'; choose one of {', '.join(PLANTS)}")
    px4 = px4 or px4_config(robot, sim)
    if terrain_change is not None and kind != "mujoco":
        raise PogoXError(f"the terrain can change during a run on --plant mujoco only, not {kind}")
    if kind == "mujoco" and terrain_change is not None:
        with TerrainSwitchingPlant(true_robot, terrain, sim, noise) as switching:
            hooks = (terrain_change.hook(switching),)
            yield PlantSession(switching, switching.ground_truth, switching, dict, hooks)
    elif kind == "mujoco":
        with make_plant(true_robot, terrain, sim, noise) as plant:
            yield PlantSession(plant, plant.ground_truth, plant, dict)
    elif kind == "px4-loopback":
        if not terrain.mjcf(sim).range_visible:
            raise PogoXError(
                f"terrain '{terrain.name}' is invisible to MuJoCo's rangefinder (it intersects "
                "geoms only), so there is no contact over PX4; use rigid or mattress"
            )
        loopback = loopback or loopback_config(robot, sim, apex)
        with make_plant(true_robot, terrain, sim, noise) as core:
            ticks = TickTruth(core)
            with loopback_plant(core, loopback, px4, ticks.record) as (plant, pilot):
                report = LinkReport(plant, pilot)
                report.start()
                yield PlantSession(plant, lambda: ticks.at(plant.observe().time), core, report)
    else:
        with Px4Plant(px4) as plant:
            report = LinkReport(plant)
            report.start()
            yield PlantSession(plant, MeasuredTruth(plant), None, report)
