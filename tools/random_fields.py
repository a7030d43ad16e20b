"""Seeded random obstacle fields and their per-field score, shared by the tests and ``tools/bench_fields.py``.

A field (issue 7) is a :class:`~apf_mav.formats.scenario.Scenario` drawn from a seeded
:class:`random.Random` (stdlib, so the same ``(seed, index)`` gives the same field on
every machine and Python version):

* 3-6 waypoints, consecutive ones (and the start to the first) 80-250 m apart, at
  5-40 m altitude, inside a 300 m square about the origin;
* 3-12 obstacles: ground hemispheres (radius 8-30 m), towers taller than the route
  (radius 3-10 m), floating spheres (radius 5-15 m, their bottom at least 3 m up);
  half are dropped near a leg, half anywhere in the square;
* the start and every waypoint at least 10 m from every surface;
* a third of the fields (``index % 3 == 0``) with an obstacle squarely on a leg between
  two waypoints: the leg passes through it near its middle, a head-on approach.

The start points at the first waypoint at 13 m/s (V_min + 1, as the paper scenarios), and
the first 50 m straight ahead of it are also 10 m clear of every surface: the aircraft
takes over in flight, and one spawned a turn radius in front of a wall is lost whatever
the guidance does (that is what :mod:`apf_mav.core.feasibility` warns about).

:func:`score` judges one flight: every waypoint reached in order (within the 5 m
acceptance radius), no contact with any surface, never below ground, commands and
states within the airframe's limits, speed >= V_min after 2 s, all inside the time
limit of 3x the straight path at 12.5 m/s plus 30 s (the scenario's ``duration_s``).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass, replace

from apf_mav.core.airframe import Airframe
from apf_mav.core.field import Obstacle
from apf_mav.core.gains import Gains
from apf_mav.core.law import turn_radius_m
from apf_mav.core.mission import Mission
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.formats.scenario import Scenario, StartState, SuccessCriteria
from apf_mav.formats.trajectory import Row

HALF_SIDE_M = 150.0
LEG_MIN_M = 80.0
LEG_MAX_M = 250.0
ALT_MIN_M = 5.0
ALT_MAX_M = 40.0
CLEARANCE_M = 10.0
START_SPEED_MPS = 13.0
TIME_SPEED_MPS = 12.5
TIME_FACTOR = 3.0
TIME_MARGIN_S = 30.0
ACCEPTANCE_M = 5.0

Point = tuple[float, float, float]  # NED


def _in_square(n: float, e: float, margin: float = 0.0) -> bool:
    return abs(n) <= HALF_SIDE_M - margin and abs(e) <= HALF_SIDE_M - margin


def _route(rng: random.Random, n_points: int) -> list[Point]:
    """Start plus waypoints: legs of 80-250 m inside the square, altitudes 5-40 m (NED)."""
    while True:
        pts = [(rng.uniform(-HALF_SIDE_M, HALF_SIDE_M), rng.uniform(-HALF_SIDE_M, HALF_SIDE_M),
                -rng.uniform(ALT_MIN_M, ALT_MAX_M))]  # fmt: skip
        for _ in range(n_points - 1):
            for _try in range(200):
                length = rng.uniform(LEG_MIN_M, LEG_MAX_M)
                ang = rng.uniform(-math.pi, math.pi)
                n = pts[-1][0] + length * math.cos(ang)
                e = pts[-1][1] + length * math.sin(ang)
                if _in_square(n, e):
                    pts.append((n, e, -rng.uniform(ALT_MIN_M, ALT_MAX_M)))
                    break
            else:
                break
        if len(pts) == n_points:
            return pts


def _random_obstacle(rng: random.Random, n: float, e: float, top_alt_m: float, i: int) -> Obstacle:
    kind = rng.choice(("hemisphere", "cylinder", "sphere"))
    if kind == "hemisphere":
        return Obstacle("hemisphere", n, e, 0.0, rng.uniform(8.0, 30.0), name=f"hemisphere-{i}")
    if kind == "cylinder":
        r = rng.uniform(3.0, 10.0)
        return Obstacle("cylinder", n, e, 0.0, r, height_m=top_alt_m + rng.uniform(10.0, 40.0), name=f"tower-{i}")
    r = rng.uniform(5.0, 15.0)
    return Obstacle("sphere", n, e, -rng.uniform(r + 3.0, max(r + 3.0, 60.0)), r, name=f"sphere-{i}")


def _on_leg_obstacle(rng: random.Random, a: Point, b: Point, top_alt_m: float) -> Obstacle:
    """An obstacle the straight leg a -> b passes through near its middle."""
    f = rng.uniform(0.4, 0.6)
    n, e, d = (a[k] + f * (b[k] - a[k]) for k in range(3))
    alt = -d
    kind = rng.choice(("hemisphere", "cylinder", "sphere"))
    if kind == "hemisphere":  # the dome must stand above the leg there
        r = max(rng.uniform(10.0, 30.0), alt + rng.uniform(5.0, 12.0))
        return Obstacle("hemisphere", n, e, 0.0, r, name="on-leg-hemisphere")
    if kind == "cylinder":
        r = rng.uniform(3.0, 10.0)
        return Obstacle("cylinder", n, e, 0.0, r, height_m=top_alt_m + rng.uniform(10.0, 40.0), name="on-leg-tower")
    r = rng.uniform(5.0, 15.0)
    if alt < r + 3.0:  # too low for a floating sphere: a dome instead
        return Obstacle("hemisphere", n, e, 0.0, alt + rng.uniform(5.0, 12.0), name="on-leg-hemisphere")
    return Obstacle("sphere", n, e, d, r, name="on-leg-sphere")


START_RUN_M = 50.0


def _keep_clear(pts: Sequence[Point]) -> list[Point]:
    """The points every surface must stay 10 m from: start, waypoints, and the start's first 50 m."""
    s, w = pts[0], pts[1]
    h = math.hypot(w[0] - s[0], w[1] - s[1])
    un, ue = (w[0] - s[0]) / h, (w[1] - s[1]) / h
    run = [(s[0] + f * un, s[1] + f * ue, s[2]) for f in (10.0, 20.0, 30.0, 40.0, START_RUN_M)]
    return [*pts, *run]


def _clear(ob: Obstacle, pts: Sequence[Point]) -> bool:
    return all(ob.surface(*p)[0] >= CLEARANCE_M for p in pts)


def straight_path_m(sc: Scenario) -> float:
    """Length of the polyline start -> waypoints (3D)."""
    pts = [(sc.start.north_m, sc.start.east_m, sc.start.down_m), *sc.mission.waypoints_ned]
    return sum(math.dist(p, q) for p, q in zip(pts, pts[1:]))


def time_limit_s(path_m: float) -> float:
    return TIME_FACTOR * path_m / TIME_SPEED_MPS + TIME_MARGIN_S


def random_field(seed: int, index: int, gains: Gains | None = None, airframe: Airframe | None = None) -> Scenario:
    """Field number ``index`` of the run seeded ``seed``, flown with ``gains`` (default :class:`Gains`)."""
    rng = random.Random(seed * 1_000_003 + index)
    n_wp = rng.randint(3, 6)
    n_obs = rng.randint(3, 12)
    on_leg = index % 3 == 0
    for _attempt in range(100):
        pts = _route(rng, n_wp + 1)
        keep = _keep_clear(pts)
        top = max(-p[2] for p in pts)
        obstacles: list[Obstacle] = []
        if on_leg:
            for _try in range(50):
                k = rng.randrange(1, n_wp)
                ob = _on_leg_obstacle(rng, pts[k], pts[k + 1], top)
                if _clear(ob, keep):
                    obstacles.append(ob)
                    break
            else:
                continue
        tries = 0
        while len(obstacles) < n_obs and tries < 500:
            tries += 1
            if rng.random() < 0.5:
                k = rng.randrange(n_wp)
                f = rng.random()
                n = pts[k][0] + f * (pts[k + 1][0] - pts[k][0]) + rng.uniform(-40.0, 40.0)
                e = pts[k][1] + f * (pts[k + 1][1] - pts[k][1]) + rng.uniform(-40.0, 40.0)
            else:
                n = rng.uniform(-HALF_SIDE_M, HALF_SIDE_M)
                e = rng.uniform(-HALF_SIDE_M, HALF_SIDE_M)
            if not _in_square(n, e):
                continue
            ob = _random_obstacle(rng, n, e, top, len(obstacles))
            if _clear(ob, keep):
                obstacles.append(ob)
        if len(obstacles) == n_obs:
            break
    else:  # pragma: no cover - the limits above leave plenty of room
        raise RuntimeError(f"could not draw field {seed}/{index}")
    s = pts[0]
    heading = math.atan2(pts[1][1] - s[1], pts[1][0] - s[0])
    sc = Scenario(
        name=f"field-{seed}-{index}",
        airframe=airframe or builtin_airframe(),
        gains=gains or Gains(),
        mission=Mission(tuple(pts[1:]), ACCEPTANCE_M),
        obstacles=tuple(obstacles),
        start=StartState(s[0], s[1], s[2], heading, START_SPEED_MPS),
        duration_s=1.0,
        success=SuccessCriteria(min_clearance_m=0.0),
        description=f"random field {index} of seed {seed}" + (" (obstacle on a leg)" if on_leg else ""),
    )
    return _with_duration(sc)


def _with_duration(sc: Scenario) -> Scenario:
    return replace(sc, duration_s=time_limit_s(straight_path_m(sc)))


# ---------------------------------------------------------------- scoring

FAILURE_CLASSES = ("contact", "ground", "limits", "speed", "orbit", "trapped")
"""Failure classes, in the order a field's primary class is chosen:

* ``contact``: the aircraft touched or entered an obstacle (surface distance <= 0);
* ``ground``: below ground (altitude < 0);
* ``limits``: a state or command outside the airframe's limits;
* ``speed``: airspeed below V_min after 2 s;
* ``orbit``: a waypoint not reached in time though the aircraft came within two
  minimum turn radii of it (circling a waypoint it cannot capture);
* ``trapped``: a waypoint not reached and never approached within two turn radii
  (held off by obstacles: a local minimum).
"""


@dataclass(frozen=True, slots=True)
class FieldScore:
    name: str
    success: bool
    failures: tuple[str, ...]  # classes from FAILURE_CLASSES, in that order
    waypoints_reached: int
    waypoints: int
    min_clearance_m: float
    min_alt_m: float
    flight_time_s: float
    time_limit_s: float
    on_leg: bool

    @property
    def primary(self) -> str:
        return self.failures[0] if self.failures else "ok"


def score(sc: Scenario, rows: Sequence[Row]) -> FieldScore:
    """Judge one flight of ``sc`` (rows from :func:`apf_mav.drivers.sim.fly`) against the benchmark's bars."""
    af = sc.airframe
    n_wp = len(sc.mission)
    failures: set[str] = set()
    min_clear = math.inf
    for r in rows:
        for ob in sc.obstacles:
            d = ob.surface(r.north_m, r.east_m, -r.alt_m)[0]
            if d < min_clear:
                min_clear = d
    if min_clear <= 0.0:
        failures.add("contact")
    min_alt = min(r.alt_m for r in rows)
    if min_alt < 0.0:
        failures.add("ground")
    tol = 1e-9
    bounds = (
        ("bank_rad", af.bank_min_rad, af.bank_max_rad),
        ("bank_cmd_rad", af.bank_min_rad, af.bank_max_rad),
        ("gamma_rad", af.gamma_min_rad, af.gamma_max_rad),
        ("gamma_cmd_rad", af.gamma_min_rad, af.gamma_max_rad),
        ("thrust_n", af.thrust_min_n, af.thrust_max_n),
        ("thrust_cmd_n", af.thrust_min_n, af.thrust_max_n),
    )
    for name, lo, hi in bounds:
        if any(not lo - tol <= getattr(r, name) <= hi + tol for r in rows):
            failures.add("limits")
    speed_floor = sc.success.min_speed_mps if sc.success.min_speed_mps is not None else af.speed_min_mps
    if any(r.speed_mps < speed_floor for r in rows if r.t_s >= sc.success.speed_check_after_s):
        failures.add("speed")
    reached = int(rows[-1].wp_index)
    if reached < n_wp:
        wn, we, wd = sc.mission.waypoints_ned[reached]
        closest = min(math.dist((r.north_m, r.east_m, -r.alt_m), (wn, we, wd)) for r in rows if r.wp_index == reached)
        near = 2.0 * turn_radius_m(af, af.speed_min_mps + sc.gains.speed_margin_mps)
        failures.add("orbit" if closest <= near else "trapped")
    ordered = tuple(f for f in FAILURE_CLASSES if f in failures)
    return FieldScore(
        name=sc.name,
        success=not ordered,
        failures=ordered,
        waypoints_reached=reached,
        waypoints=n_wp,
        min_clearance_m=min_clear,
        min_alt_m=min_alt,
        flight_time_s=rows[-1].t_s,
        time_limit_s=sc.duration_s,
        on_leg="on-leg" in " ".join(ob.name for ob in sc.obstacles),
    )


def fly_and_score(sc: Scenario) -> FieldScore:
    """Fly ``sc`` with the ``apf-mav sim`` engine and score it."""
    from apf_mav.drivers.sim import fly

    return score(sc, fly(sc))


def _job(args: tuple[int, int, Gains]) -> FieldScore:
    seed, index, gains = args
    return fly_and_score(random_field(seed, index, gains))


def run_sets(seed: int, n_fields: int, gain_sets: dict[str, Gains], jobs: int = 2) -> dict[str, list[FieldScore]]:
    """Fields 0..n-1 of ``seed`` flown under every gain set (``jobs`` processes); scores in field order per set."""
    work = [(seed, i, g) for g in gain_sets.values() for i in range(n_fields)]
    if jobs > 1:
        from multiprocessing import get_context

        with get_context("spawn").Pool(jobs) as pool:
            out = pool.map(_job, work, chunksize=4)
    else:
        out = [_job(w) for w in work]
    return {name: out[k * n_fields : (k + 1) * n_fields] for k, name in enumerate(gain_sets)}
