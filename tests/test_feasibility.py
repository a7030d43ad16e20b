"""The fixed-wing feasibility check: unflyable missions are named before take-off."""

from __future__ import annotations

import math

from apf_mav.core.feasibility import check
from apf_mav.core.field import Obstacle
from apf_mav.core.gains import Gains
from apf_mav.core.mission import Mission
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.formats.scenario import check_scenario, load_scenario

AF = builtin_airframe()
WALL = Obstacle("cylinder", 0.0, 0.0, 0.0, 20.0, height_m=80.0, name="tower")


def test_waypoint_in_front_of_a_wall_is_flagged():
    # arriving northbound at a waypoint 12 m short of the tower face: no room to turn
    m = Mission(((-32.0, 0.0, -20.0), (-32.0, 150.0, -20.0)))
    found = check(AF, Gains(), m, (WALL,), start=(-200.0, 0.0, -20.0), start_heading_rad=0.0)
    assert len(found) == 1 and found[0].where == "waypoint 0"
    assert "'tower'" in str(found[0]) and "turn radius" in str(found[0])


def test_the_same_waypoint_passed_along_the_wall_is_not():
    # 12 m from the same face, but arriving eastbound, parallel to it
    m = Mission(((-32.0, 0.0, -20.0), (-32.0, 150.0, -20.0)))
    assert check(AF, Gains(), m, (WALL,), start=(-32.0, -150.0, -20.0), start_heading_rad=math.pi / 2) == []


def test_inside_below_ground_and_start_heading_into_a_tower():
    m = Mission(((0.0, 0.0, -20.0), (100.0, 100.0, 5.0), (-100.0, 100.0, -2.0)))
    found = [str(f) for f in check(AF, Gains(), m, (WALL,), start=(-40.0, 0.0, -20.0), start_heading_rad=0.0)]
    assert any(f.startswith("waypoint 0: inside obstacle 'tower'") for f in found)
    assert any(f.startswith("waypoint 1: below ground") for f in found)
    assert any(f.startswith("waypoint 2: altitude 2.0 m is under the guidance floor") for f in found)
    assert any(f.startswith("start: heading into obstacle 'tower'") for f in found)


def test_paper_scenarios_are_feasible():
    for name in ("paper-figure8", "paper-figure8-hemisphere"):
        assert check_scenario(load_scenario(name)) == []


def test_a_speed_change_without_a_cruise_speed_is_warned():
    from apf_mav.core.feasibility import check
    from apf_mav.core.gains import Gains
    from apf_mav.core.mission import Mission
    from apf_mav.formats.airframes import builtin_airframe

    m = Mission(((100.0, 0.0, -50.0), (200.0, 0.0, -50.0)), speeds_mps=(None, 18.0))
    found = [str(f) for f in check(builtin_airframe(), Gains(), m, ())]
    assert any("waypoint 1" in f and "has no speed_cruise_mps" in f for f in found), found
    assert not check(builtin_airframe("arduplane-sitl-plane"), Gains(), m, ())
