"""Frame and unit conversions, each in one tested function.

Inside apf-mav positions are local NED (north, east, down) in metres about the
mission origin and angles are radians. The paper's z (and every file people
type) is altitude, up. Heading psi is measured from north, positive toward east,
which makes it MAVLink's yaw. Geodetic <-> local NED lives in :mod:`apf_mav.core.geo`.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % TWO_PI - math.pi


def wrap_2pi(angle_rad: float) -> float:
    """Wrap an angle to [0, 2 pi)."""
    return angle_rad % TWO_PI


def down_from_alt(alt_m: float) -> float:
    """NED down coordinate from an altitude above the local origin (up positive)."""
    return -alt_m


def alt_from_down(down_m: float) -> float:
    """Altitude above the local origin from an NED down coordinate."""
    return -down_m


def velocity_ned(speed_mps: float, heading_rad: float, gamma_rad: float) -> tuple[float, float, float]:
    """Eqs. (3)-(5) in NED: velocity along heading psi and flight-path angle gamma (climb positive)."""
    horizontal = speed_mps * math.cos(gamma_rad)
    return (horizontal * math.cos(heading_rad), horizontal * math.sin(heading_rad), -speed_mps * math.sin(gamma_rad))


def course_speed(vn_mps: float, ve_mps: float) -> tuple[float, float]:
    """The horizontal course (rad from north, in (-pi, pi]) and ground speed of a NED velocity: the inverse of
    :func:`velocity_ned`'s horizontal part at gamma = 0 (a track's heading and speed, as ADSB_VEHICLE carries)."""
    return math.atan2(ve_mps, vn_mps), math.hypot(vn_mps, ve_mps)


def flight_path_angle(vn_mps: float, ve_mps: float, vd_mps: float) -> float:
    """The flight-path angle (climb positive) of a NED velocity: the inverse of :func:`velocity_ned`'s gamma."""
    return math.atan2(-vd_mps, math.hypot(vn_mps, ve_mps))


def euler_to_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) rotating LOCAL_NED into BODY_FRD for aerospace Z-Y-X Euler angles.

    This is MAVLink's SET_ATTITUDE_TARGET ``q`` convention: yaw about down, then pitch, then roll.
    """
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians from a unit quaternion (w, x, y, z); the inverse of the above."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def thrust_fraction(thrust_n: float, thrust_max_n: float) -> float:
    """MAVLink's thrust 0..1 (a fraction of maximum thrust) from newtons, clamped to 0..1."""
    f = thrust_n / thrust_max_n
    return 0.0 if not f > 0.0 else 1.0 if f > 1.0 else f


def thrust_newtons(fraction: float, thrust_max_n: float) -> float:
    """Newtons from MAVLink's thrust fraction 0..1 (clamped)."""
    f = 0.0 if not fraction > 0.0 else 1.0 if fraction > 1.0 else fraction
    return f * thrust_max_n
