"""A PX4-like MAVLink autopilot over UDP on loopback, with any plant as its physics core.

For tests and demos of :class:`~hybrid_deepc.plants.px4.Px4Plant` without a
vehicle: it speaks real MAVLink 2 (pymavlink, ``common`` dialect) as system 1
component 1, MAV_AUTOPILOT_PX4 and MAV_TYPE_QUADROTOR, and behaves like PX4
where the adapter can tell:

- HEARTBEAT at 1 Hz with PX4's ``custom_mode`` and ``base_mode`` flags;
- a COMMAND_ACK for every COMMAND_LONG addressed to it: SET_MESSAGE_INTERVAL
  (LOCAL_POSITION_NED, ODOMETRY, ATTITUDE, HIGHRES_IMU, DISTANCE_SENSOR; no
  telemetry until requested), DO_SET_MODE, COMPONENT_ARM_DISARM, NAV_LAND;
- OFFBOARD (and arming in OFFBOARD) is refused with
  MAV_RESULT_TEMPORARILY_REJECTED unless SET_ATTITUDE_TARGET has been arriving
  faster than ``offboard_min_rate_hz`` for at least ``offboard_min_duration_s``;
- in OFFBOARD, no setpoint for ``offboard_loss_timeout_s`` (PX4's
  ``COM_OF_LOSS_T``) switches to AUTO.LAND; in AUTO.LAND it disarms as soon as
  the core reports contact (PX4's land detector).

Physics runs in real time (wall clock), not lock-step: the core is stepped
every ``core.dt`` seconds with the newest received thrust held in between
(zero-order hold), as a vehicle would. Telemetry goes out right after the
physics tick that produced it, stamped with that tick's boot time, every
``round(interval / core.dt)`` ticks (every tick at most: a requested rate above
the physics rate gets the physics rate). In OFFBOARD and armed the thrust is
the received normalised thrust through ``thrust_model``; in every other mode
the core gets ``idle_thrust_n``: there is no position or landing controller,
and the commanded attitude is not applied (the cores are 1-D). With
``hold_until_offboard`` the core is not stepped at all until it is first armed
in OFFBOARD: it hangs at its initial state, as if held by hand, so a vehicle
that cannot hover by itself (PogoX at the apex of its hop) survives the
adapter's pre-stream and mode switch.

The physics core is any object with the :class:`~hybrid_deepc.plants.Plant`
methods ``reset(z0)``, ``step(u)``, ``observe()`` and attribute ``dt``, e.g.
:class:`~hybrid_deepc.plants.point_mass.VerticalPointMass` or the PogoX
MuJoCo plant. Its measurement is published as LOCAL_POSITION_NED and
ODOMETRY (NED, origin at the nominal ground), ATTITUDE, HIGHRES_IMU (specific
force in the body frame) and DISTANCE_SENSOR (its ``range_m``, when not None).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from types import TracebackType
from typing import Any, Protocol, Self

from hybrid_deepc.plants.base import Measurement, PlantError
from hybrid_deepc.plants.px4.frames import (
    conjugate,
    quaternion_to_euler,
    quaternion_zup_to_ned,
    rotate,
    zup_to_ned,
)
from hybrid_deepc.plants.px4.link import MavlinkLink, mavlink2
from hybrid_deepc.plants.px4.modes import AUTO_LAND, AUTO_LOITER, OFFBOARD, MainMode, Px4Mode
from hybrid_deepc.plants.px4.plant import Px4Config, Px4Plant
from hybrid_deepc.plants.px4.thrust import ThrustModel

logger = logging.getLogger(__name__)

#: Telemetry the loopback can publish.
PUBLISHABLE = {
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    mavlink2.MAVLINK_MSG_ID_ODOMETRY: "ODOMETRY",
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU: "HIGHRES_IMU",
    mavlink2.MAVLINK_MSG_ID_DISTANCE_SENSOR: "DISTANCE_SENSOR",
}

#: A physics tick later than this many periods is not caught up but skipped (counted).
MAX_LAG_TICKS = 5


class PhysicsCore(Protocol):
    """What the loopback needs from its physics: the stepping half of the Plant protocol."""

    dt: float

    def reset(self, z0: float | None = None, seed: int | None = None) -> Measurement: ...

    def step(self, u: float) -> None: ...

    def observe(self) -> Measurement: ...


@dataclass(frozen=True)
class LoopbackConfig:
    """Configuration of :class:`LoopbackAutopilot`.

    Attributes
    ----------
    thrust_model : ThrustModel
        Received normalised thrust -> thrust on the core (N).
    connection : str
        Its MAVLink connection; the default listens on a free loopback port
        (see :attr:`LoopbackAutopilot.port`), the adapter then uses
        ``udpout:127.0.0.1:PORT``. ``udpout:127.0.0.1:PORT`` sends to an
        adapter listening there, like PX4 SITL.
    system_id, component_id : int
        Its MAVLink ids.
    heartbeat_rate_hz : float
        HEARTBEAT rate (Hz).
    default_rate_hz : float
        Rate of a message requested with interval 0 ("default rate", Hz).
    offboard_min_rate_hz : float
        Setpoints must come faster than this (Hz) to count as a stream.
    offboard_min_duration_s : float
        ... for at least this long (s) before OFFBOARD is allowed.
    offboard_loss_timeout_s : float
        No setpoint for this long (s) in OFFBOARD switches to AUTO.LAND.
    idle_thrust_n : float
        Thrust on the core outside OFFBOARD or disarmed (N).
    initial_height_m : float or None
        ``z0`` for the core's reset at start.
    hold_until_offboard : bool
        Hold the core at its initial state, unstepped (no gravity, no thrust,
        its clock stopped), until the first time it is armed in OFFBOARD; from
        then on it flies in every mode. Telemetry meanwhile reports the initial
        measurement.
    range_limits_m : tuple of float
        DISTANCE_SENSOR ``(min_distance, max_distance)`` (m).
    """

    thrust_model: ThrustModel
    connection: str = "udpin:127.0.0.1:0"
    system_id: int = 1
    component_id: int = mavlink2.MAV_COMP_ID_AUTOPILOT1
    heartbeat_rate_hz: float = 1.0
    default_rate_hz: float = 10.0
    offboard_min_rate_hz: float = 2.0
    offboard_min_duration_s: float = 1.0
    offboard_loss_timeout_s: float = 1.0
    idle_thrust_n: float = 0.0
    initial_height_m: float | None = None
    hold_until_offboard: bool = False
    range_limits_m: tuple[float, float] = (0.0, 10.0)


@dataclass(frozen=True)
class LoopbackStats:
    """Counters of a :class:`LoopbackAutopilot`.

    Attributes
    ----------
    setpoints : int
        SET_ATTITUDE_TARGET messages received and addressed to it.
    last_setpoint_at : float or None
        Monotonic time (s) of the newest one.
    max_setpoint_gap_s : float
        Longest time between two consecutive setpoints so far (s).
    commands : int
        COMMAND_LONG messages answered.
    published : int
        Telemetry messages sent (HEARTBEAT excluded).
    physics_steps, skipped_ticks : int
        Core steps taken, and ticks dropped because the thread ran late.
    """

    setpoints: int
    last_setpoint_at: float | None
    max_setpoint_gap_s: float
    commands: int
    published: int
    physics_steps: int
    skipped_ticks: int


class LoopbackAutopilot:
    """A PX4-like autopilot in a background thread (see the module docstring).

    Parameters
    ----------
    core : PhysicsCore
        The simulated vehicle; reset at :meth:`start` to ``initial_height_m``.
    config : LoopbackConfig
        Connection, timing rules, thrust model.
    on_tick : callable, optional
        Called in the autopilot thread after every physics tick (held ticks
        included) with the tick's time since boot (s), the time its telemetry
        carries; e.g. to record the core's ground truth per published sample.
    """

    def __init__(
        self,
        core: PhysicsCore,
        config: LoopbackConfig,
        on_tick: Callable[[float], None] | None = None,
    ) -> None:
        self.core = core
        self.config = config
        self._on_tick = on_tick
        self._mode: Px4Mode = AUTO_LOITER
        self._armed = False
        self._held = config.hold_until_offboard
        self._transmitting = True
        self.error: BaseException | None = None
        self._link: MavlinkLink | None = None
        self._thread = threading.Thread(target=self._run, name="px4-loopback", daemon=True)
        self._stopping = False
        self._boot = time.monotonic()
        self._measurement: Measurement | None = None
        self._thrust = 0.0
        self._ticks_between: dict[int, int] = {}
        self._ticks_left: dict[int, int] = {}
        self._stream_since: float | None = None
        self._last_setpoint: float | None = None
        self._max_gap = 0.0
        self._setpoints = self._commands = self._published = 0
        self._physics_steps = self._skipped = 0

    # ---------------------------------------------------------------- public

    @property
    def mode(self) -> Px4Mode:
        """The current flight mode."""
        return self._mode

    @property
    def armed(self) -> bool:
        """Whether it is armed."""
        return self._armed

    @property
    def held(self) -> bool:
        """Whether the core is still held at its initial state (``hold_until_offboard``)."""
        return self._held

    @property
    def thrust_setpoint(self) -> float:
        """The newest normalised thrust received, in [0, 1]."""
        return self._thrust

    @property
    def port(self) -> int:
        """The local UDP port (after :meth:`start`)."""
        if self._link is None or self._link.local_port is None:
            raise PlantError("LoopbackAutopilot.port: not started")
        return self._link.local_port

    @property
    def _mav(self) -> mavlink2.MAVLink:
        """The started link's message encoder."""
        if self._link is None:
            raise PlantError("LoopbackAutopilot: not started")
        return self._link.mav

    @property
    def measurement(self) -> Measurement:
        """The core's newest measurement (ground truth of the simulated vehicle)."""
        if self._measurement is None:
            raise PlantError("LoopbackAutopilot.measurement: not started")
        return self._measurement

    @property
    def stats(self) -> LoopbackStats:
        """A snapshot of the counters."""
        return LoopbackStats(
            self._setpoints,
            self._last_setpoint,
            self._max_gap,
            self._commands,
            self._published,
            self._physics_steps,
            self._skipped,
        )

    def set_transmitting(self, enabled: bool) -> None:
        """Simulate a one-way link dropout: stop (or resume) sending, keep receiving and flying."""
        self._transmitting = enabled

    def start(self) -> Self:
        """Reset the core, open the connection and start the thread."""
        if self._link is not None:
            raise PlantError("LoopbackAutopilot.start: already started")
        self._measurement = self.core.reset(z0=self.config.initial_height_m)
        config = self.config
        self._link = MavlinkLink(config.connection, config.system_id, config.component_id)
        self._boot = time.monotonic()
        self._thread.start()
        logger.info("loopback autopilot on %s (port %s)", config.connection, self._link.local_port)
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread, join it and close the connection; idempotent."""
        self._stopping = True
        if self._thread.is_alive():
            self._thread.join(timeout)
        if self._link is not None:
            self._link.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.stop()

    # ----------------------------------------------------------- the thread

    def _run(self) -> None:
        try:
            self._loop()
        except Exception as error:  # a crashed autopilot goes silent, like a real one
            logger.exception("loopback autopilot failed")
            self.error = error

    def _loop(self) -> None:
        link = self._link
        assert link is not None
        dt = self.core.dt
        next_tick = time.monotonic() + dt
        next_heartbeat = time.monotonic()
        while not self._stopping:
            wake = min(next_tick, next_heartbeat)
            messages = link.receive(max(0.0, wake - time.monotonic()))
            now = time.monotonic()
            for message in messages:
                self._handle(message, now)
            if now >= next_tick:
                self._tick(now)
                if self._on_tick is not None:
                    self._on_tick(now - self._boot)
                self._publish_due(now)
                next_tick += dt
                if now - next_tick > MAX_LAG_TICKS * dt:
                    skipped = int((now - next_tick) / dt)
                    self._skipped += skipped
                    next_tick += skipped * dt
            if now >= next_heartbeat:
                self._send(self._heartbeat())
                next_heartbeat = max(next_heartbeat + 1.0 / self.config.heartbeat_rate_hz, now)

    def _tick(self, now: float) -> None:
        if self._mode == OFFBOARD and (
            self._last_setpoint is None
            or now - self._last_setpoint > self.config.offboard_loss_timeout_s
        ):
            logger.warning("loopback: offboard setpoints lost, switching to AUTO.LAND")
            self._mode = AUTO_LAND
        engaged = self._armed and self._mode == OFFBOARD
        if self._held:
            if not engaged:
                return
            logger.info("loopback: armed in OFFBOARD, releasing the held core")
            self._held = False
        if engaged:
            self.core.step(self.config.thrust_model.newtons(self._thrust))
        else:
            self.core.step(self.config.idle_thrust_n)
        self._physics_steps += 1
        self._measurement = self.core.observe()
        if self._mode == AUTO_LAND and self._armed and self._measurement.contact:
            logger.info("loopback: landed, disarming")
            self._armed = False

    # ------------------------------------------------------------- receiving

    def _handle(self, message: Any, now: float) -> None:
        kind = message.get_type()
        if kind == "SET_ATTITUDE_TARGET" and self._addressed(message):
            self._on_setpoint(message, now)
        elif kind == "COMMAND_LONG" and self._addressed(message):
            self._commands += 1
            result = self._on_command(message, now)
            self._send(
                self._mav.command_ack_encode(
                    message.command,
                    result,
                    0,
                    0,
                    message.get_srcSystem(),
                    message.get_srcComponent(),
                )
            )

    def _addressed(self, message: Any) -> bool:
        return (message.target_system, message.target_component) in (
            (self.config.system_id, self.config.component_id),
            (self.config.system_id, 0),
        )

    def _on_setpoint(self, message: Any, now: float) -> None:
        self._setpoints += 1
        gap = math.inf if self._last_setpoint is None else now - self._last_setpoint
        if gap > 1.0 / self.config.offboard_min_rate_hz:
            self._stream_since = now
        if math.isfinite(gap):
            self._max_gap = max(self._max_gap, gap)
        self._last_setpoint = now
        if not message.type_mask & mavlink2.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            thrust = message.thrust
            self._thrust = min(max(thrust, 0.0), 1.0) if math.isfinite(thrust) else 0.0

    def _stream_healthy(self, now: float) -> bool:
        config = self.config
        return (
            self._last_setpoint is not None
            and self._stream_since is not None
            and now - self._last_setpoint <= 1.0 / config.offboard_min_rate_hz
            and now - self._stream_since >= config.offboard_min_duration_s
        )

    def _on_command(self, message: Any, now: float) -> int:
        command = message.command
        if command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int(message.param1), message.param2)
        if command == mavlink2.MAV_CMD_DO_SET_MODE:
            if not int(message.param1) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink2.MAV_RESULT_UNSUPPORTED
            return self._set_mode(Px4Mode(int(message.param2), int(message.param3)), now)
        if command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            if message.param1 == 0.0:
                self._armed = False
                return mavlink2.MAV_RESULT_ACCEPTED
            if self._mode == OFFBOARD and not self._stream_healthy(now):
                return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
            self._armed = True
            return mavlink2.MAV_RESULT_ACCEPTED
        if command == mavlink2.MAV_CMD_NAV_LAND:
            self._mode = AUTO_LAND
            return mavlink2.MAV_RESULT_ACCEPTED
        return mavlink2.MAV_RESULT_UNSUPPORTED

    def _set_interval(self, message_id: int, interval_us: float) -> int:
        if message_id not in PUBLISHABLE:
            return mavlink2.MAV_RESULT_UNSUPPORTED
        if interval_us < 0.0:
            self._ticks_between.pop(message_id, None)
            self._ticks_left.pop(message_id, None)
        else:
            period = interval_us * 1e-6 if interval_us > 0.0 else 1.0 / self.config.default_rate_hz
            self._ticks_between[message_id] = max(1, round(period / self.core.dt))
            self._ticks_left[message_id] = 1
        return mavlink2.MAV_RESULT_ACCEPTED

    def _set_mode(self, mode: Px4Mode, now: float) -> int:
        if mode.main not in tuple(MainMode):
            return mavlink2.MAV_RESULT_DENIED
        if mode == OFFBOARD and not self._stream_healthy(now):
            logger.info("loopback: OFFBOARD refused, no setpoint stream for long enough")
            return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
        self._mode = mode
        return mavlink2.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------ publishing

    def _send(self, message: Any) -> None:
        if self._transmitting and self._link is not None:
            self._link.send(message)

    def _heartbeat(self) -> Any:
        base_mode = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self._armed:
            base_mode |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        return self._mav.heartbeat_encode(
            mavlink2.MAV_TYPE_QUADROTOR,
            mavlink2.MAV_AUTOPILOT_PX4,
            base_mode,
            self._mode.custom_mode,
            mavlink2.MAV_STATE_ACTIVE if self._armed else mavlink2.MAV_STATE_STANDBY,
        )

    def _publish_due(self, now: float) -> None:
        """Send the telemetry due at this physics tick (``now``: its time)."""
        for message_id, left in list(self._ticks_left.items()):
            if left > 1:
                self._ticks_left[message_id] = left - 1
                continue
            self._ticks_left[message_id] = self._ticks_between[message_id]
            message = self._telemetry(message_id, now)
            if message is not None:
                self._send(message)
                self._published += 1

    def _telemetry(self, message_id: int, now: float) -> Any | None:
        m, mav = self._measurement, self._mav
        assert m is not None
        boot_ms = int((now - self._boot) * 1e3) & 0xFFFFFFFF
        boot_us = int((now - self._boot) * 1e6)
        q_ned = quaternion_zup_to_ned(m.attitude)
        velocity_ned = zup_to_ned((0.0, 0.0, m.zdot))
        name = PUBLISHABLE[message_id]
        if name == "LOCAL_POSITION_NED":
            return mav.local_position_ned_encode(boot_ms, 0.0, 0.0, -m.z, *velocity_ned)
        if name == "ODOMETRY":
            nan21 = [math.nan] * 21
            return mav.odometry_encode(
                boot_us,
                mavlink2.MAV_FRAME_LOCAL_NED,
                mavlink2.MAV_FRAME_BODY_FRD,
                0.0,
                0.0,
                -m.z,
                list(q_ned),
                *rotate(conjugate(q_ned), velocity_ned),
                0.0,
                0.0,
                0.0,
                nan21,
                nan21,
            )
        if name == "ATTITUDE":
            return mav.attitude_encode(boot_ms, *quaternion_to_euler(q_ned), 0.0, 0.0, 0.0)
        if name == "HIGHRES_IMU":
            force_body = rotate(conjugate(q_ned), zup_to_ned((0.0, 0.0, m.accel_z)))
            return mav.highres_imu_encode(
                boot_us, *force_body, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 20.0, 0b111
            )
        if m.range_m is None:
            return None
        low, high = self.config.range_limits_m
        return mav.distance_sensor_encode(
            boot_ms,
            round(low * 100),
            round(high * 100),
            round(min(max(m.range_m, 0.0), 655.35) * 100),
            mavlink2.MAV_DISTANCE_SENSOR_LASER,
            0,
            mavlink2.MAV_SENSOR_ROTATION_PITCH_270,
            0,
        )


@contextmanager
def loopback_plant(
    core: PhysicsCore,
    loopback: LoopbackConfig,
    adapter: Px4Config,
    on_tick: Callable[[float], None] | None = None,
) -> Iterator[tuple[Px4Plant, LoopbackAutopilot]]:
    """A :class:`Px4Plant` connected to a :class:`LoopbackAutopilot` flying ``core``.

    The autopilot listens on ``loopback.connection`` (a ``udpin:`` address;
    port 0 picks a free one) and the adapter's connection is replaced by
    ``udpout:`` to it. Both are closed on exit, the adapter first. ``on_tick``
    goes to the autopilot (see :class:`LoopbackAutopilot`).

    Raises
    ------
    PlantError
        On a normal exit, if the autopilot thread failed (e.g. the core diverged).
    """
    if not loopback.connection.startswith("udpin:"):
        raise PlantError(f"loopback_plant needs a udpin: loopback, got {loopback.connection!r}")
    with LoopbackAutopilot(core, loopback, on_tick) as pilot:
        host = loopback.connection.split(":")[1]
        config = replace(adapter, connection=f"udpout:{host}:{pilot.port}")
        with Px4Plant(config) as plant:
            yield plant, pilot
    if pilot.error is not None:
        raise PlantError(f"loopback autopilot failed: {pilot.error!r}") from pilot.error
