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

from apf_mav.mavlink.modes import ARDUPLANE_MODES, PX4_AUTO_SUB, PX4_MAIN, px4_custom_mode

__all__ = ["Mode", "px4_custom_mode", "encode_custom_mode", "decode_custom_mode", "decode_px4", "mode_name"]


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


ARDUPILOT = "ardupilot"
PX4 = "px4"
FLAVOURS = (ARDUPILOT, PX4)

# the numbers come from apf_mav.mavlink.modes, the one table of them that the bridge reads too
ARDUPLANE_NUMBERS: dict[Mode, int] = {mode: ARDUPLANE_MODES[mode.value] for mode in Mode}

# (main mode, sub mode, PX4's name); the plant's GUIDED is PX4's OFFBOARD, its FBWA ALTCTL, its CIRCLE POSCTL
_PX4_OF = {
    Mode.MANUAL: ("MANUAL", None),
    Mode.FBWA: ("ALTCTL", None),
    Mode.CIRCLE: ("POSCTL", None),
    Mode.STABILIZE: ("STABILIZED", None),
    Mode.TAKEOFF: ("AUTO", "TAKEOFF"),
    Mode.LOITER: ("AUTO", "LOITER"),
    Mode.AUTO: ("AUTO", "MISSION"),
    Mode.RTL: ("AUTO", "RTL"),
    Mode.GUIDED: ("OFFBOARD", None),
}
PX4_MODES: dict[Mode, tuple[int, int, str]] = {
    mode: (PX4_MAIN[main], PX4_AUTO_SUB[sub] if sub else 0, f"{main}.{sub}" if sub else main)
    for mode, (main, sub) in _PX4_OF.items()
}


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
