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


def _pocket() -> tuple[Obstacle, ...]:
    """Three towers 10 m from a waypoint at the origin, north, east and west of it: open only to the south."""
    return tuple(Obstacle("cylinder", n, e, 0.0, 14.0, height_m=80.0, name=name)
                 for n, e, name in ((24.0, 0.0, "north"), (0.0, 24.0, "east"), (0.0, -24.0, "west")))  # fmt: skip


def test_a_waypoint_in_a_pocket_has_no_final_and_is_flagged():
    # every straight final of a turn diameter, and the turn radius flown on past it, meets a tower
    m = Mission(((0.0, 0.0, -20.0), (-150.0, 100.0, -20.0)))
    found = check(AF, Gains(), m, _pocket(), start=(-200.0, 0.0, -20.0), start_heading_rad=0.0)
    assert len(found) == 1 and found[0].where == "waypoint 0", found
    assert "no straight final" in str(found[0]) and "on any bearing" in str(found[0])


def test_a_waypoint_beside_one_wall_has_a_final():
    # 12 m from a tower face: arriving head-on is hopeless, but a final along the face (or away from it) works
    m = Mission(((-32.0, 0.0, -20.0), (-32.0, 150.0, -20.0)))
    assert check(AF, Gains(), m, (WALL,), start=(-200.0, 0.0, -20.0), start_heading_rad=0.0) == []
    assert check(AF, Gains(), m, (WALL,), start=(-32.0, -150.0, -20.0), start_heading_rad=math.pi / 2) == []


def test_inside_below_ground_and_start_heading_into_a_tower():
    m = Mission(((0.0, 0.0, -20.0), (100.0, 100.0, 5.0), (-100.0, 100.0, -2.0)))
    found = [str(f) for f in check(AF, Gains(), m, (WALL,), start=(-40.0, 0.0, -20.0), start_heading_rad=0.0)]
    assert any(f.startswith("waypoint 0: inside obstacle 'tower'") for f in found)
    assert any(f.startswith("waypoint 1: below ground") for f in found)
    assert any(f.startswith("waypoint 2: altitude 2.0 m is under the guidance floor") for f in found)
    assert any(f.startswith("start: no escape keeps clear: 20.0 m from obstacle 'tower'") for f in found), found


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
