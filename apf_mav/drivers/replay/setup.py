"""Replay's set-up: the options, what a first look at the log finds, the guidance it runs."""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field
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


@dataclass
class LogSetup:
    """What replay learns from a first look at the log, before stepping the guidance."""

    autopilot: str | None = None
    origin: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_m
    origin_source: str = "none"
    home: tuple[float, float, float] | None = None
    mission_items: list[MissionItem] | None = None  # complete, in seq order
    mission_items_t_s: float | None = None
    fence_items: list[MissionItem] | None = None  # the last complete fence (mission type FENCE)
    positions: str | None = None  # "LOCAL" or "GLOBAL": what the bridge said it flew on (its flight note)
    own_commands: int = 0


@dataclass
class GuidanceSetup:
    airframe: Any
    gains: Gains
    guidance: Guidance | None
    mission_source: str
    notes: list[str] = field(default_factory=list)
    local_mission: bool = False  # waypoints in local metres: positions from LOCAL_POSITION_NED, as the bridge flies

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


def build_guidance(opts: ReplayOptions, setup: LogSetup) -> GuidanceSetup:
    """The guidance replay runs: mission, obstacles, gains and airframe from the options and the log."""
    from ...formats.airframes import builtin_airframe, load_airframe
    from ...formats.fences import fence_from_items
    from ...formats.missions import geo_mission_from_items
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
    if text == "log":
        if not setup.mission_items:
            raise InputError("--mission log", f"{opts.log} holds no complete mission (MISSION_ITEM_INT / CMD)")
        geo = geo_mission_from_items(setup.mission_items, home=home, first_is_home=setup.autopilot != "px4",
                                     source=f"{opts.log.name} mission")  # fmt: skip
        notes.extend(geo.notes)
        mission = geo.to_mission(origin if origin is not None else geo.home, opts.acceptance_radius_m)
        source = f"log ({len(setup.mission_items)} items)"
        local = setup.positions == "LOCAL"  # the bridge flew it on LOCAL_POSITION_NED (its flight note says so)
    elif text is not None:
        spec = resolve_mission(text, airframe=opts.airframe, acceptance_radius_m=opts.acceptance_radius_m)
        notes.extend(spec.notes)
        source, local = spec.source, spec.local_frame
        if spec.scenario is not None:
            obstacles, gains, airframe = spec.scenario.obstacles, spec.scenario.gains, spec.scenario.airframe
        if spec.geo is not None and origin is None and spec.geo.home is None:
            raise InputError(text, "the log has no GPS_GLOBAL_ORIGIN or HOME_POSITION to place the mission")
        mission = spec.place(origin)
    if opts.obstacles == "log" or (opts.obstacles is None and text == "log" and setup.fence_items):
        if setup.fence_items is None:
            raise InputError("--obstacles log", f"{opts.log} holds no complete fence (MISSION_ITEM_INT, type FENCE)")
        if origin is None:
            raise InputError("--obstacles log", "the log has no GPS_GLOBAL_ORIGIN or HOME_POSITION to place the fence")
        fence = fence_from_items(setup.fence_items, f"{opts.log.name} fence")
        obstacles = fence.obstacles(origin, home)
        notes.append(f"obstacles: the log's fence ({len(fence.zones)} zone{'' if len(fence.zones) == 1 else 's'})")
    elif opts.obstacles is not None:
        obstacles = resolve_obstacles(opts.obstacles).place(origin, home)
    if opts.gains is not None:
        gains = load_gains(opts.gains, gains)
    guidance = Guidance(airframe, gains, mission, obstacles) if mission is not None else None
    return GuidanceSetup(airframe, gains, guidance, source, notes, local)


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
