"""Dubins shortest paths and the lap lower bound, against closed-form cases and invariants."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.core.dubins import endpoint, lap_lower_bound, shortest

R = 20.0
coord = st.floats(-300.0, 300.0)
heading = st.floats(0.0, 2.0 * math.pi, exclude_max=True)


def test_straight_ahead_is_the_distance() -> None:
    p = shortest((0.0, 0.0, 0.0), (150.0, 0.0, 0.0), R)
    assert p.length_m == pytest.approx(150.0, abs=1e-9) and p.lengths[0] == pytest.approx(0.0, abs=1e-9)


def test_u_turn_is_half_a_circle() -> None:
    # north-bound at the origin, south-bound 2R to the east: a right half circle, pi R
    p = shortest((0.0, 0.0, 0.0), (0.0, 2.0 * R, math.pi), R)
    assert p.length_m == pytest.approx(math.pi * R, rel=1e-9) and p.word[0] == "R"


def test_the_same_pose_is_no_path_at_all_even_a_rounding_error_away() -> None:
    # found by hypothesis: a heading 2.2e-16 rad off made an angle of -2.2e-16, i.e. a full circle
    assert shortest((0.0, 0.0, 0.0), (0.0, 0.0, 2.220446049250313e-16), R).length_m == pytest.approx(0.0, abs=1e-6)
    assert shortest((5.0, 5.0, 1.0), (5.0, 5.0, 1.0), R).length_m == pytest.approx(0.0, abs=1e-6)


def test_quarter_turn_then_straight() -> None:
    # from north-bound to east-bound, the goal R north and R + 50 east: a quarter circle and 50 m
    p = shortest((0.0, 0.0, 0.0), (R, R + 50.0, 0.5 * math.pi), R)
    assert p.length_m == pytest.approx(0.5 * math.pi * R + 50.0, rel=1e-9)


@settings(max_examples=300, deadline=None)
@given(coord, coord, heading, coord, coord, heading)
def test_every_path_ends_at_its_goal_and_is_no_longer_than_a_known_one(n0, e0, h0, n1, e1, h1) -> None:  # type: ignore[no-untyped-def]
    start, goal = (n0, e0, h0), (n1, e1, h1)
    p = shortest(start, goal, R)
    n, e, h = endpoint(start, p, R)
    assert math.hypot(n - n1, e - e1) < 1e-6 * R and abs((h - h1 + math.pi) % (2 * math.pi) - math.pi) < 1e-6
    # never shorter than the straight distance; never longer than turn-around + straight + turn-around
    d = math.hypot(n1 - n0, e1 - e0)
    assert d - 1e-6 <= p.length_m <= d + 4.0 * math.pi * R + 1e-6


@settings(max_examples=200, deadline=None)
@given(coord, coord, heading, coord, coord, heading)
def test_reversal_symmetry(n0, e0, h0, n1, e1, h1) -> None:  # type: ignore[no-untyped-def]
    # flying a path backwards is a path from the reversed goal to the reversed start: same shortest length
    fwd = shortest((n0, e0, h0), (n1, e1, h1), R).length_m
    back = shortest((n1, e1, (h1 + math.pi) % (2 * math.pi)), (n0, e0, (h0 + math.pi) % (2 * math.pi)), R).length_m
    assert fwd == pytest.approx(back, rel=1e-9, abs=1e-9)


def test_lap_bound_of_a_square_is_its_perimeter_plus_the_corners() -> None:
    side = 400.0
    square = [(0.0, 0.0, 0.0), (side, 0.0, 0.0), (side, side, 0.0), (0.0, side, 0.0)]
    length, headings = lap_lower_bound(square, R)
    assert len(headings) == 4
    # through the corners in order: at least the perimeter; a corner costs at most a loop of 2 pi R
    assert 4 * side < length < 4 * side + 4 * 2.0 * math.pi * R
    assert lap_lower_bound(square, 1.0)[0] < length  # tighter turns, shorter lap
    assert lap_lower_bound(square, 1e-3)[0] == pytest.approx(4 * side, rel=1e-4)  # -> the polygon


def test_lap_bound_adds_climbs_per_leg() -> None:
    flat = [(0.0, 0.0, 0.0), (300.0, 0.0, 0.0), (300.0, 300.0, 0.0)]
    hilly = [(0.0, 0.0, 0.0), (300.0, 0.0, -40.0), (300.0, 300.0, 0.0)]
    lf, _ = lap_lower_bound(flat, R, closed=False)
    lh, _ = lap_lower_bound(hilly, R, closed=False)
    assert lh > lf and lh < lf + 80.0
