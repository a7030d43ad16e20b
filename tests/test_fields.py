"""The random-field generator of issues 7 and 12 (its mix of geometries), the per-field score, and the bar."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

from apf_mav.core.field import Obstacle
from apf_mav.core.gains import Gains, paper_form
from apf_mav.drivers.sim import fly
from apf_mav.fields import (
    ALT_MAX_M,
    ALT_MIN_M,
    CLEARANCE_M,
    GEOMETRIES,
    HALF_SIDE_M,
    LEG_MAX_M,
    LEG_MIN_M,
    START_RUN_M,
    START_TOWER_SURFACE_M,
    field_geometry,
    fly_and_score,
    geometry_of_index,
    random_field,
    run_sets,
    score,
    straight_path_m,
)
from apf_mav.formats.scenario import Scenario, check_scenario

ROOT = Path(__file__).resolve().parent.parent
TEST_SEED = 11  # the benchmark's own default seed is 7; other seeds are for tools/bench_fields.py --seed


def _bench():
    spec = importlib.util.spec_from_file_location("bench_fields", ROOT / "tools" / "bench_fields.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


EPS = 1e-6


def _horizontal(ob: Obstacle, p: tuple[float, float, float]) -> tuple[float, float, float]:
    """(distance from p to the obstacle's axis, its north and east components) in the horizontal plane."""
    dn, de = ob.north_m - p[0], ob.east_m - p[1]
    return math.hypot(dn, de), dn, de


def _check_placement(sc: Scenario, geometry: str) -> None:
    """The deliberately placed obstacle of ``geometry`` sits where the module docstring says."""
    wps = sc.mission.waypoints_ned
    start = (sc.start.north_m, sc.start.east_m, sc.start.down_m)
    pts = [start, *wps]
    top = max(-p[2] for p in pts)
    if geometry == "plain":
        assert all(ob.name.split("-")[0] in ("hemisphere", "tower", "sphere") for ob in sc.obstacles)
        return
    (ob,) = [o for o in sc.obstacles if o.name.startswith(geometry)]
    if ob.shape == "cylinder" and geometry != "on-leg":  # the hard towers; an on-leg one is 3-10 m as issue 7
        assert 5.0 <= ob.radius_m <= 15.0 and top + 10.0 <= ob.height_m <= top + 40.0
    if geometry == "beside-wp-tower":
        # some waypoint 10-20 m from its surface, the tower abeam of it to 30 deg past it along the arriving leg
        def beside(p: tuple[float, float, float], w: tuple[float, float, float]) -> bool:
            rho, dn, de = _horizontal(ob, w)
            leg = math.hypot(w[0] - p[0], w[1] - p[1])
            along = (dn * (w[0] - p[0]) + de * (w[1] - p[1])) / leg / rho  # sine of the angle past abeam
            return 10.0 - EPS <= rho - ob.radius_m <= 20.0 + EPS and -EPS <= along <= 0.5 + EPS

        assert any(beside(p, w) for p, w in zip(pts, pts[1:]))
    elif geometry == "start-tower":
        rho, dn, de = _horizontal(ob, start)
        assert START_TOWER_SURFACE_M[0] - EPS <= ob.surface(*start)[0] <= START_TOWER_SURFACE_M[1] + EPS
        off = math.remainder(sc.start.heading_rad - math.atan2(de, dn), math.tau)
        assert abs(off) <= math.radians(35.0) + EPS
    elif geometry == "wp-sphere":
        near = [w for w in wps if 10.0 - EPS <= ob.surface(*w)[0] <= 15.0 + EPS]
        assert near
        if ob.shape == "sphere":
            assert 5.0 <= ob.radius_m <= 15.0 and -ob.down_m - ob.radius_m >= 3.0 - EPS
            assert any(abs(ob.down_m - w[2]) <= 5.0 + EPS for w in near)
        else:  # a dome only where no sphere fits: a waypoint below 15 + 3 - 5 = 13 m
            assert ob.shape == "hemisphere" and ob.name == "wp-sphere-dome" and any(-w[2] < 13.0 for w in near)
    elif geometry == "grazing-tower":
        # some leg between waypoints passes 0.5-8 m beside it (the foot 0.3-0.7 along) and never through it
        def grazes(a: tuple[float, float, float], b: tuple[float, float, float]) -> bool:
            ln, le = b[0] - a[0], b[1] - a[1]
            leg = math.hypot(ln, le)
            dn, de = ob.north_m - a[0], ob.east_m - a[1]
            f = (dn * ln + de * le) / leg / leg
            gap = abs(dn * le - de * ln) / leg - ob.radius_m
            clear = min(ob.surface(*(a[k] + j / 200 * (b[k] - a[k]) for k in range(3)))[0] for j in range(201))
            return 0.3 - EPS <= f <= 0.7 + EPS and 0.5 - EPS <= gap <= 8.0 + EPS and clear > 0.0

        assert any(grazes(a, b) for a, b in zip(wps, wps[1:]))
    else:
        assert geometry == "on-leg"


def test_fields_are_reproducible_and_follow_the_recipe():
    assert random_field(3, 5) == random_field(3, 5)
    assert random_field(3, 5) != random_field(3, 6)
    counts = dict.fromkeys(GEOMETRIES, 0)
    for i in range(60):
        sc = random_field(3, i)
        wps = sc.mission.waypoints_ned
        pts = [(sc.start.north_m, sc.start.east_m, sc.start.down_m), *wps]
        assert 3 <= len(wps) <= 6 and 3 <= len(sc.obstacles) <= 12
        for p, q in zip(pts, pts[1:]):
            assert LEG_MIN_M <= math.hypot(q[0] - p[0], q[1] - p[1]) <= LEG_MAX_M + 1e-9 or \
                LEG_MIN_M <= math.dist(p, q)  # fmt: skip
        for n, e, d in pts:
            assert abs(n) <= HALF_SIDE_M and abs(e) <= HALF_SIDE_M and ALT_MIN_M <= -d <= ALT_MAX_M
            assert all(ob.surface(n, e, d)[0] >= CLEARANCE_M for ob in sc.obstacles)
        assert all(abs(ob.north_m) <= HALF_SIDE_M and abs(ob.east_m) <= HALF_SIDE_M for ob in sc.obstacles)
        top = max(-p[2] for p in pts)
        assert all(ob.height_m > top for ob in sc.obstacles if ob.shape == "cylinder")
        assert all(-ob.down_m - ob.radius_m >= 3.0 - 1e-9 for ob in sc.obstacles if ob.shape == "sphere")
        assert sc.duration_s == 3.0 * straight_path_m(sc) / 12.5 + 30.0
        geometry = field_geometry(sc)
        assert geometry == geometry_of_index(i) and sum(ob.name.startswith(geometry) for ob in sc.obstacles) <= 1
        counts[geometry] += 1
        _check_placement(sc, geometry)
        # the start's 50 m run-up along its heading is 10 m clear, but of a start tower; else it heads for waypoint 1
        h = sc.start.heading_rad
        if geometry != "start-tower":
            assert math.isclose(h, math.atan2(wps[0][1] - pts[0][1], wps[0][0] - pts[0][0]))
        run = [(pts[0][0] + f * math.cos(h), pts[0][1] + f * math.sin(h), pts[0][2])
               for f in range(0, int(START_RUN_M) + 1, 5)]  # fmt: skip
        assert all(ob.surface(*p)[0] >= CLEARANCE_M - EPS for ob in sc.obstacles if ob.name != "start-tower"
                   for p in run)  # fmt: skip
    # a third head-on (as issue 7), a third the four hard geometries in turn, a third plain
    assert counts == {"on-leg": 20, "beside-wp-tower": 5, "start-tower": 5, "wp-sphere": 5, "grazing-tower": 5,
                      "plain": 20}  # fmt: skip


def test_the_hard_geometries_are_placed_on_other_seeds_too():
    """The placement rules on 40 hard fields of each of the test and benchmark seeds (10 per geometry)."""
    for seed in (TEST_SEED, 7):
        for i in range(1, 120, 3):
            sc = random_field(seed, i)
            assert field_geometry(sc) == geometry_of_index(i)
            _check_placement(sc, geometry_of_index(i))


def test_an_on_leg_obstacle_sits_on_a_leg():
    sc = random_field(3, 0)
    (ob,) = [o for o in sc.obstacles if o.name.startswith("on-leg")]
    wps = sc.mission.waypoints_ned
    # some leg between waypoints passes through it: a point of the leg inside the obstacle
    inside = any(ob.surface(*(a[k] + f / 50 * (b[k] - a[k]) for k in range(3)))[0] < 0.0
                 for a, b in zip(wps, wps[1:]) for f in range(51))  # fmt: skip
    assert inside


def test_score_names_the_failure_classes():
    sc = random_field(3, 1)
    rows = fly(sc)
    ok = score(sc, rows)
    assert ok.success and ok.failures == ()
    i = next(k for k, r in enumerate(rows) if r.wp_index == 1)
    ob = sc.obstacles[0]
    crash = list(rows)
    crash[i] = rows[i]._replace(north_m=ob.north_m, east_m=ob.east_m,
                                alt_m=1.0 if ob.shape != "sphere" else -ob.down_m)  # fmt: skip
    assert "contact" in score(sc, crash).failures
    crash[i] = crash[i]._replace(alt_m=-2.0)
    assert "ground" in score(sc, crash).failures
    cut = rows[: len(rows) // 3]  # out of time on the way
    assert score(sc, cut).failures[-1] in ("orbit", "trapped")


# one field of each geometry on the test seed: the first of its kind, but for wp-sphere, whose first (field 7)
# orbits over its waypoint (the vertical-miss class the closing note of issue 12 names), so the second
GEOMETRY_FIELDS = {"on-leg": 0, "beside-wp-tower": 1, "start-tower": 4, "wp-sphere": 19, "grazing-tower": 10,
                   "plain": 2}  # fmt: skip


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_each_geometry_is_flown_to_success(geometry: str) -> None:
    sc = random_field(TEST_SEED, GEOMETRY_FIELDS[geometry])
    assert field_geometry(sc) == geometry
    assert check_scenario(sc) == []
    result = score(sc, fly(sc))
    assert result.success, result


def test_a_start_tower_with_no_escape_is_refused_up_front_with_the_reason() -> None:
    """Field 196 of the test seed starts 11.5 m from a tower's surface heading into it: no escape keeps the safety
    layer's margin, the check says so before take-off, naming the obstacle; its best escape reaches 3.3 m into the
    tower, and flown, the field meets it. Field 112 is flagged too (21 m out), but its best escape passes 4.3 m from
    the surface: contact is possible, and flown, it keeps clear."""
    for index, contact, outcome in ((196, True, "the best reaches 3.3 m into a surface: contact is likely"),
                                    (112, False, "the best passes 4.3 m from a surface: contact is possible")):
        sc = random_field(TEST_SEED, index)
        assert field_geometry(sc) == "start-tower"
        (finding,) = [str(f) for f in check_scenario(sc) if str(f).startswith("start:")]
        assert "no escape keeps clear" in finding and finding.endswith(outcome), finding
        assert (fly_and_score(sc).min_clearance_m < 0.0) is contact


def _assert_the_bar(n_fields: int) -> None:
    """Issue 7's bar on fields 0..n-1 of the test seed: >= 90 % for the default guidance, >= 4x the paper form."""
    bench = _bench()
    res = run_sets(TEST_SEED, n_fields, {"default": Gains(), "paper": paper_form()}, jobs=2)
    ok = sum(s.success for s in res["default"])
    ok_paper = sum(s.success for s in res["paper"])
    assert ok >= 0.9 * n_fields, bench.report(res, set(), 1.0)
    assert ok >= 4 * ok_paper, bench.report(res, set(), 1.0)


def test_a_seeded_sample_of_fields_meets_the_bar():
    """30 fields in the default run (seconds; they measured 28/30 and 0/30); the full 300 is ``-m slow`` and
    ``tools/bench_fields.py``."""
    _assert_the_bar(30)


@pytest.mark.slow
def test_300_fields_default_beats_paper_form():
    _assert_the_bar(300)


@pytest.mark.parametrize("index", [6, 61])
def test_a_waypoint_below_the_descent_cone_is_circled_down_to(index: int) -> None:
    """Fields 6 and 61 of seed 7: a waypoint low beside a dome, reached from above after climbing over an obstacle.
    Even the steepest descent (20 deg) would pass over it, 5.4 m and 16-22 m up, pass after pass, until the time
    ran out. Orbiting it while descending (``Gains.descent_orbit``) reaches it, and every other waypoint."""
    from dataclasses import replace

    sc = random_field(7, index)
    assert fly_and_score(sc).success
    off = fly_and_score(replace(sc, gains=replace(sc.gains, descent_orbit=0.0)))
    assert not off.success and off.failures == ("orbit",)
