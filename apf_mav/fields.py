"""Seeded random obstacle fields and their per-field score: the benchmark's fields (`tools/bench_fields.py`, the tests,
`apf-mav sweep`'s `generator = "random-fields"`).

A field (issue 7) is a :class:`~apf_mav.formats.scenario.Scenario` drawn from a seeded
:class:`random.Random` (stdlib, so the same ``(seed, index)`` gives the same field on
every machine and Python version):

* 3-6 waypoints, consecutive ones (and the start to the first) 80-250 m apart, at
  5-40 m altitude, inside a 300 m square about the origin;
* 3-12 obstacles: ground hemispheres (radius 8-30 m), towers taller than the route
  (radius 3-10 m), floating spheres (radius 5-15 m, their bottom at least 3 m up);
  half are dropped near a leg, half anywhere in the square;
* the start and every waypoint at least 10 m from every surface.

The mix goes by index (issue 12), one deliberately placed obstacle per field, its name
telling the geometry (:func:`field_geometry`):

* a third (``index % 3 == 0``), ``on-leg``: an obstacle squarely on a leg between two
  waypoints, the leg passing through it near its middle (a head-on approach);
* a third (``index % 3 == 1``), one of four hard geometries in turn (``(index // 3) % 4``),
  each a tower 10-40 m taller than the route with a radius of 5-15 m unless said otherwise:

  - ``beside-wp-tower``: a tower whose surface is 10-20 m (horizontal) from a waypoint,
    abeam of it to 30 deg past it as seen along the arriving leg (the field case: a
    waypoint 18 m from a 14.6 m-radius tower);
  - ``start-tower``: a tower whose surface is 11-50 m from the start, the start heading
    0-35 deg off the bearing of its centre. The start's 50 m run-up rule below is waived
    for that tower, so some of these have no escape at full bank: the feasibility check
    is expected to refuse them;
  - ``wp-sphere``: a floating sphere (radius 5-15 m, its bottom at least 3 m up) whose
    surface is 10-15 m from a waypoint, its centre within 5 m of the waypoint's altitude;
    where a low waypoint leaves no room for that, a ground dome (``wp-sphere-dome``);
  - ``grazing-tower``: a tower whose surface passes 0.5-8 m beside the straight line of a
    leg between two waypoints (not through it), abeam of the point 0.3-0.7 along it;
* the last third (``index % 3 == 2``), ``plain``: random obstacles only.

The start flies at 13 m/s (V_min + 1, as the paper scenarios), pointing at the first
waypoint (but for ``start-tower``), and the first 50 m straight ahead of it are also 10 m
clear of every surface (but that tower): the aircraft takes over in flight, and one
spawned a turn radius in front of a wall is lost whatever the guidance does (that is what
:mod:`apf_mav.core.feasibility` warns about).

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


def _tower(rng: random.Random, n: float, e: float, r: float, top_alt_m: float, name: str) -> Obstacle:
    """A tower of radius ``r`` on the ground at (n, e), 10-40 m taller than the route's top."""
    return Obstacle("cylinder", n, e, 0.0, r, height_m=top_alt_m + rng.uniform(10.0, 40.0), name=name)


def _random_obstacle(rng: random.Random, n: float, e: float, top_alt_m: float, i: int) -> Obstacle:
    kind = rng.choice(("hemisphere", "cylinder", "sphere"))
    if kind == "hemisphere":
        return Obstacle("hemisphere", n, e, 0.0, rng.uniform(8.0, 30.0), name=f"hemisphere-{i}")
    if kind == "cylinder":
        r = rng.uniform(3.0, 10.0)
        return _tower(rng, n, e, r, top_alt_m, f"tower-{i}")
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
        return _tower(rng, n, e, r, top_alt_m, "on-leg-tower")
    r = rng.uniform(5.0, 15.0)
    if alt < r + 3.0:  # too low for a floating sphere: a dome instead
        return Obstacle("hemisphere", n, e, 0.0, alt + rng.uniform(5.0, 12.0), name="on-leg-hemisphere")
    return Obstacle("sphere", n, e, d, r, name="on-leg-sphere")


START_RUN_M = 50.0

GEOMETRIES = ("on-leg", "beside-wp-tower", "start-tower", "wp-sphere", "grazing-tower", "plain")
"""The field classes of the mix, as :func:`field_geometry` names them (obstacle name prefixes but ``plain``)."""
HARD_GEOMETRIES = GEOMETRIES[1:5]  # the ``index % 3 == 1`` third, in turn
HARD_TOWER_RADIUS_M = (5.0, 15.0)
BESIDE_WP_SURFACE_M = (10.0, 20.0)
BESIDE_WP_PAST_DEG = 30.0  # 0 = abeam of the waypoint, up to this far past it along the arriving leg
START_TOWER_SURFACE_M = (11.0, 50.0)
START_TOWER_OFF_DEG = 35.0
WP_SPHERE_SURFACE_M = (10.0, 15.0)
WP_SPHERE_ALT_M = 5.0  # the centre within this of the waypoint's altitude
SPHERE_BOTTOM_M = 3.0
GRAZING_GAP_M = (0.5, 8.0)
GRAZING_FRACTION = (0.3, 0.7)

_DESCRIPTIONS = {
    "on-leg": " (obstacle on a leg)",
    "beside-wp-tower": " (tower beside a waypoint)",
    "start-tower": " (start near a tower)",
    "wp-sphere": " (waypoint near a sphere)",
    "grazing-tower": " (leg grazing a tower)",
    "plain": "",
}


def geometry_of_index(index: int) -> str:
    """The geometry class field number ``index`` is drawn with (the mix in the module docstring)."""
    if index % 3 == 0:
        return "on-leg"
    if index % 3 == 1:
        return HARD_GEOMETRIES[(index // 3) % 4]
    return "plain"


def field_geometry(sc: Scenario) -> str:
    """The geometry class of a drawn field, from its obstacles' names: one of :data:`GEOMETRIES`."""
    for ob in sc.obstacles:
        for g in GEOMETRIES[:5]:
            if ob.name.startswith(g):
                return g
    return "plain"


def _unit_h(a: Point, b: Point) -> tuple[float, float]:
    h = math.hypot(b[0] - a[0], b[1] - a[1])
    return (b[0] - a[0]) / h, (b[1] - a[1]) / h


def _beside_wp_tower(rng: random.Random, pts: Sequence[Point], n_wp: int, top_alt_m: float) -> Obstacle:
    """A tower 10-20 m (surface, horizontal) from a waypoint, abeam to 30 deg past it along the arriving leg."""
    k = rng.randint(1, n_wp)
    un, ue = _unit_h(pts[k - 1], pts[k])
    side = rng.choice((-1.0, 1.0))
    pn, pe = -ue * side, un * side  # abeam
    past = math.radians(rng.uniform(0.0, BESIDE_WP_PAST_DEG))
    r = rng.uniform(*HARD_TOWER_RADIUS_M)
    dist = r + rng.uniform(*BESIDE_WP_SURFACE_M)
    n = pts[k][0] + dist * (math.cos(past) * pn + math.sin(past) * un)
    e = pts[k][1] + dist * (math.cos(past) * pe + math.sin(past) * ue)
    return _tower(rng, n, e, r, top_alt_m, "beside-wp-tower")


def _start_tower(rng: random.Random, start: Point, top_alt_m: float) -> tuple[Obstacle, float]:
    """A tower 11-50 m (surface) from the start, and the start heading: 0-35 deg off the bearing of its centre."""
    bearing = rng.uniform(-math.pi, math.pi)
    r = rng.uniform(*HARD_TOWER_RADIUS_M)
    dist = r + rng.uniform(*START_TOWER_SURFACE_M)
    n = start[0] + dist * math.cos(bearing)
    e = start[1] + dist * math.sin(bearing)
    off = rng.choice((-1.0, 1.0)) * math.radians(rng.uniform(0.0, START_TOWER_OFF_DEG))
    heading = math.atan2(math.sin(bearing + off), math.cos(bearing + off))
    return _tower(rng, n, e, r, top_alt_m, "start-tower"), heading


def _wp_sphere(rng: random.Random, pts: Sequence[Point], n_wp: int) -> Obstacle:
    """A floating sphere 10-15 m (surface) from a waypoint, its centre within 5 m of the waypoint's altitude.

    A waypoint too low for that (the sphere's bottom must be 3 m up) gets a ground dome 10-15 m from it instead.
    """
    k = rng.randint(1, n_wp)
    wn, we, wd = pts[k]
    alt = -wd
    bearing = rng.uniform(-math.pi, math.pi)
    gap = rng.uniform(*WP_SPHERE_SURFACE_M)
    r = rng.uniform(5.0, 15.0)
    dz_lo = max(-WP_SPHERE_ALT_M, r + SPHERE_BOTTOM_M - alt)
    if dz_lo <= WP_SPHERE_ALT_M:
        dz = rng.uniform(dz_lo, WP_SPHERE_ALT_M)  # centre altitude - waypoint altitude
        h = math.sqrt((r + gap) ** 2 - dz * dz)
        return Obstacle("sphere", wn + h * math.cos(bearing), we + h * math.sin(bearing), wd - dz, r,
                        name="wp-sphere")  # fmt: skip
    r = rng.uniform(8.0, 30.0)
    h = math.sqrt((r + gap) ** 2 - alt * alt)  # r + gap >= 18 m > alt here (alt < r_sphere - 2 <= 13 m)
    return Obstacle("hemisphere", wn + h * math.cos(bearing), we + h * math.sin(bearing), 0.0, r,
                    name="wp-sphere-dome")  # fmt: skip


def _grazing_tower(rng: random.Random, pts: Sequence[Point], n_wp: int, top_alt_m: float) -> Obstacle:
    """A tower whose surface passes 0.5-8 m beside a leg between two waypoints, abeam of a point 0.3-0.7 along it."""
    k = rng.randrange(1, n_wp)
    a, b = pts[k], pts[k + 1]
    f = rng.uniform(*GRAZING_FRACTION)
    un, ue = _unit_h(a, b)
    side = rng.choice((-1.0, 1.0))
    r = rng.uniform(*HARD_TOWER_RADIUS_M)
    dist = r + rng.uniform(*GRAZING_GAP_M)
    n = a[0] + f * (b[0] - a[0]) - ue * side * dist
    e = a[1] + f * (b[1] - a[1]) + un * side * dist
    return _tower(rng, n, e, r, top_alt_m, "grazing-tower")


def _keep_clear(pts: Sequence[Point], heading_rad: float | None = None) -> list[Point]:
    """The points every surface must stay 10 m from: start, waypoints, and the start's first 50 m.

    The run-up is straight along ``heading_rad``, by default the bearing of the first waypoint.
    """
    s, w = pts[0], pts[1]
    if heading_rad is None:
        un, ue = _unit_h(s, w)
    else:
        un, ue = math.cos(heading_rad), math.sin(heading_rad)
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


def _placed(
    rng: random.Random, geometry: str, pts: Sequence[Point], n_wp: int, top_alt_m: float
) -> tuple[Obstacle, float | None] | None:
    """The deliberately placed obstacle of ``geometry`` (and the start heading it sets), None if it found no room.

    Every placement keeps the start and the waypoints 10 m clear, and the start's run-up but for a start tower.
    """
    keep = _keep_clear(pts)
    for _try in range(50):
        heading: float | None = None
        if geometry == "on-leg":
            k = rng.randrange(1, n_wp)
            ob = _on_leg_obstacle(rng, pts[k], pts[k + 1], top_alt_m)
            if _clear(ob, keep):
                return ob, None
            continue
        if geometry == "beside-wp-tower":
            ob = _beside_wp_tower(rng, pts, n_wp, top_alt_m)
        elif geometry == "start-tower":
            ob, heading = _start_tower(rng, pts[0], top_alt_m)
        elif geometry == "wp-sphere":
            ob = _wp_sphere(rng, pts, n_wp)
        else:
            ob = _grazing_tower(rng, pts, n_wp, top_alt_m)
        if _in_square(ob.north_m, ob.east_m) and _clear(ob, pts if heading is not None else keep):
            return ob, heading
    return None


def random_field(seed: int, index: int, gains: Gains | None = None, airframe: Airframe | None = None) -> Scenario:
    """Field number ``index`` of the run seeded ``seed``, flown with ``gains`` (default :class:`Gains`)."""
    rng = random.Random(seed * 1_000_003 + index)
    n_wp = rng.randint(3, 6)
    n_obs = rng.randint(3, 12)
    geometry = geometry_of_index(index)
    for _attempt in range(100):
        pts = _route(rng, n_wp + 1)
        top = max(-p[2] for p in pts)
        obstacles: list[Obstacle] = []
        heading: float | None = None
        if geometry != "plain":
            placed = _placed(rng, geometry, pts, n_wp, top)
            if placed is None:
                continue
            obstacles.append(placed[0])
            heading = placed[1]
        keep = _keep_clear(pts, heading)  # the run-up along the start heading, for every other obstacle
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
    if heading is None:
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
        description=f"random field {index} of seed {seed}" + _DESCRIPTIONS[geometry],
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
    geometry: str  # one of GEOMETRIES, from field_geometry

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
        geometry=field_geometry(sc),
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
