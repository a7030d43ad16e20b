"""Geodetic <-> local NED about a mission origin, and MAVLink's integer units.

The local frame is the one autopilots use for LOCAL_POSITION_NED: a flat-earth
(equirectangular) frame about the origin on the WGS-84 ellipsoid, with

* north = (lat - lat0) * (M0 + h0),        M0 the meridian radius of curvature at lat0,
* east  = (lon - lon0) * (N0 + h0) cos lat0, N0 the prime-vertical radius at lat0,
* down  = -(alt - h0),                     alt and h0 AMSL: down is an altitude DIFFERENCE,

angles in radians, h0 the origin's altitude. Down is deliberately not the true tangent-plane
down (that would put a point 5 km away at the origin's altitude about 2 m "below" the plane):
ArduPilot and PX4 both report local down as the altitude difference, and a relative-altitude
waypoint of 50 m must be 50 m above home wherever it is.

The conversion is linear, so ``ned_to_geodetic`` inverts ``geodetic_to_ned`` exactly (to
rounding), and it costs a few multiplications: it is fit for a MAVLink-rate loop. Its only
approximation is the flat-earth one: distances from the origin are within about 2e-4 of the
WGS-84 geodesic out to 5 km (the east scale is that of the origin's parallel), and local
distances between nearby points are far better. It is not meant beyond about 100 km.

Beware mixing frames: ArduPilot's own local frame scales both axes with a SPHERE of radius
6378100 m (1e-3 deg of latitude = 111.32 m, against 110.95 m on WGS-84 at -35.36 deg), PX4
with 6371000 m. Positions from LOCAL_POSITION_NED and waypoints converted here differ by
about 0.3 % of their distance from the origin (3 m per km); convert the vehicle's
GLOBAL_POSITION_INT with :func:`geodetic_to_ned` too and every position shares one frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import InputError

WGS84_A_M = 6378137.0  # semi-major axis
WGS84_F = 1.0 / 298.257223563  # flattening
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
MAX_ORIGIN_LAT_DEG = 89.0  # the flat frame's east scale vanishes at the poles


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """The local frame's origin: WGS-84 latitude and longitude in degrees, altitude AMSL in metres.

    Also used for a home position. The radii of curvature are computed once, here.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    _m_per_rad_north: float = field(init=False, repr=False, compare=False)
    _m_per_rad_east: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for key in ("lat_deg", "lon_deg", "alt_m"):
            v = getattr(self, key)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(f"origin.{key}", f"must be a finite number, got {v!r}")
        if abs(self.lat_deg) > MAX_ORIGIN_LAT_DEG:
            raise InputError("origin.lat_deg", f"must be within +-{MAX_ORIGIN_LAT_DEG:g} deg, got {self.lat_deg!r}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise InputError("origin.lon_deg", f"must be within -180..180 deg, got {self.lon_deg!r}")
        lat = math.radians(self.lat_deg)
        s = math.sin(lat)
        w = 1.0 - WGS84_E2 * s * s
        meridian = WGS84_A_M * (1.0 - WGS84_E2) / (w * math.sqrt(w))  # M
        prime_vertical = WGS84_A_M / math.sqrt(w)  # N
        object.__setattr__(self, "_m_per_rad_north", meridian + self.alt_m)
        object.__setattr__(self, "_m_per_rad_east", (prime_vertical + self.alt_m) * math.cos(lat))


def _wrap_180(deg: float) -> float:
    """Wrap a longitude difference to [-180, 180)."""
    return (deg + 180.0) % 360.0 - 180.0


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float, origin: GeoOrigin) -> tuple[float, float, float]:
    """Local (north_m, east_m, down_m) of a WGS-84 point with altitude AMSL, about ``origin``."""
    north = math.radians(lat_deg - origin.lat_deg) * origin._m_per_rad_north
    east = math.radians(_wrap_180(lon_deg - origin.lon_deg)) * origin._m_per_rad_east
    return (north, east, origin.alt_m - alt_m)


def ned_to_geodetic(north_m: float, east_m: float, down_m: float, origin: GeoOrigin) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m AMSL) of a local NED point about ``origin``; inverse of :func:`geodetic_to_ned`."""
    lat = origin.lat_deg + math.degrees(north_m / origin._m_per_rad_north)
    lon = origin.lon_deg + math.degrees(east_m / origin._m_per_rad_east)
    if not -180.0 <= lon < 180.0:
        lon = _wrap_180(lon)
    return (lat, lon, origin.alt_m - down_m)


def alt_rel_from_down(down_m: float, origin: GeoOrigin, home: GeoOrigin) -> float:
    """The altitude above ``home`` of local down ``down_m`` about ``origin`` (a relative-altitude item's z)."""
    return origin.alt_m - down_m - home.alt_m


def down_from_alt_rel(alt_rel_m: float, origin: GeoOrigin, home: GeoOrigin) -> float:
    """Local down about ``origin`` of an altitude ``alt_rel_m`` above ``home``; inverse of :func:`alt_rel_from_down`."""
    return origin.alt_m - home.alt_m - alt_rel_m


def deg_from_e7(value_e7: int) -> float:
    """Degrees from MAVLink's integer degE7 (MISSION_ITEM_INT x/y, GLOBAL_POSITION_INT lat/lon)."""
    return value_e7 / 1e7  # division: 1491652300 gives exactly float("149.16523")


def e7_from_deg(value_deg: float) -> int:
    """MAVLink's integer degE7 from degrees, rounded to the nearest unit (about 1.1 cm of latitude)."""
    return round(value_deg * 1e7)


def m_from_mm(value_mm: int) -> float:
    """Metres from MAVLink's integer millimetres (GLOBAL_POSITION_INT alt, relative_alt; GPS_GLOBAL_ORIGIN)."""
    return value_mm / 1e3


def origin_from_mavlink(latitude_e7: int, longitude_e7: int, altitude_mm: int) -> GeoOrigin:
    """A :class:`GeoOrigin` from GPS_GLOBAL_ORIGIN or HOME_POSITION fields (degE7, degE7, mm AMSL)."""
    return GeoOrigin(deg_from_e7(latitude_e7), deg_from_e7(longitude_e7), m_from_mm(altitude_mm))
