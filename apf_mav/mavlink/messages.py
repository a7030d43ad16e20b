"""MAVLink messages as typed records: what the guidance side receives and sends.

The edge turns pymavlink's messages into these records (:func:`decode`) and records into
pymavlink's messages (:func:`encode`); nothing beyond it sees a MAVLink message. Each record
is a NamedTuple whose fields are the message's, in SI units and degrees where MAVLink uses
integers (the conversion is written once, in the decoder of that message), followed by the
sender (``sysid``, ``compid``; 0 in records we send: the codec that packs them knows who we are).
``MSG_ID`` is the message's id in the ardupilotmega dialect (a superset of common).

Units on the wire, for the record: ``time_boot_ms`` -> ``t_s`` (s); lat/lon degE7 -> degrees
(``* 1e-7``); altitudes mm -> m; GLOBAL_POSITION_INT velocities cm/s -> m/s; NAV_CONTROLLER_OUTPUT
degrees -> radians. Mission items keep MISSION_ITEM_INT's integers (x, y degE7), as the vehicle
stores them; MISSION_ITEM (float degrees) is decoded into the same record.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any, NamedTuple

# ------------------------------------------------------------------------------------ protocol constants
# MAV_TYPE, MAV_AUTOPILOT, MAV_COMPONENT, MAV_MODE_FLAG, MAV_STATE
MAV_TYPE_FIXED_WING = 1
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
NOT_A_VEHICLE = frozenset({MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER, 26, 27, 30})  # GCS, onboard, gimbal, ADSB, camera
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_ACTIVE = 4
# MAV_CMD
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_TAKEOFF = 22
MAV_PARAM_TYPE_REAL32 = 9
MAV_RESULT_ACCEPTED = 0
MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_INFO = 6
GPS_FIX_TYPE_3D_FIX = 3
# EKF_STATUS_FLAGS an ArduPilot EKF has once it can navigate: attitude, velocities, absolute position, height
EKF_NAVIGATING = 1 | 2 | 4 | 16 | 32
EKF_UNINITIALIZED = 1024
# MAV_MISSION_TYPE, MAV_MISSION_RESULT
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1
MAV_MISSION_ACCEPTED = 0
# MAV_FRAME of mission items whose x, y are latitude and longitude
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
# SET_ATTITUDE_TARGET type_mask bits (set = ignore)
IGNORE_ROLL_RATE = 1
IGNORE_PITCH_RATE = 2
IGNORE_YAW_RATE = 4
IGNORE_THROTTLE = 64
IGNORE_ATTITUDE = 128


# ------------------------------------------------------------------------------------ records
class Heartbeat(NamedTuple):
    MSG_ID = 0
    type: int  # MAV_TYPE
    autopilot: int  # MAV_AUTOPILOT
    base_mode: int
    custom_mode: int
    system_status: int
    sysid: int = 0
    compid: int = 0


class Attitude(NamedTuple):
    MSG_ID = 30
    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    sysid: int = 0
    compid: int = 0


class LocalPositionNed(NamedTuple):
    MSG_ID = 32
    t_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    sysid: int = 0
    compid: int = 0


class GlobalPositionInt(NamedTuple):
    MSG_ID = 33
    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    vn_mps: float
    ve_mps: float
    vd_mps: float
    sysid: int = 0
    compid: int = 0


class VfrHud(NamedTuple):
    MSG_ID = 74
    airspeed_mps: float
    groundspeed_mps: float
    throttle_pct: int
    sysid: int = 0
    compid: int = 0


class GpsGlobalOrigin(NamedTuple):
    MSG_ID = 49
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    sysid: int = 0
    compid: int = 0


class HomePosition(NamedTuple):
    MSG_ID = 242
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    sysid: int = 0
    compid: int = 0


class Timesync(NamedTuple):
    MSG_ID = 111
    tc1: int
    ts1: int
    sysid: int = 0
    compid: int = 0


class SetAttitudeTarget(NamedTuple):
    MSG_ID = 82
    time_boot_ms: int
    target_system: int
    target_component: int
    type_mask: int
    q: tuple[float, float, float, float]  # w, x, y, z: LOCAL_NED -> BODY_FRD
    thrust: float  # 0..1
    sysid: int = 0
    compid: int = 0


class AttitudeTarget(NamedTuple):
    MSG_ID = 83
    time_boot_ms: int
    type_mask: int
    q: tuple[float, float, float, float]
    thrust: float
    sysid: int = 0
    compid: int = 0


class NavControllerOutput(NamedTuple):
    MSG_ID = 62
    nav_roll_rad: float
    nav_pitch_rad: float
    sysid: int = 0
    compid: int = 0


class CommandLong(NamedTuple):
    MSG_ID = 76
    target_system: int
    target_component: int
    command: int
    params: tuple[float, float, float, float, float, float, float]
    sysid: int = 0
    compid: int = 0


class SetMode(NamedTuple):
    MSG_ID = 11
    target_system: int
    base_mode: int
    custom_mode: int
    sysid: int = 0
    compid: int = 0


class MissionRequestList(NamedTuple):
    MSG_ID = 43
    target_system: int
    target_component: int
    mission_type: int = MAV_MISSION_TYPE_MISSION
    sysid: int = 0
    compid: int = 0


class MissionCount(NamedTuple):
    MSG_ID = 44
    target_system: int
    target_component: int
    count: int
    mission_type: int = MAV_MISSION_TYPE_MISSION
    sysid: int = 0
    compid: int = 0


class MissionRequestInt(NamedTuple):
    MSG_ID = 51
    target_system: int
    target_component: int
    seq: int
    mission_type: int = MAV_MISSION_TYPE_MISSION
    sysid: int = 0
    compid: int = 0


class MissionItemInt(NamedTuple):
    """MISSION_ITEM_INT (and MISSION_ITEM, decoded into it): x, y degE7 for global frames, z metres."""

    MSG_ID = 73
    target_system: int
    target_component: int
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MAV_MISSION_TYPE_MISSION
    sysid: int = 0
    compid: int = 0


class MissionAck(NamedTuple):
    MSG_ID = 47
    target_system: int
    target_component: int
    type: int  # MAV_MISSION_RESULT
    mission_type: int = MAV_MISSION_TYPE_MISSION
    sysid: int = 0
    compid: int = 0


class AdsbVehicle(NamedTuple):
    """ADSB_VEHICLE (ArduPilot forwards its ADS-B receiver's traffic) in SI units: altitude AMSL (m), heading
    (rad, from north), horizontal speed and climb (m/s, up positive), seconds since its last report; ``flags``
    (ADSB_FLAGS) say which fields are valid."""

    MSG_ID = 246
    icao: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_rad: float
    hor_speed_mps: float
    climb_mps: float
    callsign: str
    tslc_s: int
    flags: int
    sysid: int = 0
    compid: int = 0


ADSB_VALID_COORDS, ADSB_VALID_ALTITUDE, ADSB_VALID_HEADING, ADSB_VALID_VELOCITY = 1, 2, 4, 8
ADSB_VERTICAL_VELOCITY_VALID = 128


class GpsRawInt(NamedTuple):
    MSG_ID = 24
    fix_type: int  # GPS_FIX_TYPE: 3 = 3D fix
    satellites_visible: int
    sysid: int = 0
    compid: int = 0


class EkfStatusReport(NamedTuple):
    MSG_ID = 193
    flags: int  # EKF_STATUS_FLAGS
    sysid: int = 0
    compid: int = 0


class Statustext(NamedTuple):
    MSG_ID = 253
    severity: int  # MAV_SEVERITY: 0 emergency .. 2 critical .. 4 warning .. 6 info
    text: str
    sysid: int = 0
    compid: int = 0


class CommandAck(NamedTuple):
    MSG_ID = 77
    command: int
    result: int  # MAV_RESULT: 0 accepted
    sysid: int = 0
    compid: int = 0


class ParamSet(NamedTuple):
    MSG_ID = 23
    target_system: int
    target_component: int
    param_id: str
    param_value: float
    param_type: int = MAV_PARAM_TYPE_REAL32
    sysid: int = 0
    compid: int = 0


class ParamValue(NamedTuple):
    MSG_ID = 22
    param_id: str
    param_value: float
    sysid: int = 0
    compid: int = 0


Record = Any  # one of the records above


# ------------------------------------------------------------------------------------ decoding
def _attitude(m: Any, s: int, c: int) -> Attitude:
    return Attitude(m.time_boot_ms / 1000.0, m.roll, m.pitch, m.yaw, s, c)


def _local_position_ned(m: Any, s: int, c: int) -> LocalPositionNed:
    return LocalPositionNed(m.time_boot_ms / 1000.0, m.x, m.y, m.z, m.vx, m.vy, m.vz, s, c)


def _global_position_int(m: Any, s: int, c: int) -> GlobalPositionInt:
    return GlobalPositionInt(m.time_boot_ms / 1000.0, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, m.vx * 0.01,
                             m.vy * 0.01, m.vz * 0.01, s, c)  # fmt: skip


def _vfr_hud(m: Any, s: int, c: int) -> VfrHud:
    return VfrHud(m.airspeed, m.groundspeed, m.throttle, s, c)


def _gps_global_origin(m: Any, s: int, c: int) -> GpsGlobalOrigin:
    return GpsGlobalOrigin(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3, s, c)


def _home_position(m: Any, s: int, c: int) -> HomePosition:
    return HomePosition(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3, s, c)


def _set_attitude_target(m: Any, s: int, c: int) -> SetAttitudeTarget:
    return SetAttitudeTarget(m.time_boot_ms, m.target_system, m.target_component, m.type_mask, tuple(m.q), m.thrust,
                             s, c)  # fmt: skip


def _attitude_target(m: Any, s: int, c: int) -> AttitudeTarget:
    return AttitudeTarget(m.time_boot_ms, m.type_mask, tuple(m.q), m.thrust, s, c)


def _nav_controller_output(m: Any, s: int, c: int) -> NavControllerOutput:
    return NavControllerOutput(math.radians(m.nav_roll), math.radians(m.nav_pitch), s, c)


def _command_long(m: Any, s: int, c: int) -> CommandLong:
    return CommandLong(m.target_system, m.target_component, m.command,
                       (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7), s, c)  # fmt: skip


def _mission_item(m: Any, s: int, c: int) -> MissionItemInt:
    """MISSION_ITEM carries float degrees (global frames) or metres: into MISSION_ITEM_INT's integers."""
    scale = 1e7 if m.frame in GLOBAL_FRAMES else 1e4
    return MissionItemInt(m.target_system, m.target_component, m.seq, m.frame, m.command, m.current, m.autocontinue,
                          m.param1, m.param2, m.param3, m.param4, int(round(m.x * scale)), int(round(m.y * scale)),
                          float(m.z), m.mission_type, s, c)  # fmt: skip


def _adsb_vehicle(m: Any, s: int, c: int) -> AdsbVehicle:
    call = m.callsign.decode("ascii", "replace") if isinstance(m.callsign, bytes) else str(m.callsign)
    return AdsbVehicle(m.ICAO_address, m.lat * 1e-7, m.lon * 1e-7, m.altitude * 1e-3, math.radians(m.heading / 100.0),
                       m.hor_velocity / 100.0, m.ver_velocity / 100.0, call.rstrip("\0 "), m.tslc, m.flags, s,
                       c)  # fmt: skip


def _by_name(kind: Any) -> Callable[[Any, int, int], Record]:
    """The decoder of a record whose fields are the message's own, by name and unit."""
    names = kind._fields[:-2]

    def conv(m: Any, s: int, c: int) -> Record:
        return kind(*[getattr(m, n) for n in names], s, c)

    return conv


# records whose fields are the message's own: decoded and encoded by name
PLAIN = {"HEARTBEAT": Heartbeat, "TIMESYNC": Timesync, "SET_MODE": SetMode, "MISSION_REQUEST_LIST": MissionRequestList,
         "MISSION_COUNT": MissionCount, "MISSION_REQUEST_INT": MissionRequestInt, "MISSION_ITEM_INT": MissionItemInt,
         "MISSION_ACK": MissionAck}  # fmt: skip
MSG_ID_MISSION_ITEM = 39
MSG_ID_MISSION_REQUEST = 40
# records decoded by name that we never send
BY_NAME = {"GPS_RAW_INT": GpsRawInt, "EKF_STATUS_REPORT": EkfStatusReport, "STATUSTEXT": Statustext,
           "COMMAND_ACK": CommandAck, "PARAM_VALUE": ParamValue}  # fmt: skip
DECODERS: dict[str, tuple[int, Callable[[Any, int, int], Record]]] = {  # message name: (id, decoder)
    **{name: (kind.MSG_ID, _by_name(kind)) for name, kind in (PLAIN | BY_NAME).items()},
    "ATTITUDE": (Attitude.MSG_ID, _attitude),
    "LOCAL_POSITION_NED": (LocalPositionNed.MSG_ID, _local_position_ned),
    "GLOBAL_POSITION_INT": (GlobalPositionInt.MSG_ID, _global_position_int),
    "VFR_HUD": (VfrHud.MSG_ID, _vfr_hud),
    "GPS_GLOBAL_ORIGIN": (GpsGlobalOrigin.MSG_ID, _gps_global_origin),
    "HOME_POSITION": (HomePosition.MSG_ID, _home_position),
    "SET_ATTITUDE_TARGET": (SetAttitudeTarget.MSG_ID, _set_attitude_target),
    "ATTITUDE_TARGET": (AttitudeTarget.MSG_ID, _attitude_target),
    "NAV_CONTROLLER_OUTPUT": (NavControllerOutput.MSG_ID, _nav_controller_output),
    "COMMAND_LONG": (CommandLong.MSG_ID, _command_long),
    "MISSION_ITEM": (MSG_ID_MISSION_ITEM, _mission_item),
    "MISSION_REQUEST": (MSG_ID_MISSION_REQUEST, _by_name(MissionRequestInt)),  # the float form asks the same
    "ADSB_VEHICLE": (AdsbVehicle.MSG_ID, _adsb_vehicle),
}
DECODED_IDS = frozenset(mid for mid, _ in DECODERS.values())
_ENCODE_NAMES = {kind: f"{name.lower()}_encode" for name, kind in PLAIN.items()}


def decode(msg: Any) -> Record | None:
    """The record of a pymavlink message (or anything with its fields and ``get_type``), None for other types."""
    entry = DECODERS.get(msg.get_type())
    return entry[1](msg, msg.get_srcSystem(), msg.get_srcComponent()) if entry is not None else None


# ------------------------------------------------------------------------------------ encoding
def encode(mav: Any, rec: Record) -> Any:
    """The pymavlink message for a record we send; ``mav`` is a codec's encoder (:class:`dialect.Codec`)."""
    kind = type(rec)
    name = _ENCODE_NAMES.get(kind)
    if name is not None:
        return getattr(mav, name)(*rec[:-2])
    if kind is SetAttitudeTarget:
        return mav.set_attitude_target_encode(rec.time_boot_ms, rec.target_system, rec.target_component,
                                              rec.type_mask, rec.q, 0.0, 0.0, 0.0, rec.thrust)  # fmt: skip
    if kind is CommandLong:
        return mav.command_long_encode(rec.target_system, rec.target_component, rec.command, 0, *rec.params)
    if kind is Statustext:
        return mav.statustext_encode(rec.severity, rec.text.encode("ascii", "replace")[:50])
    if kind is ParamSet:
        return mav.param_set_encode(rec.target_system, rec.target_component, rec.param_id.encode("ascii"),
                                    rec.param_value, rec.param_type)  # fmt: skip
    raise TypeError(f"no encoder for {kind.__name__}")


def command_long(target: tuple[int, int], command: int, *params: float) -> CommandLong:
    """A COMMAND_LONG to ``target`` (system, component), unused params 0."""
    p = (tuple(params) + (0.0,) * 7)[:7]
    return CommandLong(target[0], target[1], command, p)  # type: ignore[arg-type]


def f32(x: float) -> float:
    """``x`` rounded to float32, as it travels in a MAVLink float field."""
    return struct.unpack("<f", struct.pack("<f", x))[0]  # type: ignore[no-any-return]
