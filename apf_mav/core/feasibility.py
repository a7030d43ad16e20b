"""Fixed-wing feasibility check before flight: warn when a mission cannot be flown at the minimum turn radius.

A fixed-wing aircraft cannot stop or turn on the spot: at the speed floor
V_min + margin and the bank limit it turns on a circle of radius
r = v^2 / (g tan(phi_max)) (about 30 m for the Aerosonde at 13 m/s). What this checks,
for the start and each waypoint, with the neighbours that fix the direction of arrival:

* **inside**: a waypoint (or the start) inside an obstacle, or below ground;
* **below floor**: a waypoint under the guidance's altitude floor (``Gains.ground_floor_m``),
  which the guidance will not descend to;
* **no room to turn**: the aircraft arrives along the leg from the previous point and,
  before it has flown one turn radius past the waypoint, that straight line meets a
  surface: there is no room to turn away (a waypoint in front of a wall, closer to it
  than the radius allows);
* **start**: the first turn radius straight ahead of the start meets a surface.

The check is conservative in one direction only: a warning means the mission as typed
is very likely unflyable; no warning does not prove it flyable (the guidance still has
to find the way). Each finding is one line naming the waypoint and the obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .airframe import Airframe
from .field import Obstacle
from .frames import alt_from_down
from .gains import Gains
from .law import turn_radius_m
from .mission import Mission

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


def _first_hit(obstacles: tuple[Obstacle, ...], p: Point, u: Point, length_m: float) -> tuple[float, Obstacle] | None:
    """Distance along the ray p + s u (0 < s <= length) at which it first touches a surface, by 1 m steps."""
    steps = max(1, int(math.ceil(length_m)))
    for k in range(1, steps + 1):
        s = length_m * k / steps
        q = (p[0] + s * u[0], p[1] + s * u[1], p[2] + s * u[2])
        d, ob = _nearest(obstacles, q)
        if ob is not None and d <= 0.0:
            return s, ob
    return None


def _name(ob: Obstacle) -> str:
    return ob.name or ob.shape


def check(
    airframe: Airframe,
    gains: Gains,
    mission: Mission,
    obstacles: tuple[Obstacle, ...],
    start: Point | None = None,
    start_heading_rad: float | None = None,
) -> list[Finding]:
    """Feasibility findings for a mission (empty when nothing is wrong); see the module docs."""
    r = turn_radius_m(airframe, airframe.speed_min_mps + gains.speed_margin_mps)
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
        prev = wps[i - 1] if i > 0 else start
        if prev is None or ob is None or d >= r:
            continue
        leg = (wp[0] - prev[0], wp[1] - prev[1], wp[2] - prev[2])
        length = math.sqrt(sum(x * x for x in leg))
        if length < 1e-6:
            continue
        u = (leg[0] / length, leg[1] / length, leg[2] / length)
        hit = _first_hit(obstacles, wp, u, r)
        if hit is not None:
            s, what = hit
            out.append(Finding(
                where,
                f"{d:.1f} m from obstacle {_name(what)!r}: arriving from the previous point the aircraft meets it "
                f"{s:.0f} m past the waypoint, inside the minimum turn radius {r:.0f} m",
            ))  # fmt: skip
    if start is not None and start_heading_rad is not None:
        d, ob = _nearest(obstacles, start)
        if ob is not None and d <= 0.0:
            out.append(Finding("start", f"inside obstacle {_name(ob)!r}"))
        else:
            u = (math.cos(start_heading_rad), math.sin(start_heading_rad), 0.0)
            hit = _first_hit(obstacles, start, u, r)
            if hit is not None:
                what = f"heading into obstacle {_name(hit[1])!r} {hit[0]:.0f} m ahead"
                out.append(Finding("start", f"{what}, inside the turn radius {r:.0f} m"))
    return out
