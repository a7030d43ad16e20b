import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from apf_mav.core.frames import (
    alt_from_down,
    course_speed,
    down_from_alt,
    euler_to_quaternion,
    flight_path_angle,
    quaternion_to_euler,
    thrust_fraction,
    thrust_newtons,
    velocity_ned,
    wrap_2pi,
    wrap_pi,
)
from apf_mav.mavlink.modes import mode_name, mode_number


def test_wrap():
    assert wrap_pi(math.radians(190)) == pytest.approx(math.radians(-170))
    assert wrap_pi(-math.radians(190)) == pytest.approx(math.radians(170))
    assert wrap_pi(0.0) == 0.0
    assert wrap_2pi(-math.pi / 2) == pytest.approx(1.5 * math.pi)


def test_alt_and_down():
    assert down_from_alt(20.0) == -20.0
    assert alt_from_down(-20.0) == 20.0


def test_velocity_ned_heading_east_climbing():
    vn, ve, vd = velocity_ned(10.0, math.pi / 2, math.radians(30))
    assert (vn, ve, vd) == pytest.approx((0.0, 10 * math.cos(math.radians(30)), -5.0), abs=1e-12)


@given(st.floats(1.0, 100.0), st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5))
def test_flight_path_angle_inverts_velocity_ned(speed, heading, gamma):
    assert flight_path_angle(*velocity_ned(speed, heading, gamma)) == pytest.approx(gamma, abs=1e-12)


def test_flight_path_angle_signs():
    assert flight_path_angle(10.0, 0.0, -10.0) == pytest.approx(math.pi / 4)  # climbing: NED down negative
    assert flight_path_angle(0.0, 0.0, 0.0) == 0.0


def test_quaternion_known_values():
    # yaw 90 deg alone: rotation of 90 deg about down (z): w = cos 45, z = sin 45
    assert euler_to_quaternion(0.0, 0.0, math.pi / 2) == pytest.approx((math.sqrt(0.5), 0, 0, math.sqrt(0.5)))
    # roll 25 deg alone: about x
    r = math.radians(25)
    assert euler_to_quaternion(r, 0.0, 0.0) == pytest.approx((math.cos(r / 2), math.sin(r / 2), 0, 0))
    # pitch 3 deg alone: about y
    p = math.radians(3)
    assert euler_to_quaternion(0.0, p, 0.0) == pytest.approx((math.cos(p / 2), 0, math.sin(p / 2), 0))


@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_quaternion_round_trip_and_unit(roll, pitch, yaw):
    q = euler_to_quaternion(roll, pitch, yaw)
    assert math.fsum(x * x for x in q) == pytest.approx(1.0)
    assert quaternion_to_euler(q) == pytest.approx((roll, pitch, yaw), abs=1e-9)


def test_thrust_fraction_and_back():
    assert thrust_fraction(100.0, 200.0) == 0.5
    assert thrust_fraction(-3.0, 200.0) == 0.0
    assert thrust_fraction(500.0, 200.0) == 1.0
    assert thrust_fraction(math.nan, 200.0) == 0.0
    assert thrust_newtons(0.5, 200.0) == 100.0
    assert thrust_newtons(1.5, 200.0) == 200.0


def test_mode_tables():
    assert mode_number("ardupilot", "GUIDED") == 15
    assert mode_number("ardupilot", "LOITER") == 12
    assert mode_number("ardupilot", "RTL") == 11
    assert mode_number("px4", "OFFBOARD") == 6 << 16
    assert mode_number("px4", "LOITER") == (4 << 16) | (3 << 24)
    assert mode_name("px4", mode_number("px4", "RTL")) == "RTL"
    assert mode_name("ardupilot", 15) == "GUIDED"
    assert mode_name("ardupilot", 99) == "UNKNOWN(99)"


@pytest.mark.parametrize("heading_deg", [0.0, 45.0, 90.0, 179.0, -179.0, -90.0, -30.0])
def test_course_speed_inverts_velocity_ned(heading_deg: float) -> None:
    vn, ve, _ = velocity_ned(17.0, math.radians(heading_deg), 0.0)
    course, speed = course_speed(vn, ve)
    assert math.degrees(course) == pytest.approx(heading_deg) and speed == pytest.approx(17.0)
    assert course_speed(0.0, 0.0) == (0.0, 0.0)
