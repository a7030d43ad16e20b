"""Fixed-wing feasibility check before flight: warn when a mission cannot be flown at the minimum turn radius.

A fixed-wing aircraft cannot stop or turn on the spot: at the speed floor
V_min + margin and the bank limit it turns on a circle of radius
r = v^2 / (g tan(phi_max)) (about 30 m for the Aerosonde at 13 m/s). What this checks,
for the start and each waypoint:

* **inside**: a waypoint (or the start) inside an obstacle, or below ground;
* **below floor**: a waypoint under the guidance's altitude floor (``Gains.ground_floor_m``),
  which the guidance will not descend to;
* **no final**: no straight final of one turn diameter (2 r) toward the waypoint, at its altitude, and on
  past it by one turn radius (where the aircraft flies on after capturing it), keeps the safety layer's
  clearance (``guard_margin_m`` plus half a prediction step) from every surface, on any of 24 bearings:
  the guidance's capture (:mod:`apf_mav.core.capture`) has no approach that works (a waypoint in a pocket
  between surfaces, or closer to one than the margin);
* **start**: from the start (its heading, the speed floor or the given speed, wings level), no escape of
  the safety layer (:mod:`apf_mav.core.guard`: straight on, full bank either way, full climb, full
  descent, a climbing turn either way, each held for its horizon) keeps the safety layer's margin from every
  surface. The finding gives the best escape's predicted closest approach: into a surface, contact is likely;
  short of one, possible. Of the 13 such starts in seeds 7 and 11 of the benchmark, the 6 predicted into a surface
  (by 0.4-3.9 m) flew into it but one (0.2 m clear), and the 7 predicted short of one (0.6-4.3 m) did not.

The check is conservative in one direction only: a warning means the mission as typed
is very likely unflyable; no warning does not prove it flyable (the guidance still has
to find the way). Each finding is one line naming the waypoint and the obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .airframe import Airframe
from .field import Obstacle, obstacle_params, surface_distance
from .frames import alt_from_down
from .gains import Gains
from .guard import Guard
from .law import turn_radius_m
from .mission import Mission
from .types import VehicleEstimate

Point = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Finding:
    """One feasibility warning: where (``"waypoint 2"``, ``"start"``) and what, in one line."""

    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.where}: {self.message}"


def _nearest(obstacles: tuple[Obstacle, ...], p: Point) -> tuple[float, Obstacle | None]:
    best, which = math.inf, None
    for ob in obstacles:
        d = ob.surface(*p)[0]
        if d < best:
            best, which = d, ob
    return best, which


def _ray_clearance(obstacles: tuple[Obstacle, ...], p: Point, u: Point, length_m: float,
                   need_m: float) -> tuple[float, Obstacle | None]:  # fmt: skip
    """The smallest surface distance along the segment p + s u (0 <= s <= length) and its obstacle, stepping by
    what the distance allows (it is 1-Lipschitz); stops early once under ``need_m``."""
    s, best, which = 0.0, math.inf, None
    while s <= length_m:
        q = (p[0] + s * u[0], p[1] + s * u[1], p[2] + s * u[2])
        d, ob = _nearest(obstacles, q)
        if d < best:
            best, which = d, ob
        if d < need_m:
            break
        s += max(d - need_m, 0.25)
    return best, which


def _no_final(obstacles: tuple[Obstacle, ...], wp: Point, r: float, need_m: float) -> tuple[float, Obstacle] | None:
    """(best clearance, the obstacle that limits it) when no final of 2 r plus r past ``wp`` is clear by ``need_m``
    on any of 24 bearings; None when one is."""
    best, limit = -math.inf, None
    for k in range(24):
        ang = k * math.pi / 12.0
        u = (math.cos(ang), math.sin(ang), 0.0)
        start = (wp[0] + 2.0 * r * u[0], wp[1] + 2.0 * r * u[1], wp[2])
        clear, ob = _ray_clearance(obstacles, start, (-u[0], -u[1], 0.0), 3.0 * r, need_m)
        if clear >= need_m:
            return None
        if clear > best:
            best, limit = clear, ob
    assert limit is not None
    return best, limit


def _name(ob: Obstacle) -> str:
    return ob.name or ob.shape


def check(
    airframe: Airframe,
    gains: Gains,
    mission: Mission,
    obstacles: tuple[Obstacle, ...],
    start: Point | None = None,
    start_heading_rad: float | None = None,
    start_speed_mps: float | None = None,
) -> list[Finding]:
    """Feasibility findings for a mission (empty when nothing is wrong); see the module docs."""
    r = turn_radius_m(airframe, airframe.speed_min_mps + gains.speed_margin_mps)
    g_guard = gains if gains.guard_horizon_s > 0.0 else replace(gains, guard_horizon_s=Gains().guard_horizon_s)
    guard = Guard(airframe, g_guard, obstacle_params(obstacles))
    need = guard.threshold_m(airframe.speed_min_mps + gains.speed_margin_mps)
    out: list[Finding] = []
    wps = mission.waypoints_ned
    changes = [i for i, v in enumerate(mission.speeds_mps or ()) if v is not None]
    if changes and airframe.speed_cruise_mps is None:
        out.append(Finding(f"waypoint {changes[0]}", f"a speed change (DO_CHANGE_SPEED) is not flown: airframe "
                           f"{airframe.name!r} has no speed_cruise_mps (its speed follows the field)"))  # fmt: skip
    for i, wp in enumerate(wps):
        where = f"waypoint {i}"
        alt = alt_from_down(wp[2])
        if alt < 0.0:
            out.append(Finding(where, f"below ground (altitude {alt:.1f} m)"))
        elif gains.ground_floor_m > 0.0 and alt < gains.ground_floor_m:
            out.append(Finding(where, f"altitude {alt:.1f} m is under the guidance floor {gains.ground_floor_m:g} m"))
        d, ob = _nearest(obstacles, wp)
        if ob is not None and d <= 0.0:
            out.append(Finding(where, f"inside obstacle {_name(ob)!r} ({-d:.1f} m deep)"))
            continue
        if ob is None or d >= 3.0 * r:
            continue
        no_final = _no_final(obstacles, wp, r, need)
        if no_final is not None:
            clear, what = no_final
            out.append(Finding(where, f"{d:.1f} m from obstacle {_name(ob)!r}: no straight final of {2 * r:.0f} m "
                               f"(one turn diameter) and {r:.0f} m on past it keeps {need:.1f} m from the surfaces "
                               f"on any bearing (the best passes {clear:.1f} m from {_name(what)!r})"))  # fmt: skip
    if start is not None and start_heading_rad is not None:
        d, ob = _nearest(obstacles, start)
        if ob is not None and d <= 0.0:
            out.append(Finding("start", f"inside obstacle {_name(ob)!r}"))
        elif ob is not None and d < guard.reach_m(airframe.speed_max_mps):
            v = start_speed_mps if start_speed_mps is not None else airframe.speed_min_mps + gains.speed_margin_mps
            est = VehicleEstimate(0.0, *start, start_heading_rad, v, 0.0, 0.0)
            f0 = [surface_distance(p, *start) for p in guard.params]
            if not guard.has_escape(est, f0):
                best = guard.best_passing_m(est)
                outcome = (f"the best reaches {-best:.1f} m into a surface: contact is likely" if best < 0.0 else
                           f"the best passes {best:.1f} m from a surface: contact is possible")  # fmt: skip
                out.append(Finding("start", f"no escape keeps clear: {d:.1f} m from obstacle {_name(ob)!r}, "
                                   f"straight on, full bank either way, full climb and descent and the climbing turns "
                                   f"all come within {guard.threshold_m(v):.1f} m (the safety layer's margin) of a "
                                   f"surface within {guard.n * guard.dt:g} s; {outcome}"))  # fmt: skip
    return out
