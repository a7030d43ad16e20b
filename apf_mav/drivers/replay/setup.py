"""Replay's set-up: the options, what a first look at the log finds, the guidance it runs."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ...core.field import Obstacle
from ...core.gains import Gains
from ...core.geo import GeoOrigin
from ...core.guidance import Guidance
from ...core.mission import Mission
from ...core.types import VehicleEstimate
from ...errors import InputError
from ...formats.missions import MissionItem
from ...mavlink.messages import MAV_COMP_ID_ONBOARD_COMPUTER
from ..engines import check_engine, make_guidance

LOG_COMMAND_MAX_AGE_S = 1.0  # an autopilot demand older than this is not the demand of the step
PREDICT_MAX_S = 1.0  # the position is carried forward along the velocity over at most this long
PROGRESS_MIN_BYTES = 2_000_000  # smaller logs need no progress bar


@dataclass
class ReplayOptions:
    """What to replay and with which guidance (the command line's options)."""

    log: Path
    mission: str | None = None  # None: the log's mission, if any; "log"; a file; a scenario
    obstacles: str | None = None
    airframe: str | None = None
    gains: str | None = None  # a TOML file with a [gains] table (a scenario file works)
    acceptance_radius_m: float | None = None  # for waypoints without their own
    compid: int = MAV_COMP_ID_ONBOARD_COMPUTER
    rate_hz: float = 25.0
    steps: str = "auto"  # auto | commands | positions
    estimator: bool = True  # the bridge's Kalman filter between telemetry and guidance (as flown)
    progress: bool | None = None  # None: on a terminal, for logs of a few MB and more
    vehicle: int | None = None  # replay this system id's flight (a fleet's log); None: the first vehicle heard
    alt_offset_m: float = 0.0  # a scenario --mission raised by this (apf-mav sitl --ardupilot/--px4 fly it raised)
    guidance: str | None = None  # python | compiled (apf_mav.drivers.engines); None: the one that flew


@dataclass
class LogSetup:
    """What replay learns from a first look at the log, before stepping the guidance."""

    autopilot: str | None = None
    origin: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_m
    origin_source: str = "none"
    home: tuple[float, float, float] | None = None
    mission_items: list[MissionItem] | None = None  # complete, in seq order
    mission_items_t_s: float | None = None
    fence_items: list[MissionItem] | None = None  # the fence in force with mission_items (mission type FENCE)
    fence_items_t_s: float | None = None
    positions: str | None = None  # "LOCAL" or "GLOBAL": what the bridge said it flew on (its flight note)
    own_commands: int = 0
    missions: list[tuple[float, list[MissionItem]]] = field(default_factory=list)  # every complete one, by time
    fences: list[tuple[float, list[MissionItem]]] = field(default_factory=list)  # (an empty one: cleared)
    own_sessions: list[float] = field(default_factory=list)  # when each of our bridge sessions began flying
    sessions_from_notes: bool = False  # own_sessions are the flight notes (else: own packets after a silence)
    filter_restarts_s: list[float] = field(default_factory=list)  # the vehicle times the flight notes name
    fleet_separation_m: float | None = None  # the flight note's "fleet R": the others' positions were traffic
    isa: bool = True  # the airspeed equivalent (the ISA's density at the altitude); the flight note's "-C": true
    compiled: bool = False  # the compiled guidance flew (the flight note's " jit"; apf_mav.drivers.engines)

    def choose_first(self, first_command_t: float | None) -> None:
        """``mission_items`` and ``fence_items``: those in force at our first command (else at the first mission)."""
        t = first_command_t if first_command_t is not None else self.missions[0][0] if self.missions else -math.inf
        mission = in_force(self.missions, t)
        if mission is not None:
            self.mission_items_t_s, self.mission_items = mission
            t = max(t, mission[0])
        fence = in_force(self.fences, t)
        if fence is not None:
            self.fence_items_t_s, self.fence_items = fence


def in_force(uploads: list[tuple[float, list[MissionItem]]], t: float) -> tuple[float, list[MissionItem]] | None:
    """The last complete upload at or before ``t``; before the first, the first (a DataFlash log dumps the mission
    it holds as logging begins, a ground station downloads what the vehicle held already); None without any."""
    best = uploads[0] if uploads else None
    for u in uploads:
        if u[0] > t:
            break
        best = u
    return best


@dataclass
class GuidanceSetup:
    airframe: Any
    gains: Gains
    guidance: Guidance | None
    mission_source: str
    notes: list[str] = field(default_factory=list)
    local_mission: bool = False  # waypoints in local metres: positions from LOCAL_POSITION_NED, as the bridge flies
    mission_from_log: bool = False  # --mission log: the mission in force changes with the log's uploads
    obstacles_from_log: bool = False
    mission_t_s: float | None = None  # the log time of the upload ``guidance`` flies, and of its fence
    fence_t_s: float | None = None
    engine: str = "python"  # the guidance engine replayed (apf_mav.drivers.engines)

    @property
    def mission(self) -> Mission | None:
        return self.guidance.mission if self.guidance is not None else None

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        return self.guidance.obstacles if self.guidance is not None else ()


@dataclass
class ReplayResult:
    rows: list[tuple[Any, ...]]  # apf_mav.drivers.replay.outputs.COLUMNS
    summary: dict[str, Any]
    setup: GuidanceSetup
    start: VehicleEstimate | None  # the first replayed state


def log_mission(opts: ReplayOptions, setup: LogSetup, items: list[MissionItem], origin: GeoOrigin | None,
                home: GeoOrigin | None) -> tuple[Mission, tuple[str, ...]]:  # fmt: skip
    """(the local mission of one upload's ``items``, its notes); InputError for one without waypoints."""
    from ...formats.missions import geo_mission_from_items

    geo = geo_mission_from_items(items, home=home, first_is_home=setup.autopilot != "px4",
                                 source=f"{opts.log.name} mission")  # fmt: skip
    return geo.to_mission(origin if origin is not None else geo.home, opts.acceptance_radius_m), geo.notes


def log_fence(opts: ReplayOptions, items: list[MissionItem], origin: GeoOrigin | None,
              home: GeoOrigin | None) -> tuple[Obstacle, ...]:  # fmt: skip
    """The obstacles of one fence upload's ``items``."""
    from ...formats.fences import fence_from_items

    if origin is None:
        raise InputError("--obstacles log", "the log has no GPS_GLOBAL_ORIGIN or HOME_POSITION to place the fence")
    return fence_from_items(items, f"{opts.log.name} fence").obstacles(origin, home)


def build_guidance(opts: ReplayOptions, setup: LogSetup) -> GuidanceSetup:
    """The guidance replay runs: mission, obstacles, gains and airframe from the options and the log."""
    from ...formats.airframes import builtin_airframe, load_airframe
    from ...formats.fences import zones_said
    from ...formats.resolve import resolve_mission, resolve_obstacles
    from ...formats.scenario import load_gains

    airframe = load_airframe(opts.airframe) if opts.airframe else builtin_airframe()
    gains = Gains()
    obstacles: tuple[Obstacle, ...] = ()
    notes: list[str] = []
    origin = GeoOrigin(*setup.origin) if setup.origin is not None else None
    home = GeoOrigin(*setup.home) if setup.home is not None else origin
    mission: Mission | None = None
    text = opts.mission
    if text is None:
        text = "log" if setup.mission_items else None
        if text is None:
            notes.append("no mission in the log and no --mission: apf-mav's commands are not computed")
    source = text or "none"
    local = False
    mission_t = fence_t = None
    if text == "log":
        if not setup.mission_items:
            raise InputError("--mission log", f"{opts.log} holds no complete mission (MISSION_ITEM_INT / CMD)")
        first = setup.mission_items_t_s
        later = [m for m in setup.missions if first is None or m[0] >= first] or [(first, setup.mission_items)]
        for k, (t_m, items) in enumerate(later):  # the first upload with waypoints, from the one in force on
            try:
                mission, more = log_mission(opts, setup, items, origin, home)
            except InputError as exc:
                if k == len(later) - 1:
                    raise
                when = f" at {t_m:.1f} s" if t_m is not None and t_m < 1e6 else ""  # DataFlash: seconds of boot
                notes.append(f"the log's mission upload{when} ({len(items)} item(s)) is not flown: {exc}")
                continue
            notes.extend(more)
            mission_t = t_m
            source = f"log ({len(items)} items)"
            break
        local = setup.positions == "LOCAL"  # the bridge flew it on LOCAL_POSITION_NED (its flight note says so)
    elif text is not None:
        spec = resolve_mission(text, airframe=opts.airframe, acceptance_radius_m=opts.acceptance_radius_m)
        notes.extend(spec.notes)
        source, local = spec.source, spec.local_frame
        if spec.scenario is not None:
            sc = spec.scenario
            if opts.alt_offset_m:
                from ..ardupilot import raised

                sc = raised(sc, opts.alt_offset_m)
                spec = replace(spec, mission=sc.mission, scenario=sc)
            obstacles, gains, airframe = sc.obstacles, sc.gains, sc.airframe
        if spec.geo is not None and origin is None and spec.geo.home is None:
            raise InputError(text, "the log has no GPS_GLOBAL_ORIGIN or HOME_POSITION to place the mission")
        mission = spec.place(origin)
    from_log = opts.obstacles == "log" or (opts.obstacles is None and text == "log" and bool(setup.fences))
    if from_log:
        if not setup.fences:
            raise InputError("--obstacles log", f"{opts.log} holds no complete fence (MISSION_ITEM_INT, type FENCE)")
        assert setup.fence_items is not None  # (choose_first: the fence in force, once the log has one)
        obstacles, fence_t = log_fence(opts, setup.fence_items, origin, home), setup.fence_items_t_s
        notes.append(f"obstacles: the log's fence ({zones_said(len(obstacles))})")
    elif opts.obstacles is not None:
        obstacles = resolve_obstacles(opts.obstacles).place(origin, home)
    if opts.gains is not None:
        gains = load_gains(opts.gains, gains)
    engine = replay_engine(opts, setup, notes)
    guidance = None
    if mission is not None:
        guidance, why = make_guidance(engine, airframe, gains, mission, obstacles)
        if why is not None:
            notes.append(why)
    return GuidanceSetup(airframe, gains, guidance, source, notes, local, text == "log", from_log, mission_t, fence_t,
                         engine)  # fmt: skip


def replay_engine(opts: ReplayOptions, setup: LogSetup, notes: list[str]) -> str:
    """The guidance replay steps: ``--guidance``, else the one that flew (the flight note's `` jit``: the compiled
    one), the Python core where numba is missing (said in ``notes``: the commands then agree in all but their last
    bits, not bit for bit)."""
    if opts.guidance is not None:
        return check_engine(opts.guidance)
    if setup.compiled:
        try:
            return check_engine("compiled")
        except InputError:
            notes.append("the compiled guidance flew this log; the Python guidance replays it (numba is not installed: "
                         "pip install 'apf-mav[fast]'), whose commands differ from it in their last bits")  # fmt: skip
    return "python"


def progress_bar(opts: ReplayOptions, total: int) -> tuple[Callable[[int], None] | None, Any]:
    """(update(position), bar) for a tqdm progress bar on stderr, or (None, None) when not shown."""
    show = opts.progress if opts.progress is not None else (sys.stderr.isatty() and total >= PROGRESS_MIN_BYTES)
    if not show:
        return None, None
    try:
        from tqdm import tqdm
    except ImportError:
        return None, None
    fmt = "{l_bar}{bar}| {elapsed}<{remaining}"
    bar = tqdm(total=total, desc="replay", leave=False, file=sys.stderr, bar_format=fmt)
    done = [0]

    def update(pos: int) -> None:
        bar.update(pos - done[0])
        done[0] = pos

    return update, bar
