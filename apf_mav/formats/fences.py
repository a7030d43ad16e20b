"""Geofences: MAVLink fence items, a QGroundControl ``.plan`` geoFence and GeoJSON, to obstacles and back.

A fence is a list of :class:`Zone` on the globe. As obstacles (:func:`zone_obstacles`):

* an exclusion circle is a vertical ``cylinder`` (unbounded above, as ArduPilot's fence is: it has
  no altitude per zone), an exclusion polygon a vertical ``prism``, both standing from
  ``COLUMN_BASE_DOWN_M`` below the origin;
* an inclusion circle or polygon is a ``keep-in`` boundary, which repels from inside.

MAVLink (https://mavlink.io/en/services/geofence.html; ArduPilot's MissionItemProtocol_Fence.cpp and
AC_PolyFence_loader::validate_fence): items of mission type FENCE, global frames only, x/y in degE7;
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION (5001 / 5002) are a polygon's vertices in order,
each with the vertex count in param 1 (3..255); MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION
(5003 / 5004) a circle of radius param 1 (> 0); MAV_CMD_NAV_FENCE_RETURN_POINT (5000, at most one) is
noted, not flown. ArduPlane keeps only those fields and sends z and params 2-4 back as 0.

apf-mav's own extension, for obstacles a fence cannot hold (a scenario's spheres, domes and towers of
finite height): an exclusion item may carry ``param3`` = shape code (1 sphere, 2 hemisphere, 3 cylinder,
4 prism), ``param4`` = height (cylinder, prism) and ``z`` = the centre's (sphere) or base's altitude
above home, in frame GLOBAL_RELATIVE_ALT_INT. The bundled plant keeps them; a real autopilot drops
them, and what comes back is the standard column.

``.plan`` (QGroundControl's format): ``geoFence.circles[i] = {"circle": {"center": [lat, lon],
"radius": r}, "inclusion": bool}`` and ``geoFence.polygons[i] = {"polygon": [[lat, lon], ...],
"inclusion": bool}``. GeoJSON: Polygon features (one ring of ``[lon, lat]``, closed or not) and Point
features with ``"fence": "exclusion"`` or ``"inclusion"`` and ``radius_m``; a Polygon's
``properties.fence`` defaults to exclusion. Every mistake is one line naming the item and the field.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from ..core.field import Obstacle, polygon_obstacle
from ..core.geo import (
    GeoOrigin,
    alt_rel_from_down,
    deg_from_e7,
    down_from_alt_rel,
    e7_from_deg,
    geodetic_to_ned,
    ned_to_geodetic,
)
from ..errors import InputError
from .missions import FRAMES_AMSL, FRAMES_RELATIVE, FRAMES_TERRAIN, MissionItem, _as_item, _check_range
from .tables import check_latlon

FENCE_RETURN_POINT = 5000
POLYGON_INCLUSION = 5001
POLYGON_EXCLUSION = 5002
CIRCLE_INCLUSION = 5003
CIRCLE_EXCLUSION = 5004
FENCE_COMMANDS = {FENCE_RETURN_POINT: "FENCE_RETURN_POINT", POLYGON_INCLUSION: "POLYGON_VERTEX_INCLUSION",
                  POLYGON_EXCLUSION: "POLYGON_VERTEX_EXCLUSION", CIRCLE_INCLUSION: "CIRCLE_INCLUSION",
                  CIRCLE_EXCLUSION: "CIRCLE_EXCLUSION"}  # fmt: skip
GLOBAL_FRAMES = FRAMES_AMSL | FRAMES_RELATIVE | FRAMES_TERRAIN  # the frames ArduPilot takes for fence items
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAX_VERTICES = 255
COLUMN_BASE_DOWN_M = 1000.0  # a fence column stands from 1 km below the origin: it has no floor to fly under
SHAPE_CODES = {1: "sphere", 2: "hemisphere", 3: "cylinder", 4: "prism"}  # apf-mav's extension (param 3)
CODE_OF = {v: k for k, v in SHAPE_CODES.items()}


@dataclass(frozen=True)
class Solid:
    """apf-mav's extension of an exclusion zone: a finite shape (see the module docs)."""

    shape: str
    alt_rel_m: float  # the sphere's centre, or the base, above home
    height_m: float = 0.0


@dataclass(frozen=True)
class Zone:
    """One fence zone: a circle (``points`` its centre, ``radius_m``) or a polygon (``points`` its vertices),
    (lat, lon) in degrees; ``solid`` for apf-mav's finite shapes."""

    inclusion: bool
    points: tuple[tuple[float, float], ...]
    radius_m: float = 0.0
    name: str = ""
    solid: Solid | None = None
    where: str = ""  # where it was read, for messages ("f.plan: geoFence.polygons[0]", "vehicle fence item 4")

    @property
    def circle(self) -> bool:
        return self.radius_m > 0.0


def zones_said(n: int) -> str:
    """``n`` zones, in words: "1 zone", "3 zones"."""
    return f"{n} zone" if n == 1 else f"{n} zones"


@dataclass(frozen=True)
class Fence:
    """The zones, in order, and the return point (not flown), as read from ``source``."""

    source: str
    zones: tuple[Zone, ...]
    return_point: tuple[float, float] | None = None

    def obstacles(self, origin: GeoOrigin, home: GeoOrigin | None = None) -> tuple[Obstacle, ...]:
        return zone_obstacles(self.zones, origin, home, self.source)


def _check_latlon(lat: Any, lon: Any, where: str) -> tuple[float, float]:
    lat, lon = check_latlon(lat, lon, where)
    if lat == 0 and lon == 0:
        raise InputError(where, "at 0, 0: that is 'no position' to ArduPilot; give the point's position")
    return lat, lon


def _check_radius(r: Any, where: str) -> float:
    if isinstance(r, bool) or not isinstance(r, (int, float)) or not (math.isfinite(r) and r > 0):
        raise InputError(where, f"must be a positive number of metres, got {r!r}")
    return float(r)


# --- MAVLink fence items -------------------------------------------------------------------------------------


def _solid(item: MissionItem, where: str) -> Solid | None:
    code = round(item.params[2])
    if code == 0:
        return None
    shape = SHAPE_CODES.get(code)
    if shape is None:
        raise InputError(f"{where} param3", f"unknown apf-mav shape code {code} (1..4, or 0 for a standard zone)")
    height = item.params[3]
    z = float(item.z)
    if not math.isfinite(z):
        raise InputError(f"{where} z", f"must be a finite altitude, got {z!r}")
    if shape in ("cylinder", "prism") and not (math.isfinite(height) and height > 0):
        raise InputError(f"{where} param4", f"a {shape}'s height must be positive, got {height!r}")
    if item.frame not in FRAMES_RELATIVE:
        raise InputError(
            f"{where} frame", f"an apf-mav shape's altitude is above home (frame 3 or 6), got {item.frame}"
        )
    return Solid(shape, z, height if shape in ("cylinder", "prism") else 0.0)


def fence_from_items(items: Iterable[Any], source: str = "vehicle fence") -> Fence:
    """A :class:`Fence` from MISSION_ITEM_INT-like items of mission type FENCE (records, messages or
    :class:`MissionItem`), checked as ArduPilot's validate_fence checks them."""
    zones: list[Zone] = []
    ret: tuple[float, float] | None = None
    pending: list[tuple[float, float]] = []
    pending_cmd, pending_count, pending_solid = 0, 0, None
    seq = 0
    for seq, raw in enumerate(items):
        it = _as_item(raw, seq, source)
        where = f"{source} item {seq}"
        cmd = it.command
        name = FENCE_COMMANDS.get(cmd)
        if name is None:
            raise InputError(f"{where} command", f"{cmd} is not a fence command (5000..5004)")
        if it.frame not in GLOBAL_FRAMES:
            raise InputError(
                f"{where} frame", f"a fence item needs a global frame (0, 3, 5, 6, 10, 11), got {it.frame}"
            )
        p1 = it.params[0]
        lat, lon = _check_latlon(deg_from_e7(it.x), deg_from_e7(it.y), where)
        if pending and cmd != pending_cmd:
            raise InputError(f"{where} command", f"{name} inside a polygon of {pending_count} vertices "
                             f"({len(pending)} given)")  # fmt: skip
        if cmd in (POLYGON_INCLUSION, POLYGON_EXCLUSION):
            count = round(p1)
            if not 3 <= count <= MAX_VERTICES:
                raise InputError(f"{where} param1", f"a polygon's vertex count must be 3..{MAX_VERTICES}, got {p1:g}")
            if pending and count != pending_count:
                raise InputError(f"{where} param1", f"vertex count {count} inside a polygon of {pending_count}")
            solid = _solid(it, where) if cmd == POLYGON_EXCLUSION else None
            if not pending:
                pending_cmd, pending_count, pending_solid = cmd, count, solid
            pending.append((lat, lon))
            if len(pending) == pending_count:
                first = seq - pending_count + 1
                zones.append(Zone(cmd == POLYGON_INCLUSION, tuple(pending), 0.0, f"fence-{len(zones)}", pending_solid,
                                  f"{source} items {first}..{seq}"))  # fmt: skip
                pending = []
        elif cmd in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
            radius = _check_radius(p1, f"{where} param1")
            solid = _solid(it, where) if cmd == CIRCLE_EXCLUSION else None
            zones.append(Zone(cmd == CIRCLE_INCLUSION, ((lat, lon),), radius, f"fence-{len(zones)}", solid, where))
        else:
            if ret is not None:
                raise InputError(f"{where} command", "a second FENCE_RETURN_POINT: at most one is allowed")
            ret = (lat, lon)
    if pending:
        raise InputError(f"{source} item {seq}", f"the polygon ends after {len(pending)} of its {pending_count} "
                         "vertices")  # fmt: skip
    return Fence(source, tuple(zones), ret)


def fence_items(fence: Fence) -> list[MissionItem]:
    """The fence as MISSION_ITEM_INT-like items (seq from 0), as a ground station uploads it."""
    out: list[MissionItem] = []

    def add(cmd: int, point: tuple[float, float], p1: float, solid: Solid | None) -> None:
        x, y = e7_from_deg(point[0]), e7_from_deg(point[1])
        if solid is None:
            out.append(MissionItem(len(out), FRAME_GLOBAL_INT, cmd, x, y, 0.0, params=(p1, 0.0, 0.0, 0.0)))
        else:
            out.append(MissionItem(len(out), FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, x, y, solid.alt_rel_m,
                                   params=(p1, 0.0, float(CODE_OF[solid.shape]), solid.height_m)))  # fmt: skip

    for z in fence.zones:
        if z.circle:
            add(CIRCLE_INCLUSION if z.inclusion else CIRCLE_EXCLUSION, z.points[0], z.radius_m, z.solid)
        else:
            for p in z.points:
                add(POLYGON_INCLUSION if z.inclusion else POLYGON_EXCLUSION, p, float(len(z.points)), z.solid)
    if fence.return_point is not None:
        add(FENCE_RETURN_POINT, fence.return_point, 0.0, None)
    return out


# --- zones <-> obstacles --------------------------------------------------------------------------------------


def zone_obstacles(
    zones: Sequence[Zone], origin: GeoOrigin, home: GeoOrigin | None = None, source: str = "fence"
) -> tuple[Obstacle, ...]:
    """The zones as obstacles in local NED about ``origin`` (see the module docs); relative altitudes
    above ``home`` (default: the origin)."""
    return tuple(zone_obstacle(z, origin, home, z.where or f"{source} zone {k}") for k, z in enumerate(zones))


def zone_obstacle(z: Zone, origin: GeoOrigin, home: GeoOrigin | None, where: str) -> Obstacle:
    """One zone as an obstacle (see :func:`zone_obstacles`); a mistake is one line naming ``where``."""
    home = home or origin
    pts = []
    for lat, lon in z.points:
        ned = geodetic_to_ned(lat, lon, origin.alt_m, origin)
        _check_range(ned, where, origin)
        pts.append((ned[0], ned[1]))
    name = z.name or where
    verts = tuple(pts)
    if z.inclusion:
        if z.circle:
            return Obstacle("keep-in", pts[0][0], pts[0][1], 0.0, z.radius_m, name=name)
        return polygon_obstacle("keep-in", verts, name=name, where=where)
    s = z.solid
    if s is None:
        if z.circle:
            return Obstacle("cylinder", pts[0][0], pts[0][1], COLUMN_BASE_DOWN_M, z.radius_m, math.inf, name)
        return polygon_obstacle("prism", verts, COLUMN_BASE_DOWN_M, math.inf, name, where)
    down = down_from_alt_rel(s.alt_rel_m, origin, home)
    if s.shape == "prism":
        if z.circle:
            raise InputError(where, "a circle cannot be a prism")
        return polygon_obstacle("prism", verts, down, s.height_m, name, where)
    if not z.circle:
        raise InputError(where, f"a polygon cannot be a {s.shape}")
    return Obstacle(s.shape, pts[0][0], pts[0][1], down, z.radius_m, s.height_m, name)


def obstacle_zones(obstacles: Sequence[Obstacle], origin: GeoOrigin, home: GeoOrigin | None = None) -> tuple[Zone, ...]:
    """Obstacles in local NED as fence zones (the inverse of :func:`zone_obstacles`, to degE7 and float32):
    unbounded columns and prisms as standard zones, the rest with apf-mav's extension."""
    home = home or origin
    out = []
    for ob in obstacles:

        def geo(n: float, e: float) -> tuple[float, float]:
            lat, lon, _ = ned_to_geodetic(n, e, 0.0, origin)
            return lat, lon

        pts = tuple(geo(*v) for v in ob.vertices) if ob.vertices else (geo(ob.north_m, ob.east_m),)
        radius = 0.0 if ob.vertices else ob.radius_m
        if ob.shape == "keep-in":
            out.append(Zone(True, pts, radius, ob.name))
        elif ob.shape in ("cylinder", "prism") and math.isinf(ob.height_m):
            out.append(Zone(False, pts, radius, ob.name))
        else:
            alt_rel = alt_rel_from_down(ob.down_m, origin, home)
            out.append(Zone(False, pts, radius, ob.name, Solid(ob.shape, alt_rel, ob.height_m)))
    return tuple(out)


# --- .plan geoFence and GeoJSON -------------------------------------------------------------------------------


def _inclusion(raw: dict[str, Any], where: str) -> bool:
    v = raw.get("inclusion", False)
    if not isinstance(v, bool):
        raise InputError(f"{where}.inclusion", f"must be true or false, got {v!r}")
    return v


def fence_from_plan(data: Any, src: str) -> Fence:
    """The ``geoFence`` of a QGroundControl ``.plan`` (already parsed JSON); no geoFence: no zones."""
    gf = data.get("geoFence") if isinstance(data, dict) else None
    if gf is None:
        return Fence(src, ())
    if not isinstance(gf, dict):
        raise InputError(f"{src}: geoFence", f"must be an object, got {gf!r}")
    zones: list[Zone] = []
    polygons, circles = gf.get("polygons") or [], gf.get("circles") or []
    for key, raw_list in (("polygons", polygons), ("circles", circles)):
        if not isinstance(raw_list, list):
            raise InputError(f"{src}: geoFence.{key}", f"must be a list, got {raw_list!r}")
    for i, raw in enumerate(polygons):
        where = f"{src}: geoFence.polygons[{i}]"
        if not isinstance(raw, dict) or not isinstance(raw.get("polygon"), list):
            raise InputError(f"{where}.polygon", "must be a list of [lat, lon]")
        pts = []
        for k, p in enumerate(raw["polygon"]):
            if not (isinstance(p, list) and len(p) == 2):
                raise InputError(f"{where}.polygon[{k}]", f"must be [lat, lon], got {p!r}")
            pts.append(_check_latlon(p[0], p[1], f"{where}.polygon[{k}]"))
        if not 3 <= len(pts) <= MAX_VERTICES:
            raise InputError(f"{where}.polygon", f"needs 3..{MAX_VERTICES} vertices, got {len(pts)}")
        zones.append(Zone(_inclusion(raw, where), tuple(pts), 0.0, f"plan-polygon-{i}", where=where))
    for i, raw in enumerate(circles):
        where = f"{src}: geoFence.circles[{i}]"
        c = raw.get("circle") if isinstance(raw, dict) else None
        if not isinstance(c, dict):
            raise InputError(f"{where}.circle", f"must be an object with center and radius, got {c!r}")
        center = c.get("center")
        if not (isinstance(center, list) and len(center) == 2):
            raise InputError(f"{where}.circle.center", f"must be [lat, lon], got {center!r}")
        pt = _check_latlon(center[0], center[1], f"{where}.circle.center")
        radius = _check_radius(c.get("radius"), f"{where}.circle.radius")
        zones.append(Zone(_inclusion(raw, where), (pt,), radius, f"plan-circle-{i}", where=where))
    return Fence(src, tuple(zones))


def geojson_zone(geom: dict[str, Any], props: dict[str, Any], where: str, name: str, home: GeoOrigin) -> Zone:
    """A fence zone from a GeoJSON Polygon (an exclusion one with ``height_m`` and one of ``base_alt_rel_m`` /
    ``base_alt_amsl_m`` is a finite prism: a building), or a Point with ``fence`` and ``radius_m`` properties."""
    kind = props.get("fence", "exclusion")
    if kind not in ("exclusion", "inclusion"):
        raise InputError(f"{where}.properties.fence", f"must be 'exclusion' or 'inclusion', got {kind!r}")
    solid = None
    if "height_m" in props:
        if kind == "inclusion" or geom.get("type") != "Polygon":
            raise InputError(f"{where}.properties.height_m", "only an exclusion polygon has a height (a prism)")
        height = props["height_m"]
        if isinstance(height, bool) or not isinstance(height, (int, float)) or not (math.isfinite(height) and
                                                                                     height > 0):  # fmt: skip
            raise InputError(f"{where}.properties.height_m", f"must be a positive number of metres, got {height!r}")
        given = [k for k in ("base_alt_rel_m", "base_alt_amsl_m") if k in props]
        if len(given) != 1:
            raise InputError(f"{where}.properties", "a prism needs exactly one of base_alt_rel_m (above home) or "
                             "base_alt_amsl_m")  # fmt: skip
        base = props[given[0]]
        if isinstance(base, bool) or not isinstance(base, (int, float)) or not math.isfinite(base):
            raise InputError(f"{where}.properties.{given[0]}", f"must be a number of metres, got {base!r}")
        rel = float(base) - (home.alt_m if given[0] == "base_alt_amsl_m" else 0.0)
        solid = Solid("prism", rel, float(height))
    coords = geom.get("coordinates")
    if geom.get("type") == "Point":
        if not (isinstance(coords, list) and len(coords) == 2):
            raise InputError(f"{where}.geometry.coordinates", f"must be [lon, lat], got {coords!r}")
        pt = _check_latlon(coords[1], coords[0], f"{where}.geometry")
        radius = _check_radius(props.get("radius_m"), f"{where}.properties.radius_m")
        return Zone(kind == "inclusion", (pt,), radius, name)
    if not (isinstance(coords, list) and coords and isinstance(coords[0], list)):
        raise InputError(f"{where}.geometry.coordinates", "must be a list of rings of [lon, lat]")
    if len(coords) > 1:
        raise InputError(
            f"{where}.geometry.coordinates", f"a polygon with holes ({len(coords) - 1}) is not a fence zone"
        )
    ring = coords[0]
    pts = []
    for k, p in enumerate(ring):
        if not (isinstance(p, list) and len(p) == 2):
            raise InputError(f"{where}.geometry.coordinates[0][{k}]", f"must be [lon, lat], got {p!r}")
        pts.append(_check_latlon(p[1], p[0], f"{where}.geometry.coordinates[0][{k}]"))
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts.pop()  # GeoJSON closes its rings; a fence does not repeat the first vertex
    if not 3 <= len(pts) <= MAX_VERTICES:
        raise InputError(f"{where}.geometry.coordinates", f"needs 3..{MAX_VERTICES} vertices, got {len(pts)}")
    return Zone(kind == "inclusion", tuple(pts), 0.0, name, solid)
