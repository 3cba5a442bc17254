"""The PX4 plant: a :class:`~hybrid_deepc.plants.Plant` that flies a PX4 vehicle in OFFBOARD.

Lifecycle::

    config = Px4Config(thrust_model=ThrustModel(40.0), connection="udpin:0.0.0.0:14540")
    with Px4Plant(config) as px4:
        m = px4.reset()           # handshake, telemetry, pre-stream, OFFBOARD, arm
        while running:
            px4.step(controller(m))   # thrust (N); returns at the next control period
            m = px4.observe()
    # leaving the block stops the stream and lands (or disarms) as configured

Threads: a receive thread (:mod:`~hybrid_deepc.plants.px4.receiver`) and a
transmit thread (:mod:`~hybrid_deepc.plants.px4.streamer`); the caller's
thread only sends commands and waits for the control period. Timing is real
time: :meth:`Px4Plant.step` sleeps until the next multiple of ``dt`` since
:meth:`Px4Plant.reset`. A step called after its period has ended (the
controller computed for longer than ``dt``) returns at once and is counted in
``missed_deadlines``; one more than a whole period late also resynchronises
the clock and is counted in ``overruns``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Literal, Self

from hybrid_deepc.plants.base import LinkLost, Measurement, PlantError, initial_state
from hybrid_deepc.plants.px4.commands import CommandClient
from hybrid_deepc.plants.px4.errors import AmbiguousAutopilot, MessageTimeout, Px4Error
from hybrid_deepc.plants.px4.frames import Quaternion, quaternion_zup_to_ned
from hybrid_deepc.plants.px4.link import MavlinkLink, mavlink2
from hybrid_deepc.plants.px4.modes import OFFBOARD, MainMode, Px4Mode
from hybrid_deepc.plants.px4.monitor import LinkMonitor
from hybrid_deepc.plants.px4.receiver import ReceiveCounts, TelemetryReceiver
from hybrid_deepc.plants.px4.streamer import SetpointStreamer
from hybrid_deepc.plants.px4.telemetry import POSITION_SOURCES, RangeContactModel, measurement
from hybrid_deepc.plants.px4.thrust import ThrustLimits, ThrustModel, thrust_command

logger = logging.getLogger(__name__)

#: PX4 leaves OFFBOARD when setpoints come slower than this (Hz).
PX4_MIN_SETPOINT_RATE_HZ = 2.0

#: :meth:`Px4Plant.reset` warns when the vehicle is farther than this from the height asked (m).
RESET_HEIGHT_TOLERANCE_M = 0.05

#: The shortest ``heartbeat_timeout_s`` allowed (s): three missed beats of PX4's 1 Hz HEARTBEAT.
MIN_HEARTBEAT_TIMEOUT_S = 3.0


@dataclass(frozen=True)
class Px4Config:
    """Configuration of :class:`Px4Plant`.

    Attributes
    ----------
    thrust_model : ThrustModel
        Thrust (N) <-> PX4 normalised thrust.
    connection : str
        MAVLink connection: ``udpin:HOST:PORT`` (listen, e.g. PX4 SITL's
        ``udpin:0.0.0.0:14540``), ``udpout:HOST:PORT``, ``tcp:HOST:PORT`` or
        ``serial:DEVICE[:BAUD]`` (needs the ``px4-serial`` extra).
    dt : float
        Control period (s): one :meth:`Px4Plant.step`.
    setpoint_rate_hz : float
        Rate of the SET_ATTITUDE_TARGET stream (Hz, above PX4's 2 Hz).
    send_on_update : bool
        Send each new setpoint at once (then repeat it at the stream rate);
        False sends strictly at ``setpoint_rate_hz`` (for slow radio links).
    telemetry_rate_hz : float
        Rate requested for every telemetry message (Hz).
    link_timeout_s : float
        The link is lost when nothing valid from the autopilot has arrived for
        this long (s), and a monitored telemetry message older than this means
        its data is stale: the flight ends too.
    heartbeat_timeout_s : float
        An autopilot HEARTBEAT older than this (s) means the link is lost even
        while telemetry arrives. PX4 beats at 1 Hz; at least
        :data:`MIN_HEARTBEAT_TIMEOUT_S` (three missed beats), default 3.5 s
        (as ground stations judge it), so that one or two lost heartbeats
        never end a flight.
    connect_timeout_s : float
        Wait for the first autopilot HEARTBEAT and the first telemetry (s).
    discovery_window_s : float
        With ``target_system`` None, how long after the first PX4 HEARTBEAT
        :meth:`Px4Plant.open` listens for other PX4 autopilots (s; a second
        one is an error). Longer than PX4's 1 s heartbeat period by default.
    command_timeout_s : float
        Wait for the COMMAND_ACK of the first attempt of a command (s); each
        resend waits twice as long as the one before, at most 4 times this
        (:mod:`~hybrid_deepc.plants.px4.commands`).
    command_retries : int
        Resends of an unanswered command.
    offboard_prestream_s : float
        Time setpoints are streamed before OFFBOARD is requested (s); PX4 needs
        more than 1 s.
    initial_thrust_n : float
        Thrust (N) streamed from the pre-stream until the first :meth:`Px4Plant.step`.
    thrust_limits : ThrustLimits
        Safe range of the normalised thrust.
    attitude : tuple of float
        Commanded attitude, FLU -> NWU quaternion ``(w, x, y, z)`` (identity:
        level, facing north; see :mod:`~hybrid_deepc.plants.px4.frames`).
    position_source : {"LOCAL_POSITION_NED", "ODOMETRY"}
        Message the height and vertical velocity come from.
    origin_height_m : float
        Height of PX4's local NED origin above the nominal ground (m).
    contact_model : RangeContactModel or None
        Contact and leg compression from DISTANCE_SENSOR; with one, DISTANCE_SENSOR
        is monitored telemetry too. None: ``contact`` False, compression 0.
    on_exit : {"land", "disarm", "none"}
        What :meth:`Px4Plant.close` asks an armed vehicle to do (MAV_CMD_NAV_LAND,
        MAV_CMD_COMPONENT_ARM_DISARM, or only stop the stream and let PX4's
        offboard-loss failsafe act).
    source_system : int
        MAVLink system id of the adapter (the vehicle's, usually 1).
    source_component : int
        MAVLink component id of the adapter (MAV_COMP_ID_ONBOARD_COMPUTER).
    target_system : int or None
        Autopilot system id. None: the one PX4 autopilot on the link (component
        ``target_component``, MAV_AUTOPILOT_PX4, a vehicle MAV_TYPE); several is
        an :class:`AmbiguousAutopilot` error. Every other system is ignored and
        counted (``stats.receive.foreign``).
    target_component : int
        Autopilot component id (MAV_COMP_ID_AUTOPILOT1).
    """

    thrust_model: ThrustModel
    connection: str = "udpin:0.0.0.0:14540"
    dt: float = 0.005
    setpoint_rate_hz: float = 50.0
    send_on_update: bool = True
    telemetry_rate_hz: float = 100.0
    link_timeout_s: float = 0.5
    heartbeat_timeout_s: float = 3.5
    connect_timeout_s: float = 5.0
    discovery_window_s: float = 1.1
    command_timeout_s: float = 0.5
    command_retries: int = 5
    offboard_prestream_s: float = 1.5
    initial_thrust_n: float = 0.0
    thrust_limits: ThrustLimits = field(default_factory=ThrustLimits)
    attitude: Quaternion = (1.0, 0.0, 0.0, 0.0)
    position_source: Literal["LOCAL_POSITION_NED", "ODOMETRY"] = "LOCAL_POSITION_NED"
    origin_height_m: float = 0.0
    contact_model: RangeContactModel | None = None
    on_exit: Literal["land", "disarm", "none"] = "land"
    source_system: int = 1
    source_component: int = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int | None = None
    target_component: int = mavlink2.MAV_COMP_ID_AUTOPILOT1

    def __post_init__(self) -> None:
        positive = {
            "dt": self.dt,
            "telemetry_rate_hz": self.telemetry_rate_hz,
            "link_timeout_s": self.link_timeout_s,
            "connect_timeout_s": self.connect_timeout_s,
            "command_timeout_s": self.command_timeout_s,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0.0):
                raise Px4Error(f"Px4Config.{name} must be finite and > 0, got {value!r}")
        if not self.setpoint_rate_hz > PX4_MIN_SETPOINT_RATE_HZ:
            raise Px4Error(
                f"Px4Config.setpoint_rate_hz must exceed PX4's {PX4_MIN_SETPOINT_RATE_HZ} Hz, "
                f"got {self.setpoint_rate_hz!r}"
            )
        if not self.heartbeat_timeout_s >= MIN_HEARTBEAT_TIMEOUT_S:
            raise Px4Error(
                f"Px4Config.heartbeat_timeout_s must be at least {MIN_HEARTBEAT_TIMEOUT_S} s "
                f"(three missed beats of PX4's 1 s heartbeat period), "
                f"got {self.heartbeat_timeout_s!r}"
            )
        if (
            self.offboard_prestream_s < 0.0
            or self.command_retries < 0
            or not self.discovery_window_s >= 0.0
        ):
            raise Px4Error(
                "Px4Config.offboard_prestream_s, command_retries and discovery_window_s "
                "must be >= 0"
            )
        if self.position_source not in POSITION_SOURCES:
            raise Px4Error(
                f"Px4Config.position_source must be one of {POSITION_SOURCES}, "
                f"got {self.position_source!r}"
            )
        if self.on_exit not in ("land", "disarm", "none"):
            raise Px4Error(f"Px4Config.on_exit must be land, disarm or none, got {self.on_exit!r}")
        if abs(math.fsum(c * c for c in self.attitude) - 1.0) > 1e-6:
            raise Px4Error(f"Px4Config.attitude must be a unit quaternion, got {self.attitude!r}")

    @property
    def telemetry(self) -> tuple[str, ...]:
        """The telemetry messages requested and monitored."""
        extra = ("DISTANCE_SENSOR",) if self.contact_model is not None else ()
        return (self.position_source, "ATTITUDE", "HIGHRES_IMU", *extra)


@dataclass(frozen=True)
class Px4Stats:
    """Counters of a :class:`Px4Plant`.

    Attributes
    ----------
    receive : ReceiveCounts
        Messages received, by class.
    setpoints_sent, heartbeats_sent : int
        SET_ATTITUDE_TARGET and HEARTBEAT messages sent.
    thrust_clamped : int
        Steps whose thrust was outside the safe range.
    missed_deadlines : int
        Steps called after the end of their control period.
    overruns : int
        Steps called more than one period late (the clock was resynchronised).
    """

    receive: ReceiveCounts
    setpoints_sent: int
    heartbeats_sent: int
    thrust_clamped: int
    missed_deadlines: int
    overruns: int


class Px4Plant:
    """A PX4 vehicle in OFFBOARD attitude and thrust control, as a Plant.

    Construction does no I/O; :meth:`open` (or the first :meth:`reset`, or
    entering the ``with`` block) connects. See the module docstring.

    Parameters
    ----------
    config : Px4Config
        Connection, rates, thresholds, thrust model.
    """

    def __init__(self, config: Px4Config) -> None:
        self.config = config
        self.dt = config.dt
        self._q_ned = quaternion_zup_to_ned(config.attitude)
        self._link: MavlinkLink | None = None
        self._monitor = LinkMonitor(
            {
                "HEARTBEAT": config.heartbeat_timeout_s,
                **dict.fromkeys(config.telemetry, config.link_timeout_s),
            },
            link_timeout=config.link_timeout_s,
        )
        self._receiver: TelemetryReceiver | None = None
        self._streamer: SetpointStreamer | None = None
        self._commands: CommandClient | None = None
        self._engaged = False
        self._closed = False
        self._next_tick = 0.0
        self._clamped = 0
        self._missed = 0
        self._overruns = 0

    # ------------------------------------------------------------------ state

    @property
    def mode(self) -> Px4Mode | None:
        """PX4's flight mode from its newest HEARTBEAT (None before connecting)."""
        return None if self._receiver is None else self._receiver.mode

    @property
    def armed(self) -> bool:
        """Whether PX4's newest HEARTBEAT says armed."""
        return self._receiver is not None and self._receiver.armed

    @property
    def thrust_setpoint(self) -> float:
        """The normalised thrust being streamed."""
        return 0.0 if self._streamer is None else self._streamer.setpoint[1]

    @property
    def stats(self) -> Px4Stats:
        """Counters of the link, the stream and the control loop."""
        if self._receiver is None or self._streamer is None:
            raise PlantError("Px4Plant.stats: the plant was never opened")
        return Px4Stats(
            receive=self._receiver.counts,
            setpoints_sent=self._streamer.setpoints_sent,
            heartbeats_sent=self._streamer.heartbeats_sent,
            thrust_clamped=self._clamped,
            missed_deadlines=self._missed,
            overruns=self._overruns,
        )

    @property
    def link_lost(self) -> str | None:
        """Why the link was declared lost, or None."""
        return self._monitor.lost

    # ------------------------------------------------------------- lifecycle

    def open(self) -> None:
        """Connect: start both threads, find the PX4 HEARTBEAT, request and await telemetry.

        With ``target_system`` None it first listens ``discovery_window_s``
        after the first PX4 HEARTBEAT for other PX4 autopilots (and commands
        none of them before).
        MAV_CMD_SET_MESSAGE_INTERVAL is resent with backoff while unanswered
        (``command_retries``).

        Raises
        ------
        Px4Error
            The connection cannot be opened.
        AmbiguousAutopilot
            More than one PX4 autopilot answered and none was named.
        MessageTimeout
            No PX4 HEARTBEAT (the message names any other autopilot that
            answered), or not every telemetry message, within ``connect_timeout_s``.
        CommandRejected
            PX4 refused a MAV_CMD_SET_MESSAGE_INTERVAL.
        """
        if self._closed:
            raise PlantError("Px4Plant.open: the plant is closed")
        if self._link is not None:
            return
        config = self.config
        self._link = MavlinkLink(config.connection, config.source_system, config.source_component)
        try:
            self._start_threads()
            self._find_autopilot()
            self._refuse_several_autopilots()
            self._request_telemetry()
        except BaseException:
            self.close()
            raise

    def _start_threads(self) -> None:
        config, link = self.config, self._link
        assert link is not None
        self._commands = CommandClient(link, config.command_timeout_s, config.command_retries)
        self._receiver = TelemetryReceiver(
            link,
            self._monitor,
            self._commands,
            (config.source_system, config.source_component),
            config.target_system,
            config.target_component,
        )
        self._streamer = SetpointStreamer(
            link, self._monitor, config.setpoint_rate_hz, config.send_on_update
        )
        self._receiver.start()
        self._streamer.start()

    def _find_autopilot(self) -> None:
        receiver, timeout = self._receiver, self.config.connect_timeout_s
        assert receiver is not None and self._commands is not None and self._streamer is not None
        if not receiver.wait_until(lambda: receiver.target is not None, timeout):
            others = "; ".join(receiver.other_autopilots.values())
            detail = f"only non-PX4 or unwanted autopilots answered: {others}" if others else ""
            raise MessageTimeout("PX4 HEARTBEAT", timeout, detail)
        assert receiver.target is not None
        self._commands.set_target(*receiver.target)
        self._streamer.set_target(*receiver.target)

    def _request_telemetry(self) -> None:
        receiver, commands, config = self._receiver, self._commands, self.config
        assert receiver is not None and commands is not None
        interval_us = 1e6 / config.telemetry_rate_hz
        for name in config.telemetry:
            message_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")
            commands.run(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_us)
        if not receiver.wait_until(lambda: not self._monitor.missing(), config.connect_timeout_s):
            missing = ", ".join(self._monitor.missing())
            raise MessageTimeout(missing, config.connect_timeout_s, "requested telemetry")
        self._monitor.activate()

    def _refuse_several_autopilots(self) -> None:
        receiver = self._receiver
        assert receiver is not None and receiver.first_candidate_at is not None
        if self.config.target_system is None:
            until = receiver.first_candidate_at + self.config.discovery_window_s
            receiver.wait_until(lambda: False, until - time.monotonic())  # hear every one
        if len(receiver.candidates) > 1:
            raise AmbiguousAutopilot(tuple(receiver.candidates.values()))

    def reset(
        self, initial: Mapping[str, float] | None = None, seed: int | None = None
    ) -> Measurement:
        """Connect if needed, then pre-stream setpoints, switch to OFFBOARD and arm.

        A real vehicle starts where it stands: ``initial`` (only ``{"z": height}``
        is accepted) and ``seed`` are ignored (a warning is logged when the
        measured height is more than :data:`RESET_HEIGHT_TOLERANCE_M` from the
        ``z`` asked). Calling it again once engaged only restarts the
        control-period clock.

        Raises
        ------
        CommandRejected
            PX4 refused OFFBOARD or arming (e.g. ``MAV_RESULT_TEMPORARILY_REJECTED``
            when the setpoint stream was too short).
        LinkLost
            The link went silent during the pre-stream.
        Px4Error, MessageTimeout
            See :meth:`open`; or PX4 acknowledged but its HEARTBEAT does not show
            OFFBOARD and armed.
        """
        del seed
        z0 = initial_state(initial, ("z",), "Px4Plant").get("z")
        self.open()
        if not self._engaged:
            self._engage()
        self._next_tick = time.monotonic()
        measured = self.observe()
        if z0 is not None and abs(measured.scalar("z") - z0) > RESET_HEIGHT_TOLERANCE_M:
            logger.warning(
                "Px4Plant.reset: z=%.3f m asked, the vehicle is at %.3f m (it starts where it is)",
                z0,
                measured.scalar("z"),
            )
        return measured

    def _engage(self) -> None:
        config, streamer, commands = self.config, self._streamer, self._commands
        assert streamer is not None and commands is not None and self._receiver is not None
        thrust, _ = thrust_command(
            config.initial_thrust_n, config.thrust_model, config.thrust_limits
        )
        streamer.set_setpoint(self._q_ned, thrust)
        streamer.enable()
        self._engaged = True
        deadline = time.monotonic() + config.offboard_prestream_s
        while (remaining := deadline - time.monotonic()) > 0.0:
            time.sleep(min(remaining, config.dt))
            self._raise_if_failed()
        logger.info(
            "setpoints streamed for %.2f s, requesting OFFBOARD", config.offboard_prestream_s
        )
        commands.run(
            mavlink2.MAV_CMD_DO_SET_MODE,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            MainMode.OFFBOARD,
            0,
        )
        commands.run(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        receiver = self._receiver
        if not receiver.wait_until(
            lambda: receiver.mode == OFFBOARD and receiver.armed, config.heartbeat_timeout_s
        ):
            mode = receiver.mode
            raise Px4Error(
                "PX4 acknowledged OFFBOARD and arming but its HEARTBEAT reports "
                f"{mode.name if mode else 'nothing'}, {'armed' if receiver.armed else 'disarmed'}"
            )
        logger.info("PX4 in OFFBOARD, armed")

    def step(self, u: float) -> None:
        """Command the thrust ``u`` (N) and return at the start of the next control period.

        Raises
        ------
        LinkLost
            Nothing valid from the autopilot for ``link_timeout_s``, a
            monitored telemetry message older than ``link_timeout_s`` or its
            HEARTBEAT older than ``heartbeat_timeout_s``; the setpoint stream
            has stopped.
        PlantError
            ``u`` is not finite, the plant is not engaged (call :meth:`reset`),
            or a link thread failed.
        """
        if not self._engaged or self._closed:
            raise PlantError("Px4Plant.step: call reset() first (and not after close())")
        self._raise_if_failed()
        u = float(u)
        if not math.isfinite(u):
            raise PlantError(f"Px4Plant.step: thrust command u={u!r} N is not finite")
        config = self.config
        normalised, clamped = thrust_command(u, config.thrust_model, config.thrust_limits)
        if clamped:
            self._clamped += 1
        assert self._streamer is not None
        self._streamer.set_setpoint(self._q_ned, normalised)
        self._next_tick += self.dt
        delay = self._next_tick - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        else:
            self._missed += 1
            if delay < -self.dt:
                self._overruns += 1
                self._next_tick = time.monotonic()
        self._raise_if_failed()

    def observe(self) -> Measurement:
        """The newest telemetry as a z-up :class:`Measurement` (``time``: autopilot boot time, s).

        Raises
        ------
        LinkLost
            As in :meth:`step`.
        """
        if self._receiver is None or self._closed:
            raise PlantError("Px4Plant.observe: the plant is not open")
        self._raise_if_failed()
        latest, config = self._receiver.latest, self.config
        return measurement(
            latest[config.position_source],
            latest["ATTITUDE"],
            latest["HIGHRES_IMU"],
            latest.get("DISTANCE_SENSOR"),
            config.origin_height_m,
            config.contact_model,
        )

    def _raise_if_failed(self) -> None:
        for thread in (self._receiver, self._streamer):
            if thread is not None and thread.error is not None:
                failure = thread.error
                raise PlantError(f"Px4Plant: link thread failed: {failure!r}") from failure
        lost = self._monitor.check(time.monotonic())
        if lost is not None:
            if self._streamer is not None:
                self._streamer.disable()
            raise LinkLost(lost)

    def close(self) -> None:
        """Ask an armed vehicle to land or disarm (``on_exit``), stop the stream and both threads.

        Idempotent. Resources are always released; a refused or unanswered exit
        command is raised afterwards (:class:`CommandRejected`, :class:`MessageTimeout`).
        """
        if self._closed:
            return
        self._closed = True
        failure: PlantError | None = None
        try:
            self._exit_action()
        except PlantError as error:
            logger.error("Px4Plant.close: %s", error)
            failure = error
        finally:
            if self._streamer is not None:
                self._streamer.disable()
                self._streamer.stop()
            if self._receiver is not None:
                self._receiver.stop()
            if self._link is not None:
                self._link.close()
        if failure is not None:
            raise failure

    def _exit_action(self) -> None:
        if self._commands is None or not self.armed or self.config.on_exit == "none":
            return
        if self.config.on_exit == "land":
            logger.info("requesting landing (MAV_CMD_NAV_LAND)")
            # param4..7 NaN: current yaw and position
            self._commands.run(mavlink2.MAV_CMD_NAV_LAND, 0, 0, 0, *[math.nan] * 4)
        else:
            logger.info("requesting disarm")
            self._commands.run(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        try:
            self.close()
        except PlantError:
            if exc is None:
                raise
            # the error that ended the block matters more; close() has logged its own
