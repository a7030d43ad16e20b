"""Frame and unit conversions, each in one tested function.

Inside apf-mav positions are local NED (north, east, down) in metres about the
mission origin and angles are radians. The paper's z (and every file people
type) is altitude, up. Heading psi is measured from north, positive toward east,
which makes it MAVLink's yaw.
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
