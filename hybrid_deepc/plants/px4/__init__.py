"""PX4 over MAVLink: the :class:`Px4Plant` adapter and the :class:`LoopbackAutopilot`.

Modules, one job each: :mod:`.thrust` (newtons <-> normalised thrust),
:mod:`.frames` (NED/FRD <-> z-up), :mod:`.modes` (PX4 custom modes),
:mod:`.link` (the shared pymavlink connection), :mod:`.monitor` (link
health), :mod:`.commands` (COMMAND_LONG / COMMAND_ACK), :mod:`.receiver`
and :mod:`.streamer` (the two link threads), :mod:`.telemetry` (messages ->
:class:`~hybrid_deepc.plants.Measurement`), :mod:`.plant` (the adapter),
:mod:`.loopback` (the simulated autopilot) and :mod:`.loopback_streams` (what
it publishes).
"""

from hybrid_deepc.plants.px4.errors import (
    AmbiguousAutopilot,
    CommandRejected,
    MessageTimeout,
    Px4Error,
)
from hybrid_deepc.plants.px4.loopback import (
    LoopbackAutopilot,
    LoopbackConfig,
    LoopbackStats,
    loopback_plant,
)
from hybrid_deepc.plants.px4.modes import AutoSubMode, MainMode, Px4Mode
from hybrid_deepc.plants.px4.plant import Px4Config, Px4Plant, Px4Stats
from hybrid_deepc.plants.px4.receiver import ReceiveCounts
from hybrid_deepc.plants.px4.telemetry import RangeContactModel
from hybrid_deepc.plants.px4.thrust import ThrustLimits, ThrustModel, thrust_command

__all__ = [
    "AmbiguousAutopilot",
    "AutoSubMode",
    "CommandRejected",
    "LoopbackAutopilot",
    "LoopbackConfig",
    "LoopbackStats",
    "MainMode",
    "MessageTimeout",
    "Px4Config",
    "Px4Error",
    "Px4Mode",
    "Px4Plant",
    "Px4Stats",
    "RangeContactModel",
    "ReceiveCounts",
    "ThrustLimits",
    "ThrustModel",
    "loopback_plant",
    "thrust_command",
]
