"""The guidance step in the compiled engine: :meth:`apf_mav.core.guidance.Guidance.step` for what the batch engine
flies (:func:`apf_mav.batch.engine.unsupported_guidance`), one estimate at a time.

The flight loop (:mod:`.flight`) calls :func:`guidance_step` once per control step, and so does the bridge's
compiled guidance (:mod:`.guidance`) once per estimate. What the guidance remembers between steps is a float
array (:data:`N_STATE` entries, below) and the latched rotation senses (one int per obstacle, 0: none); both are
updated in place.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...core.field import SIDE_DEADBAND
from .common import (
    ARC,
    BMAX,
    BMIN,
    CAP,
    CRUISE,
    DAMPING,
    FLOOR,
    FLOOR_TAU,
    FLY_BY,
    FLY_BY_FRAC,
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
    TAN_BANK,
    TAN_DESC,
    TAU_B,
    TMAX,
    TMIN,
    VMAX,
    VMIN,
    VTAU,
    WEIGHT,
    drag,
    inside,
    jit,
    protection,
    wrap,  # fmt: skip
)
from .cruise import cruise_velocity, fly_by
from .field import lookahead, repulsion, surfaces_at
from .guard import apply as guard_apply
from .guard import scratch

# the state array: GuidanceState's fields the supported guidance uses (NaN: None)
IDX, BEST, UN, UE, UD, HAVE_U, T_PREV, SPEED_I, G_ESC, G_GAM, G_BANK, START_N, START_E, START_D, HAVE_START = range(15)
N_STATE = 15


@jit
def initial_state(m: int) -> tuple[Any, Any]:
    """Guidance.initial_state: the state array and the latched senses."""
    st = np.zeros(N_STATE)
    st[BEST], st[T_PREV] = math.inf, math.nan
    return st, np.zeros(max(m, 1), dtype=np.int64)


@jit
def workspace(m: int, n_max: int) -> Any:
    """The arrays :func:`guidance_step` works in, for ``m`` obstacles and guard horizons up to ``n_max`` samples:
    the surfaces here and ahead (m, 4), the guard's surface distances, the senses used, the repulsion's order, the
    estimate's origin for the guard, and the guard's scratch."""
    k = max(m, 1)
    return (np.empty((k, 4)), np.empty((k, 4)), np.empty(k), np.zeros(k, dtype=np.int64), np.zeros(k, dtype=np.int64),
            np.empty(6), scratch(m, n_max))  # fmt: skip


@jit
def guidance_step(p: Any, wps: Any, radii: Any, leg_v: Any, n_wp: int, obs: Any, m: int, t: float, n: float,
                  e: float, d: float, psi: float, v: float, gam: float, phi: float, tas: float, st: Any, latched: Any,
                  ws: Any) -> tuple[float, float, float, float, float, float]:  # fmt: skip
    """The command (thrust, bank, flight-path angle, heading, speed, load factor) for the estimate at time ``t``
    (NED position, heading, equivalent airspeed ``v``, flight-path angle, bank; ``tas``: true over equivalent
    airspeed, law.tas_factor's), ``st`` and ``latched`` updated in place; ``leg_v``: each leg's cruise speed (an
    airframe with one). The surfaces at the position are left in ``ws[0]``. Every input finite (the caller sees to
    it)."""
    sf, sa, f0, used, order, origin, sc = ws
    idx, best, speed_i = int(st[IDX]), st[BEST], st[SPEED_I]
    t_prev = st[T_PREV]
    # waypoint sequencing: inside the acceptance radius and no longer closing in, or nearer than half a step
    half_step_m = 0.5 * v * tas * (t - t_prev) if (not math.isnan(t_prev) and t > t_prev) else 0.0
    idx0 = idx
    while idx < n_wp:
        dist = math.sqrt((n - wps[idx, 0]) ** 2 + (e - wps[idx, 1]) ** 2 + (d - wps[idx, 2]) ** 2)
        if dist <= radii[idx] and (dist > best or dist < half_step_m):
            idx += 1
            best = math.inf
            continue
        best = min(best, dist)
        break
    st[IDX], st[BEST], st[T_PREV] = float(idx), best, t
    here = surfaces_at(obs, m, n, e, d, sf) if m else math.inf
    if idx != idx0:  # a new leg: the rotation senses start afresh
        for j in range(m):
            latched[j] = 0
    if idx >= n_wp:  # the end: law.safe_command, the state as Guidance leaves it (no escape, no speed integral)
        st[SPEED_I], st[G_ESC] = 0.0, 0.0
        v_safe = p[VMIN] + p[MARGIN]
        return min(max(drag(p, v_safe, 1.0), p[TMIN]), p[TMAX]), 0.0, 0.0, wrap(psi), v_safe, 1.0
    gn, ge, gd = wps[idx, 0], wps[idx, 1], wps[idx, 2]
    radius = radii[idx]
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
    turn_rate = 0.0
    cruise = p[CRUISE] != 0.0
    v_cmd = 0.0
    if cruise:  # the leg's speed, and the fly-by turn toward the next waypoint (in true airspeed)
        if st[HAVE_START] == 0.0:
            st[START_N], st[START_E], st[START_D], st[HAVE_START] = n, e, d, 1.0
        v_cmd = leg_v[idx]
        if p[FLY_BY] != 0.0 and idx + 1 < n_wp:
            vv = v * tas
            r_fb = (v_cmd * tas) ** 2 / (p[GRAV] * p[TAN_BANK] * p[FLY_BY_FRAC])
            fn, fe = (wps[idx - 1, 0], wps[idx - 1, 1]) if idx else (st[START_N], st[START_E])
            turns, dir_n, dir_e, rate = fly_by(n, e, vv, fn, fe, gn, ge, wps[idx + 1, 0], wps[idx + 1, 1], r_fb,
                                               vv * p[TAU_B])  # fmt: skip
            if turns:  # the fly-by turn steers the attraction; its magnitude and climb stay
                a_h = math.hypot(att_n, att_e)
                att_n, att_e = a_h * dir_n, a_h * dir_e
                turn_rate = rate
                hold = False
    pursuit = hold and turn_rate == 0.0
    # the pursuit arc (in true airspeed)
    eta = wrap(math.atan2(ae, an) - psi)
    vt_arc = v * tas
    if (pursuit and p[ARC] != 0.0 and v > 1.0 and dh >= radius and dh >= 1e-6 and eta != 0.0
            and not inside(p, n, e, psi, gam, vt_arc, eta, gn, ge, 0.0)):  # fmt: skip
        need = 2.0 * vt_arc * math.cos(gam) * math.sin(eta) / dh
        have = p[OM_P] * eta
        if abs(need) > abs(have):
            turn_rate = need - have
    r_n, r_e, r_d = att_n, att_e, att_d
    if m:  # eqs. (14)-(15), and what the guidance does around them (Guidance._step)
        qn, qe, qd, ahead = lookahead(p, obs, m, n, e, d, psi, v, gam, tas, here, sf, sa)
        d_goal = min(math.sqrt((n - gn) ** 2 + (e - ge) ** 2 + (d - gd) ** 2),
                     math.sqrt((qn - gn) ** 2 + (qe - ge) ** 2 + (qd - gd) ** 2))  # fmt: skip
        rep_n, rep_e, rep_d = repulsion(p, sa if ahead else sf, m, qn, qe, gn, ge, psi, d_goal, latched, used, order)
        if p[LATCH] != 0.0:
            for j in range(m):
                if latched[j] == 0:
                    latched[j] = used[j]
        in_range = rep_n != 0.0 or rep_e != 0.0
        if hold and in_range:  # a surface in range: the hold acts on the attraction alone
            e_att = wrap(math.atan2(att_e, att_n) - psi)
            if e_att != 0.0 and inside(p, n, e, psi, gam, (v if v > 1.0 else 1.0) * tas, e_att, gn, ge, 0.0):
                a_h = math.hypot(att_n, att_e)
                att_n, att_e = a_h * math.cos(psi), a_h * math.sin(psi)
            hold = False
        r_n, r_e, r_d = att_n + rep_n, att_e + rep_e, att_d + rep_d
        if turn_rate != 0.0 and in_range:  # an arc's feed-forward yields to the field
            a_h, r_h = math.hypot(att_n, att_e), math.hypot(rep_n, rep_e)
            turn_rate *= a_h / (a_h + r_h)
        if p[SFA] != 0.0 and not cruise:  # the speed cap: |U| no more than |F_att| / lambda
            r_mag = math.sqrt(r_n * r_n + r_e * r_e + r_d * r_d)
            a_mag = math.sqrt(att_n * att_n + att_e * att_e + att_d * att_d)
            if r_mag > a_mag:
                scale *= a_mag / r_mag
    if cruise:  # the field gives the direction, the mission the speed
        un, ue, ud, v_cmd = cruise_velocity(p, m, n, e, psi, tas, r_n, r_e, r_d, att_n, att_e, att_d, v_cmd, gn, ge,
                                            pursuit, radius)  # fmt: skip
    else:
        un, ue, ud = r_n * scale, r_e * scale, r_d * scale
    # eq. (16) solved exactly over the step with R held
    if p[VTAU] > 0.0 and st[HAVE_U] != 0.0 and not math.isnan(t_prev) and t > t_prev:
        wf = math.exp(-(t - t_prev) / p[VTAU])
        un, ue, ud = un + (st[UN] - un) * wf, ue + (st[UE] - ue) * wf, ud + (st[UD] - ud) * wf
    # the altitude floor
    max_down = (-d - p[FLOOR]) / p[FLOOR_TAU]
    if p[FLOOR] > 0.0 and ud > max_down:
        ud = max_down
    st[UN], st[UE], st[UD], st[HAVE_U] = un, ue, ud, 1.0
    # the command law, eqs. (17)-(24): the speed limits and the thrust in equivalent airspeed, the rates true
    vl = (v if v < 1000.0 else 1000.0) if v > 1.0 else 1.0
    vt = vl * tas
    u_h = math.hypot(un, ue)
    gamma_c = min(max(math.atan2(-ud, u_h), p[GMIN]), p[GMAX])
    psi_c = math.atan2(ue, un) if u_h > 0.0 else psi
    e_psi = wrap(psi_c - psi)
    if hold and e_psi != 0.0 and inside(p, n, e, psi, gam, vt, e_psi, gn, ge, radius):
        e_psi, psi_c = 0.0, psi
    cth = math.cos(gam)
    v_c = v_cmd if cruise else un * cth * math.cos(psi) + ue * cth * math.sin(psi) - ud * math.sin(gam)
    v_c = min(max(v_c, p[VMIN] + p[MARGIN]), p[VMAX])
    a = p[OM_G] * vt * (gamma_c - gam) / p[GRAV] + cth
    b = p[OM_P] * vt * e_psi / p[GRAV] * cth + vt * turn_rate / p[GRAV] * cth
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
    if p[GUARD] != 0.0 and m > 0:  # the last-resort layer (core.guard)
        origin[0], origin[1], origin[2], origin[3], origin[4], origin[5] = n, e, d, psi, phi, gam
        for j in range(m):
            f0[j] = sf[j, 0]
        thrust, phi_c, gamma_c, heading_c, v_c, n_c = guard_apply(
            p, obs, m, origin, v, tas, (thrust, phi_c, gamma_c, heading_c, v_c, n_c), st[G_ESC:], f0, sc)
    # the speed loop's integral
    step_dt = t - t_prev
    err = v_c - v
    if (not math.isnan(t_prev) and step_dt > 0.0 and step_dt <= 0.5 and p[KI] > 0.0
            and not ((err > 0.0 and thrust >= p[TMAX]) or (err < 0.0 and thrust <= p[TMIN]))):  # fmt: skip
        i_lim = p[I_MAX] * (p[TMAX] - p[TMIN])
        st[SPEED_I] = min(max(speed_i + p[MASS] * p[KI] * err * step_dt, -i_lim), i_lim)
    return thrust, phi_c, gamma_c, heading_c, v_c, n_c


@jit
def step_once(p: Any, wps: Any, radii: Any, leg_v: Any, n_wp: int, obs: Any, m: int, n_max: int, est: Any,
              tas: float, st_in: Any, lat_in: Any, st_out: Any,
              lat_out: Any) -> tuple[float, float, float, float, float, float]:  # fmt: skip
    """One :func:`guidance_step` for the estimate ``est`` (VehicleEstimate's first eight fields) from the state
    (``st_in``, ``lat_in``), which it leaves as it was: the new state goes to (``st_out``, ``lat_out``)."""
    st_out[:] = st_in
    lat_out[:] = lat_in
    ws = workspace(m, n_max)
    return guidance_step(p, wps, radii, leg_v, n_wp, obs, m, est[0], est[1], est[2], est[3], est[4], est[5], est[6],
                         est[7], tas, st_out, lat_out, ws)  # fmt: skip
