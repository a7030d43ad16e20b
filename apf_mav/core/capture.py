"""Capture, not near-miss loops: after a pass that did not capture, a straight final toward the waypoint.

A fixed-wing aircraft that misses a waypoint by a few metres and simply pursues it again flies a loop of its
turn radius and arrives on much the same curve: the same miss, every loop (issue 12 measured passes at
5.2-9 m repeated up to eight times). What this module does instead, per waypoint:

* **A pass** is detected when the aircraft came within ``Gains.capture_pass_radii`` acceptance radii of the
  waypoint W without capturing it and is now one acceptance radius farther out than its closest approach.
* **The final.** A run-up point F is chosen ``Gains.capture_final_radii`` turn radii (the bank-limited radius
  at the speed floor; 3 R is a turn diameter plus room to settle) from W, at W's altitude, on the bearing about
  W whose line F -> W, and its continuation one turn radius past W (where the aircraft flies on after
  capturing), keeps the most clearance from every surface, up to half the influence distance; among the clear
  ones, the bearing nearest the aircraft's own bearing from W (the shortest way round). 24 bearings,
  one sample per tenth of the line.
* **Stage 1** flies to F (F is the attraction's goal; the repulsion acts as always). Within one turn radius of F,
  **stage 2** flies the final: the attraction's horizontal direction is the line-following course
  ``chi_line - atan(e_y / R)`` (e_y the cross-track distance, positive right of the line), its magnitude and
  climb toward W kept, no turn-circle hold and no fly-by arc. A new pass in stage 2, or flying on past W along
  the final by an acceptance radius, sets up a new final.

Pure functions of the guidance state: the guidance core calls them every step.
"""

from __future__ import annotations

import math

from .field import Obstacle, min_clearance_m
from .frames import wrap_pi
from .types import Approach, Vector

BEARINGS = 24
SAMPLES = 10


def run_up_point(obstacles: tuple[Obstacle, ...], wp: Vector, own_bearing_rad: float, length_m: float,
                 need_m: float, beyond_m: float = 0.0, bearings: int = BEARINGS) -> Vector:  # fmt: skip
    """A point ``length_m`` from ``wp`` (at its altitude) with a clear straight line back to it.

    Of ``bearings`` bearings about ``wp``, those whose line to ``wp`` (and on past it by ``beyond_m``) clears
    every surface by the most are taken (by at least ``need_m`` when any do); among them, the one nearest
    ``own_bearing_rad``.
    """
    best_key: tuple[float, float] | None = None
    best_pt = wp
    for k in range(bearings):
        ang = own_bearing_rad + k * 2.0 * math.pi / bearings
        cn, ce = math.cos(ang), math.sin(ang)
        clear = math.inf
        for j in range(1, SAMPLES + 1):
            f = length_m * j / SAMPLES
            clear = min(clear, min_clearance_m(obstacles, wp[0] + f * cn, wp[1] + f * ce, wp[2]))
        if beyond_m > 0.0:
            for j in range(1, SAMPLES // 2 + 1):
                f = -beyond_m * j / (SAMPLES // 2)
                clear = min(clear, min_clearance_m(obstacles, wp[0] + f * cn, wp[1] + f * ce, wp[2]))
        off = abs(wrap_pi(ang - own_bearing_rad))
        key = (0.0 if clear >= need_m else -clear, off)
        if best_key is None or key < best_key:
            best_key = key
            best_pt = (wp[0] + length_m * cn, wp[1] + length_m * ce, wp[2])
    return best_pt


class Capture:
    """The pass detector and the final approach for one obstacle set, turn radius and gain set."""

    def __init__(self, obstacles: tuple[Obstacle, ...], turn_radius_m: float, pass_radii: float,
                 final_radii: float, need_m: float) -> None:  # fmt: skip
        self.obstacles = obstacles
        self.r = turn_radius_m
        self.pass_radii = pass_radii
        self.length = final_radii * turn_radius_m
        self.need = need_m

    def update(self, pos: Vector, wp: Vector, radius_m: float, best_m: float, dist_m: float,
               ap: Approach | None) -> Approach | None:  # fmt: skip
        """The approach after this step: None while the waypoint is pursued as usual."""
        if ap is None:
            if best_m <= self.pass_radii * radius_m and dist_m >= best_m + radius_m:
                return Approach(self._final_start(pos, wp), 1, 1, math.inf)
            return None
        if ap.stage == 1:
            if math.dist(pos, ap.run_up_ned) < self.r:
                return Approach(ap.run_up_ned, 2, ap.passes, dist_m)
            return ap
        best = min(ap.best_m, dist_m)
        missed = best <= self.pass_radii * radius_m and dist_m >= best + radius_m
        if missed or self._along_track(pos, ap, wp) > radius_m:  # missed again, or flown past W: a new final
            return Approach(self._final_start(pos, wp), 1, ap.passes + 1, math.inf)
        return ap if best == ap.best_m else ap._replace(best_m=best)

    def _final_start(self, pos: Vector, wp: Vector) -> Vector:
        own = math.atan2(pos[1] - wp[1], pos[0] - wp[0])
        return run_up_point(self.obstacles, wp, own, self.length, self.need, self.r)

    def _along_track(self, pos: Vector, ap: Approach, wp: Vector) -> float:
        """How far past W the aircraft is along the final (negative: still before W)."""
        ln, le = wp[0] - ap.run_up_ned[0], wp[1] - ap.run_up_ned[1]
        length = math.hypot(ln, le)
        if length < 1e-6:
            return 0.0
        return ((pos[0] - wp[0]) * ln + (pos[1] - wp[1]) * le) / length

    def final_direction(self, pos: Vector, ap: Approach, wp: Vector) -> tuple[float, float]:
        """Stage 2's horizontal course toward ``wp`` along the final from the run-up point (unit north, east)."""
        fn, fe = ap.run_up_ned[0], ap.run_up_ned[1]
        ln, le = wp[0] - fn, wp[1] - fe
        length = math.hypot(ln, le)
        if length < 1e-6:
            return 1.0, 0.0
        un, ue = ln / length, le / length
        e_y = -(pos[0] - fn) * ue + (pos[1] - fe) * un  # cross-track, positive right of the line
        chi = math.atan2(ue, un) - math.atan(e_y / self.r)
        return math.cos(chi), math.sin(chi)
