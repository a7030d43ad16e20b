"""Phases 1-3 of a flight session: find the vehicle, get its telemetry and origin, load the mission.

1. **connecting**: until a vehicle's heartbeat comes (``wait_s``);
2. **setting up**: request the telemetry the core needs with MAV_CMD_SET_MESSAGE_INTERVAL
   (ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD at ``rate_hz``; again a second later only if
   a request went without a COMMAND_ACK) and the EKF origin and home with MAV_CMD_REQUEST_MESSAGE, once a
   second until they come; HOME_POSITION stands in
   for a missing origin after 3 s; a mission in local metres needs neither;
3. **loading**: place the mission and obstacles about the origin, or download the vehicle's
   mission and fence (:mod:`apf_mav.mavlink.mission_protocol`); with ``upload`` (``apf-mav sitl``,
   ``fly --upload``) put them on the vehicle first (mission, then fence) and fly what it sends back, so the
   log holds the mission and obstacles flown.

No I/O: :meth:`SetUp.step` takes what arrived and the time and returns actions, like the session.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..core.field import Obstacle
from ..core.geo import GeoOrigin
from ..core.mission import Mission
from ..formats.fences import Fence, fence_from_items, fence_items, obstacle_zones, zones_said
from ..formats.missions import MissionItem, geo_mission_from_items, mission_items
from ..mavlink.messages import (
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_SEVERITY_INFO,
    Attitude,
    CommandAck,
    CommandLong,
    GlobalPositionInt,
    GpsGlobalOrigin,
    HomePosition,
    LocalPositionNed,
    MissionItemInt,
    Statustext,
    VfrHud,
    command_long,
)
from ..mavlink.mission_protocol import MissionDownload, MissionUpload
from ..mavlink.modes import Autopilot
from ..mavlink.setpoints import time_boot_ms
from .lockstep import LockstepReplies
from .observer import Observer, Telemetry
from .session_types import Action, Phase, Received, Say, Send, SessionConfig, target_of

STREAMS = (Attitude, LocalPositionNed, GlobalPositionInt, VfrHud)
HOME_FOR_ORIGIN_AFTER_S = 3.0


def item_record(it: MissionItem, target: tuple[int, int], mission_type: int) -> MissionItemInt:
    """A mission or fence item as the MISSION_ITEM_INT record sent to ``target``."""
    p = it.params
    return MissionItemInt(target[0], target[1], it.seq, it.frame, it.command, 0, 1, p[0], p[1], p[2], p[3], it.x,
                          it.y, float(it.z), mission_type)  # fmt: skip


FLIGHT_NOTE = "apf-mav: {wp} wp, {ob} obst, {frame}, t={ms}"  # <= 50 characters for any count and time
JIT = " jit"  # the flight note's mark of the compiled guidance


def flight_note(mission: Mission, obstacles: tuple[Obstacle, ...], local_frame: bool, filter_from_ms: int,
                fleet_separation_m: float | None = None, isa: bool = True,
                compiled: bool = False) -> Statustext:  # fmt: skip
    """The STATUSTEXT the bridge sends as it starts flying. Ground stations show it; replay reads from it which
    positions the guidance flew on (LOCAL_POSITION_NED for a mission in local metres, else GLOBAL_POSITION_INT),
    the fix the filter started afresh on (``t=`` its time_boot_ms) and, in a fleet, `` fleet R``: the others'
    positions were traffic, R metres the protected radius (left out where it would not fit in 50 characters).
    The frame is marked ``-C`` (``LOCAL-C``) where the airspeed was taken as true (``--atmosphere constant``), not
    equivalent with the ISA's density at the altitude; `` jit`` where the compiled guidance flew
    (:mod:`apf_mav.drivers.engines`; left out where it would not fit, as the fleet's part)."""
    frame = ("LOCAL" if local_frame else "GLOBAL") + ("" if isa else "-C")
    text = FLIGHT_NOTE.format(wp=len(mission), ob=len(obstacles), frame=frame, ms=filter_from_ms)
    if fleet_separation_m is not None and len(text) + len(suffix := f" fleet {fleet_separation_m:g}") <= 50:
        text += suffix
    if compiled and len(text) + len(JIT) <= 50:
        text += JIT
    return Statustext(MAV_SEVERITY_INFO, text)


def stream_requests(tel: Telemetry, rate_hz: float) -> list[CommandLong]:
    """MAV_CMD_SET_MESSAGE_INTERVAL for every telemetry stream the core needs, at ``rate_hz``."""
    target = target_of(tel)
    return [command_long(target, MAV_CMD_SET_MESSAGE_INTERVAL, kind.MSG_ID, 1e6 / rate_hz) for kind in STREAMS]


class SetUp:
    """Connecting -> setting up -> loading; then :attr:`mission` and :attr:`obstacles` are set (or :attr:`failure`)."""

    def __init__(self, cfg: SessionConfig, obs: Observer, lockstep: LockstepReplies) -> None:
        self.cfg = cfg
        self.obs = obs
        self.lockstep = lockstep
        self.phase = Phase.CONNECTING
        self.mission: Mission | None = None
        self.obstacles: tuple[Obstacle, ...] = ()
        self.failure: str | None = None
        self._out: list[Action] = []
        self._deadline: float | None = None
        self._last_request = -float("inf")
        self._streams_unanswered = 0  # SET_MESSAGE_INTERVAL requests sent without a COMMAND_ACK yet
        self._ready_since: float | None = None
        self._transfers: list[MissionUpload | MissionDownload] = []
        self._mission_dl: MissionDownload | None = None
        self._fence_dl: MissionDownload | None = None
        self.filter_from_ms = 0  # the vehicle time (ms) after which the filter started afresh for the flight

    @property
    def done(self) -> bool:
        return self.mission is not None or self.failure is not None

    def step(self, received: Sequence[Received], now: float, autopilot: Autopilot) -> list[Action]:
        out = self._out = []
        if self.cfg.lockstep and self.phase in (Phase.CONNECTING, Phase.SETTING_UP, Phase.LOADING):
            out += [Send(r) for r in self.lockstep.during_setup(received, now, self.obs.tel.heartbeat_rx_s is not None)]
        if self.phase is Phase.CONNECTING:
            self._connecting(now)
        if self.phase is Phase.SETTING_UP:
            target = self.obs.tel.target_system
            for _, rec in received:
                if type(rec) is CommandAck and rec.command == MAV_CMD_SET_MESSAGE_INTERVAL and rec.sysid == target:
                    self._streams_unanswered = max(0, self._streams_unanswered - 1)
            self._setting_up(now, autopilot)
        if self.phase is Phase.LOADING:
            self._loading(received, now, autopilot)
        return out

    def _fail(self, reason: str) -> None:
        self.failure = reason

    def _connecting(self, now: float) -> None:
        cfg, tel = self.cfg, self.obs.tel
        if self._deadline is None:
            self._deadline = now + cfg.wait_s
            self._out.append(Say(f"connecting to {cfg.link_name}; waiting for a vehicle heartbeat (up to "
                                 f"{cfg.wait_s:g} s)"))  # fmt: skip
        if tel.heartbeat_rx_s is None:
            if now > self._deadline:
                self._fail(f"no vehicle heartbeat on {cfg.link_name} within {cfg.wait_s:g} s")
            return
        if cfg.autopilot and tel.autopilot and cfg.autopilot != tel.autopilot:
            self._out.append(Say(f"warning: --autopilot {cfg.autopilot} but the vehicle says {tel.autopilot}"))
        self._out.append(Say(f"vehicle {tel.target_system} ({tel.autopilot or 'unknown autopilot'}), mode {tel.mode}"))
        self.phase = Phase.SETTING_UP
        self._deadline = now + cfg.wait_s

    def _request_streams(self, first: bool) -> None:
        """The streams at the command rate (again only if a request went unanswered: issue 16, PX4 logged lost
        command acks when each was sent every second until the telemetry came), and the origin and home."""
        tel = self.obs.tel
        target = target_of(tel)
        if first or self._streams_unanswered > 0:
            requests = stream_requests(tel, self.cfg.rate_hz)
            self._streams_unanswered = len(requests)
            self._out.extend(Send(rec) for rec in requests)
        if tel.origin is None:
            self._out.append(Send(command_long(target, MAV_CMD_REQUEST_MESSAGE, GpsGlobalOrigin.MSG_ID)))
        if tel.home is None:
            self._out.append(Send(command_long(target, MAV_CMD_REQUEST_MESSAGE, HomePosition.MSG_ID)))

    def _setting_up(self, now: float, autopilot: Autopilot) -> None:
        cfg, tel = self.cfg, self.obs.tel
        if now - self._last_request >= 1.0:  # first of all: the streams at the command rate
            self._request_streams(first=self._last_request == -float("inf"))
            self._last_request = now
        need_origin = not cfg.mission.local_frame or cfg.obstacles.needs_origin or cfg.upload
        if tel.estimate() is not None:
            if tel.origin is not None:
                return self._load(now, autopilot)
            self._ready_since = now if self._ready_since is None else self._ready_since
            if tel.home is not None and now - self._ready_since > HOME_FOR_ORIGIN_AFTER_S:
                self._out.append(Say("no GPS_GLOBAL_ORIGIN from the vehicle: using HOME_POSITION as the local origin"))
                self.obs.set_origin(GeoOrigin(*tel.home))
                return self._load(now, autopilot)
            if not need_origin:  # a mission in local metres: LOCAL_POSITION_NED is all it takes
                return self._load(now, autopilot)
        assert self._deadline is not None
        if now > self._deadline:
            missing = [n for n, ok in (("LOCAL_POSITION_NED", tel.local), ("ATTITUDE", tel.attitude),
                       ("VFR_HUD", tel.airspeed_mps), ("GPS_GLOBAL_ORIGIN or HOME_POSITION",
                       tel.origin or tel.home)) if ok is None]  # fmt: skip
            self._fail(f"no {', '.join(missing)} from the vehicle within {cfg.wait_s:g} s")

    def _origin_home(self) -> tuple[GeoOrigin | None, GeoOrigin | None]:
        tel = self.obs.tel
        origin_t = tel.origin or tel.home
        origin = GeoOrigin(*origin_t) if origin_t is not None else None
        home = GeoOrigin(*tel.home) if tel.home is not None else origin
        return origin, home

    def _load(self, now: float, autopilot: Autopilot) -> None:
        self.phase = Phase.LOADING
        cfg = self.cfg
        target = target_of(self.obs.tel)
        origin, home = self._origin_home()
        if cfg.upload:
            assert origin is not None
            mission = cfg.mission.place(origin)
            fence = Fence("upload", obstacle_zones(cfg.obstacles.place(origin, home), origin, home))
            ups = [(mission_items(mission, origin, home), MAV_MISSION_TYPE_MISSION),
                   (fence_items(fence), MAV_MISSION_TYPE_FENCE)]  # fmt: skip
            for items, mt in ups:
                records = [item_record(it, target, mt) for it in items]
                self._transfers.append(MissionUpload(target, records, cfg.wait_s, mt))
            self._out.append(Say(f"uploading the mission ({len(mission)} waypoints) and the fence "
                                 f"({zones_said(len(fence.zones))})"))  # fmt: skip
        if cfg.upload or cfg.mission.kind == "vehicle":
            self._mission_dl = MissionDownload(target, cfg.wait_s)
            self._transfers.append(self._mission_dl)
        if cfg.upload or cfg.obstacles.from_vehicle:
            self._fence_dl = MissionDownload(target, cfg.wait_s, MAV_MISSION_TYPE_FENCE)
            self._transfers.append(self._fence_dl)
        if not self._transfers:
            for note in cfg.mission.notes:
                self._out.append(Say(f"mission note: {note}"))
            self._loaded(cfg.mission.place(origin), cfg.obstacles.place(origin, home))
        else:
            self._loading([], now, autopilot)

    def _loading(self, received: Sequence[Received], now: float, autopilot: Autopilot) -> None:
        records = [rec for _, rec in received]
        for tr in self._transfers:  # one at a time, in order
            if tr.done:
                continue
            self._out += [Send(rec) for rec in tr.step(records, now)]
            if tr.failure is not None:
                return self._fail(tr.failure)
            if not tr.done:
                return
            records = []  # what arrived was for the transfer just finished
        origin, home = self._origin_home()
        if self._mission_dl is not None:
            assert self._mission_dl.items is not None
            geo = geo_mission_from_items(self._mission_dl.items, home=home, first_is_home=autopilot == "ardupilot",
                                         source="vehicle mission")  # fmt: skip
            for note in geo.notes:
                self._out.append(Say(f"mission note: {note}"))
            mission = geo.to_mission(origin, self.cfg.mission.acceptance_radius_m)
        else:
            for note in self.cfg.mission.notes:
                self._out.append(Say(f"mission note: {note}"))
            mission = self.cfg.mission.place(origin)
        if self._fence_dl is not None:
            assert self._fence_dl.items is not None and origin is not None
            fence = fence_from_items(self._fence_dl.items, "vehicle fence")
            obstacles = fence.obstacles(origin, home)
            self._out.append(Say(f"vehicle fence: {zones_said(len(fence.zones))}" + (" and a return point (not flown)"
                                 if fence.return_point is not None else "")))  # fmt: skip
        else:
            obstacles = self.cfg.obstacles.place(origin, home)
        self._loaded(mission, obstacles)

    def _loaded(self, mission: Mission, obstacles: tuple[Obstacle, ...]) -> None:
        self.obstacles = obstacles
        self.mission = mission
        # the filter starts afresh with the flight, on the newest fix; the flight note says which, so replay restarts
        # it on the same fix and rebuilds each session a router's log holds, however late it joined
        fix = self.obs.tel.fix(self.obs.origin)
        self.filter_from_ms = time_boot_ms(fix[0]) if fix is not None else 0
        self.obs.restart_filter(self.filter_from_ms / 1000.0)
