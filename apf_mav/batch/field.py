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

from ..core.airframe import Airframe
from ..core.field import SIDE_DEADBAND, Obstacle
from ..core.gains import Gains

NONE, SPHERE, HEMISPHERE, CYLINDER = 0, 1, 2, 3
CODES = {"sphere": SPHERE, "hemisphere": HEMISPHERE, "cylinder": CYLINDER}


def unsupported_obstacle(ob: Obstacle) -> str | None:
    """Why the batch engine cannot fly beside ``ob``, or None."""
    if ob.shape not in CODES or ob.vertices:
        return f"a {ob.shape} obstacle (spheres, hemispheres and cylinders only)"
    return None


def unsupported_guidance(af: Airframe, g: Gains, obstacles: tuple[Obstacle, ...]) -> str | None:
    """Why the batch engines' guidance step (and the bridge's compiled one) does not fly this airframe, these gains
    beside these obstacles, or None: what :class:`apf_mav.core.guidance.Guidance` does that they do not."""
    for ob in obstacles:
        why = unsupported_obstacle(ob)
        if why is not None:
            return why
    checks = (
        (bool(obstacles) and g.repulsion != "swirl", f"gains.repulsion = {g.repulsion!r} (the swirl form only)"),
        (g.escape_after_s > 0.0, "gains.escape_after_s > 0"),
        (g.capture_pass_radii > 0.0, "gains.capture_pass_radii > 0"),
    )
    for bad, what in checks:
        if bad:
            return what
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
        self._kinds: Any = None

    def take(self, rows: Any) -> Obstacles:
        """The obstacles of the flights ``rows`` alone."""
        out = object.__new__(Obstacles)
        for name, x in vars(self).items():
            setattr(out, name, x[rows] if isinstance(x, np.ndarray) and x.ndim and x.shape[0] == self.n else x)
        out.n, out._kinds = len(rows), None
        return out

    def kinds(self, rows: Any = None) -> tuple[_Kind, _Kind]:
        """The spheres and domes, and the towers, among the flights ``rows`` (None: all, kept)."""
        if rows is None and self._kinds is not None:
            return self._kinds  # type: ignore[no-any-return]
        out = (_Kind(self, self.ball, rows), _Kind(self, self.tower, rows))
        if rows is None:
            self._kinds = out
        return out


def _vertical(top: Any, cd: Any, d: Any) -> tuple[Any, Any]:
    """A cylinder's vertical offset (> 0 above the roof or below the base) and the nearer face's normal."""
    above, below = d < top, d > cd
    inner = -np.minimum(d - top, cd - d)
    vertical = np.where(above, top - d, np.where(below, d - cd, inner))
    vd = np.where(above, -1.0, np.where(below, 1.0, np.where((d - top) < (cd - d), -1.0, 1.0)))
    return vertical, vd


def surfaces(ob: Obstacles, n: Any, e: Any, d: Any, rows: Any = None) -> tuple[Any, Any, Any, Any]:
    """(surface distance, outward normal n, e, d) of every obstacle at each flight's point (n, e, d): (N, M) each;
    with ``rows``, of those flights only (n, e, d then theirs). Spheres and domes, and towers, each worked out
    where they are (:meth:`Obstacles.kinds`)."""
    size = (len(n), ob.m)
    dist, out_n, out_e, out_d = np.full(size, np.inf), np.zeros(size), np.zeros(size), np.zeros(size)
    fd, fn, fe, fdd = dist.reshape(-1), out_n.reshape(-1), out_e.reshape(-1), out_d.reshape(-1)
    balls, towers = ob.kinds(rows)
    with np.errstate(divide="ignore", invalid="ignore"):
        if balls.at.size:  # spheres and domes (core.field.surfaces_at)
            i, r = balls.row, balls.r
            dn, de, dd = n[i] - balls.cn, e[i] - balls.ce, d[i] - balls.cd
            ddb = np.where(balls.dome & (dd > 0.0), 0.0, dd)
            rad = np.sqrt(dn * dn + de * de + ddb * ddb)
            small = rad < 1e-9
            at = balls.at
            fd[at] = np.where(small, -r, rad - r)
            fn[at], fe[at] = np.where(small, 0.0, dn / rad), np.where(small, 0.0, de / rad)
            fdd[at] = np.where(small, -1.0, ddb / rad)
        if towers.at.size:  # towers (core.field._surface)
            i = towers.row
            dn, de = n[i] - towers.cn, e[i] - towers.ce
            rho = np.hypot(dn, de)
            off = rho > 1e-9
            un, ue = np.where(off, dn / rho, 1.0), np.where(off, de / rho, 0.0)
            radial = rho - towers.r
            vertical, vd = _vertical(towers.top, towers.cd, d[i])
            corner = np.hypot(radial, vertical)
            rin, vin = radial <= 0.0, vertical <= 0.0
            side = (rin & vin & (radial >= vertical)) | (vin & ~rin)  # the side wall is the nearest face
            face = (rin & vin & ~(radial >= vertical)) | (rin & ~vin)  # the roof or the base
            at = towers.at
            fd[at] = np.where(side, radial, np.where(face, vertical, corner))
            fn[at] = np.where(side, un, np.where(face, 0.0, un * radial / corner))
            fe[at] = np.where(side, ue, np.where(face, 0.0, ue * radial / corner))
            fdd[at] = np.where(side, 0.0, np.where(face, vd, vd * vertical / corner))
    return dist, out_n, out_e, out_d


class _Kind:
    """The obstacles of one kind among some flights, flat: each one's row (in the flights asked for), its place in
    the (rows, M) grid, and its numbers."""

    def __init__(self, ob: Obstacles, mask: Any, rows: Any) -> None:
        i, j = np.nonzero(mask if rows is None else mask[rows])
        g = i if rows is None else rows[i]
        self.row, self.at = i, i * ob.m + j
        self.cn, self.ce, self.cd, self.r = ob.cn[g, j], ob.ce[g, j], ob.cd[g, j], ob.r[g, j]
        self.top, self.dome = ob.top[g, j], ob.dome[g, j]


def distance(ob: Obstacles, fi: Any, j: Any, n: Any, e: Any, d: Any) -> Any:
    """The surface distance of obstacle ``j`` of flight ``fi`` at (n, e, d), elementwise over 1-d arrays
    (:func:`apf_mav.core.field.surface_distance`: the guard's hot loop)."""
    code = ob.code[fi, j]
    out = np.full(code.shape, np.inf)
    tw = code == CYLINDER
    ba = ~tw & (code != NONE)
    if ba.any():
        f, k = fi[ba], j[ba]
        xn, xe, dd = n[ba] - ob.cn[f, k], e[ba] - ob.ce[f, k], d[ba] - ob.cd[f, k]
        dd = np.where(ob.dome[f, k] & (dd > 0.0), 0.0, dd)
        out[ba] = np.sqrt(xn * xn + xe * xe + dd * dd) - ob.r[f, k]
    if tw.any():
        f, k = fi[tw], j[tw]
        xn, xe = n[tw] - ob.cn[f, k], e[tw] - ob.ce[f, k]
        radial = np.sqrt(xn * xn + xe * xe) - ob.r[f, k]
        vertical, _ = _vertical(ob.top[f, k], ob.cd[f, k], d[tw])
        inside = np.where(radial > vertical, radial, vertical)
        outside = np.where(radial <= 0.0, vertical, np.sqrt(radial * radial + vertical * vertical))
        out[tw] = np.where(vertical <= 0.0, inside, outside)
    return out


def dist3(a: tuple[Any, Any, Any], b: tuple[Any, Any, Any]) -> Any:
    """``math.dist`` over arrays: the norm in extended precision, rounded once (as CPython's is, near enough)."""
    ld = np.longdouble
    s = sum((np.asarray(x, dtype=ld) - np.asarray(y, dtype=ld)) ** 2 for x, y in zip(a, b))
    return np.sqrt(s).astype(float)


def repulsion(g: Any, sf: tuple[Any, Any, Any, Any], q: tuple[Any, Any, Any], goal: tuple[Any, Any, Any],
              psi: Any, latched: Any, d_goal: Any) -> tuple[tuple[Any, Any, Any], Any]:  # fmt: skip
    """Eq. (14) summed over each flight's obstacles at its point ``q`` (the swirl form), and the rotation sense used
    for each ((N, M): +1, -1; 0 out of range); ``sf``: the :func:`surfaces` at ``q``, ``latched``: the senses
    latched so far (0: none), ``g``: the gains as (N,) arrays (:class:`apf_mav.batch.params.Params`). Only the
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
