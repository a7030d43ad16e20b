"""Issue 13: the position rate measured on the vehicle's clock, and the streams asked for again when it falls."""

from __future__ import annotations

import pytest

from apf_mav.drivers.streams import MAX_TRIES, WINDOW_S, StreamWatch
from apf_mav.mavlink.messages import LocalPositionNed


def _pos(t: float, sysid: int = 1) -> tuple[float, LocalPositionNed]:
    return (0.0, LocalPositionNed(t, 0.0, 0.0, -50.0, 15.0, 0.0, 0.0, sysid))


def test_a_fall_to_4_hz_is_asked_back_once_a_window():
    w = StreamWatch(25.0)
    t, asks = 0.0, []
    while t < 4.0:  # 25 Hz: fine
        asks.append(w.update([_pos(t)], LocalPositionNed, 1))
        t += 0.04
    assert not any(asks) and w.measured_hz == pytest.approx(25.0, rel=0.02)
    asks = []
    while t < 12.0:  # a station's REQUEST_DATA_STREAM(all, 4 Hz): 4 Hz from now on
        t += 0.25
        asks.append((t, w.update([_pos(t)], LocalPositionNed, 1)))
    times = [t for t, ask in asks if ask]
    assert len(times) == MAX_TRIES and all(b - a >= WINDOW_S for a, b in zip(times, times[1:]))
    assert w.requests == MAX_TRIES and w.measured_hz == pytest.approx(4.0, rel=0.02)  # then it stops asking
    while t < 16.0:  # the rate comes back, and falls again: it asks again
        t += 0.04
        w.update([_pos(t)], LocalPositionNed, 1)
    assert w.tries == 0
    while t < 20.0:
        t += 0.25
        w.update([_pos(t)], LocalPositionNed, 1)
    assert MAX_TRIES < w.requests <= 2 * MAX_TRIES


def test_other_vehicles_and_a_clock_that_jumps_back_do_not_count():
    w = StreamWatch(25.0)
    for k in range(100):
        w.update([_pos(k * 0.04), _pos(k * 0.04, sysid=2), _pos(k * 0.04 + 0.02, sysid=2)], LocalPositionNed, 1)
    assert w.measured_hz == pytest.approx(25.0, rel=0.02)
    w.update([_pos(0.0)], LocalPositionNed, 1)  # a reboot: measured afresh
    assert w.measured_hz is None
