"""Seeded random encounters of two and three aircraft (issue 14), shared by the tests and ``tools/bench_encounters.py``.

An encounter (:func:`encounter`) is a :class:`~apf_mav.formats.fleet.Fleet` drawn from a seeded
:class:`random.Random` (stdlib: the same ``(seed, index)`` gives the same encounter on every machine):

* two aircraft (60 %) or three; the first heads anywhere, each other one crosses its track at an angle drawn in
  0-180 deg (either side), so overtaking (near 0), crossing and head-on (near 180) all come up;
* each flies at its own speed, 12-25 m/s (the Aerosonde with that cruise speed: the paper's airframe has none and
  flies the field's speed), at 50 m plus an altitude
  offset of 0-20 m (the first at 50 m);
* all are timed to reach one conflict point at the same moment, 15-25 s after the start, +-0.5 s each: left alone,
  they collide there (the offsets leave some passing a few metres apart: still a loss of separation);
* each one's mission is a waypoint 200 m past the conflict point along its track;
* a quarter of the encounters have one aircraft that does not cooperate: the last one is a scripted intruder
  flying its straight track (an ADS-B target that does not see the others);
* starts closer than 60 m (3D) to each other are drawn again: the pairs then begin in conflict, not before it.

:func:`score` judges one flight: every vehicle's mission complete inside its duration, every pair and every
intruder at least the protected radius (15 m, 3D) apart at every step (:mod:`apf_mav.formats.fleet_report`).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace
from multiprocessing import get_context

from apf_mav.core.frames import velocity_ned
from apf_mav.core.gains import Gains
from apf_mav.core.mission import Mission
from apf_mav.core.traffic import Track
from apf_mav.drivers.fleet_sim import run_fleet
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.formats.fleet import Fleet, FleetVehicle
from apf_mav.formats.scenario import Scenario, StartState

CONFLICT_ALT_M = 50.0
MIN_START_GAP_M = 60.0
PAST_M = 200.0


@dataclass(frozen=True)
class Aircraft:
    heading_rad: float
    speed_mps: float
    alt_m: float
    arrive_s: float

    def at(self, t_s: float) -> tuple[float, float, float]:
        """Its straight track: at the conflict point (north 0, east 0, its altitude) at ``arrive_s``."""
        vn, ve, _ = velocity_ned(self.speed_mps, self.heading_rad, 0.0)
        dt = t_s - self.arrive_s
        return (vn * dt, ve * dt, -self.alt_m)


def _draw(rng: random.Random, n: int) -> list[Aircraft]:
    t0 = rng.uniform(15.0, 25.0)
    h0 = rng.uniform(0.0, 2.0 * math.pi)
    craft = [Aircraft(h0, rng.uniform(12.0, 25.0), CONFLICT_ALT_M, t0 + rng.uniform(-0.5, 0.5))]
    for _ in range(n - 1):
        angle = math.radians(rng.uniform(0.0, 180.0)) * rng.choice((-1.0, 1.0))
        craft.append(Aircraft((h0 + angle) % (2.0 * math.pi), rng.uniform(12.0, 25.0),
                              CONFLICT_ALT_M + rng.uniform(0.0, 20.0), t0 + rng.uniform(-0.5, 0.5)))  # fmt: skip
    return craft


def encounter(seed: int, index: int, gains: Gains | None = None) -> Fleet:
    """Encounter ``index`` of ``seed`` (see the module docs)."""
    rng = random.Random(f"encounter:{seed}:{index}")
    n = 2 if rng.random() < 0.6 else 3
    noncooperative = rng.random() < 0.25
    while True:
        craft = _draw(rng, n)
        starts = [c.at(0.0) for c in craft]
        if all(math.dist(a, b) >= MIN_START_GAP_M for i, a in enumerate(starts) for b in starts[i + 1:]):
            break
    af = builtin_airframe("aerosonde")
    g = gains or Gains()
    flown = craft[:-1] if noncooperative else craft
    duration = max(c.arrive_s + PAST_M / c.speed_mps for c in flown) * 2.0 + 30.0
    vehicles = []
    for i, c in enumerate(flown):
        n0, e0, d0 = c.at(0.0)
        vn, ve, _ = velocity_ned(1.0, c.heading_rad, 0.0)
        wp = (PAST_M * vn, PAST_M * ve, -c.alt_m)
        sc = Scenario(name=f"v{i + 1}", airframe=replace(af, speed_cruise_mps=c.speed_mps), gains=g,
                      mission=Mission((wp,), 5.0), obstacles=(),
                      start=StartState(n0, e0, d0, c.heading_rad, c.speed_mps), duration_s=duration)  # fmt: skip
        vehicles.append(FleetVehicle(i + 1, sc))
    intruders: tuple[Track, ...] = ()
    if noncooperative:
        c = craft[-1]
        vn, ve, vd = velocity_ned(c.speed_mps, c.heading_rad, 0.0)
        intruders = (Track("intruder", 0.0, *c.at(0.0), vn, ve, vd),)
        vehicles = [FleetVehicle(v.system_id, _with_intruders(v.scenario, intruders)) for v in vehicles]
    return Fleet(f"encounter-{seed}-{index}", f"{n} aircraft{', one not cooperating' if noncooperative else ''}",
                 tuple(vehicles))  # fmt: skip


def _with_intruders(sc: Scenario, intruders: tuple[Track, ...]) -> Scenario:
    return replace(sc, intruders=intruders)


@dataclass(frozen=True)
class EncounterScore:
    index: int
    aircraft: int
    noncooperative: bool
    success: bool
    min_separation_m: float
    completed: bool
    failures: tuple[str, ...]


def score(index: int, fleet: Fleet, see_traffic: bool = True) -> EncounterScore:
    result = run_fleet(fleet, see_traffic=see_traffic)
    s = result.summary
    completed = all(v["waypoints_reached"] == v["waypoints"] for v in s["vehicles"])
    return EncounterScore(index, len(fleet.vehicles) + len(fleet.intruders), bool(fleet.intruders), s["success"],
                          s["min_separation_m"], completed, tuple(s["failures"]))  # fmt: skip


def _job(args: tuple[int, int, bool]) -> EncounterScore:
    seed, index, see_traffic = args
    return score(index, encounter(seed, index), see_traffic)


def run_encounters(seed: int, n: int, jobs: int = 2, see_traffic: bool = True) -> list[EncounterScore]:
    work = [(seed, i, see_traffic) for i in range(n)]
    if jobs <= 1:
        return [_job(w) for w in work]
    with get_context("spawn").Pool(jobs) as pool:
        return pool.map(_job, work, chunksize=4)
