"""Moving obstacles (issue 14, the core part): tracks predicted, closest approaches, the right-turn repulsion."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.core.gains import Gains
from apf_mav.core.traffic import Track, TrafficConfig, closest_approach, effective_radius, traffic_repulsion
from apf_mav.errors import InputError

CFG = TrafficConfig()


def test_a_straight_track_goes_straight_and_a_turning_one_round_its_circle() -> None:
    tr = Track("a", 10.0, 0.0, 0.0, -50.0, 20.0, 0.0, -1.0)
    assert tr.at(12.5) == pytest.approx((50.0, 0.0, -52.5))
    w = 0.2  # rad/s, turning right: from north toward east
    turning = Track("b", 0.0, 0.0, 0.0, -50.0, 20.0, 0.0, 0.0, turn_rate_rps=w)
    r = 20.0 / w  # 100 m: its circle's centre is 100 m east
    assert turning.at(math.pi / w) == pytest.approx((0.0, 2 * r, -50.0), abs=1e-9)  # half round: 200 m east
    assert turning.at(math.pi / (2 * w)) == pytest.approx((r, r, -50.0), abs=1e-9)  # a quarter: heading east
    assert turning.velocity_at(math.pi / (2 * w)) == pytest.approx((0.0, 20.0, 0.0), abs=1e-9)


def test_closest_approach_of_two_straight_paths_is_the_closed_form() -> None:
    # head-on, 200 m apart, 10 m lateral offset, closing at 25 + 15 m/s: 5 s, 10 m
    tr = Track("in", 0.0, 200.0, 10.0, -50.0, -15.0, 0.0, 0.0)
    cpa = closest_approach((0.0, 0.0, -50.0), (25.0, 0.0, 0.0), tr, 0.0)
    assert cpa.t_s == pytest.approx(5.0) and cpa.distance_m == pytest.approx(10.0)
    assert cpa.own_ned == pytest.approx((125.0, 0.0, -50.0)) and cpa.track_ned == pytest.approx((125.0, 10.0, -50.0))
    # diverging: now is the closest; beyond the horizon: at the horizon
    away = Track("out", 0.0, -100.0, 0.0, -50.0, -20.0, 0.0, 0.0)
    assert closest_approach((0.0, 0.0, -50.0), (20.0, 0.0, 0.0), away, 0.0).t_s == 0.0
    far = Track("far", 0.0, 2000.0, 0.0, -50.0, -20.0, 0.0, 0.0)
    assert closest_approach((0.0, 0.0, -50.0), (20.0, 0.0, 0.0), far, 0.0).t_s == pytest.approx(CFG.horizon_s)


def test_closest_approach_of_a_turning_intruder_finds_its_circle() -> None:
    """Intruders turning right at 0.2 rad/s (r = 100 m), heading west: the one 100 m south circles the ownship
    (held still) at 100 m; the one 200 m south comes round onto it half a turn later."""
    w = 0.2
    around = Track("around", 0.0, -100.0, 0.0, -50.0, 0.0, -20.0, 0.0, turn_rate_rps=w)  # centre: the ownship
    assert closest_approach((0.0, 0.0, -50.0), (0.0, 0.0, 0.0), around, 0.0).distance_m == pytest.approx(100.0)
    onto = Track("onto", 0.0, -200.0, 0.0, -50.0, 0.0, -20.0, 0.0, turn_rate_rps=w)  # centre 100 m south
    cpa = closest_approach((0.0, 0.0, -50.0), (0.0, 0.0, 0.0), onto, 0.0)
    assert cpa.distance_m == pytest.approx(0.0, abs=0.01) and cpa.t_s == pytest.approx(math.pi / w, abs=0.01)


def test_a_stale_track_grows_then_is_dropped() -> None:
    tr = Track("s", 0.0, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0, radius_m=15.0)
    assert effective_radius(tr, 1.0, CFG) == 15.0
    assert effective_radius(tr, CFG.stale_after_s + 1.5, CFG) == pytest.approx(15.0 + 1.5 * CFG.growth_mps)
    assert effective_radius(tr, CFG.drop_after_s + 0.1, CFG) is None


def test_head_on_both_aircraft_turn_right() -> None:
    """A dead head-on pair at one altitude: each is pushed to its own right (north-bound east, south-bound west),
    so they pass left side to left side; neither mirrors the other into the same side."""
    g = Gains()
    a = ((0.0, 0.0, -50.0), (20.0, 0.0, 0.0), 0.0)  # position, velocity, heading
    b = ((150.0, 0.0, -50.0), (-20.0, 0.0, 0.0), math.pi)
    tb = Track("b", 0.0, *b[0], *b[1])
    ta = Track("a", 0.0, *a[0], *a[1])
    fa = traffic_repulsion(g, a[0], a[1], a[2], [tb], 0.0)
    fb = traffic_repulsion(g, b[0], b[1], b[2], [ta], 0.0)
    assert fa[1] > 0.0 and fb[1] < 0.0  # a (north-bound) to the east, b (south-bound) to the west
    assert fa[1] == pytest.approx(-fb[1])


def test_crossing_from_the_right_pushes_away_and_to_the_right() -> None:
    g = Gains()
    own, vel = (0.0, 0.0, -50.0), (20.0, 0.0, 0.0)
    crossing = Track("x", 0.0, 100.0, 100.0, -50.0, 0.0, -20.0, 0.0)  # from the east, meeting at (100, 0) in 5 s
    f = traffic_repulsion(g, own, vel, 0.0, [crossing], 0.0)
    assert f != (0.0, 0.0, 0.0)
    nothing = Track("far", 0.0, 100.0, 1000.0, -50.0, 0.0, -20.0, 0.0)  # 45 s away: beyond the horizon's reach
    assert traffic_repulsion(g, own, vel, 0.0, [nothing], 0.0) == (0.0, 0.0, 0.0)
    old = Track("old", -CFG.drop_after_s - 1.0, 100.0, 100.0, -50.0, 0.0, -20.0, 0.0)
    assert traffic_repulsion(g, own, vel, 0.0, [old], 0.0) == (0.0, 0.0, 0.0)  # dropped


@pytest.mark.parametrize("key, value, says", [
    ("north_m", math.nan, "north_m must be a finite number"),
    ("radius_m", 0.0, "radius_m must be positive"),
    ("vn_mps", 400.0, "a speed over 350 m/s is not an aircraft's"),
])  # fmt: skip
def test_bad_tracks_are_one_line(key: str, value: float, says: str) -> None:
    fields = dict(ident="t", t_s=0.0, north_m=0.0, east_m=0.0, down_m=0.0, vn_mps=10.0, ve_mps=0.0, vd_mps=0.0)
    fields[key] = value
    with pytest.raises(InputError, match=says):
        Track(**fields)  # type: ignore[arg-type]


finite = st.floats(-500, 500)
speed = st.floats(-40, 40)


@given(finite, finite, st.floats(-100, 0), speed, speed, st.floats(-5, 5), st.floats(-0.5, 0.5),
       st.floats(-math.pi, math.pi), st.floats(-3.0, 12.0))
@settings(max_examples=300, deadline=None)
def test_repulsion_is_finite_and_bounded_for_any_encounter(n, e, d, vn, ve, vd, w, psi, age) -> None:
    g = Gains()
    tr = Track("h", -age, n, e, d, vn, ve, vd, turn_rate_rps=w)
    f = traffic_repulsion(g, (0.0, 0.0, -50.0), (15.0 * math.cos(psi), 15.0 * math.sin(psi), 0.0), psi, [tr], 0.0)
    assert all(math.isfinite(x) for x in f)
    assert math.hypot(*f) <= g.traffic_repulsion_n * (1.0 + g.swirl) * 1.5 + 1e-9


# ------------------------------------------------------------------------------------- flown in apf-mav sim


@pytest.mark.parametrize("name", ["traffic-head-on", "traffic-crossing"])
def test_the_built_in_encounters_keep_separation_by_turning_right(name: str) -> None:
    from apf_mav.drivers.sim import run
    from apf_mav.formats.scenario import load_scenario

    sc = load_scenario(name)
    s = run(sc).summary
    assert s["success"], s["failures"]
    (i,) = s["intruders"]
    assert i["min_separation_m"] >= i["protected_radius_m"] == 15.0
    # the ownship (north-bound) passes with the intruder on its left: it gave way to the right, to the east
    assert i["own_ned"][1] > i["intruder_ned"][1] + 15.0


BAD_INTRUDERS = [
    ('speed_mps = nan', "intruder[0].speed_mps: must be a finite number"),
    ('speed_mps = 400.0', "intruder[0].speed_mps: must be within (0, 350] m/s, got 400.0"),
    ('speed_mps = 15.0\nradius_m = -1.0', "intruder[0].radius_m: must be positive"),
    ('speed_mps = 15.0\nwingspan = 3', "intruder[0]: unknown field 'wingspan'"),
]


@pytest.mark.parametrize("extra, says", BAD_INTRUDERS)
def test_bad_intruders_are_one_line(tmp_path, extra: str, says: str) -> None:
    from apf_mav.formats.scenario import load_scenario

    base = (Path(__file__).parent.parent / "apf_mav" / "scenarios" / "traffic-head-on.toml").read_text()
    text = base.replace("speed_mps = 15.0\n", "", 2).replace('heading_deg = 180.0\n', f'heading_deg = 180.0\n{extra}\n')
    text = text.replace("[start]\n", "[start]\nspeed_mps = 15.0\n")
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(InputError, match=re.escape(says)):
        load_scenario(str(f))


def test_two_intruders_with_one_name_and_sitl_with_intruders_are_refused(tmp_path) -> None:
    from apf_mav.drivers.sitl import run_sitl
    from apf_mav.formats.scenario import load_scenario

    base = (Path(__file__).parent.parent / "apf_mav" / "scenarios" / "traffic-head-on.toml").read_text()
    f = tmp_path / "twice.toml"
    f.write_text(base + base[base.index("[[intruder]]"):])
    with pytest.raises(InputError, match="two intruders share a name"):
        load_scenario(str(f))
    with pytest.raises(InputError, match="scripted intruders fly on the fleet plant"):
        run_sitl(load_scenario("traffic-head-on"), tmp_path / "o")
