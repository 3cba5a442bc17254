"""Typed errors of the PX4 adapter; all are :class:`~hybrid_deepc.plants.PlantError`."""

from __future__ import annotations

from hybrid_deepc.plants.base import PlantError


class Px4Error(PlantError):
    """The PX4 adapter cannot go on (connection, handshake, wrong autopilot)."""


class MessageTimeout(Px4Error):
    """An expected MAVLink message did not arrive in time.

    Attributes
    ----------
    message : str
        The MAVLink message (or command acknowledgement) that timed out.
    timeout : float
        How long the adapter waited (s).
    """

    def __init__(self, message: str, timeout: float, detail: str = "") -> None:
        text = f"no {message} from the autopilot within {timeout:.2f} s"
        super().__init__(f"{text}: {detail}" if detail else text)
        self.message = message
        self.timeout = timeout


class CommandRejected(Px4Error):
    """The autopilot answered a COMMAND_LONG with a result other than MAV_RESULT_ACCEPTED.

    Attributes
    ----------
    command : str
        The command name, e.g. ``MAV_CMD_DO_SET_MODE``.
    result : int
        The ``MAV_RESULT`` value of the COMMAND_ACK.
    result_name : str
        Its name, e.g. ``MAV_RESULT_TEMPORARILY_REJECTED``.
    """

    def __init__(self, command: str, result: int, result_name: str, detail: str = "") -> None:
        text = f"autopilot answered {command} with {result_name} ({result})"
        super().__init__(f"{text}: {detail}" if detail else text)
        self.command = command
        self.result = result
        self.result_name = result_name


class AmbiguousAutopilot(Px4Error):
    """More than one PX4 autopilot answered and none was named (``Px4Config.target_system``).

    Attributes
    ----------
    candidates : tuple of str
        The autopilots heard, e.g. ``system 2 component 1 (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4)``.
    """

    def __init__(self, candidates: tuple[str, ...]) -> None:
        super().__init__(
            f"{len(candidates)} PX4 autopilots on the link: {'; '.join(candidates)}; "
            "name the one to fly with Px4Config.target_system"
        )
        self.candidates = candidates
