"""Moving obstacles: other aircraft as tracks, predicted forward, repelling from the closest point of approach.

A :class:`Track` is another aircraft at one moment: NED position and velocity, a protected radius (the
separation to keep, 15 m by default) and, where known, its horizontal turn rate. Its future is predicted at
constant velocity, or on a circle at its turn rate (with its vertical speed kept) -- :meth:`Track.at`.

:func:`closest_approach` finds, within ``horizon_s``, when the two predicted paths come closest (the ownship
flown straight at its present velocity: the question is where the present course leads). For two straight
paths that is the closed form ``t* = -(p . w) / |w|^2`` (p, w: the intruder's position and velocity relative
to the ownship), clamped to [0, horizon]; a turning intruder is sampled every ``step_s`` and refined by a
golden-section search about the best sample.

:func:`traffic_repulsion` is eq. (14) for each track, measured at that closest approach: the magnitude
``K_rep (exp(-k_rep s) - exp(-k_rep d0)) / (1 - exp(-k_rep d0))`` of the swirl form (K_rep and d0 the traffic's own,
``Gains.traffic_repulsion_n`` and ``Gains.traffic_influence_m``: a conflict with a moving aircraft is solved at the
closest approach, seconds ahead, and wants a wider reach than a fixed surface), with ``s`` the distance
between the two predicted positions less the protected radius, weighted by how soon it comes
(``1 - t*/horizon``), pointing from the intruder's predicted position to the ownship's, plus a horizontal part
of relative size ``Gains.swirl`` toward the ownship's RIGHT while they close in. Every aircraft flying this turns
right, as the rules of the air say (two aircraft head-on each alter course to the right), so a head-on pair
passes left side to left side instead of mirroring each other into a collision; on an exact head-on course,
where the radial part vanishes, the right turn alone separates them. Only conflicts ahead repel: a track that is
clear of its protected radius and no closer ahead (diverging, or at a steady distance: the closest approach is
now) exerts nothing, so two aircraft whose conflict is past both go on to their waypoints, even to waypoints
close together (with the repulsion on, two aircraft parting 40 m apart beside their waypoints pushed each other
off them for a minute of loops).

A track not updated for ``stale_after_s`` grows its protected radius at ``growth_mps`` (the distance it may
have strayed), and is dropped after ``drop_after_s`` (:func:`effective_radius`). Pure: no I/O; NED metres,
seconds, radians.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from ..errors import InputError
from .gains import Gains

Vector = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Track:
    """Another aircraft at vehicle time ``t_s``: NED position and velocity, its protected radius and turn rate
    (rad/s, positive turning right: heading increasing)."""

    ident: str
    t_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    radius_m: float = 15.0
    turn_rate_rps: float = 0.0

    def __post_init__(self) -> None:
        for key in ("t_s", "north_m", "east_m", "down_m", "vn_mps", "ve_mps", "vd_mps", "radius_m", "turn_rate_rps"):
            v = getattr(self, key)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(f"track {self.ident!r}", f"{key} must be a finite number, got {v!r}")
        if self.radius_m <= 0:
            raise InputError(f"track {self.ident!r}", f"radius_m must be positive, got {self.radius_m!r}")
        if math.hypot(self.vn_mps, self.ve_mps, self.vd_mps) > MAX_SPEED_MPS:
            raise InputError(f"track {self.ident!r}", f"a speed over {MAX_SPEED_MPS:g} m/s is not an aircraft's")

    @classmethod
    def checked_by_caller(cls, ident: str, t_s: float, north_m: float, east_m: float, down_m: float, vn_mps: float,
                          ve_mps: float, vd_mps: float, radius_m: float) -> Track:  # fmt: skip
        """A track from values the caller has checked (finite floats, a positive radius, an aircraft's speed),
        without :meth:`__post_init__`'s checks: a fleet's traffic table makes hundreds a second."""
        tr = object.__new__(cls)
        for key, value in (("ident", ident), ("t_s", t_s), ("north_m", north_m), ("east_m", east_m),
                           ("down_m", down_m), ("vn_mps", vn_mps), ("ve_mps", ve_mps), ("vd_mps", vd_mps),
                           ("radius_m", radius_m), ("turn_rate_rps", 0.0)):  # fmt: skip
            object.__setattr__(tr, key, value)
        return tr

    def at(self, t_s: float) -> Vector:
        """The predicted position at ``t_s``: straight on, or round the circle of its turn rate."""
        dt = t_s - self.t_s
        w = self.turn_rate_rps
        if abs(w) < 1e-6:
            return (self.north_m + self.vn_mps * dt, self.east_m + self.ve_mps * dt, self.down_m + self.vd_mps * dt)
        # the horizontal velocity turned by w t: its integral is (sin, 1 - cos) of the angle, over w
        a = w * dt
        s, c = math.sin(a) / w, (1.0 - math.cos(a)) / w
        vn, ve = self.vn_mps, self.ve_mps
        return (self.north_m + vn * s - ve * c, self.east_m + ve * s + vn * c, self.down_m + self.vd_mps * dt)

    def moved_to(self, t_s: float) -> Track:
        """The track as it would be reported at ``t_s``: a scripted intruder's state at every step."""
        return Track(self.ident, t_s, *self.at(t_s), *self.velocity_at(t_s), self.radius_m, self.turn_rate_rps)

    def velocity_at(self, t_s: float) -> Vector:
        a = self.turn_rate_rps * (t_s - self.t_s)
        c, s = math.cos(a), math.sin(a)
        return (self.vn_mps * c - self.ve_mps * s, self.ve_mps * c + self.vn_mps * s, self.vd_mps)


GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
MAX_SPEED_MPS = 350.0  # faster than any aircraft one would share airspace with: a bad track


@dataclass(frozen=True, slots=True)
class TrafficConfig:
    """How far ahead tracks are predicted, and how old tracks are treated."""

    horizon_s: float = 20.0
    step_s: float = 0.5  # the sampling of a turning intruder's path
    stale_after_s: float = 2.0
    growth_mps: float = 10.0  # the protected radius grows this much per second of staleness
    drop_after_s: float = 10.0


def effective_radius(track: Track, now_s: float, cfg: TrafficConfig) -> float | None:
    """The protected radius now: grown once the track is stale, None once it is dropped."""
    age = now_s - track.t_s
    if age > cfg.drop_after_s:
        return None
    if age > cfg.stale_after_s:
        return track.radius_m + cfg.growth_mps * (age - cfg.stale_after_s)
    return track.radius_m


@dataclass(frozen=True, slots=True)
class Approach:
    """The closest approach within the horizon: how long from now, how close, and both predicted positions."""

    t_s: float
    distance_m: float
    own_ned: Vector
    track_ned: Vector


def _straight_cpa(p: Vector, w: Vector, t_max: float) -> float:
    ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    if ww < 1e-12:
        return 0.0
    t = -(p[0] * w[0] + p[1] * w[1] + p[2] * w[2]) / ww
    return 0.0 if t < 0.0 else t_max if t > t_max else t


def closest_approach(own: Vector, own_vel: Vector, track: Track, now_s: float,
                     cfg: TrafficConfig = TrafficConfig()) -> Approach:  # fmt: skip
    """Where the ownship, straight on at ``own_vel`` from ``own`` at ``now_s``, and the predicted track come
    closest within the horizon (see the module docs)."""

    def gap(t: float) -> tuple[float, Vector, Vector]:
        o = (own[0] + own_vel[0] * t, own[1] + own_vel[1] * t, own[2] + own_vel[2] * t)
        q = track.at(now_s + t)
        return math.dist(o, q), o, q

    horizon = cfg.horizon_s
    if abs(track.turn_rate_rps) < 1e-6:  # two straight paths: the closed form
        q = track.at(now_s)
        p = (q[0] - own[0], q[1] - own[1], q[2] - own[2])
        w = (track.vn_mps - own_vel[0], track.ve_mps - own_vel[1], track.vd_mps - own_vel[2])
        t = _straight_cpa(p, w, horizon)
    else:
        n = max(1, math.ceil(horizon / cfg.step_s))
        samples = [k * horizon / n for k in range(n + 1)]
        best = min(samples, key=lambda t: gap(t)[0])
        lo, hi = max(0.0, best - horizon / n), min(horizon, best + horizon / n)
        for _ in range(40):  # golden-section search between the best sample's neighbours: 1e-8 of a step
            a, b = hi - GOLDEN * (hi - lo), lo + GOLDEN * (hi - lo)
            if gap(a)[0] <= gap(b)[0]:
                hi = b
            else:
                lo = a
        t = 0.5 * (lo + hi)
    d, o, q = gap(t)
    return Approach(t, d, o, q)


def traffic_repulsion(gains: Gains, own: Vector, own_vel: Vector, heading_rad: float, tracks: Iterable[Track],
                      now_s: float, cfg: TrafficConfig = TrafficConfig()) -> Vector:  # fmt: skip
    """Eq. (14) for every track, at its closest approach (see the module docs): the repulsive force, N."""
    d0 = gains.traffic_influence_m
    kr = gains.repulsion_decay_per_m
    floor = math.exp(-kr * d0)
    scale = gains.traffic_repulsion_n / (1.0 - floor)
    fn = fe = fd = 0.0
    rn, re = -math.sin(heading_rad), math.cos(heading_rad)  # the ownship's right: its heading turned 90 deg
    for tr in tracks:
        radius = effective_radius(tr, now_s, cfg)
        if radius is None:
            continue
        cpa = closest_approach(own, own_vel, tr, now_s, cfg)
        s = cpa.distance_m - radius
        if s > d0 or (s > 0.0 and cpa.t_s <= 0.0):  # too far, or clear and no closer ahead: no conflict to solve
            continue
        x = s if s > 0.0 else 0.0
        mag = scale * (math.exp(-kr * x) - floor) * (1.0 - cpa.t_s / cfg.horizon_s)
        if mag <= 0.0:
            continue
        dn = cpa.own_ned[0] - cpa.track_ned[0]
        de = cpa.own_ned[1] - cpa.track_ned[1]
        dd = cpa.own_ned[2] - cpa.track_ned[2]
        r = math.sqrt(dn * dn + de * de + dd * dd)
        if r > 1e-6:
            fn += mag * dn / r
            fe += mag * de / r
            fd += mag * dd / r
        if cpa.t_s > 0.0:  # still closing in: the rules of the air, everyone turns right
            m_t = mag * (gains.swirl if r > 1e-6 else 1.0)
            fn += m_t * rn
            fe += m_t * re
    return fn, fe, fd
