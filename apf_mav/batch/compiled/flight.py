"""The compiled engine's flight loop: the plant's eqs. (1)-(11) in RK4 and the guidance of
:func:`apf_mav.batch.engine.fly_batch`'s step, one flight at a time, the flights spread over the cores."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...core.field import SIDE_DEADBAND
from ..engine import MIN_MODEL_SPEED_MPS
from .common import (
    ARC,
    BMAX,
    BMIN,
    CAP,
    DAMPING,
    FLOOR,
    FLOOR_TAU,
    GMAX,
    GMIN,
    GRAV,
    GUARD,
    HOLD,
    I_MAX,
    K_ATT,
    KI,
    LATCH,
    MARGIN,
    MASS,
    NMAX,
    OM_G,
    OM_P,
    OM_V,
    ORBIT,
    SFA,
    TAN_DESC,
    TAU_B,
    TAU_G,
    TAU_T,
    TMAX,
    TMIN,
    TOL,
    VMAX,
    VMIN,
    VTAU,
    WEIGHT,
    WIND,
    drag,
    inside,
    jit,
    prange,
    protection,
    wrap,  # fmt: skip
)
from .field import lookahead, repulsion, surfaces_at
from .guard import apply as guard_apply
from .guard import scratch


@jit
def _derivatives(p: Any, s: Any, tc: float, bc: float, gc: float, out: Any) -> None:
    """sitl_plant.dynamics.Dynamics.derivatives of state ``s`` (8,) into ``out``."""
    psi, v, gam, phi, thr = s[3], s[4], s[5], s[6], s[7]
    v_div = v if v > MIN_MODEL_SPEED_MPS else MIN_MODEL_SPEED_MPS
    cg, sg, cphi = math.cos(gam), math.sin(gam), math.cos(phi)
    n = cg / cphi  # coordinated flight
    d_n = drag(p, v_div, n)  # eq. (6)
    vh = v * cg
    out[0] = vh * math.cos(psi) + p[WIND]
    out[1] = vh * math.sin(psi) + p[WIND + 1]
    out[2] = -v * sg + p[WIND + 2]
    out[3] = p[GRAV] * n * math.sin(phi) / (v_div * cg)
    out[4] = (thr - d_n) / p[MASS] - p[GRAV] * sg
    out[5] = (gc - gam) / p[TAU_G]
    out[6] = (bc - phi) / p[TAU_B]
    out[7] = (tc - thr) / p[TAU_T]


@jit
def _rk4(p: Any, s: Any, thrust: float, bank: float, gamma: float, h: float, k: Any, tmp: Any) -> None:
    """One RK4 step of ``s`` in place; ``k`` (4, 8) and ``tmp`` (8,) scratch."""
    tc = min(max(thrust, p[TMIN]), p[TMAX])
    bc = min(max(bank, p[BMIN]), p[BMAX])
    gc = min(max(gamma, p[GMIN]), p[GMAX])
    h2 = 0.5 * h
    _derivatives(p, s, tc, bc, gc, k[0])
    for j in range(8):
        tmp[j] = s[j] + h2 * k[0, j]
    _derivatives(p, tmp, tc, bc, gc, k[1])
    for j in range(8):
        tmp[j] = s[j] + h2 * k[1, j]
    _derivatives(p, tmp, tc, bc, gc, k[2])
    for j in range(8):
        tmp[j] = s[j] + h * k[2, j]
    _derivatives(p, tmp, tc, bc, gc, k[3])
    for j in range(8):
        s[j] = s[j] + (h / 6.0) * (k[0, j] + 2.0 * k[1, j] + 2.0 * k[2, j] + k[3, j])
    if s[4] < 0.0:
        s[4] = 0.0
    s[3] = wrap(s[3])


@jit
def _fly_one(p: Any, wps: Any, radii: Any, n_wp: int, s: Any, dt: float, sub: int, steps_max: int,
             check_after: float, obs: Any, m: int, reached_t: Any, closest: Any, min_clear: Any, rows: Any,
             record: bool, sc: Any) -> Any:  # fmt: skip
    """One flight (``s``, its plant state, flown in place) beside its ``m`` obstacles ``obs``: (steps, path length,
    lowest speed after the check, lowest altitude, outside the limits); the waypoints' reach times and closest
    approaches, and each obstacle's smallest surface distance, into the arrays. ``sc``: the guard's scratch."""
    k4 = np.empty((4, 8))
    tmp = np.empty(8)
    sf, sa = np.empty((max(m, 1), 4)), np.empty((max(m, 1), 4))
    f0 = np.empty(max(m, 1))
    latched, used, order = (np.zeros(max(m, 1), dtype=np.int64), np.zeros(max(m, 1), dtype=np.int64),
                            np.zeros(max(m, 1), dtype=np.int64))  # fmt: skip
    g_state = np.zeros(3)  # the guard's: escape (0: none), held gamma, held bank
    origin = np.empty(6)
    guard_on = p[GUARD] != 0.0 and m > 0
    idx, best, speed_i = 0, math.inf, 0.0
    un_p = ue_p = ud_p = 0.0
    have_u = False
    t_prev = math.nan
    steps, path, min_v, min_alt, outside = 0, 0.0, math.inf, math.inf, False
    v_safe = p[VMIN] + p[MARGIN]  # law.safe_command's speed and thrust
    safe_thrust = min(max(drag(p, v_safe, 1.0), p[TMIN]), p[TMAX])
    for k in range(steps_max + 1):
        t = k * dt
        n, e, d, psi, v, gam, phi, thr = s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]
        # waypoint sequencing: inside the acceptance radius and no longer closing in, or nearer than half a step
        half_step_m = 0.5 * v * (t - t_prev) if (not math.isnan(t_prev) and t > t_prev) else 0.0
        idx0 = idx
        while idx < n_wp:
            dist = math.sqrt((n - wps[idx, 0]) ** 2 + (e - wps[idx, 1]) ** 2 + (d - wps[idx, 2]) ** 2)
            if dist <= radii[idx] and (dist > best or dist < half_step_m):
                reached_t[idx] = t
                idx += 1
                best = math.inf
                continue
            best = min(best, dist)
            break
        done = idx >= n_wp
        here = surfaces_at(obs, m, n, e, d, sf) if m else math.inf
        for j in range(m):
            min_clear[j] = min(min_clear[j], sf[j, 0])
        if idx != idx0:  # a new leg: the rotation senses start afresh
            for j in range(m):
                latched[j] = 0
        if done:  # the last row carries the safe command
            thrust, phi_c, gamma_c, heading_c, v_c, n_c = safe_thrust, 0.0, 0.0, wrap(psi), v_safe, 1.0
        else:
            gn, ge, gd = wps[idx, 0], wps[idx, 1], wps[idx, 2]
            radius = radii[idx]
            d_goal = math.sqrt((n - gn) ** 2 + (e - ge) ** 2 + (d - gd) ** 2)
            closest[idx] = min(closest[idx], d_goal)
            # eq. (13), capped
            an, ae, ad = gn - n, ge - e, gd - d
            dist = math.sqrt(an * an + ae * ae + ad * ad)
            k_att = p[K_ATT] * (p[CAP] / dist) if (p[CAP] > 0.0 and dist > p[CAP]) else p[K_ATT]
            att_n, att_e, att_d = k_att * an, k_att * ae, k_att * ad
            scale = 1.0 / p[DAMPING]
            dh = math.hypot(an, ae)
            # a waypoint below the descent cone: the attraction's horizontal part on the tangent
            above = gd - d
            orbit = p[ORBIT] > 0.0 and above > radius and not (above <= dh * p[TAN_DESC] * p[ORBIT]) and not dh < 1e-6
            if orbit:
                side = math.sin(psi) * an - math.cos(psi) * ae
                k_t = math.hypot(att_n, att_e) / dh * (1.0 if side > -SIDE_DEADBAND * dh else -1.0)
                att_n, att_e = -k_t * ae, k_t * an
            hold = p[HOLD] != 0.0 and not orbit
            # the pursuit arc
            eta = wrap(math.atan2(ae, an) - psi)
            turn_rate = 0.0
            if (p[ARC] != 0.0 and not orbit and v > 1.0 and dh >= radius and dh >= 1e-6 and eta != 0.0
                    and not inside(p, n, e, psi, gam, v, eta, gn, ge, 0.0)):  # fmt: skip
                need = 2.0 * v * math.cos(gam) * math.sin(eta) / dh
                have = p[OM_P] * eta
                if abs(need) > abs(have):
                    turn_rate = need - have
            r_n, r_e, r_d = att_n, att_e, att_d
            if m:  # eqs. (14)-(15), and what the guidance does around them (Guidance._step)
                qn, qe, qd, ahead = lookahead(p, obs, m, n, e, d, psi, v, gam, here, sf, sa)
                d_goal = min(math.sqrt((n - gn) ** 2 + (e - ge) ** 2 + (d - gd) ** 2),
                             math.sqrt((qn - gn) ** 2 + (qe - ge) ** 2 + (qd - gd) ** 2))  # fmt: skip
                rep_n, rep_e, rep_d = repulsion(p, sa if ahead else sf, m, qn, qe, gn, ge, psi, d_goal, latched, used,
                                                order)  # fmt: skip
                if p[LATCH] != 0.0:
                    for j in range(m):
                        if latched[j] == 0:
                            latched[j] = used[j]
                in_range = rep_n != 0.0 or rep_e != 0.0
                if hold and in_range:  # a surface in range: the hold acts on the attraction alone
                    e_att = wrap(math.atan2(att_e, att_n) - psi)
                    if e_att != 0.0 and inside(p, n, e, psi, gam, v if v > 1.0 else 1.0, e_att, gn, ge, 0.0):
                        a_h = math.hypot(att_n, att_e)
                        att_n, att_e = a_h * math.cos(psi), a_h * math.sin(psi)
                    hold = False
                r_n, r_e, r_d = att_n + rep_n, att_e + rep_e, att_d + rep_d
                if turn_rate != 0.0 and in_range:  # an arc's feed-forward yields to the field
                    a_h, r_h = math.hypot(att_n, att_e), math.hypot(rep_n, rep_e)
                    turn_rate *= a_h / (a_h + r_h)
                if p[SFA] != 0.0:  # the speed cap: |U| no more than |F_att| / lambda
                    r_mag = math.sqrt(r_n * r_n + r_e * r_e + r_d * r_d)
                    a_mag = math.sqrt(att_n * att_n + att_e * att_e + att_d * att_d)
                    if r_mag > a_mag:
                        scale *= a_mag / r_mag
            un, ue, ud = r_n * scale, r_e * scale, r_d * scale
            # eq. (16) solved exactly over the step with R held
            if p[VTAU] > 0.0 and have_u and not math.isnan(t_prev) and t > t_prev:
                wf = math.exp(-(t - t_prev) / p[VTAU])
                un, ue, ud = un + (un_p - un) * wf, ue + (ue_p - ue) * wf, ud + (ud_p - ud) * wf
            # the altitude floor
            max_down = (-d - p[FLOOR]) / p[FLOOR_TAU]
            if p[FLOOR] > 0.0 and ud > max_down:
                ud = max_down
            un_p, ue_p, ud_p, have_u = un, ue, ud, True
            # the command law, eqs. (17)-(24)
            vl = (v if v < 1000.0 else 1000.0) if v > 1.0 else 1.0
            u_h = math.hypot(un, ue)
            gamma_c = min(max(math.atan2(-ud, u_h), p[GMIN]), p[GMAX])
            psi_c = math.atan2(ue, un) if u_h > 0.0 else psi
            e_psi = wrap(psi_c - psi)
            if hold and e_psi != 0.0 and inside(p, n, e, psi, gam, vl, e_psi, gn, ge, radius):
                e_psi, psi_c = 0.0, psi
            cth = math.cos(gam)
            v_c = un * cth * math.cos(psi) + ue * cth * math.sin(psi) - ud * math.sin(gam)
            v_c = min(max(v_c, p[VMIN] + p[MARGIN]), p[VMAX])
            a = p[OM_G] * vl * (gamma_c - gam) / p[GRAV] + cth
            b = p[OM_P] * vl * e_psi / p[GRAV] * cth + vl * turn_rate / p[GRAV] * cth
            n_c = min(math.hypot(a, b), p[NMAX])
            phi_c = min(max(math.atan2(b, a if a > 1e-3 else 1e-3), p[BMIN]), p[BMAX])
            w = protection(p, vl)
            if w < 1.0:
                gamma_c = min(gamma_c, p[GMAX] * w)
                lim = 0.5 + 0.5 * w
                phi_c = min(max(phi_c, p[BMIN] * lim), p[BMAX] * lim)
                n_c = min(n_c, 1.0 / math.cos(phi_c) if abs(phi_c) > 1e-9 else n_c)
            thrust = drag(p, vl, n_c) + p[OM_V] * p[MASS] * (v_c - vl) + p[WEIGHT] * math.sin(gam) + speed_i
            if w < 1.0 and thrust < p[TMAX]:
                thrust = thrust + (p[TMAX] - thrust) * (1.0 - w)
            thrust = min(max(thrust, p[TMIN]), p[TMAX])
            heading_c = wrap(psi_c)
            if guard_on:  # the last-resort layer (core.guard)
                origin[0], origin[1], origin[2], origin[3], origin[4], origin[5] = n, e, d, psi, phi, gam
                for j in range(m):
                    f0[j] = sf[j, 0]
                thrust, phi_c, gamma_c, heading_c, v_c, n_c = guard_apply(
                    p, obs, m, origin, v, (thrust, phi_c, gamma_c, heading_c, v_c, n_c), g_state, f0, sc)
            # the speed loop's integral
            step_dt = t - t_prev
            err = v_c - v
            if (not math.isnan(t_prev) and step_dt > 0.0 and step_dt <= 0.5 and p[KI] > 0.0
                    and not ((err > 0.0 and thrust >= p[TMAX]) or (err < 0.0 and thrust <= p[TMIN]))):  # fmt: skip
                i_lim = p[I_MAX] * (p[TMAX] - p[TMIN])
                speed_i = min(max(speed_i + p[MASS] * p[KI] * err * step_dt, -i_lim), i_lim)
        # this step's row, and the summary's running values
        min_alt = min(min_alt, -d)
        if t >= check_after:
            min_v = min(min_v, v)
        if (phi < p[BMIN] - TOL or phi > p[BMAX] + TOL or phi_c < p[BMIN] - TOL or phi_c > p[BMAX] + TOL
                or gam < p[GMIN] - TOL or gam > p[GMAX] + TOL or gamma_c < p[GMIN] - TOL or gamma_c > p[GMAX] + TOL
                or thr < p[TMIN] - TOL or thr > p[TMAX] + TOL or thrust < p[TMIN] - TOL
                or thrust > p[TMAX] + TOL):  # fmt: skip
            outside = True
        if record:
            r = rows[k]
            r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8] = t, n, e, -d, psi, v, gam, phi, thr
            r[9], r[10], r[11], r[12], r[13] = math.cos(gam) / math.cos(phi), gamma_c, phi_c, thrust, idx
            r[14], r[15], r[16] = heading_c, v_c, n_c
        steps += 1
        t_prev = t
        if done or k >= steps_max:
            break
        for _ in range(sub):  # the plant, the commands held over the step
            _rk4(p, s, thrust, phi_c, gamma_c, dt / sub, k4, tmp)
        path += math.sqrt((s[0] - n) ** 2 + (s[1] - e) ** 2 + (s[2] - d) ** 2)
    return steps, path, min_v, min_alt, outside


@jit(parallel=True)
def fly_all(par: Any, wps: Any, radii: Any, n_wp: Any, s: Any, dt: Any, sub: Any, steps_max: Any, check_after: Any,
            obs: Any, m: Any, reached_t: Any, closest: Any, min_clear: Any, rows: Any, record: bool, steps: Any,
            out_f: Any, outside: Any, n_max: int) -> None:  # fmt: skip
    """Every flight (row i of each array), spread over the cores."""
    for i in prange(par.shape[0]):
        r = rows[i] if record else rows[0]
        sc = scratch(m[i], n_max)
        st, path, min_v, min_alt, out = _fly_one(par[i], wps[i], radii[i], n_wp[i], s[i], dt[i], sub[i], steps_max[i],
                                                 check_after[i], obs[i], m[i], reached_t[i], closest[i], min_clear[i],
                                                 r, record, sc)  # fmt: skip
        steps[i] = st
        out_f[i, 0], out_f[i, 1], out_f[i, 2] = path, min_v, min_alt
        outside[i] = out
