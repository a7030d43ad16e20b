"""Missions and obstacles from the files people already have, turned into local NED.

Missions
--------
:func:`read_mission` reads one of

* a QGroundControl ``.plan`` (JSON, ``fileType "Plan"``): ``mission.items[]`` of type
  ``SimpleItem`` (``command``, ``frame``, ``params[7]`` with lat = params[4], lon = params[5],
  alt = params[6]); home is ``mission.plannedHomePosition`` [lat, lon, alt AMSL]. A
  ``ComplexItem`` (survey, corridor scan, structure scan) is refused: QGroundControl makes its
  waypoints only when it uploads the plan, so fly it from the vehicle (``--mission vehicle``).
  ``geoFence`` and ``rallyPoints`` are not used; a note says so.
* a ``QGC WPL 110`` ``.waypoints`` text file: one item a line,
  ``seq current frame command p1 p2 p3 p4 lat lon alt autocontinue`` (tabs or spaces).
  Line 2 (seq 0) is home by ArduPilot convention, never flown.
* a TOML file with a ``[mission]`` table like the scenario's (``waypoints = [[north_m, east_m,
  alt_m], ...]``, ``acceptance_radius_m``), in local metres; other tables are ignored, so a
  scenario file works.

The first two give a :class:`GeoMission` (geodetic), the last a :class:`LocalMission`; both have
``to_mission(origin)``. Files are turned into :class:`MissionItem`, MAVLink's MISSION_ITEM_INT
(lat/lon in integer degE7, as the vehicle stores them), and every source, including a mission
downloaded from the vehicle (:func:`mission_from_items`), goes through the same code from items
to local waypoints.

Which items become waypoints:

* NAV_WAYPOINT (16) and NAV_SPLINE_WAYPOINT (82, flown as a plain waypoint);
* the centre of NAV_LOITER_UNLIM / TURNS / TIME / TO_ALT (17, 18, 19, 31), flown THROUGH,
  not loitered (a note says so);
* NAV_TAKEOFF (22) only when it has a position (lat/lon not 0, 0);
* everything else (other NAV commands such as LAND or RTL, CONDITION_*, DO_*) is ignored and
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
from pathlib import Path
from typing import Any, NamedTuple

from ..core.geo import GeoOrigin, deg_from_e7, e7_from_deg, geodetic_to_ned
from ..core.mission import Mission
from ..errors import InputError
from .files import load_json, load_toml, read_text
from .tables import check_keys, finite, number, waypoints_from_table

# MAV_FRAME
FRAMES_AMSL = frozenset({0, 5})  # GLOBAL, GLOBAL_INT
FRAMES_RELATIVE = frozenset({3, 6})  # GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT
FRAMES_TERRAIN = frozenset({10, 11})  # GLOBAL_TERRAIN_ALT, GLOBAL_TERRAIN_ALT_INT

# MAV_CMD
NAV_WAYPOINT = 16
NAV_TAKEOFF = 22
NAV_SPLINE_WAYPOINT = 82
DO_JUMP = 177
WAYPOINT_COMMANDS = frozenset({NAV_WAYPOINT, NAV_SPLINE_WAYPOINT})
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
    """

    seq: int
    frame: int
    command: int
    x: int
    y: int
    z: float
    where: str = ""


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
            item = MissionItem(raw.seq, raw.frame, raw.command, raw.x, raw.y, raw.z)
        except AttributeError:
            raise InputError(f"{source} item {i}", f"is not a mission item: {raw!r}") from None
    where = item.where or f"{source} seq {item.seq}"
    for key in ("seq", "frame", "command", "x", "y"):
        v = getattr(item, key)
        if not isinstance(v, int) or isinstance(v, bool):
            unit = " (degE7, as in MISSION_ITEM_INT)" if key in ("x", "y") else ""
            raise InputError(f"{where} {key}", f"must be an integer{unit}, got {v!r}")
    if not isinstance(item.z, (int, float)) or isinstance(item.z, bool):
        raise InputError(f"{where} alt", f"must be a number, got {item.z!r}")
    return item._replace(where=where)


@dataclass(frozen=True, slots=True)
class GeoWaypoint:
    """A waypoint on the globe: WGS-84 degrees, altitude AMSL, and where it came from."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    where: str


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

    def to_mission(self, origin: GeoOrigin | None = None, acceptance_radius_m: float | None = None) -> Mission:
        """Local waypoints about ``origin`` (default: home)."""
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
        return Mission(tuple(wps), radius)


@dataclass(frozen=True, slots=True)
class LocalMission:
    """A mission already in local metres about the origin (scenario-style TOML)."""

    source: str
    waypoints_ned: tuple[tuple[float, float, float], ...]
    acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M
    notes: tuple[str, ...] = ()

    def to_mission(self, origin: GeoOrigin | None = None, acceptance_radius_m: float | None = None) -> Mission:
        """The waypoints as they are (they are relative to whatever origin the frame has)."""
        radius = self.acceptance_radius_m if acceptance_radius_m is None else acceptance_radius_m
        return Mission(self.waypoints_ned, radius)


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


def _resolve(
    items: tuple[MissionItem, ...], home: GeoOrigin | None, source: str
) -> tuple[tuple[GeoWaypoint, ...], tuple[str, ...]]:
    """The one path from mission items to waypoints on the globe, with notes on what was left out."""
    wps: list[GeoWaypoint] = []
    ignored: dict[str, int] = {}
    notes: list[str] = []
    for i, item in enumerate(items):
        if i and item.seq != items[i - 1].seq + 1:
            raise InputError(f"{item.where} seq", f"out of order: {item.seq} after {items[i - 1].seq}")
        cmd = item.command
        if cmd in WAYPOINT_COMMANDS or cmd in LOITER_COMMANDS or (cmd == NAV_TAKEOFF and (item.x, item.y) != (0, 0)):
            lat, lon = _position(item)
            wps.append(GeoWaypoint(lat, lon, _altitude_amsl(item, home, source), item.where))
            if cmd in LOITER_COMMANDS:
                notes.append(f"{item.where}: {_command_name(cmd)} is flown through its centre, not loitered")
            continue
        if cmd == NAV_TAKEOFF:
            notes.append(f"{item.where}: NAV_TAKEOFF has no position; the take-off itself is the autopilot's")
            continue
        if cmd == DO_JUMP:
            notes.append(f"{item.where}: DO_JUMP ignored; the waypoints are flown once, in order")
        ignored[_command_name(cmd)] = ignored.get(_command_name(cmd), 0) + 1
    if ignored:
        counts = ", ".join(f"{n} x {name}" for name, n in sorted(ignored.items()))
        notes.append(f"{source}: {sum(ignored.values())} item(s) without a waypoint ignored ({counts})")
    if not wps:
        raise InputError(source, "the mission has no waypoints (NAV_WAYPOINT items with a position)")
    return tuple(wps), tuple(notes)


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
    waypoints, more_notes = _resolve(tuple(checked), home, source)
    return GeoMission(source, waypoints, home, tuple(checked), tuple(notes) + more_notes)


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


# ---------------------------------------------------------------------------------------- files


def _int_field(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not float(value).is_integer():
        raise InputError(where, f"must be an integer, got {value!r}")
    return int(value)


def read_plan(path: str | Path) -> GeoMission:
    """A QGroundControl ``.plan`` file (see the module docstring)."""
    path = Path(path)
    src = str(path)
    data = load_json(path)
    if not isinstance(data, dict):
        raise InputError(src, f"must be a JSON object (a QGroundControl plan), got {type(data).__name__}")
    if data.get("fileType") != "Plan":
        got = data.get("fileType")
        raise InputError(f"{src}: fileType", f"must be 'Plan' (a QGroundControl .plan file), got {got!r}")
    mission = data.get("mission")
    if not isinstance(mission, dict):
        raise InputError(f"{src}: mission", f"must be an object, got {mission!r}")
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        raise InputError(f"{src}: mission.items", f"must be a list, got {raw_items!r}")
    home = None
    if "plannedHomePosition" in mission:
        hp = mission["plannedHomePosition"]
        if not (isinstance(hp, list) and len(hp) == 3 and all(finite(v) for v in hp)):
            raise InputError(f"{src}: mission.plannedHomePosition", f"must be [lat, lon, alt AMSL], got {hp!r}")
        if (hp[0], hp[1]) != (0, 0):
            try:
                home = GeoOrigin(float(hp[0]), float(hp[1]), float(hp[2]))
            except InputError as exc:
                raise InputError(f"{src}: mission.plannedHomePosition", str(exc)) from None
    items = []
    for i, raw in enumerate(raw_items):
        where = f"{src}: mission.items[{i}]"
        if not isinstance(raw, dict):
            raise InputError(where, f"must be an object, got {raw!r}")
        kind = raw.get("type")
        if kind == "ComplexItem":
            raise InputError(
                f"{where}.type",
                f"ComplexItem ({raw.get('complexItemType', '?')}) is not supported: QGroundControl makes its "
                "waypoints on upload; upload the plan and use --mission vehicle, or save it as .waypoints",
            )
        if kind != "SimpleItem":
            raise InputError(f"{where}.type", f"must be 'SimpleItem', got {kind!r}")
        for key in ("command", "frame", "params"):
            if key not in raw:
                raise InputError(where, f"missing field {key!r}")
        command = _int_field(raw["command"], f"{where}.command")
        frame = _int_field(raw["frame"], f"{where}.frame")
        params = raw["params"]
        if not isinstance(params, list) or len(params) != 7:
            raise InputError(f"{where}.params", f"must be a list of 7 values, got {params!r}")
        lat, lon, alt = params[4], params[5], params[6]
        # QGroundControl writes NaN (unused) params as null; a position command needs real numbers.
        if finite(lat) and finite(lon):
            x, y = e7_from_deg(lat), e7_from_deg(lon)
        elif command in WAYPOINT_COMMANDS or command in LOITER_COMMANDS:
            bad = 4 if not finite(lat) else 5
            raise InputError(f"{where}.params[{bad}]", f"({'lat' if bad == 4 else 'lon'}) must be a finite number, "
                             f"got {params[bad]!r}")
        else:
            x, y = 0, 0
        if alt is None or isinstance(alt, bool) or not isinstance(alt, (int, float)):
            if command in WAYPOINT_COMMANDS or command in LOITER_COMMANDS:
                raise InputError(f"{where}.params[6]", f"(alt) must be a number, got {alt!r}")
            alt = 0.0
        items.append(MissionItem(i + 1, frame, command, x, y, float(alt), where))
    if not items:
        raise InputError(f"{src}: mission.items", "the mission is empty")
    notes = []
    fence = data.get("geoFence")
    if isinstance(fence, dict) and (fence.get("polygons") or fence.get("circles")):
        notes.append(
            f"{src}: geoFence ({len(fence.get('polygons') or [])} polygon(s), {len(fence.get('circles') or [])} "
            "circle(s)) is not used by the guidance"
        )
    rally = data.get("rallyPoints")
    if isinstance(rally, dict) and rally.get("points"):
        notes.append(f"{src}: {len(rally['points'])} rally point(s) not used by the guidance")
    return geo_mission_from_items(items, home=home, source=src, notes=tuple(notes))


WPL_COLUMNS = ("seq", "current", "frame", "command", "p1", "p2", "p3", "p4", "lat", "lon", "alt", "autocontinue")


def read_waypoints(path: str | Path) -> GeoMission:
    """A ``QGC WPL 110`` text file; its first item (seq 0) is home."""
    path = Path(path)
    src = str(path)
    lines = read_text(path).splitlines()
    if not lines or lines[0].strip() != "QGC WPL 110":
        first = lines[0].strip() if lines else ""
        raise InputError(f"{src}:1", f"expected the header 'QGC WPL 110', got {first[:40]!r}")
    items = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cols = line.split()
        where = f"{src}:{lineno}"
        if len(cols) != len(WPL_COLUMNS):
            raise InputError(where, f"expected {len(WPL_COLUMNS)} columns ({' '.join(WPL_COLUMNS)}), got {len(cols)}")
        values: dict[str, float] = {}
        for name, text in zip(WPL_COLUMNS, cols, strict=True):
            try:
                values[name] = float(text)
            except ValueError:
                raise InputError(f"{where} {name}", f"must be a number, got {text!r}") from None
        ints = {}
        for name in ("seq", "frame", "command"):
            if not values[name].is_integer():
                raise InputError(f"{where} {name}", f"must be an integer, got {values[name]!r}")
            ints[name] = int(values[name])
        lat, lon = values["lat"], values["lon"]
        for name, v in (("lat", lat), ("lon", lon)):
            if not math.isfinite(v):
                raise InputError(f"{where} {name}", f"must be a finite number, got {v!r}")
        items.append(MissionItem(ints["seq"], ints["frame"], ints["command"], e7_from_deg(lat), e7_from_deg(lon),
                                 values["alt"], where))
    if not items:
        raise InputError(src, "the mission is empty: no items after the header")
    if items[0].seq != 0:
        raise InputError(f"{items[0].where} seq", f"the first item must be home, seq 0, got {items[0].seq}")
    return geo_mission_from_items(items, first_is_home=True, source=src)


def read_mission_toml(path: str | Path) -> LocalMission:
    """The ``[mission]`` table of a TOML file (a scenario or a mission-only file), local metres."""
    path = Path(path)
    data = load_toml(path)
    try:
        table = data.get("mission")
        if not isinstance(table, dict):
            raise InputError("mission", "missing [mission] table (waypoints = [[north_m, east_m, alt_m], ...])")
        check_keys(table, {"waypoints", "acceptance_radius_m"}, "mission")
        wps = waypoints_from_table(table)
        radius = number(table, "acceptance_radius_m", "mission", DEFAULT_ACCEPTANCE_RADIUS_M)
        if radius <= 0:
            raise InputError("mission.acceptance_radius_m", f"must be positive, got {radius!r}")
    except InputError as exc:
        raise InputError(str(path), str(exc)) from None
    return LocalMission(str(path), wps, radius)


def read_mission(path: str | Path) -> GeoMission | LocalMission:
    """A mission file by its suffix (.plan, .waypoints/.txt, .toml), else by its first bytes."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".plan":
        return read_plan(path)
    if suffix in (".waypoints", ".txt", ".mission"):
        return read_waypoints(path)
    if suffix == ".toml":
        return read_mission_toml(path)
    head = read_text(path).lstrip()[:16]
    if head.startswith("{"):
        return read_plan(path)
    if head.startswith("QGC WPL"):
        return read_waypoints(path)
    raise InputError(str(path), "unknown mission file type: expected .plan, .waypoints (QGC WPL 110) or .toml")


def load_mission(
    path: str | Path, origin: GeoOrigin | None = None, acceptance_radius_m: float | None = None
) -> Mission:
    """:func:`read_mission` then ``to_mission(origin)``: the local mission in one call."""
    return read_mission(path).to_mission(origin, acceptance_radius_m)
