"""The random-field generator of issue 7, the per-field score, and the 300-field bar."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest
from random_fields import (
    ALT_MAX_M,
    ALT_MIN_M,
    CLEARANCE_M,
    HALF_SIDE_M,
    LEG_MAX_M,
    LEG_MIN_M,
    random_field,
    run_sets,
    score,
    straight_path_m,
)

from apf_mav.core.gains import Gains, paper_form
from apf_mav.drivers.sim import fly

ROOT = Path(__file__).resolve().parent.parent
TEST_SEED = 11  # the benchmark's own default seed is 7; other seeds are for tools/bench_fields.py --seed


def _bench():
    spec = importlib.util.spec_from_file_location("bench_fields", ROOT / "tools" / "bench_fields.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fields_are_reproducible_and_follow_the_recipe():
    assert random_field(3, 5) == random_field(3, 5)
    assert random_field(3, 5) != random_field(3, 6)
    on_leg = 0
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
        top = max(-p[2] for p in pts)
        assert all(ob.height_m > top for ob in sc.obstacles if ob.shape == "cylinder")
        assert all(-ob.down_m - ob.radius_m >= 3.0 - 1e-9 for ob in sc.obstacles if ob.shape == "sphere")
        assert sc.duration_s == 3.0 * straight_path_m(sc) / 12.5 + 30.0
        on_leg += any(ob.name.startswith("on-leg") for ob in sc.obstacles)
    assert on_leg == 20  # a third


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
