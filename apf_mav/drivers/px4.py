"""``apf-mav sitl SCENARIO --px4 PATH``: the local loop against the real PX4 firmware (SITL, its SIH airplane).

Starts PX4 SITL (PATH: ``build/px4_sitl_default/bin/px4``) with the SIH airplane (airframe 10041,
``PX4_SIM_MODEL=sihsim_airplane PX4_SIMULATOR=sihsim``) in a fresh working folder ``OUT/px4/`` (``-w``), a free
instance (``-i K``: its MAVLink ports move by K); has PX4 take off in AUTO.TAKEOFF (:class:`~apf_mav.drivers.takeoff.
Px4Takeoff`) to above the mission; runs the flight session of ``apf-mav fly --engage --autopilot px4`` on the
scenario raised by ``alt_offset_m``, which streams setpoints and selects OFFBOARD during the climb, once above
the raised start altitude (PX4 dives its SIH airplane when the take-off hands over to its own altitude control
at the take-off altitude: engaging below it avoids that); selects the on-exit mode (AUTO.LOITER); stops PX4 by
its PID (its process group) whatever ends the run. Outputs as ``apf-mav sitl --ardupilot``: ``trajectory.csv``
from PX4's own telemetry in the tlog, ``summary.json``, ``flight.tlog``, ``px4.log`` (its console).

Facts relied on (``../shared/reference/px4-sitl.md``; PX4 main 752ecd3): the offboard link is PX4 14580 + K ->
14540 + K on 127.0.0.1; SIH runs in real time only (no speed-up); the binary works in the folder given by ``-w``
and reads its ROMFS from the ``etc`` folder beside ``bin``. PX4's own MAVLink sockets bind every interface
(hard-coded in its mavlink module): the sockets of this driver beyond loopback, as ArduPlane's RC input is.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

from ..errors import InputError, LinkFailure
from ..formats.files import write_json
from ..formats.resolve import MissionSpec, ObstacleSpec
from ..formats.scenario import Scenario
from ..formats.trajectory import Row
from .ardupilot import ArduPilotResult, checked_flight, fly_firmware, port_free
from .bridge import Bridge
from .session import FlightSession, SessionConfig
from .takeoff import Px4Takeoff

ALT_OFFSET_M = 35.0  # the paper's figure-eight at 40-55 m
TAKEOFF_ABOVE_M = 30.0  # MIS_TAKEOFF_ALT this far above the raised start: the hand-over dive never comes
OFFBOARD_PORT = 14540  # PX4 sends its offboard link here (+ instance)
PX4_PORTS = (14580, 18570, 14280, 13030, 19450)  # what PX4 binds (+ instance), on every interface
MAX_INSTANCE = 40
WAIT_S = 30.0
TAKEOFF_WAIT_S = 60.0


def free_instance() -> int:
    """An instance number K whose UDP ports (PX4's own + K, and the offboard link's 14540 + K) are free."""
    udp = socket.SOCK_DGRAM
    for k in range(MAX_INSTANCE):
        if all(port_free(udp, p + k) for p in PX4_PORTS) and port_free(udp, OFFBOARD_PORT + k):
            return k
    raise LinkFailure(f"no free PX4 SITL instance (its UDP ports taken for -i 0..{MAX_INSTANCE - 1})")


def px4_command(binary: Path, work: Path, instance: int) -> list[str]:
    etc = binary.parent.parent / "etc"
    return [str(binary), "-d", "-w", str(work), "-i", str(instance), str(etc)]


def run_px4(sc: Scenario, out_dir: Path, binary: str | Path, *, alt_offset_m: float = ALT_OFFSET_M,
            status: bool = True, wait_s: float = WAIT_S, guidance: str = "python") -> ArduPilotResult:  # fmt: skip
    """Fly ``sc`` on PX4 SITL (see the module docstring) with the ``guidance`` engine; InputError for bad input
    (exit 2), LinkFailure when PX4 does not start, talk or take off (exit 3)."""
    exe, flown = checked_flight(sc, binary, "--px4", "PX4", alt_offset_m)
    if not (exe.parent.parent / "etc").is_dir():
        raise InputError("--px4", f"no etc/ beside {str(exe.parent)!r}: PATH must be build/px4_sitl_default/bin/px4")
    engage_alt = -flown.start.down_m
    takeoff_alt = max(engage_alt, max(-d for _, _, d in flown.mission.waypoints_ned)) + TAKEOFF_ABOVE_M
    out_dir.mkdir(parents=True, exist_ok=True)
    work = out_dir / "px4"
    shutil.rmtree(work, ignore_errors=True)  # a fresh start: PX4 keeps parameters, missions and logs there
    work.mkdir()
    instance = free_instance()
    port = OFFBOARD_PORT + instance
    mission = dataclasses.replace(flown.mission, takeoff_down_m=-engage_alt)
    cfg = SessionConfig(
        airframe=sc.airframe,
        mission=MissionSpec(f"scenario {sc.name} +{alt_offset_m:g} m", "local", mission=mission, scenario=flown),
        gains=sc.gains, obstacles=ObstacleSpec("scenario", flown.obstacles), autopilot="px4",
        rate_hz=sc.control_rate_hz, wait_s=wait_s, max_flight_s=sc.duration_s, engage=True,
        telemetry_timeout_s=2.0, link_name=f"udpin:127.0.0.1:{port} (PX4 SITL)", guidance=guidance,
    )  # fmt: skip
    session = FlightSession(cfg)
    takeoff = Px4Takeoff(takeoff_alt, wait_s=TAKEOFF_WAIT_S)
    bridge = Bridge(f"udpin:127.0.0.1:{port}", [session], tlog_path=out_dir / "flight.tlog", status=status)
    bridge.helpers.append(takeoff)
    bridge.open()  # bound before PX4 starts sending
    log_path = out_dir / "px4.log"
    env = {**os.environ, "PX4_SIM_MODEL": "sihsim_airplane", "PX4_SIMULATOR": "sihsim"}
    t0 = time.monotonic()
    with open(log_path, "w", encoding="utf-8") as log:
        try:
            proc = subprocess.Popen(px4_command(exe, work, instance), cwd=work, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, env=env, start_new_session=True)  # fmt: skip
        except OSError as exc:
            bridge.close()
            raise InputError("--px4", f"cannot run {str(exe)!r}: {exc.strerror or exc}") from None

        climbing_since: list[float] = []

        def not_climbing() -> str | None:
            if takeoff.done and not session.history:  # armed in TAKEOFF: engaged within the take-off's time?
                if not climbing_since:
                    climbing_since.append(time.monotonic())
                if time.monotonic() - climbing_since[0] > TAKEOFF_WAIT_S:
                    est = session.obs.estimate()
                    alt = f", at {-est.down_m:.0f} m" if est is not None else ""
                    return (f"PX4 did not climb above the engage altitude {engage_alt:.0f} m within "
                            f"{TAKEOFF_WAIT_S:g} s{alt}")
            return None

        res = fly_firmware("PX4", proc, bridge, session, takeoff, log_path, out_dir, sc, flown, {
            "driver": "px4-sitl-sih", "px4": str(exe), "alt_offset_m": alt_offset_m, "takeoff_alt_m": takeoff_alt,
            "engage_alt_m": engage_alt}, "px4_failsafes", t0, not_climbing)  # fmt: skip
    res.summary["below_speed_min_pct"] = below_pct(res.rows, sc.airframe.speed_min_mps, res.rows[0].t_s + 2.0)
    write_json(out_dir / "summary.json", res.summary)
    return res


def below_pct(rows: list[Row], speed_mps: float, after_s: float) -> float:
    """The share of the guided flight's time (after ``after_s``) spent below ``speed_mps``, in per cent."""
    late = [r for r in rows if r.t_s >= after_s]
    total = sum(b.t_s - a.t_s for a, b in zip(late, late[1:]))
    slow = sum(b.t_s - a.t_s for a, b in zip(late, late[1:]) if a.speed_mps < speed_mps)
    return 100.0 * slow / total if total > 0 else 0.0
