"""``apf-mav sitl``: the local SITL loop in one command.

Starts ``sitl-plant`` as a subprocess on a free loopback port (flying level at the scenario's
start state, in GUIDED), runs the live bridge (:mod:`apf_mav.drivers.bridge`) against it over real
MAVLink/UDP until the mission ends, stops the plant, and writes what ``apf-mav sim`` writes --
``trajectory.csv`` (the plant's true state, from its truth file), ``summary.json``, the figures
-- plus ``flight.tlog`` (the bridge's session) and ``plant.log`` (the plant's messages).

``--lockstep`` uses the plant's lockstep handshake (simulated time advances as the bridge
answers), which runs as fast as the two processes can talk and reproduces ``apf-mav sim`` to
within float32 rounding of the telemetry; ``--speedup N`` runs unsynchronised, N times real time.
Whatever ends the run (the mission, a failure, Ctrl-C) the plant process is stopped.
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ..core.airframe import Airframe
from ..core.geo import GeoOrigin
from ..errors import InputError
from ..formats.airframes import airframe_to_toml
from ..formats.fences import Fence, fence_from_items, fence_items, obstacle_zones
from ..formats.missions import MissionItem, geo_mission_from_items, mission_items
from ..formats.resolve import MissionSpec, ObstacleSpec
from ..formats.scenario import Scenario
from ..formats.trajectory import Row, read_csv
from ..mavlink.messages import f32
from .bridge import Bridge
from .session import FlightSession, SessionConfig, SessionResult
from .sim import SimResult, scenario_summary, write_outputs

SITL_HOME = GeoOrigin(-35.363261, 149.165230, 584.0)  # the plant's home and origin: ArduPilot's test field (CMAC)


@dataclass
class SitlResult:
    bridge: SessionResult
    rows: list[Row]
    summary: dict[str, Any]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def plant_command(
    sc: Scenario,
    port: int,
    out_dir: Path,
    *,
    lockstep: bool,
    speedup: float,
    autopilot: str,
    plant_args: tuple[str, ...] = (),
    plant_airframe: Airframe | None = None,
) -> list[str]:
    s = sc.start
    if s.gamma_rad != 0.0 or s.bank_rad != 0.0 or s.thrust_n is not None:
        raise InputError(
            "start", "the SITL plant starts level with level-flight thrust: drop gamma_deg, bank_deg, thrust_n"
        )
    airframe_file = out_dir / "airframe.toml"
    airframe_file.write_text(airframe_to_toml(plant_airframe or sc.airframe), encoding="utf-8")
    start = f"{s.north_m!r},{s.east_m!r},{-s.down_m!r},{math.degrees(s.heading_rad)!r},{s.airspeed_mps!r}"
    cmd = [
        sys.executable, "-m", "sitl_plant.cli",
        "--master", f"udpout:127.0.0.1:{port}",
        *plant_atmosphere_args(sc),
        f"--start={start}", "--start-mode", "LOITER" if autopilot == "px4" else "GUIDED",
        "--airframe", str(airframe_file),
        "--rate", repr(sc.control_rate_hz),
        "--autopilot", autopilot,
        "--truth", str(out_dir / "truth.csv"),
        "--duration", repr(sc.duration_s + 30.0),
    ]  # fmt: skip
    if any(w != 0.0 for w in sc.wind_ned_mps):
        cmd.append("--wind={!r},{!r},{!r}".format(*sc.wind_ned_mps))
    cmd += ["--lockstep"] if lockstep else ["--speedup", repr(speedup)]
    return cmd + list(plant_args)


def atmosphere_of(sc: Scenario) -> str:
    """The scenario's atmosphere as the plant and the bridge name it: ``isa`` or ``constant`` (the paper's)."""
    return "constant" if sc.origin_alt_m is None else "isa"


def sitl_home(sc: Scenario) -> GeoOrigin:
    """The plant's home and origin for ``sc``: :data:`SITL_HOME`, at the scenario's origin altitude under the ISA."""
    return SITL_HOME if sc.origin_alt_m is None else GeoOrigin(SITL_HOME.lat_deg, SITL_HOME.lon_deg, sc.origin_alt_m)


def plant_atmosphere_args(sc: Scenario) -> list[str]:
    """The plant's home (:func:`sitl_home`) and atmosphere, for ``sc``."""
    home = sitl_home(sc)
    return [f"--home={home.lat_deg!r},{home.lon_deg!r},{home.alt_m!r}", "--atmosphere", atmosphere_of(sc)]


def run_sitl(
    sc: Scenario,
    out_dir: Path,
    *,
    lockstep: bool = True,
    speedup: float = 1.0,
    autopilot: str = "ardupilot",
    status: bool = True,
    plant_args: tuple[str, ...] = (),
    signing_key_file: str | None = None,
    resume: bool = False,
    plant_airframe: Airframe | None = None,
    guidance: str = "python",
) -> SitlResult:
    """Fly ``sc`` through MAVLink against the plant subprocess; returns the bridge result and the summary.

    ``plant_args`` go to ``sitl-plant`` as they are (its fault injection: ``--loss``, ``--latency-ms``,
    ``--gps-glitch``, ``--blackout``, ...); ``signing_key_file`` signs both ends; ``resume`` lets
    the bridge fly on after a link failsafe. ``plant_airframe``: the aircraft the plant flies, when the guidance's
    profile (``sc.airframe``) is wrong about it (``--plant-airframe``). ``guidance``: the engine that flies
    (:mod:`apf_mav.drivers.engines`).
    """
    if sc.intruders:
        raise InputError("intruder", "scripted intruders fly on the fleet plant, which forwards them as ADS-B: "
                         "apf_mav.drivers.fleet_sitl (apf-mav sitl does so)")  # fmt: skip
    if not lockstep and not (math.isfinite(speedup) and 0.1 <= speedup <= 100.0):
        raise InputError("--speedup", f"must be within 0.1..100, got {speedup!r}")
    out_dir.mkdir(parents=True, exist_ok=True)
    port = free_udp_port()
    cfg = SessionConfig(
        airframe=sc.airframe,
        mission=MissionSpec(f"scenario {sc.name}", "local", mission=sc.mission, scenario=sc),
        gains=sc.gains,
        obstacles=ObstacleSpec("scenario", sc.obstacles),
        autopilot="px4" if autopilot == "px4" else "ardupilot",
        rate_hz=sc.control_rate_hz,
        wait_s=20.0,
        max_flight_s=sc.duration_s,
        lockstep=lockstep,
        upload=autopilot != "px4",  # the plant keeps ArduPilot's mission layout (home at seq 0) in either flavour
        engage=True,  # PX4 cannot start in OFFBOARD (setpoints first); and after a failsafe with --resume
        resume=resume,
        telemetry_timeout_s=2.0 if lockstep else max(2.0, 2.0 / speedup),
        link_name=f"udpin:127.0.0.1:{port}",
        atmosphere=atmosphere_of(sc),
        guidance=guidance,
    )
    signing_key = None
    if signing_key_file is not None:
        from ..mavlink.signing import load_signing_key

        signing_key = load_signing_key(signing_key_file)
        plant_args = (*plant_args, "--signing-key", signing_key_file)
    session = FlightSession(cfg)
    bridge = Bridge(cfg.link_name, [session], tlog_path=out_dir / "flight.tlog", signing_key=signing_key,
                    status=status)  # fmt: skip
    bridge.open()  # bind the port before the plant starts sending to it
    log_path = out_dir / "plant.log"
    with open(log_path, "w", encoding="utf-8") as log:
        plant = subprocess.Popen(
            plant_command(
                sc, port, out_dir, lockstep=lockstep, speedup=speedup, autopilot=autopilot, plant_args=plant_args,
                plant_airframe=plant_airframe,
            ),  # fmt: skip
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
        bridge.abort_if = lambda: None if plant.poll() is None else f"the plant exited with status {plant.returncode}"
        try:
            (result,) = bridge.run()
        finally:
            bridge.close()
            stop_process(plant)
    if plant.returncode not in (0, -15) and result.exit_code != 0:
        tail = log_path.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-3:]
        result.reason += f" (plant exited {plant.returncode}: {' / '.join(tail)})"
    rows = _flown_rows(out_dir / "truth.csv", session.history)
    if not rows:
        raise InputError("sitl", f"the plant wrote no trajectory ({result.reason}); see {log_path}")
    summary = scenario_summary(
        sc,
        rows,
        {
            "driver": "sitl-lockstep" if lockstep else f"sitl-speedup-{speedup:g}",
            "bridge_exit": result.exit_code,
            "bridge_reason": result.reason,
            "commands_sent": result.commands_sent,
            "fixes_rejected": result.fixes_rejected,
            "estimator_resets": result.estimator_resets,
            "packets_rejected": result.packets_rejected,
            "packets_other": result.packets_other,
            "plant_args": list(plant_args),
            "plant_airframe": (plant_airframe or sc.airframe).to_dict(),
        },
    )
    if result.exit_code != 0:
        summary["success"] = False
        summary["failures"].append(f"bridge: {result.reason}")
    write_outputs(SimResult(sc, rows, summary), out_dir)
    return SitlResult(result, rows, summary)


def held_scenario(sc: Scenario, origin: GeoOrigin | None = None) -> Scenario:
    """``sc`` with its mission and obstacles as the plant holds them after ``apf-mav sitl`` uploaded them:
    through the same items (positions to degE7, about 1 cm; altitudes, radii and heights to float32) and
    back, which is what the bridge flies. ``apf-mav sim`` of this scenario is the SITL flight to float32
    rounding of the telemetry."""

    def sent(it: MissionItem) -> MissionItem:
        return it._replace(z=f32(it.z), params=tuple(f32(p) for p in it.params))  # type: ignore[arg-type]

    origin = origin or sitl_home(sc)
    items = [sent(it) for it in mission_items(sc.mission, origin)]
    mission = geo_mission_from_items(items, first_is_home=True).to_mission(origin, sc.mission.acceptance_radius_m)
    fence = fence_items(Fence("upload", obstacle_zones(sc.obstacles, origin)))
    obstacles = fence_from_items([sent(it) for it in fence]).obstacles(origin)
    return replace(sc, mission=mission, obstacles=obstacles)


def stop_process(proc: subprocess.Popen[Any], timeout_s: float = 5.0) -> None:
    """SIGTERM, then SIGKILL: no plant is ever left behind."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)


def _flown_rows(truth: Path, history: Sequence[tuple[float, int, Any]]) -> list[Row]:
    """The truth rows of the guided flight, with the bridge's waypoint index merged in by time.

    The plant knows nothing of the bridge's mission; each row gets the waypoint of the last
    command sent at or before it. Rows end with the bridge's last command.
    """
    if not truth.exists() or not history:
        return []
    rows = read_csv(truth)
    return [rows[i]._replace(wp_index=h[1]) for i, h in in_force([r.t_s for r in rows], history)]


def in_force(times: Sequence[float], history: Sequence[tuple[Any, ...]]) -> list[tuple[int, Any]]:
    """(index, history entry) for each of ``times`` (ascending) within the guided flight, from the first to
    the last command sent (``history``: the session's (vehicle time, ...) per command): the entry of the
    last command sent at or before it."""
    if not history:
        return []
    t0, t_end = history[0][0], history[-1][0]
    out: list[tuple[int, Any]] = []
    k = 0
    for i, t in enumerate(times):
        if t < t0 - 1e-9 or t > t_end + 1e-9:
            continue
        while k + 1 < len(history) and history[k + 1][0] <= t + 1e-9:
            k += 1
        out.append((i, history[k]))
    return out
