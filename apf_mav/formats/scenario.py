"""Scenario files (TOML): start state, waypoints, obstacles, intruders, airframe, gains, wind, duration.

Everything people type is in north/east/altitude metres and degrees; it is turned
into NED and radians here, once. Every mistake is one :class:`InputError` line that
names the field and the value. The file format::

    name = "my-mission"
    duration_s = 200.0            # flight time limit
    airframe = "aerosonde"        # a built-in name, a TOML path (relative to this file) or a table
    [start]                       # north_m, east_m, alt_m, heading_deg, speed_mps [, gamma_deg, bank_deg, thrust_n]
    [mission]                     # waypoints = [[north_m, east_m, alt_m], ...], acceptance_radius_m,
                                  # change_speed = [{from_waypoint = K, speed_mps = V}] (DO_CHANGE_SPEED)
    [[obstacles]]                 # shape = sphere | hemisphere | cylinder, north_m, east_m, radius_m,
                                  # alt_m (sphere centre) or base_alt_m (hemisphere, cylinder), height_m (cylinder)
    [[intruder]]                  # another aircraft on a scripted track (apf-mav sim): name, north_m, east_m,
                                  # alt_m, heading_deg, speed_mps, climb_mps (0), turn_rate_deg_s (0, + right),
                                  # radius_m (the separation to keep, 15)
    [gains]                       # any field of apf_mav.core.gains.Gains
    [wind]                        # north_mps, east_mps, down_mps (constant)
    [atmosphere]                  # model = "constant" (the paper's density, default) | "isa" (the density at the
                                  # altitude: apf_mav.core.atmosphere), origin_alt_m (the local origin AMSL, 584)
    [success]                     # min_clearance_m (default 5), min_speed_mps (default V_min), speed_check_after_s
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ..core.airframe import Airframe
from ..core.feasibility import Finding, check
from ..core.field import Obstacle
from ..core.frames import down_from_alt, velocity_ned
from ..core.gains import Gains, gains_from_mapping
from ..core.mission import Mission
from ..core.traffic import Track
from ..errors import InputError
from .airframes import BUILTIN_AIRFRAMES, airframe_from_mapping, builtin_airframe, load_airframe
from .files import load_toml
from .obstacles import obstacle_from_table
from .tables import check_keys, mission_from_table, number, table

BUILTIN_SCENARIOS = ("paper-figure8", "paper-figure8-hemisphere", "arduplane-figure8", "traffic-head-on",
                     "traffic-crossing", "px4-figure8")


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


ISA_ORIGIN_ALT_M = 584.0  # the bundled plant's home (ArduPilot's test field, CMAC), AMSL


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
    intruders: tuple[Track, ...] = ()  # scripted traffic, their state at t = 0
    origin_alt_m: float | None = None  # [atmosphere] model = "isa": the local origin's altitude AMSL; None: constant


def _airframe(spec: Any, base_dir: Path | None, override: str | Path | None) -> Airframe:
    if override is not None:
        return load_airframe(override)
    if spec is None:
        return builtin_airframe("aerosonde")
    if isinstance(spec, str):
        path = Path(spec)
        if spec in BUILTIN_AIRFRAMES:
            return builtin_airframe(spec)
        if base_dir is not None and not path.is_absolute():
            path = base_dir / path
        return load_airframe(path)
    if isinstance(spec, dict):
        base = builtin_airframe(spec.get("base", "aerosonde"))
        data = dict(spec)
        data.setdefault("name", base.name)
        return airframe_from_mapping(data, "airframe", base)
    raise InputError("airframe", f"must be a name, a path or a table, got {spec!r}")


def scenario_from_mapping(
    data: dict[str, Any], name: str, base_dir: Path | None = None, airframe: str | Path | None = None
) -> Scenario:
    check_keys(
        data,
        {
            "name",
            "description",
            "duration_s",
            "airframe",
            "start",
            "mission",
            "obstacles",
            "intruder",
            "gains",
            "wind",
            "atmosphere",
            "success",
            "control_rate_hz",
        },
        "scenario",
    )
    af = _airframe(data.get("airframe"), base_dir, airframe)
    start_t = table(data, "start", "scenario")
    check_keys(
        start_t,
        {"north_m", "east_m", "alt_m", "heading_deg", "speed_mps", "gamma_deg", "bank_deg", "thrust_n"},
        "start",
    )
    speed = number(start_t, "speed_mps", "start", af.speed_min_mps + 1.0)
    if speed <= 0:
        raise InputError("start.speed_mps", f"must be positive, got {speed!r}")
    start = StartState(
        north_m=number(start_t, "north_m", "start"),
        east_m=number(start_t, "east_m", "start"),
        down_m=down_from_alt(number(start_t, "alt_m", "start")),
        heading_rad=math.radians(number(start_t, "heading_deg", "start", 0.0)),
        airspeed_mps=speed,
        gamma_rad=math.radians(number(start_t, "gamma_deg", "start", 0.0)),
        bank_rad=math.radians(number(start_t, "bank_deg", "start", 0.0)),
        thrust_n=number(start_t, "thrust_n", "start") if "thrust_n" in start_t else None,
    )
    mission_t = table(data, "mission", "scenario")
    mission = mission_from_table(mission_t, (af.speed_min_mps, af.speed_max_mps))
    obstacles_raw = data.get("obstacles", [])
    if not isinstance(obstacles_raw, list):
        raise InputError("obstacles", f"must be an array of tables ([[obstacles]]), got {obstacles_raw!r}")
    obstacles = tuple(obstacle_from_table(item, i) for i, item in enumerate(obstacles_raw))
    intruders_raw = data.get("intruder", [])
    if not isinstance(intruders_raw, list):
        raise InputError("intruder", f"must be an array of tables ([[intruder]]), got {intruders_raw!r}")
    intruders = tuple(_intruder(item, i) for i, item in enumerate(intruders_raw))
    names = [t.ident for t in intruders]
    if len(set(names)) != len(names):
        raise InputError("intruder", f"two intruders share a name: {sorted(names)}")
    gains = gains_from_mapping(table(data, "gains", "scenario"), "gains")
    wind_t = table(data, "wind", "scenario")
    check_keys(wind_t, {"north_mps", "east_mps", "down_mps"}, "wind")
    wind = tuple(number(wind_t, k, "wind", 0.0) for k in ("north_mps", "east_mps", "down_mps"))
    atm_t = table(data, "atmosphere", "scenario")
    check_keys(atm_t, {"model", "origin_alt_m"}, "atmosphere")
    model = atm_t.get("model", "constant")
    if model not in ("constant", "isa"):
        raise InputError("atmosphere.model", f"must be \"constant\" or \"isa\", got {model!r}")
    origin_alt = number(atm_t, "origin_alt_m", "atmosphere", ISA_ORIGIN_ALT_M)
    if not -500.0 <= origin_alt <= 10000.0:
        raise InputError("atmosphere.origin_alt_m", f"must be within -500..10000 m AMSL, got {origin_alt!r}")
    succ_t = table(data, "success", "scenario")
    check_keys(succ_t, {"min_clearance_m", "min_speed_mps", "speed_check_after_s"}, "success")
    success = SuccessCriteria(
        min_clearance_m=number(succ_t, "min_clearance_m", "success", 5.0),
        min_speed_mps=number(succ_t, "min_speed_mps", "success") if "min_speed_mps" in succ_t else None,
        speed_check_after_s=number(succ_t, "speed_check_after_s", "success", 2.0),
    )
    duration = number(data, "duration_s", "scenario", 300.0)
    if duration <= 0:
        raise InputError("duration_s", f"must be positive, got {duration!r}")
    rate = number(data, "control_rate_hz", "scenario", 25.0)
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
        intruders=intruders,
        origin_alt_m=origin_alt if model == "isa" else None,
    )


INTRUDER_KEYS = {"name", "north_m", "east_m", "alt_m", "heading_deg", "speed_mps", "climb_mps", "turn_rate_deg_s",
                 "radius_m"}  # fmt: skip


def _intruder(item: Any, i: int) -> Track:
    where = f"intruder[{i}]"
    if not isinstance(item, dict):
        raise InputError(where, f"must be a table, got {item!r}")
    check_keys(item, INTRUDER_KEYS, where)
    name = item.get("name", f"intruder-{i}")
    if not isinstance(name, str):
        raise InputError(f"{where}.name", f"must be a string, got {name!r}")
    speed = number(item, "speed_mps", where)
    if not 0.0 < speed <= 350.0:
        raise InputError(f"{where}.speed_mps", f"must be within (0, 350] m/s, got {speed!r}")
    radius = number(item, "radius_m", where, 15.0)
    if radius <= 0:
        raise InputError(f"{where}.radius_m", f"must be positive, got {radius!r}")
    vn, ve, _ = velocity_ned(speed, math.radians(number(item, "heading_deg", where)), 0.0)  # speed: horizontal
    return Track(name, 0.0, number(item, "north_m", where), number(item, "east_m", where),
                 down_from_alt(number(item, "alt_m", where)), vn, ve, -number(item, "climb_mps", where, 0.0), radius,
                 math.radians(number(item, "turn_rate_deg_s", where, 0.0)))  # fmt: skip


def scenario_source(spec: str | Path, builtins: tuple[str, ...]) -> tuple[dict[str, Any], str, Path | None]:
    """A built-in's (``apf_mav/scenarios/NAME.toml``) or a TOML file's contents, its name and the folder its
    relative paths are from (None for a built-in)."""
    text = str(spec)
    if text in builtins:
        import tomllib

        src = resources.files("apf_mav").joinpath(f"scenarios/{text}.toml").read_text(encoding="utf-8")
        return tomllib.loads(src), text, None
    path = Path(text)
    if not path.exists() and path.suffix != ".toml":
        raise InputError(
            "scenario", f"unknown scenario {text!r}: not a built-in ({', '.join(BUILTIN_SCENARIOS)}) nor a file"
        )
    return load_toml(path), path.stem, path.parent


def load_scenario(spec: str | Path, airframe: str | Path | None = None) -> Scenario:
    """A scenario by built-in name or TOML path; ``airframe`` (name or path) overrides the file's."""
    return scenario_from_mapping(*scenario_source(spec, BUILTIN_SCENARIOS), airframe)


def load_gains(path: str | Path, base: Gains | None = None) -> Gains:
    """Gains from a TOML file's ``[gains]`` table (a scenario file works), over ``base`` (``--gains FILE``:
    errors name the flag, the file and the key)."""
    try:
        data = load_toml(Path(path))
        table = data.get("gains", data)
        if not isinstance(table, dict):
            raise InputError(f"{path} gains", f"must be a table, got {table!r}")
        return gains_from_mapping(table, f"{path} [gains]", base)
    except InputError as exc:
        raise InputError("--gains", str(exc)) from None


def check_scenario(sc: Scenario) -> list[Finding]:
    """The pre-flight feasibility check (:func:`apf_mav.core.feasibility.check`) of a scenario, its start included."""
    s = sc.start
    return check(sc.airframe, sc.gains, sc.mission, sc.obstacles, (s.north_m, s.east_m, s.down_m), s.heading_rad,
                 s.airspeed_mps)
