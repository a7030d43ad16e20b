"""The log driver: a flight log in, the guidance decisions and pictures out (``apf-mav replay``).

Replay reconstructs the state series the guidance core consumes from a log and runs the same
:class:`~apf_mav.core.guidance.Guidance` over it, open loop, beside the command the log holds.

tlog (``.tlog``; ours from ``fly``/``sitl``, a ground station's, ArduPilot's or PX4's tools')
    The state is rebuilt by the bridge's own :class:`~apf_mav.mavlink.link.Telemetry` from the incoming
    messages in log order (everything not sent by our component, ``--compid``, 191), with the
    local origin the bridge used: the vehicle's GPS_GLOBAL_ORIGIN (else HOME_POSITION) known at
    the first command. When do we step?

    * the log has SET_ATTITUDE_TARGET from our component (our own log): once per such command
      sent in GUIDED/OFFBOARD, with the telemetry received before it fed through the bridge's own
      :class:`apf_mav.mavlink.link.Observer` (its Kalman filter included) exactly as the bridge did,
      so the waypoint index evolves as in flight and the replayed command equals the flown one
      (``commands.exact_float32`` in the summary counts packets whose q and thrust match bit for
      bit after float32 rounding; ``time_aligned`` those whose time_boot_ms is the estimate's);
    * any other log: on each new position message, at most ``--rate`` per vehicle second
      (:class:`apf_mav.mavlink.link.CommandClock`, the bridge's rule), with the state predicted by the
      bridge's Kalman filter (:class:`apf_mav.mavlink.link.Observer`) to the newest ATTITUDE when the
      position stream is the slower one.

    The log's command is the SET_ATTITUDE_TARGET sent, else the autopilot's ATTITUDE_TARGET, else
    its NAV_CONTROLLER_OUTPUT (nav_roll, nav_pitch; thrust from VFR_HUD throttle), the newest
    within one second.

DataFlash (``.bin``, ArduPilot)
    Position from POS about the EKF origin (ORGN, else home, else the first POS), NED velocity
    from NKF1/XKF1 (else GPS speed, course and VZ), attitude from ATT, airspeed from CTUN.As,
    ARSP or ASPD (else GPS ground speed, noted), the log's command from CTUN (NavRoll, NavPitch,
    ThrOut/ThO); a step on each POS, at most ``--rate`` per second.

Missions: ``--mission log`` takes the mission from the log (MISSION_ITEM_INT / MISSION_ITEM
seen in the log, DataFlash CMD); a file (``.plan``, ``.waypoints``), a scenario TOML or a built-in
scenario name as for ``apf-mav fly`` (a scenario also brings its obstacles, gains and airframe).
Without ``--mission``, the log's mission when it has one; with none, the state and the log's
commands are written without apf-mav's.

Outputs in ``--out``: ``replay.csv`` (:data:`COLUMNS`), ``summary.json``; with ``--plot`` the
paper's figures with the logged commands overlaid; with ``--refly`` a closed-loop flight from the
logged start state (see :func:`refly`) in ``refly/``.

Nothing heavy is imported at module import: pymavlink, matplotlib and tqdm only in functions.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.airframe import Airframe
from ..core.field import Obstacle
from ..core.frames import alt_from_down, quaternion_to_euler, thrust_fraction, wrap_pi
from ..core.gains import Gains
from ..core.guidance import Guidance
from ..core.mission import Mission
from ..core.types import Command, GuidanceState, TrajectoryRow, VehicleEstimate
from ..errors import InputError

COLUMNS = (
    "t_s",
    "north_m",
    "east_m",
    "alt_m",
    "heading_rad",
    "speed_mps",
    "gamma_rad",
    "bank_rad",
    "bank_cmd_rad",
    "gamma_cmd_rad",
    "thrust_cmd",
    "pitch_cmd_rad",
    "heading_cmd_rad",
    "speed_cmd_mps",
    "wp_index",
    "log_bank_cmd_rad",
    "log_pitch_cmd_rad",
    "log_thrust_cmd",
    "log_cmd_source",
    "mode",
)
COL = {name: i for i, name in enumerate(COLUMNS)}

MAV_COMP_ID_ONBOARD_COMPUTER = 191
LOG_COMMAND_MAX_AGE_S = 1.0  # an autopilot demand older than this is not the demand of the step
PREDICT_MAX_S = 1.0  # the position is carried forward along the velocity over at most this long
PROGRESS_MIN_BYTES = 2_000_000  # smaller logs need no progress bar

# tlog message ids used by replay (ardupilotmega dialect)
ID_HEARTBEAT = 0
ID_ATTITUDE = 30
ID_LOCAL_POSITION_NED = 32
ID_GLOBAL_POSITION_INT = 33
ID_MISSION_ITEM = 39
ID_MISSION_COUNT = 44
ID_GPS_GLOBAL_ORIGIN = 49
ID_NAV_CONTROLLER_OUTPUT = 62
ID_MISSION_ITEM_INT = 73
ID_VFR_HUD = 74
ID_SET_ATTITUDE_TARGET = 82
ID_ATTITUDE_TARGET = 83
ID_HOME_POSITION = 242
TELEMETRY_IDS = frozenset({ID_HEARTBEAT, ID_ATTITUDE, ID_LOCAL_POSITION_NED, ID_GLOBAL_POSITION_INT, ID_VFR_HUD,
                           ID_GPS_GLOBAL_ORIGIN, ID_HOME_POSITION})  # fmt: skip
REPLAY_IDS = TELEMETRY_IDS | {ID_SET_ATTITUDE_TARGET, ID_ATTITUDE_TARGET, ID_NAV_CONTROLLER_OUTPUT}
SETUP_IDS = frozenset({ID_HEARTBEAT, ID_GPS_GLOBAL_ORIGIN, ID_HOME_POSITION, ID_SET_ATTITUDE_TARGET,
                       ID_MISSION_COUNT, ID_MISSION_ITEM, ID_MISSION_ITEM_INT})  # fmt: skip
POSITION_IDS = (ID_LOCAL_POSITION_NED, ID_GLOBAL_POSITION_INT)


# ------------------------------------------------------------------------------------------ shared rule


# the bridge's rule for when a command is computed lives in apf_mav.mavlink.link.CommandClock; replay imports it


# ------------------------------------------------------------------------------------------ set-up


@dataclass
class ReplayOptions:
    """What to replay and with which guidance (the command line's options)."""

    log: Path
    mission: str | None = None  # None: the log's mission, if any; "log"; a file; a scenario
    obstacles: str | None = None
    airframe: str | None = None
    gains: str | None = None  # a TOML file with a [gains] table (a scenario file works)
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
    mission_items: list[Any] | None = None  # MissionItem, complete, in seq order
    mission_items_t_s: float | None = None
    own_commands: int = 0


@dataclass
class GuidanceSetup:
    airframe: Airframe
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


def _load_gains(path: str, base: Gains) -> Gains:
    from ..core.gains import gains_from_mapping
    from ..formats.files import load_toml

    data = load_toml(Path(path))
    table = data.get("gains", data)
    if not isinstance(table, dict):
        raise InputError(f"{path} gains", f"must be a table, got {table!r}")
    return gains_from_mapping(table, f"{path} [gains]", base)


def build_guidance(opts: ReplayOptions, setup: LogSetup) -> GuidanceSetup:
    """The guidance replay runs: mission, obstacles, gains and airframe from the options and the log."""
    from ..core.geo import GeoOrigin
    from ..formats.airframes import builtin_airframe, load_airframe
    from ..formats.scenario import BUILTIN_SCENARIOS, load_scenario

    airframe = load_airframe(opts.airframe) if opts.airframe else builtin_airframe()
    gains = Gains()
    obstacles: tuple[Obstacle, ...] = ()
    notes: list[str] = []
    origin = GeoOrigin(*setup.origin) if setup.origin is not None else None
    home = GeoOrigin(*setup.home) if setup.home is not None else origin
    mission: Mission | None = None
    spec = opts.mission
    if spec is None:
        spec = "log" if setup.mission_items else None
        if spec is None:
            notes.append("no mission in the log and no --mission: apf-mav's commands are not computed")
    source = spec or "none"
    local = False
    if spec == "log":
        if not setup.mission_items:
            raise InputError("--mission log", f"{opts.log} holds no complete mission (MISSION_ITEM_INT / CMD)")
        from ..formats.missionfiles import geo_mission_from_items

        geo = geo_mission_from_items(setup.mission_items, home=home, first_is_home=setup.autopilot != "px4",
                                     source=f"{opts.log.name} mission")  # fmt: skip
        notes.extend(geo.notes)
        mission = geo.to_mission(origin if origin is not None else geo.home)
        source = f"log ({len(setup.mission_items)} items)"
    elif spec is not None and (spec in BUILTIN_SCENARIOS or spec.endswith(".toml")):
        sc = load_scenario(spec, airframe=opts.airframe)
        mission, obstacles, gains, airframe = sc.mission, sc.obstacles, sc.gains, sc.airframe
        source = f"scenario {sc.name}"
        local = True
    elif spec is not None:
        from ..formats.missionfiles import read_mission

        read = read_mission(spec)
        notes.extend(read.notes)
        local = not hasattr(read, "home")  # a LocalMission
        if origin is None and getattr(read, "home", None) is None and hasattr(read, "home"):
            raise InputError(spec, "the log has no GPS_GLOBAL_ORIGIN or HOME_POSITION to place the mission")
        mission = read.to_mission(origin)
    if opts.obstacles is not None:
        from ..formats.missionfiles import read_obstacles

        obstacles = read_obstacles(opts.obstacles, origin, home)
    if opts.gains is not None:
        gains = _load_gains(opts.gains, gains)
    guidance = Guidance(airframe, gains, mission, obstacles) if mission is not None else None
    return GuidanceSetup(airframe, gains, guidance, source, notes, local)


# ------------------------------------------------------------------------------------------ results


@dataclass
class ReplayResult:
    rows: list[tuple[Any, ...]]
    summary: dict[str, Any]
    setup: GuidanceSetup
    start: VehicleEstimate | None  # the first replayed state


class _Diffs:
    """Differences between apf-mav's command and the log's, per axis."""

    def __init__(self) -> None:
        self.n = 0
        self.sq = {"bank_rad": 0.0, "pitch_rad": 0.0, "thrust": 0.0}
        self.mx = {"bank_rad": 0.0, "pitch_rad": 0.0, "thrust": 0.0}
        self.counts = {"bank_rad": 0, "pitch_rad": 0, "thrust": 0}

    def add(self, key: str, ours: float | None, theirs: float | None) -> None:
        if ours is None or theirs is None:
            return
        d = abs(wrap_pi(ours - theirs)) if key != "thrust" else abs(ours - theirs)
        self.counts[key] += 1
        self.sq[key] += d * d
        self.mx[key] = max(self.mx[key], d)

    def report(self) -> dict[str, Any]:
        return {
            k: {"compared": self.counts[k], "max_abs_diff": self.mx[k] if self.counts[k] else None,
                "rms_diff": math.sqrt(self.sq[k] / self.counts[k]) if self.counts[k] else None}
            for k in self.sq
        }  # fmt: skip


def _progress_bar(opts: ReplayOptions, total: int) -> tuple[Callable[[int], None] | None, Any]:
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


def _cmd_fields(
    cmd: Command | None, gs: GuidanceState | None, airframe: Airframe
) -> tuple[float | None, float | None, float | None, float | None, float | None, float | None, int | None]:
    if cmd is None:
        return (None,) * 7
    return (cmd.bank_rad, cmd.gamma_rad, thrust_fraction(cmd.thrust_n, airframe.thrust_max_n),
            cmd.gamma_rad + airframe.pitch_offset_rad, cmd.heading_rad, cmd.speed_mps,
            gs.wp_index if gs is not None else None)  # fmt: skip


def _row(
    est: VehicleEstimate, cmd_fields: tuple[Any, ...], log_cmd: tuple[float | None, float | None, float | None, str],
    mode: str,
) -> tuple[Any, ...]:  # fmt: skip
    return (est.t_s, est.north_m, est.east_m, alt_from_down(est.down_m), est.heading_rad, est.airspeed_mps,
            est.gamma_rad, est.bank_rad, *cmd_fields, *log_cmd, mode)  # fmt: skip


# ------------------------------------------------------------------------------------------ tlog


def scan_tlog_setup(opts: ReplayOptions, index: Any = None) -> LogSetup:
    """First look at a tlog: the vehicle, its origin and home, its mission, whether we commanded it.

    ``index``: a :class:`apf_mav.formats.logs.TlogIndex` of the log holding at least :data:`SETUP_IDS`.
    """
    from ..formats.logs import index_tlog, iter_index
    from ..formats.missionfiles import MissionItem
    from ..mavlink.link import Telemetry

    tel = Telemetry()
    setup = LogSetup()
    if index is None:
        index = index_tlog(opts.log, SETUP_IDS)
    items: dict[int, Any] = {}
    count: int | None = None
    complete: list[tuple[float, list[Any]]] = []
    first_cmd_origin: tuple[Any, Any] | None = None
    for t, msg in iter_index(index, SETUP_IDS):
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            if msg.get_srcComponent() == opts.compid:
                setup.own_commands += 1
                if first_cmd_origin is None:
                    first_cmd_origin = (tel.origin, tel.home)
            continue
        if kind in ("HEARTBEAT", "GPS_GLOBAL_ORIGIN", "HOME_POSITION"):
            tel.update(msg, t)
            continue
        if getattr(msg, "mission_type", 0) != 0:
            continue  # fence and rally points
        if kind == "MISSION_COUNT":
            count, items = msg.count, {}
        elif count is not None and msg.seq < count:
            if kind == "MISSION_ITEM":
                x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
            else:
                x, y = msg.x, msg.y
            items[msg.seq] = MissionItem(msg.seq, msg.frame, msg.command, x, y, float(msg.z))
            if len(items) == count:
                complete.append((t, [items[i] for i in range(count)]))
                count, items = None, {}
    setup.autopilot = tel.autopilot
    origin, home = first_cmd_origin if first_cmd_origin is not None else (tel.origin, tel.home)
    origin_source = "GPS_GLOBAL_ORIGIN"
    if origin is None:
        origin, origin_source = home, "HOME_POSITION"
    if origin is None:
        origin, origin_source = tel.origin or tel.home, "GPS_GLOBAL_ORIGIN" if tel.origin else "HOME_POSITION"
    setup.origin = origin
    setup.origin_source = origin_source if origin is not None else "none (LOCAL_POSITION_NED as it is)"
    setup.home = home or tel.home
    if complete:
        setup.mission_items_t_s, setup.mission_items = complete[0]
        if len(complete) > 1 and any(c[1] != complete[0][1] for c in complete[1:]):
            setup.mission_items_t_s, setup.mission_items = complete[-1] if setup.own_commands else complete[0]
    return setup


class _LogCommand:
    """The newest command the log holds, from the best source that is fresh."""

    def __init__(self) -> None:
        self.sat: tuple[float, float, float, float] | None = None  # unix_t, roll, pitch, thrust
        self.att_target: tuple[float, float, float, float] | None = None
        self.nav: tuple[float, float, float] | None = None  # unix_t, roll, pitch
        self.throttle: tuple[float, float] | None = None  # unix_t, 0..1

    def current(self, now: float) -> tuple[float | None, float | None, float | None, str]:
        for name, rec in (("SET_ATTITUDE_TARGET", self.sat), ("ATTITUDE_TARGET", self.att_target)):
            if rec is not None and now - rec[0] <= LOG_COMMAND_MAX_AGE_S:
                return rec[1], rec[2], rec[3], name
        if self.nav is not None and now - self.nav[0] <= LOG_COMMAND_MAX_AGE_S:
            thr = self.throttle[1] if self.throttle is not None and now - self.throttle[0] <= 1.0 else None
            return self.nav[1], self.nav[2], thr, "NAV_CONTROLLER_OUTPUT" + ("+VFR_HUD" if thr is not None else "")
        return None, None, None, ""


def _euler_of_q(q: Sequence[float]) -> tuple[float, float]:
    roll, pitch, _ = quaternion_to_euler((q[0], q[1], q[2], q[3]))
    return roll, pitch


def replay_tlog(opts: ReplayOptions) -> ReplayResult:
    """Replay a tlog (see the module docstring); raises InputError for a log that cannot be replayed."""
    from ..formats.logs import ReadStats

    wall0 = time.perf_counter()
    stats = ReadStats(str(opts.log))
    size = opts.log.stat().st_size
    progress, bar = _progress_bar(opts, 2 * size)  # framing the log, then stepping through it
    try:
        return _replay_tlog(opts, stats, size, progress, wall0)
    finally:
        if bar is not None:
            bar.close()


def _replay_tlog(
    opts: ReplayOptions, stats: Any, size: int, progress: Callable[[int], None] | None, wall0: float
) -> ReplayResult:
    from ..core.geo import GeoOrigin
    from ..formats.logs import index_tlog, iter_index, pack_f32
    from ..mavlink.link import CommandClock, Observer, attitude_target
    from ..mavlink.modes import guided_mode

    index = index_tlog(opts.log, SETUP_IDS | REPLAY_IDS, stats, progress)
    setup = scan_tlog_setup(opts, index)
    gsetup = build_guidance(opts, setup)
    af = gsetup.airframe
    own = opts.steps == "commands" or (opts.steps == "auto" and setup.own_commands > 0)
    # the bridge flies a geodetic mission in GLOBAL_POSITION_INT about the origin, a local one in LOCAL_POSITION_NED
    origin = GeoOrigin(*setup.origin) if setup.origin is not None and not gsetup.local_mission else None
    autopilot = setup.autopilot or "ardupilot"
    guided = guided_mode(autopilot)  # type: ignore[arg-type]
    g = gsetup.guidance
    gs = g.initial_state() if g is not None else None
    # the bridge's own path from messages to estimates (Telemetry + Kalman filter), fed in log order
    obs = Observer(geodetic=not gsetup.local_mission, use_filter=opts.estimator)
    if origin is not None and setup.origin_source != "GPS_GLOBAL_ORIGIN":
        obs.set_origin(origin)  # the bridge fell back to HOME_POSITION; it set it before flying
    tel = obs.tel
    clock = CommandClock(opts.rate_hz)
    logcmd = _LogCommand()
    diffs = _Diffs()
    rows: list[tuple[Any, ...]] = []
    append = rows.append
    modes: list[dict[str, Any]] = []
    exact = aligned = holds = own_seen = resent = 0
    last_own_ms: int | None = None
    compid = opts.compid
    start: VehicleEstimate | None = None
    last_att_t = -math.inf
    step_progress = (lambda pos: progress(size + pos)) if progress is not None else None  # noqa: E731
    for t, msg in iter_index(index, REPLAY_IDS, stats, step_progress):
        kind = msg.get_type()
        if msg.get_srcComponent() == compid:
            if kind != "SET_ATTITUDE_TARGET":
                continue
            own_seen += 1
            roll, pitch = _euler_of_q(msg.q)
            logcmd.sat = (t, roll, pitch, msg.thrust)
            if not own:
                continue
            if tel.mode != guided:
                holds += 1  # a setpoint sent before GUIDED/OFFBOARD (PX4's proof of life), not a guidance step
                continue
            if msg.time_boot_ms == last_own_ms:
                resent += 1  # the same command again (a lockstep answer the plant asked for twice)
                continue
            last_own_ms = msg.time_boot_ms
            # the estimate at the command's own time: the fix it was made on, or the filter's prediction
            # across a telemetry gap (to the millisecond the command carries)
            est = obs.estimate(msg.time_boot_ms / 1000.0)
            if est is None:
                continue
            cmd = None
            if g is not None and gs is not None:
                cmd, gs = g.step(gs, est)
                _, q, thrust = attitude_target(cmd, af, autopilot, est.heading_rad)  # type: ignore[arg-type]
                if all(pack_f32(a) == b for a, b in zip(q, msg.q)) and pack_f32(thrust) == msg.thrust:
                    exact += 1
            if (int(round(est.t_s * 1000.0)) & 0xFFFFFFFF) == msg.time_boot_ms:
                aligned += 1
            start = start or est
            fields = _cmd_fields(cmd, gs, af)
            log_fields = (roll, pitch, msg.thrust, "SET_ATTITUDE_TARGET")
            diffs.add("bank_rad", fields[0], roll)
            diffs.add("pitch_rad", fields[3], pitch)
            diffs.add("thrust", fields[2], msg.thrust)
            append(_row(est, fields, log_fields, tel.mode))
            continue
        if kind == "SET_ATTITUDE_TARGET":  # someone else's (a ground station's) setpoint
            roll, pitch = _euler_of_q(msg.q)
            logcmd.sat = (t, roll, pitch, msg.thrust)
            continue
        if kind == "ATTITUDE_TARGET":
            if msg.type_mask & 128 == 0:
                roll, pitch = _euler_of_q(msg.q)
                logcmd.att_target = (t, roll, pitch, msg.thrust)
            continue
        if kind == "NAV_CONTROLLER_OUTPUT":
            logcmd.nav = (t, math.radians(msg.nav_roll), math.radians(msg.nav_pitch))
            continue
        prev_mode = tel.mode
        obs.update(msg, t)
        if kind == "HEARTBEAT":
            if tel.mode != prev_mode or not modes:
                if tel.heartbeat_rx_s == t:
                    modes.append({"mode": tel.mode, "unix_time_s": t})
            continue
        if kind == "VFR_HUD":
            logcmd.throttle = (t, msg.throttle / 100.0)
            continue
        if kind == "ATTITUDE":
            last_att_t = msg.time_boot_ms / 1000.0
            continue
        if own or kind != tel.position_message(origin):
            continue
        est = obs.estimate()
        if not clock.due(est):
            continue
        assert est is not None
        clock.fired(est)
        if obs.kf is not None and 0.0 < last_att_t - est.t_s <= PREDICT_MAX_S:
            est = obs.estimate(last_att_t)  # the filter's prediction to the newest attitude
        else:
            est = _carried_forward(est, tel, origin, last_att_t)
        cmd = None
        if g is not None and gs is not None:
            cmd, gs = g.step(gs, est)
        start = start or est
        fields = _cmd_fields(cmd, gs, af)
        log_fields = logcmd.current(t)
        diffs.add("bank_rad", fields[0], log_fields[0])
        diffs.add("pitch_rad", fields[3], log_fields[1])
        diffs.add("thrust", fields[2], log_fields[2])
        append(_row(est, fields, log_fields, tel.mode))
    wall = time.perf_counter() - wall0
    if not any(stats.counts_by_id.get(i) for i in POSITION_IDS):
        raise InputError(str(opts.log), "no position messages (LOCAL_POSITION_NED or GLOBAL_POSITION_INT): "
                         f"nothing to replay ({stats.records} messages read)")  # fmt: skip
    if not rows:
        raise InputError(str(opts.log), "no complete vehicle state (position + ATTITUDE + VFR_HUD from one vehicle): "
                         "nothing to replay")  # fmt: skip
    summary = _summary(opts, "tlog", stats, rows, wall, modes, gsetup, diffs)
    summary["origin"] = _origin_report(setup.origin, setup.origin_source)
    summary["autopilot"] = setup.autopilot
    pos_kind = obs.position_kind
    summary["steps_from"] = (f"logged SET_ATTITUDE_TARGET from component {compid} in {guided}" if own
                             else f"position messages ({pos_kind}), at most {opts.rate_hz:g} Hz")  # fmt: skip
    if own:
        summary["commands"]["exact_float32"] = {"matches": exact, "of": len(rows) if g is not None else 0}
        summary["commands"]["time_aligned"] = {"matches": aligned, "of": len(rows)}
        summary["commands"]["setpoints_outside_guided"] = holds
        summary["commands"]["resent"] = resent  # repeats of a command already stepped (same time_boot_ms)
    summary["commands"]["own_set_attitude_target"] = own_seen
    return ReplayResult(rows, summary, gsetup, start)


def _carried_forward(est: VehicleEstimate, tel: Any, origin: Any, att_t: float) -> VehicleEstimate:
    """The estimate with its position moved along the NED velocity to the newest ATTITUDE time, when newer."""
    dt = att_t - est.t_s
    if not 0.0 < dt <= PREDICT_MAX_S:
        return est
    vel = tel.global_pos if tel.position_message(origin) == "GLOBAL_POSITION_INT" else tel.local
    if vel is None:
        return est
    vn, ve, vd = vel[4], vel[5], vel[6]
    return est._replace(t_s=att_t, north_m=est.north_m + vn * dt, east_m=est.east_m + ve * dt,
                        down_m=est.down_m + vd * dt)  # fmt: skip


def _origin_report(origin: tuple[float, float, float] | None, source: str) -> dict[str, Any] | None:
    if origin is None:
        return {"source": source}
    return {"lat_deg": origin[0], "lon_deg": origin[1], "alt_m": origin[2], "source": source}


def _summary(
    opts: ReplayOptions, fmt: str, stats: Any, rows: list[tuple[Any, ...]], wall_s: float,
    modes: list[dict[str, Any]], gsetup: GuidanceSetup, diffs: _Diffs,
) -> dict[str, Any]:  # fmt: skip
    t0, t1 = rows[0][COL["t_s"]], rows[-1][COL["t_s"]]
    span = None
    if stats.first_unix_s is not None and stats.last_unix_s is not None:
        span = stats.last_unix_s - stats.first_unix_s
    wp = [r[COL["wp_index"]] for r in rows if r[COL["wp_index"]] is not None]
    sources: dict[str, int] = {}
    for r in rows:
        s = r[COL["log_cmd_source"]] or "none"
        sources[s] = sources.get(s, 0) + 1
    commands = diffs.report()
    commands["log_command_sources"] = sources
    mission = gsetup.mission
    return {
        "log": str(opts.log),
        "format": fmt,
        "duration_s": t1 - t0,
        "log_time_span_s": span,
        "vehicle_time_s": {"first": t0, "last": t1},
        "modes_seen": modes,
        "message_counts": stats.message_counts(),
        "messages_total": stats.records,
        "messages_decoded": stats.decoded,
        "skipped": stats.skipped(),
        "replay_wall_s": wall_s,
        "messages_per_s": stats.records / wall_s if wall_s > 0 else None,
        "steps": len(rows),
        "mission": {
            "source": gsetup.mission_source,
            "waypoints": len(mission) if mission is not None else 0,
            "waypoints_ned": [list(w) for w in mission.waypoints_ned] if mission is not None else [],
            "acceptance_radius_m": mission.acceptance_radius_m if mission is not None else None,
            "waypoints_reached_in_replay": max(wp) if wp else None,
        },
        "obstacles": [{"name": o.name, "shape": o.shape} for o in gsetup.obstacles],
        "airframe": gsetup.airframe.name,
        "gains": gsetup.gains.to_dict(),
        "commands": commands,
        "notes": list(gsetup.notes),
    }


# ------------------------------------------------------------------------------------------ DataFlash

DF_TYPES = ("ATT", "POS", "GPS", "CTUN", "NKF1", "XKF1", "ARSP", "ASPD", "MODE", "ORGN", "CMD")


def scan_dataflash_setup(opts: ReplayOptions) -> LogSetup:
    from ..formats.logs import read_dataflash
    from ..formats.missionfiles import MissionItem

    setup = LogSetup(autopilot="ardupilot")
    cmds: dict[int, Any] = {}
    total: int | None = None
    first_pos: tuple[float, float, float] | None = None
    for m in read_dataflash(opts.log, ("ORGN", "CMD", "POS")):
        kind = m.get_type()
        if kind == "ORGN":
            where = (m.Lat, m.Lng, m.Alt)
            if m.Type == 0 and setup.origin is None:
                setup.origin = where
            elif m.Type == 1 and setup.home is None:
                setup.home = where
        elif kind == "CMD":
            if total != m.CTot:
                total, cmds = m.CTot, {}
            frame = getattr(m, "Frame", None)
            if frame is None:
                frame = 0 if m.CNum == 0 else 3  # older logs do not say; ArduPilot's usual frames
            cmds[m.CNum] = MissionItem(m.CNum, int(frame), m.CId, int(round(m.Lat * 1e7)), int(round(m.Lng * 1e7)),
                                       float(m.Alt))  # fmt: skip
            if total and len(cmds) == total and setup.mission_items is None:
                setup.mission_items = [cmds[i] for i in range(total)]
        elif kind == "POS" and first_pos is None:
            first_pos = (m.Lat, m.Lng, m.Alt)
    setup.origin_source = "ORGN (EKF origin)"
    if setup.origin is None and setup.home is not None:
        setup.origin, setup.origin_source = setup.home, "ORGN (home)"
    if setup.origin is None and setup.mission_items and (setup.mission_items[0].x, setup.mission_items[0].y) != (0, 0):
        it = setup.mission_items[0]
        setup.origin, setup.origin_source = (it.x * 1e-7, it.y * 1e-7, it.z), "CMD 0 (home)"
    if setup.origin is None and first_pos is not None:
        setup.origin, setup.origin_source = first_pos, "first POS"
    return setup


def replay_dataflash(opts: ReplayOptions) -> ReplayResult:
    from ..core.geo import GeoOrigin, geodetic_to_ned
    from ..formats.logs import ReadStats, read_dataflash
    from ..mavlink.modes import mode_name

    wall0 = time.perf_counter()
    setup = scan_dataflash_setup(opts)
    gsetup = build_guidance(opts, setup)
    af = gsetup.airframe
    g = gsetup.guidance
    gs = g.initial_state() if g is not None else None
    origin = GeoOrigin(*setup.origin) if setup.origin is not None else None
    stats = ReadStats(str(opts.log))
    from ..mavlink.link import CommandClock

    clock = CommandClock(opts.rate_hz)
    diffs = _Diffs()
    rows: list[tuple[Any, ...]] = []
    modes: list[dict[str, Any]] = []
    mode = "UNKNOWN"
    att: tuple[float, float, float, float] | None = None  # t, roll, pitch, yaw (rad)
    vel: tuple[float, float, float, float] | None = None  # t, vn, ve, vd
    ekf_vel = False
    airspeed: float | None = None
    airspeed_src = ""
    gps_speed: float | None = None
    ctun: tuple[float, float, float | None, float] | None = None  # roll, pitch, thrust, t
    start: VehicleEstimate | None = None
    notes: list[str] = []
    progress, bar = _progress_bar(opts, opts.log.stat().st_size)
    try:
        for m in read_dataflash(opts.log, DF_TYPES, stats, progress):
            kind = m.get_type()
            t = m.TimeUS * 1e-6 if hasattr(m, "TimeUS") else None
            if t is None:
                continue
            if kind == "ATT":
                att = (t, math.radians(m.Roll), math.radians(m.Pitch), wrap_pi(math.radians(m.Yaw)))
            elif kind in ("NKF1", "XKF1") and getattr(m, "C", 0) == 0:
                vel, ekf_vel = (t, m.VN, m.VE, m.VD), True
            elif kind == "GPS":
                gps_speed = m.Spd
                if not ekf_vel:
                    crs = math.radians(m.GCrs)
                    vel = (t, m.Spd * math.cos(crs), m.Spd * math.sin(crs), m.VZ)
            elif kind == "CTUN":
                thr = getattr(m, "ThrOut", getattr(m, "ThO", None))
                ctun = (math.radians(m.NavRoll), math.radians(m.NavPitch), thr / 100.0 if thr is not None else None, t)
                if getattr(m, "As", None) is not None:
                    airspeed, airspeed_src = m.As, "CTUN.As"
            elif kind in ("ARSP", "ASPD") and getattr(m, "I", 0) == 0:
                airspeed, airspeed_src = m.Airspeed, kind
            elif kind == "MODE":
                mode = mode_name("ardupilot", m.ModeNum)
                modes.append({"mode": mode, "vehicle_time_s": t})
            elif kind == "POS":
                if origin is None or att is None:
                    continue
                speed = airspeed if airspeed is not None else gps_speed
                if speed is None:
                    continue
                north, east, down = geodetic_to_ned(m.Lat, m.Lng, m.Alt, origin)
                gamma = 0.0
                if vel is not None:
                    gamma = math.atan2(-vel[3], math.hypot(vel[1], vel[2]))
                est = VehicleEstimate(t, north, east, down, att[3], speed, gamma, att[1])
                if not clock.due(est):
                    continue
                clock.fired(est)
                cmd = None
                if g is not None and gs is not None:
                    cmd, gs = g.step(gs, est)
                start = start or est
                fields = _cmd_fields(cmd, gs, af)
                log_fields: tuple[float | None, float | None, float | None, str] = (None, None, None, "")
                if ctun is not None and t - ctun[3] <= LOG_COMMAND_MAX_AGE_S:
                    log_fields = (ctun[0], ctun[1], ctun[2], "CTUN")
                diffs.add("bank_rad", fields[0], log_fields[0])
                diffs.add("pitch_rad", fields[3], log_fields[1])
                diffs.add("thrust", fields[2], log_fields[2])
                rows.append(_row(est, fields, log_fields, mode))
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall0
    counts = stats.counts_by_name
    if not counts.get("POS"):
        raise InputError(str(opts.log), f"no position messages (POS): nothing to replay ({stats.records} read)")
    if not rows:
        raise InputError(str(opts.log), "no complete vehicle state (POS + ATT + airspeed or GPS): nothing to replay")
    if not airspeed_src:
        notes.append("no airspeed in the log (CTUN.As, ARSP): the GPS ground speed stands in for it")
    if not ekf_vel:
        notes.append("no EKF velocity (NKF1/XKF1): flight-path angle from GPS VZ and ground speed")
    summary = _summary(opts, "dataflash", stats, rows, wall, modes, gsetup, diffs)
    summary["origin"] = _origin_report(setup.origin, setup.origin_source)
    summary["autopilot"] = "ardupilot"
    summary["steps_from"] = f"POS messages, at most {opts.rate_hz:g} Hz"
    summary["notes"].extend(notes)
    summary["log_time_span_s"] = summary["duration_s"]
    return ReplayResult(rows, summary, gsetup, start)


# ------------------------------------------------------------------------------------------ driver


def replay(opts: ReplayOptions) -> ReplayResult:
    """Replay a tlog or a DataFlash log (told apart by their first bytes)."""
    from ..formats.logs import log_format

    if not (0.5 <= opts.rate_hz <= 200.0):
        raise InputError("--rate", f"must be within 0.5..200 Hz, got {opts.rate_hz!r}")
    fmt = log_format(opts.log)
    return replay_dataflash(opts) if fmt == "dataflash" else replay_tlog(opts)


def write_csv(path: Path, rows: Sequence[tuple[Any, ...]]) -> None:
    """``replay.csv``: :data:`COLUMNS`, floats in full precision, empty where there is no value."""
    import csv

    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")  # floats as repr (round-trip), None as empty
        w.writerow(COLUMNS)
        w.writerows(rows)


def read_csv(path: Path) -> list[dict[str, str]]:
    import csv

    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def write_outputs(result: ReplayResult, out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "replay.csv", result.rows)
    with open(out_dir / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(result.summary, fh, indent=2)
        fh.write("\n")


def trajectory_rows(result: ReplayResult) -> list[TrajectoryRow]:
    """The replay as rows of :data:`apf_mav.formats.trajectory.COLUMNS` (NaN where missing), for the plots."""
    af = result.setup.airframe
    nan = math.nan
    out = []
    for r in result.rows:

        def f(name: str, r: tuple[Any, ...] = r) -> float:
            v = r[COL[name]]
            return nan if v is None else float(v)

        thrust_log = f("log_thrust_cmd") * af.thrust_max_n
        cmd_thrust = f("thrust_cmd") * af.thrust_max_n
        load = math.cos(f("gamma_rad")) / math.cos(f("bank_rad"))
        wp = r[COL["wp_index"]]
        out.append(TrajectoryRow(f("t_s"), f("north_m"), f("east_m"), f("alt_m"), f("heading_rad"), f("speed_mps"),
                                 f("gamma_rad"), f("bank_rad"), thrust_log, load, f("gamma_cmd_rad"), f("bank_cmd_rad"),
                                 cmd_thrust, -1 if wp is None else int(wp), f("heading_cmd_rad"), f("speed_cmd_mps"),
                                 nan))  # fmt: skip
    return out


def plot(result: ReplayResult, out_dir: Path) -> list[Path]:
    """The paper's figures of the replay, the logged commands overlaid (pitch less the pitch offset on gamma)."""
    from ..plots import plot_trajectory

    af = result.setup.airframe
    rows = result.rows
    t = COL["t_s"]
    overlays = {
        "bank_cmd_rad": [(r[t], r[COL["log_bank_cmd_rad"]]) for r in rows if r[COL["log_bank_cmd_rad"]] is not None],
        "gamma_cmd_rad": [(r[t], r[COL["log_pitch_cmd_rad"]] - af.pitch_offset_rad) for r in rows
                          if r[COL["log_pitch_cmd_rad"]] is not None],
        "thrust_cmd_n": [(r[t], r[COL["log_thrust_cmd"]] * af.thrust_max_n) for r in rows
                         if r[COL["log_thrust_cmd"]] is not None],
    }  # fmt: skip
    mission = result.setup.mission
    if mission is None:  # the figures want waypoints: the replayed path's end points stand in
        first, last = rows[0], rows[-1]
        pts = tuple((r[COL["north_m"]], r[COL["east_m"]], -r[COL["alt_m"]]) for r in (first, last))
        mission = Mission(pts, 1.0)
    return plot_trajectory(trajectory_rows(result), out_dir, airframe=af, mission=mission,
                           obstacles=result.setup.obstacles, title=f"replay of {Path(result.summary['log']).name}",
                           overlays=overlays)  # fmt: skip


# ------------------------------------------------------------------------------------------ re-fly


def refly(result: ReplayResult, out_dir: Path, duration_s: float | None = None) -> Any:
    """Fly the logged mission again, closed loop, from the first replayed state, into ``out_dir``.

    The flight is ``apf-mav sitl --lockstep``: the bundled plant as a subprocess, started level at
    the logged position, heading and speed, flown over MAVLink by the live bridge with the guidance
    replay used (so ``--gains`` / ``--obstacles`` give the "what if"). Writes what ``apf-mav sitl``
    writes; returns an :class:`apf_mav.drivers.sim.SimResult` of the flight.
    """
    from ..formats.scenario import Scenario, StartState
    from .sim import SimResult
    from .sitl import run_sitl

    g = result.setup.guidance
    if g is None:
        raise InputError("--refly", "needs a mission: give --mission FILE (or a log with its mission)")
    s = result.start
    assert s is not None
    af = result.setup.airframe
    speed = min(max(s.airspeed_mps, af.speed_min_mps), af.speed_max_mps)
    start = StartState(s.north_m, s.east_m, s.down_m, s.heading_rad, speed)  # the plant starts level
    logged = result.summary["duration_s"]
    duration = duration_s if duration_s is not None else max(60.0, 2.0 * logged)
    sc = Scenario(name=f"refly-{Path(result.summary['log']).stem}", airframe=af, gains=g.gains, mission=g.mission,
                  obstacles=g.obstacles, start=start, duration_s=duration, control_rate_hz=25.0)  # fmt: skip
    flown = run_sitl(sc, out_dir, lockstep=True, status=False)
    return SimResult(sc, flown.rows, flown.summary)


# ------------------------------------------------------------------------------------------ command line


def add_replay_parser(subparsers: Any) -> None:
    """``apf-mav replay``: add the subcommand to an argparse sub-parser set (``cmd_replay`` runs it)."""
    p = subparsers.add_parser(
        "replay",
        help="replay a flight log (.tlog, DataFlash .bin) through the guidance core, open loop",
        description="Rebuild the vehicle state from a flight log, run the guidance over it and write "
        "replay.csv (state, apf-mav's command, the log's command) and summary.json.",
    )
    p.add_argument("log", type=Path, metavar="LOG", help="a MAVLink telemetry log (.tlog) or ArduPilot DataFlash .bin")
    p.add_argument("--mission", default=None, metavar="FILE|log",
                   help="'log' (the mission in the log), a .plan / .waypoints file, a scenario TOML or built-in "
                   "scenario name (default: the log's mission if it has one)")  # fmt: skip
    p.add_argument("--obstacles", default=None, metavar="FILE", help="obstacles TOML or GeoJSON")
    p.add_argument("--airframe", default=None, metavar="FILE", help="airframe TOML file (default aerosonde)")
    p.add_argument("--gains", default=None, metavar="FILE", help="gains TOML ([gains] table) for a 'what if'")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output directory (default runs/replay-LOG)")
    p.add_argument("--plot", action="store_true", help="also write the paper's figures with the logged commands")
    p.add_argument("--refly", action="store_true",
                   help="also fly the mission again, closed loop, from the logged start state (DIR/refly)")  # fmt: skip
    p.add_argument("--refly-duration", type=float, default=None, metavar="S",
                   help="re-fly time limit (default twice the logged time, at least 60 s)")  # fmt: skip
    p.add_argument("--steps", choices=("auto", "commands", "positions"), default="auto",
                   help="step at our logged SET_ATTITUDE_TARGETs (commands) or on position messages; "
                   "auto: commands when the log has ours")  # fmt: skip
    p.add_argument(
        "--no-estimator",
        dest="estimator",
        action="store_false",
        help="feed the guidance the raw telemetry, not the Kalman filter's estimate (as flown with it)",
    )
    p.add_argument("--rate", type=float, default=25.0, metavar="HZ",
                   help="most steps per vehicle second on position messages (default 25, the bridge's)")  # fmt: skip
    p.add_argument("--compid", type=int, default=MAV_COMP_ID_ONBOARD_COMPUTER,
                   help="our component id in the log (default 191)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


def cmd_replay(args: argparse.Namespace) -> int:
    """Run ``apf-mav replay``; exit 0, or 2 with one line on stderr for a log or option that is wrong."""
    try:
        return _run(args)
    except InputError as exc:
        print(f"apf-mav: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # matplotlib missing for --plot
        print(f"apf-mav: error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    if args.refly_duration is not None and not (math.isfinite(args.refly_duration) and args.refly_duration > 0):
        raise InputError("--refly-duration", f"must be a positive number of seconds, got {args.refly_duration!r}")
    opts = ReplayOptions(log=args.log, mission=args.mission, obstacles=args.obstacles, airframe=args.airframe,
                         gains=args.gains, compid=args.compid, rate_hz=args.rate, steps=args.steps,
                         estimator=args.estimator,
                         progress=False if args.no_progress or args.quiet else None)  # fmt: skip
    result = replay(opts)
    out_dir = args.out if args.out is not None else Path("runs") / f"replay-{args.log.stem}"
    write_outputs(result, out_dir)
    if args.plot:
        plot(result, out_dir)
    flown = None
    if args.refly:
        flown = refly(result, out_dir / "refly", args.refly_duration)
        if args.plot:
            from ..plots import plot_trajectory

            sc = flown.scenario
            plot_trajectory(flown.rows, out_dir / "refly", airframe=sc.airframe, mission=sc.mission,
                            obstacles=sc.obstacles, title=sc.name)  # fmt: skip
    if not args.quiet:
        _print(result, out_dir, flown)
    return 0


def _print(result: ReplayResult, out_dir: Path, flown: Any) -> None:
    s = result.summary
    sk = s["skipped"]
    damage = ""
    if sk["bytes_skipped"] or sk["crc_errors"] or sk["truncated_tail"]:
        damage = (f"; skipped {sk['bytes_skipped']} damaged bytes ({sk['resyncs']} resyncs), {sk['crc_errors']} bad "
                  f"CRCs{', truncated at the end' if sk['truncated_tail'] else ''}")  # fmt: skip
    print(f"{Path(s['log']).name}: {s['format']}, {s['messages_total']} messages, {s['duration_s']:.1f} s of flight, "
          f"modes {', '.join(dict.fromkeys(m['mode'] for m in s['modes_seen'])) or '-'}{damage}")  # fmt: skip
    print(f"  {s['steps']} steps from {s['steps_from']}; mission: {s['mission']['source']}")
    c = s["commands"]
    if "exact_float32" in c:
        e, a = c["exact_float32"], c["time_aligned"]
        print(f"  replayed = flown (float32): {e['matches']}/{e['of']} commands; time-aligned {a['matches']}/{a['of']}")
    for key, label, scale, unit in (("bank_rad", "bank", 180 / math.pi, "deg"), ("pitch_rad", "pitch", 180 / math.pi,
                                    "deg"), ("thrust", "thrust", 1.0, "")):  # fmt: skip
        d = c[key]
        if d["compared"]:
            print(f"  {label} vs log: max |diff| {d['max_abs_diff'] * scale:.3g}{unit}, rms {d['rms_diff'] * scale:.3g}"
                  f"{unit} over {d['compared']} steps")  # fmt: skip
    for note in s["notes"]:
        print(f"  note: {note}")
    if flown is not None:
        fs = flown.summary
        print(f"  re-fly: {'SUCCESS' if fs['success'] else 'FAILED'} in {fs['flight_time_s']:.1f} s, "
              f"{fs['waypoints_reached']}/{len(fs['waypoints'])} waypoints (in {out_dir / 'refly'})")  # fmt: skip
    mps = s["messages_per_s"]
    print(f"  {mps:,.0f} messages/s ({s['replay_wall_s']:.2f} s); wrote {out_dir}")


def _main(argv: list[str] | None = None) -> int:
    """``apf-mav replay`` on its own (tests, until the main command line has it)."""
    p = argparse.ArgumentParser(prog="apf-mav")
    sub = p.add_subparsers(dest="command", required=True)
    add_replay_parser(sub)
    args = p.parse_args(["replay", *(sys.argv[1:] if argv is None else argv)])
    return cmd_replay(args)


if __name__ == "__main__":
    sys.exit(_main())
