"""Shortest paths with bounded curvature (Dubins 1957): the lower bound a fixed-wing aircraft's path is judged by.

A path of curvature at most 1/R from a pose (north, east, heading) to another is a sequence of
three pieces, turns of radius R (L: left, R: right) and straight lines (S); the shortest one is
one of LSL, RSR, LSR, RSL, RLR, LRL (Dubins, Am. J. Math. 79, 1957). :func:`shortest` tries the six
(formulas in normalised coordinates as in Shkel & Lumelsky, Computational Geometry 20, 2001), and
keeps only those whose pieces, flown out by :func:`endpoint`, really end at the goal pose: a
formula slip cannot pass itself off as a short path.

:func:`lap_lower_bound` is the shortest closed path through waypoints in order that a turn radius
R allows: the headings at the waypoints are free, so it minimises the sum of Dubins lengths over
them (a dynamic programme on a heading grid around the lap, then coordinate refinement to 0.01
deg). Altitude changes add as sqrt(L_h^2 + dz^2) per leg. The benchmark (``tools/bench_flyby.py``)
compares a flown lap against it. Headings are MAVLink's (from north toward east, radians).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

TWO_PI = 2.0 * math.pi
Pose = tuple[float, float, float]  # north_m, east_m, heading_rad
_ENDPOINT_TOL_M = 1e-6


class DubinsPath(NamedTuple):
    word: str  # e.g. "LSR"
    lengths: tuple[float, float, float]  # of the three pieces, metres (a turn's length is R times its angle)

    @property
    def length_m(self) -> float:
        return self.lengths[0] + self.lengths[1] + self.lengths[2]


def _mod(a: float) -> float:
    """``a`` in [0, 2 pi); within 1e-9 rad under 2 pi counts as 0 (a rounding error of -0.0 is no full circle)."""
    m = a % TWO_PI
    return 0.0 if TWO_PI - m < 1e-9 else m


def _words(alpha: float, beta: float, d: float) -> list[tuple[str, float, float, float]]:
    """The six candidates (word, t, p, q) in units of R (turn pieces: angles; S: length / R)."""
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    c_ab = math.cos(alpha - beta)
    out = []
    p_sq = 2.0 + d * d - 2.0 * c_ab + 2.0 * d * (sa - sb)
    if p_sq >= 0.0:
        tmp = math.atan2(cb - ca, d + sa - sb)
        out.append(("LSL", _mod(tmp - alpha), math.sqrt(p_sq), _mod(beta - tmp)))
    p_sq = 2.0 + d * d - 2.0 * c_ab + 2.0 * d * (sb - sa)
    if p_sq >= 0.0:
        tmp = math.atan2(ca - cb, d - sa + sb)
        out.append(("RSR", _mod(alpha - tmp), math.sqrt(p_sq), _mod(tmp - beta)))
    p_sq = -2.0 + d * d + 2.0 * c_ab + 2.0 * d * (sa + sb)
    if p_sq >= 0.0:
        p = math.sqrt(p_sq)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out.append(("LSR", _mod(tmp - alpha), p, _mod(tmp - beta)))
    p_sq = -2.0 + d * d + 2.0 * c_ab - 2.0 * d * (sa + sb)
    if p_sq >= 0.0:
        p = math.sqrt(p_sq)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out.append(("RSL", _mod(alpha - tmp), p, _mod(beta - tmp)))
    c = (6.0 - d * d + 2.0 * c_ab + 2.0 * d * (sa - sb)) / 8.0
    if abs(c) <= 1.0:
        p = _mod(TWO_PI - math.acos(c))
        t = _mod(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2.0)
        out.append(("RLR", t, p, _mod(alpha - beta - t + p)))
    c = (6.0 - d * d + 2.0 * c_ab + 2.0 * d * (sb - sa)) / 8.0
    if abs(c) <= 1.0:
        p = _mod(TWO_PI - math.acos(c))
        t = _mod(-alpha + math.atan2(-ca + cb, d + sa - sb) + p / 2.0)
        out.append(("LRL", t, p, _mod(beta - alpha - t + p)))
    return out


def endpoint(start: Pose, path: DubinsPath, radius_m: float) -> Pose:
    """Where ``path`` flown from ``start`` ends (L turns toward smaller heading, R toward larger)."""
    n, e, h = start
    for kind, length in zip(path.word, path.lengths):
        if kind == "S":
            n, e = n + length * math.cos(h), e + length * math.sin(h)
            continue
        s = 1.0 if kind == "R" else -1.0  # a right turn increases the heading (clockwise seen from above)
        dh = s * length / radius_m
        cn, ce = n - s * radius_m * math.sin(h), e + s * radius_m * math.cos(h)  # the turn's centre
        h2 = h + dh
        n, e, h = cn + s * radius_m * math.sin(h2), ce - s * radius_m * math.cos(h2), h2
    return n, e, _mod(h)


def _heading_in_math_frame(h: float) -> float:
    """Dubins' formulas turn counter-clockwise for L in (x, y); here x = east, y = north makes L a left turn."""
    return _mod(0.5 * math.pi - h)


def shortest(start: Pose, goal: Pose, radius_m: float) -> DubinsPath:
    """The shortest path of curvature <= 1 / ``radius_m`` from ``start`` to ``goal`` (poses in NED, heading)."""
    dx, dy = goal[1] - start[1], goal[0] - start[0]  # x east, y north
    d = math.hypot(dx, dy) / radius_m
    theta = _mod(math.atan2(dy, dx))
    alpha = _mod(_heading_in_math_frame(start[2]) - theta)
    beta = _mod(_heading_in_math_frame(goal[2]) - theta)
    best: DubinsPath | None = None
    for word, t, p, q in _words(alpha, beta, d):
        lengths = (t * radius_m, p * radius_m, q * radius_m)
        path = DubinsPath(word, lengths)
        if best is not None and path.length_m >= best.length_m:
            continue
        n, e, h = endpoint(start, path, radius_m)
        dh = abs((h - goal[2] + math.pi) % TWO_PI - math.pi)
        if math.hypot(n - goal[0], e - goal[1]) < _ENDPOINT_TOL_M * max(1.0, radius_m) and dh < 1e-6:
            best = path
    if best is None:  # cannot happen for a correct implementation: every pose pair has a CSC or CCC path
        raise ArithmeticError(f"no Dubins path found from {start} to {goal}")
    return best


def lap_lower_bound(waypoints: Sequence[tuple[float, float, float]], radius_m: float, closed: bool = True,
                    grid: int = 36) -> tuple[float, tuple[float, ...]]:  # fmt: skip
    """(length, headings at the waypoints) of the shortest path through ``waypoints`` (NED) in order.

    ``closed``: back to the first waypoint (a lap). The horizontal path is the Dubins optimum over the
    headings; each leg's altitude change adds as sqrt(L_h^2 + dz^2).
    """
    n = len(waypoints)
    if n < 2:
        return 0.0, ()
    legs = n if closed else n - 1

    def leg(i: int, hi: float, hj: float) -> float:
        a, b = waypoints[i], waypoints[(i + 1) % n]
        lh = shortest((a[0], a[1], hi), (b[0], b[1], hj), radius_m).length_m
        return math.hypot(lh, b[2] - a[2])

    def total(hs: Sequence[float]) -> float:
        return sum(leg(i, hs[i], hs[(i + 1) % n]) for i in range(legs))

    grid_h = [TWO_PI * k / grid for k in range(grid)]
    best_cost, best_hs = math.inf, tuple(0.0 for _ in range(n))
    starts = grid_h if closed else [None]
    for h0 in starts:
        first = [h0] if h0 is not None else grid_h
        cost = {h: 0.0 for h in first}
        back: list[dict[float, float]] = []
        for i in range(n - 1):
            nxt: dict[float, float] = {}
            arg: dict[float, float] = {}
            for hj in grid_h:
                c, a = min((cost[hi] + leg(i, hi, hj), hi) for hi in cost)
                nxt[hj], arg[hj] = c, a
            back.append(arg)
            cost = nxt
        if closed:
            last_cost = {h: c + leg(n - 1, h, h0) for h, c in cost.items()}  # type: ignore[arg-type]
        else:
            last_cost = cost
        h_last = min(last_cost, key=last_cost.__getitem__)
        if last_cost[h_last] < best_cost:
            hs = [h_last]
            for arg in reversed(back):
                hs.append(arg[hs[-1]])
            best_cost, best_hs = last_cost[h_last], tuple(reversed(hs))
    hs = list(best_hs)
    step = TWO_PI / grid
    while step > math.radians(0.01):  # coordinate refinement around the grid optimum
        improved = True
        while improved:
            improved = False
            for i in range(n):
                for delta in (-step, step):
                    trial = hs.copy()
                    trial[i] = _mod(hs[i] + delta)
                    c = total(trial)
                    if c < best_cost - 1e-9:
                        best_cost, hs, improved = c, trial, True
        step /= 2.0
    return best_cost, tuple(hs)
