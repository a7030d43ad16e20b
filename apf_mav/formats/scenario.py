"""Scenario files (TOML): start state, waypoints, obstacles, airframe, gains, wind, duration.

Everything people type is in north/east/altitude metres and degrees; it is turned
into NED and radians here, once. Every mistake is one :class:`InputError` line that
names the field and the value. The file format::

    name = "my-mission"
    duration_s = 200.0            # flight time limit
    airframe = "aerosonde"        # a built-in name, a TOML path (relative to this file) or a table
    [start]                       # north_m, east_m, alt_m, heading_deg, speed_mps [, gamma_deg, bank_deg, thrust_n]
    [mission]                     # waypoints = [[north_m, east_m, alt_m], ...], acceptance_radius_m
    [[obstacles]]                 # shape = sphere | hemisphere | cylinder, north_m, east_m, radius_m,
                                  # alt_m (sphere centre) or base_alt_m (hemisphere, cylinder), height_m (cylinder)
    [gains]                       # any field of apf_mav.core.gains.Gains
    [wind]                        # north_mps, east_mps, down_mps (constant)
    [success]                     # min_clearance_m (default 5), min_speed_mps (default V_min), speed_check_after_s
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ..core.airframe import Airframe
from ..core.field import Obstacle
from ..core.frames import down_from_alt
from ..core.gains import Gains, gains_from_mapping
from ..core.mission import Mission
from ..errors import InputError
from ..formats.airframes import airframe_from_mapping, builtin_airframe, load_airframe
from ..formats.files import load_toml

BUILTIN_SCENARIOS = ("paper-figure8", "paper-figure8-hemisphere")


@dataclass(frozen=True, slots=True)
class StartState:
    north_m: float
    east_m: float
    down_m: float
    heading_rad: float
    airspeed_mps: float
    gamma_rad: float = 0.0
    bank_rad: float = 0.0
    thrust_n: float | None = None  # None: the thrust for level flight at the start speed


@dataclass(frozen=True, slots=True)
class SuccessCriteria:
    min_clearance_m: float = 5.0
    min_speed_mps: float | None = None  # None: the airframe's V_min
    speed_check_after_s: float = 2.0


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    airframe: Airframe
    gains: Gains
    mission: Mission
    obstacles: tuple[Obstacle, ...]
    start: StartState
    duration_s: float
    wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    control_rate_hz: float = 25.0
    plant_substeps: int = 1
    success: SuccessCriteria = field(default_factory=SuccessCriteria)
    description: str = ""


def _num(table: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in table:
        if default is None:
            raise InputError(where, f"missing field {key!r}")
        return default
    value = table[key]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise InputError(f"{where}.{key}", f"must be a finite number, got {value!r}")
    return float(value)


def _table(data: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise InputError(f"{where}.{key}", f"must be a table, got {value!r}")
    return value


def _check_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise InputError(where, f"unknown field {key!r}")


def _obstacle(item: Any, i: int) -> Obstacle:
    where = f"obstacles[{i}]"
    if not isinstance(item, dict):
        raise InputError(where, f"must be a table, got {item!r}")
    _check_keys(item, {"shape", "name", "north_m", "east_m", "alt_m", "base_alt_m", "radius_m", "height_m"}, where)
    shape = item.get("shape")
    if shape not in ("sphere", "hemisphere", "cylinder"):
        raise InputError(f"{where}.shape", f"must be sphere, hemisphere or cylinder, got {shape!r}")
    alt_key = "alt_m" if shape == "sphere" else "base_alt_m"
    name = item.get("name", f"{shape}-{i}")
    if not isinstance(name, str):
        raise InputError(f"{where}.name", f"must be a string, got {name!r}")
    radius = _num(item, "radius_m", where)
    if radius <= 0:
        raise InputError(f"{where}.radius_m", f"must be positive, got {radius!r}")
    height = _num(item, "height_m", where) if shape == "cylinder" else 0.0
    if shape == "cylinder" and height <= 0:
        raise InputError(f"{where}.height_m", f"must be positive, got {height!r}")
    return Obstacle(
        shape=shape,
        north_m=_num(item, "north_m", where),
        east_m=_num(item, "east_m", where),
        down_m=down_from_alt(_num(item, alt_key, where, 0.0 if shape != "sphere" else None)),
        radius_m=radius,
        height_m=height,
        name=name,
    )


def _waypoints(mission: dict[str, Any]) -> tuple[tuple[float, float, float], ...]:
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


def _airframe(spec: Any, base_dir: Path | None, override: str | Path | None) -> Airframe:
    if override is not None:
        return load_airframe(override)
    if spec is None:
        return builtin_airframe("aerosonde")
    if isinstance(spec, str):
        path = Path(spec)
        if base_dir is not None and not path.is_absolute() and spec not in ("aerosonde",):
            path = base_dir / path
        return load_airframe(spec if spec == "aerosonde" else path)
    if isinstance(spec, dict):
        base = builtin_airframe(spec.get("base", "aerosonde"))
        data = dict(spec)
        data.setdefault("name", base.name)
        return airframe_from_mapping(data, "airframe", base)
    raise InputError("airframe", f"must be a name, a path or a table, got {spec!r}")


def scenario_from_mapping(
    data: dict[str, Any], name: str, base_dir: Path | None = None, airframe: str | Path | None = None
) -> Scenario:
    _check_keys(
        data,
        {
            "name",
            "description",
            "duration_s",
            "airframe",
            "start",
            "mission",
            "obstacles",
            "gains",
            "wind",
            "success",
            "control_rate_hz",
        },
        "scenario",
    )
    af = _airframe(data.get("airframe"), base_dir, airframe)
    start_t = _table(data, "start", "scenario")
    _check_keys(
        start_t,
        {"north_m", "east_m", "alt_m", "heading_deg", "speed_mps", "gamma_deg", "bank_deg", "thrust_n"},
        "start",
    )
    speed = _num(start_t, "speed_mps", "start", af.speed_min_mps + 1.0)
    if speed <= 0:
        raise InputError("start.speed_mps", f"must be positive, got {speed!r}")
    start = StartState(
        north_m=_num(start_t, "north_m", "start"),
        east_m=_num(start_t, "east_m", "start"),
        down_m=down_from_alt(_num(start_t, "alt_m", "start")),
        heading_rad=math.radians(_num(start_t, "heading_deg", "start", 0.0)),
        airspeed_mps=speed,
        gamma_rad=math.radians(_num(start_t, "gamma_deg", "start", 0.0)),
        bank_rad=math.radians(_num(start_t, "bank_deg", "start", 0.0)),
        thrust_n=_num(start_t, "thrust_n", "start") if "thrust_n" in start_t else None,
    )
    mission_t = _table(data, "mission", "scenario")
    _check_keys(mission_t, {"waypoints", "acceptance_radius_m"}, "mission")
    mission = Mission(_waypoints(mission_t), _num(mission_t, "acceptance_radius_m", "mission", 5.0))
    obstacles_raw = data.get("obstacles", [])
    if not isinstance(obstacles_raw, list):
        raise InputError("obstacles", f"must be an array of tables ([[obstacles]]), got {obstacles_raw!r}")
    obstacles = tuple(_obstacle(item, i) for i, item in enumerate(obstacles_raw))
    gains = gains_from_mapping(_table(data, "gains", "scenario"), "gains")
    wind_t = _table(data, "wind", "scenario")
    _check_keys(wind_t, {"north_mps", "east_mps", "down_mps"}, "wind")
    wind = tuple(_num(wind_t, k, "wind", 0.0) for k in ("north_mps", "east_mps", "down_mps"))
    succ_t = _table(data, "success", "scenario")
    _check_keys(succ_t, {"min_clearance_m", "min_speed_mps", "speed_check_after_s"}, "success")
    success = SuccessCriteria(
        min_clearance_m=_num(succ_t, "min_clearance_m", "success", 5.0),
        min_speed_mps=_num(succ_t, "min_speed_mps", "success") if "min_speed_mps" in succ_t else None,
        speed_check_after_s=_num(succ_t, "speed_check_after_s", "success", 2.0),
    )
    duration = _num(data, "duration_s", "scenario", 300.0)
    if duration <= 0:
        raise InputError("duration_s", f"must be positive, got {duration!r}")
    rate = _num(data, "control_rate_hz", "scenario", 25.0)
    if not 1.0 <= rate <= 1000.0:
        raise InputError("control_rate_hz", f"must be within 1..1000, got {rate!r}")
    title = data.get("name", name)
    description = data.get("description", "")
    if not isinstance(title, str) or not isinstance(description, str):
        raise InputError("scenario", "name and description must be strings")
    return Scenario(
        name=title,
        airframe=af,
        gains=gains,
        mission=mission,
        obstacles=obstacles,
        start=start,
        duration_s=duration,
        wind_ned_mps=(wind[0], wind[1], wind[2]),
        control_rate_hz=rate,
        success=success,
        description=description,
    )


def load_scenario(spec: str | Path, airframe: str | Path | None = None) -> Scenario:
    """A scenario by built-in name or TOML path; ``airframe`` (name or path) overrides the file's."""
    text = str(spec)
    if text in BUILTIN_SCENARIOS:
        src = resources.files("apf_mav").joinpath(f"scenarios/{text}.toml").read_text(encoding="utf-8")
        import tomllib

        return scenario_from_mapping(tomllib.loads(src), text, None, airframe)
    path = Path(text)
    if not path.exists() and path.suffix != ".toml":
        raise InputError(
            "scenario", f"unknown scenario {text!r}: not a built-in ({', '.join(BUILTIN_SCENARIOS)}) nor a file"
        )
    return scenario_from_mapping(load_toml(path), path.stem, path.parent, airframe)
