"""Missions as MISSION_ITEM_INT items, from any source, turned into local NED.

Files (:mod:`apf_mav.formats.mission_files`: ``.plan``, ``.waypoints``) and a mission downloaded from the
vehicle (:func:`mission_from_items`) are all turned into :class:`MissionItem`, MAVLink's MISSION_ITEM_INT
(lat/lon in integer degE7, as the vehicle stores them, params 1-4), and go through the same code from
items to waypoints: :func:`geo_mission_from_items` gives a :class:`GeoMission`, checked, which
``to_mission(origin)`` places in the local frame.

What the items do:

* NAV_WAYPOINT (16) and NAV_SPLINE_WAYPOINT (82, flown as a plain waypoint) are waypoints; a
  NAV_WAYPOINT's param 2 > 0 is its own acceptance radius;
* the centre of NAV_LOITER_UNLIM / TURNS / TIME / TO_ALT (17, 18, 19, 31) is flown THROUGH, not
  loitered; a final one ends the mission in LOITER (a note says which);
* NAV_TAKEOFF (22) is the autopilot's: its altitude is where the guidance is engaged (not before);
* DO_CHANGE_SPEED (178, speed type 0 = airspeed, param 2 in m/s; -2 back to the airframe's cruise)
  sets the cruise airspeed from the next waypoint on;
* a final NAV_RETURN_TO_LAUNCH (20) ends the mission in RTL;
* everything else (other NAV commands such as LAND, CONDITION_*, other DO_*) is ignored and
  counted in the notes; DO_JUMP gets its own note because the mission is then flown once.

Frames of position items: MAV_FRAME_GLOBAL (0) and GLOBAL_INT (5) give altitudes AMSL;
GLOBAL_RELATIVE_ALT (3) and RELATIVE_ALT_INT (6) give altitudes above home; terrain frames
(10, 11) are refused (they need terrain data), any other frame too.

Altitudes: local down is relative to the ORIGIN's altitude AMSL (the EKF origin, or home),
so a relative-altitude waypoint of alt 50 lands at ``down = -(50 + home_amsl - origin_amsl)``,
an AMSL one at ``down = -(alt - origin_amsl)``. The origin defaults to home.

Every mistake is one :class:`InputError` line naming the file, the item or line, and the field.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, NamedTuple

from ..core.geo import GeoOrigin, alt_rel_from_down, deg_from_e7, e7_from_deg, geodetic_to_ned, ned_to_geodetic
from ..core.mission import Mission
from ..errors import InputError

# MAV_FRAME
FRAMES_AMSL = frozenset({0, 5})  # GLOBAL, GLOBAL_INT
FRAMES_RELATIVE = frozenset({3, 6})  # GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT
FRAMES_TERRAIN = frozenset({10, 11})  # GLOBAL_TERRAIN_ALT, GLOBAL_TERRAIN_ALT_INT

# MAV_CMD
NAV_WAYPOINT = 16
NAV_RETURN_TO_LAUNCH = 20
NAV_TAKEOFF = 22
NAV_SPLINE_WAYPOINT = 82
DO_JUMP = 177
DO_CHANGE_SPEED = 178
SPEED_TYPE_AIRSPEED = 0
LAST_NAV_COMMAND = 99  # MAV_CMD_NAV_* are 16..99; CONDITION_* and DO_* come after
WAYPOINT_COMMANDS = frozenset({NAV_WAYPOINT, NAV_SPLINE_WAYPOINT})
NAV_LOITER_UNLIM = 17
LOITER_COMMANDS = frozenset({17, 18, 19, 31})
COMMAND_NAMES = {
    16: "NAV_WAYPOINT", 17: "NAV_LOITER_UNLIM", 18: "NAV_LOITER_TURNS", 19: "NAV_LOITER_TIME",
    20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 22: "NAV_TAKEOFF", 30: "NAV_CONTINUE_AND_CHANGE_ALT",
    31: "NAV_LOITER_TO_ALT", 82: "NAV_SPLINE_WAYPOINT", 84: "NAV_VTOL_TAKEOFF", 85: "NAV_VTOL_LAND",
    93: "NAV_DELAY", 112: "CONDITION_DELAY", 113: "CONDITION_CHANGE_ALT", 114: "CONDITION_DISTANCE",
    115: "CONDITION_YAW", 177: "DO_JUMP", 178: "DO_CHANGE_SPEED", 179: "DO_SET_HOME", 181: "DO_SET_RELAY",
    183: "DO_SET_SERVO", 189: "DO_LAND_START", 201: "DO_SET_ROI", 206: "DO_SET_CAM_TRIGG_DIST",
    2000: "IMAGE_START_CAPTURE", 2500: "VIDEO_START_CAPTURE",
}

MAX_RANGE_M = 100_000.0  # farther from the origin than this is a wrong origin or a wrong file
DEFAULT_ACCEPTANCE_RADIUS_M = 5.0


class MissionItem(NamedTuple):
    """One MISSION_ITEM_INT: ``x``/``y`` latitude/longitude in integer degE7, ``z`` altitude in metres.

    ``where`` names the item in error messages (``"plan.plan: mission.items[3]"``, ``"f.waypoints:5"``);
    empty means ``"<source> seq <seq>"``. A plain 6-tuple ``(seq, frame, command, x, y, z)`` also works.
    ``params``: params 1-4 (a waypoint's acceptance radius is param 2, DO_CHANGE_SPEED's speed too).
    """

    seq: int
    frame: int
    command: int
    x: int
    y: int
    z: float
    where: str = ""
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


def _command_name(command: int) -> str:
    return COMMAND_NAMES.get(command, f"command {command}")


def _as_item(raw: Any, i: int, source: str) -> MissionItem:
    if isinstance(raw, MissionItem):
        item = raw
    elif isinstance(raw, tuple) and not hasattr(raw, "frame"):  # a plain tuple, not a MISSION_ITEM_INT record
        if len(raw) not in (6, 7):
            raise InputError(f"{source} item {i}", f"must be (seq, frame, command, x, y, z), got {raw!r}")
        item = MissionItem(*raw)
    else:  # a MISSION_ITEM_INT record (apf_mav.mavlink.messages), a pymavlink message, anything with its fields
        try:
            params = tuple(float(getattr(raw, f"param{k}", 0.0) or 0.0) for k in (1, 2, 3, 4))
            item = MissionItem(raw.seq, raw.frame, raw.command, raw.x, raw.y, raw.z, params=params)  # type: ignore[arg-type]
        except (AttributeError, TypeError, ValueError):
            raise InputError(f"{source} item {i}", f"is not a mission item: {raw!r}") from None
    where = item.where or f"{source} seq {item.seq}"
    for key in ("seq", "frame", "command", "x", "y"):
        v = getattr(item, key)
        if not isinstance(v, int) or isinstance(v, bool):
            unit = " (degE7, as in MISSION_ITEM_INT)" if key in ("x", "y") else ""
            raise InputError(f"{where} {key}", f"must be an integer{unit}, got {v!r}")
    if not isinstance(item.z, (int, float)) or isinstance(item.z, bool):
        raise InputError(f"{where} alt", f"must be a number, got {item.z!r}")
    for k, v in enumerate(item.params, start=1):
        if not isinstance(v, (int, float)) or isinstance(v, bool) or math.isnan(v):
            raise InputError(f"{where} param{k}", f"must be a number, got {v!r}")
    return item._replace(where=where)


@dataclass(frozen=True, slots=True)
class GeoWaypoint:
    """A waypoint on the globe: WGS-84 degrees, altitude AMSL, where it came from, what its items ask."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    where: str
    acceptance_radius_m: float | None = None  # its own (NAV_WAYPOINT param 2)
    speed_mps: float | None = None  # the cruise airspeed on the leg to it (DO_CHANGE_SPEED)


@dataclass(frozen=True, slots=True)
class GeoMission:
    """A mission as read: its waypoints on the globe, home (None if unknown), the items, and notes.

    Made by :func:`geo_mission_from_items` (which every reader calls), so it is already checked:
    only the origin is still needed.
    """

    source: str
    waypoints: tuple[GeoWaypoint, ...]
    home: GeoOrigin | None
    items: tuple[MissionItem, ...]
    notes: tuple[str, ...] = ()  # what was read but will not be flown as given
    end_mode: str | None = None  # RTL or LOITER when the last NAV item says so
    takeoff_alt_amsl_m: float | None = None  # NAV_TAKEOFF's altitude: the guidance is engaged above it

    def to_mission(self, origin: GeoOrigin | None = None, acceptance_radius_m: float | None = None) -> Mission:
        """Local waypoints about ``origin`` (default: home); ``acceptance_radius_m`` for those without their own."""
        if origin is None:
            if self.home is None:
                raise InputError(self.source, "no home position to use as the local origin; give an origin")
            origin = self.home
        wps = []
        for wp in self.waypoints:
            ned = geodetic_to_ned(wp.lat_deg, wp.lon_deg, wp.alt_amsl_m, origin)
            _check_range(ned, wp.where, origin)
            wps.append(ned)
        radius = DEFAULT_ACCEPTANCE_RADIUS_M if acceptance_radius_m is None else acceptance_radius_m
        radii = tuple(wp.acceptance_radius_m for wp in self.waypoints)
        speeds = tuple(wp.speed_mps for wp in self.waypoints)
        takeoff = origin.alt_m - self.takeoff_alt_amsl_m if self.takeoff_alt_amsl_m is not None else None
        return Mission(tuple(wps), radius, radii if any(r is not None for r in radii) else None,
                       speeds if any(v is not None for v in speeds) else None, self.end_mode, takeoff)  # fmt: skip


@dataclass(frozen=True, slots=True)
class LocalMission:
    """A mission already in local metres about the origin (scenario-style TOML)."""

    source: str
    waypoints_ned: tuple[tuple[float, float, float], ...]
    acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M
    notes: tuple[str, ...] = ()
    speeds_mps: tuple[float | None, ...] | None = None  # change_speed (DO_CHANGE_SPEED)

    def to_mission(self, origin: GeoOrigin | None = None, acceptance_radius_m: float | None = None) -> Mission:
        """The waypoints as they are (they are relative to whatever origin the frame has)."""
        radius = self.acceptance_radius_m if acceptance_radius_m is None else acceptance_radius_m
        return Mission(self.waypoints_ned, radius, speeds_mps=self.speeds_mps)


def _check_range(ned: tuple[float, float, float], where: str, origin: GeoOrigin) -> None:
    dist = math.hypot(ned[0], ned[1])
    if dist > MAX_RANGE_M:
        raise InputError(
            where,
            f"is {dist / 1000:.0f} km from the origin ({origin.lat_deg:.6f}, {origin.lon_deg:.6f}); "
            f"more than {MAX_RANGE_M / 1000:.0f} km means a wrong origin or a wrong file",
        )


def _position(item: MissionItem) -> tuple[float, float]:
    """(lat_deg, lon_deg) of a position item, checked."""
    if item.x == 0 and item.y == 0:
        raise InputError(
            f"{item.where} lat/lon",
            f"{_command_name(item.command)} at 0, 0: ArduPilot reads that as 'no position' (here, wherever "
            "the aircraft happens to be); give the waypoint's position",
        )
    if abs(item.x) > 900_000_000:
        raise InputError(f"{item.where} lat", f"must be within -90..90 deg, got {deg_from_e7(item.x)!r}")
    if abs(item.y) > 1_800_000_000:
        raise InputError(f"{item.where} lon", f"must be within -180..180 deg, got {deg_from_e7(item.y)!r}")
    return deg_from_e7(item.x), deg_from_e7(item.y)


def _altitude_amsl(item: MissionItem, home: GeoOrigin | None, source: str) -> float:
    z = float(item.z)
    if not math.isfinite(z):
        raise InputError(f"{item.where} alt", f"must be a finite number, got {item.z!r}")
    if item.frame in FRAMES_AMSL:
        return z
    if item.frame in FRAMES_RELATIVE:
        if home is None:
            raise InputError(
                f"{item.where} frame",
                f"altitude relative to home (frame {item.frame}) but {source} has no home position",
            )
        return home.alt_m + z
    if item.frame in FRAMES_TERRAIN:
        raise InputError(
            f"{item.where} frame",
            f"terrain-relative altitude (frame {item.frame}) needs terrain data; use frame 0 (AMSL) or 3 (above home)",
        )
    raise InputError(
        f"{item.where} frame",
        f"unknown frame {item.frame} for {_command_name(item.command)}: "
        "expected 0 or 5 (AMSL) or 3 or 6 (relative to home)",
    )


class _Resolved(NamedTuple):
    waypoints: tuple[GeoWaypoint, ...]
    notes: tuple[str, ...]
    end_mode: str | None
    takeoff_alt_amsl_m: float | None


def _resolve(items: tuple[MissionItem, ...], home: GeoOrigin | None, source: str) -> _Resolved:
    """The one path from mission items to waypoints on the globe, with notes on what was left out."""
    wps: list[GeoWaypoint] = []
    ignored: dict[str, int] = {}
    notes: list[str] = []
    speed: float | None = None  # the cruise airspeed the last DO_CHANGE_SPEED asked
    end_mode: str | None = None
    takeoff: float | None = None
    navs = [it for it in items if it.command <= LAST_NAV_COMMAND]
    final = navs[-1] if navs else None
    for i, item in enumerate(items):
        if i and item.seq != items[i - 1].seq + 1:
            raise InputError(f"{item.where} seq", f"out of order: {item.seq} after {items[i - 1].seq}")
        cmd = item.command
        if cmd in WAYPOINT_COMMANDS or cmd in LOITER_COMMANDS:
            lat, lon = _position(item)
            own = item.params[1] if cmd == NAV_WAYPOINT and item.params[1] > 0 else None
            wps.append(GeoWaypoint(lat, lon, _altitude_amsl(item, home, source), item.where, own, speed))
            if cmd in LOITER_COMMANDS and item is final:
                end_mode = "LOITER"
                notes.append(f"{item.where}: {_command_name(cmd)} is flown to its centre; the mission ends in LOITER")
            elif cmd in LOITER_COMMANDS:
                notes.append(f"{item.where}: {_command_name(cmd)} is flown through its centre, not loitered")
        elif cmd == NAV_TAKEOFF:
            takeoff = _altitude_amsl(item, home, source) if item.z > 0 else None
            notes.append(f"{item.where}: NAV_TAKEOFF is the autopilot's; the guidance is engaged above "
                         f"{item.z:g} m" if takeoff is not None else f"{item.where}: NAV_TAKEOFF without an "
                         "altitude: the take-off is the autopilot's")  # fmt: skip
        elif cmd == DO_CHANGE_SPEED:
            speed = _speed_change(item, speed, notes)
        elif cmd == NAV_RETURN_TO_LAUNCH and item is final:
            end_mode = "RTL"
            notes.append(f"{item.where}: NAV_RETURN_TO_LAUNCH: the mission ends in RTL")
        else:
            if cmd == DO_JUMP:
                notes.append(f"{item.where}: DO_JUMP ignored; the waypoints are flown once, in order")
            ignored[_command_name(cmd)] = ignored.get(_command_name(cmd), 0) + 1
    if ignored:
        counts = ", ".join(f"{n} x {name}" for name, n in sorted(ignored.items()))
        notes.append(f"{source}: {sum(ignored.values())} item(s) without a waypoint ignored ({counts})")
    if not wps:
        raise InputError(source, "the mission has no waypoints (NAV_WAYPOINT items with a position)")
    return _Resolved(tuple(wps), tuple(notes), end_mode, takeoff)


def _speed_change(item: MissionItem, speed: float | None, notes: list[str]) -> float | None:
    """The cruise airspeed after a DO_CHANGE_SPEED (param 1 speed type, param 2 speed in m/s)."""
    kind, value = item.params[0], item.params[1]
    if round(kind) != SPEED_TYPE_AIRSPEED:
        notes.append(f"{item.where}: DO_CHANGE_SPEED of speed type {kind:g} ignored: only airspeed (type 0) is flown")
        return speed
    if value == -2:  # back to the default
        notes.append(f"{item.where}: DO_CHANGE_SPEED back to the airframe's cruise speed")
        return None
    if value <= 0:  # -1: no change
        return speed
    notes.append(f"{item.where}: DO_CHANGE_SPEED to {value:g} m/s airspeed from the next waypoint on")
    return value


def geo_mission_from_items(
    items: Iterable[Any],
    *,
    home: GeoOrigin | None = None,
    first_is_home: bool = False,
    source: str = "vehicle mission",
    notes: tuple[str, ...] = (),
) -> GeoMission:
    """A :class:`GeoMission` from MISSION_ITEM_INT-like items (tuples, :class:`MissionItem`, or messages).

    ``first_is_home``: the first item is home and is not flown (ArduPilot's seq 0, .waypoints
    files); its altitude must be AMSL (frame 0 or 5), and 0, 0 means home is not known yet.
    Otherwise ``home`` (e.g. from HOME_POSITION, as PX4 keeps home out of the mission) is used.
    ``notes`` are the reader's own, put before those about the items.
    """
    checked = [_as_item(raw, i, source) for i, raw in enumerate(items)]
    if first_is_home:
        if not checked:
            raise InputError(source, "the mission is empty: not even a home item")
        home_item, checked = checked[0], checked[1:]
        home = _home_from_item(home_item)
    r = _resolve(tuple(checked), home, source)
    return GeoMission(source, r.waypoints, home, tuple(checked), tuple(notes) + r.notes, r.end_mode,
                      r.takeoff_alt_amsl_m)  # fmt: skip


def _home_from_item(item: MissionItem) -> GeoOrigin | None:
    if item.x == 0 and item.y == 0:
        return None  # ArduPilot before its first fix
    if item.frame not in FRAMES_AMSL:
        raise InputError(
            f"{item.where} frame", f"the home item's altitude must be AMSL (frame 0), got frame {item.frame}"
        )
    lat, lon = _position(item)
    z = float(item.z)
    if not math.isfinite(z):
        raise InputError(f"{item.where} alt", f"must be a finite number, got {item.z!r}")
    try:
        return GeoOrigin(lat, lon, z)
    except InputError as exc:
        raise InputError(f"{item.where} home", str(exc)) from None


def mission_from_items(
    items: Iterable[Any],
    origin: GeoOrigin | None,
    *,
    home: GeoOrigin | None = None,
    first_is_home: bool = False,
    acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M,
    source: str = "vehicle mission",
) -> Mission:
    """Local :class:`Mission` about ``origin`` (default: home) from MISSION_ITEM_INT-like items.

    Items are ``(seq, frame, command, x=lat_e7, y=lon_e7, z=alt_m)``; see :func:`geo_mission_from_items`
    for ``home`` and ``first_is_home`` (True for a mission downloaded from ArduPilot).
    """
    geo = geo_mission_from_items(items, home=home, first_is_home=first_is_home, source=source)
    return geo.to_mission(origin, acceptance_radius_m)


def mission_items(mission: Mission, origin: GeoOrigin, home: GeoOrigin | None = None) -> list[MissionItem]:
    """``mission`` (local NED about ``origin``) as the items a ground station uploads to ArduPilot, which
    :func:`geo_mission_from_items` (``first_is_home=True``) reads back as the same mission: home at seq 0
    (AMSL), NAV_TAKEOFF for its take-off altitude, DO_CHANGE_SPEED where the leg's airspeed changes,
    NAV_WAYPOINT (above home, param 2 the acceptance radius) for each waypoint (NAV_LOITER_UNLIM for the
    last one of a mission ending in LOITER), NAV_RETURN_TO_LAUNCH for one ending in RTL. Positions to degE7
    (about 1 cm), altitudes as float32 will carry them."""
    home = home or origin
    out = [MissionItem(0, 0, NAV_WAYPOINT, e7_from_deg(home.lat_deg), e7_from_deg(home.lon_deg), home.alt_m)]

    def add(frame: int, command: int, x: int, y: int, z: float, params: tuple[float, float, float, float]) -> None:
        out.append(MissionItem(len(out), frame, command, x, y, z, params=params))

    if mission.takeoff_down_m is not None:
        add(6, NAV_TAKEOFF, 0, 0, alt_rel_from_down(mission.takeoff_down_m, origin, home), (0.0, 0.0, 0.0, 0.0))
    speed: float | None = None
    last = len(mission) - 1
    for i, (n, e, d) in enumerate(mission.waypoints_ned):
        leg = mission.speed_mps(i)
        if leg != speed:
            add(2, DO_CHANGE_SPEED, 0, 0, 0.0, (float(SPEED_TYPE_AIRSPEED), -2.0 if leg is None else leg, -1.0, 0.0))
            speed = leg
        lat, lon, _ = ned_to_geodetic(n, e, d, origin)
        command = NAV_LOITER_UNLIM if i == last and mission.end_mode == "LOITER" else NAV_WAYPOINT
        radius = mission.radius_m(i) if command == NAV_WAYPOINT else 0.0
        add(6, command, e7_from_deg(lat), e7_from_deg(lon), alt_rel_from_down(d, origin, home), (0.0, radius, 0.0, 0.0))
    if mission.end_mode == "RTL":
        add(2, NAV_RETURN_TO_LAUNCH, 0, 0, 0.0, (0.0, 0.0, 0.0, 0.0))
    return out
