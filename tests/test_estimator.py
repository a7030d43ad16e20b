import math

import pytest

from apf_mav.core.estimator import Estimator
from apf_mav.core.types import VehicleEstimate


def circle(t: float, v: float = 15.0, r: float = 60.0):  # a 15 m/s turn of radius 60 m, climbing 1 m/s
    w = v / r
    pos = (r * math.sin(w * t), r * (1 - math.cos(w * t)), -50.0 - t)
    vel = (v * math.cos(w * t), v * math.sin(w * t), -1.0)
    return pos, vel


def test_tracks_a_turn_and_predicts_across_a_gap():
    est = Estimator()
    for k in range(250):
        t = 0.04 * k
        assert est.update(t, *circle(t))
    pos, _ = est.state_at(9.96)
    assert math.dist(pos, circle(9.96)[0]) < 0.05
    # 0.5 s without telemetry: the constant-velocity prediction misses the turn by a t^2 / 2 = 0.47 m
    pos, _ = est.state_at(9.96 + 0.5)
    assert math.dist(pos, circle(10.46)[0]) < 0.8


def test_a_50_m_glitch_for_2_s_is_refused():
    est = Estimator()
    worst = 0.0
    for k in range(750):
        t = 0.04 * k
        pos, vel = circle(t)
        if 10.0 <= t < 12.0:
            pos = (pos[0] + 50.0, pos[1], pos[2])
        est.update(t, pos, vel)
        worst = max(worst, math.dist(est.state_at(t)[0], circle(t)[0]))
    assert est.rejected == 50
    assert est.resets == 0
    assert worst < 3.0  # the estimate never followed the jump


def test_a_lasting_jump_is_believed_after_the_reset_time():
    est = Estimator()
    for k in range(500):
        t = 0.04 * k
        pos, vel = circle(t)
        if t >= 10.0:
            pos = (pos[0] + 50.0, pos[1], pos[2])
        est.update(t, pos, vel)
    assert est.resets == 1
    assert math.dist(est.state_at(19.96)[0], (circle(19.96)[0][0] + 50.0, *circle(19.96)[0][1:])) < 0.5


def test_apply_replaces_position_and_gamma_only():
    est = Estimator()
    for k in range(50):
        t = 0.04 * k
        est.update(t, *circle(t))
    m = VehicleEstimate(1.96, 0.0, 0.0, 0.0, 0.7, 15.2, 0.0, 0.3)
    out = est.apply(m, 1.97)  # a moment after the fix: the filter's prediction
    assert (out.heading_rad, out.airspeed_mps, out.bank_rad) == (0.7, 15.2, 0.3)
    assert out.gamma_rad == pytest.approx(math.atan2(1.0, 15.0), abs=2e-3)
    assert math.dist((out.north_m, out.east_m, out.down_m), circle(1.97)[0]) < 0.05


def test_non_finite_fix_is_refused():
    est = Estimator()
    est.update(0.0, (0.0, 0.0, -10.0), (10.0, 0.0, 0.0))
    assert not est.update(0.04, (math.nan, 0.0, -10.0), (10.0, 0.0, 0.0))
    assert all(math.isfinite(x) for x in est.state_at(0.04)[0])


def test_an_accepted_fix_passes_through_and_a_refused_one_is_predicted():
    est = Estimator()
    for k in range(50):
        t = 0.04 * k
        est.update(t, *circle(t))
    m = VehicleEstimate(1.96, *circle(1.96)[0], 0.7, 15.2, 0.0, 0.3)
    assert est.apply(m) == m  # no second filtering of the autopilot's own estimate
    t = 2.0
    pos, vel = circle(t)
    assert not est.update(t, (pos[0] + 50.0, pos[1], pos[2]), vel)
    glitched = VehicleEstimate(t, pos[0] + 50.0, pos[1], pos[2], 0.7, 15.2, 0.0, 0.3)
    out = est.apply(glitched)
    assert math.dist((out.north_m, out.east_m, out.down_m), pos) < 0.1


def test_the_closed_form_axes_filter_is_filterpys_filter():
    """The default backend against filterpy's 6-state KalmanFilter: same decisions, same states."""
    import random

    rnd = random.Random(3)
    fast, ref = Estimator(), Estimator(backend="filterpy")
    t = 0.0
    for k in range(1500):
        t += 0.04 if k % 97 else 0.7  # now and then a gap
        pos, vel = circle(t)
        pos = tuple(p + rnd.gauss(0.0, 0.2) for p in pos)
        if 20.0 <= t < 22.0:
            pos = (pos[0] + 50.0, pos[1], pos[2])  # a glitch
        if 40.0 <= t:
            pos = (pos[0], pos[1] - 80.0, pos[2])  # a lasting jump: both reset
        assert fast.update(t, pos, vel) == ref.update(t, pos, vel)
        (p1, v1), (p2, v2) = fast.state_at(t + 0.02), ref.state_at(t + 0.02)
        assert math.dist(p1, p2) < 1e-9 and math.dist(v1, v2) < 1e-9
    assert (fast.rejected, fast.resets) == (ref.rejected, ref.resets)
    assert fast.rejected > 50 and fast.resets == 1


def test_the_default_backend_imports_no_scipy():
    import subprocess
    import sys

    code = ("import sys; from apf_mav.core.estimator import Estimator; e = Estimator();"
            " e.update(0, (0, 0, 0), (1, 0, 0));"
            " print('scipy' in sys.modules or 'filterpy' in sys.modules)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout.strip()
    assert out == "False"
