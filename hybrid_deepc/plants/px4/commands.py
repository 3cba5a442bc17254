"""COMMAND_LONG with acknowledgement: send, wait for the COMMAND_ACK, retry, judge the result.

An unanswered command is resent (MAVLink's command protocol: the same command
with ``confirmation`` counting the resends) with a bounded backoff: the first
attempt waits ``timeout`` for its COMMAND_ACK, each further one twice as long
as the one before, at most :data:`MAX_BACKOFF` times ``timeout``. On a lossy
link a command and its acknowledgement are both lost now and then; the
resends make a command fail only when ``retries + 1`` attempts in a row are.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from hybrid_deepc.plants.px4.errors import CommandRejected, MessageTimeout
from hybrid_deepc.plants.px4.link import MavlinkLink, mavlink2

logger = logging.getLogger(__name__)

#: The longest wait of one attempt, in units of the first attempt's.
MAX_BACKOFF = 4.0


def command_name(command: int) -> str:
    """``MAV_CMD_...`` name of a command id."""
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD({command})"


def result_name(result: int) -> str:
    """``MAV_RESULT_...`` name of a result value."""
    entry = mavlink2.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT({result})"


class CommandClient:
    """Sends COMMAND_LONG to the autopilot and waits for the matching COMMAND_ACK.

    The receive thread hands every COMMAND_ACK from the autopilot to
    :meth:`deliver`; :meth:`run` blocks the calling thread until the answer.

    Parameters
    ----------
    link : MavlinkLink
        Where to send.
    timeout : float
        Time to wait for the acknowledgement of the first attempt (s); later
        attempts wait longer (see the module docstring).
    retries : int
        Resends (with increasing ``confirmation``) after a silent attempt.
    """

    def __init__(self, link: MavlinkLink, timeout: float, retries: int) -> None:
        self._link = link
        self._timeout = timeout
        self._retries = retries
        self._target = (0, 0)
        self._acks: dict[int, Any] = {}
        self._ready = threading.Condition()

    def set_target(self, system: int, component: int) -> None:
        """The autopilot the commands are addressed to."""
        self._target = (system, component)

    def deliver(self, ack: Any) -> None:
        """Hand over a COMMAND_ACK received from the autopilot."""
        with self._ready:
            self._acks[ack.command] = ack
            self._ready.notify_all()

    def run(self, command: int, *params: float) -> None:
        """Send ``command`` with up to seven ``params`` and wait until it is accepted.

        ``MAV_RESULT_IN_PROGRESS`` extends the wait of the attempt by its timeout.

        Raises
        ------
        CommandRejected
            The autopilot answered with any other result than MAV_RESULT_ACCEPTED.
        MessageTimeout
            No COMMAND_ACK after all attempts.
        """
        name = command_name(command)
        padded = [float(p) for p in params] + [0.0] * (7 - len(params))
        system, component = self._target
        waited = 0.0
        for confirmation in range(self._retries + 1):
            timeout = self._timeout * min(2.0**confirmation, MAX_BACKOFF)
            waited += timeout
            with self._ready:
                self._acks.pop(command, None)
            self._link.send(
                self._link.mav.command_long_encode(
                    system, component, command, confirmation, *padded
                )
            )
            ack = self._wait(command, timeout)
            if ack is None:
                logger.debug("%s: no COMMAND_ACK (attempt %d)", name, confirmation + 1)
                continue
            if ack.result == mavlink2.MAV_RESULT_ACCEPTED:
                logger.debug("%s accepted", name)
                return
            raise CommandRejected(name, ack.result, result_name(ack.result))
        raise MessageTimeout(f"COMMAND_ACK for {name}", waited, f"{self._retries + 1} attempts")

    def _wait(self, command: int, timeout: float) -> Any | None:
        deadline = time.monotonic() + timeout
        with self._ready:
            while True:
                ack = self._acks.pop(command, None)
                if ack is not None and ack.result != mavlink2.MAV_RESULT_IN_PROGRESS:
                    return ack
                if ack is not None:
                    deadline = time.monotonic() + timeout
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return None
                self._ready.wait(remaining)
