"""The MAVLink vehicle: the paper's plant and the built-in autopilot behind ArduPlane's (or PX4's) wire face.

:class:`Vehicle` composes the parts and runs the loop: :mod:`~sitl_plant.transport` (endpoints,
sockets, input budgets, packing and signing, the tlog), :mod:`~sitl_plant.telemetry` (the
messages, their rates, the drop reports), :mod:`~sitl_plant.commands` (commands and modes),
:mod:`~sitl_plant.protocols` (missions, parameters) and :mod:`~sitl_plant.stepping` (the
simulated clock, the faults on the wire, lockstep and real-time pacing). It owns the truth file,
the routing of received packets (target check, then the lockstep handshake, then a handler) and
the one-line description and summary. MAVLink comes from :mod:`apf_mav.mavlink.dialect` only.

Wire behaviour (ArduPlane flavour, the default)
    System 1, component 1; HEARTBEAT type FIXED_WING (1), autopilot ARDUPILOTMEGA (3),
    ``custom_mode`` ArduPlane's mode number; MAVLink 2. With ``--autopilot px4``:
    autopilot PX4 (12), PX4's packed custom_mode, OFFBOARD for GUIDED.

Hardening
    Packets for another system, or for another component of ours, are dropped (broadcast
    target 0 is obeyed, as ArduPilot and PX4 do); the input budgets are the transport's.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from apf_mav.core.airframe import Airframe
from apf_mav.core.geo import GeoOrigin
from apf_mav.core.types import TRAJECTORY_COLUMNS as COLUMNS
from apf_mav.errors import InputError
from apf_mav.mavlink.dialect import ARDUPILOTMEGA

from .autopilot import Autopilot, AutopilotConfig
from .commands import Commands
from .dynamics import Dynamics, PlantState
from .faults import FaultConfig, WireCounters
from .modes import PX4, Mode, mode_name
from .protocols import Mission, MissionProtocol, ParamProtocol, plant_params
from .stepping import Lockstep, Pacer, Sim, WireFaults
from .telemetry import Drops, Telemetry
from .transport import Counters, Endpoint, Handler, Inbox, Link, Outbox, read_datagrams

__all__ = ["DEFAULT_HOME", "Counters", "Stop", "Vehicle", "VehicleConfig", "log"]

DEFAULT_HOME = GeoOrigin(-35.363261, 149.165230, 584.0)  # ArduPilot SITL's test field (CMAC)


# ---- configuration -------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class VehicleConfig:
    """How the vehicle runs (everything the command line sets)."""

    master: Endpoint = Endpoint("udpout", "127.0.0.1", 14550)
    outs: tuple[Endpoint, ...] = ()
    rate_hz: float = 50.0
    speedup: float = 1.0
    lockstep: bool = False
    airborne_alt_m: float | None = None
    start: tuple[float, float, float, float, float] | None = None  # north, east, alt, heading_rad, speed (airborne)
    start_mode: str | None = None  # the mode of an airborne start (default LOITER)
    home: GeoOrigin = DEFAULT_HOME
    atmosphere: str = "isa"  # "isa": the density at home's altitude AMSL and above; "constant": the paper's
    system_id: int = 1
    component_id: int = 1
    bind_host: str | None = None
    tlog: Path | None = None
    truth: Path | None = None
    duration_s: float | None = None
    quiet: bool = False
    faults: FaultConfig = FaultConfig()
    signing_key: bytes | None = field(default=None, repr=False)  # 32 bytes; never printed
    lockstep_resend_s: float | None = None  # None: LOCKSTEP_RESEND_S, or adaptive with loss


class Stop(BaseException):
    """Raised from a signal handler to end the run cleanly. A BaseException, as KeyboardInterrupt is: a SIGTERM that
    lands while pymavlink parses a datagram (``except Exception`` there, for its malformed-input errors) must not
    be swallowed. It was, under load: the plant flew on, was killed 5 s later, and lost its truth file's last
    buffer (a flight's last waypoint missing from its summary)."""


class Vehicle:
    """The plant as a MAVLink vehicle. ``run()`` flies until the duration ends or :class:`Stop`."""

    def __init__(self, config: VehicleConfig, airframe: Airframe, autopilot: AutopilotConfig, *,
                 links: list[Link] | None = None) -> None:  # fmt: skip
        """``links``: endpoints shared with other vehicles (a fleet on one endpoint, :mod:`sitl_plant.fleet`)
        instead of this vehicle's own ``master`` and ``outs``; they are not closed with it."""
        if not (math.isfinite(config.rate_hz) and 1.0 <= config.rate_hz <= 1000.0):
            raise InputError("--rate", f"must be 1..1000 Hz, got {config.rate_hz!r}")
        if not (math.isfinite(config.speedup) and config.speedup > 0):
            raise InputError("--speedup", f"must be a positive number, got {config.speedup!r}")
        self.cfg = config
        self.airframe = airframe
        self.flavour = autopilot.flavour
        if config.atmosphere not in ("isa", "constant"):
            raise InputError("--atmosphere", f"must be isa or constant, got {config.atmosphere!r}")
        origin_alt = config.home.alt_m if config.atmosphere == "isa" else None
        alt = config.airborne_alt_m
        dyn = Dynamics(airframe, origin_alt_m=origin_alt)
        if config.start is not None:  # airborne at a given state, level, with level-flight thrust
            n, e, a, psi, v_eas = config.start  # the equivalent airspeed, as reported
            v = dyn.true_airspeed_mps(v_eas, -a)
            state = PlantState(n, e, -a, psi, v, 0.0, 0.0, dyn.trim_thrust_n(v, down_m=-a))
        elif alt is None:
            state = PlantState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        else:  # at the cruise airspeed: equivalent, as reported
            v = dyn.true_airspeed_mps(autopilot.cruise_speed_mps, -alt)
            state = PlantState(0.0, 0.0, -alt, 0.0, v, 0.0, 0.0, dyn.trim_thrust_n(v, down_m=-alt))
        airborne = alt is not None or config.start is not None
        self.faults = config.faults
        self.ap = Autopilot(airframe, autopilot, state, airborne=airborne, wind_ned_mps=self.faults.wind_ned_mps,
                            origin_alt_m=origin_alt)  # fmt: skip
        if airborne and config.start_mode is not None:
            refused = self.ap.set_mode(Mode[config.start_mode], state, 0.0)
            if refused:
                raise InputError("--start-mode", refused)
        self.sim = Sim(round(1e6 / config.rate_hz), state, self.ap.update(state, 0.0))
        self.counters = Counters()
        self.wire_counters = WireCounters()
        key = config.signing_key
        if key is not None and len(key) != 32:
            raise InputError("--signing-key", "the secret must be 32 bytes")
        # one codec: one sequence and one signing state for sending and every endpoint's parser (replays across links)
        self.codec = ARDUPILOTMEGA.codec(config.system_id, config.component_id, signing_key=key, link_id=0)
        self._tlog: IO[bytes] | None = None
        self._truth: IO[str] | None = None
        self.links: list[Link] = []
        self._own_links = links is None
        try:
            if links is not None:
                self.links = list(links)
            else:
                self.links.append(Link(config.master, config.bind_host, self.codec.new_parser(), master=True))
                for ep in config.outs:
                    self.links.append(Link(ep, config.bind_host, self.codec.new_parser(), master=False))
        except InputError:
            self.close()
            raise
        try:
            if config.tlog is not None:
                self._tlog = open(config.tlog, "wb")  # noqa: SIM115 - closed in close()
            if config.truth is not None:
                self._truth = open(config.truth, "w", encoding="utf-8", newline="")  # noqa: SIM115
                self._truth.write(",".join(COLUMNS) + "\n")
        except OSError as exc:
            self.close()
            raise InputError(str(exc.filename), f"cannot write: {exc.strerror}") from None
        self.outbox = Outbox(self.codec, self._tlog)
        self.drops = Drops(self.counters, self.outbox, self.sim)
        drop = self.drops.drop
        self.inbox = Inbox(self.counters, drop)
        self.wire = WireFaults(self.faults, self.links, self.outbox, self.sim, self.wire_counters)
        self.mission = Mission(self.ap, config.home)
        self.telemetry = Telemetry(self.outbox, self.sim, self.ap, self.mission, self.counters, airframe=airframe,
                                   home=config.home, gps_glitch=self.faults.gps_glitch, flavour=self.flavour,
                                   system_id=config.system_id)  # fmt: skip
        self.missions = MissionProtocol(self.mission, self.outbox, self.telemetry.send_mission_current)
        params = ParamProtocol(plant_params(airframe, self.ap, config.system_id), self.outbox)
        commands = Commands(self.outbox, self.sim, self.ap, self.telemetry, drop, flavour=self.flavour)
        self._handlers: dict[str, Handler] = {**commands.handlers(), **self.missions.handlers(), **params.handlers()}
        self.lockstep = Lockstep(self.sim, self.wire, self.telemetry.build_heartbeat, drop,
                                 resend_s=config.lockstep_resend_s, loss=self.faults.loss)  # fmt: skip
        self.pacer = Pacer(self.sim, config.speedup)
        self.wall_s = 0.0

    # ---- the loop ---------------------------------------------------------------------------
    def run(self) -> None:
        """Fly until ``duration_s`` of simulated time has passed (forever without one) or Stop."""
        end_us = None if self.cfg.duration_s is None else round(self.cfg.duration_s * 1e6)
        sim, wire, telemetry = self.sim, self.wire, self.telemetry
        start = time.monotonic()
        self.pacer.restart()
        try:
            while end_us is None or sim.t_us < end_us:
                self._begin_step()
                if self.cfg.lockstep and not wire.blackout_now():
                    telemetry.send_due()
                    wire.flush(marker=self.outbox.pack(self.lockstep.marker()))
                    self.lockstep.wait_for_reply(self._drain, self._poll)
                    self.pacer.restart()
                else:  # real time, or a lockstep blackout (paced as real time x --speedup, nobody to wait for)
                    self.pacer.pace(self._poll)
                    self._drain()
                    telemetry.send_due()
                    wire.flush()
                self._advance()
            self._begin_step()
            telemetry.send_due()
            wire.flush()
        finally:
            self.wall_s = time.monotonic() - start

    def _begin_step(self) -> None:
        """A new step: fresh input budgets and fault ordinals; release what the latency held back."""
        for link in self.links:
            link.new_window()
        self.wire.begin_step(self._act)

    def _advance(self) -> None:
        sim = self.sim
        t_s = sim.t_s
        d = self.ap.update(sim.state, t_s)
        sim.demand = d
        self.telemetry.after_autopilot()
        if self._truth is not None:
            s = sim.state
            wp = self.mission.wp_index()
            eas = self.ap.dynamics.eas_mps(s)  # the airspeed as reported and judged: equivalent
            row = (t_s, s.north_m, s.east_m, -s.down_m, s.heading_rad, eas, s.gamma_rad, s.bank_rad, s.thrust_n,
                   s.load_factor(), d.gamma_rad, d.bank_rad, d.thrust_n)  # fmt: skip
            tail = (d.heading_rad, d.speed_mps, d.load_factor)
            self._truth.write(",".join(map(repr, row)) + f",{wp}," + ",".join(map(repr, tail)) + "\n")
        sim.state = self.ap.step_plant(sim.state, d, sim.dt_s)
        sim.advance()

    def _poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for datagrams and queue the packets they carry (within the step's budget)."""
        wire = self.wire
        for link, data, addr in read_datagrams(self.links, timeout_s):
            delay_us = wire.incoming(data)
            if delay_us is not None:
                self.inbox.arrive(link, data, addr, delay_us)
        self.missions.retry()
        wire.flush()

    def _drain(self, until_reply: bool = False) -> None:
        """Handle queued packets in order; in lockstep stop right after the step's reply."""
        wire = self.wire
        delayed = wire.in_delay is not None
        queue = self.inbox.queue
        while queue:
            item = queue.popleft()
            if self._admit(item.link, item.msg):
                if not delayed:
                    self._act(item.msg)
                elif not wire.hold(item.msg, item.end, item.delay_us):
                    self.drops.drop("overload", "Dropped datagrams over the input budget")
            if item.end and not delayed:
                wire.flush()
            if until_reply and self.lockstep.replied:
                break
        wire.release_in(self._act)
        wire.flush()

    def _admit(self, link: Link, msg: Any) -> bool:
        """On arrival: record, check the target, do the lockstep handshake. True: act on it (now or delayed)."""
        kind = msg.get_type()
        self.outbox.record(msg, kind)
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.cfg.system_id):
            self.drops.drop("wrong_target", f"Dropped {kind} for system {target}")
            return False
        component = getattr(msg, "target_component", None)
        if target == self.cfg.system_id and component not in (None, 0, self.cfg.component_id):
            self.drops.drop("wrong_target", f"Dropped {kind} for component {component}")
            return False
        if self.cfg.lockstep:
            return self.lockstep.admit(link, msg, kind)
        return True

    def _act(self, msg: Any) -> None:
        handler = self._handlers.get(msg.get_type())
        if handler is not None:
            handler(msg)

    def close(self) -> None:
        for link in self.links if self._own_links else ():
            link.close()
        for fh in (self._tlog, self._truth):
            if fh is not None:
                fh.close()

    def describe(self) -> str:
        ends = ", ".join(str(link.endpoint) for link in self.links)
        clock = "lockstep" if self.cfg.lockstep else f"real time x{self.cfg.speedup:g}"
        start = f"airborne at {self.cfg.airborne_alt_m:g} m" if self.cfg.airborne_alt_m is not None else "on the ground"
        extra = "; signed (MAVLink 2 signing)" if self.codec.signed else ""
        faults = self.faults.describe()
        if faults:
            extra += f"; faults: {faults}"
        return (f"sitl-plant: {self.airframe.name} as {'PX4' if self.flavour == PX4 else 'ArduPlane'} system "
                f"{self.cfg.system_id}, {start}, mode {mode_name(self.flavour, self.ap.mode)}, {self.cfg.rate_hz:g} Hz "
                f"{clock}, endpoints {ends}{extra}")  # fmt: skip

    def summary(self) -> str:
        """One line at the end of a run: steps, speed, drops and what the faults did."""
        sim_s = self.sim.t_us / 1e6
        ratio = f" ({sim_s / self.wall_s:.2f}x)" if self.wall_s > 0 else ""
        text = f"sitl-plant: {self.sim.k} steps, {sim_s:g} s simulated in {self.wall_s:.2f} s wall{ratio}; "
        text += self.counters.describe()
        if self.cfg.lockstep:
            reply_s = self.lockstep.reply_wall_s
            smoothed = f", reply time {1000 * reply_s:.2f} ms" if reply_s is not None else ""
            text += f"; lockstep: {self.lockstep.marker_repeats} marker repeats{smoothed}"
        if self.wire.wire is not None:
            text += "; wire: " + self.wire_counters.describe()
        return text


def log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
