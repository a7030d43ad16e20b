"""The flight session: one vehicle flown by the guidance core, as a state machine without I/O.

:meth:`FlightSession.step` takes what arrived (typed records of :mod:`apf_mav.mavlink.messages`,
each with its local receive time) and the local monotonic time, and returns what to do:
:class:`Send` a record to the vehicle, :class:`Say` a line to the pilot, :class:`Status` the
status line. No socket, clock, file or print: the bridge (:mod:`apf_mav.drivers.bridge`) feeds it
from a link, tests feed it directly, and one loop can drive several sessions (one per vehicle,
each following its own ``target_system``).

Phases (each step announced):

1. **connecting**: HEARTBEAT at 1 Hz as an onboard controller (MAV_TYPE_ONBOARD_CONTROLLER,
   MAV_AUTOPILOT_INVALID; our system id is the vehicle's unless given) until a vehicle's
   heartbeat comes (``wait_s``);
2. **setting up**: request the telemetry the core needs with MAV_CMD_SET_MESSAGE_INTERVAL
   (ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD at ``rate_hz``) and the EKF origin
   and home with MAV_CMD_REQUEST_MESSAGE, once a second until they come (HOME_POSITION stands in
   for a missing origin after 3 s; a mission in local metres needs neither);
3. **loading**: place the mission and obstacles about the origin, or download the vehicle's
   mission (:class:`apf_mav.mavlink.mission_protocol.MissionDownload`); feasibility warnings;
4. **flying**: wait for the pilot to select GUIDED (PX4: OFFBOARD), or with ``engage`` select it
   (PX4 after a second of setpoints, as OFFBOARD requires). On each new position (vehicle time),
   at most ``rate_hz`` times per vehicle second: estimate -> :meth:`Guidance.step` ->
   SET_ATTITUDE_TARGET (:mod:`apf_mav.mavlink.setpoints`). The moment the vehicle leaves GUIDED
   the commands stop (the pilot's choice wins); ``resume`` waits for GUIDED again, otherwise the
   session ends (4). Failsafes: the vehicle's heartbeat older than ``heartbeat_timeout_s`` or its
   position older than ``telemetry_timeout_s`` (local time) -> commands stop, the on-exit mode is
   selected; without ``resume`` the session ends (1), with it it waits for fresh telemetry for a
   second of vehicle time and for GUIDED (re-selecting it with ``engage``) and flies on. While the
   position is late by more than 2.5 command periods but younger than the timeout, commands go on
   from the Kalman filter's prediction;
5. **exiting**: at the mission's end, the flight time limit, a failsafe or an interrupt, select
   ``on_exit`` (LOITER or RTL; up to 3 requests, 0.05 s apart, until the heartbeat shows it).

Lockstep (``sitl-plant --lockstep``): each step marker TIMESYNC(tc1=0, ts1=t_k) is answered once
(a repeated marker with the same answer): with the SET_ATTITUDE_TARGET computed from the step's
telemetry, stamped t_k, or with TIMESYNC(tc1=1, ts1) when there is nothing to command. During
set-up the plant's clock is held still unless set-up cannot finish frozen (no heartbeat for 0.3 s,
or 3 s waited), then markers are answered idle.

Exit codes: 0 mission complete, 1 failure (the on-exit mode was selected), 3 link failure before
flight, 4 the pilot took over, 130 interrupted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import NamedTuple

from ..core.airframe import Airframe
from ..core.feasibility import check
from ..core.gains import Gains
from ..core.geo import GeoOrigin
from ..core.guidance import Guidance
from ..core.law import safe_command
from ..core.mission import Mission
from ..core.types import Command, GuidanceState, VehicleEstimate
from ..errors import InputError
from ..formats.missions import mission_from_items
from ..formats.resolve import MissionSpec, ObstacleSpec
from ..mavlink.messages import (
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_STATE_ACTIVE,
    MAV_TYPE_ONBOARD_CONTROLLER,
    Attitude,
    GlobalPositionInt,
    GpsGlobalOrigin,
    Heartbeat,
    HomePosition,
    LocalPositionNed,
    Record,
    SetMode,
    Timesync,
    VfrHud,
    command_long,
)
from ..mavlink.mission_protocol import MissionDownload
from ..mavlink.modes import Autopilot, guided_mode, mode_number
from ..mavlink.setpoints import setpoint
from .observer import CommandClock, Observer, Telemetry

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_LINK = 3
EXIT_TAKEOVER = 4
EXIT_INTERRUPTED = 130

LOCKSTEP_PREDICT_MAX_S = 1.0  # in lockstep, predict at most this far past the newest fix
EXIT_MODE_TRIES = 3
EXIT_MODE_RETRY_S = 0.05
STREAMS = (Attitude, LocalPositionNed, GlobalPositionInt, VfrHud)


class Send(NamedTuple):
    """Send ``record`` to the vehicle (packed with this session's identity)."""

    record: Record


class Say(NamedTuple):
    """Announce ``text`` (an event line: a phase, a failsafe, a warning)."""

    text: str


class Status(NamedTuple):
    """The status line now (the bridge adds the link's quality): mode, waypoint, speed, bank, thrust."""

    parts: tuple[str, ...]


Action = Send | Say | Status
Received = tuple[float, Record]  # (local receive time, record)


@dataclass
class SessionConfig:
    """Everything one session needs; ``mission`` and ``obstacles`` come from :mod:`apf_mav.formats.resolve`."""

    airframe: Airframe
    mission: MissionSpec
    gains: Gains = field(default_factory=Gains)
    obstacles: ObstacleSpec = field(default_factory=lambda: ObstacleSpec("none"))
    autopilot: Autopilot | None = None  # None: from the vehicle's heartbeat
    engage: bool = False
    resume: bool = False
    rate_hz: float = 25.0
    on_exit: str = "LOITER"
    sysid: int | None = None  # our system id; None: the vehicle's
    compid: int = MAV_COMP_ID_ONBOARD_COMPUTER
    wait_s: float = 30.0  # for the vehicle's heartbeat, its position, its mission
    telemetry_timeout_s: float = 2.0  # position older than this while flying -> failsafe
    heartbeat_timeout_s: float = 5.0  # peers count a component lost after 4-5 missed heartbeats
    estimator: bool = True  # the Kalman filter between telemetry and guidance
    target_system: int | None = None  # follow only this vehicle (default: the first vehicle heartbeat)
    max_flight_s: float | None = None  # vehicle time limit for the guided flight
    lockstep: bool = False  # answer the plant's lockstep markers (sitl-plant --lockstep)
    link_name: str = "the link"  # for messages ("no vehicle heartbeat on udpin:...")

    def __post_init__(self) -> None:
        if not (0.5 <= self.rate_hz <= 200.0):
            raise InputError("--rate", f"must be within 0.5..200 Hz, got {self.rate_hz!r}")
        self.on_exit = self.on_exit.upper()
        if self.on_exit not in ("LOITER", "RTL"):
            raise InputError("--on-exit", f"must be LOITER or RTL, got {self.on_exit!r}")


@dataclass
class SessionResult:
    exit_code: int
    reason: str
    commands_sent: int = 0
    waypoints_reached: int = 0
    latencies_s: list[float] = field(default_factory=list)  # position received -> command made
    fixes_rejected: int = 0  # positions the estimator's gate refused (glitches)
    estimator_resets: int = 0
    packets_rejected: int = 0  # counted by the I/O loop: not MAVLink, bad CRC or signature, not our vehicle


class Phase(Enum):
    CONNECTING = "connecting"
    SETTING_UP = "setting up"
    LOADING = "loading the mission"
    FLYING = "flying"
    EXITING = "exiting"
    DONE = "done"


class FlightSession:
    """One vehicle, one mission: feed :meth:`step` until :attr:`result` is set."""

    def __init__(self, cfg: SessionConfig) -> None:
        self.cfg = cfg
        self.obs = Observer(geodetic=not cfg.mission.local_frame, use_filter=cfg.estimator)
        if cfg.target_system is not None:
            self.obs.tel.target_system = cfg.target_system
        self.clock = CommandClock(cfg.rate_hz)
        self.phase = Phase.CONNECTING
        self.result: SessionResult | None = None
        self.guidance: Guidance | None = None
        self.gstate: GuidanceState | None = None
        self.commands_sent = 0
        self.latencies_s: list[float] = []
        self.history: list[tuple[float, int]] = []  # (vehicle time, waypoint index) of every command sent
        self.last_command: Command | None = None
        self.packets_rejected = 0  # counted by the I/O loop
        self._out: list[Action] = []
        self._deadline: float | None = None
        self._last_hb_sent = -math.inf
        self._last_status = -math.inf
        self._last_request = -math.inf
        self._ready_since: float | None = None
        self._setup_started: float | None = None
        self._download: MissionDownload | None = None
        self._commanding = False
        self._link_lost: str | None = None  # the failsafe in force, while waiting for the link (resume)
        self._link_back_since: float | None = None
        self._last_cmd_wall = -math.inf
        self._clock_ref: tuple[float, float] | None = None  # (vehicle time, local time) of an early fix
        self._clock_rate = 1.0  # vehicle seconds per local second (sitl --speedup runs faster)
        self._start_vehicle_t: float | None = None
        self._engaging_since: float | None = None
        self._engage_stream_t0: float | None = None
        self._last_mode_request = -math.inf
        self._last_mode_request_vt = -math.inf
        self._lockstep_ts1: int | None = None
        self._lockstep_answer: Record | None = None
        self._exit: tuple[int, str] | None = None
        self._exit_tries = 0
        self._exit_next = -math.inf

    # ------------------------------------------------------------------ what the loop reads
    @property
    def tel(self) -> Telemetry:
        return self.obs.tel

    @property
    def done(self) -> bool:
        return self.result is not None

    @property
    def autopilot(self) -> Autopilot:
        return self.cfg.autopilot or self.tel.autopilot or "ardupilot"

    @property
    def system_id(self) -> int:
        """Our system id: as configured, else the vehicle's once known (1 before)."""
        return self.cfg.sysid or self.tel.target_system or 1

    @property
    def wait_hint_s(self) -> float:
        """How long the loop may wait for input before stepping again."""
        if self.phase is Phase.CONNECTING:
            return 0.1
        if self.phase is Phase.FLYING and self._commanding:
            return 0.005
        return 0.05 if self.phase in (Phase.SETTING_UP, Phase.LOADING, Phase.EXITING) else 0.02

    # ------------------------------------------------------------------ the step
    def step(self, received: Sequence[Received], now: float) -> list[Action]:
        """Take what arrived (in order) and the local time ``now``; what to do, in order."""
        out = self._out = []
        if self.result is not None:
            return out
        if now - self._last_hb_sent >= 1.0:
            self._last_hb_sent = now
            self._send(Heartbeat(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE))
        for rx, rec in received:
            self._take(rec, rx)
        if self.phase in (Phase.CONNECTING, Phase.SETTING_UP):
            self._setup_lockstep(received, now)
        if self.phase is Phase.CONNECTING:
            self._connecting(now)
        if self.phase is Phase.SETTING_UP:
            self._setting_up(now)
        if self.phase is Phase.LOADING:
            self._loading(received, now)
        elif self.phase is Phase.FLYING:
            self._flying(received, now)
        elif self.phase is Phase.EXITING:
            self._exiting(now)
        return out

    def interrupt(self, now: float) -> list[Action]:
        """Ctrl-C: in flight, select the on-exit mode and end (130); before, end at once."""
        out = self._out = []
        if self.result is not None or self.phase is Phase.EXITING:
            return out
        self._say("interrupted")
        if self.phase is Phase.FLYING:
            self._begin_exit(EXIT_INTERRUPTED, "interrupted", now)
        else:
            self._finish(EXIT_INTERRUPTED, "interrupted")
        return out

    def abort(self, reason: str) -> list[Action]:
        """The link failed for good (the peer process died, the port closed): end now (3)."""
        out = self._out = []
        if self.result is None:
            self._say(f"error: {reason}")
            self._finish(EXIT_LINK, reason)
        return out

    # ------------------------------------------------------------------ plumbing
    def _send(self, rec: Record) -> None:
        self._out.append(Send(rec))

    def _say(self, text: str) -> None:
        self._out.append(Say(text))

    def _target(self) -> tuple[int, int]:
        return self.tel.target_system or 1, 1

    def _take(self, rec: Record, rx: float) -> None:
        self.obs.update(rec, rx)
        if self._clock_ref is None and type(rec) is self.obs.position_type and self.tel.local is not None:
            self._clock_ref = (self.tel.local.t_s, rx)

    def _set_mode(self, name: str) -> None:
        number = mode_number(self.autopilot, name)
        ts, _ = self._target()
        self._send(SetMode(ts, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number))
        if self.autopilot == "px4":
            main, sub = (number >> 16) & 0xFF, (number >> 24) & 0xFF
            self._send(command_long(self._target(), MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub))
        else:
            self._send(command_long(self._target(), MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number))

    def _finish(self, code: int, reason: str) -> None:
        """The end: a summary line (once the guidance exists) and :attr:`result`."""
        kf = self.obs.kf
        rejected = kf.rejected if kf is not None else 0
        resets = kf.resets if kf is not None else 0
        if self.gstate is not None:
            self._say(f"{reason}; {self.commands_sent} commands sent, {rejected} position fixes refused by the "
                      f"estimator, {self.packets_rejected} packets dropped")  # fmt: skip
        wp = self.gstate.wp_index if self.gstate is not None else 0
        self.result = SessionResult(code, reason, self.commands_sent, wp, self.latencies_s, rejected, resets,
                                    self.packets_rejected)  # fmt: skip
        self.phase = Phase.DONE

    def _fail_link(self, reason: str) -> None:
        self._say(f"error: {reason}")
        self._finish(EXIT_LINK, reason)

    # ------------------------------------------------------------------ phases 1-3: set-up
    def _connecting(self, now: float) -> None:
        if self._deadline is None:
            self._deadline = now + self.cfg.wait_s
            self._say(f"connecting to {self.cfg.link_name}; waiting for a vehicle heartbeat (up to "
                      f"{self.cfg.wait_s:g} s)")  # fmt: skip
        tel = self.tel
        if tel.heartbeat_rx_s is None:
            if now > self._deadline:
                self._fail_link(f"no vehicle heartbeat on {self.cfg.link_name} within {self.cfg.wait_s:g} s")
            return
        if self.cfg.autopilot and tel.autopilot and self.cfg.autopilot != tel.autopilot:
            self._say(f"warning: --autopilot {self.cfg.autopilot} but the vehicle says {tel.autopilot}")
        self._say(f"vehicle {tel.target_system} ({tel.autopilot or 'unknown autopilot'}), mode {tel.mode}")
        self.phase = Phase.SETTING_UP
        self._deadline = now + self.cfg.wait_s

    def _request_streams(self) -> None:
        interval_us = 1e6 / self.cfg.rate_hz
        target = self._target()
        for kind in STREAMS:
            self._send(command_long(target, MAV_CMD_SET_MESSAGE_INTERVAL, kind.MSG_ID, interval_us))
        if self.tel.origin is None:
            self._send(command_long(target, MAV_CMD_REQUEST_MESSAGE, GpsGlobalOrigin.MSG_ID))
        if self.tel.home is None:
            self._send(command_long(target, MAV_CMD_REQUEST_MESSAGE, HomePosition.MSG_ID))

    def _setting_up(self, now: float) -> None:
        tel = self.tel
        if now - self._last_request >= 1.0:  # first of all: the streams at the command rate
            self._last_request = now
            self._request_streams()
        need_origin = not self.cfg.mission.local_frame or self.cfg.obstacles.needs_origin
        if tel.estimate() is not None:
            if tel.origin is not None:
                return self._load(now)
            self._ready_since = now if self._ready_since is None else self._ready_since
            if tel.home is not None and now - self._ready_since > 3.0:
                self._say("no GPS_GLOBAL_ORIGIN from the vehicle: using HOME_POSITION as the local origin")
                self.obs.set_origin(GeoOrigin(*tel.home))
                return self._load(now)
            if not need_origin:  # a mission in local metres: LOCAL_POSITION_NED is all it takes
                return self._load(now)
        assert self._deadline is not None
        if now > self._deadline:
            missing = [n for n, ok in (("LOCAL_POSITION_NED", tel.local), ("ATTITUDE", tel.attitude),
                       ("VFR_HUD", tel.airspeed_mps), ("GPS_GLOBAL_ORIGIN or HOME_POSITION",
                       tel.origin or tel.home)) if ok is None]  # fmt: skip
            self._fail_link(f"no {', '.join(missing)} from the vehicle within {self.cfg.wait_s:g} s")

    def _origin_home(self) -> tuple[GeoOrigin | None, GeoOrigin | None]:
        tel = self.tel
        origin_t = tel.origin or tel.home
        origin = GeoOrigin(*origin_t) if origin_t is not None else None
        home = GeoOrigin(*tel.home) if tel.home is not None else origin
        return origin, home

    def _load(self, now: float) -> None:
        self.phase = Phase.LOADING
        if self.cfg.mission.kind == "vehicle":
            self._download = MissionDownload(self._target(), self.cfg.wait_s)
            self._loading((), now)
            return
        origin, _ = self._origin_home()
        for note in self.cfg.mission.notes:
            self._say(f"mission note: {note}")
        self._loaded(self.cfg.mission.place(origin), now)

    def _loading(self, received: Sequence[Received], now: float) -> None:
        dl = self._download
        if dl is None:
            return
        for rec in dl.step([rec for _, rec in received], now):
            self._send(rec)
        if dl.failure is not None:
            self._fail_link(dl.failure)
        elif dl.items is not None:
            origin, home = self._origin_home()
            mission = mission_from_items(dl.items, origin, home=home, first_is_home=self.autopilot == "ardupilot",
                                         source="vehicle mission")  # fmt: skip
            self._loaded(mission, now)

    def _loaded(self, mission: Mission, now: float) -> None:
        origin, home = self._origin_home()
        obstacles = self.cfg.obstacles.place(origin, home)
        self.guidance = Guidance(self.cfg.airframe, self.cfg.gains, mission, obstacles)
        self.gstate = self.guidance.initial_state()
        self._say(f"mission: {len(mission)} waypoints, {len(obstacles)} obstacles")
        for finding in check(self.cfg.airframe, self.cfg.gains, mission, obstacles):
            self._say(f"warning: {finding}")
        self.phase = Phase.FLYING
        guided = guided_mode(self.autopilot)
        if self.cfg.engage:
            self._start_engage(guided, now)
        else:
            self._say(f"waiting for the pilot to switch to {guided}")

    def _setup_lockstep(self, received: Sequence[Received], now: float) -> None:
        """During set-up the plant's clock is held still (the first command then acts at t = 0), unless
        set-up cannot finish at a frozen clock: telemetry delayed by the plant's --latency-ms is
        released only as simulated time passes. So when markers come but no heartbeat (for 0.3 s), or
        set-up has waited 3 s for something (a delayed answer to a request), each marker is answered
        idle and time moves on step by step until the set-up is done."""
        if not self.cfg.lockstep:
            return
        if self._setup_started is None:
            self._setup_started = now
        waited = now - self._setup_started
        if not ((self.tel.heartbeat_rx_s is None and waited > 0.3) or waited > 3.0):
            return
        for _, rec in received:
            if type(rec) is not Timesync or rec.tc1 != 0:
                continue
            if rec.ts1 != self._lockstep_ts1:
                self._lockstep_ts1 = rec.ts1
                self._lockstep_answer = Timesync(1, rec.ts1)
            assert self._lockstep_answer is not None
            self._send(self._lockstep_answer)  # a repeated marker: our answer was lost

    # ------------------------------------------------------------------ phase 4: flying
    def _flying(self, received: Sequence[Received], now: float) -> None:
        cfg, tel = self.cfg, self.tel
        guided = guided_mode(self.autopilot)
        hb_age = now - tel.heartbeat_rx_s if tel.heartbeat_rx_s is not None else 0.0
        pos_rx = tel.position_rx_s(self.obs.origin)
        pos_age = now - pos_rx if pos_rx is not None else 0.0
        healthy = hb_age <= cfg.heartbeat_timeout_s and pos_age <= cfg.telemetry_timeout_s
        if self._link_lost is None and not healthy and self._commanding:
            self._link_lost = (f"vehicle heartbeat lost for {hb_age:.1f} s" if hb_age > cfg.heartbeat_timeout_s
                               else f"no position for {pos_age:.1f} s")  # fmt: skip
            self._say(f"failsafe: {self._link_lost}: commands stopped, selecting {cfg.on_exit}")
            self._commanding = False
            if not cfg.resume:
                return self._begin_exit(EXIT_FAILED, self._link_lost, now)
            self._last_mode_request = self._last_mode_request_vt = -math.inf
        if self._link_lost is not None:
            if tel.mode != cfg.on_exit and self._mode_request_due(now):
                self._set_mode(cfg.on_exit)  # repeated until the vehicle shows it (the link may be down)
            if cfg.lockstep:
                self._lockstep_reply(received, False, now)  # time must go on for the link to come back
            # back once the telemetry has been fresh for a second of the vehicle's time (lockstep runs
            # many vehicle seconds per wall second; real time one)
            vt = self._vehicle_time()
            if not healthy or vt is None:
                self._link_back_since = None
            elif self._link_back_since is None:
                self._link_back_since = vt
            if self._link_back_since is None or vt is None or vt - self._link_back_since < 1.0:
                return
            self._say(f"link back after the failsafe ({self._link_lost}): --resume")
            self._link_lost = None
            if tel.mode != guided and cfg.engage:
                self._start_engage(guided, now)
        mode_ok = tel.mode == guided
        if self._commanding and not mode_ok:
            self._say(f"the vehicle left {guided} (mode {tel.mode}): the pilot has control; commands stopped")
            self._commanding = False
            if not cfg.resume:
                return self._finish(EXIT_TAKEOVER, f"pilot took over (mode {tel.mode})")
            self._say(f"--resume: waiting for {guided} again")
        elif not self._commanding and mode_ok:
            self._say(f"{guided}: flying the mission")
            self._commanding = True
            self._engaging_since = None
        if not self._commanding and self._engaging_since is not None:
            self._engage_step(guided, received, now)
        position_type = self.obs.position_type
        if cfg.lockstep:
            self._lockstep_reply(received, self._commanding, now)
        elif self._commanding and any(type(rec) is position_type for _, rec in received):
            self._maybe_command(now, pos_rx)
        elif self._commanding and pos_rx is not None and now - self._last_cmd_wall > 2.5 * self.clock.period_s / (
                self._rate()):  # fmt: skip
            self._maybe_command(now, None, predict_to=self._vehicle_now(now))  # bridge a telemetry gap
        if self.phase is Phase.FLYING:
            self._status(now)

    def _rate(self) -> float:
        """Vehicle seconds per local second, from the fixes so far (1 until there are 2 s of them)."""
        tel = self.tel
        if self._clock_ref is not None and tel.local is not None and tel.local_rx_s is not None:
            dt_wall = tel.local_rx_s - self._clock_ref[1]
            if dt_wall > 2.0:
                self._clock_rate = max(0.1, min(100.0, (tel.local.t_s - self._clock_ref[0]) / dt_wall))
        return self._clock_rate

    def _vehicle_now(self, now: float) -> float:
        """The vehicle's time now, extrapolated from its newest fix."""
        pos_rx = self.tel.position_rx_s(self.obs.origin)
        est = self.obs.estimate()
        assert est is not None and pos_rx is not None
        return est.t_s + (now - pos_rx) * self._rate()

    def _vehicle_time(self) -> float | None:
        """The vehicle time of the newest position fix."""
        fix = self.tel.fix(self.obs.origin)
        return fix[0] if fix is not None else None

    def _mode_request_due(self, now: float) -> bool:
        """A mode request at most once a second, of local time or of vehicle time, whichever passes first."""
        vt = self._vehicle_time()
        due = now - self._last_mode_request >= 1.0 or (vt is not None and vt - self._last_mode_request_vt >= 1.0)
        if due:
            self._last_mode_request, self._last_mode_request_vt = now, vt if vt is not None else -math.inf
        return due

    def _maybe_command(self, now: float, rx_s: float | None, predict_to: float | None = None) -> None:
        """Command from the newest estimate (or the one predicted to ``predict_to``) when the clock says so;
        then end the flight at the mission's end or the time limit."""
        assert self.guidance is not None and self.gstate is not None
        est = self.obs.estimate(predict_to)
        if predict_to is None and not self.clock.due(est):
            return
        assert est is not None
        if predict_to is not None and est.t_s - self.clock.last_command_t_s < self.clock.period_s - 1e-3:
            return
        self.clock.fired(est)
        if self._start_vehicle_t is None:
            self._start_vehicle_t = est.t_s
        self._command(est, rx_s, now)
        if self.gstate.wp_index >= len(self.guidance.mission):
            self._status(now, force=True)
            return self._begin_exit(EXIT_OK, "mission complete", now)
        limit = self.cfg.max_flight_s
        if limit is not None and est.t_s - self._start_vehicle_t > limit:
            self._begin_exit(EXIT_FAILED, f"flight time limit {limit:g} s reached", now)

    def _command(self, est: VehicleEstimate, rx_s: float | None, now: float) -> None:
        assert self.guidance is not None and self.gstate is not None
        cmd, self.gstate = self.guidance.step(self.gstate, est)
        try:
            rec = setpoint(cmd, self.cfg.airframe, self.autopilot, est.heading_rad, est.t_s, self._target())
        except ValueError as exc:  # never reached with the saturated law; kept as the last guard
            self._say(f"refused a command: {exc}")
            return
        self._send(rec)
        self._lockstep_answer = rec
        self.history.append((est.t_s, self.gstate.wp_index))
        if rx_s is not None:
            self.latencies_s.append(now - rx_s)
        self.commands_sent += 1
        self.last_command = cmd
        self._last_cmd_wall = now

    def _hold(self, est: VehicleEstimate) -> Record:
        """A wings-level, level-flight SET_ATTITUDE_TARGET for the time of ``est`` (not a guidance step)."""
        cmd = safe_command(self.cfg.airframe, self.cfg.gains, est)
        return setpoint(cmd, self.cfg.airframe, self.autopilot, est.heading_rad, est.t_s, self._target())

    def _lockstep_reply(self, received: Sequence[Received], commanding: bool, now: float) -> None:
        """Answer the plant's step marker (see ``sitl_plant/lockstep.py``) exactly once per step."""
        ts = self.tel.target_system
        markers = [rec for _, rec in received if type(rec) is Timesync and rec.tc1 == 0 and rec.sysid == ts]
        if not markers:
            return
        ts1 = markers[-1].ts1
        if ts1 == self._lockstep_ts1:  # the plant did not see our answer: repeat it
            if self._lockstep_answer is not None:
                self._send(self._lockstep_answer)
            return
        self._lockstep_ts1 = ts1
        sent_before = self.commands_sent
        est = self.obs.estimate()
        t_k = ts1 // 1_000_000 / 1000.0  # the step's time, in the milliseconds a command carries
        if commanding and est is not None and round(est.t_s * 1e3) == ts1 // 1_000_000:
            self._maybe_command(now, self.tel.position_rx_s(self.obs.origin))
        elif commanding and est is not None and 0.0 < t_k - est.t_s <= LOCKSTEP_PREDICT_MAX_S:
            # the step's telemetry is late or lost (latency, loss): the filter's prediction to t_k
            self._maybe_command(now, None, predict_to=t_k)
        if self.commands_sent == sent_before and self.phase is Phase.FLYING:
            if not commanding and self._engaging_since is not None and self.autopilot == "px4" and est is not None:
                self._lockstep_answer = self._hold(est)  # PX4's proof of life is the reply
            else:
                self._lockstep_answer = Timesync(1, ts1)
            self._send(self._lockstep_answer)

    def _start_engage(self, guided: str, now: float) -> None:
        """--engage: select GUIDED; for PX4 first stream setpoints, as OFFBOARD requires (> 2 Hz)."""
        self._say(f"--engage: switching to {guided}" + (" after a setpoint stream" if self.autopilot == "px4" else ""))
        self._engaging_since = now
        self._engage_stream_t0 = None
        self._last_mode_request = self._last_mode_request_vt = -math.inf

    def _engage_step(self, guided: str, received: Sequence[Received], now: float) -> None:
        """While engaging: PX4 gets a wings-level setpoint on each new position (outside lockstep, where the
        step reply carries it) and, after a second of vehicle time of them, the mode request; ArduPilot gets
        the mode request at once. Requests repeat each second until the heartbeat shows the mode."""
        est = self.obs.estimate()
        if self.autopilot == "px4":
            if est is None:
                return
            position_type = self.obs.position_type
            if not self.cfg.lockstep and any(type(rec) is position_type for _, rec in received):
                self._send(self._hold(est))
            if self._engage_stream_t0 is None:
                self._engage_stream_t0 = est.t_s
            if est.t_s - self._engage_stream_t0 < 1.0:
                return
        if self._mode_request_due(now):
            self._set_mode(guided)

    def _status(self, now: float, force: bool = False) -> None:
        if not force and now - self._last_status < 1.0:
            return
        self._last_status = now
        g, gs, est = self.guidance, self.gstate, self.obs.estimate()
        parts = [f"mode {self.tel.mode}"]
        if g is not None and gs is not None and est is not None:
            k = min(gs.wp_index, len(g.mission) - 1)
            dist = math.dist((est.north_m, est.east_m, est.down_m), g.mission.waypoints_ned[k])
            parts.append(f"wp {min(gs.wp_index + 1, len(g.mission))}/{len(g.mission)} {dist:.0f} m")
            parts.append(f"speed {est.airspeed_mps:.1f} m/s")
        if self.last_command is not None:
            parts.append(f"bank {math.degrees(self.last_command.bank_rad):+.0f} deg")
            parts.append(f"thrust {self.last_command.thrust_n / self.cfg.airframe.thrust_max_n:.2f}")
        self._out.append(Status(tuple(parts)))

    # ------------------------------------------------------------------ phase 5: exiting
    def _begin_exit(self, code: int, reason: str, now: float) -> None:
        self.phase = Phase.EXITING
        self._commanding = False
        self._exit = (code, reason)
        self._say(f"switching to {self.cfg.on_exit}")
        self._exit_tries = 0
        self._exit_next = -math.inf
        self._exiting(now)

    def _exiting(self, now: float) -> None:
        assert self._exit is not None
        if self.tel.mode == self.cfg.on_exit or (self._exit_tries >= EXIT_MODE_TRIES and now >= self._exit_next):
            return self._finish(*self._exit)
        if now >= self._exit_next:
            self._set_mode(self.cfg.on_exit)
            self._exit_tries += 1
            self._exit_next = now + EXIT_MODE_RETRY_S
