"""The potential field in the compiled engine: :mod:`apf_mav.core.field` and the guidance's look-ahead, per flight.

A flight's obstacles are a (M, 6) array: shape code (:data:`apf_mav.batch.field.CODES`; 0: none), centre north,
east, down, radius, height. The formulas are the scalar core's, in its order (the repulsion's sums nearest surface
first).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...core.field import SIDE_DEADBAND
from ..field import CYLINDER, HEMISPHERE, NONE
from .common import GOAL_POW, GOAL_REP, HEAD_ON, INFLUENCE, K_DECAY, K_REP, LATCH, LOOKAHEAD, SWIRL, VMAX, jit


@jit
def surface(ob: Any, n: float, e: float, d: float) -> tuple[float, float, float, float]:
    """core.field._surface of obstacle ``ob`` (6,): (surface distance, outward unit normal n, e, d)."""
    code, cn, ce, cd, r, h = int(ob[0]), ob[1], ob[2], ob[3], ob[4], ob[5]
    if code == NONE:
        return math.inf, 0.0, 0.0, 0.0
    dn, de = n - cn, e - ce
    if code == CYLINDER:
        rho = math.hypot(dn, de)
        un, ue = (dn / rho, de / rho) if rho > 1e-9 else (1.0, 0.0)
        radial = rho - r
        top = cd - h
        if d < top:
            vertical, vd = top - d, -1.0
        elif d > cd:
            vertical, vd = d - cd, 1.0
        else:
            vertical = -min(d - top, cd - d)
            vd = -1.0 if (d - top) < (cd - d) else 1.0
        if radial <= 0.0 and vertical <= 0.0:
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
    if code == HEMISPHERE and dd > 0.0:
        dd = 0.0
    rad = math.sqrt(dn * dn + de * de + dd * dd)
    if rad < 1e-9:
        return -r, 0.0, 0.0, -1.0
    return rad - r, dn / rad, de / rad, dd / rad


@jit
def distance(ob: Any, n: float, e: float, d: float) -> float:
    """core.field.surface_distance of obstacle ``ob`` (the guard's hot loop)."""
    code, cn, ce, cd, r, h = int(ob[0]), ob[1], ob[2], ob[3], ob[4], ob[5]
    if code == NONE:
        return math.inf
    if code == CYLINDER:
        radial = math.sqrt((n - cn) ** 2 + (e - ce) ** 2) - r
        top = cd - h
        vertical = top - d if d < top else (d - cd if d > cd else -min(d - top, cd - d))
        if vertical <= 0.0:
            return radial if (radial > vertical or radial > 0.0) else vertical
        return vertical if radial <= 0.0 else math.sqrt(radial * radial + vertical * vertical)
    dd = d - cd
    if code == HEMISPHERE and dd > 0.0:
        dd = 0.0
    return math.sqrt((n - cn) ** 2 + (e - ce) ** 2 + dd * dd) - r


@jit
def surfaces_at(obs: Any, m: int, n: float, e: float, d: float, out: Any) -> float:
    """The first ``m`` obstacles' :func:`surface` at (n, e, d) into ``out`` (m, 4); the smallest distance."""
    low = math.inf
    for j in range(m):
        f, un, ue, ud = surface(obs[j], n, e, d)
        out[j, 0], out[j, 1], out[j, 2], out[j, 3] = f, un, ue, ud
        low = min(low, f)
    return low


@jit
def lookahead(p: Any, obs: Any, m: int, n: float, e: float, d: float, psi: float, v: float, gam: float, tas: float,
              here: float, sf: Any, sa: Any) -> tuple[float, float, float, bool]:  # fmt: skip
    """Guidance._lookahead_point: the point where the repulsion is taken, and whether it is the one ahead (its
    surfaces then in ``sa``; ``sf`` holds those here, the nearest ``here`` away)."""
    if not p[LOOKAHEAD] > 0.0:
        return n, e, d, False
    vv = min(max(v if math.isfinite(v) else 0.0, 0.0), p[VMAX])
    f = vv * tas * p[LOOKAHEAD]  # the distance flown: true airspeed
    if here - f > p[INFLUENCE]:
        return n, e, d, False
    ch, sg = math.cos(gam), math.sin(gam)
    an, ae, ad = n + f * ch * math.cos(psi), e + f * ch * math.sin(psi), d - f * sg
    if surfaces_at(obs, m, an, ae, ad, sa) < here:
        return an, ae, ad, True
    return n, e, d, False


@jit
def repulsion(p: Any, sf: Any, m: int, n: float, e: float, gn: float, ge: float, psi: float, d_goal: float,
              latched: Any, used: Any, order: Any) -> tuple[float, float, float]:  # fmt: skip
    """core.field.repulsion_and_senses (the swirl form) at (n, e) from the surfaces ``sf`` (m, 4) seen there:
    the force; the sense used for each obstacle into ``used`` (0: out of range); ``latched``: the senses latched
    so far (with ``Gains.rotation_latch``); ``order`` (m,) scratch."""
    d0, kr, k_rep = p[INFLUENCE], p[K_DECAY], p[K_REP]
    floor = math.exp(-kr * d0)
    scale = 1.0 / (1.0 - floor)
    rho = p[GOAL_REP]
    if rho > 0.0 and d_goal < rho:
        scale *= (d_goal / rho) ** p[GOAL_POW]
    k = 0
    for j in range(m):
        used[j] = 0
        if sf[j, 0] <= d0:  # in range: insert into the order by (distance, index)
            q = k
            while q > 0 and sf[order[q - 1], 0] > sf[j, 0]:
                order[q] = order[q - 1]
                q -= 1
            order[q] = j
            k += 1
    fn = fe = fd = 0.0
    cluster = 0
    ch, sh = math.cos(psi), math.sin(psi)
    latch = p[LATCH] != 0.0
    for q in range(k):
        i = order[q]
        dist, nn, ne, nd = sf[i, 0], sf[i, 1], sf[i, 2], sf[i, 3]
        x = dist if dist > 0.0 else 0.0
        mag = k_rep * (math.exp(-kr * x) - floor) * scale
        fn += mag * nn
        fe += mag * ne
        fd += mag * nd
        h = math.hypot(nn, ne)
        if h < 1e-6:
            continue
        tn, te = -ne / h, nn / h
        sense = int(latched[i]) if latch else 0
        if sense == 0 and latch:
            sense = cluster
        if sense == 0:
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
        m_t = sense * p[SWIRL] * mag * h
        if p[HEAD_ON] != 0.0:
            closing = -(nn * ch + ne * sh) / h
            m_t *= closing if closing > 0.0 else 0.0
        fn += m_t * tn
        fe += m_t * te
    return fn, fe, fd


def pack_obstacles(lists: list[Any]) -> Any:
    """Every flight's obstacles as an (N, M, 6) array (padded with code 0) for the kernels."""
    from ..field import CODES

    m = max([len(obs) for obs in lists] + [0])
    out = np.zeros((len(lists), max(m, 1), 6))
    for i, obs in enumerate(lists):
        for j, ob in enumerate(obs):
            out[i, j] = (CODES[ob.shape], ob.north_m, ob.east_m, ob.down_m, ob.radius_m, ob.height_m)
    return out
