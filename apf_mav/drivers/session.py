"""The flight session: one vehicle flown by the guidance core, as a state machine without I/O.

:meth:`FlightSession.step` takes what arrived (typed records of :mod:`apf_mav.mavlink.messages`,
each with its local receive time) and the local monotonic time, and returns what to do:
:class:`Send` a record to the vehicle, :class:`Say` a line to the pilot, :class:`Status` the
status line. No socket, clock, file or print: the bridge (:mod:`apf_mav.drivers.bridge`) feeds it
from a link, tests feed it directly, and one loop can drive several sessions (one per vehicle,
each following its own ``target_system``).

Phases (each step announced):

1-3. **connecting, setting up, loading** (:mod:`apf_mav.drivers.setup`): HEARTBEAT at 1 Hz as an
   onboard controller (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID; our system id is the
   vehicle's unless given) until the vehicle answers, its telemetry and EKF origin requested, the
   mission placed about the origin (or downloaded), feasibility warnings;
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

Lockstep (``sitl-plant --lockstep``): each step marker is answered once, with the SET_ATTITUDE_TARGET
computed from the step's telemetry or an idle TIMESYNC (:mod:`apf_mav.drivers.lockstep`).

Exit codes: 0 mission complete, 1 failure (the on-exit mode was selected), 3 link failure before
flight, 4 the pilot took over, 130 interrupted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..core.feasibility import check
from ..core.guidance import Guidance
from ..core.law import safe_command
from ..core.types import Command, GuidanceState, VehicleEstimate
from ..mavlink.messages import (
    MAV_AUTOPILOT_INVALID,
    MAV_STATE_ACTIVE,
    MAV_TYPE_ONBOARD_CONTROLLER,
    Heartbeat,
    Record,
    Timesync,
)
from ..mavlink.modes import Autopilot, guided_mode, mode_requests
from ..mavlink.setpoints import setpoint
from .engines import make_guidance, prepare
from .lockstep import LockstepReplies
from .observer import CommandClock, Observer, Telemetry
from .session_types import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_LINK,
    EXIT_OK,
    EXIT_TAKEOVER,
    Action,
    Phase,
    Received,
    Say,
    Send,
    SessionConfig,
    SessionResult,
    Status,
    autopilot_of,
    target_of,
)
from .setup import SetUp, flight_note, stream_requests
from .streams import StreamWatch
from .traffic_table import TRAFFIC_RECORDS, HeardTraffic
from .vehicle_clock import VehicleClock

__all__ = ["EXIT_FAILED", "EXIT_INTERRUPTED", "EXIT_LINK", "EXIT_OK", "EXIT_TAKEOVER", "Action", "FlightSession",
           "Phase", "Received", "Say", "Send", "SessionConfig", "SessionResult", "Status"]  # fmt: skip

LOCKSTEP_PREDICT_MAX_S = 1.0  # in lockstep, predict at most this far past the newest fix
EXIT_MODE_TRIES = 3
EXIT_MODE_RETRY_S = 0.05
SETUP_PHASES = (Phase.CONNECTING, Phase.SETTING_UP, Phase.LOADING)


class FlightSession:
    """One vehicle, one mission: feed :meth:`step` until :attr:`result` is set."""

    def __init__(self, cfg: SessionConfig) -> None:
        self.cfg = cfg
        prepare(cfg.guidance)  # before the link: a first step that compiles would trip its failsafe
        self.obs = Observer(geodetic=not cfg.mission.local_frame, use_filter=cfg.estimator,
                            isa=cfg.atmosphere == "isa")  # fmt: skip
        if cfg.target_system is not None:
            self.obs.tel.target_system = cfg.target_system
        self.clock = CommandClock(cfg.rate_hz)
        self.phase = Phase.CONNECTING
        self.result: SessionResult | None = None
        self.guidance: Guidance | None = None
        self.gstate: GuidanceState | None = None
        self.commands_sent = 0
        self.latencies_s: list[float] = []
        self.history: list[tuple[float, int, Command]] = []  # (vehicle time, waypoint index, command) sent
        self.last_command: Command | None = None
        self.packets_rejected = 0  # counted by the I/O loop
        self.packets_other = 0  # other systems' traffic, counted by the I/O loop
        self._out: list[Action] = []
        self._last_hb_sent = -math.inf
        self._last_status = -math.inf
        self._commanding = False
        self._link_lost: str | None = None  # the failsafe in force, while waiting for the link (resume)
        self._link_back_since: float | None = None
        self._last_cmd_wall = -math.inf
        self.vclock = VehicleClock(self.obs)
        self.traffic = HeardTraffic(fleet=cfg.fleet, radius_m=cfg.separation_m)  # the other aircraft, once flying
        self._start_vehicle_t: float | None = None
        self._engaging_since: float | None = None
        self._engage_stream_t0: float | None = None
        self._last_mode_request = -math.inf
        self._last_mode_request_vt = -math.inf
        self.lockstep = LockstepReplies()
        self.setup = SetUp(cfg, self.obs, self.lockstep)
        self.streams = StreamWatch(cfg.rate_hz)  # the position rate measured, the streams asked for again
        self._exit: tuple[int, str] | None = None
        self._exit_mode = cfg.on_exit
        self._takeoff_down_m: float | None = None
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
        return autopilot_of(self.cfg, self.tel)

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
            if self.cfg.linger and self.cfg.lockstep:  # the others' time goes on: answer each marker, idle
                ts1, again = self.lockstep.marker(received, self.tel.target_system)
                for rec in (again, None if ts1 is None else self.lockstep.answered(Timesync(1, ts1))):
                    if rec is not None:
                        self._send(rec)
            return out
        if now - self._last_hb_sent >= 1.0:
            self._last_hb_sent = now
            self._send(Heartbeat(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE))
        for rx, rec in received:
            self._take(rec, rx)
        if self.phase in SETUP_PHASES:
            setup = self.setup
            out += setup.step(received, now, self.autopilot)
            self.phase = setup.phase
            if setup.failure is not None:
                self._fail_link(setup.failure)
            elif setup.mission is not None:
                self._start_flying(now)
        if self.phase is Phase.FLYING:  # also in the step that finished the set-up: its telemetry is fresh
            self._flying(received, now)
        elif self.phase is Phase.EXITING:
            if self.cfg.lockstep:  # time must go on for the vehicle to take the mode (and its heartbeat to show it)
                self._lockstep_reply(received, False, now)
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
        return target_of(self.tel)

    def _take(self, rec: Record, rx: float) -> None:
        self.obs.update(rec, rx)
        self.vclock.take(rec, rx)
        if type(rec) in TRAFFIC_RECORDS and self.phase is Phase.FLYING:
            self.traffic.hear(rec)

    def _set_mode(self, name: str) -> None:
        for rec in mode_requests(self.autopilot, self._target(), name):
            self._send(rec)

    def _finish(self, code: int, reason: str) -> None:
        """The end: a summary line (once the guidance exists) and :attr:`result`."""
        kf = self.obs.kf
        rejected = kf.rejected if kf is not None else 0
        resets = kf.resets if kf is not None else 0
        if self.gstate is not None:
            self._say(f"{reason}; {self.commands_sent} commands sent, {rejected} position fixes refused by the "
                      f"estimator, {self.packets_rejected} bad packets dropped, {self.packets_other} from other "
                      f"systems")  # fmt: skip
        wp = self.gstate.wp_index if self.gstate is not None else 0
        self.result = SessionResult(code, reason, self.commands_sent, wp, self.latencies_s, rejected, resets,
                                    self.packets_rejected, self.packets_other)  # fmt: skip
        self.phase = Phase.DONE

    def _fail_link(self, reason: str) -> None:
        self._say(f"error: {reason}")
        self._finish(EXIT_LINK, reason)

    # ------------------------------------------------------------------ phase 4: flying
    def _start_flying(self, now: float) -> None:
        mission, obstacles = self.setup.mission, self.setup.obstacles
        assert mission is not None
        self.guidance, why = make_guidance(self.cfg.guidance, self.cfg.airframe, self.cfg.gains, mission, obstacles)
        self.gstate = self.guidance.initial_state()
        self._say(f"mission: {len(mission)} waypoints, {len(obstacles)} obstacles")
        if why is not None:
            self._say(f"warning: {why}")
        self._send(flight_note(mission, obstacles, self.cfg.mission.local_frame, self.setup.filter_from_ms,
                               self.cfg.separation_m if self.cfg.fleet else None, self.cfg.atmosphere == "isa",
                               self.guidance.engine == "compiled"))  # fmt: skip
        for finding in check(self.cfg.airframe, self.cfg.gains, mission, obstacles):
            self._say(f"warning: {finding}")
        self.phase = Phase.FLYING
        if mission.takeoff_down_m is not None:  # NAV_TAKEOFF: the autopilot takes off, the guidance waits above it
            self._takeoff_down_m = mission.takeoff_down_m
            self._say(f"NAV_TAKEOFF: the take-off is the autopilot's; engaging above {-mission.takeoff_down_m:.0f} m")
            return
        self._ready_to_engage(now)

    def _ready_to_engage(self, now: float) -> None:
        guided = guided_mode(self.autopilot)
        if self.cfg.engage:
            self._start_engage(guided, now)
        else:
            self._say(f"waiting for the pilot to switch to {guided}")

    def _airborne(self, received: Sequence[Received], now: float) -> bool:
        """False (and time let go in lockstep) until the aircraft is above the mission's take-off altitude."""
        if self._takeoff_down_m is None:
            return True
        est = self.obs.estimate()
        if est is not None and est.down_m <= self._takeoff_down_m:
            self._takeoff_down_m = None
            self._say(f"above the take-off altitude ({-est.down_m:.0f} m)")
            self._ready_to_engage(now)
            return True
        if self.cfg.lockstep:
            self._lockstep_reply(received, False, now)
        return False

    def _flying(self, received: Sequence[Received], now: float) -> None:
        if not self._airborne(received, now):
            return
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
            vt = self.vclock.fix_time()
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
        if self.streams.update(received, position_type, tel.target_system):
            if self.streams.requests == 1:
                self._say(f"telemetry fell to {self.streams.measured_hz:.1f} positions/s of the {cfg.rate_hz:g} asked "
                          f"for (another station's stream request?): asking again")  # fmt: skip
            for rec in stream_requests(tel, cfg.rate_hz):
                self._send(rec)
        if cfg.lockstep:
            self._lockstep_reply(received, self._commanding, now)
        elif self._commanding and any(type(rec) is position_type for _, rec in received):
            self._maybe_command(now, pos_rx)
        elif self._commanding and self.obs.at_fix is not None and (  # (at_fix: a fix since the filter restart)
                now - self._last_cmd_wall > 2.5 * self.clock.period_s / self.vclock.rate()):  # fmt: skip
            self._maybe_command(now, None, predict_to=self.vclock.now(now))  # bridge a telemetry gap
        if self.phase is Phase.FLYING:
            self._status(now)

    def _mode_request_due(self, now: float) -> bool:
        """A mode request at most once a second, of local time or of vehicle time, whichever passes first."""
        vt = self.vclock.fix_time()
        due = now - self._last_mode_request >= 1.0 or (vt is not None and vt - self._last_mode_request_vt >= 1.0)
        if due:
            self._last_mode_request, self._last_mode_request_vt = now, vt if vt is not None else -math.inf
        return due

    def _maybe_command(self, now: float, rx_s: float | None, predict_to: float | None = None) -> None:
        """Command from the newest estimate (or the one predicted to ``predict_to``) when the clock says so;
        then end the flight at the mission's end or the time limit."""
        assert self.guidance is not None and self.gstate is not None
        est = self.obs.predicted_as_of_fixes(predict_to) if predict_to is not None else self.obs.at_fix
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
            end = self.guidance.mission.end_mode  # a final RTL or LOITER item says how the mission ends
            return self._begin_exit(EXIT_OK, "mission complete", now, end)
        limit = self.cfg.max_flight_s
        if limit is not None and est.t_s - self._start_vehicle_t > limit:
            self._begin_exit(EXIT_FAILED, f"flight time limit {limit:g} s reached", now)

    def _command(self, est: VehicleEstimate, rx_s: float | None, now: float) -> None:
        assert self.guidance is not None and self.gstate is not None
        tracks = self.traffic.tracks(est.t_s, self.tel.origin or self.tel.home, self.tel.target_system or 1)
        cmd, self.gstate = self.guidance.step(self.gstate, est, tracks)
        try:
            rec = setpoint(cmd, self.cfg.airframe, self.autopilot, est.heading_rad, est.t_s, self._target(),
                           est.airspeed_mps)
        except ValueError as exc:  # never reached with the saturated law; kept as the last guard
            self._say(f"refused a command: {exc}")
            return
        self._send(rec)
        self.lockstep.answered(rec)
        self.history.append((est.t_s, self.gstate.wp_index, cmd))
        if rx_s is not None:
            self.latencies_s.append(now - rx_s)
        self.commands_sent += 1
        self.last_command = cmd
        self._last_cmd_wall = now

    def _hold(self, est: VehicleEstimate) -> Record:
        """A wings-level, level-flight SET_ATTITUDE_TARGET for the time of ``est`` (not a guidance step)."""
        cmd = safe_command(self.cfg.airframe, self.cfg.gains, est)
        return setpoint(cmd, self.cfg.airframe, self.autopilot, est.heading_rad, est.t_s, self._target(),
                        est.airspeed_mps)

    def _lockstep_reply(self, received: Sequence[Received], commanding: bool, now: float) -> None:
        """Answer the plant's step marker exactly once per step (:mod:`apf_mav.drivers.lockstep`)."""
        ts1, again = self.lockstep.marker(received, self.tel.target_system)
        if again is not None:  # the plant did not see our answer: repeat it
            self._send(again)
        if ts1 is None:
            return
        sent_before = self.commands_sent
        est = self.obs.estimate()
        t_k = ts1 // 1_000_000 / 1000.0  # the step's time, in the milliseconds a command carries
        if commanding and est is not None and round(est.t_s * 1e3) == ts1 // 1_000_000:
            self._maybe_command(now, self.tel.position_rx_s(self.obs.origin))
        elif commanding and est is not None and 0.0 < t_k - est.t_s <= LOCKSTEP_PREDICT_MAX_S:
            # the step's telemetry is late or lost (latency, loss): the filter's prediction to t_k
            self._maybe_command(now, None, predict_to=t_k)
        if self.commands_sent == sent_before and self.phase in (Phase.FLYING, Phase.EXITING):
            if not commanding and self._engaging_since is not None and self.autopilot == "px4" and est is not None:
                self._send(self.lockstep.answered(self._hold(est)))  # PX4's proof of life is the reply
            else:
                self._send(self.lockstep.answered(Timesync(1, ts1)))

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
        if self.streams.measured_hz is not None:
            parts.append(f"pos {self.streams.measured_hz:.0f}/s")
        if self.last_command is not None:
            parts.append(f"bank {math.degrees(self.last_command.bank_rad):+.0f} deg")
            parts.append(f"thrust {self.last_command.thrust_n / self.cfg.airframe.thrust_max_n:.2f}")
        self._out.append(Status(tuple(parts)))

    # ------------------------------------------------------------------ phase 5: exiting
    def _begin_exit(self, code: int, reason: str, now: float, mode: str | None = None) -> None:
        self.phase = Phase.EXITING
        self._commanding = False
        self._exit = (code, reason)
        self._exit_mode = mode or self.cfg.on_exit
        why = " (the mission's last item)" if mode else ""
        self._say(f"switching to {self._exit_mode}{why}")
        self._exit_tries = 0
        self._exit_next = -math.inf
        self._exiting(now)

    def _exiting(self, now: float) -> None:
        assert self._exit is not None
        if self.tel.mode == self._exit_mode or (self._exit_tries >= EXIT_MODE_TRIES and now >= self._exit_next):
            return self._finish(*self._exit)
        if now >= self._exit_next:
            self._set_mode(self._exit_mode)
            self._exit_tries += 1
            self._exit_next = now + EXIT_MODE_RETRY_S
