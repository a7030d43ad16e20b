"""Replay of an ArduPilot DataFlash log (``.bin``).

Position from POS about the EKF origin (ORGN, else home, else the first POS), NED velocity from
NKF1/XKF1 (else GPS speed, course and VZ), attitude from ATT, airspeed from CTUN.As, ARSP or ASPD
(else GPS ground speed, noted; equivalent airspeed, the true one from the ISA at POS's altitude), the log's
command from CTUN (NavRoll, NavPitch, ThrOut/ThO); a step on each POS, at most ``--rate`` per second (the bridge's
:class:`~apf_mav.drivers.observer.CommandClock`).
"""

from __future__ import annotations

import math
import time
from typing import Any

from ...core.atmosphere import eas_to_tas
from ...core.frames import flight_path_angle, wrap_pi
from ...core.geo import GeoOrigin, geodetic_to_ned
from ...core.types import VehicleEstimate
from ...errors import InputError
from ...formats.dataflash import ctun_throttle, read_dataflash
from ...formats.missions import MissionItem
from ...formats.tlog import ReadStats
from ...mavlink.modes import mode_name
from ..observer import CommandClock
from .outputs import NO_LOG_COMMAND, Diffs, LogCommand, ReplayRow, make_row, origin_report, summarize
from .setup import LOG_COMMAND_MAX_AGE_S, LogSetup, ReplayOptions, ReplayResult, build_guidance, progress_bar
from .timeline import Timeline

DF_TYPES = ("ATT", "POS", "GPS", "CTUN", "NKF1", "XKF1", "ARSP", "ASPD", "MODE", "ORGN", "CMD")


def scan_dataflash_setup(opts: ReplayOptions) -> LogSetup:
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
        elif kind == "CMD":  # ArduPilot logs the entire mission as logging starts and at each upload
            if total != m.CTot or m.CNum == 0:
                total, cmds = m.CTot, {}
            frame = getattr(m, "Frame", None)
            if frame is None:
                frame = 0 if m.CNum == 0 else 3  # older logs do not say; ArduPilot's usual frames
            params = tuple(float(getattr(m, f"Prm{k}", 0.0)) for k in (1, 2, 3, 4))
            cmds[m.CNum] = MissionItem(m.CNum, int(frame), m.CId, int(round(m.Lat * 1e7)), int(round(m.Lng * 1e7)),
                                       float(m.Alt), "", params)  # type: ignore[arg-type]  # fmt: skip
            if total and len(cmds) == total:
                setup.missions.append((m.TimeUS * 1e-6, [cmds[i] for i in range(total)]))
                cmds = {}
        elif kind == "POS" and first_pos is None:
            first_pos = (m.Lat, m.Lng, m.Alt)
    setup.choose_first(None)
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
    wall0 = time.perf_counter()
    setup = scan_dataflash_setup(opts)
    gsetup = build_guidance(opts, setup)
    af = gsetup.airframe
    g = gsetup.guidance
    gs = g.initial_state() if g is not None else None
    timeline = Timeline(opts, setup, gsetup)
    origin = GeoOrigin(*setup.origin) if setup.origin is not None else None
    stats = ReadStats(str(opts.log))
    clock = CommandClock(opts.rate_hz)
    diffs = Diffs()
    rows: list[ReplayRow] = []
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
    progress, bar = progress_bar(opts, opts.log.stat().st_size)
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
                ctun = (math.radians(m.NavRoll), math.radians(m.NavPitch), ctun_throttle(m), t)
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
                    gamma = flight_path_angle(vel[1], vel[2], vel[3])
                ratio = eas_to_tas(m.Alt) if airspeed is not None else 1.0  # the GPS ground speed: no conversion
                est = VehicleEstimate(t, north, east, down, att[3], speed, gamma, att[1], ratio)
                if not clock.due(est):
                    continue
                clock.fired(est)
                g, gs = timeline.follow(t, mode == "GUIDED", g, gs)  # afresh for a new upload, or engaged here
                cmd = None
                if g is not None and gs is not None:
                    cmd, gs = g.step(gs, est)
                start = start or est
                log_fields: LogCommand = NO_LOG_COMMAND
                if ctun is not None and t - ctun[3] <= LOG_COMMAND_MAX_AGE_S:
                    log_fields = (ctun[0], ctun[1], ctun[2], "CTUN")
                row = make_row(est, cmd, gs, af, log_fields, mode)
                diffs.add_row(row)
                rows.append(row)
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
    summary = summarize(opts, "dataflash", stats, rows, wall, modes, gsetup, diffs)
    summary["origin"] = origin_report(setup.origin, setup.origin_source)
    summary["autopilot"] = "ardupilot"
    summary["steps_from"] = f"POS messages, at most {opts.rate_hz:g} Hz"
    summary["notes"].extend(notes)
    summary["log_time_span_s"] = summary["duration_s"]
    if timeline.in_force:
        summary["mission"]["uploads_flown"] = timeline.in_force
    return ReplayResult(rows, summary, gsetup, start)


