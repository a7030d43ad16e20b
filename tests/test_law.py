"""Command-law invariants: for ANY finite state the commands are finite and within limits."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.core.field import Obstacle
from apf_mav.core.frames import wrap_pi
from apf_mav.core.gains import Gains
from apf_mav.core.guidance import Guidance
from apf_mav.core.law import command_law, turn_radius_m
from apf_mav.core.mission import Mission
from apf_mav.core.types import VehicleEstimate
from apf_mav.formats.airframes import builtin_airframe

AF = builtin_airframe()
finite = st.floats(allow_nan=False, allow_infinity=False)
moderate = st.floats(-1e4, 1e4)


def within_limits(cmd) -> bool:
    return (
        all(math.isfinite(x) for x in cmd)
        and AF.thrust_min_n <= cmd.thrust_n <= AF.thrust_max_n
        and AF.bank_min_rad <= cmd.bank_rad <= AF.bank_max_rad
        and AF.gamma_min_rad <= cmd.gamma_rad <= AF.gamma_max_rad
        and AF.speed_min_mps <= cmd.speed_mps <= AF.speed_max_mps
        and 0.0 <= cmd.load_factor <= AF.load_factor_max
    )


@settings(max_examples=400, deadline=None)
@given(st.tuples(*[finite] * 7), st.tuples(finite, finite, finite), st.booleans())
def test_law_finite_and_within_limits_for_any_finite_input(state, u, with_goal):
    est = VehicleEstimate(0.0, *state)
    goal = (state[0] + 1.0, state[1], state[2]) if with_goal else None
    assert within_limits(command_law(AF, Gains(), est, u, goal))


@settings(max_examples=300, deadline=None)
@given(
    st.tuples(*[finite] * 7),
    st.lists(st.tuples(moderate, moderate, moderate), min_size=1, max_size=4),
    st.sampled_from(["swirl", "paper"]),
    st.floats(0.0, 5.0),
)
def test_guidance_step_finite_and_within_limits_for_any_finite_state(state, wps, form, tau):
    obstacles = (
        Obstacle("hemisphere", 0.0, 0.0, 0.0, 15.0),
        Obstacle("cylinder", 50.0, -20.0, 0.0, 5.0, height_m=60.0),
        Obstacle("sphere", -30.0, 40.0, -25.0, 8.0),
    )
    g = Guidance(AF, Gains(repulsion=form, velocity_tau_s=tau), Mission(tuple(wps)), obstacles)
    gs = g.initial_state()
    for k in range(3):
        cmd, gs = g.step(gs, VehicleEstimate(0.04 * k, *state))
        assert within_limits(cmd)


def test_heading_error_is_wrapped_turns_the_short_way():
    # heading 170 deg, desired -170 deg: a 20 deg right turn, not 340 deg left
    est = VehicleEstimate(0.0, 0.0, 0.0, -50.0, math.radians(170.0), 15.0, 0.0, 0.0)
    u = (math.cos(math.radians(-170.0)), math.sin(math.radians(-170.0)), 0.0)
    cmd = command_law(AF, Gains(), est, tuple(10 * x for x in u))
    assert cmd.bank_rad > 0.0
    assert wrap_pi(cmd.heading_rad - math.radians(-170.0)) == pytest.approx(0.0, abs=1e-12)


def test_psi_c_uses_atan2_in_every_quadrant():
    for deg in (30.0, 120.0, -120.0, -30.0):
        psi = math.radians(deg)
        est = VehicleEstimate(0.0, 0.0, 0.0, -50.0, psi, 15.0, 0.0, 0.0)
        cmd = command_law(AF, Gains(), est, (10 * math.cos(psi), 10 * math.sin(psi), 0.0))
        assert cmd.heading_rad == pytest.approx(psi)
        assert cmd.bank_rad == pytest.approx(0.0, abs=1e-12)


def test_level_straight_command_is_trim():
    # on course, level, at the commanded speed: thrust = drag at n = 1 (eq. 22)
    v = 15.0
    est = VehicleEstimate(0.0, 0.0, 0.0, -50.0, 0.0, v, 0.0, 0.0)
    cmd = command_law(AF, Gains(damping_n_s_per_m=1.0), est, (v, 0.0, 0.0))
    assert cmd.speed_mps == pytest.approx(v)
    assert cmd.gamma_rad == pytest.approx(0.0)
    assert cmd.thrust_n == pytest.approx(AF.drag_n(v, 1.0))


def test_climb_command_is_eq17_and_feeds_weight_forward():
    v = 15.0
    gam = math.radians(5.0)
    est = VehicleEstimate(0.0, 0.0, 0.0, -50.0, 0.0, v, gam, 0.0)
    u = (v * math.cos(gam), 0.0, -v * math.sin(gam))
    cmd = command_law(AF, Gains(), est, u)
    assert cmd.gamma_rad == pytest.approx(gam)
    n_c = math.cos(gam)  # a = cos(gamma), b = 0
    assert cmd.thrust_n == pytest.approx(AF.drag_n(v, n_c) + AF.weight_n * math.sin(gam))


def test_goal_inside_turn_circle_holds_heading():
    v = 13.0
    r = turn_radius_m(AF, v)
    est = VehicleEstimate(0.0, 0.0, 0.0, -20.0, 0.0, v, 0.0, 0.0)
    goal = (0.0, 0.6 * r, -20.0)  # abeam to the right, well inside the right turn circle
    u = (0.0, 10.0, 0.0)
    assert command_law(AF, Gains(), est, u, goal).bank_rad == 0.0
    far = (0.0, 3.0 * r, -20.0)
    assert command_law(AF, Gains(), est, u, far).bank_rad == pytest.approx(AF.bank_max_rad)


def test_speed_protection_trades_climb_and_bank_for_airspeed():
    slow = VehicleEstimate(0.0, 0.0, 0.0, -50.0, 0.0, AF.speed_min_mps + 0.1, 0.0, 0.0)
    u = (0.0, 10.0, -10.0)  # hard right and climbing
    on = command_law(AF, Gains(), slow, u)
    off = command_law(AF, Gains(speed_protect_mps=0.0), slow, u)
    assert off.gamma_rad > 0.1 and off.bank_rad == pytest.approx(AF.bank_max_rad)
    assert on.gamma_rad <= 0.2 * AF.gamma_max_rad + 1e-12
    assert on.bank_rad <= 0.6 * AF.bank_max_rad + 1e-12
    fast = slow._replace(airspeed_mps=AF.speed_min_mps + 1.0)  # at the speed floor: no effect
    assert command_law(AF, Gains(), fast, u) == command_law(AF, Gains(speed_protect_mps=0.0), fast, u)


@settings(max_examples=150, deadline=None)
@given(st.tuples(*[finite] * 7), st.lists(st.tuples(moderate, moderate, moderate), min_size=1, max_size=3),
       st.floats(0.0, 30.0), st.integers(1, 60))  # fmt: skip
def test_guidance_with_every_fix_on_stays_finite_over_many_steps(state, wps, escape_s, steps):
    obstacles = (Obstacle("cylinder", 0.0, 0.0, 0.0, 5.0, height_m=60.0), Obstacle("sphere", 30.0, 0.0, -10.0, 8.0))
    g = Guidance(AF, Gains(escape_after_s=escape_s, escape_progress_m=1.0), Mission(tuple(wps)), obstacles)
    gs = g.initial_state()
    est = VehicleEstimate(0.0, *state)
    for k in range(steps):
        cmd, gs = g.step(gs, est._replace(t_s=1.0 * k))
        assert within_limits(cmd)


PLANE = builtin_airframe("arduplane-sitl-plane")  # cruise speed, fly-by turns, the lift curve


@settings(max_examples=300, deadline=None)
@given(
    st.tuples(*[finite] * 7),
    st.lists(st.tuples(moderate, moderate, moderate), min_size=2, max_size=5),
    st.lists(st.one_of(st.none(), st.floats(10.0, 30.0)), min_size=5, max_size=5),
)
def test_cruise_mode_commands_and_pitch_within_limits_for_any_finite_state(state, wps, speeds) -> None:  # type: ignore[no-untyped-def]
    from apf_mav.core.airframe import pitch_from_gamma

    mission = Mission(tuple(wps), speeds_mps=tuple(speeds[: len(wps)]))
    g = Guidance(PLANE, Gains(), mission, (Obstacle("sphere", 30.0, 0.0, -10.0, 8.0),))
    gs = g.initial_state()
    lo, hi = PLANE.pitch_limits_rad
    for k in range(3):
        est = VehicleEstimate(0.04 * k, *state)
        cmd, gs = g.step(gs, est)
        assert all(math.isfinite(x) for x in cmd)
        assert PLANE.thrust_min_n <= cmd.thrust_n <= PLANE.thrust_max_n
        assert PLANE.bank_min_rad <= cmd.bank_rad <= PLANE.bank_max_rad
        assert PLANE.gamma_min_rad <= cmd.gamma_rad <= PLANE.gamma_max_rad
        assert PLANE.speed_min_mps <= cmd.speed_mps <= PLANE.speed_max_mps
        assert lo <= pitch_from_gamma(PLANE, cmd.gamma_rad, est.airspeed_mps, cmd.load_factor) <= hi
