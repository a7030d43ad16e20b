"""Obstacle files: TOML and GeoJSON in, obstacles in local NED out.

:func:`read_obstacles` reads (or :func:`load_obstacle_file` reads now and :meth:`ObstacleFile.place` places
later, once the origin is known)

* TOML ``[[obstacles]]`` tables (other top-level tables are ignored, so a scenario works),
  each either LOCAL like the scenario's (``north_m``, ``east_m``, ``alt_m`` for a sphere's
  centre or ``base_alt_m`` for a hemisphere's or cylinder's base, above the origin) or
  GEODETIC: ``lat_deg``, ``lon_deg`` and exactly one of ``alt_amsl_m`` / ``alt_rel_m``
  (sphere centre, AMSL / above home) or ``base_alt_amsl_m`` / ``base_alt_rel_m`` (hemisphere
  or cylinder base; required, because the ground under an obstacle is rarely at home's
  height). Both take ``shape``, ``radius_m``, ``height_m`` (cylinder) and ``name``.
* GeoJSON (``.geojson`` / ``.json``): a FeatureCollection of Point features, coordinates
  ``[lon, lat]`` (GeoJSON's order) and the same geodetic keys as ``properties``; other
  properties (styling) are ignored. A third coordinate is refused: RFC 7946 makes it a
  height above the ellipsoid, not AMSL (they differ by tens of metres).

Relative obstacle altitudes are above ``home``, which defaults to the origin.
Every mistake is one :class:`InputError` line naming the file, the item or line, and the field.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.field import SHAPES, Obstacle, polygon_obstacle
from ..core.frames import down_from_alt
from ..core.geo import GeoOrigin, geodetic_to_ned
from ..errors import InputError
from .fences import fence_from_plan, geojson_zone, zone_obstacle
from .files import load_json, load_toml
from .missions import _check_range
from .tables import check_keys, check_latlon, finite, number


def _vertices(item: dict[str, Any], where: str) -> tuple[tuple[float, float], ...]:
    raw = item.get("vertices")
    if not isinstance(raw, list):
        raise InputError(f"{where}.vertices", f"must be a list of [north_m, east_m], got {raw!r}")
    out = []
    for k, v in enumerate(raw):
        if not (isinstance(v, list) and len(v) == 2 and all(finite(x) for x in v)):
            raise InputError(f"{where}.vertices[{k}]", f"must be [north_m, east_m], got {v!r}")
        out.append((float(v[0]), float(v[1])))
    return tuple(out)


def _height(item: dict[str, Any], where: str) -> float:
    """``height_m``: positive metres, or ``inf`` (TOML's, for a column unbounded above, as a fence's)."""
    v = item.get("height_m")
    h = math.inf if v == math.inf and not isinstance(v, bool) else number(item, "height_m", where)
    if h <= 0:
        raise InputError(f"{where}.height_m", f"must be positive, got {h!r}")
    return h


def _wall_from_table(item: dict[str, Any], shape: str, where: str, name: str) -> Obstacle:
    """A local ``prism`` (vertices, base_alt_m, height_m; no height: unbounded) or ``keep-in`` (vertices, or
    north_m, east_m and radius_m)."""
    if shape == "keep-in" and "vertices" not in item:
        for key in ("base_alt_m", "height_m"):
            if key in item:
                raise InputError(f"{where}.{key}", "a keep-in boundary is unbounded vertically")
        radius = number(item, "radius_m", where)
        if radius <= 0:
            raise InputError(f"{where}.radius_m", f"must be positive, got {radius!r}")
        return Obstacle(
            "keep-in", number(item, "north_m", where), number(item, "east_m", where), 0.0, radius, name=name
        )
    for key in ("north_m", "east_m", "radius_m", "alt_m") + (("base_alt_m", "height_m") if shape == "keep-in" else ()):
        if key in item:
            raise InputError(f"{where}.{key}", f"does not apply to a {shape} of vertices")
    verts = _vertices(item, where)
    height = _height(item, where) if "height_m" in item else math.inf
    down = down_from_alt(number(item, "base_alt_m", where, 0.0))
    try:
        return polygon_obstacle(shape, verts, down, height, name)  # type: ignore[arg-type]
    except InputError as exc:
        raise InputError(f"{where}.vertices", str(exc).split(": ", 1)[1]) from None


def obstacle_from_table(item: Any, i: int) -> Obstacle:
    where = f"obstacles[{i}]"
    if not isinstance(item, dict):
        raise InputError(where, f"must be a table, got {item!r}")
    check_keys(item, {"shape", "name", "north_m", "east_m", "alt_m", "base_alt_m", "radius_m", "height_m",
                      "vertices"}, where)  # fmt: skip
    shape = item.get("shape")
    if shape not in SHAPES:
        raise InputError(f"{where}.shape", f"must be one of {', '.join(SHAPES)}, got {shape!r}")
    alt_key = "alt_m" if shape == "sphere" else "base_alt_m"
    name = item.get("name", f"{shape}-{i}")
    if not isinstance(name, str):
        raise InputError(f"{where}.name", f"must be a string, got {name!r}")
    if shape in ("prism", "keep-in"):
        return _wall_from_table(item, shape, where, name)
    if "vertices" in item:
        raise InputError(f"{where}.vertices", f"a {shape} has no vertices")
    radius = number(item, "radius_m", where)
    if radius <= 0:
        raise InputError(f"{where}.radius_m", f"must be positive, got {radius!r}")
    height = _height(item, where) if shape == "cylinder" else 0.0
    return Obstacle(
        shape=shape,
        north_m=number(item, "north_m", where),
        east_m=number(item, "east_m", where),
        down_m=down_from_alt(number(item, alt_key, where, 0.0 if shape != "sphere" else None)),
        radius_m=radius,
        height_m=height,
        name=name,
    )


_GEO_KEYS = {
    "shape",
    "name",
    "lat_deg",
    "lon_deg",
    "alt_amsl_m",
    "alt_rel_m",
    "base_alt_amsl_m",
    "base_alt_rel_m",
    "radius_m",
    "height_m",
}


def _geo_obstacle(
    props: Mapping[str, Any], lat: Any, lon: Any, i: int, where: str, origin: GeoOrigin | None, home: GeoOrigin | None
) -> Obstacle:
    """A geodetic obstacle turned into a scenario-style local table, then built by the scenario's own parser."""
    shape = props.get("shape")
    if shape not in ("sphere", "hemisphere", "cylinder"):
        raise InputError(f"{where}.shape", f"must be sphere, hemisphere or cylinder, got {shape!r}")
    if origin is None:
        raise InputError(where, "a geodetic obstacle (lat_deg/lon_deg) needs an origin for the local frame")
    check_latlon(lat, lon, where, ("lat_deg", "lon_deg"))
    prefix = "alt" if shape == "sphere" else "base_alt"
    given = [k for k in (f"{prefix}_amsl_m", f"{prefix}_rel_m") if k in props]
    all_alt = ("alt_amsl_m", "alt_rel_m", "base_alt_amsl_m", "base_alt_rel_m")
    wrong = [k for k in all_alt if k in props and k not in given]
    if wrong:
        raise InputError(f"{where}.{wrong[0]}", f"does not apply to a {shape}; use {prefix}_amsl_m or {prefix}_rel_m")
    if len(given) != 1:
        raise InputError(where, f"give exactly one of {prefix}_amsl_m (AMSL) or {prefix}_rel_m (above home)")
    alt = number(dict(props), given[0], where)
    alt_amsl = alt + (home or origin).alt_m if given[0].endswith("_rel_m") else alt
    n, e, d = geodetic_to_ned(float(lat), float(lon), alt_amsl, origin)
    _check_range((n, e, d), where, origin)
    table: dict[str, Any] = {"shape": shape, "north_m": n, "east_m": e, f"{prefix}_m": -d}
    for key in ("name", "radius_m", "height_m"):
        if key in props:
            table[key] = props[key]
    try:
        return obstacle_from_table(table, i)
    except InputError as exc:  # the scenario parser names "obstacles[i]"; name this file's item instead
        text = str(exc)
        if text.startswith(f"obstacles[{i}]"):
            text = where + text[len(f"obstacles[{i}]") :]
        raise InputError(text.split(": ", 1)[0], text.split(": ", 1)[1]) from None


def _each(items: list[Any], src: str, label: str, parse: Callable[[Any, int, str], Obstacle]) -> tuple[Obstacle, ...]:
    """``parse(item, i, where)`` for every item; a mistake is one line naming the file, the item and the field."""
    out = []
    for i, item in enumerate(items):
        try:
            out.append(parse(item, i, f"{label}[{i}]"))
        except InputError as exc:
            raise InputError(src, str(exc)) from None
    return tuple(out)


def _obstacles_toml(data: dict[str, Any], path: str, origin: GeoOrigin | None,
                    home: GeoOrigin | None) -> tuple[Obstacle, ...]:  # fmt: skip
    raw = data.get("obstacles")
    if not isinstance(raw, list):
        raise InputError(f"{path}: obstacles", f"must be an array of tables ([[obstacles]]), got {raw!r}")

    def parse(item: Any, i: int, where: str) -> Obstacle:
        if not (isinstance(item, dict) and ("lat_deg" in item or "lon_deg" in item)):
            return obstacle_from_table(item, i)
        check_keys(item, _GEO_KEYS, where)
        for key in ("lat_deg", "lon_deg"):
            if key not in item:
                raise InputError(where, f"missing field {key!r}")
        return _geo_obstacle(item, item["lat_deg"], item["lon_deg"], i, where, origin, home)

    return _each(raw, path, "obstacles", parse)


def _obstacles_geojson(data: Any, src: str, origin: GeoOrigin | None, home: GeoOrigin | None) -> tuple[Obstacle, ...]:
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        got = data.get("type") if isinstance(data, dict) else type(data).__name__
        raise InputError(f"{src}: type", f"must be 'FeatureCollection', got {got!r}")
    features = data.get("features")
    if not isinstance(features, list):
        raise InputError(f"{src}: features", f"must be a list, got {features!r}")

    def parse(feat: Any, i: int, where: str) -> Obstacle:
        if not isinstance(feat, dict) or feat.get("type") != "Feature":
            raise InputError(where, "must be a GeoJSON Feature")
        geom = feat.get("geometry")
        props = feat.get("properties")
        if not isinstance(geom, dict) or geom.get("type") not in ("Point", "Polygon"):
            got = geom.get("type") if isinstance(geom, dict) else geom
            raise InputError(f"{where}.geometry.type", f"must be 'Point' or 'Polygon', got {got!r}")
        if not isinstance(props, dict):
            raise InputError(f"{where}.properties", f"must be an object, got {props!r}")
        if geom["type"] == "Polygon" or "fence" in props:  # a fence zone
            if origin is None:
                raise InputError(where, "a geodetic fence zone needs an origin for the local frame")
            zone = geojson_zone(geom, props, where, str(props.get("name", f"zone-{i}")), home or origin)
            return zone_obstacle(zone, origin, home, f"{where}.geometry")
        coords = geom.get("coordinates")
        if not isinstance(coords, list) or len(coords) != 2:
            if isinstance(coords, list) and len(coords) == 3:
                raise InputError(
                    f"{where}.geometry.coordinates",
                    "a third coordinate is a height above the WGS-84 ellipsoid (RFC 7946), not AMSL; "
                    "give [lon, lat] and the altitude in properties (alt_amsl_m, base_alt_amsl_m, ...)",
                )
            raise InputError(f"{where}.geometry.coordinates", f"must be [lon, lat], got {coords!r}")
        for key in ("lat_deg", "lon_deg", "north_m", "east_m"):
            if key in props:
                raise InputError(f"{where}.properties.{key}", "the position is the geometry's coordinates")
        known = {k: v for k, v in props.items() if k in _GEO_KEYS}
        return _geo_obstacle(known, coords[1], coords[0], i, f"{where}.properties", origin, home)

    return _each(features, src, "features", parse)


@dataclass(frozen=True)
class ObstacleFile:
    """An obstacle file read and parsed (``kind``: toml, geojson or plan), its obstacles placed on demand."""

    source: str
    kind: str
    data: Any

    @property
    def needs_origin(self) -> bool:
        """True when any obstacle is geodetic (placing it needs the local origin)."""
        if self.kind != "toml":
            return True
        raw = self.data.get("obstacles") if isinstance(self.data, dict) else None
        return isinstance(raw, list) and any(isinstance(i, dict) and ("lat_deg" in i or "lon_deg" in i) for i in raw)

    def place(self, origin: GeoOrigin | None = None, home: GeoOrigin | None = None) -> tuple[Obstacle, ...]:
        """The obstacles in local NED about ``origin``; relative altitudes above ``home`` (default: the origin)."""
        if self.kind == "geojson":
            return _obstacles_geojson(self.data, self.source, origin, home)
        if self.kind == "plan":
            if origin is None:
                raise InputError(self.source, "a .plan geoFence needs an origin for the local frame")
            return fence_from_plan(self.data, self.source).obstacles(origin, home)
        return _obstacles_toml(self.data, self.source, origin, home)


def load_obstacle_file(path: str | Path) -> ObstacleFile:
    """Read an obstacle file (TOML, GeoJSON as ``.geojson`` / ``.json``, or a ``.plan``'s geoFence); see the
    module docstring."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return ObstacleFile(str(path), "toml", load_toml(path))
    if suffix in (".geojson", ".json"):
        return ObstacleFile(str(path), "geojson", load_json(path))
    if suffix == ".plan":
        data = load_json(path)
        fence_from_plan(data, str(path))  # checked now: a wrong fence is one line before anything connects
        return ObstacleFile(str(path), "plan", data)
    raise InputError(str(path), "unknown obstacle file type: expected .toml, .geojson, .json or .plan")


def read_obstacles(
    path: str | Path, origin: GeoOrigin | None = None, home: GeoOrigin | None = None
) -> tuple[Obstacle, ...]:
    """Obstacles in local NED about ``origin`` from TOML or GeoJSON (see the module docstring).

    ``origin`` is needed only for geodetic obstacles; relative altitudes are above ``home``
    (default: the origin).
    """
    return load_obstacle_file(path).place(origin, home)
