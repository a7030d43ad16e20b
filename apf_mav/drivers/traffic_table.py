"""The traffic a link brings, as tracks for the guidance (issue 14): ADS-B targets and, in a fleet, the others.

* ADSB_VEHICLE (ArduPilot forwards what its ADS-B receiver hears): a target needs valid coordinates and
  altitude (ADSB_FLAGS_VALID_COORDS, _VALID_ALTITUDE); its velocity is used where ADSB_FLAGS_VALID_HEADING and
  _VALID_VELOCITY say it is valid (else it is taken as standing still, its radius growing as it ages), its climb
  where _VERTICAL_VELOCITY_VALID does. ``tslc`` (seconds since the receiver last heard it) dates the report back.
* With ``fleet``: every other system's GLOBAL_POSITION_INT on the link (the rest of one's own fleet), its
  velocity included.

Positions go through :func:`apf_mav.core.geo.geodetic_to_ned` about the ownship's origin, the conversion its
own position takes. A track's time is the ownship's vehicle time when the report came (other vehicles' clocks
are their own). A report that no aircraft could make (a position beyond 100 km, a speed over 350 m/s) is
counted in :attr:`TrafficTable.refused` and dropped; nothing raises. Pure: records in, tracks out.
"""

from __future__ import annotations

import math
from collections import deque

from ..core.frames import velocity_ned
from ..core.geo import GeoOrigin, geodetic_to_ned
from ..core.traffic import MAX_SPEED_MPS, Track
from ..errors import InputError
from ..mavlink.messages import (
    ADSB_VALID_ALTITUDE,
    ADSB_VALID_COORDS,
    ADSB_VALID_HEADING,
    ADSB_VALID_VELOCITY,
    ADSB_VERTICAL_VELOCITY_VALID,
    AdsbVehicle,
    GlobalPositionInt,
    Record,
)

MAX_RANGE_M = 100_000.0
MAX_TRACKS = 200  # beyond this many aircraft the longest unheard is forgotten (a flood of ICAO addresses)
TRAFFIC_RECORDS = (AdsbVehicle, GlobalPositionInt)  # the records a table takes


class TrafficTable:
    """The newest report of each other aircraft, as :class:`apf_mav.core.traffic.Track` (see the module docs)."""

    def __init__(self, origin: GeoOrigin, own_sysid: int, *, fleet: bool = False, radius_m: float = 15.0) -> None:
        self.origin = origin
        self.own_sysid = own_sysid
        self.fleet = fleet
        if not (math.isfinite(radius_m) and radius_m > 0.0):
            raise InputError("traffic", f"the protected radius must be a positive number of metres, got {radius_m!r}")
        self.radius_m = radius_m
        self._tracks: dict[str, Track] = {}
        self.refused = 0

    def update(self, rec: Record, now_s: float) -> None:
        """Take one record at the ownship's vehicle time ``now_s``; others than ADSB_VEHICLE and (fleet) other
        systems' GLOBAL_POSITION_INT are ignored."""
        kind = type(rec)
        if kind is AdsbVehicle:
            self._adsb(rec, now_s)
        elif kind is GlobalPositionInt and self.fleet and rec.sysid not in (self.own_sysid, 0):
            self._put(f"sys{rec.sysid}", now_s, rec.lat_deg, rec.lon_deg, rec.alt_m,
                      (rec.vn_mps, rec.ve_mps, rec.vd_mps))  # fmt: skip

    def tracks(self) -> list[Track]:
        return list(self._tracks.values())

    def _adsb(self, rec: AdsbVehicle, now_s: float) -> None:
        need = ADSB_VALID_COORDS | ADSB_VALID_ALTITUDE
        if rec.flags & need != need:
            return  # not a position: nothing to keep clear of
        vel = (0.0, 0.0, 0.0)
        if rec.flags & (ADSB_VALID_HEADING | ADSB_VALID_VELOCITY) == ADSB_VALID_HEADING | ADSB_VALID_VELOCITY:
            vel = velocity_ned(rec.hor_speed_mps, rec.heading_rad, 0.0)
        if rec.flags & ADSB_VERTICAL_VELOCITY_VALID:
            vel = (vel[0], vel[1], -rec.climb_mps)
        self._put(f"icao-{rec.icao:06X}", now_s - rec.tslc_s, rec.lat_deg, rec.lon_deg, rec.alt_m, vel)

    def _put(self, ident: str, t_s: float, lat: float, lon: float, alt_m: float,
             vel: tuple[float, float, float]) -> None:  # fmt: skip
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and math.isfinite(alt_m)):
            self.refused += 1
            return
        n, e, d = geodetic_to_ned(lat, lon, alt_m, self.origin)
        speed = math.hypot(*vel)
        if not (math.hypot(n, e) <= MAX_RANGE_M and speed <= MAX_SPEED_MPS and math.isfinite(t_s)):  # NaN: refused
            self.refused += 1
            return
        # checked here: finite position (a finite lat, lon, alt), finite velocity (speed <= the bar), positive radius
        self._tracks[ident] = Track.checked_by_caller(ident, float(t_s), n, e, d, float(vel[0]), float(vel[1]),
                                                      float(vel[2]), self.radius_m)  # fmt: skip
        if len(self._tracks) > MAX_TRACKS:
            del self._tracks[min(self._tracks, key=lambda k: self._tracks[k].t_s)]


class HeardTraffic:
    """The traffic a flight session hears: reports since its last command, dated at the next command.

    :meth:`hear` keeps each report; :meth:`tracks`, called as a command is made at vehicle time ``t_s``, puts
    them into the :class:`TrafficTable` dated ``t_s`` (their age is under a command period) and returns the
    tracks. A date that does not depend on how the reports and the ownship's own telemetry interleaved makes a
    lockstep fleet reproducible whether it shares one endpoint or not. The table is made on the first report
    once the ownship's origin (EKF origin, else home) is known.
    """

    def __init__(self, *, fleet: bool, radius_m: float) -> None:
        self.fleet = fleet
        self.radius_m = radius_m
        self.table: TrafficTable | None = None
        self._pending: deque[Record] = deque(maxlen=1000)

    def hear(self, rec: Record) -> None:
        self._pending.append(rec)

    def tracks(self, t_s: float, origin: tuple[float, float, float] | None, own_sysid: int) -> list[Track]:
        if self.table is None:
            if not self._pending or origin is None:
                return []
            self.table = TrafficTable(GeoOrigin(*origin), own_sysid, fleet=self.fleet, radius_m=self.radius_m)
        for rec in self._pending:
            self.table.update(rec, t_s)
        self._pending.clear()
        return self.table.tracks()
