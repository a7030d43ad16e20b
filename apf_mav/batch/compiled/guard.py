"""The last-resort safety layer in the compiled engine: :class:`apf_mav.core.guard.Guard` per flight, its order of
evaluation kept (the sphere tracing, the escapes' ranking), so that the first conflict and the clearance come out
as the scalar core's.

A command is a 6-tuple (thrust, bank, flight-path angle, heading, speed, load factor); the guard's state is
(escape index, 0: none; the held flight-path angle; the held bank).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...core.guard import _DEVIATION, LAST_RESORT, STICK
from .common import (
    BMAX,
    BMIN,
    FLOOR,
    FLOOR_TAU,
    G_DT,
    G_MARGIN,
    G_N,
    G_RELEASE,
    G_WAIT,
    GMAX,
    GMIN,
    GRAV,
    MASS,
    NMAX,  # fmt: skip
    OM_V,
    TAU_B,
    TAU_G,
    TMAX,
    TMIN,
    V_FLOOR,
    VMAX,
    WEIGHT,
    drag,
    jit,
    protection,
    wrap,
)
from .field import distance

DEVIATION = np.array(_DEVIATION, dtype=np.float64)
NE = len(_DEVIATION)


@jit
def mean_speed(p: Any, v: float, v_c: float, bank: float, gamma: float) -> float:
    """Guard.mean_speed."""
    dr = drag(p, v, math.cos(gamma) / math.cos(bank))
    weight = p[WEIGHT] * math.sin(gamma)
    want = dr + p[OM_V] * p[MASS] * (v_c - v) + weight
    thrust = min(max(want, p[TMIN]), p[TMAX])
    a = (thrust - dr - weight) / p[MASS]
    v_bar = v + 0.5 * a * min(p[G_N] * p[G_DT], 1.0 / p[OM_V] if thrust == want else math.inf)
    return min(max(v_bar, 1.0), p[VMAX])


@jit
def pieces(p: Any, o: Any, v: float, bank: float, gamma: float, out: Any) -> int:
    """guard._Path's pieces from origin ``o`` (n, e, d, psi, phi, gam) at true airspeed ``v`` into ``out`` (3, 10):
    (start, north, east, up, heading, turn rate, horizontal speed, climb rate, sin and cos of the heading); how
    many."""
    tb, tg = p[TAU_B], p[TAU_G]
    w0, w1 = p[GRAV] * math.tan(o[4]) / v, p[GRAV] * math.tan(bank) / v
    c0h, c0v = v * math.cos(o[5]), v * math.sin(o[5])
    c1h, c1v = v * math.cos(gamma), v * math.sin(gamma)
    e1, e2 = min(tb, tg), max(tb, tg)
    ends = (e1, e2, math.inf) if tb != tg else (e1, math.inf, math.inf)
    t, n, e, u, psi = 0.0, 0.0, 0.0, 0.0, o[3]
    k = 0
    for end in ends:
        w = w0 if t < tb else w1
        vh, vz = (c0h, c0v) if t < tg else (c1h, c1v)
        s, c = math.sin(psi), math.cos(psi)
        row = out[k]
        row[0], row[1], row[2], row[3], row[4] = t, n, e, u, psi
        row[5], row[6], row[7], row[8], row[9] = w, vh, vz, s, c
        k += 1
        if end == math.inf:
            break
        dn, de = arc(psi, w, vh, end - t, s, c)
        n, e, u, psi, t = n + dn, e + de, u + vz * (end - t), psi + w * (end - t), end
    return k


@jit
def arc(psi: float, w: float, vh: float, t: float, s: float, c: float) -> tuple[float, float]:
    if -1e-6 < w < 1e-6:
        return vh * t * c, vh * t * s
    r = vh / w
    return r * (math.sin(psi + w * t) - s), r * (c - math.cos(psi + w * t))


@jit
def _piece(pc: Any, k: int, t: float) -> int:
    q = k - 1
    while q > 0 and pc[q, 0] > t:
        q -= 1
    return q


@jit
def at(o: Any, pc: Any, k: int, t: float) -> tuple[float, float, float]:
    """_Path.at: the position ``t`` s ahead."""
    q = _piece(pc, k, t)
    tt = t - pc[q, 0]
    dn, de = arc(pc[q, 4], pc[q, 5], pc[q, 6], tt, pc[q, 8], pc[q, 9])
    return o[0] + pc[q, 1] + dn, o[1] + pc[q, 2] + de, o[2] - pc[q, 3] - pc[q, 7] * tt


@jit
def predict(p: Any, obs: Any, m: int, o: Any, f0: Any, v: float, tas: float, bank: float, gamma: float, v_c: float,
            n: int, pc: Any, cache: Any) -> tuple[int, float]:  # fmt: skip
    """Guard.predict from origin ``o`` at equivalent airspeed ``v`` (``tas``: true over equivalent) toward the speed
    command ``v_c`` (NaN: held), ``n`` samples: (first conflict 1..n, n + 1 none; the clearance evaluated). ``pc``,
    ``cache`` scratch."""
    dt = p[G_DT]
    if not math.isnan(v_c):
        v = mean_speed(p, v, v_c, bank, gamma)
    v = v * tas  # Guard.flown_speed: the path is flown in true airspeed
    step = v * dt
    thr = p[G_MARGIN] + 0.5 * v * dt
    k_p = pieces(p, o, v, bank, gamma, pc)
    for k in range(n + 1):
        cache[k, 0] = math.nan
    conflict = n + 1
    clear = math.inf
    for j in range(m):
        f = f0[j]
        k = int((f - thr) / step) + 1 if f > thr else 1
        while k < conflict and k <= n:
            if math.isnan(cache[k, 0]):
                cache[k, 0], cache[k, 1], cache[k, 2] = at(o, pc, k_p, k * dt)
            f = distance(obs[j], cache[k, 0], cache[k, 1], cache[k, 2])
            if f < clear:
                clear = f
            if f < thr:
                conflict = k
                break
            k += int((f - thr) / step) + 1
    return conflict, clear


@jit
def escapes(p: Any, d: float, v: float, tas: float, c_bank: float, c_gamma: float, c_speed: float, gamma: float,
            bank: float, out: Any) -> None:  # fmt: skip
    """Guard._escapes into ``out`` (8, 3): (bank, flight-path angle, offered); ``gamma``, ``bank`` NaN: the APF's."""
    w = protection(p, v)
    lim = 0.5 + 0.5 * w if w < 1.0 else 1.0
    climb = p[GMAX] * w
    v_end = 2.0 * mean_speed(p, v, max(c_speed, p[V_FLOOR]), 0.0, climb) - v
    climb = p[GMAX] * min(w, protection(p, v_end))
    gam = c_gamma if math.isnan(gamma) else min(gamma, climb)
    vt = v * tas
    if p[FLOOR] > 0.0:
        sink = max(-d - p[FLOOR], 0.0) / p[FLOOR_TAU]
        gam = max(gam, -math.asin(min(sink / vt, 1.0)))
    alt_end = -d + vt * p[G_N] * p[G_DT] * math.sin(p[GMIN])
    descend = not alt_end < max(p[FLOOR], 0.0) + p[G_MARGIN]
    lo, hi = p[BMIN] * lim, p[BMAX] * lim
    lb = c_bank if math.isnan(bank) else bank
    level = lo if lb < lo else (hi if lb > hi else lb)
    rows = ((c_bank, c_gamma, 1.0), (hi, gam, 1.0), (lo, gam, 1.0), (0.0, climb, 1.0),
            (0.0, p[GMIN], 1.0 if descend else 0.0), (level, 0.0, 1.0), (hi, climb, 1.0), (lo, climb, 1.0))
    for i in range(8):
        out[i, 0], out[i, 1], out[i, 2] = rows[i]


@jit
def command(p: Any, gam: float, psi: float, v: float, tas: float, c_speed: float, bank: float,
            gamma: float) -> tuple[float, float, float, float, float, float]:  # fmt: skip
    """Guard._command: the escape (``bank``, ``gamma``) as a command."""
    v_c = max(c_speed, p[V_FLOOR])
    n_c = min(math.cos(gamma) / math.cos(bank), p[NMAX])
    heading = psi + p[GRAV] * math.tan(bank) / (v * tas) * p[G_N] * p[G_DT]
    thrust = drag(p, v, n_c) + p[OM_V] * p[MASS] * (v_c - v) + p[WEIGHT] * math.sin(gam) + 0.0
    w = protection(p, v)
    if w < 1.0 and thrust < p[TMAX]:
        thrust += (p[TMAX] - thrust) * (1.0 - w)
    thrust = min(max(thrust, p[TMIN]), p[TMAX])
    return thrust, bank, gamma, wrap(heading), v_c, n_c


@jit
def _later(p: Any, o: Any, v_bar: float, bank: float, gamma: float, t: float, pc: Any, out: Any) -> None:
    """_Path.state: the origin ``t`` s ahead into ``out`` (n, e, d, psi, phi, gam)."""
    k = pieces(p, o, v_bar, bank, gamma, pc)
    out[0], out[1], out[2] = at(o, pc, k, t)
    q = _piece(pc, k, t)
    out[3] = wrap(pc[q, 4] + pc[q, 5] * (t - pc[q, 0]))
    out[4] = bank + (o[4] - bank) * math.exp(-t / p[TAU_B])
    out[5] = gamma + (o[5] - gamma) * math.exp(-t / p[TAU_G])


@jit
def can_wait(p: Any, obs: Any, m: int, o: Any, v: float, tas: float, cmd: Any, sc: Any) -> bool:
    """Guard.can_wait: after ``guard_wait_s`` more of ``cmd``, some escape (the command included) still clear over
    the horizon. ``sc``: the scratch arrays of :func:`apply`."""
    pc, cache, later, f0, cands = sc
    wait = p[G_WAIT]
    if wait <= 0.0:
        return False
    v_bar = mean_speed(p, v, cmd[4], cmd[1], cmd[2]) * tas  # true
    _later(p, o, v_bar, cmd[1], cmd[2], wait, pc, later)
    for j in range(m):
        f0[j] = distance(obs[j], later[0], later[1], later[2])
    vl = min(max(v_bar / tas, 1.0), p[VMAX])  # the estimate there: equivalent (as _Path.state gives it)
    escapes(p, later[2], vl, tas, cmd[1], cmd[2], cmd[4], math.nan, math.nan, cands)
    n = int(p[G_N])
    v_c = max(cmd[4], p[V_FLOOR])
    for i in range(NE):
        if cands[i, 2] != 0.0 and predict(p, obs, m, later, f0, vl, tas, cands[i, 0], cands[i, 1], v_c, n, pc,
                                          cache)[0] > n:  # fmt: skip
            return True
    return False


@jit
def scratch(m: int, n_max: int) -> tuple[Any, Any, Any, Any, Any]:
    """The arrays :func:`apply` works in, for ``m`` obstacles and horizons up to ``n_max`` samples."""
    return np.empty((3, 10)), np.empty((2 * n_max + 2, 3)), np.empty(6), np.empty(max(m, 1)), np.empty((NE, 3))


@jit
def _beats(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> bool:
    """(a0, a1, a2) > (b0, b1, b2), lexicographically."""
    if a0 != b0:
        return a0 > b0
    if a1 != b1:
        return a1 > b1
    return a2 > b2


@jit
def apply(p: Any, obs: Any, m: int, o: Any, v_est: float, tas: float, cmd: Any, state: Any, f0: Any,
          sc: Any) -> Any:  # fmt: skip
    """Guard.apply: the command to fly (``cmd`` or an escape, a 6-tuple) and the guard's new state in ``state``
    (escape, gamma, bank); ``o`` the estimate's origin (n, e, d, psi, phi, gam), ``v_est`` its equivalent airspeed,
    ``tas`` true over equivalent."""
    pc, cache, _, _, cands = sc
    v = min(max(v_est, 1.0), p[VMAX])
    vt = v * tas
    n = int(p[G_N])
    thr = p[G_MARGIN] + 0.5 * vt * p[G_DT]
    low = math.inf
    for j in range(m):
        low = min(low, f0[j])
    if m == 0 or low >= thr + n * vt * p[G_DT]:
        state[0] = 0.0
        return cmd
    running = int(state[0])
    own_k, own_c = predict(p, obs, m, o, f0, v, tas, cmd[1], cmd[2], cmd[4], n, pc, cache)
    if own_k > n and (running == 0 or own_c >= thr + p[G_RELEASE]):
        state[0] = 0.0
        return cmd
    v_c = max(cmd[4], p[V_FLOOR])
    held_ok = False
    h_bank = h_gam = 0.0
    if running != 0:  # a bank escape holds the flight-path angle it engaged with, within today's limits
        escapes(p, o[2], v, tas, cmd[1], cmd[2], cmd[4], state[1], state[2], cands)
        held_ok = cands[running, 2] != 0.0
        h_bank, h_gam = cands[running, 0], cands[running, 1]
        if held_ok and predict(p, obs, m, o, f0, v, tas, h_bank, h_gam, v_c, n, pc, cache)[0] > n:
            return command(p, o[5], o[3], v, tas, cmd[4], h_bank, h_gam)  # the running escape is still clear: keep it
    if running == 0 and can_wait(p, obs, m, o, v, tas, cmd, sc):
        state[0] = 0.0
        return cmd
    escapes(p, o[2], v, tas, cmd[1], cmd[2], cmd[4], math.nan, math.nan, cands)
    if held_ok:
        cands[running, 0], cands[running, 1], cands[running, 2] = h_bank, h_gam, 1.0
    long = 2 * n
    own_k, own_c = predict(p, obs, m, o, f0, v, tas, cmd[1], cmd[2], cmd[4], long, pc, cache)
    b0, b1, b2 = float(own_k), -math.inf, own_c
    best = 0
    for i in range(1, NE):
        if i == LAST_RESORT and b0 > n:  # something gentler is clear over the horizon
            break
        if cands[i, 2] == 0.0:
            continue
        k, c = predict(p, obs, m, o, f0, v, tas, cands[i, 0], cands[i, 1], v_c, long, pc, cache)
        kk = k
        if running != 0 and i == running:  # the running escape is left only for one STICK samples better
            kk = min(k + STICK, n) if k <= n else k + STICK
        if k > long:
            a0, a1, a2 = float(kk), -DEVIATION[i], 0.0
        else:
            a0, a1, a2 = float(kk), -math.inf, c
        if _beats(a0, a1, a2, b0, b1, b2):
            b0, b1, b2, best = a0, a1, a2, i
    if best == 0 or (b0 <= n and n < own_k):
        state[0] = 0.0
        return cmd
    bank, gamma = cands[best, 0], cands[best, 1]
    state[0], state[1], state[2] = float(best), gamma, bank
    return command(p, o[5], o[3], v, tas, cmd[4], bank, gamma)
