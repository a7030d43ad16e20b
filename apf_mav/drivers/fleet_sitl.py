"""``apf-mav sitl FLEET``: a fleet flown through MAVLink against ``sitl-plant --vehicles N`` (issue 14).

The plant flies every vehicle of the fleet on one clock (lockstep: simulated time advances once every vehicle's
controller has answered its step) and forwards the fleet's intruders as ADSB_VEHICLE. The bridge side:

* ``bridges="one"`` (the default): one process, one link, one :class:`~apf_mav.drivers.session.FlightSession`
  per vehicle (``target_system`` k), the plant's vehicles all on that one endpoint; ``flight.tlog`` holds it all.
* ``bridges="process"``: one bridge process per vehicle, as one companion computer per aircraft flies it; each
  vehicle on its own endpoint, every vehicle's positions copied to every other's (the plant's
  ``--endpoint-per-vehicle``); each writes ``<vehicle>/flight.tlog``.

Every session uploads its vehicle's mission and obstacles, flies with ``fleet`` on (every other system's
GLOBAL_POSITION_INT is traffic, ADS-B always is) and, its mission done, goes on answering the step markers idle
(``linger``) so the others' time goes on. The run ends when every session has ended; the plant and the bridge
processes are stopped by their PIDs whatever happens. Outputs as ``apf-mav sim FLEET`` writes them, from the
plant's truth files: each vehicle's rows are its guided flight (from its first to its last command). Separation is
judged over those rows, and also against a finished vehicle, which the plant flies on in its on-exit mode, until
the fleet's last command.
"""

from __future__ import annotations

import json
import math
import pickle
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.frames import course_speed
from ..core.types import Command
from ..errors import InputError
from ..formats.airframes import airframe_to_toml
from ..formats.fleet import Fleet, FleetVehicle
from ..formats.fleet_report import fleet_summary
from ..formats.resolve import MissionSpec, ObstacleSpec
from ..formats.trajectory import Row, read_csv
from .bridge import Bridge
from .fleet_sim import FleetResult, write_fleet_outputs
from .session import FlightSession, SessionConfig
from .sim import scenario_summary
from .sitl import _flown_rows, atmosphere_of, free_udp_port, plant_atmosphere_args, stop_process

BRIDGES = ("one", "process")


def free_udp_ports(n: int) -> int:
    """A base port with ``n`` consecutive free UDP ports on 127.0.0.1 (for --endpoint-per-vehicle)."""
    for _ in range(50):
        base = free_udp_port()
        if base + n > 65535:
            continue
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise InputError("sitl", f"no {n} consecutive free UDP ports on 127.0.0.1")


def check_fleet_for_plant(fleet: Fleet) -> None:
    first = fleet.vehicles[0].scenario
    for v in fleet.vehicles:
        sc = v.scenario
        if sc.airframe != first.airframe:
            raise InputError(f"vehicle {v.name}", "the plant flies one airframe for the whole fleet so far")
        s = sc.start
        if s.gamma_rad != 0.0 or s.bank_rad != 0.0 or s.thrust_n is not None:
            raise InputError(f"vehicle {v.name} start", "the SITL plant starts level with level-flight thrust: drop "
                             "gamma_deg, bank_deg, thrust_n")  # fmt: skip


def fleet_plant_command(fleet: Fleet, port: int, out_dir: Path, *, per_vehicle: bool) -> list[str]:
    first = fleet.vehicles[0].scenario
    airframe_file = out_dir / "airframe.toml"
    airframe_file.write_text(airframe_to_toml(first.airframe), encoding="utf-8")
    cmd = [
        sys.executable, "-m", "sitl_plant.cli", "--vehicles", str(len(fleet.vehicles)),
        "--master", f"udpout:127.0.0.1:{port}", *plant_atmosphere_args(first),
        "--start-mode", "GUIDED", "--airframe", str(airframe_file), "--rate", repr(fleet.control_rate_hz),
        "--truth", str(out_dir / "truth.csv"), "--duration", repr(fleet.duration_s + 30.0), "--lockstep",
    ]  # fmt: skip
    for v in sorted(fleet.vehicles, key=lambda v: v.system_id):
        s = v.scenario.start
        cmd.append(f"--start={s.north_m!r},{s.east_m!r},{-s.down_m!r},{math.degrees(s.heading_rad)!r},"
                   f"{s.airspeed_mps!r}")  # fmt: skip
    for tr in fleet.intruders:
        course, speed = course_speed(tr.vn_mps, tr.ve_mps)
        hdg = math.degrees(course)
        cmd.append(f"--intruder={tr.north_m!r},{tr.east_m!r},{-tr.down_m!r},{hdg!r},{speed!r},{-tr.vd_mps!r},"
                   f"{math.degrees(tr.turn_rate_rps)!r}")  # fmt: skip
    wind = first.wind_ned_mps
    if any(w != 0.0 for w in wind):
        cmd.append("--wind={!r},{!r},{!r}".format(*wind))
    if per_vehicle:
        cmd.append("--endpoint-per-vehicle")
    return cmd


def vehicle_session_config(fleet: Fleet, v: FleetVehicle, url: str, **how: Any) -> SessionConfig:
    """A session flying vehicle ``v`` of ``fleet``: its airframe, mission, gains and obstacles, following its system
    id, hearing the fleet as traffic at the fleet's separation; ``how`` the rest (``fly``'s options, ``sitl``'s)."""
    sc = v.scenario
    base: dict[str, Any] = dict(
        airframe=sc.airframe, mission=MissionSpec(f"{fleet.name} {sc.name}", "local", mission=sc.mission, scenario=sc),
        gains=sc.gains, obstacles=ObstacleSpec("scenario", sc.obstacles), target_system=v.system_id, fleet=True,
        separation_m=fleet.separation_m, link_name=url,
    )  # fmt: skip
    return SessionConfig(**{**base, **how})


def session_config(fleet: Fleet, v: FleetVehicle, url: str) -> SessionConfig:
    """The one session configuration of vehicle ``v`` in ``apf-mav sitl FLEET``, in either bridge layout."""
    sc = v.scenario
    return vehicle_session_config(fleet, v, url, autopilot="ardupilot", rate_hz=sc.control_rate_hz, wait_s=20.0,
                                  max_flight_s=sc.duration_s, lockstep=True, upload=True, engage=True,
                                  linger=True, atmosphere=atmosphere_of(sc))  # fmt: skip


@dataclass
class VehicleRun:
    exit_code: int
    reason: str
    history: list[tuple[float, int, Any]]


def run_fleet_sitl(fleet: Fleet, out_dir: Path, *, bridges: str = "one", status: bool = True,
                   timeout_s: float = 600.0) -> FleetResult:  # fmt: skip
    """Fly ``fleet`` against the plant (see the module docs); the fleet result, outputs written."""
    if bridges not in BRIDGES:
        raise InputError("--bridges", f"must be one of {', '.join(BRIDGES)}, got {bridges!r}")
    check_fleet_for_plant(fleet)
    out_dir.mkdir(parents=True, exist_ok=True)
    per_vehicle = bridges == "process"
    port = free_udp_ports(len(fleet.vehicles)) if per_vehicle else free_udp_port()
    vehicles = sorted(fleet.vehicles, key=lambda v: v.system_id)
    ports = {v.name: port + v.system_id - 1 if per_vehicle else port for v in vehicles}
    log_path = out_dir / "plant.log"
    children: list[subprocess.Popen[Any]] = []
    runs: dict[str, VehicleRun] = {}
    with open(log_path, "w", encoding="utf-8") as log:
        if per_vehicle:
            spec = out_dir / "fleet.pickle"
            spec.write_bytes(pickle.dumps(fleet))
            for v in vehicles:
                (out_dir / v.name).mkdir(exist_ok=True)
                (out_dir / v.name / "bridge.json").unlink(missing_ok=True)
                children.append(subprocess.Popen(
                    [sys.executable, "-m", "apf_mav.drivers.fleet_bridge", str(spec), v.name, str(ports[v.name]),
                     str(out_dir / v.name)],
                    stdout=subprocess.DEVNULL if not status else None, stderr=subprocess.STDOUT if not status else None,
                    stdin=subprocess.DEVNULL))  # fmt: skip
            time.sleep(0.5)  # each binds its port before the plant sends to it (the plant repeats markers anyway)
            bridge = None
        else:
            url = f"udpin:127.0.0.1:{port}"
            sessions = [FlightSession(session_config(fleet, v, url)) for v in vehicles]
            bridge = Bridge(url, sessions, tlog_path=out_dir / "flight.tlog", status=status)
            bridge.open()
        plant = subprocess.Popen(fleet_plant_command(fleet, port, out_dir, per_vehicle=per_vehicle), stdout=log,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)  # fmt: skip
        try:
            if bridge is not None:
                bridge.abort_if = lambda: None if plant.poll() is None else f"the plant exited ({plant.returncode})"
                results = bridge.run()
                for v, s, r in zip(vehicles, bridge.sessions, results):
                    runs[v.name] = VehicleRun(r.exit_code, r.reason, s.history)
            else:
                runs = _wait_for_bridges(vehicles, out_dir, children, plant, timeout_s)
        finally:
            if bridge is not None:
                bridge.close()
            for child in children:
                stop_process(child)
            stop_process(plant)
    return _outputs(fleet, vehicles, runs, out_dir, bridges)


def _wait_for_bridges(vehicles: list[FleetVehicle], out_dir: Path, children: list[subprocess.Popen[Any]],
                      plant: subprocess.Popen[Any], timeout_s: float) -> dict[str, VehicleRun]:  # fmt: skip
    """Until every bridge process has written its result (its flight is over), one of them died or the plant."""
    end = time.monotonic() + timeout_s
    runs: dict[str, VehicleRun] = {}
    while len(runs) < len(vehicles):
        for v, child in zip(vehicles, children):
            f = out_dir / v.name / "bridge.json"
            if v.name not in runs and f.exists():
                data = json.loads(f.read_text(encoding="utf-8"))
                history = [(t, wp, Command(*c)) for t, wp, c in data["history"]]
                runs[v.name] = VehicleRun(data["exit_code"], data["reason"], history)
            elif v.name not in runs and child.poll() is not None:
                runs[v.name] = VehicleRun(3, f"the bridge process exited ({child.returncode})", [])
        if plant.poll() is not None or time.monotonic() > end:
            why = f"the plant exited ({plant.returncode})" if plant.poll() is not None else "time out"
            for v in vehicles:
                runs.setdefault(v.name, VehicleRun(3, why, []))
        time.sleep(0.05)
    return runs


def _outputs(fleet: Fleet, vehicles: list[FleetVehicle], runs: dict[str, VehicleRun], out_dir: Path,
             bridges: str) -> FleetResult:  # fmt: skip
    rows: dict[str, list[Row]] = {}
    airspace: dict[str, list[Row]] = {}
    t_end = max((r.history[-1][0] for r in runs.values() if r.history), default=0.0)
    for v in vehicles:
        truth = out_dir / f"truth-{v.system_id}.csv"
        rows[v.name] = _flown_rows(truth, runs[v.name].history)
        if not rows[v.name]:
            raise InputError("sitl", f"vehicle {v.name} flew nothing ({runs[v.name].reason}); see "
                             f"{out_dir / 'plant.log'}")  # fmt: skip
        t0 = rows[v.name][0].t_s
        airspace[v.name] = [r for r in read_csv(truth) if t0 - 1e-9 <= r.t_s <= t_end + 1e-9]
    extra = {"driver": f"sitl-lockstep, bridges {bridges}"}
    per = {}
    for v in vehicles:
        run = runs[v.name]
        s = scenario_summary(v.scenario, rows[v.name], {"system_id": v.system_id, **extra, "bridge_exit": run.exit_code,
                                                         "bridge_reason": run.reason})  # fmt: skip
        if run.exit_code != 0:
            s["success"] = False
            s["failures"].append(f"bridge: {run.reason}")
        per[v.name] = s
    summary = fleet_summary(fleet.name, per, airspace, {v.name: v.system_id for v in vehicles}, fleet.separation_m,
                            fleet.intruders, extra)  # fmt: skip
    result = FleetResult(fleet, rows, summary, per)
    write_fleet_outputs(result, out_dir)
    return result
