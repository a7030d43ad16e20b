"""The potential field over arrays: :mod:`apf_mav.core.field` and the guidance's look-ahead, one row per flight.

Every flight's obstacles are padded to the longest list (code 0: none, never in range, at an infinite distance).
The formulas are the scalar core's, operation for operation (the same rounding), so that a flight here is the
flight ``apf-mav sim`` flies: :func:`surfaces` is :func:`apf_mav.core.field.surfaces_at`, :func:`distance` is
:func:`apf_mav.core.field.surface_distance`, :func:`repulsion` is :func:`apf_mav.core.field.repulsion_and_senses`
(the swirl form; its sums taken in the scalar core's order, nearest surface first).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.field import SIDE_DEADBAND, Obstacle

NONE, SPHERE, HEMISPHERE, CYLINDER = 0, 1, 2, 3
CODES = {"sphere": SPHERE, "hemisphere": HEMISPHERE, "cylinder": CYLINDER}


def unsupported_obstacle(ob: Obstacle) -> str | None:
    """Why the batch engine cannot fly beside ``ob``, or None."""
    if ob.shape not in CODES or ob.vertices:
        return f"a {ob.shape} obstacle (spheres, hemispheres and cylinders only)"
    return None


class Obstacles:
    """Every flight's obstacles as (N, M) arrays: the shape code, centre, radius and height."""

    def __init__(self, lists: list[tuple[Obstacle, ...]]) -> None:
        n = len(lists)
        m = max([len(obs) for obs in lists] + [0])
        self.n, self.m = n, m
        self.code = np.zeros((n, m), dtype=int)
        self.cn, self.ce, self.cd, self.r = (np.zeros((n, m)) for _ in range(4))
        self.h = np.zeros((n, m))
        for i, obs in enumerate(lists):
            for j, ob in enumerate(obs):
                self.code[i, j] = CODES[ob.shape]
                self.cn[i, j], self.ce[i, j], self.cd[i, j] = ob.north_m, ob.east_m, ob.down_m
                self.r[i, j], self.h[i, j] = ob.radius_m, ob.height_m
        self.any = (self.code != NONE).any(axis=1)  # (N,): a flight with obstacles
        self.ball = (self.code == SPHERE) | (self.code == HEMISPHERE)
        self.dome = self.code == HEMISPHERE
        self.tower = self.code == CYLINDER
        self.pad = self.code == NONE
        self.top = self.cd - self.h


def _vertical(top: Any, cd: Any, d: Any) -> tuple[Any, Any]:
    """A cylinder's vertical offset (> 0 above the roof or below the base) and the nearer face's normal."""
    above, below = d < top, d > cd
    inner = -np.minimum(d - top, cd - d)
    vertical = np.where(above, top - d, np.where(below, d - cd, inner))
    vd = np.where(above, -1.0, np.where(below, 1.0, np.where((d - top) < (cd - d), -1.0, 1.0)))
    return vertical, vd


def surfaces(ob: Obstacles, n: Any, e: Any, d: Any, rows: Any = None) -> tuple[Any, Any, Any, Any]:
    """(surface distance, outward normal n, e, d) of every obstacle at each flight's point (n, e, d): (N, M) each;
    with ``rows``, of those flights only (n, e, d then theirs)."""
    k = slice(None) if rows is None else rows
    cn, ce, cd, r, top = ob.cn[k], ob.ce[k], ob.cd[k], ob.r[k], ob.top[k]
    tw, pad, dome = ob.tower[k], ob.pad[k], ob.dome[k]
    with np.errstate(divide="ignore", invalid="ignore"):
        dn, de, dd = n[:, None] - cn, e[:, None] - ce, d[:, None] - cd
        # spheres and domes
        ddb = np.where(dome & (dd > 0.0), 0.0, dd)
        rad = np.sqrt(dn * dn + de * de + ddb * ddb)
        small = rad < 1e-9
        b_dist = np.where(small, -r, rad - r)
        b_n, b_e = np.where(small, 0.0, dn / rad), np.where(small, 0.0, de / rad)
        b_d = np.where(small, -1.0, ddb / rad)
        # towers (core.field._surface)
        rho = np.hypot(dn, de)
        off = rho > 1e-9
        un, ue = np.where(off, dn / rho, 1.0), np.where(off, de / rho, 0.0)
        radial = rho - r
        vertical, vd = _vertical(top, cd, d[:, None])
        dist = np.hypot(radial, vertical)
        rin, vin = radial <= 0.0, vertical <= 0.0
        side = (rin & vin & (radial >= vertical)) | (vin & ~rin)  # the side wall is the nearest face
        face = (rin & vin & ~(radial >= vertical)) | (rin & ~vin)  # the roof or the base
        t_dist = np.where(side, radial, np.where(face, vertical, dist))
        t_n = np.where(side, un, np.where(face, 0.0, un * radial / dist))
        t_e = np.where(side, ue, np.where(face, 0.0, ue * radial / dist))
        t_d = np.where(side, 0.0, np.where(face, vd, vd * vertical / dist))
    return (np.where(pad, np.inf, np.where(tw, t_dist, b_dist)), np.where(pad, 0.0, np.where(tw, t_n, b_n)),
            np.where(pad, 0.0, np.where(tw, t_e, b_e)), np.where(pad, 0.0, np.where(tw, t_d, b_d)))  # fmt: skip


def distance(ob: Obstacles, fi: Any, j: Any, n: Any, e: Any, d: Any) -> Any:
    """The surface distance of obstacle ``j`` of flight ``fi`` at (n, e, d), elementwise over 1-d arrays
    (:func:`apf_mav.core.field.surface_distance`: the guard's hot loop)."""
    code, cn, ce, cd, r = ob.code[fi, j], ob.cn[fi, j], ob.ce[fi, j], ob.cd[fi, j], ob.r[fi, j]
    xn, xe = n - cn, e - ce
    dd = d - cd
    ddb = np.where((code == HEMISPHERE) & (dd > 0.0), 0.0, dd)
    ball = np.sqrt(xn * xn + xe * xe + ddb * ddb) - r
    radial = np.sqrt(xn * xn + xe * xe) - r
    vertical, _ = _vertical(ob.top[fi, j], cd, d)
    inside = np.where(radial > vertical, radial, vertical)
    outside = np.where(radial <= 0.0, vertical, np.sqrt(radial * radial + vertical * vertical))
    tower = np.where(vertical <= 0.0, inside, outside)
    return np.where(code == CYLINDER, tower, np.where(code == NONE, np.inf, ball))


def dist3(a: tuple[Any, Any, Any], b: tuple[Any, Any, Any]) -> Any:
    """``math.dist`` over arrays: the norm in extended precision, rounded once (as CPython's is, near enough)."""
    ld = np.longdouble
    s = sum((np.asarray(x, dtype=ld) - np.asarray(y, dtype=ld)) ** 2 for x, y in zip(a, b))
    return np.sqrt(s).astype(float)


def repulsion(g: Any, sf: tuple[Any, Any, Any, Any], q: tuple[Any, Any, Any], goal: tuple[Any, Any, Any],
              psi: Any, latched: Any, d_goal: Any) -> tuple[tuple[Any, Any, Any], Any]:  # fmt: skip
    """Eq. (14) summed over each flight's obstacles at its point ``q`` (the swirl form), and the rotation sense used
    for each ((N, M): +1, -1; 0 out of range); ``sf``: the :func:`surfaces` at ``q``, ``latched``: the senses
    latched so far (0: none), ``g``: the gains as (N,) arrays (:class:`apf_mav.batch.engine._Params`). Only the
    flights with a surface in range are worked out."""
    dist = sf[0]
    near_any = (dist <= g.influence[:, None]).any(axis=1)
    zero = np.zeros(dist.shape[0])
    used = np.zeros(dist.shape, dtype=int)
    rows = np.nonzero(near_any)[0]
    if not rows.size:
        return (zero, zero.copy(), zero.copy()), used
    sub = _Rows(g, rows)
    (fn, fe, fd), u = _repulsion(sub, tuple(x[rows] for x in sf), tuple(x[rows] for x in q),  # type: ignore[arg-type]
                                 tuple(x[rows] for x in goal), psi[rows], latched[rows], d_goal[rows])  # type: ignore[arg-type]
    out = []
    for x in (fn, fe, fd):
        z = zero.copy()
        z[rows] = x
        out.append(z)
    used[rows] = u
    return (out[0], out[1], out[2]), used


class _Rows:
    """The gains of some flights only."""

    def __init__(self, g: Any, rows: Any) -> None:
        for name in ("influence", "k_rep_decay", "goal_rep", "goal_rep_power", "k_rep", "latch", "swirl", "head_on"):
            setattr(self, name, getattr(g, name)[rows])


def _repulsion(g: Any, sf: tuple[Any, Any, Any, Any], q: tuple[Any, Any, Any], goal: tuple[Any, Any, Any],
               psi: Any, latched: Any, d_goal: Any) -> tuple[tuple[Any, Any, Any], Any]:  # fmt: skip
    dist, nn, ne, nd = sf
    n, e, _ = q
    gn, ge, _ = goal
    d0 = g.influence[:, None]
    near = dist <= d0
    floor = np.exp(-g.k_rep_decay * g.influence)
    scale = 1.0 / (1.0 - floor)
    rho = g.goal_rep
    ratio = d_goal / np.where(rho > 0.0, rho, 1.0)
    scale = np.where((rho > 0.0) & (d_goal < rho), scale * np.power(ratio, g.goal_rep_power), scale)
    x = np.where(dist > 0.0, dist, 0.0)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        mag = g.k_rep[:, None] * (np.exp(-g.k_rep_decay[:, None] * x) - floor[:, None]) * scale[:, None]
        mag = np.where(near, mag, 0.0)
        h = np.hypot(nn, ne)
        swirled = near & (h >= 1e-6)
        tn, te = np.where(swirled, -ne / h, 0.0), np.where(swirled, nn / h, 0.0)
        # the side of the goal; within the dead band of a head-on approach the heading's, then right
        gdn, gde = (gn - n)[:, None], (ge - e)[:, None]
        g_h = np.hypot(gdn, gde)
        side = np.where(g_h > 1e-9, (tn * gdn + te * gde) / g_h, 0.0)
        ch, sh = np.cos(psi)[:, None], np.sin(psi)[:, None]
        by_heading = tn * ch + te * sh
        side = np.where(np.abs(side) < SIDE_DEADBAND, np.where(np.abs(by_heading) < SIDE_DEADBAND, 1.0, by_heading),
                        side)  # fmt: skip
    own = np.where(side < 0.0, -1, 1)
    order = np.argsort(np.where(near, dist, np.inf), axis=1, kind="stable")  # the scalar core's: nearest first
    rows = np.arange(dist.shape[0])[:, None]
    sw_sorted = swirled[rows, order]
    first = order[np.arange(dist.shape[0]), np.argmax(sw_sorted, axis=1)]  # the nearest swirled one: the cluster's
    f_idx = np.arange(dist.shape[0])
    cluster = np.where(latched[f_idx, first] != 0, latched[f_idx, first], own[f_idx, first])
    sense = np.where(latched != 0, latched, np.where(g.latch[:, None], cluster[:, None], own))
    used = np.where(swirled, sense, 0)
    m_t = sense * g.swirl[:, None] * mag * h
    closing = np.where(swirled, -(nn * ch + ne * sh) / np.where(swirled, h, 1.0), 0.0)
    m_t = np.where(g.head_on[:, None], m_t * np.where(closing > 0.0, closing, 0.0), m_t)
    m_t = np.where(swirled, m_t, 0.0)

    def total(radial: Any, tangential: Any | None) -> Any:
        a = radial[rows, order]
        parts = [np.zeros((dist.shape[0], 1)), a] if tangential is None else \
            [np.zeros((dist.shape[0], 1)), np.stack([a, tangential[rows, order]], axis=2).reshape(a.shape[0], -1)]
        return np.cumsum(np.concatenate(parts, axis=1), axis=1)[:, -1]  # one after another, as the scalar sum

    return (total(mag * nn, m_t * tn), total(mag * ne, m_t * te), total(mag * nd, None)), used


def lookahead(g: Any, ob: Obstacles, pos: tuple[Any, Any, Any], sf: tuple[Any, Any, Any, Any], v: Any, gam: Any,
              psi: Any, vmax: Any) -> tuple[tuple[Any, Any, Any], tuple[Any, Any, Any, Any]]:  # fmt: skip
    """Where each flight's repulsion is taken and the surfaces seen from there (Guidance._lookahead_point): the point
    ``lookahead_s`` ahead on the velocity where that is nearer a surface."""
    vv = np.minimum(np.maximum(np.where(np.isfinite(v), v, 0.0), 0.0), vmax)
    f = vv * 1.0 * g.lookahead
    ch, sg = np.cos(gam), np.sin(gam)
    n, e, d = pos
    here = sf[0].min(axis=1)
    ahead = (n + f * ch * np.cos(psi), e + f * ch * np.sin(psi), d - f * sg)
    rows = np.nonzero((g.lookahead > 0.0) & ~(here - f > g.influence))[0]  # something in reach from here or ahead
    if not rows.size:
        return pos, sf
    sa = surfaces(ob, *(x[rows] for x in ahead), rows=rows)
    use = sa[0].min(axis=1) < here[rows]
    go = rows[use]
    q = tuple(x.copy() for x in pos)
    out = tuple(x.copy() for x in sf)
    for a, b in zip(q, ahead):
        a[go] = b[go]
    for a, b in zip(out, sa):
        a[go] = b[use]
    return q, out  # type: ignore[return-value]
