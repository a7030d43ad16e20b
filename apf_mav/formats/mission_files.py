"""Mission files: QGroundControl ``.plan``, ``QGC WPL 110`` ``.waypoints``, and TOML in local metres.

:func:`read_mission` reads one of

* a QGroundControl ``.plan`` (JSON, ``fileType "Plan"``): ``mission.items[]`` of type
  ``SimpleItem`` (``command``, ``frame``, ``params[7]``: params 1-4, lat = params[4], lon = params[5],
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

The first two give a :class:`~apf_mav.formats.missions.GeoMission` (geodetic, through the items:
:mod:`apf_mav.formats.missions`), the last a :class:`~apf_mav.formats.missions.LocalMission`; both
have ``to_mission(origin)``. Every mistake is one :class:`InputError` line naming the file, the item
or line, and the field.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ..core.geo import GeoOrigin, e7_from_deg
from ..core.mission import Mission
from ..errors import InputError
from .files import load_json, load_toml, read_text
from .missions import (
    DEFAULT_ACCEPTANCE_RADIUS_M,
    LOITER_COMMANDS,
    WAYPOINT_COMMANDS,
    GeoMission,
    LocalMission,
    MissionItem,
    geo_mission_from_items,
)
from .tables import finite, mission_from_table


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
        head = tuple(float(v) if finite(v) else 0.0 for v in params[:4])  # QGroundControl writes unused ones as null
        items.append(MissionItem(i + 1, frame, command, x, y, float(alt), where, head))  # type: ignore[arg-type]
    if not items:
        raise InputError(f"{src}: mission.items", "the mission is empty")
    notes = []
    fence = data.get("geoFence")
    if isinstance(fence, dict) and (fence.get("polygons") or fence.get("circles")):
        notes.append(
            f"{src}: geoFence ({len(fence.get('polygons') or [])} polygon(s), {len(fence.get('circles') or [])} "
            "circle(s)): flown as obstacles unless --obstacles names others"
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
        params = (values["p1"], values["p2"], values["p3"], values["p4"])
        items.append(MissionItem(ints["seq"], ints["frame"], ints["command"], e7_from_deg(lat), e7_from_deg(lon),
                                 values["alt"], where, params))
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
        m = mission_from_table(table, default_radius_m=DEFAULT_ACCEPTANCE_RADIUS_M)
    except InputError as exc:
        raise InputError(str(path), str(exc)) from None
    return LocalMission(str(path), m.waypoints_ned, m.acceptance_radius_m, speeds_mps=m.speeds_mps)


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
