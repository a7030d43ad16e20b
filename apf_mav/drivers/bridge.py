"""The live driver: the guidance core flying a MAVLink autopilot through SET_ATTITUDE_TARGET.

Sequence (each step announced on the status stream):

1. open the link (any pymavlink URL) and send HEARTBEAT at 1 Hz as an onboard controller
   (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, component 191, the vehicle's system id);
2. wait for the vehicle's heartbeat (``--wait-s``), then request the telemetry the core needs
   with MAV_CMD_SET_MESSAGE_INTERVAL (ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD
   at ``--rate``) and the EKF origin and home with MAV_CMD_REQUEST_MESSAGE, repeating until they come;
3. load the mission (a file, converted about the EKF origin, or ``vehicle``: downloaded with the
   mission protocol) and the obstacles;
4. wait for the pilot to select GUIDED (PX4: OFFBOARD), or with ``--engage`` switch to it (PX4
   first streams setpoints, as OFFBOARD requires);
5. on each new position (vehicle time), at most ``--rate`` times per vehicle second: estimate ->
   :meth:`Guidance.step` -> SET_ATTITUDE_TARGET (roll = bank, pitch = gamma + pitch offset, yaw
   left to the autopilot, thrust = thrust / maximum thrust);
6. the moment the vehicle leaves GUIDED, stop commanding and say so (the pilot's choice wins);
   ``--resume`` waits for GUIDED again, otherwise the bridge exits leaving the mode alone;
7. at mission end, on Ctrl-C or on a failure (stale telemetry, lost heartbeat) switch to
   ``--on-exit`` (LOITER or RTL) and exit.

Failsafes, each announced: the vehicle's heartbeat older than ``--heartbeat-timeout`` or its
position older than ``--telemetry-timeout`` (wall seconds) -> stop commanding and select the
on-exit mode; without ``--resume`` the bridge then exits, with it the bridge waits for the link
to come back (fresh telemetry for a second) and for GUIDED (re-selecting it itself with
``--engage``) and flies on. A non-finite or out-of-range command is never sent
(:func:`apf_mav.mavlink.link.attitude_target` refuses it). The pilot's mode change always wins. Short gaps
in the telemetry are bridged by the Kalman filter's prediction (:mod:`apf_mav.core.estimator`): while the
position is late by more than 2.5 command periods but younger than the telemetry timeout, commands
go on from the predicted state at the vehicle's estimated time.

With ``--signing-key`` everything sent is signed (MAVLink 2) and unsigned or wrongly signed
packets are refused and counted. Only the vehicle locked onto (``--target-system``, else the first
vehicle heartbeat) is followed; a bounded amount of input is read per loop, so a flood of packets
cannot stall the command stream.

Exit status: 0 mission complete, 1 failure (the on-exit mode was set), 2 bad input, 3 link
failure before flight (no vehicle, no position), 4 the pilot took over, 130 interrupted.
"""

from __future__ import annotations

import math
import select
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from ..core.airframe import Airframe
from ..core.field import Obstacle
from ..core.gains import Gains
from ..core.guidance import Guidance
from ..core.mission import Mission
from ..core.types import Command, GuidanceState, VehicleEstimate
from ..errors import InputError
from ..mavlink.link import (
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MSG_ATTITUDE,
    MSG_GLOBAL_POSITION_INT,
    MSG_GPS_GLOBAL_ORIGIN,
    MSG_HOME_POSITION,
    MSG_LOCAL_POSITION_NED,
    MSG_VFR_HUD,
    CommandClock,
    Observer,
    Telemetry,
    Tlog,
    attitude_target,
    mavlink,
    record_outgoing,
)
from ..mavlink.modes import Autopilot, guided_mode, mode_number

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_LINK = 3
EXIT_TAKEOVER = 4
EXIT_INTERRUPTED = 130


class LinkFailure(RuntimeError):
    """The vehicle could not be reached or stopped answering before flight."""


@dataclass
class BridgeConfig:
    url: str
    mission: str  # a file path or "vehicle"
    airframe: Airframe
    gains: Gains = field(default_factory=Gains)
    obstacles_path: str | None = None
    obstacles: tuple[Obstacle, ...] = ()  # used as given when obstacles_path is None
    local_mission: Mission | None = None  # a mission already in local NED (apf-mav sitl)
    autopilot: Autopilot | None = None  # None: from the vehicle's heartbeat
    engage: bool = False
    resume: bool = False
    rate_hz: float = 25.0
    on_exit: str = "LOITER"
    tlog_path: Path | None = None
    sysid: int | None = None  # None: the vehicle's
    compid: int = MAV_COMP_ID_ONBOARD_COMPUTER
    wait_s: float = 30.0  # for the vehicle heartbeat and the first position
    telemetry_timeout_s: float = 2.0  # position older than this (wall time) while flying -> failsafe
    heartbeat_timeout_s: float = 5.0  # peers count a component lost after 4-5 missed heartbeats
    estimator: bool = True  # the Kalman filter (filterpy) between telemetry and guidance
    signing_key: bytes | None = None  # MAVLink 2 signing secret (see apf_mav.mavlink.link.load_signing_key)
    target_system: int | None = None  # follow only this vehicle (default: the first vehicle heartbeat)
    max_flight_s: float | None = None  # vehicle time limit for the guided flight
    lockstep: bool = False  # answer the plant's lockstep markers (sitl-plant --lockstep)
    status: bool = True


@dataclass
class BridgeResult:
    exit_code: int
    reason: str
    commands_sent: int = 0
    waypoints_reached: int = 0
    latencies_s: list[float] = field(default_factory=list)
    fixes_rejected: int = 0  # positions the estimator's gate refused (glitches)
    estimator_resets: int = 0
    packets_rejected: int = 0  # datagrams and packets dropped: not MAVLink, bad CRC or signature, not our vehicle


class Bridge:
    """One session against one vehicle. :meth:`run` blocks until the flight ends."""

    PUMP_MAX_MESSAGES = 2000
    LOCKSTEP_PREDICT_MAX_S = 1.0  # in lockstep, predict at most this far past the newest fix
    PUMP_BUDGET_S = 0.01

    def __init__(self, cfg: BridgeConfig, out: TextIO = sys.stderr) -> None:
        if not (0.5 <= cfg.rate_hz <= 200.0):
            raise InputError("--rate", f"must be within 0.5..200 Hz, got {cfg.rate_hz!r}")
        cfg.on_exit = cfg.on_exit.upper()
        if cfg.on_exit not in ("LOITER", "RTL"):
            raise InputError("--on-exit", f"must be LOITER or RTL, got {cfg.on_exit!r}")
        self.cfg = cfg
        self.out = out
        self._live = bool(getattr(out, "isatty", lambda: False)())
        self._status_shown = False
        self._status_width = 0
        self.obs = Observer(geodetic=cfg.local_mission is None, use_filter=cfg.estimator)
        if cfg.target_system is not None:
            self.obs.tel.target_system = cfg.target_system
        self.clock = CommandClock(cfg.rate_hz)
        self.master: Any = None
        self.tlog: Tlog | None = None
        self.guidance: Guidance | None = None
        self.gstate: GuidanceState | None = None
        self.commands_sent = 0
        self.latencies_s: list[float] = []
        self._last_hb_sent = -math.inf
        self._last_status = -math.inf
        self._last_cmd: Command | None = None
        self._mavlink: Any = None
        self._last_cmd_wall = -math.inf
        self._clock_ref: tuple[float, float] | None = None  # (vehicle time, wall time) of an early fix
        self._clock_rate = 1.0  # vehicle seconds per wall second (sitl --speedup runs faster)
        self._start_vehicle_t: float | None = None
        self._engaging_since: float | None = None
        self._setup_started: float | None = None
        self._engage_stream_t0: float | None = None
        self._last_mode_request = -math.inf
        self._last_mode_request_vt = -math.inf
        self._lockstep_ts1: int | None = None
        self._lockstep_answer: Any = None
        self.abort_if: Callable[[], str | None] | None = None  # polled: a reason ends the session (e.g. peer died)
        self.history: list[tuple[float, int]] = []  # (vehicle time, waypoint index) of every command sent

    @property
    def tel(self) -> Telemetry:
        return self.obs.tel

    # ------------------------------------------------------------------ plumbing
    def say(self, text: str) -> None:
        if self.cfg.status:
            if self._status_shown:  # end the live status line before an event line
                print(file=self.out)
                self._status_shown = False
            print(f"apf-mav: {text}", file=self.out, flush=True)

    def open(self) -> None:
        """Open the link (binds a udpin port at once) and the tlog."""
        mavutil = mavlink()
        self._mavlink = mavutil.mavlink
        try:
            self.master = mavutil.mavlink_connection(
                self.cfg.url,
                source_system=self.cfg.sysid or 1,
                source_component=self.cfg.compid,
                dialect="ardupilotmega",
                autoreconnect=True,
            )
        except Exception as exc:  # pymavlink raises many kinds for a bad URL or device
            raise InputError("--connect", f"cannot open {self.cfg.url!r}: {exc}") from None
        port = getattr(self.master, "port", None)
        if port is not None and hasattr(port, "setsockopt"):  # room for bursts: a flood must not push telemetry out
            import socket

            try:
                port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            except OSError:
                pass
        if self.cfg.signing_key is not None:
            # sign everything sent; refuse every unsigned or wrongly signed packet (pymavlink counts them)
            self.master.setup_signing(self.cfg.signing_key, sign_outgoing=True, allow_unsigned_callback=None)
        if self.cfg.tlog_path is not None:
            self.tlog = Tlog(self.cfg.tlog_path)
            record_outgoing(self.master, self.tlog)

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None
        if self.master is not None:
            self.master.close()
            self.master = None

    def _heartbeat(self, now: float) -> None:
        if now - self._last_hb_sent >= 1.0:
            self._last_hb_sent = now
            m = self._mavlink
            self.master.mav.heartbeat_send(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0,
                                           m.MAV_STATE_ACTIVE)  # fmt: skip

    def _pump(self, timeout_s: float) -> list[Any]:
        """Wait up to ``timeout_s`` for traffic, then read everything pending. Heartbeat kept up."""
        if self.abort_if is not None and (reason := self.abort_if()) is not None:
            raise LinkFailure(reason)
        self._heartbeat(time.monotonic())
        fd = getattr(self.master, "fd", None)
        if fd is not None:
            select.select([fd], [], [], max(0.0, timeout_s))
        else:
            time.sleep(min(timeout_s, 0.01))
        msgs: list[Any] = []
        budget_end = time.monotonic() + self.PUMP_BUDGET_S
        sock = getattr(self.master, "port", None)
        if getattr(self.master, "udp_server", False) and sock is not None:
            self._read_udp(sock, msgs, budget_end)
            return msgs
        for _ in range(self.PUMP_MAX_MESSAGES):  # bounded: a flood cannot hold the loop here
            try:
                msg = self.master.recv_msg()
            except (OSError, ValueError):  # a broken datagram or a closed port: count and go on
                self.tel.rejected += 1
                break
            if msg is None:
                break
            self._take(msg, msgs)
            if time.monotonic() > budget_end:
                break
        return msgs

    def _take(self, msg: Any, msgs: list[Any]) -> None:
        now = time.monotonic()
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.tel.rejected += 1
            return
        if self.tlog is not None:
            self.tlog.write(bytes(msg.get_msgbuf()))
        self.obs.update(msg, now)
        if kind == self.obs.position_kind and self._clock_ref is None and self.tel.local is not None:
            self._clock_ref = (self.tel.local[0], now)
        msgs.append(msg)

    def _read_udp(self, sock: Any, msgs: list[Any], budget_end: float) -> None:
        """Datagrams straight from the socket, screened before pymavlink sees them.

        Once the vehicle is known, a datagram must begin with a MAVLink magic byte and carry the
        vehicle's system id; anything else is counted and dropped for the cost of two byte
        comparisons, so that a flood of junk cannot starve the parser of the vehicle's telemetry.
        Only the addresses the vehicle's packets come from are answered (pymavlink's udpin would
        answer every sender).
        """
        master = self.master
        target = self.tel.target_system
        for _ in range(self.PUMP_MAX_MESSAGES):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.tel.rejected += 1
                return
            if target is not None:
                magic = data[0] if data else 0
                sysid = (
                    data[5] if magic == 0xFD and len(data) > 6 else data[3] if magic == 0xFE and len(data) > 4 else -1
                )
                if sysid != target:
                    self.tel.rejected += 1
                    continue
            try:
                parsed = master.mav.parse_buffer(data) or []
            except Exception:  # pymavlink raises its own error types for some broken input
                self.tel.rejected += 1
                continue
            good = False
            for msg in parsed:
                if msg.get_type() != "BAD_DATA":
                    master.post_message(msg)
                    good = good or target is None or msg.get_srcSystem() == target
                self._take(msg, msgs)
            if good and addr not in master.clients:
                master.clients.add(addr)
            if good:
                master.clients_last_alive[addr] = time.time()
            if time.monotonic() > budget_end:
                return

    def _target(self) -> tuple[int, int]:
        return self.tel.target_system or 1, 1

    def _command_long(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        ts, tc = self._target()
        self.master.mav.command_long_send(ts, tc, command, 0, *p)

    def _request_streams(self) -> None:
        interval_us = 1e6 / self.cfg.rate_hz
        for msg_id in (MSG_ATTITUDE, MSG_LOCAL_POSITION_NED, MSG_GLOBAL_POSITION_INT, MSG_VFR_HUD):
            self._command_long(MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
        if self.tel.origin is None:
            self._command_long(MAV_CMD_REQUEST_MESSAGE, MSG_GPS_GLOBAL_ORIGIN)
        if self.tel.home is None:
            self._command_long(MAV_CMD_REQUEST_MESSAGE, MSG_HOME_POSITION)

    def set_mode(self, name: str) -> None:
        number = mode_number(self.autopilot, name)
        ts, _ = self._target()
        self.master.mav.set_mode_send(ts, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        if self.autopilot == "px4":
            main, sub = (number >> 16) & 0xFF, (number >> 24) & 0xFF
            self._command_long(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        else:
            self._command_long(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)

    @property
    def autopilot(self) -> Autopilot:
        return self.cfg.autopilot or self.tel.autopilot or "ardupilot"

    # ------------------------------------------------------------------ phases
    def _wait_vehicle(self) -> None:
        self.say(f"connecting to {self.cfg.url}; waiting for a vehicle heartbeat (up to {self.cfg.wait_s:g} s)")
        deadline = time.monotonic() + self.cfg.wait_s
        while self.tel.heartbeat_rx_s is None:
            if time.monotonic() > deadline:
                raise LinkFailure(f"no vehicle heartbeat on {self.cfg.url} within {self.cfg.wait_s:g} s")
            self._setup_lockstep(self._pump(0.1))
        if self.cfg.sysid is None:
            self.master.mav.srcSystem = self.tel.target_system
        if self.cfg.autopilot and self.tel.autopilot and self.cfg.autopilot != self.tel.autopilot:
            self.say(f"warning: --autopilot {self.cfg.autopilot} but the vehicle says {self.tel.autopilot}")
        self.say(f"vehicle {self.tel.target_system} ({self.tel.autopilot or 'unknown autopilot'}), mode "
                 f"{self.tel.mode}")  # fmt: skip

    def _wait_position(self) -> None:
        deadline = time.monotonic() + self.cfg.wait_s
        last_request = -math.inf
        need_origin = self.cfg.local_mission is None or self.cfg.obstacles_path is not None
        ready_since: float | None = None  # when all but the EKF origin had arrived
        while True:
            now = time.monotonic()
            if now - last_request >= 1.0:  # first of all: the streams at the command rate
                last_request = now
                self._request_streams()
            if self.tel.estimate() is not None:
                if self.tel.origin is not None:
                    return
                ready_since = now if ready_since is None else ready_since
                if self.tel.home is not None and now - ready_since > 3.0:
                    self.say("no GPS_GLOBAL_ORIGIN from the vehicle: using HOME_POSITION as the local origin")
                    from ..core.geo import GeoOrigin

                    self.obs.set_origin(GeoOrigin(*self.tel.home))
                    return
                if not need_origin:  # a mission in local metres: LOCAL_POSITION_NED is all it takes
                    return
            if now > deadline:
                missing = [n for n, ok in (("LOCAL_POSITION_NED", self.tel.local), ("ATTITUDE", self.tel.attitude),
                           ("VFR_HUD", self.tel.airspeed_mps), ("GPS_GLOBAL_ORIGIN or HOME_POSITION",
                           self.tel.origin or self.tel.home)) if ok is None]  # fmt: skip
                raise LinkFailure(f"no {', '.join(missing)} from the vehicle within {self.cfg.wait_s:g} s")
            self._setup_lockstep(self._pump(0.05))

    def _load_mission(self) -> None:
        from ..core.geo import GeoOrigin

        origin_t = self.tel.origin or self.tel.home
        origin = GeoOrigin(*origin_t) if origin_t is not None else None
        home = GeoOrigin(*self.tel.home) if self.tel.home is not None else origin
        # a geodetic mission flies in GLOBAL_POSITION_INT about the origin (self.obs), a local one in
        # LOCAL_POSITION_NED
        if self.cfg.local_mission is not None:
            mission = self.cfg.local_mission
        elif self.cfg.mission == "vehicle":
            mission = self._download_mission(origin, home)
        else:
            from ..formats.missionfiles import read_mission

            read = read_mission(self.cfg.mission)
            for note in read.notes:
                self.say(f"mission note: {note}")
            mission = read.to_mission(origin)
        obstacles = self.cfg.obstacles
        if self.cfg.obstacles_path is not None:
            from ..formats.missionfiles import read_obstacles

            obstacles = read_obstacles(self.cfg.obstacles_path, origin, home)
        self.guidance = Guidance(self.cfg.airframe, self.cfg.gains, mission, obstacles)
        self.gstate = self.guidance.initial_state()
        self.say(f"mission: {len(mission)} waypoints, {len(obstacles)} obstacles")
        from ..core.feasibility import check

        for finding in check(self.cfg.airframe, self.cfg.gains, mission, obstacles):
            self.say(f"warning: {finding}")

    def _download_mission(self, origin: Any, home: Any) -> Mission:
        from ..formats.missionfiles import mission_from_items

        items = download_mission_items(self, timeout_s=self.cfg.wait_s)
        return mission_from_items(items, origin, home=home, first_is_home=self.autopilot == "ardupilot",
                                  source="vehicle mission")  # fmt: skip

    # ------------------------------------------------------------------ flight
    def _send_command(self, est: VehicleEstimate, rx_s: float | None) -> None:
        assert self.guidance is not None and self.gstate is not None
        cmd, self.gstate = self.guidance.step(self.gstate, est)
        try:
            mask, q, thrust = attitude_target(cmd, self.cfg.airframe, self.autopilot, est.heading_rad)
        except ValueError as exc:  # never reached with the saturated law; kept as the last guard
            self.say(f"refused a command: {exc}")
            return
        ts, tc = self._target()
        t_ms = int(round(est.t_s * 1000.0)) & 0xFFFFFFFF
        msg = self.master.mav.set_attitude_target_encode(t_ms, ts, tc, mask, q, 0.0, 0.0, 0.0, thrust)
        self.master.mav.send(msg)
        self._lockstep_answer = msg
        self.history.append((est.t_s, self.gstate.wp_index))
        if rx_s is not None:
            self.latencies_s.append(time.monotonic() - rx_s)
        self.commands_sent += 1
        self._last_cmd = cmd
        self._last_cmd_wall = time.monotonic()

    def _status(self, now: float, force: bool = False) -> None:
        if not self.cfg.status or (not force and now - self._last_status < 1.0):
            return
        self._last_status = now
        g = self.guidance
        est = self.obs.estimate()
        parts = [f"mode {self.tel.mode}"]
        if g is not None and self.gstate is not None and est is not None:
            k = min(self.gstate.wp_index, len(g.mission) - 1)
            wp = g.mission.waypoints_ned[k]
            dist = math.dist((est.north_m, est.east_m, est.down_m), wp)
            parts.append(f"wp {min(self.gstate.wp_index + 1, len(g.mission))}/{len(g.mission)} {dist:.0f} m")
            parts.append(f"speed {est.airspeed_mps:.1f} m/s")
        if self._last_cmd is not None:
            parts.append(f"bank {math.degrees(self._last_cmd.bank_rad):+.0f} deg")
            parts.append(f"thrust {self._last_cmd.thrust_n / self.cfg.airframe.thrust_max_n:.2f}")
        loss = self.master.packet_loss() if self.master is not None else 0.0
        parts.append(f"link {100.0 - loss:.0f}% ({self.tel.rejected} bad)")
        line = "apf-mav: " + " | ".join(parts)
        if self._live:  # a terminal: one status line, rewritten in place
            print("\r" + line.ljust(self._status_width), end="", file=self.out, flush=True)
            self._status_width = len(line)
            self._status_shown = True
        else:  # a pipe or a file: one line a second
            print(line, file=self.out, flush=True)

    def _fly(self) -> BridgeResult:
        assert self.guidance is not None
        guided = guided_mode(self.autopilot)
        if self.cfg.engage:
            self._start_engage(guided)
        else:
            self.say(f"waiting for the pilot to switch to {guided}")
        commanding = False
        link_lost: str | None = None  # the failsafe in force, while waiting for the link (with --resume)
        link_back_since: float | None = None
        while True:
            msgs = self._pump(0.005 if commanding else 0.02)
            now = time.monotonic()
            hb_age = now - self.tel.heartbeat_rx_s if self.tel.heartbeat_rx_s is not None else 0.0
            pos_rx = self.tel.position_rx_s(self.obs.origin)
            pos_age = now - pos_rx if pos_rx is not None else 0.0
            healthy = hb_age <= self.cfg.heartbeat_timeout_s and pos_age <= self.cfg.telemetry_timeout_s
            if link_lost is None and not healthy and commanding:
                link_lost = (f"vehicle heartbeat lost for {hb_age:.1f} s" if hb_age > self.cfg.heartbeat_timeout_s
                             else f"no position for {pos_age:.1f} s")  # fmt: skip
                self.say(f"failsafe: {link_lost}: commands stopped, selecting {self.cfg.on_exit}")
                commanding = False
                if not self.cfg.resume:
                    self._exit_mode()
                    return self._result(EXIT_FAILED, link_lost)
                self._last_mode_request = self._last_mode_request_vt = -math.inf
            if link_lost is not None:
                if self.tel.mode != self.cfg.on_exit and self._mode_request_due(now):
                    self.set_mode(self.cfg.on_exit)  # repeated until the vehicle shows it (the link may be down)
                if self.cfg.lockstep:
                    self._lockstep_reply(msgs, False)  # time must go on for the link to come back
                # back once the telemetry has been fresh for a second of the vehicle's time (lockstep runs
                # many vehicle seconds per wall second; real time one)
                vt = self._vehicle_time()
                if not healthy or vt is None:
                    link_back_since = None
                elif link_back_since is None:
                    link_back_since = vt
                if link_back_since is None or vt is None or vt - link_back_since < 1.0:
                    continue
                self.say(f"link back after the failsafe ({link_lost}): --resume")
                link_lost = None
                if self.tel.mode != guided and self.cfg.engage:
                    self._start_engage(guided)
            mode_ok = self.tel.mode == guided
            if commanding and not mode_ok:
                self.say(f"the vehicle left {guided} (mode {self.tel.mode}): the pilot has control; commands stopped")
                commanding = False
                if not self.cfg.resume:
                    return self._result(EXIT_TAKEOVER, f"pilot took over (mode {self.tel.mode})")
                self.say(f"--resume: waiting for {guided} again")
            elif not commanding and mode_ok:
                self.say(f"{guided}: flying the mission")
                commanding = True
                self._engaging_since = None
            if not commanding and self._engaging_since is not None:
                self._engage_step(guided, msgs, now)
            if self.cfg.lockstep:
                done = self._lockstep_reply(msgs, commanding)
            elif commanding and any(m.get_type() == self.obs.position_kind for m in msgs):
                done = self._maybe_command(pos_rx)
            elif (
                commanding
                and pos_rx is not None
                and now - self._last_cmd_wall > 2.5 * self.clock.period_s / self._rate()
            ):
                done = self._maybe_command(None, predict_to=self._vehicle_now(now))  # bridge a telemetry gap
            else:
                done = None
            if done is not None:
                return done
            self._status(now)

    def _rate(self) -> float:
        """Vehicle seconds per wall second, from the fixes so far (1 until there are 2 s of them)."""
        if self._clock_ref is not None and self.tel.local is not None and self.tel.local_rx_s is not None:
            dt_wall = self.tel.local_rx_s - self._clock_ref[1]
            if dt_wall > 2.0:
                self._clock_rate = max(0.1, min(100.0, (self.tel.local[0] - self._clock_ref[0]) / dt_wall))
        return self._clock_rate

    def _vehicle_now(self, now: float) -> float:
        """The vehicle's time now, extrapolated from its newest fix."""
        pos_rx = self.tel.position_rx_s(self.obs.origin)
        est = self.obs.estimate()
        assert est is not None and pos_rx is not None
        return est.t_s + (now - pos_rx) * self._rate()

    def _maybe_command(self, rx_s: float | None, predict_to: float | None = None) -> BridgeResult | None:
        """Command from the newest estimate (or the one predicted to ``predict_to``) when the clock says so.

        Returns the end of the flight (mission complete, time limit) or None to go on.
        """
        assert self.guidance is not None and self.gstate is not None
        est = self.obs.estimate(predict_to)
        if predict_to is None and not self.clock.due(est):
            return None
        assert est is not None
        if predict_to is not None and est.t_s - self.clock.last_command_t_s < self.clock.period_s - 1e-3:
            return None
        self.clock.fired(est)
        if self._start_vehicle_t is None:
            self._start_vehicle_t = est.t_s
        self._send_command(est, rx_s)
        if self.gstate.wp_index >= len(self.guidance.mission):
            self._status(time.monotonic(), force=True)
            self._exit_mode()
            return self._result(EXIT_OK, "mission complete")
        if self.cfg.max_flight_s is not None and est.t_s - self._start_vehicle_t > self.cfg.max_flight_s:
            self._exit_mode()
            return self._result(EXIT_FAILED, f"flight time limit {self.cfg.max_flight_s:g} s reached")
        return None

    def _setup_lockstep(self, msgs: list[Any]) -> None:
        """During set-up the plant's clock is held still (the first command then acts at t = 0), unless
        set-up cannot finish at a frozen clock: telemetry delayed by the plant's --latency-ms is
        released only as simulated time passes. So when markers come but no heartbeat (for 0.3 s), or
        set-up has waited 3 s for something (a delayed answer to a request), each marker is answered
        idle and time moves on step by step until the set-up is done."""
        if not self.cfg.lockstep:
            return
        now = time.monotonic()
        if self._setup_started is None:
            self._setup_started = now
        waited = now - self._setup_started
        if not ((self.tel.heartbeat_rx_s is None and waited > 0.3) or waited > 3.0):
            return
        for m in msgs:
            if m.get_type() != "TIMESYNC" or m.tc1 != 0:
                continue
            if m.ts1 != self._lockstep_ts1:
                self._lockstep_ts1 = m.ts1
                self._lockstep_answer = self.master.mav.timesync_encode(1, m.ts1)
            self.master.mav.send(self._lockstep_answer)  # a repeated marker: our answer was lost

    def _lockstep_reply(self, msgs: list[Any], commanding: bool) -> BridgeResult | None:
        """Answer the plant's step marker (see ``sitl_plant/lockstep.py``) exactly once per step.

        The marker TIMESYNC(tc1=0, ts1=t_k ns) ends the step's telemetry burst. The answer is the
        SET_ATTITUDE_TARGET computed from that burst (its time_boot_ms is t_k) or, with nothing to
        command, TIMESYNC(tc1 != 0, ts1 echoed). A repeated marker gets the same answer again.
        """
        ts = self.tel.target_system
        markers = [m for m in msgs if m.get_type() == "TIMESYNC" and m.tc1 == 0 and m.get_srcSystem() == ts]
        if not markers:
            return None
        ts1 = markers[-1].ts1
        if ts1 == self._lockstep_ts1:  # the plant did not see our answer: repeat it
            if self._lockstep_answer is not None:
                self.master.mav.send(self._lockstep_answer)
            return None
        self._lockstep_ts1 = ts1
        sent_before = self.commands_sent
        done = None
        est = self.obs.estimate()
        t_k = ts1 // 1_000_000 / 1000.0  # the step's time, in the milliseconds a command carries
        if commanding and est is not None and round(est.t_s * 1e3) == ts1 // 1_000_000:
            done = self._maybe_command(self.tel.position_rx_s(self.obs.origin))
        elif commanding and est is not None and 0.0 < t_k - est.t_s <= self.LOCKSTEP_PREDICT_MAX_S:
            # the step's telemetry is late or lost (latency, loss): the filter's prediction to t_k
            done = self._maybe_command(None, predict_to=t_k)
        if self.commands_sent == sent_before and done is None:
            if not commanding and self._engaging_since is not None and self.autopilot == "px4" and est is not None:
                self._lockstep_answer = self._hold_message(est)  # PX4's proof of life is the reply
            else:
                self._lockstep_answer = self.master.mav.timesync_encode(1, ts1)
            self.master.mav.send(self._lockstep_answer)
        return done

    def _start_engage(self, guided: str) -> None:
        """--engage: select GUIDED; for PX4 first stream setpoints, as OFFBOARD requires (> 2 Hz)."""
        self.say(f"--engage: switching to {guided}" + (" after a setpoint stream" if self.autopilot == "px4" else ""))
        self._engaging_since = time.monotonic()
        self._engage_stream_t0 = None
        self._last_mode_request = self._last_mode_request_vt = -math.inf

    def _engage_step(self, guided: str, msgs: list[Any], now: float) -> None:
        """While engaging: PX4 gets a wings-level setpoint on each new position (outside lockstep, where the
        step reply carries it) and, after a second of vehicle time of them, the mode request; ArduPilot gets
        the mode request at once. Requests repeat each second until the heartbeat shows the mode."""
        est = self.obs.estimate()
        if self.autopilot == "px4":
            if est is None:
                return
            if not self.cfg.lockstep and any(m.get_type() == self.obs.position_kind for m in msgs):
                self.master.mav.send(self._hold_message(est))
            if self._engage_stream_t0 is None:
                self._engage_stream_t0 = est.t_s
            if est.t_s - self._engage_stream_t0 < 1.0:
                return
        if self._mode_request_due(now):
            self.set_mode(guided)

    def _vehicle_time(self) -> float | None:
        """The vehicle time of the newest position fix."""
        fix = self.tel.fix(self.obs.origin)
        return fix[0] if fix is not None else None

    def _mode_request_due(self, now: float) -> bool:
        """A mode request at most once a second, of wall time or of vehicle time, whichever passes first."""
        vt = self._vehicle_time()
        due = now - self._last_mode_request >= 1.0 or (vt is not None and vt - self._last_mode_request_vt >= 1.0)
        if due:
            self._last_mode_request, self._last_mode_request_vt = now, vt if vt is not None else -math.inf
        return due

    def _hold_message(self, est: VehicleEstimate) -> Any:
        """A wings-level, level-flight SET_ATTITUDE_TARGET for the time of ``est`` (not a guidance step)."""
        from ..core.law import safe_command

        cmd = safe_command(self.cfg.airframe, self.cfg.gains, est)
        mask, q, thrust = attitude_target(cmd, self.cfg.airframe, self.autopilot, est.heading_rad)
        ts, tc = self._target()
        t_ms = int(round(est.t_s * 1000.0)) & 0xFFFFFFFF
        return self.master.mav.set_attitude_target_encode(t_ms, ts, tc, mask, q, 0.0, 0.0, 0.0, thrust)

    def _exit_mode(self) -> None:
        self.say(f"switching to {self.cfg.on_exit}")
        for _ in range(3):
            self.set_mode(self.cfg.on_exit)
            self._pump(0.05)
            if self.tel.mode == self.cfg.on_exit:
                break

    def _result(self, code: int, reason: str) -> BridgeResult:
        assert self.gstate is not None
        kf = self.obs.kf
        rejected = kf.rejected if kf is not None else 0
        resets = kf.resets if kf is not None else 0
        self.say(f"{reason}; {self.commands_sent} commands sent, {rejected} position fixes refused by the estimator, "
                 f"{self.tel.rejected} packets dropped")  # fmt: skip
        return BridgeResult(code, reason, self.commands_sent, self.gstate.wp_index, self.latencies_s, rejected, resets,
                            self.tel.rejected)  # fmt: skip

    def run(self) -> BridgeResult:
        """Connect (unless :meth:`open` was called), prepare and fly; always leaves the link closed."""
        if self.master is None:
            self.open()
        try:
            try:
                self._wait_vehicle()
                self._wait_position()
            except LinkFailure as exc:
                self.say(f"error: {exc}")
                return BridgeResult(EXIT_LINK, str(exc))
            self._load_mission()
            try:
                return self._fly()
            except LinkFailure as exc:
                self.say(f"error: {exc}")
                return self._result(EXIT_LINK, str(exc))
            except KeyboardInterrupt:
                self.say("interrupted")
                self._exit_mode()
                return self._result(EXIT_INTERRUPTED, "interrupted")
        finally:
            self.close()


def download_mission_items(bridge: Bridge, timeout_s: float = 10.0) -> list[Any]:
    """The vehicle's mission with the mission protocol (MISSION_REQUEST_LIST / COUNT / REQUEST_INT / ITEM_INT / ACK)."""
    master = bridge.master
    ts, tc = bridge._target()
    deadline = time.monotonic() + timeout_s
    count: int | None = None
    last_ask = -math.inf
    while count is None:
        if time.monotonic() > deadline:
            raise LinkFailure("the vehicle did not answer MISSION_REQUEST_LIST")
        if time.monotonic() - last_ask > 1.0:
            last_ask = time.monotonic()
            master.mav.mission_request_list_send(ts, tc, 0)
        for m in bridge._pump(0.05):
            if m.get_type() == "MISSION_COUNT" and m.get_srcSystem() == ts:
                count = m.count
    items: dict[int, Any] = {}
    while len(items) < count:
        seq = next(i for i in range(count) if i not in items)
        if time.monotonic() > deadline:
            raise LinkFailure(f"mission download stalled at item {seq} of {count}")
        master.mav.mission_request_int_send(ts, tc, seq, 0)
        t_ask = time.monotonic()
        while seq not in items and time.monotonic() - t_ask < 0.5:
            for m in bridge._pump(0.05):
                if m.get_type() == "MISSION_ITEM_INT" and m.get_srcSystem() == ts and m.seq < count:
                    items[m.seq] = m
    master.mav.mission_ack_send(ts, tc, 0, 0)
    return [items[i] for i in range(count)]
