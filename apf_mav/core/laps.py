"""A flown lap against the shortest path the airframe can fly (the fly-by benchmark's and tests' measure).

A lap is a closed loop of a mission, from waypoint ``a`` to waypoint ``b`` at the same place
(the figure-eight flown twice: wp 0 -> wp 4, wp 3 -> wp 7). It starts when ``a`` is passed (the
active waypoint index goes past it) and ends when ``b`` is. Its lower bound is the shortest closed
path through waypoints ``a .. b-1`` with curvature at most g tan(bank_max) / v^2 at the lap's
slowest leg speed (:func:`apf_mav.core.dubins.lap_lower_bound`); its time bound is that length at
the fastest leg speed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from .airframe import Airframe
from .dubins import lap_lower_bound
from .law import turn_radius_m
from .mission import Mission
from .types import TrajectoryRow

SETTLE_S = 10.0  # the lap's mean speed leaves out its first seconds (a speed change settling)


class Lap(NamedTuple):
    first_wp: int
    last_wp: int
    cruise_mps: float  # the fastest leg speed of the lap
    path_m: float
    time_s: float
    bound_m: float
    closest_m: tuple[float, ...]  # 3D closest approach to waypoints first_wp + 1 .. last_wp
    mean_speed_mps: float  # airspeed, after the first SETTLE_S
    alt_below_lowest_wp_m: float  # the most the aircraft was below the mission's lowest waypoint, from the lap on

    @property
    def path_ratio(self) -> float:
        return self.path_m / self.bound_m

    @property
    def time_ratio(self) -> float:
        return self.time_s / (self.bound_m / self.cruise_mps)


def lap(rows: Sequence[TrajectoryRow], mission: Mission, airframe: Airframe, first_wp: int, last_wp: int) -> Lap:
    """The lap ``first_wp`` -> ``last_wp`` of a flight (rows carry the active waypoint index)."""
    a, b = first_wp, last_wp
    wps = mission.waypoints_ned
    if not (0 <= a < b < len(wps)) or math.dist(wps[a], wps[b]) > 1e-6:
        raise ValueError(f"waypoints {a} and {b} do not close a lap")
    speeds = [mission.speed_mps(k) or airframe.speed_cruise_mps or airframe.speed_min_mps for k in range(a + 1, b + 1)]
    i0 = next((i for i, r in enumerate(rows) if r.wp_index > a), None)
    if i0 is None:
        raise ValueError(f"waypoint {a} was never passed")
    i1 = next((i for i, r in enumerate(rows) if r.wp_index > b), len(rows) - 1)
    seg = rows[i0 : i1 + 1]
    path = sum(math.dist((p.north_m, p.east_m, p.alt_m), (q.north_m, q.east_m, q.alt_m)) for p, q in zip(seg, seg[1:]))
    radius = turn_radius_m(airframe, min(speeds))
    bound, _ = lap_lower_bound(list(wps[a:b]), radius, closed=True)
    settled = [r.speed_mps for r in seg if r.t_s > seg[0].t_s + SETTLE_S]
    closest = []
    for k in range(a + 1, b + 1):
        n, e, d = wps[k]
        dists = [math.dist((r.north_m, r.east_m, r.alt_m), (n, e, -d)) for r in rows if r.wp_index == k]
        closest.append(min(dists) if dists else math.inf)
    lowest = min(-d for _, _, d in wps)
    return Lap(a, b, max(speeds), path, seg[-1].t_s - seg[0].t_s, bound, tuple(closest),
               sum(settled) / len(settled) if settled else math.nan,
               max(0.0, lowest - min(r.alt_m for r in rows[i0:])))  # fmt: skip
