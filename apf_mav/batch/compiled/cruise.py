"""An airframe with a cruise speed in the compiled guidance step: the fly-by turn of :mod:`apf_mav.core.flyby` and
the cruise velocity of :meth:`apf_mav.core.guidance.Guidance._cruise_velocity`, their arithmetic in the core's
order (``tests/test_compiled.py`` holds them equal)."""

from __future__ import annotations

import math
from typing import Any

from ...core.flyby import ARC_BAND, ARC_GAIN, MIN_TURN_RAD, PAST_W_RAD
from .common import GRAV, TAN_BANK, TWO_PI, V_FLOOR, jit, wrap


@jit
def _arc_to_w(s: float, theta: float, theta_w: float) -> float:
    return (s * (theta_w - theta) + math.pi) % TWO_PI - math.pi


@jit
def fly_by(n: float, e: float, speed: float, fn: float, fe: float, wn: float, we: float, nn: float, ne: float,
           radius: float, lead: float) -> tuple[bool, float, float, float]:  # fmt: skip
    """core.flyby.fly_by at (``n``, ``e``) for the leg from (``fn``, ``fe``) through the waypoint (``wn``, ``we``)
    to the next (``nn``, ``ne``): (whether it turns, the direction north and east, the turn rate)."""
    # turn_circle
    ain, aie = wn - fn, we - fe
    aon, aoe = nn - wn, ne - we
    lin, lout = math.hypot(ain, aie), math.hypot(aon, aoe)
    if lin < 1e-6 or lout < 1e-6:
        return False, 0.0, 0.0, 0.0
    uin, uie, uon, uoe = ain / lin, aie / lin, aon / lout, aoe / lout
    delta = math.atan2(uin * uoe - uie * uon, uin * uon + uie * uoe)
    if abs(delta) < MIN_TURN_RAD:
        return False, 0.0, 0.0, 0.0
    s = 1 if delta > 0.0 else -1
    hn, he = uin + uon, uie + uoe
    hl = math.hypot(hn, he)
    if hl < 1e-9:  # a reversal: the heading at W is across the leg, toward the turn
        hn, he, hl = -uie * s, uin * s, 1.0
    hn, he = hn / hl, he / hl
    cn, ce = wn - he * s * radius, we + hn * s * radius
    # fly_by
    rn, re = n - cn, e - ce
    dist = math.hypot(rn, re)
    if dist < 0.5 * radius:
        return False, 0.0, 0.0, 0.0
    theta_p = math.atan2(re, rn)
    theta_w = math.atan2(we - ce, wn - cn)
    if dist > radius * (1.0 + ARC_BAND):
        theta_t = theta_p + s * math.acos(radius / dist)
        if _arc_to_w(s, theta_t, theta_w) < 0.0:
            return False, 0.0, 0.0, 0.0
        tn, te = cn + radius * math.cos(theta_t), ce + radius * math.sin(theta_t)
        to_t = math.hypot(tn - n, te - e)
        if to_t > lead and to_t > 1e-6:
            return True, (tn - n) / to_t, (te - e) / to_t, 0.0
    elif _arc_to_w(s, theta_p, theta_w) < -PAST_W_RAD:
        return False, 0.0, 0.0, 0.0
    chi = theta_p + s * (0.5 * math.pi + math.atan(ARC_GAIN * (dist - radius) / radius))
    return True, math.cos(chi), math.sin(chi), s * speed / radius


@jit
def cruise_velocity(p: Any, m: int, n: float, e: float, psi: float, tas: float, r_n: float, r_e: float, r_d: float,
                    att_n: float, att_e: float, att_d: float, v_leg: float, gn: float, ge: float, pursuit: bool,
                    radius: float) -> tuple[float, float, float, float]:  # fmt: skip
    """Guidance._cruise_velocity: U (north, east, down) and the speed command."""
    r_mag = math.sqrt(r_n * r_n + r_e * r_e + r_d * r_d)
    if r_mag < 1e-9:
        r_n, r_e, r_d = att_n, att_e, att_d
        r_mag = math.sqrt(att_n * att_n + att_e * att_e + att_d * att_d)
        if r_mag < 1e-9:
            return 0.0, 0.0, 0.0, v_leg
    v = v_leg
    floor = p[V_FLOOR]
    if m:
        a_mag = math.sqrt(att_n * att_n + att_e * att_e + att_d * att_d)
        if a_mag > 1e-9 and r_mag < a_mag:
            v = floor + (v - floor) * r_mag / a_mag
    if pursuit:
        dn, de = gn - n, ge - e
        d = math.hypot(dn, de)
        s = abs(math.sin(wrap(math.atan2(de, dn) - psi)))
        if s > 0.05 and d > 2.0 * radius:
            v_turn = math.sqrt(p[GRAV] * p[TAN_BANK] * d / (2.0 * s)) / tas
            v = min(v, v_turn)
    v = max(v, floor)
    k = v / r_mag
    return r_n * k, r_e * k, r_d * k, v
