"""Fly-by turns: through a waypoint at speed, on the way to the next, without the overshoot loop.

Pursuing one waypoint at a time, a fixed-wing aircraft passes the waypoint pointing along the leg
it arrived on and only then turns toward the next one, on a circle of its turn radius BEYOND the
waypoint: at a sharp corner, an overshoot loop. A fly-by turn starts before the waypoint. The path
(horizontal, NED metres) is the circle of radius R through the waypoint W whose tangent there
bisects the corner between the leg flown (from the leg's start A) and the next leg (to N):

    u_in = (W - A) / |W - A|,  u_out = (N - W) / |N - W|,  the corner turns by delta (right if > 0)
    h = (u_in + u_out) / |u_in + u_out|        the heading at W
    C = W + R n                                 n: h's unit normal toward the turn

It is the shape of the shortest path through W that a turn radius R allows. The aircraft flies
straight to the circle's tangent point T on its turning side, then along the arc to W:

* **approach** (more than a bank lag before T, and more than ``ARC_BAND`` R outside the circle): the
  attraction points at T;
* **arc**: the attraction points along the circle's vector field: the tangent heading, turned toward
  the circle by atan(k (D - R) / R) (D the distance from C), with the turn rate v / R fed forward
  to the command law, so a tracked arc needs no heading error.

Only the attraction's horizontal direction changes: its magnitude, the climb toward W's altitude
and the repulsion of eq. (15) are as they were. A corner under ``MIN_TURN_RAD``, a leg with no
next waypoint, an aircraft inside the circle or on the wrong side of it: W is pursued as before.
Pure geometry, no state: the guidance core recomputes it every step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

Vector = tuple[float, float, float]

MIN_TURN_RAD = math.radians(10.0)
ARC_BAND = 0.25  # within this fraction of R outside the circle, the arc's vector field flies it
PAST_W_RAD = math.radians(60.0)  # the arc is followed this far past W: the waypoint counts once it is passed
ARC_GAIN = 2.0  # k: how hard the arc's vector field pulls back to the circle
TWO_PI = 2.0 * math.pi


class FlyBy(NamedTuple):
    """The attraction's horizontal direction (unit north, east) and the turn rate to feed forward."""

    dir_n: float
    dir_e: float
    turn_rate_rps: float  # 0 on the approach; +-v / R on the arc (positive: turning right)


def turn_circle(leg_from: Vector, wp: Vector, nxt: Vector, radius_m: float) -> tuple[float, float, int] | None:
    """(centre north, centre east, sense +1 right / -1 left) of the fly-by circle of ``wp``, or None."""
    ain, aie = wp[0] - leg_from[0], wp[1] - leg_from[1]
    aon, aoe = nxt[0] - wp[0], nxt[1] - wp[1]
    lin, lout = math.hypot(ain, aie), math.hypot(aon, aoe)
    if lin < 1e-6 or lout < 1e-6:
        return None
    uin, uie, uon, uoe = ain / lin, aie / lin, aon / lout, aoe / lout
    delta = math.atan2(uin * uoe - uie * uon, uin * uon + uie * uoe)
    if abs(delta) < MIN_TURN_RAD:
        return None
    s = 1 if delta > 0.0 else -1
    hn, he = uin + uon, uie + uoe
    hl = math.hypot(hn, he)
    if hl < 1e-9:  # a reversal: the heading at W is across the leg, toward the turn
        hn, he, hl = -uie * s, uin * s, 1.0
    hn, he = hn / hl, he / hl
    return wp[0] - he * s * radius_m, wp[1] + hn * s * radius_m, s


def fly_by(pos: Vector, speed_mps: float, leg_from: Vector, wp: Vector, nxt: Vector, radius_m: float,
           lead_m: float) -> FlyBy | None:  # fmt: skip
    """The fly-by turn's guidance at ``pos`` (None: pursue ``wp`` as before).

    ``lead_m``: how far before the tangent point the arc is taken up (the distance flown in the
    bank's lag, so the turn starts on time).
    """
    circle = turn_circle(leg_from, wp, nxt, radius_m)
    if circle is None:
        return None
    cn, ce, s = circle
    rn, re = pos[0] - cn, pos[1] - ce
    dist = math.hypot(rn, re)
    if dist < 0.5 * radius_m:
        return None
    theta_p = math.atan2(re, rn)
    theta_w = math.atan2(wp[1] - ce, wp[0] - cn)
    if dist > radius_m * (1.0 + ARC_BAND):
        theta_t = theta_p + s * math.acos(radius_m / dist)
        if _arc_to_w(s, theta_t, theta_w) < 0.0:
            return None  # the tangent enters beyond W: the aircraft is past the corner, or on its far side
        tn, te = cn + radius_m * math.cos(theta_t), ce + radius_m * math.sin(theta_t)
        to_t = math.hypot(tn - pos[0], te - pos[1])
        if to_t > lead_m and to_t > 1e-6:
            return FlyBy((tn - pos[0]) / to_t, (te - pos[1]) / to_t, 0.0)
    elif _arc_to_w(s, theta_p, theta_w) < -PAST_W_RAD:
        return None  # on the circle, well past W (the sequencing switches within a step of passing it)
    chi = theta_p + s * (0.5 * math.pi + math.atan(ARC_GAIN * (dist - radius_m) / radius_m))
    return FlyBy(math.cos(chi), math.sin(chi), s * speed_mps / radius_m)


def _arc_to_w(s: int, theta: float, theta_w: float) -> float:
    """The angle still to turn from ``theta`` to W's on the circle, in (-pi, pi] (negative: past W)."""
    return (s * (theta_w - theta) + math.pi) % TWO_PI - math.pi
