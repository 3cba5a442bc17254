"""A PX4-like MAVLink autopilot over UDP on loopback, with any plant as its physics core.

For tests and demos of :class:`~hybrid_deepc.plants.px4.Px4Plant` without a
vehicle, and for other MAVLink stacks (MAVSDK accepts it as PX4): it speaks
real MAVLink 2 (pymavlink, ``common`` dialect) as system 1 component 1,
MAV_AUTOPILOT_PX4 and MAV_TYPE_QUADROTOR, and behaves like PX4 where a
client can tell:

- HEARTBEAT at 1 Hz with PX4's ``custom_mode`` and ``base_mode`` flags (the
  first one to a ``udpin`` client as soon as it is first heard);
- PX4's default stream set and rates without being asked
  (:data:`~hybrid_deepc.plants.px4.loopback_streams.PX4_ONBOARD_STREAMS`, or
  the ground-station set): LOCAL_POSITION_NED, ODOMETRY, ATTITUDE,
  ATTITUDE_QUATERNION, HIGHRES_IMU, DISTANCE_SENSOR, GLOBAL_POSITION_INT,
  EXTENDED_SYS_STATE (landed state), SYS_STATUS (battery, sensor health,
  pre-arm check), BATTERY_STATUS, HOME_POSITION, PING requests;
- a COMMAND_ACK for every COMMAND_LONG and COMMAND_INT addressed to it or to
  every system (target 0): SET_MESSAGE_INTERVAL (-1 stops a stream, 0 restores
  its default rate), REQUEST_MESSAGE (any message above and AUTOPILOT_VERSION),
  REQUEST_AUTOPILOT_CAPABILITIES, DO_SET_MODE, COMPONENT_ARM_DISARM, NAV_LAND;
  MAV_RESULT_UNSUPPORTED for the rest;
- PING requests (target 0) are answered;
- OFFBOARD, and arming in OFFBOARD, are accepted as PX4's offboard check does:
  only with a SET_ATTITUDE_TARGET younger than ``offboard_loss_timeout_s``
  (PX4's ``COM_OF_LOSS_T``), else MAV_RESULT_TEMPORARILY_REJECTED;
- in OFFBOARD, no setpoint for ``offboard_loss_timeout_s`` switches to AUTO.LAND;
- a land detector: landed once the core has reported contact for
  ``land_detector_s``, in the air as soon as it does not; disarming while not
  landed is refused (MAV_RESULT_TEMPORARILY_REJECTED) unless forced (param2
  21196); armed and landed for ``disarm_after_landing_s`` after having been in
  the air disarms by itself (PX4's ``COM_DISARM_LAND``).

What it does not emulate (a client relying on these sees the difference):

- no position, velocity, hold or landing controller: outside OFFBOARD (and
  disarmed) the core gets ``idle_thrust_n``; AUTO.LOITER and AUTO.LAND only
  change the mode; NAV_TAKEOFF, missions, RTL, goto are unsupported;
- the commanded attitude and body rates are not applied (the cores are 1-D:
  only the thrust acts); offboard position, velocity, acceleration and
  actuator setpoints are ignored and do not count for the offboard check;
- no parameters (PARAM_*), missions, FTP, component metadata, TIMESYNC, log
  streaming, events, STATUSTEXT, SYSTEM_TIME, GPS_RAW_INT, VFR_HUD, RC;
- no pre-flight checks or pre-flight auto-disarm (``COM_DISARM_PRFLT``): it is
  always ready to arm; no failsafe other than the offboard loss;
- battery, home and sensor health are constants; no noise beyond the core's;
- one link: it answers the address the newest datagram came from
  (pymavlink's ``udpin``), no MAVLink routing or forwarding, no signing.

Physics runs in real time (wall clock), not lock-step: the core is stepped
every ``core.dt`` seconds with the newest received thrust held in between
(zero-order hold), as a vehicle would. Telemetry goes out right after the
physics tick that produced it, stamped with that tick's scheduled boot time
(ticks are ``core.dt`` apart, as sensor samples are, even when the thread
runs late and catches up), every
``round(interval / core.dt)`` ticks (every tick at most: a requested rate above
the physics rate gets the physics rate). In OFFBOARD and armed the thrust is
the received normalised thrust through ``thrust_model``; in every other mode
the core gets ``idle_thrust_n``. With ``hold_until_offboard`` the core is not
stepped at all until it is first armed in OFFBOARD: it hangs at its initial
state, as if held by hand, so a vehicle that cannot hover by itself (PogoX at
the apex of its hop) survives the adapter's pre-stream and mode switch.

The physics core is any :class:`~hybrid_deepc.plants.base.SteppedPlant` (the
methods ``reset(initial)``, ``step(u)``, ``observe()`` and attribute ``dt``)
that reports the :data:`~hybrid_deepc.plants.base.VERTICAL_CHANNELS`, e.g.
:class:`~hybrid_deepc.plants.point_mass.VerticalPointMass` or the PogoX
MuJoCo plant. Its measurement is published in the messages above (NED, origin
at the nominal ground; DISTANCE_SENSOR only when it has a ``range_m`` reading).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from types import TracebackType
from typing import Any, Self

from hybrid_deepc.plants.base import Measurement, PlantError, SteppedPlant
from hybrid_deepc.plants.px4.link import MavlinkLink, mavlink2
from hybrid_deepc.plants.px4.loopback_streams import (
    PUBLISHABLE,
    PX4_ONBOARD_STREAMS,
    StreamEncoder,
    VehicleInfo,
)
from hybrid_deepc.plants.px4.modes import AUTO_LAND, AUTO_LOITER, OFFBOARD, MainMode, Px4Mode
from hybrid_deepc.plants.px4.plant import Px4Config, Px4Plant
from hybrid_deepc.plants.px4.thrust import ThrustModel

logger = logging.getLogger(__name__)

#: COMPONENT_ARM_DISARM param2 that forces arming or disarming (PX4 skips its checks).
FORCE_MAGIC = 21196

#: Message ids by name, for the streams.
MESSAGE_IDS = {name: message_id for message_id, name in PUBLISHABLE.items()}

#: A physics tick later than this many periods is not caught up but skipped (counted).
MAX_LAG_TICKS = 5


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
    default_streams : mapping of str to float
        Messages streamed from the start, with their rates (Hz): PX4's
        onboard-link defaults unless given
        (:mod:`~hybrid_deepc.plants.px4.loopback_streams`).
    default_rate_hz : float
        Rate of a message requested with interval 0 that has no default rate (Hz).
    offboard_loss_timeout_s : float
        PX4's ``COM_OF_LOSS_T`` (s): OFFBOARD needs a setpoint younger than
        this, and no setpoint for this long in OFFBOARD switches to AUTO.LAND.
    land_detector_s : float
        Contact for this long (s) means landed.
    disarm_after_landing_s : float or None
        Armed and landed for this long (s) after having flown disarms (PX4's
        ``COM_DISARM_LAND``); None never disarms by itself.
    idle_thrust_n : float
        Thrust on the core outside OFFBOARD or disarmed (N).
    initial_height_m : float or None
        The height ``z`` (m) the core is reset to at start (None: the core's own).
    hold_until_offboard : bool
        Hold the core at its initial state, unstepped (no gravity, no thrust,
        its clock stopped), until the first time it is armed in OFFBOARD; from
        then on it flies in every mode. Telemetry meanwhile reports the initial
        measurement.
    range_limits_m : tuple of float
        DISTANCE_SENSOR ``(min_distance, max_distance)`` (m).
    info : VehicleInfo
        Home position, battery and firmware version it reports.
    """

    thrust_model: ThrustModel
    connection: str = "udpin:127.0.0.1:0"
    system_id: int = 1
    component_id: int = mavlink2.MAV_COMP_ID_AUTOPILOT1
    heartbeat_rate_hz: float = 1.0
    default_streams: Mapping[str, float] = field(default_factory=lambda: dict(PX4_ONBOARD_STREAMS))
    default_rate_hz: float = 10.0
    offboard_loss_timeout_s: float = 1.0
    land_detector_s: float = 0.3
    disarm_after_landing_s: float | None = 2.0
    idle_thrust_n: float = 0.0
    initial_height_m: float | None = None
    hold_until_offboard: bool = False
    range_limits_m: tuple[float, float] = (0.0, 10.0)
    info: VehicleInfo = field(default_factory=VehicleInfo)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.default_streams) - set(MESSAGE_IDS))
        if unknown:
            raise PlantError(
                f"LoopbackConfig.default_streams: cannot publish {unknown}; "
                f"known: {sorted(MESSAGE_IDS)}"
            )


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
        COMMAND_LONG and COMMAND_INT messages answered.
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
    core : SteppedPlant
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
        core: SteppedPlant,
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
        self._sample_time = self._boot  # scheduled time of the newest physics tick (s)
        self._thrust = 0.0
        self._encoder: StreamEncoder | None = None
        self._ticks_between: dict[int, int] = {}
        self._ticks_left: dict[int, int] = {}
        self._last_setpoint: float | None = None
        self._contact_since: float | None = None
        self._landed_since: float | None = None
        self._flown_since_arming = False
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
    def landed(self) -> bool:
        """What its land detector says (see the module docstring)."""
        return self._landed_since is not None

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
        height = self.config.initial_height_m
        self._measurement = self.core.reset(None if height is None else {"z": height})
        config = self.config
        self._link = MavlinkLink(config.connection, config.system_id, config.component_id)
        self._encoder = StreamEncoder(self._link.mav, config.info, config.range_limits_m)
        for name, rate_hz in config.default_streams.items():
            self._set_interval(MESSAGE_IDS[name], 1e6 / rate_hz)
        self._boot = self._sample_time = time.monotonic()
        if self._measurement.scalar("contact"):  # PX4 boots landed when it stands on the ground
            self._contact_since = self._landed_since = self._boot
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
        heard = False
        while not self._stopping:
            wake = min(next_tick, next_heartbeat)
            messages = link.receive(max(0.0, wake - time.monotonic()))
            now = time.monotonic()
            if messages and not heard:  # the first client: beat now (PX4's phase is arbitrary)
                heard, next_heartbeat = True, now
            for message in messages:
                self._handle(message, now)
            if now >= next_tick:
                self._tick(now)
                self._sample_time = next_tick  # its schedule, dt apart, as sensors stamp
                if self._on_tick is not None:
                    self._on_tick(next_tick - self._boot)
                self._publish_due()
                next_tick += dt
                if now - next_tick > MAX_LAG_TICKS * dt:
                    skipped = int((now - next_tick) / dt)
                    self._skipped += skipped
                    next_tick += skipped * dt
            if now >= next_heartbeat:
                self._send(self._heartbeat())
                next_heartbeat = max(next_heartbeat + 1.0 / self.config.heartbeat_rate_hz, now)

    def _tick(self, now: float) -> None:
        if self._mode == OFFBOARD and not self._offboard_available(now):
            logger.warning("loopback: offboard setpoints lost, switching to AUTO.LAND")
            self._mode = AUTO_LAND
        engaged = self._armed and self._mode == OFFBOARD
        if self._held and engaged:
            logger.info("loopback: armed in OFFBOARD, releasing the held core")
            self._held = False
        if not self._held:
            thrust = self.config.thrust_model.newtons(self._thrust) if engaged else None
            self.core.step(self.config.idle_thrust_n if thrust is None else thrust)
            self._physics_steps += 1
            self._measurement = self.core.observe()
        self._detect_landing(now)

    def _detect_landing(self, now: float) -> None:
        assert self._measurement is not None
        config = self.config
        if not self._measurement.scalar("contact"):
            self._contact_since = self._landed_since = None
            self._flown_since_arming |= self._armed
            return
        if self._contact_since is None:
            self._contact_since = now
        if self._landed_since is None and now - self._contact_since >= config.land_detector_s:
            self._landed_since = now
        if (
            self._armed
            and self._flown_since_arming
            and self._landed_since is not None
            and config.disarm_after_landing_s is not None
            and now - self._landed_since >= config.disarm_after_landing_s
        ):
            logger.info("loopback: landed, disarming")
            self._armed = False

    @property
    def _landed_state(self) -> int:
        if self.landed:
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        if self._mode == AUTO_LAND:
            return mavlink2.MAV_LANDED_STATE_LANDING
        return mavlink2.MAV_LANDED_STATE_IN_AIR

    # ------------------------------------------------------------- receiving

    def _handle(self, message: Any, now: float) -> None:
        kind = message.get_type()
        if kind == "SET_ATTITUDE_TARGET" and self._addressed(message):
            self._on_setpoint(message, now)
        elif kind in ("COMMAND_LONG", "COMMAND_INT") and self._addressed(message):
            self._commands += 1
            result = self._on_command(message.command, command_params(message), now)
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
            self._send_requested(message.command, command_params(message), result)
        elif kind == "PING" and message.target_system == 0:  # a request: answer it
            self._send(
                self._mav.ping_encode(
                    message.time_usec,
                    message.seq,
                    message.get_srcSystem(),
                    message.get_srcComponent(),
                )
            )

    def _addressed(self, message: Any) -> bool:
        return message.target_system in (0, self.config.system_id) and (
            message.target_component in (0, self.config.component_id)
        )

    def _on_setpoint(self, message: Any, now: float) -> None:
        self._setpoints += 1
        if self._last_setpoint is not None:
            self._max_gap = max(self._max_gap, now - self._last_setpoint)
        self._last_setpoint = now
        if not message.type_mask & mavlink2.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            thrust = message.thrust
            self._thrust = min(max(thrust, 0.0), 1.0) if math.isfinite(thrust) else 0.0

    def _offboard_available(self, now: float) -> bool:
        """PX4's offboard check: a setpoint younger than ``COM_OF_LOSS_T``."""
        return (
            self._last_setpoint is not None
            and now - self._last_setpoint <= self.config.offboard_loss_timeout_s
        )

    def _on_command(self, command: int, params: tuple[float, ...], now: float) -> int:
        if command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(whole(params[0]), params[1])
        if command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            return (
                mavlink2.MAV_RESULT_ACCEPTED
                if whole(params[0]) in PUBLISHABLE
                else mavlink2.MAV_RESULT_UNSUPPORTED
            )
        if command == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return mavlink2.MAV_RESULT_ACCEPTED
        if command == mavlink2.MAV_CMD_DO_SET_MODE:
            if not whole(params[0], 0) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink2.MAV_RESULT_UNSUPPORTED
            return self._set_mode(Px4Mode(whole(params[1]), whole(params[2], 0)), now)
        if command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(whole(params[0]), whole(params[1]) == FORCE_MAGIC, now)
        if command == mavlink2.MAV_CMD_NAV_LAND:
            self._mode = AUTO_LAND
            return mavlink2.MAV_RESULT_ACCEPTED
        return mavlink2.MAV_RESULT_UNSUPPORTED

    def _arm_disarm(self, action: int, forced: bool, now: float) -> int:
        if action == 1:
            if self._mode == OFFBOARD and not self._offboard_available(now) and not forced:
                return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
            if not self._armed:
                self._flown_since_arming = False
            self._armed = True
            return mavlink2.MAV_RESULT_ACCEPTED
        if action == 0:
            if self._armed and not self.landed and not forced:
                logger.info("loopback: disarming refused, not landed")
                return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
            self._armed = False
            return mavlink2.MAV_RESULT_ACCEPTED
        return mavlink2.MAV_RESULT_UNSUPPORTED

    def _send_requested(self, command: int, params: tuple[float, ...], result: int) -> None:
        """After the ACK: the message a REQUEST_MESSAGE or capabilities request asked for."""
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            return
        if command == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._publish("AUTOPILOT_VERSION")
        elif command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            self._publish(PUBLISHABLE[whole(params[0])])

    def _set_interval(self, message_id: int, interval_us: float) -> int:
        name = PUBLISHABLE.get(message_id)
        if name is None or name == "AUTOPILOT_VERSION":
            return mavlink2.MAV_RESULT_UNSUPPORTED
        if not math.isfinite(interval_us):
            return mavlink2.MAV_RESULT_DENIED
        if interval_us < 0.0:
            self._ticks_between.pop(message_id, None)
            self._ticks_left.pop(message_id, None)
            return mavlink2.MAV_RESULT_ACCEPTED
        if interval_us > 0.0:
            period = interval_us * 1e-6
        else:
            period = 1.0 / self.config.default_streams.get(name, self.config.default_rate_hz)
        self._ticks_between[message_id] = max(1, round(period / self.core.dt))
        self._ticks_left[message_id] = 1
        return mavlink2.MAV_RESULT_ACCEPTED

    def _set_mode(self, mode: Px4Mode, now: float) -> int:
        if mode.main not in tuple(MainMode):
            return mavlink2.MAV_RESULT_DENIED
        if mode == OFFBOARD and not self._offboard_available(now):
            logger.info("loopback: OFFBOARD refused, no recent setpoint")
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

    def _publish_due(self) -> None:
        """Send the telemetry due at this physics tick."""
        for message_id, left in list(self._ticks_left.items()):
            if left > 1:
                self._ticks_left[message_id] = left - 1
                continue
            self._ticks_left[message_id] = self._ticks_between[message_id]
            self._publish(PUBLISHABLE[message_id])

    def _publish(self, name: str) -> None:
        """Send ``name`` for the newest tick, stamped with its time."""
        assert self._encoder is not None and self._measurement is not None
        message = self._encoder.encode(
            name, self._measurement, self._sample_time - self._boot, self._landed_state
        )
        if message is not None:
            self._send(message)
            self._published += 1


def whole(param: float, default: int = -1) -> int:
    """A command parameter that encodes an integer, rounded; ``default`` when NaN or infinite."""
    return round(param) if math.isfinite(param) else default


def command_params(message: Any) -> tuple[float, ...]:
    """The seven parameters of a COMMAND_LONG, or of a COMMAND_INT (x, y, z as params 5-7)."""
    if message.get_type() == "COMMAND_INT":
        return (
            message.param1,
            message.param2,
            message.param3,
            message.param4,
            float(message.x),
            float(message.y),
            message.z,
        )
    return (
        message.param1,
        message.param2,
        message.param3,
        message.param4,
        message.param5,
        message.param6,
        message.param7,
    )


@contextmanager
def loopback_plant(
    core: SteppedPlant,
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
