"""Local NED about a home point <-> WGS-84 geodetic, flat-earth (one function pair).

The plant flies in NED metres about its home; MAVLink wants latitude, longitude and
altitude. Over the few kilometres a SITL flight covers, a tangent plane at home is
exact to centimetres: north and east scale by the WGS-84 meridian and prime-vertical
radii of curvature at the home latitude (plus the home altitude). Altitudes are AMSL
metres (``alt_m = home.alt_m - down_m``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


@dataclass(frozen=True, slots=True)
class Home:
    """The local origin: latitude and longitude in degrees, altitude AMSL in metres."""

    lat_deg: float = -35.363261
    lon_deg: float = 149.165230
    alt_m: float = 584.0

    def radii_m(self) -> tuple[float, float]:
        """(meridian, prime-vertical) radii of curvature at home, each plus the home altitude."""
        s = math.sin(math.radians(self.lat_deg))
        w = 1.0 - WGS84_E2 * s * s
        r_meridian = WGS84_A_M * (1.0 - WGS84_E2) / (w * math.sqrt(w))
        r_prime = WGS84_A_M / math.sqrt(w)
        return r_meridian + self.alt_m, r_prime + self.alt_m


def ned_to_geodetic(home: Home, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m AMSL) of a point ``north_m, east_m, down_m`` about ``home``."""
    r_m, r_n = home.radii_m()
    lat = home.lat_deg + math.degrees(north_m / r_m)
    lon = home.lon_deg + math.degrees(east_m / (r_n * math.cos(math.radians(home.lat_deg))))
    return lat, lon, home.alt_m - down_m


def geodetic_to_ned(home: Home, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """(north_m, east_m, down_m) about ``home`` of a point at ``lat_deg, lon_deg, alt_m`` AMSL."""
    r_m, r_n = home.radii_m()
    north = math.radians(lat_deg - home.lat_deg) * r_m
    east = math.radians(lon_deg - home.lon_deg) * r_n * math.cos(math.radians(home.lat_deg))
    return north, east, home.alt_m - alt_m
