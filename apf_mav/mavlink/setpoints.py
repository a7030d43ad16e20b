"""A guidance command as the SET_ATTITUDE_TARGET an autopilot obeys (ArduPlane GUIDED, PX4 OFFBOARD).

roll = bank command; pitch = :func:`apf_mav.core.airframe.pitch_from_gamma` of the flight-path command
(with its angle of attack at the airspeed flown and the commanded load factor, when the airframe has a
lift curve); thrust = thrust / maximum thrust (0..1). ArduPlane: type_mask 132 (bit 128 set, roll and
pitch rate bits clear: roll and pitch from ``q``; yaw-rate bit set: yaw left to ArduPlane, no rudder
demand), ``q`` carries yaw 0, unused. PX4: mask 7 (the attitude, no body rates), yaw the current
heading (its fixed-wing attitude controller coordinates the turn itself). See ArduPlane's
``handle_set_attitude_target`` (ArduPlane/GCS_Mavlink.cpp) and PX4's ``mavlink_receiver``.
"""

from __future__ import annotations

import math

from ..core.airframe import Airframe, pitch_from_gamma
from ..core.frames import euler_to_quaternion, thrust_fraction
from ..core.types import Command
from .messages import IGNORE_ATTITUDE, IGNORE_PITCH_RATE, IGNORE_ROLL_RATE, IGNORE_YAW_RATE, SetAttitudeTarget
from .modes import Autopilot

TYPE_MASK: dict[str, int] = {
    "ardupilot": IGNORE_ATTITUDE | IGNORE_YAW_RATE,
    "px4": IGNORE_ROLL_RATE | IGNORE_PITCH_RATE | IGNORE_YAW_RATE,
}


def attitude_target(
    cmd: Command, airframe: Airframe, autopilot: Autopilot, heading_rad: float, airspeed_mps: float | None = None
) -> tuple[int, tuple[float, float, float, float], float]:
    """(type_mask, q, thrust) for a guidance command; refuses (ValueError) anything non-finite or past 90 deg.

    ``airspeed_mps`` (the aircraft's, now) gives the angle of attack of an airframe with a lift curve.
    """
    roll = cmd.bank_rad
    pitch = pitch_from_gamma(airframe, cmd.gamma_rad, airspeed_mps, cmd.load_factor)
    yaw = heading_rad if autopilot == "px4" else 0.0
    isfinite = math.isfinite
    if not (isfinite(roll) and isfinite(pitch) and isfinite(yaw) and isfinite(cmd.thrust_n)):
        raise ValueError(f"refusing a non-finite command {(roll, pitch, yaw, cmd.thrust_n)!r}")
    if abs(roll) > math.pi / 2 or abs(pitch) > math.pi / 2:
        raise ValueError(f"refusing an out-of-range attitude roll={roll!r} pitch={pitch!r}")
    q = euler_to_quaternion(roll, pitch, yaw)
    return TYPE_MASK[autopilot], q, thrust_fraction(cmd.thrust_n, airframe.thrust_max_n)


def time_boot_ms(t_s: float) -> int:
    """MAVLink's uint32 milliseconds of a vehicle time (a command carries the time of the state it was made on)."""
    return int(round(t_s * 1000.0)) & 0xFFFFFFFF


def setpoint(cmd: Command, airframe: Airframe, autopilot: Autopilot, heading_rad: float, t_s: float,
             target: tuple[int, int], airspeed_mps: float | None = None) -> SetAttitudeTarget:  # fmt: skip
    """The SET_ATTITUDE_TARGET record for ``cmd`` made on the state of vehicle time ``t_s``."""
    mask, q, thrust = attitude_target(cmd, airframe, autopilot, heading_rad, airspeed_mps)
    return SetAttitudeTarget(time_boot_ms(t_s), target[0], target[1], mask, q, thrust)
