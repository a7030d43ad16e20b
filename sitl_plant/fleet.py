"""``sitl-plant --vehicles N``: a fleet of N aircraft in one process, system ids 1..N, stepped together (issue 14).

Each aircraft is a whole :class:`~sitl_plant.vehicle.Vehicle` (its plant, autopilot, telemetry, missions and
parameters, its own MAVLink identity: system id k, component 1) with its own ``--start``. They share the clock:
every step, every vehicle.

Endpoints (both ways a fleet is flown)
    **One for all** (``--master URL``): every vehicle's packets leave through one socket to one endpoint, each
    vehicle's as datagrams of its own; a packet that arrives goes to the vehicle it names (``target_system``),
    or without a target to the vehicle of the system id that sent it (a companion computer uses its vehicle's
    id), or else to every vehicle. One bridge process flies the whole fleet (``apf-mav sitl FLEET``).

    **One per vehicle** (``--master URL --endpoint-per-vehicle``): vehicle k's endpoint is URL's port + k - 1.
    Every vehicle's GLOBAL_POSITION_INT also goes to every other vehicle's endpoint, as a shared radio network
    or a router delivers the others' positions to each companion computer. One bridge per vehicle
    (``apf-mav sitl FLEET --bridges process``, or ``apf-mav fly --fleet`` on each).

Intruders (``--intruder N,E,ALT,HDG,V[,CLIMB,TURN]``, repeatable)
    Another aircraft on a scripted track (metres from home, degrees, m/s, deg/s positive right), not a vehicle:
    every vehicle forwards it as ADSB_VEHICLE at 2 Hz, as ArduPlane forwards what its ADS-B receiver hears
    (ICAO address 0xA00001 + i, geometric altitude, the coordinates, altitude, heading, velocity and vertical
    velocity flagged valid, and ADSB_FLAGS_SIMULATED).

Lockstep (``--lockstep``)
    Step k: every vehicle's telemetry, then every vehicle's marker (one datagram per endpoint and vehicle; with
    one endpoint for all, all the telemetry before the first marker, so a controller answering a marker has
    heard every vehicle's step); the step ends when every vehicle's controller has answered its own marker
    (a controller whose flight is over answers idle), then every vehicle is integrated over the step. A vehicle
    that has not been answered within 0.5 s of wall time has its marker repeated.

Truth and tlog files are per vehicle: ``--truth DIR/truth.csv`` writes ``DIR/truth-1.csv`` ... Faults and
signing are for a single vehicle so far (one line if asked for with ``--vehicles``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

from apf_mav.core.airframe import Airframe
from apf_mav.core.frames import course_speed, velocity_ned
from apf_mav.core.geo import ned_to_geodetic
from apf_mav.core.traffic import Track
from apf_mav.errors import InputError
from apf_mav.mavlink.dialect import ARDUPILOTMEGA

from .autopilot import AutopilotConfig
from .transport import Endpoint, Link, read_datagrams
from .vehicle import Vehicle, VehicleConfig

M = ARDUPILOTMEGA.module
MAX_VEHICLES = 64
ADSB_PERIOD_S = 0.5
ADSB_ICAO_BASE = 0xA00001
ADSB_FLAGS = (M.ADSB_FLAGS_VALID_COORDS | M.ADSB_FLAGS_VALID_ALTITUDE | M.ADSB_FLAGS_VALID_HEADING
              | M.ADSB_FLAGS_VALID_VELOCITY | M.ADSB_FLAGS_VALID_CALLSIGN | M.ADSB_FLAGS_SIMULATED
              | M.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)  # fmt: skip
GPI_ID = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT


def per_vehicle_path(path: Path | None, sysid: int) -> Path | None:
    """``DIR/truth.csv`` -> ``DIR/truth-<sysid>.csv`` (None stays None)."""
    return None if path is None else path.with_name(f"{path.stem}-{sysid}{path.suffix}")


def intruder_from_text(text: str, i: int) -> Track:
    """``--intruder N,E,ALT,HDG,V[,CLIMB,TURN]`` as a track at t = 0 (NED about home)."""
    where = f"--intruder {text!r}"
    parts = text.split(",")
    if len(parts) not in (5, 6, 7):
        raise InputError(where, "expected N,E,ALT,HEADING_DEG,SPEED[,CLIMB_MPS,TURN_DEG_S]")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise InputError(where, "every field must be a number") from None
    if not all(math.isfinite(v) for v in vals):
        raise InputError(where, "every field must be a finite number")
    n, e, alt, hdg, v = vals[:5]
    climb = vals[5] if len(vals) > 5 else 0.0
    turn = vals[6] if len(vals) > 6 else 0.0
    if not 0.0 < v <= 350.0:
        raise InputError(where, f"speed must be within (0, 350] m/s, got {v:g}")
    vn, ve, _ = velocity_ned(v, math.radians(hdg), 0.0)
    return Track(f"intruder-{i}", 0.0, n, e, -alt, vn, ve, -climb, 15.0, math.radians(turn))


@dataclass(frozen=True)
class FleetConfig:
    vehicles: int
    starts: tuple[tuple[float, float, float, float, float], ...]  # per vehicle: north, east, alt, heading_rad, speed
    endpoint_per_vehicle: bool = False
    intruders: tuple[Track, ...] = ()


class FleetPlant:
    """N vehicles on one clock (see the module docs). ``run()`` flies until the duration ends or Stop."""

    def __init__(self, base: VehicleConfig, airframe: Airframe, autopilot: AutopilotConfig, fleet: FleetConfig) -> None:
        n = fleet.vehicles
        if not 1 <= n <= MAX_VEHICLES:
            raise InputError("--vehicles", f"must be 1..{MAX_VEHICLES}, got {n}")
        if len(fleet.starts) != n:
            raise InputError("--start", f"give one --start per vehicle: {n} vehicles, {len(fleet.starts)} starts")
        if base.faults.describe() or base.signing_key is not None:
            raise InputError("--vehicles", "faults and signing are for a single vehicle so far")
        if base.outs:
            raise InputError("--out", "not with --vehicles (each vehicle has its endpoint)")
        self.cfg = base
        self.fleet = fleet
        self.vehicles: list[Vehicle] = []
        self.shared: Link | None = None
        try:
            for k in range(1, n + 1):
                master = base.master
                if fleet.endpoint_per_vehicle:
                    master = Endpoint(master.kind, master.host, master.port + k - 1)
                    if master.port > 65535:
                        raise InputError("--master", f"vehicle {k}'s port {master.port} is past 65535")
                cfg = replace(base, master=master, system_id=k, start=fleet.starts[k - 1],
                              truth=per_vehicle_path(base.truth, k), tlog=per_vehicle_path(base.tlog, k))  # fmt: skip
                links = None
                if not fleet.endpoint_per_vehicle:
                    if self.shared is None:
                        parser = ARDUPILOTMEGA.codec(k, 1).new_parser()
                        self.shared = Link(base.master, base.bind_host, parser, master=True)
                    links = [self.shared]
                self.vehicles.append(Vehicle(cfg, airframe, autopilot, links=links))
        except InputError:
            self.close()
            raise
        self.by_sysid = {v.cfg.system_id: v for v in self.vehicles}
        self.owner = {id(v.links[0]): v for v in self.vehicles} if fleet.endpoint_per_vehicle else {}
        self._next_adsb_us = 0
        self.wall_s = 0.0
        self.waiting: list[int] = []  # the vehicles whose controllers have not answered this step yet

    # ---- the loop ---------------------------------------------------------------------------
    def run(self) -> None:
        vs = self.vehicles
        sim0 = vs[0].sim
        end_us = None if self.cfg.duration_s is None else round(self.cfg.duration_s * 1e6)
        start = time.monotonic()
        pacer = vs[0].pacer
        pacer.restart()
        try:
            while end_us is None or sim0.t_us < end_us:
                for v in vs:
                    v._begin_step()
                if self.cfg.lockstep:
                    self._telemetry()
                    for v in vs:
                        v.lockstep.replied = False
                        v.wire.flush(marker=v.outbox.pack(v.lockstep.marker()))
                    self._wait_for_replies()
                    pacer.restart()
                else:
                    pacer.pace(self._poll)
                    self._drain()
                    self._telemetry()
                for v in vs:
                    v._advance()
            for v in vs:
                v._begin_step()
            self._telemetry()
        finally:
            self.wall_s = time.monotonic() - start
            for v in vs:
                v.wall_s = self.wall_s

    def _telemetry(self) -> None:
        """Every vehicle's telemetry due (and the intruders' ADS-B reports); the others' positions copied to
        each vehicle's own endpoint; sent (without a marker)."""
        vs = self.vehicles
        for v in vs:
            v.telemetry.send_due()
        t_us = vs[0].sim.t_us
        if self.fleet.intruders and t_us >= self._next_adsb_us:
            self._next_adsb_us = t_us + round(ADSB_PERIOD_S * 1e6)
            for v in vs:
                for i, tr in enumerate(self.fleet.intruders):
                    v.outbox.send(self._adsb(v, i, tr.moved_to(t_us / 1e6)))
        if self.fleet.endpoint_per_vehicle and len(vs) > 1:
            positions = [[p for p in v.outbox.queued if _is_gpi(p)] for v in vs]
            for i, v in enumerate(vs):
                v.outbox.queued.extend(p for j, ps in enumerate(positions) if j != i for p in ps)
        if not self.cfg.lockstep or not self.fleet.endpoint_per_vehicle:
            for v in vs:  # with one endpoint: all the telemetry before the first marker
                v.wire.flush()

    def _adsb(self, v: Vehicle, i: int, tr: Track) -> object:
        lat, lon, alt = ned_to_geodetic(tr.north_m, tr.east_m, tr.down_m, self.cfg.home)
        course, speed = course_speed(tr.vn_mps, tr.ve_mps)
        hdg = math.degrees(course) % 360.0
        return v.outbox.mav.adsb_vehicle_encode(
            ADSB_ICAO_BASE + i, round(lat * 1e7), round(lon * 1e7), M.ADSB_ALTITUDE_TYPE_GEOMETRIC,
            round(alt * 1000), round(hdg * 100) % 36000, round(speed * 100), round(-tr.vd_mps * 100),
            f"INTR{i:03d}".encode(), M.ADSB_EMITTER_TYPE_LIGHT, 0, ADSB_FLAGS, 1200)  # fmt: skip

    def _wait_for_replies(self) -> None:
        """Until every vehicle's controller has answered its marker; repeat the markers of the others."""
        vs = self.vehicles
        interval = vs[0].lockstep.resend_s
        deadline = time.monotonic() + interval
        while True:
            for v in vs:
                if not v.lockstep.replied:
                    v._drain(True)
            waiting = [v for v in vs if not v.lockstep.replied]
            self.waiting = [v.cfg.system_id for v in waiting]
            if not waiting:
                return
            now = time.monotonic()
            if now >= deadline:
                for v in waiting:
                    v.lockstep.repeat_marker(now)
                deadline = now + interval
            self._poll(deadline - now)

    def _poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for datagrams; each to its vehicle's queue (see the module docs)."""
        links = [self.shared] if self.shared is not None else [v.links[0] for v in self.vehicles]
        for link, data, addr in read_datagrams(links, timeout_s):  # type: ignore[arg-type]
            if self.shared is None:
                self.owner[id(link)].inbox.arrive(link, data, addr, 0)
            else:
                self._route(link, data, addr)
        for v in self.vehicles:
            v.missions.retry()
            v.wire.flush()

    def _route(self, link: Link, data: bytes, addr: tuple[str, int]) -> None:
        """A datagram on the shared endpoint: parsed once, each packet to the vehicle(s) it is for."""
        for item in self.vehicles[0].inbox.take(link, data, addr, 0):  # budget and bad data: vehicle 1's counts
            target = getattr(item.msg, "target_system", 0) or 0
            v = self.by_sysid.get(target or item.msg.get_srcSystem())
            for w in (v,) if v is not None else self.vehicles:
                w.inbox.queue.append(item)

    def _drain(self) -> None:
        for v in self.vehicles:
            v._drain()

    def close(self) -> None:
        for v in self.vehicles:
            v.close()
        if self.shared is not None:
            self.shared.close()

    def describe(self) -> str:
        ends = (f"endpoints {self.vehicles[0].links[0].endpoint} .. {self.vehicles[-1].links[0].endpoint}"
                if self.fleet.endpoint_per_vehicle else f"one endpoint {self.cfg.master}")  # fmt: skip
        clock = "lockstep" if self.cfg.lockstep else f"real time x{self.cfg.speedup:g}"
        intr = f", {len(self.fleet.intruders)} intruders as ADS-B" if self.fleet.intruders else ""
        return (f"sitl-plant: a fleet of {len(self.vehicles)} {self.vehicles[0].airframe.name}, systems 1.."
                f"{len(self.vehicles)}, {self.cfg.rate_hz:g} Hz {clock}, {ends}{intr}")  # fmt: skip

    def summary(self) -> str:
        v = self.vehicles[0]
        sim_s = v.sim.t_us / 1e6
        ratio = f" ({sim_s / self.wall_s:.2f}x)" if self.wall_s > 0 else ""
        steps = v.sim.k * len(self.vehicles)
        rate = f", {steps / self.wall_s:.0f} vehicle-steps/s" if self.wall_s > 0 else ""
        dropped = sum(x.counters.dropped for x in self.vehicles)
        repeats = sum(x.lockstep.marker_repeats for x in self.vehicles)
        waiting = f"; stopped waiting for the controllers of {self.waiting}" if self.waiting else ""
        return (f"sitl-plant: {len(self.vehicles)} vehicles x {v.sim.k} steps, {sim_s:g} s simulated in "
                f"{self.wall_s:.2f} s wall{ratio}{rate}; {dropped} packets dropped; {repeats} marker repeats{waiting}")


def _is_gpi(packet: bytes) -> bool:
    """A packed MAVLink 2 GLOBAL_POSITION_INT (message id in bytes 7-9)."""
    return len(packet) > 10 and packet[0] == 0xFD and packet[7] == GPI_ID and packet[8] == 0 and packet[9] == 0
