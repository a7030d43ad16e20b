"""ArduPlane's take-off asked for from the companion, without sockets: records in, actions out.

A scripted ArduPlane: heartbeats at 1 Hz (armed flag, custom mode), GPS_RAW_INT and
EKF_STATUS_REPORT (a 3D fix after 2 s, the EKF's position solution after 4 s), PARAM_VALUE echoes
of PARAM_SET, arming on MAV_CMD_COMPONENT_ARM_DISARM (refused before the EKF is ready, or always),
mode changes on SET_MODE: as the real firmware answers them.
"""

from __future__ import annotations

import pytest

from apf_mav.drivers.session_types import Say, Send
from apf_mav.drivers.takeoff import ArduPlaneTakeoff
from apf_mav.mavlink import messages as mm
from apf_mav.mavlink.modes import mode_number


class ArduPlane:
    def __init__(self, refuse_arming: bool = False) -> None:
        self.t = 0.0
        self.k = 0
        self.armed = False
        self.mode = mode_number("ardupilot", "MANUAL")
        self.params: dict[str, float] = {"ARMING_CHECK": 1.0, "TKOFF_ALT": 50.0}
        self.refuse_arming = refuse_arming
        self.pending: list[object] = []
        self.log: list[object] = []

    def obey(self, actions: list[object]) -> None:
        for act in actions:
            if not isinstance(act, Send):
                continue
            rec = act.record
            self.log.append(rec)
            if isinstance(rec, mm.ParamSet):
                self.params[rec.param_id] = rec.param_value
                self.pending.append(mm.ParamValue(rec.param_id, rec.param_value, 1, 1))
            elif isinstance(rec, mm.CommandLong) and rec.command == mm.MAV_CMD_COMPONENT_ARM_DISARM:
                ok = not self.refuse_arming and self.t >= 4.0
                self.armed = self.armed or ok
                self.pending.append(mm.CommandAck(rec.command, 0 if ok else 4, 1, 1))
            elif isinstance(rec, mm.CommandLong) and rec.command == mm.MAV_CMD_DO_SET_MODE:
                self.mode = int(rec.params[1])

    def tick(self, dt: float) -> list[object]:
        self.t += dt
        self.k += 1
        out, self.pending = self.pending, []
        if self.k % round(1.0 / dt) == 1:
            base = 1 | (mm.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            out.append(mm.Heartbeat(mm.MAV_TYPE_FIXED_WING, mm.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, 3, 1, 1))
        if self.k % round(0.5 / dt) == 0:
            out.append(mm.GpsRawInt(3 if self.t >= 2.0 else 1, 10, 1, 1))
            out.append(mm.EkfStatusReport(mm.EKF_NAVIGATING if self.t >= 4.0 else 1, 1, 1))
        return out


def run(t: ArduPlaneTakeoff, ap: ArduPlane, seconds: float, dt: float = 0.05) -> list[object]:
    actions: list[object] = []
    for _ in range(round(seconds / dt)):
        out = t.step([(1000.0 + ap.t, r) for r in ap.tick(dt)], 1000.0 + ap.t)
        ap.obey(out)
        actions += out
        if t.done or t.failure:
            break
    return actions


def test_waits_for_gps_and_ekf_then_sets_parameters_arms_and_selects_takeoff() -> None:
    t, ap = ArduPlaneTakeoff(120.0), ArduPlane()
    out = run(t, ap, 20.0)
    assert t.done and t.failure is None
    assert ap.armed and ap.mode == mode_number("ardupilot", "TAKEOFF")
    assert ap.params == {"ARMING_CHECK": 0.0, "TKOFF_ALT": 120.0}
    kinds = [type(r).__name__ for r in ap.log]
    # the streams first; parameters only once GPS and EKF are ready; arming after them; the mode last
    assert kinds.index("ParamSet") > kinds.index("CommandLong")
    arm = [i for i, r in enumerate(ap.log) if isinstance(r, mm.CommandLong)
           and r.command == mm.MAV_CMD_COMPONENT_ARM_DISARM]  # fmt: skip
    assert arm and arm[0] > max(i for i, k in enumerate(kinds) if k == "ParamSet")
    modes = [i for i, r in enumerate(ap.log) if isinstance(r, mm.CommandLong) and r.command == mm.MAV_CMD_DO_SET_MODE]
    assert modes and modes[0] > arm[0]
    assert ap.t >= 4.0  # not before the EKF
    texts = [a.text for a in out if isinstance(a, Say)]
    assert texts[-1] == "take-off: TAKEOFF selected; ArduPlane climbs to 120 m"


def test_requests_repeat_once_a_second_until_answered() -> None:
    t, ap = ArduPlaneTakeoff(80.0), ArduPlane()
    run(t, ap, 3.9)  # the EKF is not ready before 4 s
    intervals = [r for r in ap.log if isinstance(r, mm.CommandLong) and r.command == mm.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert 6 <= len(intervals) <= 8  # two messages, once a second, about 3.9 s
    assert not any(isinstance(r, mm.ParamSet) for r in ap.log) and not t.done


def test_arming_refused_is_a_failure_that_names_the_stage_and_the_refusal() -> None:
    t, ap = ArduPlaneTakeoff(80.0, wait_s=5.0), ArduPlane(refuse_arming=True)
    out = run(t, ap, 30.0)
    assert not t.done and t.failure is not None
    assert t.failure.startswith("take-off: arming not done within 5 s")
    assert "command 400 result 4" in t.failure
    assert any(isinstance(a, Say) and a.text.startswith("error: take-off: arming") for a in out)
    assert t.step([], 2000.0) == []  # ended: nothing more


def test_a_bad_altitude_is_refused() -> None:
    with pytest.raises(ValueError, match="take-off altitude must be positive"):
        ArduPlaneTakeoff(0.0)
