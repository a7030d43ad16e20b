"""Replay of a PX4 ULog (``.ulg``), read with pyulog (PX4's own reader; ``pip install 'apf-mav[ulog]'``).

Position and NED velocity from vehicle_local_position (PX4's local frame, what LOCAL_POSITION_NED carries: a
mission in local metres is flown in it as the bridge flies it), the origin from its ref_lat/ref_lon/ref_alt (for a
geodetic mission), attitude from vehicle_attitude, airspeed from airspeed_validated (calibrated, as VFR_HUD
carries it; true from the ISA at the altitude), the mode from vehicle_status (OFFBOARD engages the guidance), and
the log's command from vehicle_attitude_setpoint (q_d; thrust_body[0], PX4's normalised thrust). A step on each
vehicle_local_position, at most ``--rate`` per second. A ULog holds no mission the bridge flew: give
``--mission`` (a scenario, with ``--alt-offset`` for one ``apf-mav sitl --px4`` raised).
"""

from __future__ import annotations

import time
from typing import Any

from ...core.atmosphere import eas_to_tas
from ...core.frames import flight_path_angle, quaternion_to_euler
from ...core.types import VehicleEstimate
from ...errors import InputError
from ...formats.tlog import ReadStats
from ...formats.ulog import newest, read_ulog
from ..observer import CommandClock
from .outputs import NO_LOG_COMMAND, Diffs, LogCommand, ReplayRow, make_row, origin_report, summarize
from .setup import LogSetup, ReplayOptions, ReplayResult, build_guidance
from .timeline import Timeline

TOPICS = ("vehicle_local_position", "vehicle_attitude", "airspeed_validated", "vehicle_status",
          "vehicle_attitude_setpoint")  # fmt: skip
NEEDED = ("vehicle_local_position", "vehicle_attitude", "airspeed_validated")
PX4_NAV_OFFBOARD = 14  # vehicle_status.nav_state
NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO.MISSION", 4: "AUTO.LOITER", 5: "AUTO.RTL",
              14: "OFFBOARD", 15: "STAB", 17: "AUTO.TAKEOFF", 18: "AUTO.LAND"}  # fmt: skip


def replay_ulog(opts: ReplayOptions) -> ReplayResult:
    import numpy as np

    wall0 = time.perf_counter()
    topics = read_ulog(opts.log, TOPICS, NEEDED, "replay")
    pos = topics["vehicle_local_position"]
    setup = LogSetup(autopilot="px4")
    ref = [i for i in range(len(pos["timestamp"])) if pos["xy_global"][i] and pos["z_global"][i]] if (
        "xy_global" in pos and "z_global" in pos) else []  # fmt: skip
    if ref:
        i = ref[0]
        setup.origin = (float(pos["ref_lat"][i]), float(pos["ref_lon"][i]), float(pos["ref_alt"][i]))
        setup.origin_source = "vehicle_local_position ref_lat/ref_lon/ref_alt"
    gsetup = build_guidance(opts, setup)
    af = gsetup.airframe
    g = gsetup.guidance
    gs = g.initial_state() if g is not None else None
    timeline = Timeline(opts, setup, gsetup)
    stats = ReadStats(str(opts.log))
    stats.bytes_total = opts.log.stat().st_size
    for name, data in topics.items():
        stats.counts_by_name[name] = len(data["timestamp"])
        stats.records += len(data["timestamp"])
    stats.decoded = stats.records

    t_us = pos["timestamp"]
    a_i, a_ok = newest(topics, "vehicle_attitude", t_us)
    v_i, v_ok = newest(topics, "airspeed_validated", t_us)
    st_i, st_ok = newest(topics, "vehicle_status", t_us)
    sp_i, sp_ok = newest(topics, "vehicle_attitude_setpoint", t_us)
    att, spd = topics["vehicle_attitude"], topics["airspeed_validated"]
    status, sp = topics.get("vehicle_status"), topics.get("vehicle_attitude_setpoint")
    ref_alt = setup.origin[2] if setup.origin is not None else None
    clock = CommandClock(opts.rate_hz)
    diffs = Diffs()
    rows: list[ReplayRow] = []
    modes: list[dict[str, Any]] = []
    mode = "UNKNOWN"
    start: VehicleEstimate | None = None
    for k in range(len(t_us)):
        if not (a_ok[k] and v_ok[k]):
            continue
        t = float(t_us[k]) * 1e-6
        if status is not None and st_ok[k]:
            nav = int(status["nav_state"][st_i[k]])
            name = NAV_STATES.get(nav, f"NAV_STATE_{nav}")
            if name != mode:
                mode = name
                modes.append({"mode": mode, "vehicle_time_s": t})
        v = float(spd["calibrated_airspeed_m_s"][v_i[k]])
        if not np.isfinite(v):
            continue
        roll, _, yaw = quaternion_to_euler(tuple(float(att[f"q[{j}]"][a_i[k]]) for j in range(4)))  # type: ignore[arg-type]
        north, east, down = (float(pos[key][k]) for key in ("x", "y", "z"))
        gamma = flight_path_angle(float(pos["vx"][k]), float(pos["vy"][k]), float(pos["vz"][k]))
        r = eas_to_tas(ref_alt - down) if ref_alt is not None else 1.0
        est = VehicleEstimate(t, north, east, down, yaw, v, gamma, roll, r)
        if not clock.due(est):
            continue
        clock.fired(est)
        g, gs = timeline.follow(t, mode == "OFFBOARD", g, gs)
        cmd = None
        if g is not None and gs is not None:
            cmd, gs = g.step(gs, est)
        start = start or est
        log_fields: LogCommand = NO_LOG_COMMAND
        if sp is not None and sp_ok[k] and mode == "OFFBOARD":
            r_c, p_c, _ = quaternion_to_euler(tuple(float(sp[f"q_d[{j}]"][sp_i[k]]) for j in range(4)))  # type: ignore[arg-type]
            log_fields = (r_c, p_c, float(sp["thrust_body[0]"][sp_i[k]]), "vehicle_attitude_setpoint")
        row = make_row(est, cmd, gs, af, log_fields, mode)
        diffs.add_row(row)
        rows.append(row)
    if not rows:
        raise InputError(str(opts.log), "no complete vehicle state (vehicle_local_position, vehicle_attitude, "
                         "airspeed_validated): nothing to replay")  # fmt: skip
    summary = summarize(opts, "ulog", stats, rows, time.perf_counter() - wall0, modes, gsetup, diffs)
    summary["origin"] = origin_report(setup.origin, setup.origin_source)
    summary["autopilot"] = "px4"
    summary["steps_from"] = f"vehicle_local_position, at most {opts.rate_hz:g} Hz"
    summary["log_time_span_s"] = summary["duration_s"]
    if g is None:
        summary["notes"].append("a ULog holds no mission the bridge flew: give --mission (and --alt-offset)")
    return ReplayResult(rows, summary, gsetup, start)
