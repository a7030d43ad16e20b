"""Fleet scenario files (TOML): several aircraft, each with its own system id, start and mission (issue 14).

A fleet file is a scenario file (:mod:`apf_mav.formats.scenario`) whose ``[start]`` and ``[mission]`` move into
``[[vehicle]]`` entries; everything else (airframe, gains, obstacles, intruders, wind, duration, success) is the
fleet's, and a vehicle may give its own ``airframe`` and ``gains`` (over the fleet's)::

    name = "my-fleet"
    duration_s = 120.0
    separation_m = 15.0           # the protected radius every aircraft keeps clear of the others (3D)
    airframe = "aerosonde"        # every vehicle's, unless it names its own
    [[vehicle]]
    system_id = 1                 # MAVLink system id, 1..255, one per vehicle
    name = "north"                # default "vehicle-<system id>"
    start = {north_m = 0.0, east_m = 0.0, alt_m = 50.0, heading_deg = 90.0, speed_mps = 15.0}
    mission = {waypoints = [[0.0, 300.0, 50.0]]}
    [[intruder]]                  # scripted traffic, seen by every vehicle (as scenario files have it)

Each vehicle becomes a :class:`~apf_mav.formats.scenario.Scenario` of its own, read by the scenario reader, so
every field means what it means there and every mistake is one line, named ``vehicle[i]`` (system id N).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ..core.traffic import Track
from ..errors import InputError
from .files import load_toml
from .resolve import check_acceptance_radius
from .scenario import Scenario, load_gains, scenario_from_mapping, scenario_source
from .tables import check_keys, number

BUILTIN_FLEETS = ("fleet-swap-4", "fleet-figure8-3")
VEHICLE_KEYS = {"system_id", "name", "airframe", "start", "mission", "gains"}
DEFAULT_SEPARATION_M = 15.0


@dataclass(frozen=True, slots=True)
class FleetVehicle:
    system_id: int
    scenario: Scenario  # its start, mission, airframe and gains; the fleet's obstacles, intruders, wind, duration

    @property
    def name(self) -> str:
        return self.scenario.name


@dataclass(frozen=True, slots=True)
class Fleet:
    name: str
    description: str
    vehicles: tuple[FleetVehicle, ...]
    separation_m: float = DEFAULT_SEPARATION_M

    @property
    def duration_s(self) -> float:
        return self.vehicles[0].scenario.duration_s

    @property
    def control_rate_hz(self) -> float:
        return self.vehicles[0].scenario.control_rate_hz

    @property
    def intruders(self) -> tuple[Track, ...]:
        return self.vehicles[0].scenario.intruders

    @property
    def obstacles(self) -> tuple[Any, ...]:
        return self.vehicles[0].scenario.obstacles


def is_fleet_mapping(data: dict[str, Any]) -> bool:
    return "vehicle" in data


def fleet_from_mapping(data: dict[str, Any], name: str, base_dir: Path | None = None,
                       airframe: str | Path | None = None) -> Fleet:  # fmt: skip
    """A :class:`Fleet` from a parsed fleet file (see the module docs)."""
    for key in ("start", "mission"):
        if key in data:
            raise InputError(key, "a fleet file gives each [[vehicle]] its own start and mission, not the fleet")
    raw = data.get("vehicle")
    if not isinstance(raw, list) or not raw:
        raise InputError("vehicle", f"must be a non-empty array of tables ([[vehicle]]), got {raw!r}")
    separation = number(data, "separation_m", "fleet", DEFAULT_SEPARATION_M)
    if separation <= 0:
        raise InputError("separation_m", f"must be positive, got {separation!r}")
    title = data.get("name", name)
    description = data.get("description", "")
    if not isinstance(title, str) or not isinstance(description, str):
        raise InputError("fleet", "name and description must be strings")
    shared = {k: v for k, v in data.items() if k not in ("vehicle", "separation_m", "name")}
    vehicles: list[FleetVehicle] = []
    seen: dict[int, int] = {}
    for i, item in enumerate(raw):
        vehicles.append(_vehicle(item, i, shared, base_dir, airframe))
        sysid = vehicles[-1].system_id
        if sysid in seen:
            raise InputError(f"vehicle[{i}].system_id", f"{sysid} is vehicle[{seen[sysid]}]'s too: one id per vehicle")
        seen[sysid] = i
    names = [v.name for v in vehicles]
    if len(set(names)) != len(names):
        raise InputError("vehicle", f"two vehicles share a name: {sorted(names)}")
    return Fleet(title, description, tuple(vehicles), separation)


def _vehicle(item: Any, i: int, shared: dict[str, Any], base_dir: Path | None,
             airframe: str | Path | None) -> FleetVehicle:  # fmt: skip
    where = f"vehicle[{i}]"
    if not isinstance(item, dict):
        raise InputError(where, f"must be a table, got {item!r}")
    check_keys(item, VEHICLE_KEYS, where)
    sysid = item.get("system_id")
    if not isinstance(sysid, int) or isinstance(sysid, bool) or not 1 <= sysid <= 255:
        raise InputError(f"{where}.system_id", f"must be a whole number 1..255, got {sysid!r}")
    where = f"vehicle[{i}] (system {sysid})"
    if "mission" not in item:
        raise InputError(where, "has no mission: give it mission = {waypoints = [[north_m, east_m, alt_m], ...]}")
    if "start" not in item:
        raise InputError(where, "has no start: give it start = {north_m, east_m, alt_m, heading_deg, speed_mps}")
    mapping = dict(shared)
    mapping["start"], mapping["mission"] = item["start"], item["mission"]
    if "airframe" in item:
        mapping["airframe"] = item["airframe"]
    gains = item.get("gains", {})
    if not isinstance(gains, dict):
        raise InputError(f"{where}.gains", f"must be a table, got {gains!r}")
    fleet_gains = shared.get("gains", {})
    mapping["gains"] = {**(fleet_gains if isinstance(fleet_gains, dict) else {}), **gains}
    name = item.get("name", f"vehicle-{sysid}")
    if not isinstance(name, str) or not name or any(c in name for c in "/\\ "):
        raise InputError(f"{where}.name", f"must be a word (it names files), got {name!r}")
    try:
        sc = scenario_from_mapping(mapping, name, base_dir, airframe)
    except InputError as exc:
        raise InputError(where, str(exc)) from None
    return FleetVehicle(sysid, replace(sc, name=name))


def load_fleet(spec: str | Path, airframe: str | Path | None = None) -> Fleet:
    """A fleet by built-in name or TOML path (``airframe`` overrides every vehicle's)."""
    return fleet_from_mapping(*scenario_source(spec, BUILTIN_FLEETS), airframe)


def is_fleet(spec: str | Path) -> bool:
    """Whether ``spec`` (a built-in name or a TOML path) is a fleet file; False for anything else."""
    text = str(spec)
    if text in BUILTIN_FLEETS:
        return True
    path = Path(text)
    if path.suffix != ".toml" or not path.is_file():
        return False
    return is_fleet_mapping(load_toml(path))


def resolve_fleet(spec: str | Path, airframe: str | Path | None = None, gains: str | Path | None = None,
                  acceptance_radius_m: float | None = None) -> Fleet:  # fmt: skip
    """``SCENARIO`` naming a fleet, with ``--airframe``, ``--gains`` and ``--acceptance-radius`` on every vehicle."""
    fleet = load_fleet(spec, airframe)
    radius = check_acceptance_radius(acceptance_radius_m)
    vehicles = []
    for v in fleet.vehicles:
        sc = v.scenario
        if gains is not None:
            sc = replace(sc, gains=load_gains(gains, sc.gains))
        if radius is not None:
            sc = replace(sc, mission=replace(sc.mission, acceptance_radius_m=radius))
        vehicles.append(replace(v, scenario=sc))
    return replace(fleet, vehicles=tuple(vehicles))



def fleet_of_one(sc: Scenario, system_id: int = 1) -> Fleet:
    """A single-aircraft scenario as a fleet (its intruders flown by the fleet plant as ADS-B traffic)."""
    return Fleet(sc.name, sc.description, (FleetVehicle(system_id, sc),))
