"""Issue 7: each named failure class of plain APF on a small hand-made scenario, flown to success."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from apf_mav.core.field import Obstacle
from apf_mav.core.gains import Gains, paper_form
from apf_mav.core.mission import Mission
from apf_mav.fields import fly_and_score, straight_path_m, time_limit_s
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.formats.scenario import Scenario, StartState, SuccessCriteria, check_scenario

AF = builtin_airframe()


def scenario(name: str, start: tuple[float, float, float], wps: list[tuple[float, float, float]],
             obstacles: tuple[Obstacle, ...], gains: Gains | None = None) -> Scenario:  # fmt: skip
    """Positions as (north, east, altitude); the start heads for the first waypoint at 13 m/s."""
    s = (start[0], start[1], -start[2])
    heading = math.atan2(wps[0][1] - s[1], wps[0][0] - s[0])
    sc = Scenario(
        name=name, airframe=AF, gains=gains or Gains(),
        mission=Mission(tuple((n, e, -a) for n, e, a in wps), 5.0), obstacles=obstacles,
        start=StartState(s[0], s[1], s[2], heading, 13.0), duration_s=1.0,
        success=SuccessCriteria(min_clearance_m=0.0),
    )  # fmt: skip
    return replace(sc, duration_s=time_limit_s(straight_path_m(sc)))


# a waypoint 12 m from a tower face (Ge & Cui's goal non-reachable with obstacles nearby)
TOWER_WP = scenario(
    "waypoint-by-tower", (-150.0, 0.0, 20.0), [(0.0, 0.0, 20.0), (0.0, 150.0, 20.0), (-120.0, 100.0, 25.0)],
    (Obstacle("cylinder", 0.0, -20.0, 0.0, 8.0, height_m=60.0, name="tower"),),
)
# a tower squarely on a leg: a dead head-on approach
TOWER_ON_LEG = scenario(
    "tower-on-leg", (-150.0, 0.0, 20.0), [(150.0, 0.0, 20.0), (150.0, 150.0, 20.0)],
    (Obstacle("cylinder", 0.0, 0.0, 0.0, 10.0, height_m=70.0, name="tower"),),
)
# a sphere overhead a low waypoint: its push is downward, into the ground
SPHERE_OVER_LOW_WP = scenario(
    "sphere-over-low-waypoint", (-150.0, 0.0, 10.0), [(0.0, 0.0, 5.0), (120.0, 60.0, 15.0)],
    (Obstacle("sphere", 0.0, 0.0, -27.0, 12.0, name="ball"),),
)
# two towers forming a trap: the goal straight behind the gap between them (a local minimum of plain APF)
TRAP = scenario(
    "two-tower-trap", (-150.0, 0.0, 25.0), [(80.0, 0.0, 25.0), (80.0, 150.0, 25.0)],
    (Obstacle("cylinder", 0.0, -14.0, 0.0, 9.0, height_m=70.0, name="west tower"),
     Obstacle("cylinder", 0.0, 14.0, 0.0, 9.0, height_m=70.0, name="east tower")),
)  # fmt: skip
CASES = [TOWER_WP, TOWER_ON_LEG, SPHERE_OVER_LOW_WP, TRAP]


@pytest.mark.parametrize("sc", CASES, ids=lambda sc: sc.name)
def test_failure_class_flown_to_success(sc: Scenario):
    assert not check_scenario(sc), "the hand-made case must be flyable"
    s = fly_and_score(sc)
    assert s.success, (s.failures, s.waypoints_reached, s.min_clearance_m, s.min_alt_m)
    assert s.min_clearance_m > 2.0 and s.min_alt_m > 1.0


def test_plain_paper_apf_fails_the_hand_made_cases():
    # the cases have teeth: plain paper APF fails most of them
    failed = [sc.name for sc in CASES if not fly_and_score(replace(sc, gains=paper_form())).success]
    assert len(failed) >= 3, failed


def test_overhead_sphere_never_pushes_below_the_floor():
    s = fly_and_score(replace(SPHERE_OVER_LOW_WP, gains=Gains()))
    assert s.min_alt_m >= 0.5 * Gains().ground_floor_m


def test_an_overflown_waypoint_sampled_just_behind_is_reached_not_turned_back_to():
    """A straight leg ends dead on its waypoint; the step after it can find it a few cm behind the aircraft while the
    distance still shrank. Its bearing is then straight back and its side a rounding error: the guidance counts
    it reached (nearer than one step's flight) and steers for the next, instead of one step of full bank."""
    from apf_mav.core.guidance import Guidance
    from apf_mav.core.types import VehicleEstimate

    wps = ((0.0, 0.0, -20.0), (200.0, 0.0, -20.0))
    guidance = Guidance(AF, Gains(), Mission(wps, 5.0), ())
    gs = guidance.initial_state()
    v, dt = 13.0, 0.04
    for k, north in enumerate((-0.48 - v * dt, -0.48, 0.04)):  # 0.48 m short of it, then 0.04 m past it
        cmd, gs = guidance.step(gs, VehicleEstimate(k * dt, north, 0.0, -20.0, 0.0, v, 0.0, 0.0, 1.0))
    assert gs.wp_index == 1
    assert abs(cmd.bank_rad) < math.radians(1.0)


@pytest.mark.parametrize("short_m", [0.05 * i for i in range(11)])
def test_a_straight_leg_onto_its_waypoint_never_banks(short_m):
    """Flown in the plant, from starts a fraction of a step apart: no bank command on the way to the first waypoint
    and through its capture (the next one is straight on)."""
    from apf_mav.drivers.sim import fly

    sc = scenario("straight", (-100.0 - short_m, 0.0, 20.0), [(0.0, 0.0, 20.0), (150.0, 0.0, 20.0)], ())
    rows = fly(replace(sc, duration_s=15.0))
    upto = next(i for i, r in enumerate(rows) if r.wp_index == 1)
    assert max(abs(r.bank_cmd_rad) for r in rows[:upto + 1]) < math.radians(1.0)


def test_a_waypoint_below_the_descent_cone_turns_the_attraction_to_the_tangent():
    """30 m above a waypoint 40 m ahead (a 37 deg dive; the limit is 20): the attraction turns to the tangent of
    the circle about it, to the right when it is dead ahead, and the descent is the steepest. 200 m out, the
    descent fits: straight at it."""
    from apf_mav.core.guidance import Guidance
    from apf_mav.core.types import VehicleEstimate

    guidance = Guidance(AF, Gains(), Mission(((0.0, 0.0, -10.0), (0.0, 200.0, -10.0)), 5.0), ())
    near = VehicleEstimate(0.0, -40.0, 0.0, -40.0, 0.0, 13.0, 0.0, 0.0, 1.0)
    cmd, _ = guidance.step(guidance.initial_state(), near)
    assert cmd.heading_rad == pytest.approx(math.pi / 2, abs=1e-9) and cmd.bank_rad == AF.bank_max_rad
    assert cmd.gamma_rad == AF.gamma_min_rad
    left = near._replace(heading_rad=-0.3)  # heading left of the bearing: the left tangent
    cmd, _ = guidance.step(guidance.initial_state(), left)
    assert cmd.heading_rad == pytest.approx(-math.pi / 2, abs=1e-9)
    far = near._replace(north_m=-200.0)
    cmd, _ = guidance.step(guidance.initial_state(), far)
    assert abs(cmd.heading_rad) < 1e-9 and abs(cmd.bank_rad) < 1e-9
    off = Guidance(AF, replace(Gains(), descent_orbit=0.0), guidance.mission, ())
    cmd, _ = off.step(off.initial_state(), near)
    assert abs(cmd.heading_rad) < 1e-9
