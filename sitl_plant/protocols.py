"""The mission and parameter protocols, as ArduPlane speaks them.

Owns the stored :class:`Mission` (of the edge's MISSION_ITEM_INT records) (item 0 is home, as in ArduPilot; items come
back as uploaded), :class:`MissionProtocol` (MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT
(or MISSION_ITEM) / MISSION_ACK upload with retries, MISSION_REQUEST_LIST download,
MISSION_CLEAR_ALL, MISSION_SET_CURRENT; the same for the fence, stored and checked as ArduPlane does
(:mod:`sitl_plant.fence`); rally points refused) and :class:`ParamProtocol`
(the airframe and autopilot values under ArduPlane's names, read-only).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from apf_mav.core.airframe import Airframe
from apf_mav.core.geo import GeoOrigin, geodetic_to_ned
from apf_mav.mavlink.messages import GLOBAL_FRAMES
from apf_mav.mavlink.messages import MissionItemInt as MissionItem  # the item stored as uploaded

from .autopilot import Autopilot, NavTarget
from .fence import check_item, stored, validate_fence
from .transport import Handler, M, Outbox

MAX_MISSION_ITEMS = 1000
MISSION_RETRY_S = 1.0
MISSION_RETRIES = 5
AMSL_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT}


def home_e7(home: GeoOrigin) -> tuple[int, int, int]:
    """Home as MAVLink integers: latitude and longitude in 1e-7 degrees, altitude in mm."""
    return round(home.lat_deg * 1e7), round(home.lon_deg * 1e7), round(home.alt_m * 1000)


def nav_target(item: MissionItem, home: GeoOrigin) -> NavTarget:
    """What the built-in autopilot flies for ``item``: north, east (m from home) and altitude above home."""
    if item.frame in GLOBAL_FRAMES:
        if item.x == 0 and item.y == 0:
            north = east = 0.0
        else:
            north, east, _ = geodetic_to_ned(item.x / 1e7, item.y / 1e7, home.alt_m, home)
        alt = item.z - home.alt_m if item.frame in AMSL_FRAMES else item.z
    elif item.frame == M.MAV_FRAME_LOCAL_NED:
        north, east, alt = item.x, item.y, -item.z
    else:
        north, east, alt = 0.0, 0.0, item.z
    return NavTarget(item.seq, item.command, float(north), float(east), float(alt))


class Mission:
    """The stored mission (item 0 is home, as in ArduPilot) and the item the autopilot flies."""

    def __init__(self, ap: Autopilot, home: GeoOrigin) -> None:
        self.ap = ap
        self.home = home
        self.items: list[MissionItem] = [self.home_item()]
        self.fence: list[MissionItem] = []  # as stored (sitl_plant.fence.stored)

    def home_item(self) -> MissionItem:
        lat, lon, alt_mm = home_e7(self.home)
        return MissionItem(0, 0, 0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0, lat, lon,
                           alt_mm / 1000)  # fmt: skip

    def replace(self, items: list[MissionItem]) -> None:
        """Store ``items`` and give them to the autopilot. Item 0 is home whatever was uploaded as it: ArduPilot
        serves its current home there (AP_Mission::read_cmd_from_storage)."""
        self.items = [self.home_item()] + list(items[1:])
        self.ap.set_mission([nav_target(item, self.home) for item in items])

    def wp_index(self) -> int:
        """The current item (-1 without a mission)."""
        n = len(self.items)
        if n <= 1:
            return -1
        return min(self.ap.current_seq, n - 1)


@dataclass
class _Upload:
    count: int
    peer: tuple[int, int]
    items: list[MissionItem]
    last_request_wall: float
    retries: int = 0
    mission_type: int = 0


TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE)


def _peer(msg: Any) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


class MissionProtocol:
    """Upload (with retries on wall time), download, clear and set current; ``report_current`` sends MISSION_CURRENT."""

    def __init__(self, mission: Mission, outbox: Outbox, report_current: Callable[[], None]) -> None:
        self.mission = mission
        self.outbox = outbox
        self.mav = outbox.mav
        self.report_current = report_current
        self._upload: _Upload | None = None

    def handlers(self) -> dict[str, Handler]:
        return {
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_ITEM_INT": self._on_mission_item,
            "MISSION_ITEM": self._on_mission_item,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_REQUEST_INT": self._on_mission_request,
            "MISSION_REQUEST": self._on_mission_request,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "MISSION_SET_CURRENT": self._on_mission_set_current,
        }

    def _send(self, msg: Any) -> None:
        self.outbox.send(msg)

    def _on_mission_count(self, msg: Any) -> None:
        peer = _peer(msg)
        mt = getattr(msg, "mission_type", 0)
        if mt not in TYPES:
            self._send(self.mav.mission_ack_encode(*peer, M.MAV_MISSION_UNSUPPORTED, mt))
            return
        if msg.count > MAX_MISSION_ITEMS:
            self._send(self.mav.mission_ack_encode(*peer, M.MAV_MISSION_NO_SPACE, mt))
            self.outbox.statustext(
                f"Mission of {msg.count} items refused: {MAX_MISSION_ITEMS} at most", M.MAV_SEVERITY_WARNING
            )
            return
        if msg.count == 0:
            self._store(mt, [])
            self._send(self.mav.mission_ack_encode(*peer, M.MAV_MISSION_ACCEPTED, mt))
            return
        self._upload = _Upload(msg.count, peer, [], time.monotonic(), mission_type=mt)
        self._send(self.mav.mission_request_int_encode(*peer, 0, mt))

    def _on_mission_item(self, msg: Any) -> None:
        up = self._upload
        mt = getattr(msg, "mission_type", 0)
        if up is None or mt != up.mission_type:
            return
        if msg.seq != len(up.items):  # out of order: ask again for the one we need
            self._send(self.mav.mission_request_int_encode(*up.peer, len(up.items), mt))
            return
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM" and msg.frame in GLOBAL_FRAMES:
            x, y = round(x * 1e7), round(y * 1e7)
        item = MissionItem(0, 0, msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                           msg.param2, msg.param3, msg.param4, int(x), int(y), msg.z, mt)  # fmt: skip
        if mt == M.MAV_MISSION_TYPE_FENCE and (bad := check_item(item)):
            self._upload = None
            self._send(self.mav.mission_ack_encode(*up.peer, bad, mt))
            return
        up.items.append(item)
        up.last_request_wall = time.monotonic()
        up.retries = 0
        if len(up.items) < up.count:
            self._send(self.mav.mission_request_int_encode(*up.peer, len(up.items), mt))
            return
        self._upload = None
        problem = validate_fence(up.items) if mt == M.MAV_MISSION_TYPE_FENCE else None
        if problem is not None:
            self.outbox.statustext(problem, M.MAV_SEVERITY_WARNING)
            self._send(self.mav.mission_ack_encode(*up.peer, M.MAV_MISSION_ERROR, mt))
            return
        self._store(mt, up.items)
        self._send(self.mav.mission_ack_encode(*up.peer, M.MAV_MISSION_ACCEPTED, mt))

    def _store(self, mission_type: int, items: list[MissionItem]) -> None:
        """Keep an upload of ``mission_type`` (none: cleared; the mission keeps its home item)."""
        if mission_type == M.MAV_MISSION_TYPE_FENCE:
            self._set_fence(items)
        elif mission_type == M.MAV_MISSION_TYPE_MISSION:
            self._set_mission(items or [self.mission.home_item()])

    def _set_fence(self, items: list[MissionItem]) -> None:
        self.mission.fence = [stored(it) for it in items]
        self.outbox.statustext(f"Fence: {len(items)} items" if items else "Fence cleared")

    def retry(self) -> None:
        """Ask again for the item an upload waits for (after MISSION_RETRY_S of wall time), or give up."""
        up = self._upload
        if up is None or time.monotonic() - up.last_request_wall < MISSION_RETRY_S:
            return
        if up.retries >= MISSION_RETRIES:
            self._upload = None
            self._send(self.mav.mission_ack_encode(*up.peer, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type))
            what = "Fence" if up.mission_type == M.MAV_MISSION_TYPE_FENCE else "Mission"
            self.outbox.statustext(f"{what} upload timed out", M.MAV_SEVERITY_WARNING)
            return
        up.retries += 1
        up.last_request_wall = time.monotonic()
        self._send(self.mav.mission_request_int_encode(*up.peer, len(up.items), up.mission_type))

    def _set_mission(self, items: list[MissionItem]) -> None:
        self.mission.replace(items)
        self.outbox.statustext(f"Mission: {len(items) - 1} items" if len(items) > 1 else "Mission cleared")
        self.report_current()

    def _stored(self, mission_type: int) -> list[MissionItem] | None:
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            return self.mission.items
        return self.mission.fence if mission_type == M.MAV_MISSION_TYPE_FENCE else None

    def _on_mission_request_list(self, msg: Any) -> None:
        peer = _peer(msg)
        mission_type = getattr(msg, "mission_type", 0)
        items = self._stored(mission_type)
        self._send(self.mav.mission_count_encode(*peer, len(items) if items is not None else 0, mission_type))

    def _on_mission_request(self, msg: Any) -> None:
        peer = _peer(msg)
        mt = getattr(msg, "mission_type", 0)
        items = self._stored(mt)
        if items is None or not 0 <= msg.seq < len(items):
            self._send(self.mav.mission_ack_encode(*peer, M.MAV_MISSION_INVALID_SEQUENCE, mt))
            return
        it = items[msg.seq]
        current = 1 if mt == M.MAV_MISSION_TYPE_MISSION and it.seq == self.mission.wp_index() else 0
        if msg.get_type() == "MISSION_REQUEST":
            x: float = it.x / 1e7 if it.frame in GLOBAL_FRAMES else it.x
            y: float = it.y / 1e7 if it.frame in GLOBAL_FRAMES else it.y
            out = self.mav.mission_item_encode(*peer, it.seq, it.frame, it.command, current, it.autocontinue,
                                               it.param1, it.param2, it.param3, it.param4, x, y, it.z,
                                               mt)  # fmt: skip
        else:
            out = self.mav.mission_item_int_encode(*peer, it.seq, it.frame, it.command, current, it.autocontinue,
                                                   it.param1, it.param2, it.param3, it.param4, it.x, it.y,
                                                   it.z, mt)  # fmt: skip
        self._send(out)

    def _on_mission_clear_all(self, msg: Any) -> None:
        peer = _peer(msg)
        mt = getattr(msg, "mission_type", 0)
        self._store(mt, [])
        self._send(self.mav.mission_ack_encode(*peer, M.MAV_MISSION_ACCEPTED, mt))

    def _on_mission_set_current(self, msg: Any) -> None:
        self.mission.ap.set_current(msg.seq)
        self.report_current()


# ---- parameters (read-only: the airframe and the autopilot's settings) ------------------------
def plant_params(airframe: Airframe, ap: Autopilot, system_id: int) -> list[tuple[str, float]]:
    """The parameters, under ArduPlane's names where one exists (``AF_*``: the airframe's own)."""
    a, c = airframe, ap.config
    cruise_true = ap.dynamics.true_airspeed_mps(c.cruise_speed_mps, 0.0)  # at home: the cruise speed is equivalent
    trim_pct = 100.0 * ap.dynamics.trim_thrust_n(cruise_true) / a.thrust_max_n
    return [
        ("SYSID_THISMAV", float(system_id)),
        ("ROLL_LIMIT_DEG", math.degrees(a.bank_max_rad)),
        ("PTCH_LIM_MAX_DEG", math.degrees(a.pitch_limits_rad[1])),
        ("PTCH_LIM_MIN_DEG", math.degrees(a.pitch_limits_rad[0])),
        ("AIRSPEED_CRUISE", c.cruise_speed_mps),
        ("AIRSPEED_MIN", a.speed_min_mps),
        ("AIRSPEED_MAX", a.speed_max_mps),
        ("TRIM_THROTTLE", trim_pct),
        ("THR_MIN", 100.0 * a.thrust_min_n / a.thrust_max_n),
        ("THR_MAX", 100.0),
        ("WP_LOITER_RAD", c.loiter_radius_m),
        ("WP_RADIUS", c.wp_radius_m),
        ("RTL_ALTITUDE", c.rtl_alt_m),
        ("TKOFF_ALT", c.takeoff_alt_m),
        ("COM_OF_LOSS_T", c.offboard_loss_timeout_s),
        ("AF_MASS_KG", a.mass_kg),
        ("AF_WING_AREA_M2", a.wing_area_m2),
        ("AF_CD0", a.cd0),
        ("AF_CL_MAX", a.cl_max),
        ("AF_RHO_KGPM3", a.air_density_kgpm3),
        ("AF_THRUST_MAX_N", a.thrust_max_n),
        ("AF_SPAN_M", a.wing_span_m),
        ("AF_OSWALD", a.oswald_efficiency),
        ("AF_K_INDUCED", a.induced_drag_k),
        ("AF_TAU_THRUST_S", a.tau_thrust_s),
        ("AF_TAU_BANK_S", a.tau_bank_s),
        ("AF_TAU_GAMMA_S", a.tau_gamma_s),
        ("AF_PITCH_OFS_DEG", math.degrees(a.pitch_offset_rad)),
    ]


class ParamProtocol:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ answered with PARAM_VALUE; PARAM_SET refused (read-only)."""

    def __init__(self, params: list[tuple[str, float]], outbox: Outbox) -> None:
        self.params = params
        self.outbox = outbox
        self.mav = outbox.mav

    def handlers(self) -> dict[str, Handler]:
        return {
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
        }

    def _param_value(self, index: int) -> Any:
        name, value = self.params[index]
        return self.mav.param_value_encode(name.encode(), value, M.MAV_PARAM_TYPE_REAL32, len(self.params), index)

    def _on_param_request_list(self, msg: Any) -> None:
        for i in range(len(self.params)):
            self.outbox.send(self._param_value(i))

    def _param_index(self, name: str, index: int) -> int | None:
        if 0 <= index < len(self.params) and (not name or name == self.params[index][0]):
            return index
        return next((i for i, (n, _) in enumerate(self.params) if n == name), None)

    def _on_param_request_read(self, msg: Any) -> None:
        i = self._param_index(msg.param_id, msg.param_index)
        if i is not None:
            self.outbox.send(self._param_value(i))

    def _on_param_set(self, msg: Any) -> None:
        """As ArduPilot answers a parameter it will not set (GCS_Param.cpp, handle_param_set): the warning and the
        unchanged PARAM_VALUE; nothing for an unknown name or a non-finite value."""
        i = self._param_index(msg.param_id, -1)
        if i is not None and math.isfinite(msg.param_value):
            self.outbox.statustext(f"Param write denied ({msg.param_id})", M.MAV_SEVERITY_WARNING)
            self.outbox.send(self._param_value(i))
