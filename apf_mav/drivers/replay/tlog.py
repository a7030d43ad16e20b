"""Replay of a tlog: the bridge's own path from messages to estimates, the same guidance, open loop.

The state is rebuilt by the bridge's :class:`~apf_mav.drivers.observer.Observer` (telemetry and
Kalman filter) from the incoming records in log order (everything not sent by our component,
``--compid``, 191), with the local origin the bridge used: the vehicle's GPS_GLOBAL_ORIGIN (else
HOME_POSITION) known at the first command. When do we step?

* the log has SET_ATTITUDE_TARGET from our component (our own log): once per such command sent in
  GUIDED/OFFBOARD, with the estimate at the command's own time, so the waypoint index evolves as in
  flight and the replayed command equals the flown one (``commands.exact_float32`` counts packets
  whose q and thrust match bit for bit after float32 rounding; ``time_aligned`` those whose
  time_boot_ms is the estimate's);
* any other log: on each new position message, at most ``--rate`` per vehicle second
  (:class:`~apf_mav.drivers.observer.CommandClock`, the bridge's rule), with the state predicted by
  the filter to the newest ATTITUDE when the position stream is the slower one.

The log's command is the SET_ATTITUDE_TARGET sent, else the autopilot's ATTITUDE_TARGET, else its
NAV_CONTROLLER_OUTPUT (nav_roll, nav_pitch; thrust from VFR_HUD throttle), the newest within a second.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from ...core.frames import quaternion_to_euler
from ...core.geo import GeoOrigin
from ...core.types import VehicleEstimate
from ...errors import InputError
from ...formats.missions import MissionItem
from ...formats.tlog import ReadStats, TlogIndex, index_tlog, iter_index
from ...mavlink.messages import (
    IGNORE_ATTITUDE,
    AdsbVehicle,
    Attitude,
    AttitudeTarget,
    CommandLong,
    GlobalPositionInt,
    GpsGlobalOrigin,
    Heartbeat,
    HomePosition,
    LocalPositionNed,
    MissionCount,
    MissionItemInt,
    NavControllerOutput,
    SetAttitudeTarget,
    Statustext,
    VfrHud,
    f32,
)
from ...mavlink.messages import MSG_ID_MISSION_ITEM as MISSION_ITEM_ID
from ...mavlink.modes import guided_mode
from ...mavlink.setpoints import attitude_target, time_boot_ms
from ..observer import CommandClock, Observer, Telemetry
from ..traffic_table import TRAFFIC_RECORDS, HeardTraffic
from .outputs import Diffs, LogCommand, ReplayRow, make_row, origin_report, summarize
from .setup import (
    LOG_COMMAND_MAX_AGE_S,
    PREDICT_MAX_S,
    LogSetup,
    ReplayOptions,
    ReplayResult,
    build_guidance,
    progress_bar,
)
from .timeline import Timeline

TELEMETRY = (Heartbeat, Attitude, LocalPositionNed, GlobalPositionInt, VfrHud, GpsGlobalOrigin, HomePosition)
REPLAY_IDS = frozenset({r.MSG_ID for r in (*TELEMETRY, SetAttitudeTarget, AttitudeTarget, NavControllerOutput,
                                           AdsbVehicle, Statustext)})  # fmt: skip
SETUP_IDS = frozenset({r.MSG_ID for r in (Heartbeat, GpsGlobalOrigin, HomePosition, SetAttitudeTarget, MissionCount,
                                         MissionItemInt, Statustext, CommandLong)} | {MISSION_ITEM_ID})  # fmt: skip
# (COMMAND_LONG: a bridge's first packet a router sees is its stream request -- the heartbeat before it went to no
# one, a udpin port knowing no peer yet -- so it marks where the session began, before the origin it asks for)
SESSION_GAP_S = 3.0  # own packets resuming after this long of silence: another bridge session (its heartbeat is 1 Hz)
# setup.flight_note's STATUSTEXT
FLIGHT_NOTE = re.compile(r"apf-mav: \d+ wp, \d+ obst, (LOCAL|GLOBAL)(-C)?, t=(\d+)(?: fleet ([0-9.e+]+))?( jit)?")
POSITION_IDS = (LocalPositionNed.MSG_ID, GlobalPositionInt.MSG_ID)


def scan_tlog_setup(opts: ReplayOptions, index: TlogIndex | None = None) -> LogSetup:
    """First look at a tlog: the vehicle, its origin and home, its mission, whether we commanded it.

    ``index``: a :class:`apf_mav.formats.tlog.TlogIndex` of the log holding at least :data:`SETUP_IDS`.
    """
    tel = Telemetry()
    setup = LogSetup()
    if index is None:
        index = index_tlog(opts.log, SETUP_IDS)
    items: dict[int, dict[int, MissionItem]] = {0: {}, 1: {}}  # by mission type: mission, fence
    count: dict[int, int | None] = {0: None, 1: None}
    complete: dict[int, list[tuple[float, list[MissionItem]]]] = {0: [], 1: []}
    first_cmd_origin: tuple[Any, Any] | None = None
    first_cmd_t: float | None = None
    last_own_t = -math.inf
    gaps: list[float] = []  # (logs from before the flight note: a bridge starting is its first packet after a silence)
    notes: list[float] = []
    for t, rec in _of_vehicle(iter_index(index, SETUP_IDS), opts.vehicle):
        kind = type(rec)
        if rec.compid == opts.compid:
            if t - last_own_t >= SESSION_GAP_S:
                gaps.append(t)
            last_own_t = t
        if kind is SetAttitudeTarget:
            if rec.compid == opts.compid:
                setup.own_commands += 1
                if first_cmd_origin is None:
                    first_cmd_origin, first_cmd_t = (tel.origin, tel.home), t
            continue
        if kind in (Heartbeat, GpsGlobalOrigin, HomePosition):
            tel.update(rec, t)
            continue
        if kind is Statustext:
            note = FLIGHT_NOTE.match(rec.text) if rec.compid == opts.compid else None
            if note is not None:
                notes.append(t)
                setup.filter_restarts_s.append(int(note.group(3)) / 1000.0)
                if setup.positions is None:
                    setup.positions, setup.isa = note.group(1), note.group(2) is None
                if note.group(4) is not None and setup.fleet_separation_m is None:
                    setup.fleet_separation_m = float(note.group(4))
                if note.group(5) is not None:
                    setup.compiled = True
            continue
        if kind is CommandLong:
            continue  # (counted above, for the sessions)
        mt = rec.mission_type
        if mt not in items:
            continue  # rally points
        if kind is MissionCount:
            count[mt], items[mt] = rec.count, {}
            if rec.count == 0:
                complete[mt].append((t, []))
                count[mt] = None
        elif count[mt] is not None and rec.seq < count[mt]:  # type: ignore[operator]
            items[mt][rec.seq] = MissionItem(rec.seq, rec.frame, rec.command, rec.x, rec.y, float(rec.z),
                                             params=(rec.param1, rec.param2, rec.param3, rec.param4))
            if len(items[mt]) == count[mt]:
                complete[mt].append((t, [items[mt][i] for i in range(len(items[mt]))]))
                count[mt], items[mt] = None, {}
    setup.own_sessions, setup.sessions_from_notes = (notes, True) if notes else (gaps, False)
    setup.missions = [c for c in complete[0] if c[1]]
    setup.fences = complete[1]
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
    setup.choose_first(first_cmd_t)
    return setup


class _LogCommand:
    """The newest command the log holds, from the best source that is fresh."""

    def __init__(self) -> None:
        self.sat: tuple[float, float, float, float] | None = None  # unix_t, roll, pitch, thrust
        self.att_target: tuple[float, float, float, float] | None = None
        self.nav: tuple[float, float, float] | None = None  # unix_t, roll, pitch
        self.throttle: tuple[float, float] | None = None  # unix_t, 0..1

    def current(self, now: float) -> LogCommand:
        for name, rec in (("SET_ATTITUDE_TARGET", self.sat), ("ATTITUDE_TARGET", self.att_target)):
            if rec is not None and now - rec[0] <= LOG_COMMAND_MAX_AGE_S:
                return rec[1], rec[2], rec[3], name
        if self.nav is not None and now - self.nav[0] <= LOG_COMMAND_MAX_AGE_S:
            thr = self.throttle[1] if self.throttle is not None and now - self.throttle[0] <= 1.0 else None
            return self.nav[1], self.nav[2], thr, "NAV_CONTROLLER_OUTPUT" + ("+VFR_HUD" if thr is not None else "")
        return None, None, None, ""


def _roll_pitch(q: Sequence[float]) -> tuple[float, float]:
    roll, pitch, _ = quaternion_to_euler((q[0], q[1], q[2], q[3]))
    return roll, pitch


def replay_tlog(opts: ReplayOptions) -> ReplayResult:
    """Replay a tlog (see the module docstring); raises InputError for a log that cannot be replayed."""
    wall0 = time.perf_counter()
    stats = ReadStats(str(opts.log))
    size = opts.log.stat().st_size
    progress, bar = progress_bar(opts, 2 * size)  # framing the log, then stepping through it
    try:
        return _replay(opts, stats, size, progress, wall0)
    finally:
        if bar is not None:
            bar.close()


def _replay(opts: ReplayOptions, stats: ReadStats, size: int, progress: Callable[[int], None] | None,
            wall0: float) -> ReplayResult:  # fmt: skip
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
    timeline = Timeline(opts, setup, gsetup)

    # the bridge's own path from messages to estimates (Telemetry + Kalman filter), fed in log order
    obs = Observer(geodetic=not gsetup.local_mission, use_filter=opts.estimator, keep_views=own, isa=setup.isa)
    if origin is not None and setup.origin_source != "GPS_GLOBAL_ORIGIN":
        obs.set_origin(origin)  # the bridge fell back to HOME_POSITION; it set it before flying
    tel = obs.tel
    # each of our bridge sessions starts afresh: the filter on the fix its flight note names, the guidance from the
    # start at its first command
    if own and setup.filter_restarts_s:
        obs.restart_filter(*setup.filter_restarts_s)
    sessions = list(setup.own_sessions) if own else []
    fresh = False
    clock = CommandClock(opts.rate_hz)
    logcmd = _LogCommand()
    diffs = Diffs()
    rows: list[ReplayRow] = []
    modes: list[dict[str, Any]] = []
    exact = aligned = holds = own_seen = resent = gaps = gaps_exact = 0
    diverged: list[dict[str, Any]] = []  # per session, the first command that differs: where and whether a gap's
    session_diverged = False
    last_own_ms: int | None = None
    compid = opts.compid
    start: VehicleEstimate | None = None
    last_att_t = -math.inf
    step_progress = (lambda pos: progress(size + pos)) if progress is not None else None  # noqa: E731
    heard = HeardTraffic(fleet=setup.fleet_separation_m is not None, radius_m=setup.fleet_separation_m or 15.0)
    by_note = setup.sessions_from_notes
    for t, rec in _of_vehicle(iter_index(index, REPLAY_IDS, stats, step_progress), opts.vehicle):
        if sessions and not by_note and t > sessions[0]:  # a log without flight notes: a silence, then ours again
            while sessions and t > sessions[0]:
                sessions.pop(0)
            fresh, last_own_ms = True, None
        kind = type(rec)
        if kind is Statustext:  # our flight note: a session starts here, in log order (a lockstep tlog stamps a
            if rec.compid == compid and FLIGHT_NOTE.match(rec.text):  # step's telemetry with the marker before)
                heard = HeardTraffic(fleet=heard.fleet, radius_m=heard.radius_m)  # it hears traffic from here on
                if own:
                    fresh, last_own_ms = True, None
            continue
        if kind in TRAFFIC_RECORDS and (kind is AdsbVehicle or rec.sysid != tel.target_system):
            heard.hear(rec)  # what the session heard: ADS-B, and in a fleet the others' positions
            if kind is AdsbVehicle:
                continue
        if rec.compid == compid:
            if kind is not SetAttitudeTarget:
                continue
            own_seen += 1
            roll, pitch = _roll_pitch(rec.q)
            logcmd.sat = (t, roll, pitch, rec.thrust)
            if not own:
                continue
            if tel.mode != guided:
                holds += 1  # a setpoint sent before GUIDED/OFFBOARD (PX4's proof of life), not a guidance step
                continue
            if rec.time_boot_ms == last_own_ms:
                resent += 1  # the same command again (a lockstep answer the plant asked for twice)
                continue
            last_own_ms = rec.time_boot_ms
            # the estimate at the command's own time: the fix it was made on, or the filter's prediction
            # across a telemetry gap (to the millisecond the command carries)
            est = obs.at_fix  # the estimate the command was made on: as its fix arrived
            gap = est is None or time_boot_ms(est.t_s) != rec.time_boot_ms
            if gap:  # a prediction across a telemetry gap
                est = obs.predicted_as_of_fixes(rec.time_boot_ms / 1000.0)
            if est is None:
                continue
            if fresh:  # a new bridge session's first command: its guidance from the start, the mission in force now
                (g, gs), fresh = timeline.start(t), False
                session_diverged = False
            cmd = None
            if g is not None and gs is not None:
                cmd, gs = g.step(gs, est, heard.tracks(est.t_s, tel.origin or tel.home, tel.target_system or 1))
                _, q, thrust = attitude_target(cmd, af, autopilot, est.heading_rad,  # type: ignore[arg-type]
                                               est.airspeed_mps)
                same = all(f32(a) == b for a, b in zip(q, rec.q)) and f32(thrust) == rec.thrust
                exact += same
                gaps += gap
                gaps_exact += gap and same
                if not same and not session_diverged:  # the guidance's state differs from here on
                    session_diverged = True
                    diverged.append({"time_boot_ms": rec.time_boot_ms, "across_gap": gap})
            if time_boot_ms(est.t_s) == rec.time_boot_ms:
                aligned += 1
            start = start or est
            row = make_row(est, cmd, gs, af, (roll, pitch, rec.thrust, "SET_ATTITUDE_TARGET"), tel.mode)
            diffs.add_row(row)
            rows.append(row)
            continue
        if kind is SetAttitudeTarget:  # someone else's (a ground station's) setpoint
            roll, pitch = _roll_pitch(rec.q)
            logcmd.sat = (t, roll, pitch, rec.thrust)
            continue
        if kind is AttitudeTarget:
            if rec.type_mask & IGNORE_ATTITUDE == 0:
                roll, pitch = _roll_pitch(rec.q)
                logcmd.att_target = (t, roll, pitch, rec.thrust)
            continue
        if kind is NavControllerOutput:
            logcmd.nav = (t, rec.nav_roll_rad, rec.nav_pitch_rad)
            continue
        obs.update(rec, t)
        if kind is Heartbeat:
            if tel.heartbeat_rx_s == t and (not modes or modes[-1]["mode"] != tel.mode):
                modes.append({"mode": tel.mode, "unix_time_s": t})
            continue
        if kind is VfrHud:
            logcmd.throttle = (t, rec.throttle_pct / 100.0)
            continue
        if kind is Attitude:
            last_att_t = rec.t_s
            continue
        if own or kind is not tel.position_type(origin):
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
        g, gs = timeline.follow(t, tel.mode == guided, g, gs)  # afresh for a new upload, or engaged here
        cmd = None
        if g is not None and gs is not None:
            cmd, gs = g.step(gs, est)
        start = start or est
        row = make_row(est, cmd, gs, af, logcmd.current(t), tel.mode)
        diffs.add_row(row)
        rows.append(row)
    wall = time.perf_counter() - wall0
    if not any(stats.counts_by_id.get(i) for i in POSITION_IDS):
        raise InputError(str(opts.log), "no position messages (LOCAL_POSITION_NED or GLOBAL_POSITION_INT): "
                         f"nothing to replay ({stats.records} messages read)")  # fmt: skip
    if not rows:
        raise InputError(str(opts.log), "no complete vehicle state (position + ATTITUDE + VFR_HUD from one vehicle): "
                         "nothing to replay")  # fmt: skip
    summary = summarize(opts, "tlog", stats, rows, wall, modes, gsetup, diffs)
    summary["origin"] = origin_report(setup.origin, setup.origin_source)
    summary["autopilot"] = setup.autopilot
    pos_kind = "GLOBAL_POSITION_INT" if obs.position_type is GlobalPositionInt else "LOCAL_POSITION_NED"
    summary["steps_from"] = (f"logged SET_ATTITUDE_TARGET from component {compid} in {guided}" if own
                             else f"position messages ({pos_kind}), at most {opts.rate_hz:g} Hz")  # fmt: skip
    if own:
        summary["commands"]["exact_float32"] = {"matches": exact, "of": len(rows) if g is not None else 0}
        summary["commands"]["time_aligned"] = {"matches": aligned, "of": len(rows)}
        # of those, the commands the bridge predicted across a telemetry gap: from the newest fix it had read. A
        # router's log can hold a newer one that was still on its way to the bridge (a loaded machine): replay
        # then predicts from that, and the command differs in its last bits
        summary["commands"]["across_gaps"] = {"matches": gaps_exact, "of": gaps}
        # the first command of each session that differs (from there on the guidance's own state differs too)
        summary["commands"]["first_differences"] = diverged
        summary["commands"]["setpoints_outside_guided"] = holds
        summary["commands"]["resent"] = resent  # repeats of a command already stepped (same time_boot_ms)
    summary["commands"]["own_set_attitude_target"] = own_seen
    summary["bridge_sessions"] = len(setup.own_sessions)
    if timeline.in_force:
        summary["mission"]["uploads_flown"] = timeline.in_force
    return ReplayResult(rows, summary, gsetup, start)


def _of_vehicle(records: Iterable[tuple[float, Any]], vehicle: int | None) -> Iterator[tuple[float, Any]]:
    """A fleet log's records of one vehicle (``--vehicle N``): its own and our session's for it (which uses its
    system id), and every system's GLOBAL_POSITION_INT (the others' are its traffic); all without ``vehicle``."""
    if vehicle is None:
        yield from records
        return
    for t, rec in records:
        if rec.sysid == vehicle or type(rec) is GlobalPositionInt:
            yield t, rec


def own_systems(log: Any, compid: int) -> list[int]:
    """The system ids our component commanded in a tlog (SET_ATTITUDE_TARGET from ``compid``): several in a
    fleet's log (one bridge, a session per vehicle)."""
    ids: set[int] = set()
    for _, rec in iter_index(index_tlog(log, {SetAttitudeTarget.MSG_ID}), {SetAttitudeTarget.MSG_ID}):
        if rec.compid == compid:
            ids.add(rec.sysid)
    return sorted(ids)


def _carried_forward(est: VehicleEstimate, tel: Telemetry, origin: GeoOrigin | None, att_t: float) -> VehicleEstimate:
    """The estimate with its position moved along the NED velocity to the newest ATTITUDE time, when newer."""
    dt = att_t - est.t_s
    if not 0.0 < dt <= PREDICT_MAX_S:
        return est
    pos = tel.global_pos if tel.position_type(origin) is GlobalPositionInt else tel.local
    if pos is None:
        return est
    return est._replace(t_s=att_t, north_m=est.north_m + pos.vn_mps * dt, east_m=est.east_m + pos.ve_mps * dt,
                        down_m=est.down_m + pos.vd_mps * dt)  # fmt: skip
