"""Flight-mode numbers of the two autopilot families, without pymavlink.

ArduPlane puts its mode number in HEARTBEAT.custom_mode (MAV_AUTOPILOT_ARDUPILOTMEGA = 3);
PX4 (MAV_AUTOPILOT_PX4 = 12) packs a main mode in bits 16-23 and a sub mode in bits 24-31
(``px4_custom_mode.h``). Both the plant and the bridge use these tables.
"""

from __future__ import annotations

from typing import Literal

from .messages import MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CommandLong, command_long

Autopilot = Literal["ardupilot", "px4"]

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

# ArduPlane's mode numbers (ArduPlane/mode.h, enum Number)
ARDUPLANE_MODES: dict[str, int] = {
    "MANUAL": 0,
    "CIRCLE": 1,
    "STABILIZE": 2,
    "TRAINING": 3,
    "ACRO": 4,
    "FBWA": 5,
    "FBWB": 6,
    "CRUISE": 7,
    "AUTOTUNE": 8,
    "AUTO": 10,
    "RTL": 11,
    "LOITER": 12,
    "TAKEOFF": 13,
    "AVOID_ADSB": 14,
    "GUIDED": 15,
    "INITIALISING": 16,
    "QSTABILIZE": 17,
    "QHOVER": 18,
    "QLOITER": 19,
    "QLAND": 20,
    "QRTL": 21,
    "QAUTOTUNE": 22,
    "QACRO": 23,
    "THERMAL": 24,
    "LOITER_ALT_QLAND": 25,
}

# PX4 main and AUTO sub modes (px4_custom_mode.h)
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7, "RATTITUDE": 8}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "FOLLOW_TARGET": 8}

# the names apf-mav uses for the modes it needs, per autopilot
_PX4_NAMED: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "STABILIZED": (7, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "OFFBOARD": (6, 0),
    "LOITER": (4, 3),
    "RTL": (4, 5),
    "AUTO": (4, 4),  # AUTO.MISSION
    "TAKEOFF": (4, 2),
    "LAND": (4, 6),
}


def guided_mode(autopilot: Autopilot) -> str:
    """The mode in which the autopilot obeys SET_ATTITUDE_TARGET."""
    return "OFFBOARD" if autopilot == "px4" else "GUIDED"


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's packed custom_mode: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


def mode_number(autopilot: Autopilot, name: str) -> int:
    """HEARTBEAT/SET_MODE custom_mode for a mode name; KeyError for an unknown one."""
    name = name.upper()
    if autopilot == "px4":
        main, sub = _PX4_NAMED[name]
        return px4_custom_mode(main, sub)
    return ARDUPLANE_MODES[name]


def mode_requests(autopilot: Autopilot, target: tuple[int, int], name: str) -> tuple[CommandLong]:
    """How to ask ``target`` (system, component) for mode ``name``: MAV_CMD_DO_SET_MODE (PX4 takes the main and
    sub mode as params 2 and 3, ArduPilot the mode number as param 2), which both acknowledge.

    One request per try (issue 16): with SET_MODE beside it, as before, PX4 acted on both, changed mode twice and
    logged a lost command ack. The session repeats the request each second until the heartbeat shows the mode."""
    number = mode_number(autopilot, name)
    flag = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if autopilot == "px4":
        params: tuple[float, ...] = (flag, (number >> 16) & 0xFF, (number >> 24) & 0xFF)
    else:
        params = (flag, number)
    return (command_long(target, MAV_CMD_DO_SET_MODE, *params),)


def mode_name(autopilot: Autopilot, custom_mode: int) -> str:
    """The name of a HEARTBEAT custom_mode ("UNKNOWN(n)" if it has none)."""
    if autopilot == "px4":
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        for name, (m, s) in _PX4_NAMED.items():
            if m == main and (s == sub or (s == 0 and main != 4)):
                return name
        return f"UNKNOWN({custom_mode})"
    for name, number in ARDUPLANE_MODES.items():
        if number == custom_mode:
            return name
    return f"UNKNOWN({custom_mode})"


def autopilot_of_heartbeat(autopilot_id: int) -> Autopilot | None:
    if autopilot_id == MAV_AUTOPILOT_PX4:
        return "px4"
    if autopilot_id == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    return None
