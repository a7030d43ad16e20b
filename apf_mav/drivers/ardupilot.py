"""``apf-mav sitl SCENARIO --ardupilot PATH``: the local loop against the real ArduPlane firmware.

Starts ArduPlane SITL (``--model plane`` with the defaults embedded in the binary, parameters
wiped, a free instance number, MAVLink on a free loopback UDP port, every other serial port off)
in a fresh working folder ``OUT/ardupilot/``; has ArduPlane take off in TAKEOFF mode
(:mod:`apf_mav.drivers.takeoff`) to the scenario's start altitude plus ``alt_offset_m``; runs the
same flight session as ``apf-mav fly --engage`` on the scenario raised by ``alt_offset_m``, which
engages GUIDED once the aircraft is within 10 m of the take-off altitude; selects LOITER at the
end; stops ArduPlane by its PID whatever ends the run. Outputs, as ``apf-mav sitl``:
``trajectory.csv`` (ArduPlane's own telemetry from the tlog: LOCAL_POSITION_NED, ATTITUDE,
VFR_HUD, with the command in force), ``summary.json`` (with the take-off, the altitude offset,
ArduPlane's failsafe messages), ``flight.tlog``, ``ardupilot.log`` (its console) and the figures.

Facts relied on (``../shared/reference/arduplane-sitl.md``, ArduPilot at 90700977c5): SITL exits
when its parent exits (we are the parent and stay); ``-I K`` moves its ports by 10 K; its TCP
serial ports listen on every interface (UARTDriver.cpp binds INADDR_ANY), so all but SERIAL0 (our
UDP client link) are set to ``none``. Its RC-input UDP socket (5501 + 10 K) binds 0.0.0.0 in every
build (AP_RCProtocol_UDP.cpp) and cannot be turned off from the command line: the one socket of
this driver beyond loopback, and it only receives.
"""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.airframe import Airframe
from ..core.frames import flight_path_angle, thrust_newtons
from ..core.types import Command
from ..errors import InputError, LinkFailure
from ..formats.resolve import MissionSpec, ObstacleSpec
from ..formats.scenario import Scenario
from ..formats.tlog import TlogIndex, index_tlog, iter_index
from ..formats.trajectory import Row
from ..mavlink.messages import (
    MAV_SEVERITY_CRITICAL,
    Attitude,
    LocalPositionNed,
    Statustext,
    VfrHud,
)
from .bridge import Bridge
from .session import EXIT_LINK, FlightSession, SessionConfig, SessionResult
from .sim import SimResult, scenario_summary, write_outputs
from .sitl import free_udp_port, in_force, stop_process
from .takeoff import ArduPlaneTakeoff

ALT_OFFSET_M = 100.0  # the paper's 5 m is not a safe height for a real aircraft
HOME = (-35.363261, 149.165230, 584.0, 353.0)  # CMAC (ArduPilot's own test field): lat, lon, alt AMSL, heading
ENGAGE_BELOW_TAKEOFF_M = 10.0  # GUIDED once this close below the take-off altitude (ArduPlane levels off short)
MAX_INSTANCE = 60
WAIT_S = 30.0  # for ArduPlane's first MAVLink, its position, ...
LOG_IDS = (LocalPositionNed.MSG_ID, Attitude.MSG_ID, VfrHud.MSG_ID, Statustext.MSG_ID)  # what the outputs read
TAKEOFF_WAIT_S = 120.0  # for each take-off stage (GPS+EKF, parameters, arming, TAKEOFF), local time


@dataclass
class ArduPilotResult:
    bridge: SessionResult
    rows: list[Row]
    summary: dict[str, Any]
    scenario: Scenario  # the scenario as flown: raised by the altitude offset


def check_binary(path: str | Path, flag: str = "--ardupilot") -> Path:
    """The SITL binary, or one InputError line naming ``flag``."""
    p = Path(path).expanduser()
    if not p.exists():
        raise InputError(flag, f"no such file: {str(p)!r}")
    if not p.is_file():
        raise InputError(flag, f"not a file: {str(p)!r}")
    if not os.access(p, os.X_OK):
        raise InputError(flag, f"not executable: {str(p)!r}")
    return p.resolve()


def port_free(kind: int, port: int) -> bool:
    """Whether ``port`` is free on every interface (the firmware binds its ports there: so must the probe)."""
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def free_instance() -> int:
    """An instance number K whose ports (TCP 5760 + 10 K .. 5763 + 10 K, RC-input UDP 5501 + 10 K) are free."""
    for k in range(MAX_INSTANCE):
        tcp = all(port_free(socket.SOCK_STREAM, 5760 + 10 * k + j) for j in range(4))
        if tcp and port_free(socket.SOCK_DGRAM, 5501 + 10 * k):
            return k
    raise LinkFailure(f"no free ArduPilot SITL instance (ports 5760.. and 5501.. taken for -I 0..{MAX_INSTANCE - 1})")


def ardupilot_command(binary: Path, instance: int, port: int, speedup: float,
                      home: tuple[float, float, float, float] = HOME) -> list[str]:  # fmt: skip
    cmd = [
        str(binary), "--model", "plane", "--speedup", f"{speedup:g}",
        "--home", ",".join(f"{x:.7g}" if i > 1 else f"{x:.9f}" for i, x in enumerate(home)),
        "--defaults", "@ROMFS/models/plane.parm", "-w", "-I", str(instance),
        "--serial0", f"udpclient:127.0.0.1:{port}",
    ]  # fmt: skip
    for n in (1, 2, 5, 6, 7, 8):  # off: they would listen on every interface (SERIAL3/4 are the GPS models)
        cmd += [f"--serial{n}", "none"]
    return cmd


def raised(sc: Scenario, dz_m: float) -> Scenario:
    """The scenario ``dz_m`` metres higher: waypoints, obstacles, start."""
    if dz_m == 0.0:
        return sc
    m = sc.mission
    mission = dataclasses.replace(m, waypoints_ned=tuple((n, e, d - dz_m) for n, e, d in m.waypoints_ned))
    obstacles = tuple(dataclasses.replace(o, down_m=o.down_m - dz_m) for o in sc.obstacles)
    start = dataclasses.replace(sc.start, down_m=sc.start.down_m - dz_m)
    return dataclasses.replace(sc, mission=mission, obstacles=obstacles, start=start)


def checked_flight(sc: Scenario, binary: str | Path, flag: str, who: str,
                   alt_offset_m: float) -> tuple[Path, Scenario]:  # fmt: skip
    """A real firmware's run checked before it starts: the binary (``flag``), the offset, the scenario raised by it
    with its start at least 20 m up (where the take-off hands over). One InputError line each."""
    if sc.intruders:
        raise InputError("intruder", f"scripted intruders fly in apf-mav sim and on the bundled plant, not in {who} "
                         "SITL")  # fmt: skip
    exe = check_binary(binary, flag)
    if not (math.isfinite(alt_offset_m) and 0.0 <= alt_offset_m <= 10_000.0):
        raise InputError("--alt-offset", f"must be within 0..10000 m, got {alt_offset_m!r}")
    flown = raised(sc, alt_offset_m)
    if -flown.start.down_m < 20.0:
        raise InputError("--alt-offset", f"the start altitude plus the offset is {-flown.start.down_m:.0f} m; {who} "
                         "needs at least 20 m")  # fmt: skip
    return exe, flown


def run_ardupilot(
    sc: Scenario,
    out_dir: Path,
    binary: str | Path,
    *,
    alt_offset_m: float = ALT_OFFSET_M,
    speedup: float = 1.0,
    status: bool = True,
    wait_s: float = WAIT_S,
    guidance: str = "python",
) -> ArduPilotResult:
    """Fly ``sc`` on ArduPlane SITL (see the module docstring) with the ``guidance`` engine
    (:mod:`apf_mav.drivers.engines`); InputError for bad input (exit 2), LinkFailure when ArduPlane does not start,
    talk or take off (exit 3)."""
    exe, flown = checked_flight(sc, binary, "--ardupilot", "ArduPlane", alt_offset_m)
    if not (math.isfinite(speedup) and 0.1 <= speedup <= 100.0):
        raise InputError("--speedup", f"must be within 0.1..100, got {speedup!r}")
    takeoff_alt = -flown.start.down_m
    out_dir.mkdir(parents=True, exist_ok=True)
    work = out_dir / "ardupilot"
    work.mkdir(exist_ok=True)
    (work / "eeprom.bin").unlink(missing_ok=True)  # a fresh start (-w also wipes the stored parameters)
    mission = dataclasses.replace(flown.mission, takeoff_down_m=-(takeoff_alt - ENGAGE_BELOW_TAKEOFF_M))
    port = free_udp_port()
    cfg = SessionConfig(
        airframe=sc.airframe,
        mission=MissionSpec(f"scenario {sc.name} +{alt_offset_m:g} m", "local", mission=mission, scenario=flown),
        gains=sc.gains,
        obstacles=ObstacleSpec("scenario", flown.obstacles),
        autopilot="ardupilot",
        rate_hz=sc.control_rate_hz,
        wait_s=wait_s,
        max_flight_s=sc.duration_s,
        engage=True,
        upload=True,  # the mission and fence on ArduPlane, flown as it sends them back: the log holds them
        telemetry_timeout_s=2.0,
        link_name=f"udpin:127.0.0.1:{port} (ArduPlane SITL)",
        guidance=guidance,
    )
    session = FlightSession(cfg)
    takeoff = ArduPlaneTakeoff(takeoff_alt, wait_s=TAKEOFF_WAIT_S)
    bridge = Bridge(f"udpin:127.0.0.1:{port}", [session], tlog_path=out_dir / "flight.tlog", status=status)
    bridge.helpers.append(takeoff)
    instance = free_instance()
    bridge.open()  # bound before ArduPlane starts sending
    log_path = out_dir / "ardupilot.log"
    t0 = time.monotonic()
    with open(log_path, "w", encoding="utf-8") as log:
        try:
            proc = subprocess.Popen(ardupilot_command(exe, instance, port, speedup), cwd=work, stdout=log,
                                    stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    start_new_session=True)  # fmt: skip
        except OSError as exc:
            bridge.close()
            raise InputError("--ardupilot", f"cannot run {str(exe)!r}: {exc.strerror or exc}") from None

        return fly_firmware("ArduPlane", proc, bridge, session, takeoff, log_path, out_dir, sc, flown, {
            "driver": f"ardupilot-sitl-speedup-{speedup:g}", "ardupilot": str(exe), "alt_offset_m": alt_offset_m,
            "takeoff_alt_m": takeoff_alt}, "ardupilot_failsafes", t0)  # fmt: skip


def fly_firmware(who: str, proc: subprocess.Popen[Any], bridge: Bridge, session: FlightSession, takeoff: Any,
                 log_path: Path, out_dir: Path, sc: Scenario, flown: Scenario, extra: dict[str, Any],
                 failsafes_key: str, t0: float, abort_more: Any = None) -> ArduPilotResult:  # fmt: skip
    """Fly the session against a real firmware's process (ArduPlane, PX4) until it ends, stop the process by its
    PID whatever happens, and write the outputs from the firmware's own telemetry in the tlog."""

    def abort() -> str | None:
        if proc.poll() is not None:
            return f"{who} exited with status {proc.returncode}"
        why = abort_more() if abort_more is not None else None
        return why if why is not None else takeoff.failure

    bridge.abort_if = abort
    try:
        (result,) = bridge.run()
    finally:
        bridge.close()
        stop_process(proc)
    wall_s = time.monotonic() - t0
    if result.exit_code == EXIT_LINK and not session.history:
        tail = log_path.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-2:]
        raise LinkFailure(f"{result.reason}" + (f" ({who}: {' / '.join(tail)})" if tail else "")
                          + f"; see {log_path}")  # fmt: skip
    tlog = out_dir / "flight.tlog"
    rows: list[Row] = []
    alerts: list[str] = []
    if session.history:
        index = index_tlog(tlog, LOG_IDS)  # read once for the trajectory and the failsafes
        sysid = session.tel.target_system or 1
        rows = telemetry_rows(index, sc.airframe, session.history, sysid)
        alerts = failsafe_messages(index, sysid)
    if not rows:
        raise LinkFailure(f"no telemetry of the guided flight in {tlog} ({result.reason})")
    summary = scenario_summary(flown, rows, {
        **extra,
        "bridge_exit": result.exit_code,
        "bridge_reason": result.reason,
        "commands_sent": result.commands_sent,
        "fixes_rejected": result.fixes_rejected,
        "packets_rejected": result.packets_rejected,
        "packets_other": result.packets_other,
        failsafes_key: alerts,
        "wall_time_s": round(wall_s, 1),
    }, judge_flown_limits=False)  # fmt: skip
    if result.exit_code != 0:
        summary["success"] = False
        summary["failures"].append(f"bridge: {result.reason}")
    write_outputs(SimResult(flown, rows, summary), out_dir)
    return ArduPilotResult(result, rows, summary, flown)


# ---------------------------------------------------------------------------------------- the log
def telemetry_rows(index: TlogIndex, airframe: Airframe, history: Sequence[tuple[float, int, Command]],
                   sysid: int) -> list[Row]:  # fmt: skip
    """Trajectory rows from ArduPlane's telemetry in the tlog, one per LOCAL_POSITION_NED of the guided
    flight (first to last command), each with the command in force and its waypoint index."""
    ids = (LocalPositionNed.MSG_ID, Attitude.MSG_ID, VfrHud.MSG_ID)
    att: Attitude | None = None
    hud: VfrHud | None = None
    fixes: list[tuple[LocalPositionNed, Attitude, VfrHud]] = []
    for _, rec in iter_index(index, ids):
        if rec.sysid != sysid or rec.compid != 1:
            continue
        kind = type(rec)
        if kind is Attitude:
            att = rec
        elif kind is VfrHud:
            hud = rec
        elif att is not None and hud is not None:
            fixes.append((rec, att, hud))
    tmax = airframe.thrust_max_n
    rows: list[Row] = []
    for i, (_, wp, cmd) in in_force([f[0].t_s for f in fixes], history):
        pos, att, hud = fixes[i]
        gamma = flight_path_angle(pos.vn_mps, pos.ve_mps, pos.vd_mps)
        rows.append(Row(pos.t_s, pos.north_m, pos.east_m, -pos.down_m, math.atan2(pos.ve_mps, pos.vn_mps),
                        hud.airspeed_mps, gamma, att.roll_rad, thrust_newtons(hud.throttle_pct / 100.0, tmax),
                        math.cos(gamma) / math.cos(att.roll_rad), cmd.gamma_rad, cmd.bank_rad, cmd.thrust_n, wp,
                        cmd.heading_rad, cmd.speed_mps, cmd.load_factor))  # fmt: skip
    return rows


def failsafe_messages(index: TlogIndex, sysid: int) -> list[str]:
    """ArduPlane's STATUSTEXTs of severity CRITICAL or worse, or announcing a failsafe (ArduPlane's
    "Failsafe. Short event on ...", "Throttle failsafe on", ...; "... off" and "cleared" are not), in order."""
    out: list[str] = []
    for _, rec in iter_index(index, (Statustext.MSG_ID,)):
        if rec.sysid != sysid:
            continue
        text = rec.text.lower()
        ended = text.endswith(" off") or "cleared" in text or "event off" in text
        if rec.severity <= MAV_SEVERITY_CRITICAL or ("failsafe" in text and not ended):
            out.append(rec.text)
    return out
