"""Flight modes and their numbers on the wire, for ArduPlane and PX4 (pure, no pymavlink).

Inside the plant a mode is a :class:`Mode`; HEARTBEAT ``custom_mode`` numbers exist only here.

* ArduPlane: ``custom_mode`` is the mode number itself (MANUAL 0, CIRCLE 1, STABILIZE 2,
  FBWA 5, AUTO 10, RTL 11, LOITER 12, TAKEOFF 13, GUIDED 15).
* PX4: ``custom_mode`` packs the main mode in bits 16-23 and the sub mode in bits 24-31
  (MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, OFFBOARD 6, STABILIZED 7; AUTO sub modes TAKEOFF 2,
  LOITER 3, MISSION 4, RTL 5). The plant's GUIDED is PX4's OFFBOARD.
"""

from __future__ import annotations

import enum


class Mode(enum.Enum):
    MANUAL = "MANUAL"
    CIRCLE = "CIRCLE"
    STABILIZE = "STABILIZE"
    FBWA = "FBWA"
    AUTO = "AUTO"
    RTL = "RTL"
    LOITER = "LOITER"
    TAKEOFF = "TAKEOFF"
    GUIDED = "GUIDED"


FLAVOURS = ("ardupilot", "px4")

ARDUPLANE_NUMBERS: dict[Mode, int] = {
    Mode.MANUAL: 0,
    Mode.CIRCLE: 1,
    Mode.STABILIZE: 2,
    Mode.FBWA: 5,
    Mode.AUTO: 10,
    Mode.RTL: 11,
    Mode.LOITER: 12,
    Mode.TAKEOFF: 13,
    Mode.GUIDED: 15,
}

# (main mode, sub mode, PX4's name)
PX4_MODES: dict[Mode, tuple[int, int, str]] = {
    Mode.MANUAL: (1, 0, "MANUAL"),
    Mode.FBWA: (2, 0, "ALTCTL"),
    Mode.CIRCLE: (3, 0, "POSCTL"),
    Mode.STABILIZE: (7, 0, "STABILIZED"),
    Mode.TAKEOFF: (4, 2, "AUTO.TAKEOFF"),
    Mode.LOITER: (4, 3, "AUTO.LOITER"),
    Mode.AUTO: (4, 4, "AUTO.MISSION"),
    Mode.RTL: (4, 5, "AUTO.RTL"),
    Mode.GUIDED: (6, 0, "OFFBOARD"),
}


def px4_custom_mode(main: int, sub: int) -> int:
    """PX4's packed custom_mode: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


def encode_custom_mode(flavour: str, mode: Mode) -> int:
    """HEARTBEAT ``custom_mode`` of ``mode`` for ``flavour`` ("ardupilot" or "px4")."""
    if flavour == "px4":
        main, sub, _ = PX4_MODES[mode]
        return px4_custom_mode(main, sub)
    return ARDUPLANE_NUMBERS[mode]


def decode_custom_mode(flavour: str, custom_mode: int) -> Mode | None:
    """The mode a ``custom_mode`` (SET_MODE, HEARTBEAT) names, or None if the plant has no such mode."""
    if flavour == "px4":
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return decode_px4(main, sub)
    for mode, number in ARDUPLANE_NUMBERS.items():
        if number == custom_mode:
            return mode
    return None


def decode_px4(main: int, sub: int) -> Mode | None:
    """PX4 (main, sub) as in MAV_CMD_DO_SET_MODE param2, param3; a sub mode of 0 under AUTO means MISSION."""
    if main == 4 and sub == 0:
        sub = 4
    for mode, (m, s, _) in PX4_MODES.items():
        if m == main and (s == sub or main != 4):
            return mode
    return None


def mode_name(flavour: str, mode: Mode) -> str:
    """The name a ground station shows for ``mode``."""
    return PX4_MODES[mode][2] if flavour == "px4" else mode.value
