"""The plant's pure autopilot: modes, GUIDED/OFFBOARD attitude rules, LOITER/RTL/AUTO, take-off."""

from __future__ import annotations

import math

import pytest

from apf_mav.core.frames import euler_to_quaternion
from apf_mav.formats.airframes import builtin_airframe
from sitl_plant.autopilot import (
    NAV_WAYPOINT,
    Autopilot,
    AutopilotConfig,
    NavTarget,
    arduplane_axes,
)
from sitl_plant.dynamics import Dynamics, PlantState
from sitl_plant.modes import Mode, decode_custom_mode, encode_custom_mode, mode_name, px4_custom_mode

AF = builtin_airframe()
DT = 0.02


def level(alt_m: float = 50.0, speed: float = 15.0, north: float = 0.0, east: float = 0.0) -> PlantState:
    return PlantState(north, east, -alt_m, 0.0, speed, 0.0, 0.0, Dynamics(AF).trim_thrust_n(speed))


def fly(ap: Autopilot, s: PlantState, t0: float, seconds: float) -> tuple[PlantState, float]:
    t = t0
    for _ in range(round(seconds / DT)):
        s = ap.step_plant(s, ap.update(s, t), DT)
        t += DT
    return s, t


def q(roll_deg: float, pitch_deg: float, yaw_deg: float = 0.0) -> tuple[float, float, float, float]:
    return euler_to_quaternion(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))


@pytest.mark.parametrize(
    ("mask", "axes"),
    [
        (0, (True, True, True, True)),
        (7, (True, True, True, True)),  # MAVSDK's mask: all angles
        (132, (True, True, False, True)),  # roll and pitch, yaw left to ArduPlane
        (4, (True, True, True, True)),  # bit 128 clear: all three angles, yaw to the rudder
        (128 + 4 + 1, (False, True, False, True)),  # attitude bit set: only the clear rate bit (pitch)
        (128 + 7, (False, False, False, True)),
        (64 + 7, (True, True, True, False)),
    ],
)
def test_arduplane_type_mask(mask: int, axes: tuple[bool, bool, bool, bool]) -> None:
    assert arduplane_axes(mask) == axes


def test_mode_numbers_on_the_wire() -> None:
    assert encode_custom_mode("ardupilot", Mode.GUIDED) == 15 and encode_custom_mode("ardupilot", Mode.RTL) == 11
    assert decode_custom_mode("ardupilot", 12) == Mode.LOITER and decode_custom_mode("ardupilot", 99) is None
    assert encode_custom_mode("px4", Mode.GUIDED) == 6 << 16
    assert encode_custom_mode("px4", Mode.LOITER) == px4_custom_mode(4, 3) == (4 << 16) | (3 << 24)
    assert decode_custom_mode("px4", px4_custom_mode(4, 5)) == Mode.RTL
    assert mode_name("px4", Mode.GUIDED) == "OFFBOARD" and mode_name("ardupilot", Mode.GUIDED) == "GUIDED"


def test_guided_forces_axes_then_times_out_to_loiter() -> None:
    s = level()
    ap = Autopilot(AF, AutopilotConfig(), s, airborne=True)
    assert ap.attitude_target(0.0, 132, q(25, 3), 0.5).status == "ignored"  # LOITER: dropped
    assert ap.set_mode(Mode.GUIDED, s, 0.0) is None
    res = ap.attitude_target(0.0, 132, q(25, 3), 0.5)
    assert res.status == "applied"
    d = ap.update(s, 1.0)
    assert d.bank_rad == pytest.approx(math.radians(25)) and d.gamma_rad == pytest.approx(math.radians(3))
    assert d.thrust_n == pytest.approx(100.0)
    ap.attitude_target(2.0, 132 + 64, q(10, 3), 0.9)  # throttle ignored: thrust keeps its own timer
    assert ap.update(s, 3.5).bank_rad == pytest.approx(math.radians(10))
    assert ap.update(s, 3.5).thrust_n != pytest.approx(100.0)  # thrust timed out (t = 0 + 3 s)
    after = ap.update(s, 5.01)
    assert after.bank_rad != pytest.approx(math.radians(10))
    assert any("timeout" in e for e in ap.events)


def test_mode_change_clears_forced_values() -> None:
    s = level()
    ap = Autopilot(AF, AutopilotConfig(), s, airborne=True)
    ap.set_mode(Mode.GUIDED, s, 0.0)
    ap.attitude_target(0.0, 0, q(-20, 0), 0.5)
    ap.set_mode(Mode.LOITER, s, 0.1)
    ap.set_mode(Mode.GUIDED, s, 0.2)
    assert ap.update(s, 0.3).bank_rad != pytest.approx(math.radians(-20))


def test_invalid_setpoints_are_refused() -> None:
    s = level()
    ap = Autopilot(AF, AutopilotConfig(), s, airborne=True)
    ap.set_mode(Mode.GUIDED, s, 0.0)
    assert ap.attitude_target(0.0, 0, (math.nan, 0.0, 0.0, 0.0), 0.5).status == "invalid"
    assert ap.attitude_target(0.0, 0, (1.0, 0.0, 0.0, 0.0), math.inf).status == "invalid"
    assert ap.attitude_target(0.0, 0, (0.9, 0.1, 0.0, 0.0), 0.5).status == "invalid"
    assert ap.update(s, 0.1).bank_rad == pytest.approx(ap._loiter(s, 0, 0, 50, 15).bank_rad)


def test_loiter_and_rtl_capture_their_circles() -> None:
    s = level(north=250.0, east=-150.0)
    ap = Autopilot(AF, AutopilotConfig(), s, airborne=True)
    ap.set_mode(Mode.RTL, s, 0.0)
    s, _ = fly(ap, s, 0.0, 90.0)
    assert math.hypot(s.north_m, s.east_m) == pytest.approx(60.0, abs=1.5)
    assert s.alt_m == pytest.approx(100.0, abs=1.0) and s.airspeed_mps == pytest.approx(15.0, abs=0.2)


def test_ground_start_sits_still_then_takes_off() -> None:
    s = PlantState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ap = Autopilot(AF, AutopilotConfig(), s, airborne=False)
    s1, t = fly(ap, s, 0.0, 2.0)
    assert s1 == s and not ap.armed and ap.mode == Mode.MANUAL
    ap.arm()
    s1, t = fly(ap, s, t, 2.0)  # armed in MANUAL: still sits
    assert s1 == s
    ap.set_mode(Mode.TAKEOFF, s, t)
    s1, t = fly(ap, s1, t, 30.0)
    assert ap.airborne and s1.alt_m == pytest.approx(30.0, abs=2.0)
    assert ap.disarm() is not None and ap.armed  # no disarming in flight unless forced


def test_auto_flies_the_mission() -> None:
    s = level()
    ap = Autopilot(AF, AutopilotConfig(), s, airborne=True)
    assert ap.set_mode(Mode.AUTO, s, 0.0) is not None  # no mission yet
    ap.set_mission([NavTarget(0, NAV_WAYPOINT, 0, 0, 0), NavTarget(1, NAV_WAYPOINT, 300, 0, 60),
                    NavTarget(2, NAV_WAYPOINT, 300, 300, 70)])  # fmt: skip
    assert ap.set_mode(Mode.AUTO, s, 0.0) is None
    s, _ = fly(ap, s, 0.0, 80.0)
    assert ap.reached == [1, 2] and ap.current_seq == 3
    assert math.hypot(s.north_m - 300, s.east_m - 300) < 70.0


def test_px4_offboard_needs_a_stream_and_fails_safe() -> None:
    s = level()
    ap = Autopilot(AF, AutopilotConfig(flavour="px4"), s, airborne=True)
    assert ap.set_mode(Mode.GUIDED, s, 0.0) is not None  # nothing streaming
    for k in range(6):  # 10 Hz for 0.5 s
        assert ap.attitude_target(k * 0.1, 7, q(20, 2), 0.4).status == "ignored"
    assert ap.set_mode(Mode.GUIDED, s, 0.5) is None
    ap.attitude_target(0.55, 7, q(20, 2), 0.4)
    assert ap.update(s, 0.6).bank_rad == pytest.approx(math.radians(20))
    ap.update(s, 1.5)
    assert ap.mode == Mode.GUIDED
    ap.update(s, 1.6)  # > COM_OF_LOSS_T after 0.55 s
    assert ap.mode == Mode.LOITER and ap.mode_changes == [Mode.LOITER]
    assert any("Failsafe" in e for e in ap.events)


def test_px4_throttle_ignored_setpoints_are_no_proof_of_life() -> None:
    s = level()
    ap = Autopilot(AF, AutopilotConfig(flavour="px4"), s, airborne=True)
    for k in range(10):
        ap.attitude_target(k * 0.1, 7 + 64, q(20, 2), 0.4)
    assert not ap.offboard_ready(0.95)
