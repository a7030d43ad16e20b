"""The MAVLink vehicle: the paper's plant and the built-in autopilot behind ArduPlane's (or PX4's) wire face.

It reaches MAVLink only through :mod:`apf_mav.mavlink.dialect`. It owns the UDP sockets,
the telemetry scheduler, the command, mission and parameter handlers, the drop
counters, the tlog and truth files, and the two clocks (real time and lockstep).

Wire behaviour (ArduPlane flavour, the default)
    System 1, component 1; HEARTBEAT type FIXED_WING (1), autopilot ARDUPILOTMEGA (3),
    ``custom_mode`` ArduPlane's mode number; MAVLink 2. With ``--autopilot px4``:
    autopilot PX4 (12), PX4's packed custom_mode, OFFBOARD for GUIDED.

Endpoints
    ``udpout:HOST:PORT`` (also ``udp:HOST:PORT`` and bare ``HOST:PORT``, MAVProxy's
    ``--out`` sense) sends to HOST:PORT from an ephemeral port on 127.0.0.1 (on 0.0.0.0
    if HOST is not a loopback address, or ``--bind``) and accepts whatever comes back.
    ``udpin:HOST:PORT`` binds HOST:PORT and answers whoever sent last. Every packet goes
    to every endpoint; the packets of one step leave as one datagram per endpoint.

Telemetry (rates in simulated time; MAV_CMD_SET_MESSAGE_INTERVAL changes them, at most
one message per physics step)
    HEARTBEAT 1 Hz, SYS_STATUS 1, SYSTEM_TIME 1, MISSION_CURRENT 1, GPS_RAW_INT 2,
    VFR_HUD 4, ATTITUDE 10, GLOBAL_POSITION_INT 10, LOCAL_POSITION_NED 10; on request
    (MAV_CMD_REQUEST_MESSAGE, or an interval) also ATTITUDE_QUATERNION, HOME_POSITION,
    GPS_GLOBAL_ORIGIN, EXTENDED_SYS_STATE, AUTOPILOT_VERSION. ``time_boot_ms`` is the
    simulated time. ATTITUDE pitch is gamma + the airframe's pitch offset; its rates are
    body rates from the Euler-angle rates of the model.

Drops (counted in SYS_STATUS and announced by a STATUSTEXT at most once a second per kind)
    ``errors_count1`` undecodable data and bad CRCs, ``errors_count2`` packets whose
    target_system is neither 0 nor ours, ``errors_count3`` SET_ATTITUDE_TARGET with a
    non-finite value or a non-unit quaternion, ``errors_count4`` stale lockstep replies;
    ``errors_comm`` is their sum, with unsigned or badly signed packets (``--signing-key``)
    and datagrams over the input budget, and ``drop_rate_comm`` their share of all packets
    received (centi-percent).

Faults (``sitl_plant.faults``; all in simulated time, seeded, reproducible in lockstep)
    Loss, latency and jitter each way, a blackout, a GPS glitch and a constant wind. In
    lockstep the marker and the reply are the clock: loss applies to them (the plant
    repeats the marker after ``--lockstep-resend-ms`` of wall silence), latency does not;
    telemetry reaches the controller ``latency`` late and what it sends acts ``latency``
    late. During a blackout the plant flies on its own at ``--speedup`` times real time.

Signing (``--signing-key``)
    Everything sent is signed; everything received unsigned or wrongly signed is dropped
    (counted). The signature is checked before the timestamp bookkeeping, a new stream's
    first timestamp may be at most 60 s behind the plant's signing clock, and a stream's
    timestamps must increase (no replays).

Hardening
    Packets for another system, or for another component of ours, are dropped (broadcast
    target 0 is obeyed, as ArduPilot and PX4 do). Work per step is bounded: at most
    ``READS_PER_STEP`` datagrams read per endpoint, ``PEER_DATAGRAMS_PER_STEP`` parsed from
    the endpoint's peer and ``OTHER_DATAGRAMS_PER_STEP`` from anyone else; the rest are
    dropped and counted. Every queue is bounded.

Lockstep (``--lockstep``)
    Simulated time advances only as the controller on the master endpoint answers.
    For each step k at ``t_k = k * dt``:

    1. the plant sends the telemetry due at ``t_k`` (``time_boot_ms = t_k`` in ms) and
       then the step marker ``TIMESYNC(tc1=0, ts1=t_k in ns)``, all in one datagram;
    2. it handles everything that arrives, in order, until the reply for step k comes
       from the master endpoint: ``SET_ATTITUDE_TARGET`` with ``time_boot_ms == t_k``
       (ms), or, when the controller has nothing to command, ``TIMESYNC`` with
       ``tc1 != 0`` and ``ts1`` equal to the marker's. Commands (arm, mode, mission ...)
       sent before the reply act at step k; anything after it waits for step k + 1;
    3. it applies the reply, integrates exactly one step and goes on with k + 1.

    A SET_ATTITUDE_TARGET that does not echo ``t_k``, and a TIMESYNC reply with another
    ``ts1``, are stale: counted, never applied. Without a reply for 0.5 s (wall; adaptive
    with ``--loss``, or ``--lockstep-resend-ms``) the plant repeats the marker (with a
    HEARTBEAT at most every 0.5 s), so a controller may start late. The
    trajectory is a function of the commands and their steps only: two runs with the
    same controller give identical truth files. ``sitl_plant.lockstep`` is the
    controller-side helper.
"""

from __future__ import annotations

import collections
import ipaddress
import math
import select
import socket
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

from apf_mav.core.airframe import Airframe
from apf_mav.core.frames import euler_to_quaternion
from apf_mav.core.geo import GeoOrigin, geodetic_to_ned, ned_to_geodetic
from apf_mav.core.types import TRAJECTORY_COLUMNS as COLUMNS
from apf_mav.errors import InputError
from apf_mav.mavlink.dialect import ARDUPILOTMEGA

from .autopilot import Autopilot, AutopilotConfig, Demand, NavTarget
from .dynamics import PlantState
from .faults import DelayLine, FaultConfig, Wire, WireCounters, datagram_key
from .modes import Mode, decode_custom_mode, decode_px4, encode_custom_mode, mode_name

M = ARDUPILOTMEGA.module
ARDUPILOT = "ardupilot"
PX4 = "px4"
FORCE_DISARM_MAGIC = 21196
LOCKSTEP_RESEND_S = 0.5  # repeat the marker after this much wall silence; with --loss, adaptively:
LOSSY_RESEND_FIRST_S = 0.02  # until a reply time is known
LOSSY_RESEND_MARGIN_S = 0.002  # 1.5 x the smoothed reply time plus this; x1.5 after a step that needed a repeat
HEARTBEAT_RESEND_S = 0.5  # repeats carry a HEARTBEAT at most this often
MAX_DATAGRAM_BYTES = 4096  # larger datagrams are not parsed (one MAVLink 2 packet is at most 280 bytes)
READS_PER_STEP = 2048  # datagrams read per endpoint per step; more wait in (or overflow) the socket buffer
PEER_DATAGRAMS_PER_STEP = 256  # datagrams parsed per step from an endpoint's peer ...
OTHER_DATAGRAMS_PER_STEP = 32  # ... and from any other address; the rest are dropped, counted
MAX_INBOX = 4096  # packets waiting to be handled
MAX_DELAYED = 4096  # datagrams (out, per endpoint) or packets (in) held back by --latency-ms
MAX_MISSION_ITEMS = 1000
MISSION_RETRY_S = 1.0
MISSION_RETRIES = 5

DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
}
SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
GLOBAL_FRAMES = {
    M.MAV_FRAME_GLOBAL,
    M.MAV_FRAME_GLOBAL_INT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}
AMSL_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT}


# ---- endpoints ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Endpoint:
    """One UDP endpoint: ``udpout`` sends to (host, port); ``udpin`` binds it and answers the last sender."""

    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(url: str, where: str) -> Endpoint:
    """``udpout:HOST:PORT``, ``udp:HOST:PORT`` (= udpout), ``udpin:HOST:PORT`` or ``HOST:PORT``."""
    parts = url.split(":")
    if len(parts) == 2:
        parts = ["udpout", *parts]
    if len(parts) != 3 or parts[0] not in ("udpout", "udp", "udpin"):
        raise InputError(where, f"expected udpout:HOST:PORT or udpin:HOST:PORT, got {url!r}")
    kind, host, port_text = parts
    host = "127.0.0.1" if host == "localhost" else host
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise InputError(where, f"host must be an IPv4 address or localhost, got {host!r} in {url!r}") from None
    if not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise InputError(where, f"port must be 1..65535, got {port_text!r} in {url!r}")
    return Endpoint("udpout" if kind == "udp" else kind, host, int(port_text))


class Link:
    """A UDP socket, its own MAVLink parser, the peer it sends to and its per-step input budget.

    ``parser`` comes from the codec (:meth:`Codec.new_parser`), so every link shares its signing state.
    """

    def __init__(self, endpoint: Endpoint, bind_host: str | None, master: bool, parser: Any) -> None:
        self.endpoint = endpoint
        self.master = master
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.peer: tuple[str, int] | None
        try:
            if endpoint.kind == "udpin":
                self.sock.bind((endpoint.host, endpoint.port))
                self.peer = None
            else:
                if bind_host is None:
                    bind_host = "127.0.0.1" if ipaddress.ip_address(endpoint.host).is_loopback else "0.0.0.0"
                self.sock.bind((bind_host, 0))
                self.peer = (endpoint.host, endpoint.port)
        except OSError as exc:
            self.sock.close()
            raise InputError(str(endpoint), f"cannot bind: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self.parser = parser
        self.reads = 0  # this step's datagrams read, parsed from the peer, parsed from others
        self.parsed_peer = 0
        self.parsed_other = 0

    def send(self, data: bytes) -> None:
        if self.peer is not None:
            try:
                self.sock.sendto(data, self.peer)
            except OSError:
                pass  # nobody listening (yet): UDP carries on

    def close(self) -> None:
        self.sock.close()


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


class MissionItem(NamedTuple):
    """One stored mission item, as MISSION_ITEM_INT carries it (x, y in 1e-7 degrees for global frames)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


@dataclass
class Counters:
    received: int = 0
    bad_data: int = 0
    wrong_target: int = 0
    invalid_setpoint: int = 0
    stale_lockstep: int = 0
    bad_signature: int = 0
    overload: int = 0

    @property
    def dropped(self) -> int:
        return (self.bad_data + self.wrong_target + self.invalid_setpoint + self.stale_lockstep + self.bad_signature
                + self.overload)  # fmt: skip

    def describe(self) -> str:
        return (f"received {self.received} packets; dropped: bad data {self.bad_data}, wrong target "
                f"{self.wrong_target}, invalid setpoint {self.invalid_setpoint}, stale lockstep {self.stale_lockstep}, "
                f"bad signature {self.bad_signature}, overload {self.overload}")  # fmt: skip


class _In(NamedTuple):
    """A received packet waiting to be handled."""

    link: Link
    msg: Any
    end: bool  # the last packet of its datagram (replies to one datagram leave as one)
    delay_us: int  # --latency-ms drawn for its datagram


@dataclass
class _Upload:
    count: int
    peer: tuple[int, int]
    items: list[MissionItem]
    last_request_wall: float
    retries: int = 0


class Stop(Exception):
    """Raised from a signal handler to end the run cleanly."""


class Vehicle:
    """The plant as a MAVLink vehicle. ``run()`` flies until the duration ends or :class:`Stop`."""

    def __init__(self, config: VehicleConfig, airframe: Airframe, autopilot: AutopilotConfig) -> None:
        if not (math.isfinite(config.rate_hz) and 1.0 <= config.rate_hz <= 1000.0):
            raise InputError("--rate", f"must be 1..1000 Hz, got {config.rate_hz!r}")
        if not (math.isfinite(config.speedup) and config.speedup > 0):
            raise InputError("--speedup", f"must be a positive number, got {config.speedup!r}")
        self.cfg = config
        self.airframe = airframe
        self.flavour = autopilot.flavour
        self.dt_us = round(1e6 / config.rate_hz)
        self.dt_s = self.dt_us / 1e6
        self.k = 0
        self.t_us = 0
        alt = config.airborne_alt_m
        from .dynamics import Dynamics

        if config.start is not None:  # airborne at a given state, level, with level-flight thrust
            n, e, a, psi, v = config.start
            self.state = PlantState(n, e, -a, psi, v, 0.0, 0.0, Dynamics(airframe).trim_thrust_n(v))
        elif alt is None:
            self.state = PlantState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        else:
            v = autopilot.cruise_speed_mps
            self.state = PlantState(0.0, 0.0, -alt, 0.0, v, 0.0, 0.0, Dynamics(airframe).trim_thrust_n(v))
        airborne = alt is not None or config.start is not None
        self.faults = config.faults
        self.ap = Autopilot(airframe, autopilot, self.state, airborne=airborne, wind_ned_mps=self.faults.wind_ned_mps)
        if airborne and config.start_mode is not None:
            refused = self.ap.set_mode(Mode[config.start_mode], self.state, 0.0)
            if refused:
                raise InputError("--start-mode", refused)
        self.demand: Demand = self.ap.update(self.state, 0.0)
        self.counters = Counters()
        self.wire_counters = WireCounters()
        key = config.signing_key
        if key is not None and len(key) != 32:
            raise InputError("--signing-key", "the secret must be 32 bytes")
        # one codec: one sequence and one signing state for sending and every endpoint's parser (replays across links)
        self.codec = ARDUPILOTMEGA.codec(config.system_id, config.component_id, signing_key=key, link_id=0)
        self.mav = self.codec.mav
        self._signed = self.codec.signed
        self._tlog: IO[bytes] | None = None
        self._truth: IO[str] | None = None
        self.links: list[Link] = []
        try:
            self.links.append(Link(config.master, config.bind_host, True, self.codec.new_parser()))
            for ep in config.outs:
                self.links.append(Link(ep, config.bind_host, False, self.codec.new_parser()))
        except InputError:
            self.close()
            raise
        self._wire = Wire(self.faults) if self.faults.wire else None
        n = len(self.links)
        self._out_delay: list[DelayLine[bytes]] | None = None
        self._in_delay: DelayLine[tuple[Link, Any, bool]] | None = None
        if self.faults.latency_ms > 0:
            self._out_delay = [DelayLine(MAX_DELAYED) for _ in range(n)]
            self._in_delay = DelayLine(MAX_DELAYED)
        self._out_ordinal = [0] * n
        self._marker_ordinal = [0] * n
        self._in_seen: dict[int, int] = {}
        # marker repeat: fixed (the flag, or 0.5 s), or with --loss adaptive: 1.5 x the smoothed wall time from
        # a marker to its reply + 2 ms, measured on steps without a repeat (Karn), and 1.5 times longer after each
        # step that needed one (so it also finds a slow controller). The interval stays constant within a
        # step: losses are random, not congestion. A repeat never changes the trajectory (see faults.py).
        self._resend_fixed = config.lockstep_resend_s is not None or self.faults.loss == 0
        default_resend_s = LOCKSTEP_RESEND_S if self.faults.loss == 0 else LOSSY_RESEND_FIRST_S
        self._resend_s = config.lockstep_resend_s or default_resend_s
        self._reply_wall_s: float | None = None
        self.marker_repeats = 0
        self._next_heartbeat_resend = 0.0
        self._wall0 = 0.0
        self._k0 = 0
        self.wall_s = 0.0
        self._outbox: list[bytes] = []
        self._inbox: collections.deque[_In] = collections.deque()
        self._interval_us: dict[int, int] = {mid: round(1e6 / hz) for mid, hz in DEFAULT_RATES_HZ.items()}
        self._next_due_us: dict[int, int] = dict.fromkeys(self._interval_us, 0)
        self._builders: dict[int, Callable[[], Any]] = self._make_builders()
        self._last_drop_text_us: dict[str, int] = {}
        self._unix_start_us = int(time.time() * 1e6)
        self._step_replied = False
        self._mission: list[MissionItem] = [self._home_item()]
        self._upload: _Upload | None = None
        self._last_mission_current = -2
        self._params = self._make_params()
        self._handler_table = self._handlers()
        try:
            if config.tlog is not None:
                self._tlog = open(config.tlog, "wb")  # noqa: SIM115 - closed in close()
            if config.truth is not None:
                self._truth = open(config.truth, "w", encoding="utf-8", newline="")  # noqa: SIM115
                self._truth.write(",".join(COLUMNS) + "\n")
        except OSError as exc:
            self.close()
            raise InputError(str(exc.filename), f"cannot write: {exc.strerror}") from None

    # ---- the loop ---------------------------------------------------------------------------
    def run(self) -> None:
        """Fly until ``duration_s`` of simulated time has passed (forever without one) or Stop."""
        end_us = None if self.cfg.duration_s is None else round(self.cfg.duration_s * 1e6)
        start = time.monotonic()
        self._pace_restart()
        try:
            while end_us is None or self.t_us < end_us:
                self._begin_step()
                if self.cfg.lockstep and not self._blackout_now():
                    self._send_due()
                    self._flush(marker=self._pack(self._marker()))
                    self._wait_for_reply()
                    self._pace_restart()
                else:  # real time, or a lockstep blackout (paced as real time x --speedup, nobody to wait for)
                    self._pace()
                    self._drain()
                    self._send_due()
                    self._flush()
                self._advance()
            self._begin_step()
            self._send_due()
            self._flush()
        finally:
            self.wall_s = time.monotonic() - start

    def _pace_restart(self) -> None:
        self._wall0 = time.monotonic()
        self._k0 = self.k

    def _pace(self) -> None:
        """Wait (handling input) until the wall time of step k in real time x --speedup."""
        target = self._wall0 + (self.k - self._k0) * self.dt_s / self.cfg.speedup
        while True:
            now = time.monotonic()
            if now >= target:
                break
            self._poll(target - now)
        if now - target > 1.0:  # fell far behind (suspended?): carry on from now
            self._wall0 += now - target

    def _begin_step(self) -> None:
        """A new step: fresh input budgets and fault ordinals; release what the latency held back."""
        for link in self.links:
            link.reads = link.parsed_peer = link.parsed_other = 0
        if self._wire is None:
            return
        n = len(self.links)
        self._out_ordinal = [0] * n
        self._marker_ordinal = [0] * n
        self._in_seen.clear()
        if self._out_delay is not None:
            blackout = self._blackout_now()
            for link, line in zip(self.links, self._out_delay):
                for data in line.pop_due(self.t_us):
                    if blackout:
                        self.wire_counters.out_blackout += 1
                    else:
                        link.send(self._resign(data) if self._signed else data)
        self._release_in()

    def _blackout_now(self) -> bool:
        b = self.faults.blackout
        return b is not None and b.active(self.t_us)

    def _advance(self) -> None:
        t_s = self.t_us / 1e6
        d = self.ap.update(self.state, t_s)
        self.demand = d
        self._after_autopilot()
        if self._truth is not None:
            s = self.state
            wp = self._wp_index()
            row = (t_s, s.north_m, s.east_m, -s.down_m, s.heading_rad, s.airspeed_mps, s.gamma_rad, s.bank_rad,
                   s.thrust_n, s.load_factor(), d.gamma_rad, d.bank_rad, d.thrust_n)  # fmt: skip
            tail = (d.heading_rad, d.speed_mps, d.load_factor)
            self._truth.write(",".join(map(repr, row)) + f",{wp}," + ",".join(map(repr, tail)) + "\n")
        self.state = self.ap.step_plant(self.state, d, self.dt_s)
        self.k += 1
        self.t_us = self.k * self.dt_us

    def _wait_for_reply(self) -> None:
        self._step_replied = False
        sent = time.monotonic()
        repeated = False
        interval = self._resend_s
        deadline = sent + interval
        while True:
            self._drain(until_reply=True)
            if self._step_replied:
                if not self._resend_fixed:
                    self._adapt_resend(None if repeated else time.monotonic() - sent)
                return
            now = time.monotonic()
            if now >= deadline:  # the marker or the reply was lost, or nobody is there yet: repeat the marker
                marker = b""
                if now >= self._next_heartbeat_resend:  # with it, so a ground station can find the vehicle
                    marker = self._pack(self._build_heartbeat())
                    self._next_heartbeat_resend = now + HEARTBEAT_RESEND_S
                # packed after the heartbeat it follows: signing timestamps must rise in the order sent
                marker += self._pack(self._marker())
                for link in self.links:  # a new input window, so a flood cannot starve the reply for good
                    link.reads = link.parsed_peer = link.parsed_other = 0
                self._flush(marker=marker)
                self.marker_repeats += 1
                repeated = True
                deadline = now + interval
            self._poll(deadline - now)

    def _adapt_resend(self, reply_s: float | None) -> None:
        """With --loss: the marker repeat interval of the next step (``reply_s`` None: this step needed a repeat)."""
        if reply_s is None:
            self._resend_s = min(LOCKSTEP_RESEND_S, 1.5 * self._resend_s)
            return
        avg = self._reply_wall_s
        self._reply_wall_s = avg = reply_s if avg is None else 0.875 * avg + 0.125 * reply_s
        self._resend_s = min(LOCKSTEP_RESEND_S, 1.5 * avg + LOSSY_RESEND_MARGIN_S)

    def _poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for datagrams and queue the packets they carry (within the step's budget)."""
        socks = [link.sock for link in self.links if link.reads < READS_PER_STEP]
        if not socks:  # every endpoint has used its budget: the rest waits in the socket buffers
            time.sleep(max(0.0, timeout_s))
            return
        ready, _, _ = select.select(socks, [], [], max(0.0, timeout_s))
        for link in self.links:
            if link.sock not in ready:
                continue
            while link.reads < READS_PER_STEP:
                try:
                    data, addr = link.sock.recvfrom(65535)
                except OSError:  # BlockingIOError (nothing left), InterruptedError, ICMP errors
                    break
                link.reads += 1
                self._arrive(link, data, addr)
        self._mission_retry()
        self._flush()

    def _arrive(self, link: Link, data: bytes, addr: tuple[str, int]) -> None:
        """One datagram off the socket: the faults on the way in, then the input budget, then parsing."""
        delay_us = 0
        wire = self._wire
        if wire is not None:
            wc = self.wire_counters
            wc.in_datagrams += 1
            if self._blackout_now():
                wc.in_blackout += 1
                return
            if wire.cfg.loss or wire.cfg.latency_ms:
                key = datagram_key(data)
                occurrence = self._in_seen.get(key, 0)
                self._in_seen[key] = occurrence + 1
                drawn = wire.incoming(self.k, key, occurrence)
                if drawn is None:
                    wc.in_lost += 1
                    return
                delay_us = drawn
        if addr == link.peer:
            link.parsed_peer += 1
            over = link.parsed_peer > PEER_DATAGRAMS_PER_STEP
        else:
            link.parsed_other += 1
            over = link.parsed_other > OTHER_DATAGRAMS_PER_STEP
        if over or len(data) > MAX_DATAGRAM_BYTES:
            self.counters.received += 1
            self._drop("overload", "Dropped datagrams over the input budget")
            return
        self._receive(link, data, addr, delay_us)

    def _receive(self, link: Link, data: bytes, addr: tuple[str, int] | None = None, delay_us: int = 0) -> None:
        parser = link.parser
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input even when robust
            msgs = []
            parser.reset()
            self.counters.received += 1
            self._drop("bad_data", "Dropped undecodable MAVLink data")
        if parser.buf_len() > 0:  # a packet cut short: UDP does not continue it in the next datagram
            parser.reset()
            self.counters.received += 1
            self._drop("bad_data", "Dropped bad MAVLink data or CRC")
        valid: list[_In] = []
        for msg in msgs:
            self.counters.received += 1
            if msg.get_type() == "BAD_DATA":
                if getattr(msg, "reason", "") == "Invalid signature":
                    self._drop("bad_signature", "Dropped unsigned or badly signed packet")
                else:
                    self._drop("bad_data", "Dropped bad MAVLink data or CRC")
                continue
            if len(self._inbox) + len(valid) >= MAX_INBOX:
                self._drop("overload", "Dropped datagrams over the input budget")
                continue
            valid.append(_In(link, msg, False, delay_us))
        if valid:
            valid[-1] = valid[-1]._replace(end=True)
            self._inbox.extend(valid)
            if link.endpoint.kind == "udpin" and addr is not None:
                link.peer = addr  # answer the last sender of something valid (garbage cannot steal the link)

    def _drain(self, until_reply: bool = False) -> None:
        """Handle queued packets in order; in lockstep stop right after the step's reply."""
        delayed = self._in_delay
        while self._inbox:
            item = self._inbox.popleft()
            if self._admit(item.link, item.msg):
                if delayed is None:
                    self._act(item.link, item.msg)
                elif not delayed.push(self.t_us + item.delay_us, (item.link, item.msg, item.end)):
                    self._drop("overload", "Dropped datagrams over the input budget")
            if item.end and delayed is None:
                self._flush()
            if until_reply and self._step_replied:
                break
        self._release_in()
        self._flush()

    def _release_in(self) -> None:
        """Handle the packets whose --latency-ms has run out (lost if that falls in a blackout)."""
        if self._in_delay is None:
            return
        blackout = self._blackout_now()
        for link, msg, end in self._in_delay.pop_due(self.t_us):
            if blackout:
                self.wire_counters.in_blackout += end
                continue
            self._act(link, msg)
            if end:
                self._flush()

    def close(self) -> None:
        for link in self.links:
            link.close()
        for fh in (self._tlog, self._truth):
            if fh is not None:
                fh.close()

    # ---- output ------------------------------------------------------------------------------
    def _pack(self, msg: Any) -> bytes:
        """Pack (and sign) one packet, advance the sequence number, record it in the tlog."""
        buf = self.codec.pack(msg)
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + buf)
        return buf

    def _send(self, msg: Any) -> None:
        self._outbox.append(self._pack(msg))

    def _resign(self, data: bytes) -> bytes:
        """Sign a held-back datagram's packets afresh as it leaves.

        In lockstep the marker overtakes the telemetry that --latency-ms holds back; signed when packed,
        that telemetry would arrive with older timestamps than the marker before it, and a receiver that
        checks signatures would refuse it as a replay. The signature is made on the wire instead.
        """
        return self.codec.resign(data)

    def _flush(self, marker: bytes | None = None) -> None:
        """Send what is queued as one datagram per endpoint (and the lockstep marker, packed, last)."""
        data = b"".join(self._outbox)
        self._outbox.clear()
        if not data and marker is None:
            return
        if self._wire is None:
            payload = data + marker if marker is not None else data
            for link in self.links:
                link.send(payload)
            return
        for i, link in enumerate(self.links):
            if marker is None:
                self._emit(i, link, data, marker=False)
            elif self._out_delay is not None:  # latency holds the data back; the marker is the clock
                if data:
                    self._emit(i, link, data, marker=False)
                self._emit(i, link, marker, marker=True)
            else:
                self._emit(i, link, data + marker, marker=True)

    def _emit(self, i: int, link: Link, data: bytes, marker: bool) -> None:
        """One datagram through the faults: blackout, loss, latency."""
        wc = self.wire_counters
        wc.out_datagrams += 1
        ordinals = self._marker_ordinal if marker else self._out_ordinal
        ordinal = ordinals[i]
        ordinals[i] = ordinal + 1
        if self._blackout_now():
            wc.out_blackout += 1
            return
        assert self._wire is not None
        delay_us = self._wire.outgoing(i, self.k, ordinal, marker)
        if delay_us is None:
            wc.out_lost += 1
            return
        line = None if marker or self._out_delay is None else self._out_delay[i]
        if line is None or (delay_us == 0 and not len(line)):
            link.send(data)
        elif not line.push(self.t_us + delay_us, data):
            wc.out_overflow += 1

    def _statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self._send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def _drop(self, kind: str, text: str) -> None:
        setattr(self.counters, kind, getattr(self.counters, kind) + 1)
        last = self._last_drop_text_us.get(kind)
        if last is None or self.t_us - last >= 1_000_000:
            self._last_drop_text_us[kind] = self.t_us
            self._statustext(f"{text} ({getattr(self.counters, kind)})", M.MAV_SEVERITY_WARNING)

    def _marker(self) -> Any:
        return self.mav.timesync_encode(0, self.t_us * 1000)

    def _send_due(self) -> None:
        t = self.t_us
        for mid, interval in self._interval_us.items():
            if interval <= 0 or t < self._next_due_us.get(mid, 0):
                continue
            nxt = self._next_due_us.get(mid, 0) + interval
            self._next_due_us[mid] = nxt if nxt > t else t + interval
            self._send(self._builders[mid]())

    def _after_autopilot(self) -> None:
        ap = self.ap
        for text in ap.events:
            severity = M.MAV_SEVERITY_CRITICAL if text.startswith("Failsafe") else M.MAV_SEVERITY_INFO
            self._statustext(text, severity)
        ap.events.clear()
        for seq in ap.reached:
            self._send(self.mav.mission_item_reached_encode(seq))
        ap.reached.clear()
        if ap.mode_changes:
            ap.mode_changes.clear()
            self._send(self._build_heartbeat())
        current = self._wp_index()
        if current != self._last_mission_current:
            self._last_mission_current = current
            self._send(self._build_mission_current())

    # ---- telemetry builders ------------------------------------------------------------------
    def _make_builders(self) -> dict[int, Callable[[], Any]]:
        return {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._build_heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._build_sys_status,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._build_system_time,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self._build_mission_current,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._build_gps_raw_int,
            M.MAVLINK_MSG_ID_VFR_HUD: self._build_vfr_hud,
            M.MAVLINK_MSG_ID_ATTITUDE: self._build_attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._build_attitude_quaternion,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._build_global_position_int,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._build_local_position_ned,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._build_home_position,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._build_gps_global_origin,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._build_extended_sys_state,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._build_autopilot_version,
        }

    @property
    def _t_ms(self) -> int:
        return self.t_us // 1000

    def _velocity_ned(self) -> tuple[float, float, float]:
        """Ground velocity: air-relative velocity plus the wind (none on the take-off run, which is in still air)."""
        s = self.state
        vh = s.airspeed_mps * math.cos(s.gamma_rad)
        on_wheels = not self.ap.airborne and s.down_m >= 0.0 and s.airspeed_mps < self.airframe.speed_min_mps
        wn, we, wd = (0.0, 0.0, 0.0) if on_wheels else self.ap.dynamics.wind_ned_mps
        return (
            vh * math.cos(s.heading_rad) + wn,
            vh * math.sin(s.heading_rad) + we,
            -s.airspeed_mps * math.sin(s.gamma_rad) + wd,
        )

    def _euler_rates(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) rates of the model under the last demand (zero while sitting still)."""
        if self.ap.idle_on_ground or (not self.ap.airborne and self.state.down_m >= 0.0):
            return 0.0, 0.0, 0.0
        d = self.demand
        tc, bc, gc = self.ap.dynamics.saturate(d.thrust_n, d.bank_rad, d.gamma_rad)
        der = self.ap.dynamics.derivatives(self.state, tc, bc, gc)
        return der[6], der[5], der[3]

    def _attitude(self) -> tuple[float, float, float, float, float, float]:
        s = self.state
        roll, pitch, yaw = s.bank_rad, s.gamma_rad + self.airframe.pitch_offset_rad, s.heading_rad
        droll, dpitch, dyaw = self._euler_rates()
        sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
        p = droll - dyaw * sp
        q = dpitch * cr + dyaw * sr * cp
        r = -dpitch * sr + dyaw * cr * cp
        return roll, pitch, yaw, p, q, r

    def _reported_ne(self) -> tuple[float, float]:
        """The position the telemetry reports: the true one, off by the GPS glitch while it lasts."""
        s = self.state
        glitch = self.faults.gps_glitch
        if glitch is None:
            return s.north_m, s.east_m
        dn, de = glitch.offset_m(self.t_us)
        return s.north_m + dn, s.east_m + de

    def _geodetic_e7(self) -> tuple[int, int, float]:
        north, east = self._reported_ne()
        lat, lon, alt = ned_to_geodetic(north, east, self.state.down_m, self.cfg.home)
        return round(lat * 1e7), round(lon * 1e7), alt

    def _build_heartbeat(self) -> Any:
        mode = self.ap.mode
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if mode != Mode.MANUAL:
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode in (Mode.GUIDED, Mode.AUTO, Mode.RTL, Mode.LOITER, Mode.CIRCLE, Mode.TAKEOFF):
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if mode in (Mode.AUTO, Mode.RTL, Mode.LOITER, Mode.TAKEOFF):
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        autopilot = M.MAV_AUTOPILOT_PX4 if self.flavour == PX4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA
        status = M.MAV_STATE_ACTIVE if self.ap.armed else M.MAV_STATE_STANDBY
        return self.mav.heartbeat_encode(M.MAV_TYPE_FIXED_WING, autopilot, base,
                                         encode_custom_mode(self.flavour, mode), status)  # fmt: skip

    def _build_sys_status(self) -> Any:
        c = self.counters
        rate = min(10000, round(10000 * c.dropped / c.received)) if c.received else 0
        return self.mav.sys_status_encode(SENSORS, SENSORS, SENSORS, 100, 12600, -1, -1, rate,
                                          min(c.dropped, 65535), min(c.bad_data, 65535), min(c.wrong_target, 65535),
                                          min(c.invalid_setpoint, 65535), min(c.stale_lockstep, 65535))  # fmt: skip

    def _build_system_time(self) -> Any:
        return self.mav.system_time_encode(self._unix_start_us + self.t_us, self._t_ms)

    def _wp_index(self) -> int:
        n = len(self._mission)
        if n <= 1:
            return -1
        return min(self.ap.current_seq, n - 1)

    def _build_mission_current(self) -> Any:
        wp = self._wp_index()
        return self.mav.mission_current_encode(max(wp, 0), len(self._mission))

    def _build_gps_raw_int(self) -> Any:
        lat, lon, alt = self._geodetic_e7()
        vn, ve, _ = self._velocity_ned()
        cog = round(math.degrees(math.atan2(ve, vn)) * 100) % 36000
        return self.mav.gps_raw_int_encode(self.t_us, M.GPS_FIX_TYPE_3D_FIX, lat, lon, round(alt * 1000), 100, 100,
                                           min(65534, round(math.hypot(vn, ve) * 100)), cog, 10)  # fmt: skip

    def _build_vfr_hud(self) -> Any:
        s = self.state
        vn, ve, vd = self._velocity_ned()
        heading = round(math.degrees(s.heading_rad)) % 360
        throttle = round(100 * s.thrust_n / self.airframe.thrust_max_n)
        alt = self.cfg.home.alt_m - s.down_m
        return self.mav.vfr_hud_encode(s.airspeed_mps, math.hypot(vn, ve), heading, throttle, alt, -vd)

    def _build_attitude(self) -> Any:
        roll, pitch, yaw, p, q, r = self._attitude()
        return self.mav.attitude_encode(self._t_ms, roll, pitch, yaw, p, q, r)

    def _build_attitude_quaternion(self) -> Any:

        roll, pitch, yaw, p, q, r = self._attitude()
        w, x, y, z = euler_to_quaternion(roll, pitch, yaw)
        return self.mav.attitude_quaternion_encode(self._t_ms, w, x, y, z, p, q, r)

    def _build_global_position_int(self) -> Any:
        s = self.state
        lat, lon, alt = self._geodetic_e7()
        vn, ve, vd = self._velocity_ned()
        hdg = round(math.degrees(s.heading_rad) * 100) % 36000
        return self.mav.global_position_int_encode(self._t_ms, lat, lon, round(alt * 1000), round(-s.down_m * 1000),
                                                   _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), hdg)  # fmt: skip

    def _build_local_position_ned(self) -> Any:
        s = self.state
        vn, ve, vd = self._velocity_ned()
        north, east = self._reported_ne()
        return self.mav.local_position_ned_encode(self._t_ms, north, east, s.down_m, vn, ve, vd)

    def _home_e7(self) -> tuple[int, int, int]:
        h = self.cfg.home
        return round(h.lat_deg * 1e7), round(h.lon_deg * 1e7), round(h.alt_m * 1000)

    def _build_home_position(self) -> Any:
        lat, lon, alt = self._home_e7()
        return self.mav.home_position_encode(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                             self.t_us)  # fmt: skip

    def _build_gps_global_origin(self) -> Any:
        lat, lon, alt = self._home_e7()
        return self.mav.gps_global_origin_encode(lat, lon, alt, self.t_us)

    def _build_extended_sys_state(self) -> Any:
        landed = M.MAV_LANDED_STATE_IN_AIR if self.ap.airborne else M.MAV_LANDED_STATE_ON_GROUND
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)

    def _build_autopilot_version(self) -> Any:
        caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)  # fmt: skip
        version = (4 << 24) | (5 << 16) | (0 << 8) | 255  # reports itself as a 4.5.0 official release
        return self.mav.autopilot_version_encode(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                 self.cfg.system_id)  # fmt: skip

    # ---- incoming ----------------------------------------------------------------------------
    def _admit(self, link: Link, msg: Any) -> bool:
        """On arrival: record, check the target, do the lockstep handshake. True: act on it (now or delayed)."""
        kind = msg.get_type()
        if self._tlog is not None and kind != "SETUP_SIGNING":  # a signing key never goes into the log
            self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.cfg.system_id):
            self._drop("wrong_target", f"Dropped {kind} for system {target}")
            return False
        component = getattr(msg, "target_component", None)
        if target == self.cfg.system_id and component not in (None, 0, self.cfg.component_id):
            self._drop("wrong_target", f"Dropped {kind} for component {component}")
            return False
        if self.cfg.lockstep:
            if kind == "SET_ATTITUDE_TARGET":
                if msg.time_boot_ms != self._t_ms:
                    self._drop("stale_lockstep", "Dropped stale lockstep reply")
                    return False
                if link.master:
                    self._step_replied = True
            elif kind == "TIMESYNC" and msg.tc1 != 0:
                if link.master:
                    if msg.ts1 == self.t_us * 1000:
                        self._step_replied = True
                    else:
                        self._drop("stale_lockstep", "Dropped stale lockstep reply")
                return False
        return True

    def _act(self, link: Link, msg: Any) -> None:
        handler = self._handler_table.get(msg.get_type())
        if handler is not None:
            handler(link, msg)

    def _handlers(self) -> dict[str, Callable[[Link, Any], None]]:
        return {
            "SET_ATTITUDE_TARGET": self._on_set_attitude_target,
            "TIMESYNC": self._on_timesync,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_ITEM_INT": self._on_mission_item,
            "MISSION_ITEM": self._on_mission_item,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_REQUEST_INT": self._on_mission_request,
            "MISSION_REQUEST": self._on_mission_request,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "MISSION_SET_CURRENT": self._on_mission_set_current,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
        }

    def _on_set_attitude_target(self, link: Link, msg: Any) -> None:
        res = self.ap.attitude_target(self.t_us / 1e6, msg.type_mask, tuple(msg.q), msg.thrust)
        if res.status == "invalid":
            self._drop("invalid_setpoint", res.reason)

    def _on_timesync(self, link: Link, msg: Any) -> None:
        if msg.tc1 == 0:  # a request: answer with our (simulated) clock (answers are the lockstep handshake)
            self._send(self.mav.timesync_encode(max(1, self.t_us * 1000), msg.ts1))

    # commands
    def _on_command_long(self, link: Link, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, msg.command, params)

    def _on_command_int(self, link: Link, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg, msg.command, params)

    def _ack(self, msg: Any, command: int, result: int) -> None:
        self._send(self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _command(self, msg: Any, command: int, p: tuple[float, ...]) -> None:
        accepted, denied = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            reason = self.ap.arm() if p[0] == 1 else self.ap.disarm(force=round(p[1]) == FORCE_DISARM_MAGIC)
            self._ack(msg, command, accepted if reason is None else denied)
            if reason:
                self._statustext(reason, M.MAV_SEVERITY_WARNING)
            self._after_command()
        elif command == M.MAV_CMD_DO_SET_MODE:
            if self.flavour == PX4:
                mode = decode_px4(round(p[1]), round(p[2]))
            else:
                mode = decode_custom_mode(ARDUPILOT, round(p[1]))
            self._ack(msg, command, self._change_mode(mode))
        elif command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(msg, command, self._set_interval(round(p[0]), p[1]))
        elif command in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                         M.MAV_CMD_GET_HOME_POSITION):  # fmt: skip
            mid = {M.MAV_CMD_REQUEST_MESSAGE: round(p[0]),
                   M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                   M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION}[command]  # fmt: skip
            builder = self._builders.get(mid)
            self._ack(msg, command, accepted if builder else denied)
            if builder:
                self._send(builder())
        elif command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._ack(msg, command, self._change_mode(Mode.RTL))
        elif command == M.MAV_CMD_MISSION_START:
            result = self._change_mode(Mode.AUTO)
            if result == accepted and p[0] >= 1:
                self.ap.set_current(round(p[0]))
            self._ack(msg, command, result)
        elif command == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            ok = self.ap.set_current(round(p[0]))
            self._ack(msg, command, accepted if ok else denied)
            self._send(self._build_mission_current())
        else:
            self._ack(msg, command, M.MAV_RESULT_UNSUPPORTED)

    def _after_command(self) -> None:
        for text in self.ap.events:
            self._statustext(text)
        self.ap.events.clear()
        self._send(self._build_heartbeat())

    def _change_mode(self, mode: Mode | None) -> int:
        if mode is None:
            return M.MAV_RESULT_FAILED
        reason = self.ap.set_mode(mode, self.state, self.t_us / 1e6)
        if reason is not None:
            self._statustext(reason, M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED
        self._after_command()
        return M.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, link: Link, msg: Any) -> None:
        mode = decode_custom_mode(self.flavour, msg.custom_mode)
        self._ack(msg, M.MAVLINK_MSG_ID_SET_MODE, self._change_mode(mode))

    def _set_interval(self, mid: int, interval_us: float) -> int:
        if mid not in self._builders:
            return M.MAV_RESULT_DENIED
        if interval_us == 0:
            hz = DEFAULT_RATES_HZ.get(mid)
            self._interval_us[mid] = round(1e6 / hz) if hz else -1
        elif interval_us < 0:
            self._interval_us[mid] = -1
        else:
            self._interval_us[mid] = max(round(interval_us), self.dt_us)
        self._next_due_us[mid] = self.t_us
        return M.MAV_RESULT_ACCEPTED

    # missions
    def _home_item(self) -> MissionItem:
        lat, lon, alt_mm = self._home_e7()
        return MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0, lat, lon,
                           alt_mm / 1000)  # fmt: skip

    def _on_mission_count(self, link: Link, msg: Any) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if getattr(msg, "mission_type", 0) != M.MAV_MISSION_TYPE_MISSION:
            self._send(self.mav.mission_ack_encode(*peer, M.MAV_MISSION_UNSUPPORTED, msg.mission_type))
            return
        if msg.count > MAX_MISSION_ITEMS:
            self._send(self.mav.mission_ack_encode(*peer, M.MAV_MISSION_NO_SPACE))
            self._statustext(
                f"Mission of {msg.count} items refused: {MAX_MISSION_ITEMS} at most", M.MAV_SEVERITY_WARNING
            )
            return
        if msg.count == 0:
            self._set_mission([self._home_item()])
            self._send(self.mav.mission_ack_encode(*peer, M.MAV_MISSION_ACCEPTED))
            return
        self._upload = _Upload(msg.count, peer, [], time.monotonic())
        self._send(self.mav.mission_request_int_encode(*peer, 0))

    def _on_mission_item(self, link: Link, msg: Any) -> None:
        up = self._upload
        if up is None or getattr(msg, "mission_type", 0) != M.MAV_MISSION_TYPE_MISSION:
            return
        if msg.seq != len(up.items):  # out of order: ask again for the one we need
            self._send(self.mav.mission_request_int_encode(*up.peer, len(up.items)))
            return
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM" and msg.frame in GLOBAL_FRAMES:
            x, y = round(x * 1e7), round(y * 1e7)
        up.items.append(MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                                    msg.param2, msg.param3, msg.param4, int(x), int(y), msg.z))  # fmt: skip
        up.last_request_wall = time.monotonic()
        up.retries = 0
        if len(up.items) < up.count:
            self._send(self.mav.mission_request_int_encode(*up.peer, len(up.items)))
            return
        self._upload = None
        self._set_mission(up.items)
        self._send(self.mav.mission_ack_encode(*up.peer, M.MAV_MISSION_ACCEPTED))

    def _mission_retry(self) -> None:
        up = self._upload
        if up is None or time.monotonic() - up.last_request_wall < MISSION_RETRY_S:
            return
        if up.retries >= MISSION_RETRIES:
            self._upload = None
            self._send(self.mav.mission_ack_encode(*up.peer, M.MAV_MISSION_OPERATION_CANCELLED))
            self._statustext("Mission upload timed out", M.MAV_SEVERITY_WARNING)
            return
        up.retries += 1
        up.last_request_wall = time.monotonic()
        self._send(self.mav.mission_request_int_encode(*up.peer, len(up.items)))

    def _set_mission(self, items: list[MissionItem]) -> None:
        self._mission = list(items)
        self.ap.set_mission([self._nav_target(item) for item in items])
        self._statustext(f"Mission: {len(items) - 1} items" if len(items) > 1 else "Mission cleared")
        self._send(self._build_mission_current())

    def _nav_target(self, item: MissionItem) -> NavTarget:

        home = self.cfg.home
        if item.frame in GLOBAL_FRAMES:
            if item.x == 0 and item.y == 0:
                north = east = 0.0
            else:
                north, east, _ = geodetic_to_ned(item.x / 1e7, item.y / 1e7, home.alt_m, home)
            alt = item.z - home.alt_m if item.frame in AMSL_FRAMES else item.z
        elif item.frame == M.MAV_FRAME_LOCAL_NED:
            north, east, alt = item.x, item.y, -item.z
        else:
            north, east, alt = 0.0, 0.0, item.z
        return NavTarget(item.seq, item.command, float(north), float(east), float(alt))

    def _on_mission_request_list(self, link: Link, msg: Any) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", 0)
        count = len(self._mission) if mission_type == M.MAV_MISSION_TYPE_MISSION else 0
        self._send(self.mav.mission_count_encode(*peer, count, mission_type))

    def _on_mission_request(self, link: Link, msg: Any) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if getattr(msg, "mission_type", 0) != M.MAV_MISSION_TYPE_MISSION or not 0 <= msg.seq < len(self._mission):
            self._send(self.mav.mission_ack_encode(*peer, M.MAV_MISSION_INVALID_SEQUENCE))
            return
        it = self._mission[msg.seq]
        current = 1 if it.seq == self._wp_index() else 0
        if msg.get_type() == "MISSION_REQUEST":
            x: float = it.x / 1e7 if it.frame in GLOBAL_FRAMES else it.x
            y: float = it.y / 1e7 if it.frame in GLOBAL_FRAMES else it.y
            out = self.mav.mission_item_encode(*peer, it.seq, it.frame, it.command, current, it.autocontinue,
                                               it.param1, it.param2, it.param3, it.param4, x, y, it.z)  # fmt: skip
        else:
            out = self.mav.mission_item_int_encode(*peer, it.seq, it.frame, it.command, current, it.autocontinue,
                                                   it.param1, it.param2, it.param3, it.param4, it.x, it.y,
                                                   it.z)  # fmt: skip
        self._send(out)

    def _on_mission_clear_all(self, link: Link, msg: Any) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if getattr(msg, "mission_type", 0) == M.MAV_MISSION_TYPE_MISSION:
            self._set_mission([self._home_item()])
        self._send(self.mav.mission_ack_encode(*peer, M.MAV_MISSION_ACCEPTED, getattr(msg, "mission_type", 0)))

    def _on_mission_set_current(self, link: Link, msg: Any) -> None:
        self.ap.set_current(msg.seq)
        self._send(self._build_mission_current())

    # parameters (read-only: the airframe and the autopilot's settings)
    def _make_params(self) -> list[tuple[str, float]]:
        a, c = self.airframe, self.ap.config
        trim_pct = 100.0 * self.ap.dynamics.trim_thrust_n(c.cruise_speed_mps) / a.thrust_max_n
        params = [
            ("SYSID_THISMAV", float(self.cfg.system_id)),
            ("ROLL_LIMIT_DEG", math.degrees(a.bank_max_rad)),
            ("PTCH_LIM_MAX_DEG", math.degrees(a.gamma_max_rad + a.pitch_offset_rad)),
            ("PTCH_LIM_MIN_DEG", math.degrees(a.gamma_min_rad + a.pitch_offset_rad)),
            ("AIRSPEED_CRUISE", c.cruise_speed_mps),
            ("AIRSPEED_MIN", a.speed_min_mps),
            ("AIRSPEED_MAX", a.speed_max_mps),
            ("TRIM_THROTTLE", trim_pct),
            ("THR_MIN", 100.0 * a.thrust_min_n / a.thrust_max_n),
            ("THR_MAX", 100.0),
            ("WP_LOITER_RAD", c.loiter_radius_m),
            ("WP_RADIUS", c.wp_radius_m),
            ("RTL_ALTITUDE", c.rtl_alt_m),
            ("TKOFF_ALT", c.takeoff_alt_m),
            ("COM_OF_LOSS_T", c.offboard_loss_timeout_s),
            ("AF_MASS_KG", a.mass_kg),
            ("AF_WING_AREA_M2", a.wing_area_m2),
            ("AF_CD0", a.cd0),
            ("AF_CL_MAX", a.cl_max),
            ("AF_RHO_KGPM3", a.air_density_kgpm3),
            ("AF_THRUST_MAX_N", a.thrust_max_n),
            ("AF_SPAN_M", a.wing_span_m),
            ("AF_OSWALD", a.oswald_efficiency),
            ("AF_K_INDUCED", a.induced_drag_k),
            ("AF_TAU_THRUST_S", a.tau_thrust_s),
            ("AF_TAU_BANK_S", a.tau_bank_s),
            ("AF_TAU_GAMMA_S", a.tau_gamma_s),
            ("AF_PITCH_OFS_DEG", math.degrees(a.pitch_offset_rad)),
        ]
        return params

    def _param_value(self, index: int) -> Any:
        name, value = self._params[index]
        return self.mav.param_value_encode(name.encode(), value, M.MAV_PARAM_TYPE_REAL32, len(self._params), index)

    def _on_param_request_list(self, link: Link, msg: Any) -> None:
        for i in range(len(self._params)):
            self._send(self._param_value(i))

    def _param_index(self, name: str, index: int) -> int | None:
        if 0 <= index < len(self._params) and (not name or name == self._params[index][0]):
            return index
        return next((i for i, (n, _) in enumerate(self._params) if n == name), None)

    def _on_param_request_read(self, link: Link, msg: Any) -> None:
        i = self._param_index(msg.param_id, msg.param_index)
        if i is not None:
            self._send(self._param_value(i))

    def _on_param_set(self, link: Link, msg: Any) -> None:
        i = self._param_index(msg.param_id, -1)
        if i is not None:
            self._statustext(f"{msg.param_id} is read-only", M.MAV_SEVERITY_WARNING)
            self._send(self._param_value(i))

    def describe(self) -> str:
        ends = ", ".join(str(link.endpoint) for link in self.links)
        clock = "lockstep" if self.cfg.lockstep else f"real time x{self.cfg.speedup:g}"
        start = f"airborne at {self.cfg.airborne_alt_m:g} m" if self.cfg.airborne_alt_m is not None else "on the ground"
        extra = "; signed (MAVLink 2 signing)" if self._signed else ""
        faults = self.faults.describe()
        if faults:
            extra += f"; faults: {faults}"
        return (f"sitl-plant: {self.airframe.name} as {'PX4' if self.flavour == PX4 else 'ArduPlane'} system "
                f"{self.cfg.system_id}, {start}, mode {mode_name(self.flavour, self.ap.mode)}, {self.cfg.rate_hz:g} Hz "
                f"{clock}, endpoints {ends}{extra}")  # fmt: skip

    def summary(self) -> str:
        """One line at the end of a run: steps, speed, drops and what the faults did."""
        sim_s = self.t_us / 1e6
        ratio = f" ({sim_s / self.wall_s:.2f}x)" if self.wall_s > 0 else ""
        text = f"sitl-plant: {self.k} steps, {sim_s:g} s simulated in {self.wall_s:.2f} s wall{ratio}; "
        text += self.counters.describe()
        if self.cfg.lockstep:
            smoothed = f", reply time {1000 * self._reply_wall_s:.2f} ms" if self._reply_wall_s is not None else ""
            text += f"; lockstep: {self.marker_repeats} marker repeats{smoothed}"
        if self._wire is not None:
            text += "; wire: " + self.wire_counters.describe()
        return text


def _i16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


def log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
