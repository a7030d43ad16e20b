"""The MAVLink edge of the bridge: messages in -> typed vehicle state, commands out -> SET_ATTITUDE_TARGET.

Only this module (and the plant's vehicle) imports pymavlink; it is imported lazily so that
``apf-mav --help`` and ``apf-mav sim`` start fast. MAVLink 2 and the ardupilotmega dialect
(a superset of common) are selected before pymavlink is first imported.
"""

from __future__ import annotations

import math
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from ..core.airframe import Airframe
from ..core.frames import euler_to_quaternion, thrust_fraction
from ..core.geo import GeoOrigin, geodetic_to_ned
from ..core.types import Command, VehicleEstimate
from .modes import Autopilot, autopilot_of_heartbeat, mode_name

# SET_ATTITUDE_TARGET type_mask bits (set = ignore)
IGNORE_ROLL_RATE = 1
IGNORE_PITCH_RATE = 2
IGNORE_YAW_RATE = 4
IGNORE_THROTTLE = 64
IGNORE_ATTITUDE = 128
# ArduPlane: bit 128 set, roll/pitch rate bits clear -> roll and pitch from q; yaw-rate bit set -> yaw left
# to ArduPlane (no rudder demand). PX4: use the attitude, ignore all body rates.
TYPE_MASK = {
    "ardupilot": IGNORE_ATTITUDE | IGNORE_YAW_RATE,
    "px4": IGNORE_ROLL_RATE | IGNORE_PITCH_RATE | IGNORE_YAW_RATE,
}

MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_COMP_ID_ONBOARD_COMPUTER = 191
NOT_A_VEHICLE = {MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER, 26, 27, 30}  # GCS, onboard, gimbal, ADSB, camera...

MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_VFR_HUD = 74
MSG_GPS_GLOBAL_ORIGIN = 49
MSG_HOME_POSITION = 242
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_DO_SET_MODE = 176
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


def mavlink() -> Any:
    """pymavlink's mavutil, with MAVLink 2 and the ardupilotmega dialect selected."""
    os.environ.setdefault("MAVLINK20", "1")
    os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")
    from pymavlink import mavutil

    mavutil.set_dialect("ardupilotmega")
    return mavutil


def attitude_target(
    cmd: Command, airframe: Airframe, autopilot: Autopilot, heading_rad: float
) -> tuple[int, tuple[float, float, float, float], float]:  # noqa: E501
    """(type_mask, q, thrust) for a guidance command.

    roll = bank command, pitch = flight-path command + the airframe's pitch offset, thrust =
    thrust / maximum thrust. ArduPlane: yaw is masked out, q carries yaw 0 (unused). PX4: yaw is
    the current heading (fixed-wing attitude control coordinates the turn itself).
    Refuses (ValueError) anything non-finite: nothing non-finite ever leaves the program.
    """
    roll = cmd.bank_rad
    pitch = cmd.gamma_rad + airframe.pitch_offset_rad
    yaw = heading_rad if autopilot == "px4" else 0.0
    isfinite = math.isfinite
    if not (isfinite(roll) and isfinite(pitch) and isfinite(yaw) and isfinite(cmd.thrust_n)):
        raise ValueError(f"refusing a non-finite command {(roll, pitch, yaw, cmd.thrust_n)!r}")
    if abs(roll) > math.pi / 2 or abs(pitch) > math.pi / 2:
        raise ValueError(f"refusing an out-of-range attitude roll={roll!r} pitch={pitch!r}")
    q = euler_to_quaternion(roll, pitch, yaw)
    return TYPE_MASK[autopilot], q, thrust_fraction(cmd.thrust_n, airframe.thrust_max_n)


@dataclass
class Telemetry:
    """What the bridge knows of the vehicle, from its messages. Times: vehicle ``time_boot_ms`` in s,
    and the local monotonic receive time of each kind."""

    target_system: int | None = None
    autopilot: Autopilot | None = None
    mode: str = "UNKNOWN"
    custom_mode: int | None = None
    armed: bool = False
    heartbeat_rx_s: float | None = None
    attitude: tuple[float, float, float, float] | None = None  # t_s, roll, pitch, yaw
    local: tuple[float, float, float, float, float, float, float] | None = None  # t_s, x, y, z, vx, vy, vz
    local_rx_s: float | None = None
    global_pos: tuple[float, float, float, float, float, float, float] | None = None  # t_s, lat, lon, alt, vn, ve, vd
    global_rx_s: float | None = None
    airspeed_mps: float | None = None
    origin: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_m (EKF origin)
    home: tuple[float, float, float] | None = None
    counts: dict[str, int] = field(default_factory=dict)
    rejected: int = 0

    def update(self, msg: Any, now_s: float | None = None) -> str:
        """Take one message; returns its type. Messages from other systems are counted and ignored."""
        now = time.monotonic() if now_s is None else now_s
        kind = msg.get_type()
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if kind == "BAD_DATA":
            self.rejected += 1
            return kind
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if msg.type in NOT_A_VEHICLE or msg.autopilot == MAV_AUTOPILOT_INVALID:
                return kind
            if self.target_system is None:
                self.target_system = src
            if src != self.target_system or msg.get_srcComponent() != 1:
                return kind
            self.autopilot = self.autopilot or autopilot_of_heartbeat(msg.autopilot)
            self.custom_mode = msg.custom_mode
            self.mode = mode_name(self.autopilot or "ardupilot", msg.custom_mode)
            self.armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            self.heartbeat_rx_s = now
            return kind
        if self.target_system is None or src != self.target_system:
            return kind
        if kind == "ATTITUDE":
            self.attitude = (msg.time_boot_ms / 1000.0, msg.roll, msg.pitch, msg.yaw)
        elif kind == "LOCAL_POSITION_NED":
            self.local = (msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
            self.local_rx_s = now
        elif kind == "GLOBAL_POSITION_INT":
            self.global_pos = (msg.time_boot_ms / 1000.0, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                               msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01)  # fmt: skip
            self.global_rx_s = now
        elif kind == "VFR_HUD":
            self.airspeed_mps = msg.airspeed
        elif kind == "GPS_GLOBAL_ORIGIN":
            self.origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif kind == "HOME_POSITION":
            self.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        return kind

    def position_message(self, origin: GeoOrigin | None) -> str:
        """The message the position comes from: GLOBAL_POSITION_INT once an origin is known."""
        return "GLOBAL_POSITION_INT" if origin is not None and self.global_pos is not None else "LOCAL_POSITION_NED"

    def position_rx_s(self, origin: GeoOrigin | None) -> float | None:
        return self.global_rx_s if self.position_message(origin) == "GLOBAL_POSITION_INT" else self.local_rx_s

    def fix(
        self, origin: GeoOrigin | None = None
    ) -> tuple[float, tuple[float, float, float], tuple[float, float, float]] | None:  # noqa: E501
        """(vehicle time, NED position, NED velocity) of the newest position message.

        With an ``origin`` (a geodetic mission), GLOBAL_POSITION_INT converted by
        :func:`apf_mav.core.geo.geodetic_to_ned`, the very conversion the mission files go through, so
        waypoints and aircraft share one frame (ArduPilot's own LOCAL_POSITION_NED uses a spherical
        earth and differs by ~0.3 % of the distance from the origin), with LOCAL_POSITION_NED's float
        velocity when it is from the same moment; without one (a mission in local metres),
        LOCAL_POSITION_NED.
        """
        if self.position_message(origin) == "GLOBAL_POSITION_INT":
            assert self.global_pos is not None and origin is not None
            t, lat, lon, alt, vx, vy, vz = self.global_pos
            if self.local is not None and abs(self.local[0] - t) < 0.1:
                vx, vy, vz = self.local[4:7]  # float velocities beat GLOBAL_POSITION_INT's cm/s
            return t, geodetic_to_ned(lat, lon, alt, origin), (vx, vy, vz)
        if self.local is None:
            return None
        t, x, y, z, vx, vy, vz = self.local
        return t, (x, y, z), (vx, vy, vz)

    def estimate(self, origin: GeoOrigin | None = None) -> VehicleEstimate | None:
        """The measured state the guidance consumes, once position, attitude and airspeed have arrived.

        Position and velocity from :meth:`fix`, heading and bank from ATTITUDE, airspeed from
        VFR_HUD, the flight-path angle from the NED velocity; time is the position's.
        """
        if self.attitude is None or self.airspeed_mps is None:
            return None
        fix = self.fix(origin)
        if fix is None:
            return None
        t, (x, y, z), (vx, vy, vz) = fix
        _, roll, _, yaw = self.attitude
        gamma = math.atan2(-vz, math.hypot(vx, vy))
        return VehicleEstimate(t, x, y, z, yaw, self.airspeed_mps, gamma, roll)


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
    """Messages in, the guidance's estimate out: :class:`Telemetry` plus the Kalman filter.

    The one path from MAVLink messages to a :class:`VehicleEstimate`, shared by the live bridge and
    log replay so that a replayed flight rebuilds exactly the estimates that flew. Fed every message
    in arrival order from the start of the session:

    * ``geodetic=False`` (a mission in local metres): positions from LOCAL_POSITION_NED;
    * ``geodetic=True``: from GLOBAL_POSITION_INT about the first GPS_GLOBAL_ORIGIN received (or an
      origin given with :meth:`set_origin`); until then from LOCAL_POSITION_NED, and the filter
      restarts when the origin arrives (the two frames differ).

    With ``use_filter`` every new position fix goes through :class:`apf_mav.core.estimator.Estimator`
    (innovation gating against glitches, prediction across gaps).
    """

    def __init__(self, *, geodetic: bool, use_filter: bool = True, filter_config: Any = None) -> None:
        self.tel = Telemetry()
        self.geodetic = geodetic
        self.use_filter = use_filter
        self.filter_config = filter_config
        self.origin: GeoOrigin | None = None
        self.kf: Any = None

    def set_origin(self, origin: GeoOrigin | None) -> None:
        if self.geodetic and origin is not None and origin != self.origin:
            self.origin = origin
            self.kf = None  # a new frame: start the filter again

    @property
    def position_kind(self) -> str:
        return self.tel.position_message(self.origin)

    def update(self, msg: Any, now_s: float | None = None) -> str:
        before = (self.tel.local, self.tel.global_pos)
        kind = self.tel.update(msg, now_s)
        if kind == "GPS_GLOBAL_ORIGIN" and self.origin is None and self.tel.origin is not None:
            self.set_origin(GeoOrigin(*self.tel.origin))
        if self.use_filter and kind == self.position_kind and (self.tel.local, self.tel.global_pos) != before:
            fix = self.tel.fix(self.origin)
            if fix is not None:
                if self.kf is None:
                    from ..core.estimator import Estimator

                    self.kf = Estimator(self.filter_config)
                self.kf.update(*fix)
        return kind

    def estimate(self, t_s: float | None = None) -> VehicleEstimate | None:
        """The estimate at the newest fix (or predicted to vehicle time ``t_s``)."""
        measured = self.tel.estimate(self.origin)
        if measured is None or self.kf is None or self.kf.t_s is None:
            return measured
        return self.kf.apply(measured, t_s)


class Tlog:
    """A telemetry log: each record an 8-byte big-endian microsecond Unix time, then the raw packet."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: BinaryIO = open(path, "wb")  # noqa: SIM115

    def write(self, packet: bytes, t_unix_s: float | None = None) -> None:
        usec = int((time.time() if t_unix_s is None else t_unix_s) * 1e6)
        self._fh.write(struct.pack(">Q", usec) + packet)

    def close(self) -> None:
        self._fh.close()


class _TeeFile:
    """Stands in for the connection as pymavlink's output file: writes to the link and the tlog."""

    def __init__(self, link: Any, tlog: Tlog) -> None:
        self._link = link
        self._tlog = tlog

    def write(self, buf: bytes) -> None:
        self._link.write(buf)
        self._tlog.write(bytes(buf))


def record_outgoing(master: Any, tlog: Tlog) -> None:
    """Make every packet sent on ``master`` also land in ``tlog``."""
    master.mav.file = _TeeFile(master, tlog)
