"""Potential fields: obstacles, attraction (eq. 13), repulsion (eq. 14), resultant (eq. 15).

Positions are NED metres. Every obstacle reports the distance from a point to its
SURFACE (negative inside) and the outward unit normal there; the repulsion uses that
distance, so a large hemisphere pushes when the aircraft nears its dome, not its centre.

Eq. (14) is garbled in the paper; it is read as a magnitude ``K_rep exp(-k_rep d)``
that decays with the surface distance d, pointing away from the obstacle and zero
beyond the influence distance d0. Two forms are selectable (``Gains.repulsion``):

* ``"paper"``: exactly that, pushing along ``q0 - q_obs`` (radially from the
  obstacle's centre, for a cylinder from the nearest point of its axis). A head-on
  approach then gets no sideways push at all.
* ``"swirl"`` (default): the same exponential, shifted so that it falls continuously
  to zero at d0, pushing along the surface normal, plus a horizontal tangential
  component of relative size ``Gains.swirl`` that steers the aircraft around the side
  of the obstacle on which its goal lies (on a dead head-on approach, the side its
  heading favours, else to the right). This is the rotational ("circulation") field
  used to remove the head-on deadlock of plain APF; a fixed-wing aircraft cannot stop
  and wait for a radial push to win.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from ..errors import InputError
from .gains import Gains

Shape = Literal["sphere", "hemisphere", "cylinder"]


@dataclass(frozen=True, slots=True)
class Obstacle:
    """One obstacle in local NED.

    * ``sphere``: centre ``(north_m, east_m, down_m)``, ``radius_m``.
    * ``hemisphere``: dome of ``radius_m`` standing on the ground at
      ``(north_m, east_m)`` with its flat base at ``down_m``.
    * ``cylinder``: vertical tower of ``radius_m`` on the ground at ``(north_m, east_m)``,
      base at ``down_m``, ``height_m`` tall.
    """

    shape: Shape
    north_m: float
    east_m: float
    down_m: float
    radius_m: float
    height_m: float = 0.0
    name: str = ""

    def __post_init__(self) -> None:
        where = f"obstacle {self.name or self.shape!r}"
        if self.shape not in ("sphere", "hemisphere", "cylinder"):
            raise InputError(where, f"shape must be sphere, hemisphere or cylinder, got {self.shape!r}")
        for key in ("north_m", "east_m", "down_m", "radius_m", "height_m"):
            v = getattr(self, key)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(where, f"{key} must be a finite number, got {v!r}")
        if self.radius_m <= 0:
            raise InputError(where, f"radius_m must be positive, got {self.radius_m!r}")
        if self.shape == "cylinder" and self.height_m <= 0:
            raise InputError(where, f"height_m must be positive for a cylinder, got {self.height_m!r}")

    def surface(self, n: float, e: float, d: float) -> tuple[float, float, float, float]:
        """(signed distance to the surface, outward unit normal n, e, d) at point (n, e, d)."""
        return _surface(self.shape, self.north_m, self.east_m, self.down_m, self.radius_m, self.height_m, n, e, d)

    def reference_point(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        """The paper's q_obs seen from point (n, e, d): the centre, or the nearest axis point of a cylinder."""
        if self.shape == "cylinder":
            top = self.down_m - self.height_m
            return (self.north_m, self.east_m, min(max(d, top), self.down_m))
        return (self.north_m, self.east_m, self.down_m)


def _surface(
    shape: str, cn: float, ce: float, cd: float, r: float, h: float, n: float, e: float, d: float
) -> tuple[float, float, float, float]:
    dn = n - cn
    de = e - ce
    if shape == "cylinder":
        rho = math.hypot(dn, de)
        if rho > 1e-9:
            un, ue = dn / rho, de / rho
        else:
            un, ue = 1.0, 0.0
        top = cd - h
        radial = rho - r  # > 0 outside the side wall
        if d < top:
            vertical = top - d  # above the roof
            vd = -1.0
        elif d > cd:
            vertical = d - cd  # below the base (under ground)
            vd = 1.0
        else:
            vertical = -min(d - top, cd - d)
            vd = -1.0 if (d - top) < (cd - d) else 1.0
        if radial <= 0.0 and vertical <= 0.0:  # inside: the nearest face
            if radial >= vertical:
                return radial, un, ue, 0.0
            return vertical, 0.0, 0.0, vd
        if vertical <= 0.0:
            return radial, un, ue, 0.0
        if radial <= 0.0:
            return vertical, 0.0, 0.0, vd
        dist = math.hypot(radial, vertical)
        return dist, un * radial / dist, ue * radial / dist, vd * vertical / dist
    dd = d - cd
    if shape == "hemisphere" and dd > 0.0:
        dd = 0.0  # below the base plane: measure to the dome's rim level
    rad = math.sqrt(dn * dn + de * de + dd * dd)
    if rad < 1e-9:
        return -r, 0.0, 0.0, -1.0
    return rad - r, dn / rad, de / rad, dd / rad


def attraction(
    gains: Gains, n: float, e: float, d: float, gn: float, ge: float, gd: float
) -> tuple[float, float, float]:
    """Eq. (13): F_att = -K_a (q0 - q_goal), its magnitude capped at ``K_a * attraction_cap_m`` if set."""
    vn, ve, vd = gn - n, ge - e, gd - d
    k = gains.attraction_n_per_m
    cap = gains.attraction_cap_m
    if cap > 0.0:
        dist = math.sqrt(vn * vn + ve * ve + vd * vd)
        if dist > cap:
            k *= cap / dist
    return k * vn, k * ve, k * vd


def repulsion(
    gains: Gains,
    obstacles: tuple[Obstacle, ...],
    n: float,
    e: float,
    d: float,
    gn: float,
    ge: float,
    heading_rad: float,
    gd: float | None = None,
    senses: tuple[int, ...] | None = None,
) -> tuple[float, float, float]:
    """Eq. (14) summed over the obstacles (the repulsive part of eq. 15); see :func:`repulsion_and_senses`."""
    return repulsion_and_senses(gains, obstacles, n, e, d, gn, ge, heading_rad, gd, senses)[0]


def goal_scale(gains: Gains, dist_to_goal_m: float) -> float:
    """GNRON factor (Ge & Cui, IEEE T-RA 16(5), 2000): min(1, rho_goal / goal_repulsion_m)^n.

    Ge & Cui multiply the repulsive potential by the distance to the goal to the power
    n, so that the goal is the field's minimum even beside an obstacle (the "goal
    non-reachable with obstacles nearby" problem). Here the factor is bounded by 1 and
    acts within ``Gains.goal_repulsion_m`` of the goal (0 switches it off). A fixed-wing
    aircraft needs a wide, clean final approach: 60 m and n = 2 measured best (issue 7).
    """
    rho = gains.goal_repulsion_m
    if rho <= 0.0 or dist_to_goal_m >= rho:
        return 1.0
    return (dist_to_goal_m / rho) ** gains.goal_repulsion_power


SIDE_DEADBAND = 0.02  # |cos| below which the goal (then the heading) is taken as dead ahead: ~1.1 deg


def repulsion_and_senses(
    gains: Gains,
    obstacles: tuple[Obstacle, ...],
    n: float,
    e: float,
    d: float,
    gn: float,
    ge: float,
    heading_rad: float,
    gd: float | None = None,
    senses: tuple[int, ...] | None = None,
    surfaces: list[tuple[float, float, float, float]] | None = None,
    goal_dist_m: float | None = None,
) -> tuple[tuple[float, float, float], tuple[int, ...]]:
    """Eq. (14) summed over the obstacles, and the rotation sense used for each (+1, -1; 0 out of range).

    ``senses`` (one per obstacle, 0 = not chosen yet) fixes the swirl's rotation sense
    for the obstacles in range; for the others it is chosen here: toward the side on
    which the goal lies (on a dead head-on approach, the side the heading favours, else
    right). With ``gd`` given the GNRON factor of :func:`goal_scale` applies. ``surfaces``: the
    obstacles' :func:`surfaces_at` this point, when the caller has them already.
    """
    fn = fe = fd = 0.0
    d0 = gains.influence_m
    kr = gains.repulsion_decay_per_m
    k_rep = gains.repulsion_n
    if goal_dist_m is not None:
        d_goal = goal_dist_m
    else:
        d_goal = math.sqrt((gn - n) ** 2 + (ge - e) ** 2 + (gd - d) ** 2) if gd is not None else math.inf
    paper = gains.repulsion == "paper"
    floor = 0.0 if paper else math.exp(-kr * d0)
    scale = 1.0 if paper else 1.0 / (1.0 - floor)
    used = [0] * len(obstacles)
    near: list[tuple[float, int, float, float, float]] = []
    if surfaces is None:
        surfaces = surfaces_at(obstacle_params(obstacles), n, e, d)
    for i, (dist, nn, ne, nd) in enumerate(surfaces):
        if dist <= d0:
            near.append((dist, i, nn, ne, nd))
    if len(near) > 1:
        near.sort()
    cluster = 0  # the sense of the nearest obstacle in range, which the cluster shares (Gains.rotation_latch)
    if gd is not None:
        scale *= goal_scale(gains, d_goal)
    ch, sh = math.cos(heading_rad), math.sin(heading_rad)
    swirl, head_on, latch = gains.swirl, gains.swirl_head_on, gains.rotation_latch
    for dist, i, nn, ne, nd in near:
        x = dist if dist > 0.0 else 0.0
        mag = k_rep * (math.exp(-kr * x) - floor) * scale
        if paper:
            qn, qe, qd = obstacles[i].reference_point(n, e, d)
            rn, re, rd = n - qn, e - qe, d - qd
            rr = math.sqrt(rn * rn + re * re + rd * rd)
            if rr > 1e-9:
                fn += mag * rn / rr
                fe += mag * re / rr
                fd += mag * rd / rr
            continue
        fn += mag * nn
        fe += mag * ne
        fd += mag * nd
        h = math.hypot(nn, ne)
        if h < 1e-6:
            continue
        tn, te = -ne / h, nn / h  # horizontal tangent (normal turned 90 deg)
        sense = senses[i] if senses is not None and i < len(senses) else 0
        if sense == 0 and latch:
            sense = cluster
        if sense == 0:
            # the side of the goal, as the cosine between the tangent and the goal's direction; within
            # SIDE_DEADBAND of a dead head-on approach (where float rounding alone would pick a side,
            # differently in every driver) the heading decides, and on a dead head-on heading: right
            g_h = math.hypot(gn - n, ge - e)
            side = (tn * (gn - n) + te * (ge - e)) / g_h if g_h > 1e-9 else 0.0
            if abs(side) < SIDE_DEADBAND:
                side = tn * ch + te * sh
                if abs(side) < SIDE_DEADBAND:
                    side = 1.0
            sense = -1 if side < 0.0 else 1
        if cluster == 0:
            cluster = sense
        used[i] = sense
        m_t = sense * swirl * mag * h
        if head_on:  # only as much as the heading points into the obstacle
            closing = -(nn * ch + ne * sh) / h
            m_t *= closing if closing > 0.0 else 0.0
        fn += m_t * tn
        fe += m_t * te
    return (fn, fe, fd), tuple(used)


def resultant(
    gains: Gains,
    obstacles: tuple[Obstacle, ...],
    n: float,
    e: float,
    d: float,
    goal: tuple[float, float, float],
    heading_rad: float,
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Eq. (15): (R = F_att + F_rep, F_att)."""
    gn, ge, gd = goal
    att = attraction(gains, n, e, d, gn, ge, gd)
    if not obstacles:
        return att, att
    rn, re, rd = repulsion(gains, obstacles, n, e, d, gn, ge, heading_rad, gd)
    return (att[0] + rn, att[1] + re, att[2] + rd), att


Params = tuple[tuple[str, float, float, float, float, float], ...]


def obstacle_params(obstacles: tuple[Obstacle, ...]) -> Params:
    """The obstacles as plain tuples (shape, north, east, down, radius, height), for the hot loop."""
    return tuple((ob.shape, ob.north_m, ob.east_m, ob.down_m, ob.radius_m, ob.height_m) for ob in obstacles)


def surfaces_at(params: Params, n: float, e: float, d: float) -> list[tuple[float, float, float, float]]:  # noqa: E501
    """Each obstacle's (surface distance, outward normal n, e, d) at point (n, e, d), from :func:`obstacle_params`.

    Spheres and domes are worked out inline (the formulas of :func:`_surface`): this runs for every
    obstacle twice a guidance step.
    """
    out = []
    sqrt = math.sqrt
    for shape, cn, ce, cd, r, h in params:
        if shape == "cylinder":
            out.append(_surface(shape, cn, ce, cd, r, h, n, e, d))
            continue
        dn, de, dd = n - cn, e - ce, d - cd
        if shape == "hemisphere" and dd > 0.0:
            dd = 0.0
        rad = sqrt(dn * dn + de * de + dd * dd)
        out.append((rad - r, dn / rad, de / rad, dd / rad) if rad >= 1e-9 else (-r, 0.0, 0.0, -1.0))
    return out


def surface_distance(param: tuple[str, float, float, float, float, float], n: float, e: float, d: float) -> float:
    """One obstacle's surface distance at point (n, e, d), from its :func:`obstacle_params` tuple."""
    shape, cn, ce, cd, r, h = param
    if shape == "cylinder":  # _surface's distance without its normal (the guard's hot loop)
        radial = math.sqrt((n - cn) ** 2 + (e - ce) ** 2) - r
        top = cd - h
        vertical = top - d if d < top else d - cd if d > cd else -min(d - top, cd - d)
        if vertical <= 0.0:
            return radial if radial > vertical or radial > 0.0 else vertical
        return vertical if radial <= 0.0 else math.sqrt(radial * radial + vertical * vertical)
    dd = d - cd
    if shape == "hemisphere" and dd > 0.0:
        dd = 0.0
    return math.sqrt((n - cn) ** 2 + (e - ce) ** 2 + dd * dd) - r


def min_clearance_m(obstacles: tuple[Obstacle, ...], n: float, e: float, d: float) -> float:
    """Smallest surface distance from point (n, e, d) to any obstacle (inf without obstacles)."""
    best = math.inf
    for ob in obstacles:  # a plain loop over _surface: this runs twice per guidance step
        dist = _surface(ob.shape, ob.north_m, ob.east_m, ob.down_m, ob.radius_m, ob.height_m, n, e, d)[0]
        if dist < best:
            best = dist
    return best
