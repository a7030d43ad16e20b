"""What the vehicle tells: the telemetry builders, their rates and scheduler, and the drop reports.

Owns the 16 message builders (HEARTBEAT ... AUTOPILOT_VERSION, BATTERY_STATUS, WIND), :data:`DEFAULT_RATES_HZ`, the
interval table and MAV_CMD_SET_MESSAGE_INTERVAL (:meth:`Telemetry.set_interval`), the scheduler
(:meth:`Telemetry.send_due`), what the autopilot reports after a step (STATUSTEXT, MISSION_ITEM_REACHED,
a HEARTBEAT on a mode change, MISSION_CURRENT), and :class:`Drops` (the drop counters' STATUSTEXT).

Telemetry (rates in simulated time; MAV_CMD_SET_MESSAGE_INTERVAL changes them, at most
one message per physics step)
    HEARTBEAT 1 Hz, SYS_STATUS 1, SYSTEM_TIME 1, MISSION_CURRENT 1, GPS_RAW_INT 2,
    VFR_HUD 4, ATTITUDE 10, GLOBAL_POSITION_INT 10, LOCAL_POSITION_NED 10; on request
    (MAV_CMD_REQUEST_MESSAGE, or an interval) also ATTITUDE_QUATERNION, HOME_POSITION,
    GPS_GLOBAL_ORIGIN, EXTENDED_SYS_STATE, AUTOPILOT_VERSION. ``time_boot_ms`` is the
    simulated time. ATTITUDE pitch is gamma + the airframe's pitch offset; its rates are
    body rates from the Euler-angle rates of the model.

Drops (counted in SYS_STATUS and announced by a STATUSTEXT at most once a second per kind)
    ``errors_count1`` undecodable data and bad CRCs, ``errors_count2`` packets whose
    target_system is neither 0 nor ours, ``errors_count3`` SET_ATTITUDE_TARGET with a
    non-finite value or a non-unit quaternion, ``errors_count4`` stale lockstep replies;
    ``errors_comm`` is their sum, with unsigned or badly signed packets (``--signing-key``)
    and datagrams over the input budget, and ``drop_rate_comm`` their share of all packets
    received (centi-percent).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from apf_mav.core.airframe import Airframe, pitch_from_gamma
from apf_mav.core.frames import euler_to_quaternion
from apf_mav.core.geo import GeoOrigin, ned_to_geodetic

from .autopilot import Autopilot
from .faults import GpsGlitch
from .modes import PX4, Mode, encode_custom_mode
from .protocols import Mission, home_e7
from .stepping import Sim
from .transport import Counters, M, Outbox

DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
}
# REQUEST_DATA_STREAM's groups as ArduPilot defines them (libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp,
# STREAM_*_msgs, ArduPilot 90700977c5), for the messages this plant sends: a request sets every message of the
# group (ALL: every group) to the requested rate, or stops them (GCS_Param.cpp, handle_request_data_stream)
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_MISSION_CURRENT,
                                        M.MAVLINK_MSG_ID_GPS_RAW_INT),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME,),
}  # fmt: skip
SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
# healthy: every sensor, and the geofence as ArduPilot reports a vehicle without one (GCS.cpp: the health bit is
# set unless AC_Fence::sys_status_failed(), which is false with no fence present). Without it MAVProxy's fence
# module announced "fence breach" on connect.
HEALTH = SENSORS | M.MAV_SYS_STATUS_GEOFENCE


class Drops:
    """Count a drop by kind (a :class:`Counters` field); a WARNING STATUSTEXT at most once per simulated second."""

    def __init__(self, counters: Counters, outbox: Outbox, sim: Sim) -> None:
        self.counters = counters
        self.outbox = outbox
        self.sim = sim
        self._last_text_us: dict[str, int] = {}

    def drop(self, kind: str, text: str) -> None:
        setattr(self.counters, kind, getattr(self.counters, kind) + 1)
        last = self._last_text_us.get(kind)
        if last is None or self.sim.t_us - last >= 1_000_000:
            self._last_text_us[kind] = self.sim.t_us
            self.outbox.statustext(f"{text} ({getattr(self.counters, kind)})", M.MAV_SEVERITY_WARNING)


class Telemetry:
    """The vehicle's messages from the simulation's state, each sent at its rate in simulated time."""

    def __init__(self, outbox: Outbox, sim: Sim, ap: Autopilot, mission: Mission, counters: Counters, *,
                 airframe: Airframe, home: GeoOrigin, gps_glitch: GpsGlitch | None, flavour: str,
                 system_id: int) -> None:  # fmt: skip
        self.outbox = outbox
        self.mav = outbox.mav
        self.sim = sim
        self.ap = ap
        self.mission = mission
        self.counters = counters
        self.airframe = airframe
        self.home = home
        self.gps_glitch = gps_glitch
        self.flavour = flavour
        self.system_id = system_id
        self.interval_us: dict[int, int] = {mid: round(1e6 / hz) for mid, hz in DEFAULT_RATES_HZ.items()}
        self._next_due_us: dict[int, int] = dict.fromkeys(self.interval_us, 0)
        self.builders: dict[int, Callable[[], Any]] = self._make_builders()
        self._unix_start_us = int(time.time() * 1e6)
        self._last_mission_current = -2

    # ---- scheduling ----------------------------------------------------------------------------
    def send_due(self) -> None:
        t = self.sim.t_us
        for mid, interval in self.interval_us.items():
            if interval <= 0 or t < self._next_due_us.get(mid, 0):
                continue
            nxt = self._next_due_us.get(mid, 0) + interval
            self._next_due_us[mid] = nxt if nxt > t else t + interval
            self.outbox.send(self.builders[mid]())

    def set_interval(self, mid: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL as ArduPilot's ``GCS_MAVLINK::set_message_interval``: -1 off, 0 the default
        rate, another negative interval denied, at most 60 s, at most one per physics step; a message it cannot
        send denied, saying so as ArduPilot SITL does ("No ap_message for mavlink id (N)")."""
        if mid not in self.builders:
            self.outbox.statustext(f"No ap_message for mavlink id ({mid})")
            return M.MAV_RESULT_DENIED
        if interval_us == 0:
            hz = DEFAULT_RATES_HZ.get(mid)
            self.interval_us[mid] = round(1e6 / hz) if hz else -1
        elif interval_us == -1:
            self.interval_us[mid] = -1
        elif interval_us < 0:
            return M.MAV_RESULT_DENIED
        else:
            self.interval_us[mid] = max(min(round(interval_us), 60_000_000), self.sim.dt_us)
        self._next_due_us[mid] = self.sim.t_us
        return M.MAV_RESULT_ACCEPTED

    def request_data_stream(self, stream_id: int, rate_hz: int, start_stop: int) -> None:
        """REQUEST_DATA_STREAM as ArduPilot answers it: every message of the group (or of all groups) at
        ``rate_hz``, or off (start_stop 0, or a rate of 0); another start_stop is ignored."""
        if start_stop not in (0, 1):
            return
        every = stream_id == M.MAV_DATA_STREAM_ALL
        groups = list(DATA_STREAMS.values()) if every else [DATA_STREAMS.get(stream_id, ())]
        for group in groups:
            for mid in group:
                self.set_interval(mid, 1e6 / rate_hz if start_stop == 1 and rate_hz > 0 else -1)

    def after_autopilot(self) -> None:
        """What the autopilot's last update has to report: events, items reached, mode changes, current item."""
        ap = self.ap
        for text in ap.events:
            severity = M.MAV_SEVERITY_CRITICAL if text.startswith("Failsafe") else M.MAV_SEVERITY_INFO
            self.outbox.statustext(text, severity)
        ap.events.clear()
        for seq in ap.reached:
            self.outbox.send(self.mav.mission_item_reached_encode(seq))
        ap.reached.clear()
        if ap.mode_changes:
            ap.mode_changes.clear()
            self.outbox.send(self.build_heartbeat())
        current = self.mission.wp_index()
        if current != self._last_mission_current:
            self._last_mission_current = current
            self.outbox.send(self.build_mission_current())

    def send_mission_current(self) -> None:
        self.outbox.send(self.build_mission_current())

    # ---- telemetry builders ------------------------------------------------------------------
    def _make_builders(self) -> dict[int, Callable[[], Any]]:
        return {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.build_heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._build_sys_status,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._build_system_time,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self.build_mission_current,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._build_gps_raw_int,
            M.MAVLINK_MSG_ID_VFR_HUD: self._build_vfr_hud,
            M.MAVLINK_MSG_ID_ATTITUDE: self._build_attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._build_attitude_quaternion,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._build_global_position_int,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._build_local_position_ned,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._build_home_position,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._build_gps_global_origin,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._build_extended_sys_state,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._build_autopilot_version,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._build_battery_status,
            M.MAVLINK_MSG_ID_WIND: self._build_wind,
        }

    def _velocity_ned(self) -> tuple[float, float, float]:
        """Ground velocity: air-relative velocity plus the wind (none on the take-off run, which is in still air)."""
        s = self.sim.state
        vh = s.airspeed_mps * math.cos(s.gamma_rad)
        on_wheels = not self.ap.airborne and s.down_m >= 0.0 and s.airspeed_mps < self.airframe.speed_min_mps
        wn, we, wd = (0.0, 0.0, 0.0) if on_wheels else self.ap.dynamics.wind_ned_mps
        return (
            vh * math.cos(s.heading_rad) + wn,
            vh * math.sin(s.heading_rad) + we,
            -s.airspeed_mps * math.sin(s.gamma_rad) + wd,
        )

    def _euler_rates(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) rates of the model under the last demand (zero while sitting still)."""
        s = self.sim.state
        if self.ap.idle_on_ground or (not self.ap.airborne and s.down_m >= 0.0):
            return 0.0, 0.0, 0.0
        d = self.sim.demand
        tc, bc, gc = self.ap.dynamics.saturate(d.thrust_n, d.bank_rad, d.gamma_rad)
        der = self.ap.dynamics.derivatives(s, tc, bc, gc)
        return der[6], der[5], der[3]

    def _attitude(self) -> tuple[float, float, float, float, float, float]:
        s = self.sim.state
        roll, yaw = s.bank_rad, s.heading_rad
        pitch = pitch_from_gamma(self.airframe, s.gamma_rad, self.ap.dynamics.eas_mps(s), s.load_factor())
        droll, dpitch, dyaw = self._euler_rates()
        sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
        p = droll - dyaw * sp
        q = dpitch * cr + dyaw * sr * cp
        r = -dpitch * sr + dyaw * cr * cp
        return roll, pitch, yaw, p, q, r

    def _reported_ne(self) -> tuple[float, float]:
        """The position the telemetry reports: the true one, off by the GPS glitch while it lasts."""
        s = self.sim.state
        glitch = self.gps_glitch
        if glitch is None:
            return s.north_m, s.east_m
        dn, de = glitch.offset_m(self.sim.t_us)
        return s.north_m + dn, s.east_m + de

    def _geodetic_e7(self) -> tuple[int, int, float]:
        north, east = self._reported_ne()
        lat, lon, alt = ned_to_geodetic(north, east, self.sim.state.down_m, self.home)
        return round(lat * 1e7), round(lon * 1e7), alt

    def build_heartbeat(self) -> Any:
        mode = self.ap.mode
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if mode != Mode.MANUAL:
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode in (Mode.GUIDED, Mode.AUTO, Mode.RTL, Mode.LOITER, Mode.CIRCLE, Mode.TAKEOFF):
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if mode in (Mode.AUTO, Mode.RTL, Mode.LOITER, Mode.TAKEOFF):
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        autopilot = M.MAV_AUTOPILOT_PX4 if self.flavour == PX4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA
        status = M.MAV_STATE_ACTIVE if self.ap.armed else M.MAV_STATE_STANDBY
        return self.mav.heartbeat_encode(M.MAV_TYPE_FIXED_WING, autopilot, base,
                                         encode_custom_mode(self.flavour, mode), status)  # fmt: skip

    def _build_sys_status(self) -> Any:
        c = self.counters
        rate = min(10000, round(10000 * c.dropped / c.received)) if c.received else 0
        return self.mav.sys_status_encode(SENSORS, SENSORS, HEALTH, 100, 12600, -1, -1, rate,
                                          min(c.dropped, 65535), min(c.bad_data, 65535), min(c.wrong_target, 65535),
                                          min(c.invalid_setpoint, 65535), min(c.stale_lockstep, 65535))  # fmt: skip

    def _build_system_time(self) -> Any:
        return self.mav.system_time_encode(self._unix_start_us + self.sim.t_us, self.sim.t_ms)

    def build_mission_current(self) -> Any:
        wp = self.mission.wp_index()
        return self.mav.mission_current_encode(max(wp, 0), len(self.mission.items))

    def _build_gps_raw_int(self) -> Any:
        lat, lon, alt = self._geodetic_e7()
        vn, ve, _ = self._velocity_ned()
        cog = round(math.degrees(math.atan2(ve, vn)) * 100) % 36000
        return self.mav.gps_raw_int_encode(self.sim.t_us, M.GPS_FIX_TYPE_3D_FIX, lat, lon, round(alt * 1000), 100,
                                           100, min(65534, round(math.hypot(vn, ve) * 100)), cog, 10)  # fmt: skip

    def _build_vfr_hud(self) -> Any:
        s = self.sim.state
        vn, ve, vd = self._velocity_ned()
        heading = round(math.degrees(s.heading_rad)) % 360
        throttle = round(100 * s.thrust_n / self.airframe.thrust_max_n)
        alt = self.home.alt_m - s.down_m
        eas = self.ap.dynamics.eas_mps(s)  # what ArduPilot and PX4 report (apf_mav.core.atmosphere)
        return self.mav.vfr_hud_encode(eas, math.hypot(vn, ve), heading, throttle, alt, -vd)

    def _build_attitude(self) -> Any:
        roll, pitch, yaw, p, q, r = self._attitude()
        return self.mav.attitude_encode(self.sim.t_ms, roll, pitch, yaw, p, q, r)

    def _build_attitude_quaternion(self) -> Any:
        roll, pitch, yaw, p, q, r = self._attitude()
        w, x, y, z = euler_to_quaternion(roll, pitch, yaw)
        return self.mav.attitude_quaternion_encode(self.sim.t_ms, w, x, y, z, p, q, r)

    def _build_global_position_int(self) -> Any:
        s = self.sim.state
        lat, lon, alt = self._geodetic_e7()
        vn, ve, vd = self._velocity_ned()
        hdg = round(math.degrees(s.heading_rad) * 100) % 36000
        return self.mav.global_position_int_encode(self.sim.t_ms, lat, lon, round(alt * 1000),
                                                   round(-s.down_m * 1000), _i16(vn * 100), _i16(ve * 100),
                                                   _i16(vd * 100), hdg)  # fmt: skip

    def _build_local_position_ned(self) -> Any:
        s = self.sim.state
        vn, ve, vd = self._velocity_ned()
        north, east = self._reported_ne()
        return self.mav.local_position_ned_encode(self.sim.t_ms, north, east, s.down_m, vn, ve, vd)

    def _build_home_position(self) -> Any:
        lat, lon, alt = home_e7(self.home)
        return self.mav.home_position_encode(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                             self.sim.t_us)  # fmt: skip

    def _build_gps_global_origin(self) -> Any:
        lat, lon, alt = home_e7(self.home)
        return self.mav.gps_global_origin_encode(lat, lon, alt, self.sim.t_us)

    def _build_extended_sys_state(self) -> Any:
        landed = M.MAV_LANDED_STATE_IN_AIR if self.ap.airborne else M.MAV_LANDED_STATE_ON_GROUND
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)

    def _build_autopilot_version(self) -> Any:
        caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)  # fmt: skip
        version = (4 << 24) | (5 << 16) | (0 << 8) | 255  # reports itself as a 4.5.0 official release
        return self.mav.autopilot_version_encode(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                 self.system_id)  # fmt: skip


    def _build_battery_status(self) -> Any:
        """No battery is modelled: SYS_STATUS's 12.6 V, current, consumption and charge unknown (-1)."""
        volts = [12600] + [65535] * 9
        return self.mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_UNKNOWN, 32767, volts,
                                              -1, -1, -1, -1)  # fmt: skip

    def _build_wind(self) -> Any:
        """ArduPilot's WIND: the direction it blows FROM (deg), its horizontal speed, and speed_z = -down."""
        wn, we, wd = self.ap.dynamics.wind_ned_mps
        direction = math.degrees(math.atan2(-we, -wn)) if (wn or we) else 0.0
        return self.mav.wind_encode(direction, math.hypot(wn, we), -wd)


def _i16(x: float) -> int:
    return max(-32768, min(32767, round(x)))
