"""The last-resort safety layer over arrays: :class:`apf_mav.core.guard.Guard`, one row per flight.

The same predictions (each lag as its equivalent delay, the closed-form path sampled every ``guard_step_s``), the
same sphere tracing on the sample grid and the same choice among the escapes, operation for operation. The scalar
guard traces the obstacles one after another and stops each at the first conflict found so far; here every
obstacle is traced at once, to its own first conflict, and the samples the scalar guard would not have reached
are then masked out: the first conflict and the clearance come out the same (the clearance is the smallest
surface distance *evaluated*, so the evaluated set must be the scalar one, not merely a superset).

The stages run on shrinking sets of flights, as the scalar guard returns early: far from every surface nothing
is predicted; a clear command costs one prediction; only a flight in conflict predicts its escapes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..core.guard import _DEVIATION, ESCAPES, LAST_RESORT, STICK
from .field import Obstacles, distance

Arrays = dict[str, Any]


def protection(p: Any, fi: Any, v: Any) -> Any:
    """law.speed_protection for flights ``fi`` at airspeeds ``v``."""
    band = p.protect[fi]
    w = (v - p.vmin[fi]) / np.where(band > 0.0, band, 1.0)
    return np.where(band <= 0.0, 1.0, np.where(w >= 1.0, 1.0, np.where(w > 0.0, w, 0.0)))


def drag(p: Any, fi: Any, v: Any, n: Any) -> Any:
    q_s = 0.5 * p.rho[fi] * v * v * p.area[fi]
    return q_s * p.cd0[fi] + p.k_ind[fi] * (n * p.weight[fi]) ** 2 / q_s


def mean_speed(p: Any, fi: Any, v: Any, v_c: Any, bank: Any, gamma: Any) -> Any:
    """Guard.mean_speed: the airspeed averaged over the horizon."""
    dr = drag(p, fi, v, np.cos(gamma) / np.cos(bank))
    weight = p.weight[fi] * np.sin(gamma)
    want = dr + p.om_v[fi] * p.mass[fi] * (v_c - v) + weight
    thrust = np.minimum(np.maximum(want, p.tmin[fi]), p.tmax[fi])
    a = (thrust - dr - weight) / p.mass[fi]
    span = np.minimum(p.g_n[fi] * p.g_dt[fi], np.where(thrust == want, 1.0 / p.om_v[fi], np.inf))
    return np.minimum(np.maximum(v + 0.5 * a * span, 1.0), p.vmax[fi])


def _arc(psi: Any, w: Any, vh: Any, t: Any, sin_psi: Any, cos_psi: Any) -> tuple[Any, Any]:
    """guard._arc over arrays, sin and cos of ``psi`` given."""
    straight = (-1e-6 < w) & (w < 1e-6)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = vh / w
        turn_n, turn_e = r * (np.sin(psi + w * t) - sin_psi), r * (cos_psi - np.cos(psi + w * t))
    return np.where(straight, vh * t * cos_psi, turn_n), np.where(straight, vh * t * sin_psi, turn_e)


class Paths:
    """The closed-form paths (guard._Path) of P held commands: ``o`` the origins (n, e, d, psi, phi, gam), ``fi``
    each path's flight, ``v`` its true airspeed. Each path is up to three pieces of constant turn and climb, split
    where the lags' equivalent delays end: ``tab`` (P, 3, 10) holds each piece's start time, position (north, east,
    up), heading, turn rate, horizontal speed, climb rate and the heading's sine and cosine."""

    def __init__(self, p: Any, fi: Any, o: tuple[Any, ...], v: Any, bank: Any, gamma: Any) -> None:
        self.fi, self.o, self.v, self.bank, self.gamma = fi, o, v, bank, gamma
        _, _, _, psi0, phi0, gam0 = o
        grav = p.grav[fi]
        self.tb, self.tg = tb, tg = p.tau_b[fi], p.tau_g[fi]
        self.phi0, self.gam0 = phi0, gam0
        w0, w1 = grav * np.tan(phi0) / v, grav * np.tan(bank) / v
        c0 = (v * np.cos(gam0), v * np.sin(gam0))
        c1 = (v * np.cos(gamma), v * np.sin(gamma))
        e1, e2 = np.minimum(tb, tg), np.maximum(tb, tg)
        self.e1, self.e2, self.three = e1, e2, tb != tg
        zero = np.zeros_like(v)
        # piece 0 from t = 0; piece 1 from e1; piece 2 from e2 (when the lags differ)
        wa = np.where(e1 < tb, w0, w1)
        vha, vza = np.where(e1 < tg, c0[0], c1[0]), np.where(e1 < tg, c0[1], c1[1])
        s0, k0 = np.sin(psi0), np.cos(psi0)
        dn, de = _arc(psi0, w0, c0[0], e1 - 0.0, s0, k0)
        n1, ea1, u1, psi1 = zero + dn, zero + de, zero + c0[1] * (e1 - 0.0), psi0 + w0 * (e1 - 0.0)
        s1, k1 = np.sin(psi1), np.cos(psi1)
        dn, de = _arc(psi1, wa, vha, e2 - e1, s1, k1)
        n2, ea2, u2, psi2 = n1 + dn, ea1 + de, u1 + vza * (e2 - e1), psi1 + wa * (e2 - e1)
        self.tab = np.stack([np.stack(x, axis=1) for x in (
            (zero, zero, zero, zero, psi0, w0, c0[0], c0[1], s0, k0),
            (e1, n1, ea1, u1, psi1, wa, vha, vza, s1, k1),
            (e2, n2, ea2, u2, psi2, w1, c1[0], c1[1], np.sin(psi2), np.cos(psi2)))], axis=1)  # fmt: skip

    def take(self, k: Any) -> Paths:
        """The paths ``k`` alone."""
        out = Paths.__new__(Paths)
        for name, x in vars(self).items():
            setattr(out, name, x[k] if isinstance(x, np.ndarray) else x)
        out.o = tuple(x[k] for x in self.o)
        return out

    def _piece(self, t: Any) -> Any:
        """Each time's piece (the last to start at or before it): (..., 10)."""
        if np.ndim(t) > 1:
            e1, e2, three = self.e1[:, None], self.e2[:, None], self.three[:, None]
            rows = np.arange(len(self.v))[:, None]
        else:
            e1, e2, three = self.e1, self.e2, self.three
            rows = np.arange(len(self.v))
        k = (t >= e1).astype(int) + (three & (t >= e2))
        return self.tab[rows, k]

    def at(self, t: Any) -> tuple[Any, Any, Any]:
        """Positions ``t`` s ahead (t: (P,) or (P, K))."""
        pc = self._piece(t)
        t0, n, e, u, psi, w, vh, vz, sp, cp = (pc[..., i] for i in range(10))
        dn, de = _arc(psi, w, vh, t - t0, sp, cp)
        pn, pe, pd = self.o[0], self.o[1], self.o[2]
        if np.ndim(t) > np.ndim(pn):
            pn, pe, pd = pn[..., None], pe[..., None], pd[..., None]
        return pn + n + dn, pe + e + de, pd - u - vz * (t - t0)

    def state(self, t: Any) -> tuple[Any, ...]:
        """The origin ``t`` s ahead (n, e, d, psi, phi, gam): guard._Path.state."""
        n, e, d = self.at(t)
        pc = self._piece(t)
        psi = pc[..., 4] + pc[..., 5] * (t - pc[..., 0])
        bank = self.bank + (self.phi0 - self.bank) * np.exp(-t / self.tb)
        gamma = self.gamma + (self.gam0 - self.gamma) * np.exp(-t / self.tg)
        return n, e, d, np.remainder(psi + math.pi, 2.0 * math.pi) - math.pi, bank, gamma


def predict(p: Any, ob: Obstacles, paths: Paths, f0: Any, horizon: Any) -> tuple[Any, Any, Any, Any]:
    """Guard.predict of every path over ``horizon`` samples (P,) against the obstacles at distances ``f0`` (P, M)
    from its origin: (first conflict, clearance) over the flight's own ``g_n`` samples and over the horizon.

    The pairs (path, obstacle) whose surface is within reach of the horizon are evaluated at every sample at
    once; the sphere tracing then walks each pair's chain of samples over those values (k -> k + the clearance
    over the sample's length, + 1), to the pair's first conflict."""
    fi, v = paths.fi, paths.v
    dt, n_own = p.g_dt[fi], p.g_n[fi]
    step = v * dt
    thr = p.g_margin[fi] + 0.5 * v * dt
    P, M = f0.shape
    with np.errstate(invalid="ignore"):
        k0 = np.where(f0 > thr[:, None], np.floor((f0 - thr[:, None]) / step[:, None]) + 1.0, 1.0)
    pi, ji = np.nonzero(np.isfinite(f0) & (k0 <= horizon[:, None]))
    conflict = horizon + 1.0
    clear = np.full(P, np.inf)
    if not pi.size:
        return np.minimum(conflict, n_own + 1.0), clear.copy(), conflict, clear
    kmax = int(horizon[pi].max())
    ks = np.arange(1, kmax + 1, dtype=float)
    used = np.unique(pi)
    pn, pe, pd = paths.take(used).at(ks[None, :] * dt[used][:, None])  # (paths with a pair, K)
    row = np.searchsorted(used, pi)
    q = pi.size
    f = distance(ob, np.repeat(fi[pi], kmax), np.repeat(ji, kmax), pn[row].ravel(), pe[row].ravel(),
                 pd[row].ravel()).reshape(q, kmax)  # fmt: skip
    thr_q, step_q, hor_q = thr[pi], step[pi], horizon[pi]
    hop = np.floor((f - thr_q[:, None]) / step_q[:, None]) + 1.0  # the next sample the bound lets the trace skip to
    hit = f < thr_q[:, None]
    on_chain = np.zeros((q, kmax), dtype=bool)
    first = np.full(q, np.inf)
    cur = k0[pi, ji].astype(int)
    alive = np.arange(q)
    while alive.size:
        c = cur[alive] - 1
        on_chain[alive, c] = True
        h = hit[alive, c]
        first[alive[h]] = c[h] + 1.0
        nxt = cur[alive] + hop[alive, c].astype(int)
        keep = ~h & (nxt <= hor_q[alive])
        cur[alive] = nxt
        alive = alive[keep]
    own = np.full((P, M), np.inf)
    own[pi, ji] = first
    acc = np.minimum.accumulate(own, axis=1)
    before = np.concatenate([np.full((P, 1), np.inf), acc[:, :-1]], axis=1)  # the conflict found before obstacle j
    conflict = np.minimum(horizon + 1.0, acc[:, -1])
    conflict_own = np.where(conflict <= n_own, conflict, n_own + 1.0)
    kk = np.broadcast_to(np.arange(1, kmax + 1, dtype=float), (q, kmax))
    lim = np.minimum(before[pi, ji], hor_q + 1.0)[:, None]
    ok = on_chain & (kk < lim)
    fm = np.where(ok, f, np.inf).min(axis=1)
    np.minimum.at(clear, pi, fm)
    clear_own = np.full(P, np.inf)
    fm = np.where(ok & (kk < n_own[pi][:, None] + 1.0), f, np.inf).min(axis=1)
    np.minimum.at(clear_own, pi, fm)
    return conflict_own, clear_own, conflict, clear


def _in_reach(p: Any, fi: Any, v: Any, f0: Any, horizon: Any) -> Any:
    """Whether some surface is near enough that the path at ``v`` may meet it within ``horizon`` samples (the test
    :func:`predict` starts each pair with)."""
    dt = p.g_dt[fi]
    step, thr = v * dt, p.g_margin[fi] + 0.5 * v * dt
    with np.errstate(invalid="ignore"):
        k0 = np.where(f0 > thr[:, None], np.floor((f0 - thr[:, None]) / step[:, None]) + 1.0, 1.0)
    return (np.isfinite(f0) & (k0 <= horizon[:, None])).any(axis=1)


def escapes(p: Any, fi: Any, d: Any, v: Any, cmd: Arrays, gamma: Any = None, bank: Any = None) -> list[tuple[Any, Any, Any]]:  # noqa: E501
    """Guard._escapes: (bank, flight-path angle, offered) of each escape for flights ``fi``."""
    w = protection(p, fi, v)
    lim = np.where(w < 1.0, 0.5 + 0.5 * w, 1.0)
    v_c = np.maximum(cmd["speed"], p.v_floor[fi])
    climb = p.gmax[fi] * w
    v_end = 2.0 * mean_speed(p, fi, v, v_c, np.zeros_like(v), climb) - v
    climb = p.gmax[fi] * np.minimum(w, protection(p, fi, v_end))
    gam = cmd["gamma"] if gamma is None else np.minimum(gamma, climb)
    floor = p.floor[fi]
    sink = np.maximum(-d - floor, 0.0) / p.floor_tau[fi]
    gam = np.where(floor > 0.0, np.maximum(gam, -np.arcsin(np.minimum(sink / v, 1.0))), gam)
    alt_end = -d + v * p.g_n[fi] * p.g_dt[fi] * np.sin(p.gmin[fi])
    descend_ok = ~(alt_end < np.maximum(floor, 0.0) + p.g_margin[fi])
    bmin, bmax = p.bmin[fi] * lim, p.bmax[fi] * lim
    level = np.clip(cmd["bank"] if bank is None else bank, bmin, bmax)
    yes = np.ones(fi.shape, dtype=bool)
    zero = np.zeros_like(v)
    return [(cmd["bank"], cmd["gamma"], yes), (bmax, gam, yes), (bmin, gam, yes), (zero, climb, yes),
            (zero, zero + p.gmin[fi], descend_ok), (level, zero, yes),
            (bmax, climb, yes), (bmin, climb, yes)]  # fmt: skip


def command(p: Any, fi: Any, gam: Any, psi: Any, v: Any, cmd: Arrays, bank: Any, gamma: Any) -> Arrays:
    """Guard._command: the escape (``bank``, ``gamma``) as a command."""
    v_c = np.maximum(cmd["speed"], p.v_floor[fi])
    n_c = np.minimum(np.cos(gamma) / np.cos(bank), p.nmax[fi])
    heading = psi + p.grav[fi] * np.tan(bank) / v * p.g_n[fi] * p.g_dt[fi]
    thrust = drag(p, fi, v, n_c) + p.om_v[fi] * p.mass[fi] * (v_c - v) + p.weight[fi] * np.sin(gam) + 0.0
    w = protection(p, fi, v)
    tmax = p.tmax[fi]
    thrust = np.where((w < 1.0) & (thrust < tmax), thrust + (tmax - thrust) * (1.0 - w), thrust)
    thrust = np.clip(thrust, p.tmin[fi], tmax)
    return {"thrust": thrust, "bank": bank, "gamma": gamma, "heading": np.remainder(heading + math.pi, 2 * math.pi)
            - math.pi, "speed": v_c, "load": n_c}  # fmt: skip


def _sub(a: Arrays, k: Any) -> Arrays:
    return {key: x[k] for key, x in a.items()}


def _put(dst: Arrays, idx: Any, src: Arrays) -> None:
    for key in dst:
        dst[key][idx] = src[key]


def apply(p: Any, ob: Obstacles, est: tuple[Any, ...], cmd: Arrays, state: tuple[Any, Any, Any], f0: Any,
          on: Any) -> tuple[Arrays, tuple[Any, Any, Any]]:  # fmt: skip
    """Guard.apply for every flight with ``on``: the commands to fly and the guard's new state (escape index, 0:
    none; the held flight-path angle; the held bank). ``est``: (n, e, d, psi, v, gam, phi) per flight."""
    n, e, d, psi, v_est, gam, phi = est
    esc, s_gam, s_bank = (x.copy() for x in state)
    out = {k: x.copy() for k, x in cmd.items()}
    v_all = np.minimum(np.maximum(v_est, 1.0), p.vmax)
    thr_all = p.g_margin + 0.5 * v_all * p.g_dt
    reach = thr_all + p.g_n * v_all * p.g_dt
    fmin = f0.min(axis=1) if f0.shape[1] else np.full(len(v_all), np.inf)
    esc[on & ~(fmin < reach)] = 0
    fi = np.nonzero(on & (fmin < reach))[0]
    if not fi.size:
        return out, (esc, s_gam, s_bank)
    origin = (n[fi], e[fi], d[fi], psi[fi], phi[fi], gam[fi])
    v, c = v_all[fi], _sub(cmd, fi)
    n_own = p.g_n[fi]
    # stage 1: the APF's command over the horizon; a flight with no surface within the path's reach is clear
    v_own = mean_speed(p, fi, v, c["speed"], c["bank"], c["gamma"])
    own_cs, own_ls = n_own + 1.0, np.full(fi.size, np.inf)
    g = np.nonzero(_in_reach(p, fi, v_own, f0[fi], n_own))[0]
    if g.size:
        paths = Paths(p, fi[g], tuple(x[g] for x in origin), v_own[g], c["bank"][g], c["gamma"][g])
        own_cs[g], own_ls[g], _, _ = predict(p, ob, paths, f0[fi[g]], n_own[g])
    running = esc[fi]
    done = (own_cs > n_own) & ((running == 0) | (own_ls >= thr_all[fi] + p.g_release[fi]))
    esc[fi[done]] = 0
    live = ~done
    # stage 2: a running escape still clear over the horizon is kept
    fresh = escapes(p, fi, d[fi], v, c)
    held = escapes(p, fi, d[fi], v, c, s_gam[fi], s_bank[fi])
    k_run = np.maximum(running, 0)
    h_bank = np.choose(k_run, [x[0] for x in held])
    h_gam = np.choose(k_run, [x[1] for x in held])
    h_ok = (running != 0) & np.choose(k_run, [x[2] for x in held])
    v_c = np.maximum(c["speed"], p.v_floor[fi])
    h_pred = None
    go = live & h_ok
    if go.any():
        g = np.nonzero(go)[0]
        hp = Paths(p, fi[g], tuple(x[g] for x in origin), mean_speed(p, fi[g], v[g], v_c[g], h_bank[g], h_gam[g]),
                   h_bank[g], h_gam[g])  # fmt: skip
        h_pred = (g, predict(p, ob, hp, f0[fi[g]], 2.0 * n_own[g]))
        kept = g[h_pred[1][0] > n_own[g]]
        _put(out, fi[kept], command(p, fi[kept], gam[fi[kept]], psi[fi[kept]], v[kept], _sub(c, kept), h_bank[kept],
                                    h_gam[kept]))  # fmt: skip
        live[kept] = False
    # stage 3: with no escape running, the APF keeps control while an escape would still be clear a little later
    go = live & (running == 0) & (p.g_wait[fi] > 0.0)
    if go.any():
        g = np.nonzero(go)[0]
        waits = _can_wait(p, ob, fi[g], tuple(x[g] for x in origin), v[g], _sub(c, g))
        esc[fi[g[waits]]] = 0
        live[g[waits]] = False
    # stage 4: choose among the escapes, over twice the horizon
    g = np.nonzero(live)[0]
    if not g.size:
        return out, (esc, s_gam, s_bank)
    cands = []
    ne = len(ESCAPES)
    for i in range(1, ne):
        bank, gamma, ok = (x[g] for x in fresh[i])
        mine = (running[g] == i) & h_ok[g]
        cands.append((np.where(mine, h_bank[g], bank), np.where(mine, h_gam[g], gamma), ok | mine))
    rep = np.concatenate([g] * (ne - 1))
    cb, cg = np.concatenate([x[0] for x in cands]), np.concatenate([x[1] for x in cands])
    cp = Paths(p, fi[rep], tuple(x[rep] for x in origin), mean_speed(p, fi[rep], v[rep], v_c[rep], cb, cg), cb, cg)
    _, _, conf, clear = predict(p, ob, cp, f0[fi[rep]], 2.0 * n_own[rep])
    m = g.size
    nn, long = n_own[g], 2.0 * n_own[g]
    own_paths = Paths(p, fi[g], tuple(x[g] for x in origin), v_own[g], c["bank"][g], c["gamma"][g])
    _, _, own_cl, own_ll = predict(p, ob, own_paths, f0[fi[g]], long)
    best_key = [own_cl, np.full(m, -np.inf), own_ll]
    best = np.zeros(m, dtype=int)
    gentler_clear = np.zeros(m, dtype=bool)
    for i in range(1, ne):
        if i == LAST_RESORT:  # the climbing turns only where nothing gentler is clear over the horizon
            gentler_clear = best_key[0] > nn
        k_i, c_i = conf[(i - 1) * m:i * m], clear[(i - 1) * m:i * m]
        k = k_i.copy()
        mine = running[g] == i
        k = np.where(mine, np.where(k <= nn, np.minimum(k + STICK, nn), k + STICK), k)
        whole = k_i > long
        key = [k, np.where(whole, -float(_DEVIATION[i]), -np.inf), np.where(whole, 0.0, c_i)]
        gt = (key[0] > best_key[0]) | ((key[0] == best_key[0]) & ((key[1] > best_key[1]) | (
            (key[1] == best_key[1]) & (key[2] > best_key[2]))))  # fmt: skip
        gt &= cands[i - 1][2] & ~gentler_clear
        best_key = [np.where(gt, a, b) for a, b in zip(key, best_key)]
        best = np.where(gt, i, best)
    keep_apf = (best == 0) | ((best_key[0] <= nn) & (nn < own_cl))
    esc[fi[g[keep_apf]]] = 0
    take = np.nonzero(~keep_apf)[0]
    if take.size:
        b = best[take]
        bank = np.choose(b - 1, [x[0][take] for x in cands])
        gamma = np.choose(b - 1, [x[1][take] for x in cands])
        gt_ = g[take]
        _put(out, fi[gt_], command(p, fi[gt_], gam[fi[gt_]], psi[fi[gt_]], v[gt_], _sub(c, gt_), bank, gamma))
        esc[fi[gt_]], s_gam[fi[gt_]], s_bank[fi[gt_]] = b, gamma, bank
    return out, (esc, s_gam, s_bank)


def _can_wait(p: Any, ob: Obstacles, fi: Any, origin: tuple[Any, ...], v: Any, c: Arrays) -> Any:
    """Guard.can_wait: after ``guard_wait_s`` more of the command, some escape (the command included) is still clear
    over the horizon."""
    wait = p.g_wait[fi]
    v_bar = mean_speed(p, fi, v, c["speed"], c["bank"], c["gamma"]) * 1.0
    later = Paths(p, fi, origin, v_bar, c["bank"], c["gamma"]).state(wait)
    ln, le, ld = later[0], later[1], later[2]
    m = ob.m
    f0 = distance(ob, np.repeat(fi, m), np.tile(np.arange(m), fi.size), np.repeat(ln, m), np.repeat(le, m),
                  np.repeat(ld, m)).reshape(fi.size, m)  # fmt: skip
    vl = np.minimum(np.maximum(v_bar, 1.0), p.vmax[fi])
    cands = escapes(p, fi, ld, vl, c)
    k = len(cands)
    rep = np.tile(np.arange(fi.size), k)
    cb = np.concatenate([x[0] for x in cands])
    cg = np.concatenate([x[1] for x in cands])
    ok = np.concatenate([x[2] for x in cands])
    v_c = np.maximum(c["speed"], p.v_floor[fi])
    paths = Paths(p, fi[rep], tuple(x[rep] for x in later), mean_speed(p, fi[rep], vl[rep], v_c[rep], cb, cg), cb, cg)
    conf, _, _, _ = predict(p, ob, paths, f0[rep], p.g_n[fi][rep].astype(float))
    clear = ok & (conf > p.g_n[fi][rep])
    return clear.reshape(k, fi.size).any(axis=0)
