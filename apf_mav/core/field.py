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

Shape = Literal["sphere", "hemisphere", "cylinder", "prism", "keep-in"]
SHAPES = ("sphere", "hemisphere", "cylinder", "prism", "keep-in")
Vertices = tuple[tuple[float, float], ...]  # (north, east) metres, in order around the polygon


@dataclass(frozen=True, slots=True)
class Obstacle:
    """One obstacle in local NED.

    * ``sphere``: centre ``(north_m, east_m, down_m)``, ``radius_m``.
    * ``hemisphere``: dome of ``radius_m`` standing on the ground at
      ``(north_m, east_m)`` with its flat base at ``down_m``.
    * ``cylinder``: vertical tower of ``radius_m`` on the ground at ``(north_m, east_m)``,
      base at ``down_m``, ``height_m`` tall (``math.inf``: unbounded above, as a fence's column).
    * ``prism``: a vertical prism over the simple polygon ``vertices`` (north, east), base at
      ``down_m``, ``height_m`` tall (``math.inf``: unbounded): a fence's exclusion polygon, a building.
    * ``keep-in``: a boundary to stay inside of, unbounded vertically: the polygon ``vertices``,
      or without vertices the circle of ``radius_m`` about ``(north_m, east_m)`` (an inclusion
      fence). Its surface distance is positive INSIDE and its normal points inward, so the
      repulsion pushes the aircraft away from the boundary, back into the area.

    Polygons get ``north_m, east_m`` = their vertices' mean and ``radius_m`` = the farthest vertex from
    it (for plots and bounds) from :func:`polygon_obstacle`.
    """

    shape: Shape
    north_m: float
    east_m: float
    down_m: float
    radius_m: float
    height_m: float = 0.0
    name: str = ""
    vertices: Vertices = ()

    def __post_init__(self) -> None:
        where = f"obstacle {self.name or self.shape!r}"
        if self.shape not in SHAPES:
            raise InputError(where, f"shape must be one of {', '.join(SHAPES)}, got {self.shape!r}")
        for key in ("north_m", "east_m", "down_m", "radius_m", "height_m"):
            v = getattr(self, key)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or math.isnan(v):
                raise InputError(where, f"{key} must be a number, got {v!r}")
            if math.isinf(v) and not (key == "height_m" and v > 0 and self.shape in ("cylinder", "prism")):
                raise InputError(where, f"{key} must be finite, got {v!r}")
        if self.radius_m <= 0:
            raise InputError(where, f"radius_m must be positive, got {self.radius_m!r}")
        if self.shape in ("cylinder", "prism") and self.height_m <= 0:
            raise InputError(where, f"height_m must be positive for a {self.shape}, got {self.height_m!r}")
        if self.shape == "prism" or self.vertices:
            if self.shape not in ("prism", "keep-in"):
                raise InputError(where, f"a {self.shape} has no vertices")
            check_polygon(self.vertices, where)

    def surface(self, n: float, e: float, d: float) -> tuple[float, float, float, float]:
        """(signed distance to the surface, outward unit normal n, e, d) at point (n, e, d)."""
        return _surface(self.shape, self.north_m, self.east_m, self.down_m, self.radius_m, self.height_m, n, e, d,
                        self.vertices)  # fmt: skip

    def reference_point(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        """The paper's q_obs seen from point (n, e, d): the centre; for a cylinder the nearest point of its axis;
        for a prism or keep-in boundary the nearest point of its wall (so that q0 - q_obs points away from it)."""
        if self.shape == "cylinder":
            top = self.down_m - self.height_m
            return (self.north_m, self.east_m, min(max(d, top), self.down_m))
        if self.vertices:
            dist, un, ue = _polygon_offset(self.vertices, n, e)
            top = self.down_m - self.height_m
            return (n - dist * un, e - dist * ue, min(max(d, top), self.down_m) if self.shape == "prism" else d)
        if self.shape == "keep-in":
            rho = max(math.hypot(n - self.north_m, e - self.east_m), 1e-9)
            k = self.radius_m / rho
            return (self.north_m + k * (n - self.north_m), self.east_m + k * (e - self.east_m), d)
        return (self.north_m, self.east_m, self.down_m)


def check_polygon(vertices: Vertices, where: str) -> None:
    """A simple polygon of at least 3 finite (north, east) vertices with an area; else one InputError line."""
    if len(vertices) < 3:
        raise InputError(where, f"a polygon needs at least 3 vertices, got {len(vertices)}")
    for k, v in enumerate(vertices):
        if not (len(v) == 2 and all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)):
            raise InputError(f"{where} vertex {k}", f"must be a finite (north, east), got {v!r}")
    m = len(vertices)
    for a in range(m):
        for b in range(a + 2, m):
            if a == 0 and b == m - 1:
                continue  # neighbours through the closing edge
            if _segments_cross(vertices[a], vertices[(a + 1) % m], vertices[b], vertices[(b + 1) % m]):
                raise InputError(where, f"the polygon's edges {a} and {b} cross: give the vertices in order around it")
    area2 = sum(vertices[k][0] * vertices[(k + 1) % m][1] - vertices[(k + 1) % m][0] * vertices[k][1]
                for k in range(m))  # fmt: skip
    if abs(area2) < 1e-6:
        raise InputError(where, "the polygon has no area (its vertices are in a line)")


def _segments_cross(p: tuple[float, float], q: tuple[float, float], r: tuple[float, float],
                    s: tuple[float, float]) -> bool:  # fmt: skip
    def orient(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2, d3, d4 = orient(r, s, p), orient(r, s, q), orient(p, q, r), orient(p, q, s)
    return d1 * d2 < 0 and d3 * d4 < 0


def polygon_obstacle(shape: Shape, vertices: Vertices, down_m: float = 0.0, height_m: float = math.inf,
                     name: str = "", where: str = "") -> Obstacle:  # fmt: skip
    """A ``prism`` or ``keep-in`` over ``vertices`` (north, east), its centre and radius worked out; a bad polygon
    is an InputError naming ``where`` (default: the obstacle)."""
    verts = tuple((float(v[0]), float(v[1])) for v in vertices)
    check_polygon(verts, where or f"obstacle {name or shape!r}")
    cn = sum(v[0] for v in verts) / len(verts)
    ce = sum(v[1] for v in verts) / len(verts)
    r = max(math.hypot(v[0] - cn, v[1] - ce) for v in verts)
    return Obstacle(shape, cn, ce, down_m, r, height_m if shape == "prism" else 0.0, name, verts)


def _polygon_offset(verts: Vertices, n: float, e: float) -> tuple[float, float, float]:
    """(signed horizontal distance to the polygon's wall, negative inside; outward unit normal n, e)."""
    best = math.inf
    bn = be = 0.0
    inside = False
    pn, pe = verts[-1]
    for qn, qe in verts:
        en, ee = qn - pn, qe - pe
        ll = en * en + ee * ee
        t = ((n - pn) * en + (e - pe) * ee) / ll
        t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
        dn, de = n - (pn + t * en), e - (pe + t * ee)
        dd = dn * dn + de * de
        if dd < best:
            best, bn, be = dd, dn, de
        if (pe > e) != (qe > e) and n < pn + (e - pe) * en / ee:  # the edge crosses the ray north of the point
            inside = not inside
        pn, pe = qn, qe
    dist = math.sqrt(best)
    if dist < 1e-9:
        return 0.0, 1.0, 0.0
    if inside:
        return -dist, -bn / dist, -be / dist
    return dist, bn / dist, be / dist


def _surface(
    shape: str, cn: float, ce: float, cd: float, r: float, h: float, n: float, e: float, d: float,
    verts: Vertices = (),
) -> tuple[float, float, float, float]:  # fmt: skip
    dn = n - cn
    de = e - ce
    if shape == "keep-in":
        if verts:
            dist, un, ue = _polygon_offset(verts, n, e)
            return -dist, -un, -ue, 0.0
        rho = math.hypot(dn, de)
        return (r - rho, -dn / rho, -de / rho, 0.0) if rho > 1e-9 else (r, 1.0, 0.0, 0.0)
    if shape in ("cylinder", "prism"):
        if shape == "prism":
            radial, un, ue = _polygon_offset(verts, n, e)
        else:
            rho = math.hypot(dn, de)
            if rho > 1e-9:
                un, ue = dn / rho, de / rho
            else:
                un, ue = 1.0, 0.0
            radial = rho - r  # > 0 outside the side wall
        top = cd - h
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


Param = tuple[str, float, float, float, float, float, Vertices]
Params = tuple[Param, ...]


def obstacle_params(obstacles: tuple[Obstacle, ...]) -> Params:
    """The obstacles as plain tuples (shape, north, east, down, radius, height, vertices), for the hot loop."""
    return tuple((ob.shape, ob.north_m, ob.east_m, ob.down_m, ob.radius_m, ob.height_m, ob.vertices)
                 for ob in obstacles)  # fmt: skip


def surfaces_at(params: Params, n: float, e: float, d: float) -> list[tuple[float, float, float, float]]:  # noqa: E501
    """Each obstacle's (surface distance, outward normal n, e, d) at point (n, e, d), from :func:`obstacle_params`.

    Spheres and domes are worked out inline (the formulas of :func:`_surface`): this runs for every
    obstacle twice a guidance step.
    """
    out = []
    sqrt = math.sqrt
    for shape, cn, ce, cd, r, h, verts in params:
        if shape != "sphere" and shape != "hemisphere":
            out.append(_surface(shape, cn, ce, cd, r, h, n, e, d, verts))
            continue
        dn, de, dd = n - cn, e - ce, d - cd
        if shape == "hemisphere" and dd > 0.0:
            dd = 0.0
        rad = sqrt(dn * dn + de * de + dd * dd)
        out.append((rad - r, dn / rad, de / rad, dd / rad) if rad >= 1e-9 else (-r, 0.0, 0.0, -1.0))
    return out


def surface_distance(param: Param, n: float, e: float, d: float) -> float:
    """One obstacle's surface distance at point (n, e, d), from its :func:`obstacle_params` tuple."""
    shape, cn, ce, cd, r, h, verts = param
    if verts or shape == "keep-in":
        return _surface(shape, cn, ce, cd, r, h, n, e, d, verts)[0]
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
        dist = _surface(ob.shape, ob.north_m, ob.east_m, ob.down_m, ob.radius_m, ob.height_m, n, e, d, ob.vertices)[0]
        if dist < best:
            best = dist
    return best
