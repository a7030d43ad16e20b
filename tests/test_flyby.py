"""Fly-by turns at cruise speed: the turn circle's geometry, and the figure-eight on the bundled plant
against the shortest path the airframe can fly (the bars of issue 11)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from apf_mav.core.flyby import fly_by, turn_circle
from apf_mav.core.laps import lap
from apf_mav.drivers.sim import run
from apf_mav.formats.resolve import resolve_scenario

R = 25.0
A, W, N = (0.0, 0.0, -100.0), (200.0, 0.0, -100.0), (200.0, 200.0, -100.0)  # north, then a right turn east


def test_the_turn_circle_passes_through_the_waypoint_tangent_to_the_bisector() -> None:
    cn, ce, s = turn_circle(A, W, N, R)  # type: ignore[misc]
    assert s == 1  # right
    assert math.hypot(cn - W[0], ce - W[1]) == pytest.approx(R)
    bis = (1.0 / math.sqrt(2.0), 1.0 / math.sqrt(2.0))  # the heading at W halves the corner (north -> east)
    assert (cn - W[0]) * bis[0] + (ce - W[1]) * bis[1] == pytest.approx(0.0, abs=1e-9)
    assert cn < W[0] and ce > W[1]  # inside the corner
    left = turn_circle(A, W, (200.0, -200.0, -100.0), R)
    assert left is not None and left[2] == -1 and left[1] < W[1]


def test_no_circle_for_a_straight_on_waypoint_and_a_finite_one_for_a_reversal() -> None:
    assert turn_circle(A, W, (400.0, 10.0, -100.0), R) is None  # a 3 deg corner: pursue the point
    cn, ce, _ = turn_circle(A, W, (0.0, 0.0, -100.0), R)  # type: ignore[misc]
    assert math.hypot(cn - W[0], ce - W[1]) == pytest.approx(R)


def test_on_the_approach_the_aircraft_flies_to_the_tangent_point() -> None:
    pos = (50.0, -60.0, -100.0)
    fb = fly_by(pos, 22.0, A, W, N, R, lead_m=5.0)
    assert fb is not None and fb.turn_rate_rps == 0.0
    cn, ce, _ = turn_circle(A, W, N, R)  # type: ignore[misc]
    # the direction flown is tangent to the circle: perpendicular to the radius at the tangent point
    d = math.hypot(pos[0] - cn, pos[1] - ce)
    along = math.sqrt(d * d - R * R)
    tn, te = pos[0] + fb.dir_n * along, pos[1] + fb.dir_e * along
    assert math.hypot(tn - cn, te - ce) == pytest.approx(R, rel=1e-6)
    assert (tn - cn) * fb.dir_n + (te - ce) * fb.dir_e == pytest.approx(0.0, abs=1e-6)


def test_on_the_arc_the_turn_rate_is_fed_forward_and_past_the_corner_it_lets_go() -> None:
    cn, ce, _ = turn_circle(A, W, N, R)  # type: ignore[misc]
    theta_w = math.atan2(W[1] - ce, W[0] - cn)
    on_arc = (cn + R * math.cos(theta_w - 0.3), ce + R * math.sin(theta_w - 0.3), -100.0)  # before W
    fb = fly_by(on_arc, 22.0, A, W, N, R, lead_m=5.0)
    assert fb is not None and fb.turn_rate_rps == pytest.approx(22.0 / R)
    assert math.hypot(fb.dir_n, fb.dir_e) == pytest.approx(1.0)
    past = (cn + R * math.cos(theta_w + 1.5), ce + R * math.sin(theta_w + 1.5), -100.0)  # 86 deg past W
    assert fly_by(past, 22.0, A, W, N, R, lead_m=5.0) is None  # W is pursued as before (it will be sequenced)


@pytest.fixture(scope="module")
def figure8():  # type: ignore[no-untyped-def]
    sc = resolve_scenario("arduplane-figure8")
    return sc, run(sc)


def test_figure8_at_cruise_every_waypoint_within_5_m(figure8) -> None:  # type: ignore[no-untyped-def]
    sc, res = figure8
    s = res.summary
    assert s["success"], s["failures"]
    assert all(w["closest_approach_m"] < 5.0 for w in s["waypoints"]), [w["closest_approach_m"] for w in s["waypoints"]]


@pytest.mark.parametrize("laps", [(0, 4), (3, 7)])
def test_figure8_laps_against_the_curvature_bounded_lower_bound(figure8, laps) -> None:  # type: ignore[no-untyped-def]
    sc, res = figure8
    lp = lap(res.rows, sc.mission, sc.airframe, *laps)
    assert lp.cruise_mps == 22.0 and lp.mean_speed_mps >= 21.0
    assert 1.0 <= lp.path_ratio <= 1.10 and lp.time_ratio <= 1.10
    assert lp.alt_below_lowest_wp_m < 10.0


def test_do_change_speed_the_second_lap_flies_at_18_m_s() -> None:
    sc = resolve_scenario("arduplane-figure8")
    speeds = tuple(None if k < 4 else 18.0 for k in range(len(sc.mission)))
    sc = dataclasses.replace(sc, mission=dataclasses.replace(sc.mission, speeds_mps=speeds))
    res = run(sc)
    lp = lap(res.rows, sc.mission, sc.airframe, 3, 7)
    assert lp.cruise_mps == 18.0 and lp.mean_speed_mps == pytest.approx(18.0, abs=0.5)
    assert max(lp.closest_m) < 5.0 and lp.path_ratio <= 1.10 and lp.time_ratio <= 1.10


def test_a_lap_needs_a_closed_loop() -> None:
    sc = resolve_scenario("arduplane-figure8")
    with pytest.raises(ValueError, match="do not close a lap"):
        lap([], sc.mission, sc.airframe, 0, 3)
