"""TOML tables people type: one-line errors that name the field and the value."""

from __future__ import annotations

import math
from typing import Any

from ..core.frames import down_from_alt
from ..core.mission import Mission
from ..errors import InputError

MISSION_KEYS = {"waypoints", "acceptance_radius_m", "change_speed"}


def number(table: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in table:
        if default is None:
            raise InputError(where, f"missing field {key!r}")
        return default
    value = table[key]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise InputError(f"{where}.{key}", f"must be a finite number, got {value!r}")
    return float(value)


def table(data: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise InputError(f"{where}.{key}", f"must be a table, got {value!r}")
    return value


def check_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise InputError(where, f"unknown field {key!r}")


def finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_latlon(lat: Any, lon: Any, where: str, names: tuple[str, str] = ("lat", "lon")) -> tuple[float, float]:
    """Latitude and longitude in degrees, finite and on the globe; else one InputError line naming ``names``."""
    for key, v, lim in ((names[0], lat, 90.0), (names[1], lon, 180.0)):
        if not finite(v):
            raise InputError(f"{where}.{key}", f"must be a finite number, got {v!r}")
        if abs(v) > lim:
            raise InputError(f"{where}.{key}", f"must be within -{lim:g}..{lim:g}, got {v!r}")
    return float(lat), float(lon)


def waypoints_from_table(mission: dict[str, Any]) -> tuple[tuple[float, float, float], ...]:
    wps = mission.get("waypoints")
    if wps is None:
        raise InputError("mission.waypoints", "missing")
    if not isinstance(wps, list):
        raise InputError("mission.waypoints", f"must be a list of [north_m, east_m, alt_m], got {wps!r}")
    if not wps:
        raise InputError("mission.waypoints", "the waypoint list is empty")
    out = []
    for i, wp in enumerate(wps):
        ok = isinstance(wp, list) and len(wp) == 3
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in wp)
        if not ok:
            raise InputError(f"mission.waypoints[{i}]", f"must be [north_m, east_m, alt_m], got {wp!r}")
        out.append((float(wp[0]), float(wp[1]), down_from_alt(float(wp[2]))))
    return tuple(out)


def speed_changes_from_table(
    mission: dict[str, Any], n: int, speed_range: tuple[float, float] | None = None
) -> tuple[float | None, ...] | None:
    """``change_speed = [{from_waypoint = K, speed_mps = V}, ...]`` (DO_CHANGE_SPEED in a TOML mission): the
    cruise airspeed of each waypoint's leg from waypoint K (0-based, as summary.json counts) on; None where
    the airframe's cruise speed holds. None without the key. ``speed_range``: the airframe's speed_min..max."""
    changes = mission.get("change_speed")
    if changes is None:
        return None
    if not isinstance(changes, list):
        raise InputError("mission.change_speed", f"must be a list of {{from_waypoint, speed_mps}}, got {changes!r}")
    at: dict[int, float] = {}
    for i, item in enumerate(changes):
        where = f"mission.change_speed[{i}]"
        if not isinstance(item, dict):
            raise InputError(where, f"must be a table {{from_waypoint = K, speed_mps = V}}, got {item!r}")
        check_keys(item, {"from_waypoint", "speed_mps"}, where)
        k = item.get("from_waypoint")
        if not isinstance(k, int) or isinstance(k, bool) or not 0 <= k < n:
            raise InputError(f"{where}.from_waypoint", f"must be a waypoint index 0..{n - 1}, got {k!r}")
        speed = number(item, "speed_mps", where)
        if speed <= 0:
            raise InputError(f"{where}.speed_mps", f"must be positive, got {speed!r}")
        if speed_range is not None and not speed_range[0] <= speed <= speed_range[1]:
            raise InputError(f"{where}.speed_mps", f"must be within the airframe's speed_min..speed_max "
                             f"({speed_range[0]:g}..{speed_range[1]:g} m/s), got {speed!r}")  # fmt: skip
        at[k] = speed
    speeds: list[float | None] = []
    current: float | None = None
    for k in range(n):
        current = at.get(k, current)
        speeds.append(current)
    return tuple(speeds)


def mission_from_table(
    mission: dict[str, Any], speed_range: tuple[float, float] | None = None, default_radius_m: float = 5.0
) -> Mission:
    """The ``[mission]`` table of a scenario or a mission TOML file: waypoints, acceptance radius, change_speed."""
    check_keys(mission, MISSION_KEYS, "mission")
    wps = waypoints_from_table(mission)
    speeds = speed_changes_from_table(mission, len(wps), speed_range)
    return Mission(wps, number(mission, "acceptance_radius_m", "mission", default_radius_m), speeds_mps=speeds)
