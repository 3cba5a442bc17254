"""The transmit thread: the companion HEARTBEAT and the SET_ATTITUDE_TARGET stream.

PX4 stays in OFFBOARD only while setpoints keep arriving (faster than 2 Hz),
so they are sent from this thread at a fixed rate, whatever the controller is
doing; a new setpoint from the controller goes out at once (when
``send_on_update``) and is then repeated at the stream rate. Before every
send the :class:`~hybrid_deepc.plants.px4.monitor.LinkMonitor` is asked
whether the autopilot is still there: once the link is lost the thread stops
the setpoint stream for good and only keeps its 1 Hz heartbeat.
"""

from __future__ import annotations

import logging
import threading
import time

from hybrid_deepc.plants.px4.frames import Quaternion
from hybrid_deepc.plants.px4.link import MavlinkLink, mavlink2
from hybrid_deepc.plants.px4.monitor import LinkMonitor

logger = logging.getLogger(__name__)

#: SET_ATTITUDE_TARGET type_mask: use the attitude and the thrust, ignore the body rates.
ATTITUDE_AND_THRUST = (
    mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)

#: Period of the companion HEARTBEAT (s); MAVLink expects 1 Hz.
HEARTBEAT_PERIOD_S = 1.0


class SetpointStreamer:
    """Background thread sending HEARTBEAT at 1 Hz and, while enabled, SET_ATTITUDE_TARGET.

    Parameters
    ----------
    link : MavlinkLink
        Where to send.
    monitor : LinkMonitor
        Consulted before every setpoint; a lost link stops the stream.
    rate_hz : float
        Setpoint stream rate (Hz) when no new setpoint comes.
    send_on_update : bool
        Send a new setpoint at once instead of at the next stream tick.
    """

    def __init__(
        self, link: MavlinkLink, monitor: LinkMonitor, rate_hz: float, send_on_update: bool
    ) -> None:
        self._link = link
        self._monitor = monitor
        self._period = 1.0 / rate_hz
        self._send_on_update = send_on_update
        self._target = (0, 0)
        self._setpoint: tuple[Quaternion, float] = ((1.0, 0.0, 0.0, 0.0), 0.0)
        self._fresh = False
        self._enabled = False
        self._stopping = False
        self._wake = threading.Event()
        self._start_time = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="px4-setpoint-stream", daemon=True)
        self.setpoints_sent = 0
        self.heartbeats_sent = 0
        self.error: BaseException | None = None

    def start(self) -> None:
        """Start the thread (heartbeats begin at once, setpoints after :meth:`enable`)."""
        self._thread.start()

    def set_target(self, system: int, component: int) -> None:
        """The autopilot the setpoints are addressed to."""
        self._target = (system, component)

    def set_setpoint(self, q_ned: Quaternion, thrust: float) -> None:
        """The new setpoint: FRD -> NED attitude and normalised thrust in [0, 1]."""
        self._setpoint = (q_ned, thrust)
        if self._send_on_update:
            self._fresh = True
            self._wake.set()

    @property
    def setpoint(self) -> tuple[Quaternion, float]:
        """The setpoint being streamed: FRD -> NED attitude and normalised thrust."""
        return self._setpoint

    def enable(self) -> None:
        """Start streaming setpoints."""
        self._enabled = True
        self._wake.set()

    def disable(self) -> None:
        """Stop streaming setpoints (heartbeats go on)."""
        self._enabled = False

    @property
    def streaming(self) -> bool:
        """Whether setpoints are being sent."""
        return self._enabled

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread and join it."""
        self._stopping = True
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _run(self) -> None:
        try:
            self._loop()
        except Exception as error:  # reported through step(); the thread must not die silently
            logger.exception("setpoint stream thread failed")
            self.error = error
            self._enabled = False

    def _loop(self) -> None:
        next_heartbeat = time.monotonic()
        next_setpoint = next_heartbeat
        while not self._stopping:
            now = time.monotonic()
            if now >= next_heartbeat:
                self._send_heartbeat()
                next_heartbeat = max(next_heartbeat + HEARTBEAT_PERIOD_S, now)
            if self._enabled:
                lost = self._monitor.check(now)
                if lost is not None:
                    self._enabled = False
                    logger.error("link lost, setpoint stream stopped: %s", lost)
                elif self._fresh or now >= next_setpoint:
                    self._fresh = False
                    self._send_setpoint(now)
                    next_setpoint = now + self._period
            deadline = min(next_heartbeat, next_setpoint) if self._enabled else next_heartbeat
            self._wake.wait(max(0.0, deadline - time.monotonic()))
            self._wake.clear()

    def _send_heartbeat(self) -> None:
        self._link.send(
            self._link.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink2.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink2.MAV_STATE_ACTIVE,
            )
        )
        self.heartbeats_sent += 1

    def _send_setpoint(self, now: float) -> None:
        q_ned, thrust = self._setpoint
        system, component = self._target
        self._link.send(
            self._link.mav.set_attitude_target_encode(
                int((now - self._start_time) * 1e3) & 0xFFFFFFFF,
                system,
                component,
                ATTITUDE_AND_THRUST,
                list(q_ned),
                0.0,
                0.0,
                0.0,
                thrust,
            )
        )
        self.setpoints_sent += 1
