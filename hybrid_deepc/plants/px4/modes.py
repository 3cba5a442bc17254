"""PX4 flight modes as MAVLink carries them in ``HEARTBEAT.custom_mode``.

PX4 packs its mode into the 32-bit ``custom_mode``: bits 16-23 hold the main
mode, bits 24-31 the sub mode (used by AUTO), bits 0-15 are reserved. The
HEARTBEAT's ``base_mode`` has ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` set when
``custom_mode`` is meaningful and ``MAV_MODE_FLAG_SAFETY_ARMED`` when armed.
``MAV_CMD_DO_SET_MODE`` takes the same numbers: param1 the base mode flags,
param2 the main mode, param3 the sub mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class MainMode(IntEnum):
    """PX4 main modes (``PX4_CUSTOM_MAIN_MODE``)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class AutoSubMode(IntEnum):
    """PX4 sub modes of AUTO (``PX4_CUSTOM_SUB_MODE_AUTO``)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 flight mode: main mode and, for AUTO, sub mode (0 = none)."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        """The HEARTBEAT ``custom_mode`` word of this mode."""
        return (self.main & 0xFF) << 16 | (self.sub & 0xFF) << 24

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode:
        """Decode a HEARTBEAT ``custom_mode`` word."""
        return cls(main=(custom_mode >> 16) & 0xFF, sub=(custom_mode >> 24) & 0xFF)

    @property
    def name(self) -> str:
        """Human-readable name, e.g. ``OFFBOARD`` or ``AUTO.LAND``."""
        try:
            main = MainMode(self.main).name
        except ValueError:
            return f"UNKNOWN({self.main})"
        if self.main == MainMode.AUTO and self.sub:
            try:
                return f"{main}.{AutoSubMode(self.sub).name}"
            except ValueError:
                return f"{main}.UNKNOWN({self.sub})"
        return main


OFFBOARD = Px4Mode(MainMode.OFFBOARD)
AUTO_LAND = Px4Mode(MainMode.AUTO, AutoSubMode.LAND)
AUTO_LOITER = Px4Mode(MainMode.AUTO, AutoSubMode.LOITER)
