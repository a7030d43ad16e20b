"""The flight session without sockets, subprocesses or a clock: records in, actions out, in milliseconds.

A scripted vehicle on the far side speaks the edge's typed records (what the bridge decodes from
real MAVLink): heartbeats at 1 Hz with its mode, ATTITUDE, LOCAL_POSITION_NED and VFR_HUD at 25 Hz,
flying straight north at 15 m/s; it obeys SET_MODE as ArduPlane (or PX4, which refuses OFFBOARD
without a setpoint stream) does, and the test can silence its heartbeat or its position.
"""

from __future__ import annotations

import math
import time

import pytest

from apf_mav.core.mission import Mission
from apf_mav.drivers.session import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_LINK,
    EXIT_OK,
    EXIT_TAKEOVER,
    FlightSession,
    Phase,
    Say,
    Send,
    SessionConfig,
    Status,
)
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.formats.resolve import MissionSpec
from apf_mav.mavlink import messages as mm
from apf_mav.mavlink.modes import mode_name, mode_number

AF = builtin_airframe()
FAR = Mission(((5000.0, 0.0, -60.0), (5000.0, 5000.0, -60.0)))  # never reached here
NEAR = Mission(((60.0, 0.0, -60.0),))  # reached in about 4 s flying north


class Vehicle:
    """The vehicle, as records (see the module docstring)."""

    def __init__(self, sysid: int = 1, autopilot: str = "ardupilot", mode: str = "GUIDED") -> None:
        self.sysid = sysid
        self.autopilot = autopilot
        self.ap_id = mm.MAV_AUTOPILOT_PX4 if autopilot == "px4" else mm.MAV_AUTOPILOT_ARDUPILOTMEGA
        self.mode = mode
        self.t = 0.0
        self.k = 0
        self.north = 0.0
        self.down = -60.0
        self.climb_mps = 0.0
        self.heartbeats = True
        self.positions = True
        self.received: list[tuple[float, object]] = []  # (vehicle time, record) of everything sent to us
        self._setpoints: list[float] = []

    def obey(self, actions: list[object]) -> None:
        for act in actions:
            if not isinstance(act, Send):
                continue
            rec = act.record
            self.received.append((self.t, rec))
            if isinstance(rec, mm.SetAttitudeTarget):
                self._setpoints.append(self.t)
            custom = requested_mode(rec, self.autopilot)
            if custom is not None and rec.target_system == self.sysid:  # type: ignore[attr-defined]
                name = mode_name(self.autopilot, custom)  # type: ignore[arg-type]
                stream = [t for t in self._setpoints if t > self.t - 0.6]
                if name == "OFFBOARD" and (len(stream) < 3 or self.t - stream[0] < 0.5):
                    continue  # PX4: no OFFBOARD without a setpoint stream
                self.mode = name

    def tick(self, dt: float) -> list[object]:
        """Advance ``dt`` of vehicle time: what the vehicle sends in it."""
        self.k += 1
        self.t += dt
        self.north += 15.0 * dt
        self.down -= self.climb_mps * dt
        out: list[object] = []
        s, c = self.sysid, 1
        if self.heartbeats and self.k % round(1.0 / dt) == 1:
            custom = mode_number(self.autopilot, self.mode)  # type: ignore[arg-type]
            out.append(mm.Heartbeat(mm.MAV_TYPE_FIXED_WING, self.ap_id, 129, custom, 4, s, c))
        if self.positions and self.k % round(0.04 / dt) == 0:
            out.append(mm.Attitude(self.t, 0.0, 0.0, 0.0, s, c))
            out.append(mm.LocalPositionNed(self.t, self.north, 0.0, self.down, 15.0, 0.0, -self.climb_mps, s, c))
            out.append(mm.VfrHud(15.0, 15.0, 50, s, c))
        return out

    def setpoints_after(self, t_s: float) -> int:
        return sum(1 for t, r in self.received if t > t_s and isinstance(r, mm.SetAttitudeTarget))

    def mode_requests(self, name: str) -> int:
        number = mode_number(self.autopilot, name)  # type: ignore[arg-type]
        return sum(1 for _, r in self.received if requested_mode(r, self.autopilot) == number)


def requested_mode(rec: object, autopilot: str) -> int | None:
    """The custom_mode a MAV_CMD_DO_SET_MODE asks for (ArduPilot: param 2; PX4: main and sub mode, params 2-3)."""
    if not (isinstance(rec, mm.CommandLong) and rec.command == mm.MAV_CMD_DO_SET_MODE):
        return None
    p = rec.params
    return (int(p[1]) << 16 | int(p[2]) << 24) if autopilot == "px4" else int(p[1])


def config(mission: Mission = FAR, **kw: object) -> SessionConfig:
    return SessionConfig(airframe=AF, mission=MissionSpec.of(mission), wait_s=5.0, **kw)  # type: ignore[arg-type]


def fly(session: FlightSession, vehicles: list[Vehicle], seconds: float, dt: float = 0.02,
        until=None) -> list[object]:  # type: ignore[no-untyped-def]  # fmt: skip
    """One loop for one or more sessions: every vehicle's records go to the session, which answers.

    Local time runs with vehicle time (real time, rate 1) from 1000 s.
    """
    actions: list[object] = []
    now = 1000.0 + vehicles[0].t
    for _ in range(round(seconds / dt)):
        now += dt
        received = [(now, rec) for v in vehicles for rec in v.tick(dt)]
        out = session.step(received, now)
        for v in vehicles:
            v.obey(out)
        actions += out
        if session.done or (until is not None and until()):
            break
    return actions


def said(actions: list[object]) -> str:
    return "\n".join(a.text for a in actions if isinstance(a, Say))


@pytest.fixture(autouse=True)
def _milliseconds():  # type: ignore[no-untyped-def]
    """Every test here runs in well under a second of wall time: the session has no clock of its own."""
    t0 = time.perf_counter()
    yield
    assert time.perf_counter() - t0 < 1.0


def test_set_up_then_commands_on_every_new_position() -> None:
    s, v = FlightSession(config()), Vehicle()
    out = fly(s, [v], 2.0)
    text = said(out)
    assert "vehicle 1 (ardupilot), mode GUIDED" in text and "GUIDED: flying the mission" in text
    requested = {r.params[0] for _, r in v.received if isinstance(r, mm.CommandLong)
                 and r.command == mm.MAV_CMD_SET_MESSAGE_INTERVAL}  # fmt: skip
    assert requested == {30, 32, 33, 74}  # ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD
    sat = [r for _, r in v.received if isinstance(r, mm.SetAttitudeTarget)]
    assert 45 <= len(sat) <= 50  # one per new position, 25 per second
    assert all(r.type_mask == 132 and r.target_system == 1 and 0.0 <= r.thrust <= 1.0 for r in sat)
    stamps = [r.time_boot_ms for r in sat]
    assert stamps == sorted(set(stamps))  # each made on its own fix, stamped with its time
    hb = [r for _, r in v.received if isinstance(r, mm.Heartbeat)]
    assert len(hb) == 2 and hb[0].type == mm.MAV_TYPE_ONBOARD_CONTROLLER
    assert any(isinstance(a, Status) for a in out)


def test_engage_selects_guided_and_repeats_until_the_vehicle_shows_it() -> None:
    s, v = FlightSession(config(engage=True)), Vehicle(mode="LOITER")
    stubborn = [True]
    real_obey = v.obey

    def obey(actions: list[object]) -> None:  # ignores the first two requests, as a busy link might
        if stubborn[0] and any(isinstance(a, Send) and requested_mode(a.record, "ardupilot") for a in actions):
            if v.mode_requests("GUIDED") >= 1:
                stubborn[0] = False
            v.received += [(v.t, a.record) for a in actions if isinstance(a, Send)]
            return
        real_obey(actions)

    v.obey = obey  # type: ignore[method-assign]
    out = fly(s, [v], 4.0)
    assert "--engage: switching to GUIDED" in said(out)
    assert v.mode == "GUIDED" and v.mode_requests("GUIDED") == 3  # once a second until it took
    first = next(t for t, r in v.received if isinstance(r, mm.SetAttitudeTarget))
    assert first >= 2.0  # not one command before GUIDED


def test_px4_engage_streams_setpoints_before_offboard() -> None:
    s, v = FlightSession(config(engage=True, autopilot="px4")), Vehicle(autopilot="px4", mode="LOITER")
    fly(s, [v], 3.0)
    assert v.mode == "OFFBOARD"
    t_mode = next(t for t, r in v.received if requested_mode(r, "px4") is not None)
    before = [r for t, r in v.received if isinstance(r, mm.SetAttitudeTarget) and t <= t_mode]
    assert len(before) >= 20  # a second of wings-level setpoints at 25 Hz first
    assert all(r.type_mask == 7 for r in before)
    assert s._commanding


def test_pilot_takeover_stops_commands_at_once() -> None:
    s, v = FlightSession(config()), Vehicle()
    fly(s, [v], 2.0)
    v.mode = "LOITER"  # the pilot selects LOITER; its next heartbeat says so
    t_switch = v.t
    out = fly(s, [v], 3.0)
    assert s.result is not None and s.result.exit_code == EXIT_TAKEOVER
    assert "the pilot has control; commands stopped" in said(out)
    assert v.setpoints_after(t_switch + 1.0) == 0  # not one command once the heartbeat said LOITER
    assert v.mode_requests("LOITER") == 0  # the pilot's mode is left alone


def test_resume_waits_for_guided_and_flies_on() -> None:
    s, v = FlightSession(config(resume=True, max_flight_s=8.0)), Vehicle()
    fly(s, [v], 2.0)
    v.mode = "LOITER"
    out = fly(s, [v], 3.0)
    assert s.result is None and "--resume: waiting for GUIDED again" in said(out)
    t_loiter = v.t - 1.5
    assert v.setpoints_after(t_loiter) == 0
    v.mode = "GUIDED"
    t_back = v.t
    out = fly(s, [v], 6.0)
    assert v.setpoints_after(t_back) > 50
    assert s.result is not None and s.result.exit_code == EXIT_FAILED
    assert s.result.reason == "flight time limit 8 s reached" and v.mode == "LOITER"  # the on-exit mode


def test_heartbeat_loss_is_a_failsafe() -> None:
    s, v = FlightSession(config(heartbeat_timeout_s=3.0)), Vehicle()
    fly(s, [v], 2.0)
    v.heartbeats = False
    t_lost = v.t
    out = fly(s, [v], 6.0)
    assert s.result is not None and s.result.exit_code == EXIT_FAILED
    assert "failsafe: vehicle heartbeat lost for 3.0 s: commands stopped, selecting LOITER" in said(out)
    assert v.mode_requests("LOITER") >= 1 and v.mode == "LOITER"
    assert v.setpoints_after(t_lost + 3.1) == 0


def test_position_loss_is_bridged_by_prediction_then_a_failsafe() -> None:
    s, v = FlightSession(config(telemetry_timeout_s=1.0)), Vehicle()
    fly(s, [v], 2.0)
    v.positions = False
    t_lost = v.t
    out = fly(s, [v], 3.0)
    predicted = v.setpoints_after(t_lost)
    assert 7 <= predicted <= 11  # the filter's prediction keeps a stream up (every 2.5 periods) for the timeout
    assert "failsafe: no position for 1.0 s" in said(out)
    assert s.result is not None and s.result.exit_code == EXIT_FAILED


def test_resume_after_a_link_failsafe_when_the_telemetry_is_back() -> None:
    s, v = FlightSession(config(resume=True, engage=True, telemetry_timeout_s=1.0)), Vehicle()
    fly(s, [v], 2.0)
    v.positions = False
    fly(s, [v], 2.0)
    assert s.result is None and v.mode == "LOITER"  # the on-exit mode, repeated until the vehicle showed it
    v.positions = True
    t_back = v.t
    out = fly(s, [v], 3.0)
    assert "link back after the failsafe (no position for 1.0 s): --resume" in said(out)
    assert v.mode == "GUIDED" and v.setpoints_after(t_back + 1.0) > 20  # re-engaged (--engage) and flying


def test_mission_complete_selects_the_on_exit_mode() -> None:
    s, v = FlightSession(config(NEAR, on_exit="rtl")), Vehicle()
    out = fly(s, [v], 8.0)
    assert s.result is not None and s.result.exit_code == EXIT_OK and s.result.reason == "mission complete"
    assert s.result.waypoints_reached == 1 and v.mode == "RTL"
    assert "switching to RTL" in said(out)


def test_interrupt_in_flight_selects_the_on_exit_mode() -> None:
    s, v = FlightSession(config()), Vehicle()
    fly(s, [v], 1.0)
    out = s.interrupt(1000.0 + v.t)
    v.obey(out)
    fly(s, [v], 1.0)
    assert s.result is not None and s.result.exit_code == EXIT_INTERRUPTED and v.mode == "LOITER"


def test_no_vehicle_is_a_link_failure_naming_the_link() -> None:
    s = FlightSession(config(link_name="udpin:0.0.0.0:14550"))
    v = Vehicle()
    v.heartbeats = v.positions = False
    out = fly(s, [v], 6.0)
    assert s.result is not None and s.result.exit_code == EXIT_LINK
    assert "error: no vehicle heartbeat on udpin:0.0.0.0:14550 within 5 s" in said(out)


def test_missing_telemetry_is_named() -> None:
    s, v = FlightSession(config()), Vehicle()
    v.positions = False
    out = fly(s, [v], 7.0)
    assert s.result is not None and s.result.exit_code == EXIT_LINK
    assert "no LOCAL_POSITION_NED, ATTITUDE, VFR_HUD, GPS_GLOBAL_ORIGIN or HOME_POSITION" in said(out)


def test_lockstep_answers_each_marker_once_and_repeats_a_lost_answer() -> None:
    s, v = FlightSession(config(lockstep=True)), Vehicle()
    fly(s, [v], 1.0)
    ts1 = round(v.t * 1000) * 1_000_000  # the plant's marker for the step of the newest telemetry
    now = 1000.0 + v.t
    out = s.step([(now, mm.Timesync(0, ts1, 1, 1))], now)
    answers = [a.record for a in out if isinstance(a, Send) and not isinstance(a.record, mm.Heartbeat)]
    assert len(answers) == 1 and isinstance(answers[0], mm.SetAttitudeTarget)
    assert answers[0].time_boot_ms == ts1 // 1_000_000  # the command echoes the step's time
    again = s.step([(now, mm.Timesync(0, ts1, 1, 1))], now)  # the plant did not see it: the same again
    assert [a.record for a in again if isinstance(a, Send)] == answers
    other = s.step([(now, mm.Timesync(0, ts1, 7, 1))], now)  # another system's marker is not ours
    assert not [a for a in other if isinstance(a, Send)]


def test_lockstep_set_up_lets_time_go_when_no_heartbeat_comes() -> None:
    s = FlightSession(config(lockstep=True))
    assert [a for a in s.step([(0.1, mm.Timesync(0, 0, 1, 1))], 0.1) if isinstance(a, Send)
            and isinstance(a.record, mm.Timesync)] == []  # frozen at first  # fmt: skip
    out = s.step([(0.5, mm.Timesync(0, 20_000_000, 1, 1))], 0.5)
    assert mm.Timesync(1, 20_000_000) in [a.record for a in out if isinstance(a, Send)]  # answered idle


def test_mission_vehicle_downloads_the_mission_protocol() -> None:
    s, v = FlightSession(SessionConfig(airframe=AF, mission=MissionSpec("vehicle", "vehicle"), wait_s=5.0)), Vehicle()
    home = (-353632610, 1491652300)
    items = [mm.MissionItemInt(191, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, *home, 584.0, 0, 1, 1),
             mm.MissionItemInt(191, 1, 1, 3, 16, 0, 1, 0, 0, 0, 0, home[0] + 9000, home[1], 60.0, 0, 1, 1)]  # fmt: skip
    origin = mm.GpsGlobalOrigin(-35.363261, 149.16523, 584.0, 1, 1)
    tick = v.tick

    def answering(dt: float) -> list[object]:  # the vehicle's side of the mission protocol (item 1 answered late)
        out = tick(dt) + [origin]
        for t, r in v.received[len(v.received) - 20:]:
            if t < v.t - dt - 1e-9:
                continue
            if isinstance(r, mm.MissionRequestList):
                out.append(mm.MissionCount(191, 1, len(items), 0, 1, 1))
            elif isinstance(r, mm.MissionRequestInt) and (r.seq == 0 or v.t > 2.0):
                out.append(items[r.seq])
        return out

    v.tick = answering  # type: ignore[method-assign]
    out = fly(s, [v], 4.0, until=lambda: s.guidance is not None)
    assert s.guidance is not None, said(out)
    (wp,) = s.guidance.mission.waypoints_ned
    assert wp[0] == pytest.approx(99.86, abs=0.01) and wp[2] == pytest.approx(-60.0)  # 0.0009 deg of latitude
    assert any(isinstance(r, mm.MissionAck) for _, r in v.received)
    assert sum(isinstance(r, mm.MissionRequestInt) and r.seq == 1 for _, r in v.received) >= 2  # re-asked


def test_two_sessions_from_one_loop_each_fly_their_own_vehicle() -> None:
    a = FlightSession(config(target_system=1, engage=True))
    b = FlightSession(config(target_system=2, engage=True))
    va, vb = Vehicle(sysid=1, mode="LOITER"), Vehicle(sysid=2, mode="LOITER")
    now = 1000.0
    for _ in range(150):
        now += 0.02
        received = [(now, r) for v in (va, vb) for r in v.tick(0.02)]
        for s in (a, b):
            out = s.step(received, now)
            va.obey(out)
            vb.obey(out)
        if _ == 80:
            vb.mode = "MANUAL"  # vehicle 2's pilot takes over; vehicle 1 flies on
    assert va.mode == "GUIDED" and a.result is None and a.commands_sent > 40
    assert b.result is not None and b.result.exit_code == EXIT_TAKEOVER
    assert {r.target_system for _, r in va.received if isinstance(r, mm.SetAttitudeTarget)} == {1, 2}  # one link
    mine = [r for _, r in va.received if isinstance(r, mm.SetAttitudeTarget) and r.target_system == 1]
    assert len(mine) == a.commands_sent and a.system_id == 1 and b.system_id == 2
    assert a.phase is Phase.FLYING and math.isfinite(a.history[-1][0])


def test_a_final_rtl_item_ends_the_mission_in_rtl() -> None:
    mission = Mission(NEAR.waypoints_ned, end_mode="RTL")
    s, v = FlightSession(config(mission, on_exit="loiter")), Vehicle()
    out = fly(s, [v], 8.0)
    assert s.result is not None and s.result.exit_code == EXIT_OK and v.mode == "RTL"
    assert "switching to RTL (the mission's last item)" in said(out)


def test_nav_takeoff_engages_only_above_the_take_off_altitude() -> None:
    mission = Mission(FAR.waypoints_ned, takeoff_down_m=-90.0)
    s, v = FlightSession(config(mission, engage=True)), Vehicle(mode="TAKEOFF")
    out = fly(s, [v], 3.0)  # at 60 m: the autopilot's take-off, no request and no setpoint of ours
    assert v.mode == "TAKEOFF" and v.mode_requests("GUIDED") == 0 and v.setpoints_after(0.0) == 0
    assert "NAV_TAKEOFF: the take-off is the autopilot's; engaging above 90 m" in said(out)
    v.climb_mps = 20.0  # climbs through 90 m in 1.5 s
    t_climb = v.t
    out = fly(s, [v], 3.0)
    assert "above the take-off altitude (90 m)" in said(out) and v.mode == "GUIDED"
    assert v.setpoints_after(t_climb + 1.5) > 0
