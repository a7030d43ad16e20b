"""What ``SCENARIO``, ``--mission`` and ``--obstacles`` name: one resolver for sim, sitl, fly and replay.

Files are read (and checked) here, when the command starts, so that a wrong file is one line
before anything connects; what needs the vehicle's local origin (geodetic waypoints and
obstacles) is placed in the local frame later, by :meth:`MissionSpec.place` and
:meth:`ObstacleSpec.place`, which do no I/O.

``--mission`` is one of

* a built-in scenario name, or a TOML file with a ``[start]`` table: a scenario, whose local
  waypoints come with its obstacles, gains and airframe (flown in LOCAL_POSITION_NED);
* another TOML file: its ``[mission]`` table in local metres;
* a QGroundControl ``.plan`` or a ``QGC WPL 110`` ``.waypoints`` file: geodetic waypoints;
* ``vehicle`` (``apf-mav fly``): the autopilot's own mission, downloaded;
* ``log`` (``apf-mav replay``): the mission in the log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

from ..core.field import Obstacle
from ..core.geo import GeoOrigin
from ..core.mission import Mission
from ..errors import InputError
from .fences import fence_from_plan
from .files import load_toml
from .mission_files import read_mission, read_mission_toml
from .missions import GeoMission
from .obstacles import ObstacleFile, load_obstacle_file
from .scenario import BUILTIN_SCENARIOS, Scenario, load_gains, load_scenario

MissionKind = Literal["local", "geodetic", "vehicle", "log"]


@dataclass(frozen=True)
class MissionSpec:
    """A mission as ``--mission`` names it, read and checked.

    ``kind``: ``local`` (waypoints in local metres: ``mission``), ``geodetic`` (``geo``, placed about
    the origin), ``vehicle`` or ``log`` (the mission comes later, from the vehicle or the log).
    """

    source: str  # what people called it, for messages and summaries
    kind: MissionKind
    mission: Mission | None = None
    geo: GeoMission | None = None
    scenario: Scenario | None = None  # a scenario brings its obstacles, gains and airframe
    notes: tuple[str, ...] = ()
    acceptance_radius_m: float | None = None  # --acceptance-radius: for waypoints without their own

    @classmethod
    def of(cls, mission: Mission, source: str = "mission") -> MissionSpec:
        """A mission already in local metres (a scenario's, a test's)."""
        return cls(source, "local", mission=mission)

    @property
    def local_frame(self) -> bool:
        """Waypoints in local metres: the aircraft is flown in LOCAL_POSITION_NED, no origin needed."""
        return self.kind == "local"

    def place(self, origin: GeoOrigin | None) -> Mission:
        """The mission in the local frame about ``origin`` (geodetic: default home)."""
        if self.mission is not None:
            r = self.acceptance_radius_m
            return self.mission if r is None else replace(self.mission, acceptance_radius_m=r)
        if self.geo is not None:
            return self.geo.to_mission(origin, self.acceptance_radius_m)
        raise InputError("--mission", f"{self.source}: the mission has to come from the {self.kind} first")


def resolve_scenario(spec: str | Path, airframe: str | Path | None = None, gains: str | Path | None = None,
                     acceptance_radius_m: float | None = None) -> Scenario:  # fmt: skip
    """``SCENARIO`` of ``apf-mav sim`` / ``sitl``: a built-in name or a scenario TOML file, with ``--airframe``,
    ``--gains`` (a ``[gains]`` table over the scenario's) and ``--acceptance-radius`` applied."""
    sc = load_scenario(spec, airframe=airframe)
    if gains is not None:
        sc = replace(sc, gains=load_gains(gains, sc.gains))
    radius = check_acceptance_radius(acceptance_radius_m)
    if radius is not None:
        sc = replace(sc, mission=replace(sc.mission, acceptance_radius_m=radius))
    return sc


def check_acceptance_radius(value: float | None) -> float | None:
    """``--acceptance-radius M``: a positive number of metres (None: not given)."""
    if value is not None and not (math.isfinite(value) and value > 0.0):
        raise InputError("--acceptance-radius", f"must be a positive number of metres, got {value!r}")
    return value


def resolve_mission(spec: str, *, airframe: str | Path | None = None, allow: tuple[MissionKind, ...] = ("local",
                    "geodetic"), acceptance_radius_m: float | None = None) -> MissionSpec:  # fmt: skip
    """``--mission SPEC`` (see the module docs); ``allow`` adds ``vehicle`` (fly) or ``log`` (replay);
    ``acceptance_radius_m`` (``--acceptance-radius``) for the waypoints without a radius of their own."""
    return replace(_resolve_mission(spec, airframe, allow), acceptance_radius_m=check_acceptance_radius(
        acceptance_radius_m))


def _resolve_mission(spec: str, airframe: str | Path | None, allow: tuple[MissionKind, ...]) -> MissionSpec:
    for word in ("vehicle", "log"):
        if spec == word:
            if word not in allow:
                raise InputError("--mission", f"{word!r} is not a mission source here")
            return MissionSpec(word, word)  # type: ignore[arg-type]
    if spec in BUILTIN_SCENARIOS or (spec.endswith(".toml") and "start" in load_toml(spec)):
        sc = load_scenario(spec, airframe=airframe)
        return MissionSpec(f"scenario {sc.name}", "local", mission=sc.mission, scenario=sc)
    if spec.endswith(".toml"):
        local = read_mission_toml(spec)
        return MissionSpec(spec, "local", mission=local.to_mission(), notes=local.notes)
    read = read_mission(spec)
    if isinstance(read, GeoMission):
        return MissionSpec(spec, "geodetic", geo=read, notes=read.notes)
    return MissionSpec(spec, "local", mission=read.to_mission(), notes=read.notes)


@dataclass(frozen=True)
class ObstacleSpec:
    """Obstacles: given in local metres (a scenario's), from a file placed about the origin, or (source
    ``vehicle``) the vehicle's fence, downloaded."""

    source: str
    local: tuple[Obstacle, ...] = ()
    file: ObstacleFile | None = None

    @property
    def from_vehicle(self) -> bool:
        return self.source == "vehicle"

    @property
    def needs_origin(self) -> bool:
        return self.from_vehicle or (self.file is not None and self.file.needs_origin)

    def place(self, origin: GeoOrigin | None, home: GeoOrigin | None) -> tuple[Obstacle, ...]:
        if self.from_vehicle:
            raise InputError("--obstacles", "the vehicle's fence has to be downloaded first")
        return self.file.place(origin, home) if self.file is not None else self.local


def resolve_obstacles(path: str | Path | None, default: tuple[Obstacle, ...] = (), *, allow_vehicle: bool = False,
                      mission: str | None = None) -> ObstacleSpec:  # fmt: skip
    """``--obstacles FILE`` (TOML, GeoJSON or a ``.plan``'s geoFence), read now, or ``vehicle`` (``allow_vehicle``:
    the vehicle's fence); without one, the geoFence of a ``.plan`` ``mission`` if it has one, else ``default``
    (a scenario's obstacles)."""
    if path is None:
        if mission is not None and mission.lower().endswith(".plan"):
            plan = load_obstacle_file(mission)
            if fence_from_plan(plan.data, plan.source).zones:
                return ObstacleSpec(f"{mission} geoFence", file=plan)
        return ObstacleSpec("scenario" if default else "none", default)
    if str(path) == "vehicle":
        if not allow_vehicle:
            raise InputError("--obstacles", "'vehicle' is not an obstacle source here")
        return ObstacleSpec("vehicle")
    return ObstacleSpec(str(path), file=load_obstacle_file(path))
