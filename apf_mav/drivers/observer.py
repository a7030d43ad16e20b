"""From the vehicle's messages to the guidance's estimate, and when to command: shared by flight and replay.

* :class:`Telemetry`: what is known of the vehicle from its messages (typed records of
  :mod:`apf_mav.mavlink.messages`): the vehicle locked onto, its mode, the newest attitude,
  positions, airspeed, EKF origin and home. Times: vehicle ``time_boot_ms`` in s, and the local
  receive time of each kind.
* :class:`Observer`: :class:`Telemetry` plus the Kalman filter (:mod:`apf_mav.core.estimator`):
  the one path from messages to a :class:`~apf_mav.core.types.VehicleEstimate`, so that a
  replayed flight rebuilds exactly the estimates that flew.
* :class:`CommandClock`: the bridge's rule for when a command is computed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

from ..core.atmosphere import eas_to_tas
from ..core.frames import flight_path_angle
from ..core.geo import GeoOrigin, geodetic_to_ned
from ..core.types import VehicleEstimate
from ..mavlink.messages import (
    MAV_AUTOPILOT_INVALID,
    MAV_COMP_ID_AUTOPILOT1,
    MAV_MODE_FLAG_SAFETY_ARMED,
    NOT_A_VEHICLE,
    Attitude,
    GlobalPositionInt,
    GpsGlobalOrigin,
    Heartbeat,
    HomePosition,
    LocalPositionNed,
    Record,
    VfrHud,
)
from ..mavlink.modes import Autopilot, autopilot_of_heartbeat, mode_name

LatLonAlt = tuple[float, float, float]  # degrees, degrees, metres AMSL
Fix = tuple[float, tuple[float, float, float], tuple[float, float, float]]  # vehicle time, NED position, velocity


@dataclass
class Telemetry:
    """What is known of one vehicle from its messages; messages of other systems are ignored."""

    target_system: int | None = None  # the vehicle followed (the first vehicle heartbeat, unless set)
    autopilot: Autopilot | None = None
    mode: str = "UNKNOWN"
    custom_mode: int | None = None
    armed: bool = False
    heartbeat_rx_s: float | None = None
    attitude: Attitude | None = None
    local: LocalPositionNed | None = None
    local_rx_s: float | None = None
    global_pos: GlobalPositionInt | None = None
    global_rx_s: float | None = None
    airspeed_mps: float | None = None
    origin: LatLonAlt | None = None  # EKF origin (GPS_GLOBAL_ORIGIN)
    home: LatLonAlt | None = None
    isa: bool = True  # VFR_HUD's airspeed is equivalent (ArduPilot, PX4): the true one from the ISA at the altitude

    def update(self, rec: Record, now_s: float) -> None:
        """Take one record received at ``now_s`` (local monotonic time)."""
        kind = type(rec)
        if kind is Heartbeat:
            if rec.type in NOT_A_VEHICLE or rec.autopilot == MAV_AUTOPILOT_INVALID:
                return
            if self.target_system is None:
                self.target_system = rec.sysid
            if rec.sysid != self.target_system or rec.compid != MAV_COMP_ID_AUTOPILOT1:
                return
            self.autopilot = self.autopilot or autopilot_of_heartbeat(rec.autopilot)
            self.custom_mode = rec.custom_mode
            self.mode = mode_name(self.autopilot or "ardupilot", rec.custom_mode)
            self.armed = bool(rec.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            self.heartbeat_rx_s = now_s
            return
        if self.target_system is None or rec.sysid != self.target_system:
            return
        if kind is Attitude:
            self.attitude = rec
        elif kind is LocalPositionNed:
            self.local = rec
            self.local_rx_s = now_s
        elif kind is GlobalPositionInt:
            self.global_pos = rec
            self.global_rx_s = now_s
        elif kind is VfrHud:
            self.airspeed_mps = rec.airspeed_mps
        elif kind is GpsGlobalOrigin:
            self.origin = (rec.lat_deg, rec.lon_deg, rec.alt_m)
        elif kind is HomePosition:
            self.home = (rec.lat_deg, rec.lon_deg, rec.alt_m)

    def position_type(self, origin: GeoOrigin | None) -> type:
        """The record the position comes from: GLOBAL_POSITION_INT once an origin is known."""
        return GlobalPositionInt if origin is not None and self.global_pos is not None else LocalPositionNed

    def position_rx_s(self, origin: GeoOrigin | None) -> float | None:
        return self.global_rx_s if self.position_type(origin) is GlobalPositionInt else self.local_rx_s

    def fix(self, origin: GeoOrigin | None = None) -> Fix | None:
        """(vehicle time, NED position, NED velocity) of the newest position message.

        With an ``origin`` (a geodetic mission), GLOBAL_POSITION_INT converted by
        :func:`apf_mav.core.geo.geodetic_to_ned`, the very conversion the mission files go through, so
        waypoints and aircraft share one frame (ArduPilot's own LOCAL_POSITION_NED uses a spherical
        earth and differs by ~0.3 % of the distance from the origin), and its own velocity (cm/s: a
        flight-path angle to 0.04 deg at 15 m/s). Not LOCAL_POSITION_NED's float velocity: ArduPilot and the
        plant send it just after, so the fix would depend on which of the two a read happened to catch.
        Without an origin (a mission in local metres), LOCAL_POSITION_NED.
        """
        if self.position_type(origin) is GlobalPositionInt:
            g = self.global_pos
            assert g is not None and origin is not None
            return g.t_s, geodetic_to_ned(g.lat_deg, g.lon_deg, g.alt_m, origin), (g.vn_mps, g.ve_mps, g.vd_mps)
        loc = self.local
        if loc is None:
            return None
        return loc.t_s, (loc.north_m, loc.east_m, loc.down_m), (loc.vn_mps, loc.ve_mps, loc.vd_mps)

    def estimate(self, origin: GeoOrigin | None = None, fix: Fix | None = None) -> VehicleEstimate | None:
        """The measured state the guidance consumes, once position, attitude and airspeed have arrived.

        Position and velocity from :meth:`fix` (or ``fix``, when the caller has it), heading and bank from
        ATTITUDE, airspeed from VFR_HUD, the flight-path angle from the NED velocity; time is the position's.
        """
        if self.attitude is None or self.airspeed_mps is None:
            return None
        fix = fix if fix is not None else self.fix(origin)
        if fix is None:
            return None
        t, (x, y, z), (vx, vy, vz) = fix
        gamma = flight_path_angle(vx, vy, vz)
        eas2tas = 1.0
        if self.isa:
            alt = self.altitude_amsl_m(origin, z)
            eas2tas = eas_to_tas(alt) if alt is not None else 1.0
        return VehicleEstimate(t, x, y, z, self.attitude.yaw_rad, self.airspeed_mps, gamma, self.attitude.roll_rad,
                               eas2tas)  # fmt: skip

    def altitude_amsl_m(self, origin: GeoOrigin | None, down_m: float) -> float | None:
        """The altitude above mean sea level the air density is taken at: the origin's (given, or GPS_GLOBAL_ORIGIN's)
        less the fix's ``down_m``, else GLOBAL_POSITION_INT's; None when neither is known (then sea level is
        assumed). The origin first: its altitude goes with the fix the command is made on, where the newest
        GLOBAL_POSITION_INT may be a step older than a LOCAL_POSITION_NED fix."""
        if origin is not None:
            return origin.alt_m - down_m
        if self.origin is not None:
            return self.origin[2] - down_m
        if self.global_pos is not None:
            return self.global_pos.alt_m
        return None


VIEWS = 8  # fixes remembered for predicted_as_of_fixes


class CommandClock:
    """When the guidance computes a command: on a NEW position (vehicle time), at most ``rate_hz`` times
    per vehicle second. The bridge's rule, in one place, so that the live driver and replay agree."""

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz
        self.last_position_t_s: float | None = None
        self.last_command_t_s = -math.inf

    def due(self, est: VehicleEstimate | None) -> bool:
        return (
            est is not None
            and est.t_s != self.last_position_t_s
            and est.t_s - self.last_command_t_s >= self.period_s - 1e-3
        )

    def fired(self, est: VehicleEstimate) -> None:
        self.last_position_t_s = est.t_s
        self.last_command_t_s = est.t_s


class Observer:
    """Records in, the guidance's estimate out: :class:`Telemetry` plus the Kalman filter.

    Fed every record in arrival order from the start of the session:

    * ``geodetic=False`` (a mission in local metres): positions from LOCAL_POSITION_NED;
    * ``geodetic=True``: from GLOBAL_POSITION_INT about the first GPS_GLOBAL_ORIGIN received (or an
      origin given with :meth:`set_origin`); until then from LOCAL_POSITION_NED, and the filter
      restarts when the origin arrives (the two frames differ).

    With ``use_filter`` every new position fix goes through :class:`apf_mav.core.estimator.Estimator`
    (innovation gating against glitches, prediction across gaps).
    """

    def __init__(self, *, geodetic: bool, use_filter: bool = True, filter_config: Any = None,
                 keep_views: bool = False, isa: bool = True) -> None:  # fmt: skip
        """``isa``: the airspeed reported is equivalent, the true one from the ISA at the altitude (False: the
        same, a constant-density atmosphere such as the paper's)."""
        self.tel = Telemetry(isa=isa)
        self.geodetic = geodetic
        self.use_filter = use_filter
        self.filter_config = filter_config
        self.origin: GeoOrigin | None = None
        self.kf: Any = None
        self.at_fix: VehicleEstimate | None = None  # the estimate as the newest fix arrived (what a command is made on)
        self._restarts: list[float] = []  # restart_filter's vehicle times still ahead
        # the newest fixes (VIEWS of them with keep_views, as replay asks; else the last): time, measured, filter
        self._views: deque[tuple[float, VehicleEstimate, Any]] = deque(maxlen=VIEWS if keep_views else 1)

    def set_origin(self, origin: GeoOrigin | None) -> None:
        if self.geodetic and origin is not None and origin != self.origin:
            self.origin = origin
            self.kf = None  # a new frame: start the filter again

    def restart_filter(self, *at_t_s: float) -> None:
        """Start the filter again on the fix of each vehicle time in ``at_t_s`` (the first fix at or after it).

        The bridge does so as a flight begins, on its newest fix, at once (its flight note says which fix);
        replay is given every session's time up front, so the restart falls on the same fix however a router's
        log ordered the note and the telemetry around it."""
        self._restarts = sorted(at_t_s)
        fix = self.tel.fix(self.origin)
        if fix is not None and self._restarts and fix[0] >= self._restarts[0]:
            self._restarts.pop(0)
            self._feed(fix, restart=True)

    @property
    def position_type(self) -> type:
        return self.tel.position_type(self.origin)

    def update(self, rec: Record, now_s: float) -> None:
        tel = self.tel
        before = (tel.local, tel.global_pos)
        tel.update(rec, now_s)
        kind = type(rec)
        if kind is GpsGlobalOrigin and self.origin is None and tel.origin is not None:
            self.set_origin(GeoOrigin(*tel.origin))
        if kind is self.position_type and (tel.local, tel.global_pos) != before:
            fix = tel.fix(self.origin)
            if fix is None:
                return
            restart = False
            while self._restarts and fix[0] >= self._restarts[0]:
                self._restarts.pop(0)
                restart = True
            self._feed(fix, restart)

    def _feed(self, fix: Fix, restart: bool = False) -> None:
        if restart:
            self.kf = None
        if self.use_filter:
            if self.kf is None:
                from ..core.estimator import Estimator

                self.kf = Estimator(self.filter_config)
            self.kf.update(*fix)
        # what a command on this fix is made from: the messages up to it, not those read after it in the same
        # batch (a router's log may show them either side of the command; replay takes this same estimate)
        measured = self.tel.estimate(self.origin, fix)
        if measured is None or self.kf is None or self.kf.t_s is None:
            self.at_fix = measured
            snap = None
        else:
            snap = self.kf.snapshot()
            self.at_fix = snap.apply(measured)
        if measured is not None:
            self._views.append((fix[0], measured, snap))

    def predicted_as_of_fixes(self, t_s: float) -> VehicleEstimate | None:
        """The estimate predicted to ``t_s`` from the newest fix at or before it, as things stood when that fix was
        the newest (its attitude and airspeed too): the bridge's prediction across a telemetry gap, which replay
        rebuilds the same from a log that may already show the next fix or attitude (it keeps VIEWS fixes)."""
        for fix_t, measured, snap in reversed(self._views):
            if fix_t <= t_s:
                return snap.apply(measured, t_s) if snap is not None else measured
        return self.estimate(t_s)

    def estimate(self, t_s: float | None = None) -> VehicleEstimate | None:
        """The estimate at the newest fix (or predicted to vehicle time ``t_s``)."""
        measured = self.tel.estimate(self.origin)
        if measured is None or self.kf is None or self.kf.t_s is None:
            return measured
        return self.kf.apply(measured, t_s)
