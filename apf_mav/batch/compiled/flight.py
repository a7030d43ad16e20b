"""The compiled engine's flight loop: the plant's eqs. (1)-(11) in RK4 and the guidance step (:mod:`.step`), one
flight at a time, the flights spread over the cores."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..engine import MIN_MODEL_SPEED_MPS
from .common import (
    BMAX,
    BMIN,
    GMAX,
    GMIN,
    GRAV,
    MASS,
    TAU_B,
    TAU_G,
    TAU_T,
    TMAX,
    TMIN,
    TOL,
    WIND,
    drag,
    jit,
    prange,
    wrap,
)
from .step import IDX, guidance_step, initial_state, workspace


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
def _fly_one(p: Any, wps: Any, radii: Any, leg_v: Any, n_wp: int, s: Any, dt: float, sub: int, steps_max: int,
             check_after: float, obs: Any, m: int, reached_t: Any, closest: Any, min_clear: Any, rows: Any,
             record: bool, ws: Any) -> Any:  # fmt: skip
    """One flight (``s``, its plant state, flown in place) beside its ``m`` obstacles ``obs``: (steps, path length,
    lowest speed after the check, lowest altitude, outside the limits); the waypoints' reach times and closest
    approaches, and each obstacle's smallest surface distance, into the arrays. ``ws``: :func:`.step.workspace`."""
    k4 = np.empty((4, 8))
    tmp = np.empty(8)
    sf = ws[0]  # the surfaces at the position, as the guidance step leaves them
    st, latched = initial_state(m)
    steps, path, min_v, min_alt, outside = 0, 0.0, math.inf, math.inf, False
    for k in range(steps_max + 1):
        t = k * dt
        n, e, d, psi, v, gam, phi, thr = s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]
        idx0 = int(st[IDX])
        thrust, phi_c, gamma_c, heading_c, v_c, n_c = guidance_step(p, wps, radii, leg_v, n_wp, obs, m, t, n, e, d,
                                                                    psi, v, gam, phi, 1.0, st, latched,
                                                                    ws)  # fmt: skip
        idx = int(st[IDX])
        for j in range(idx0, idx):
            reached_t[j] = t
        done = idx >= n_wp
        for j in range(m):
            min_clear[j] = min(min_clear[j], sf[j, 0])
        if not done:
            closest[idx] = min(closest[idx], math.sqrt((n - wps[idx, 0]) ** 2 + (e - wps[idx, 1]) ** 2
                                                       + (d - wps[idx, 2]) ** 2))  # fmt: skip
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
        if done or k >= steps_max:
            break
        for _ in range(sub):  # the plant, the commands held over the step
            _rk4(p, s, thrust, phi_c, gamma_c, dt / sub, k4, tmp)
        path += math.sqrt((s[0] - n) ** 2 + (s[1] - e) ** 2 + (s[2] - d) ** 2)
    return steps, path, min_v, min_alt, outside


@jit(parallel=True)
def fly_all(par: Any, wps: Any, radii: Any, leg_v: Any, n_wp: Any, s: Any, dt: Any, sub: Any, steps_max: Any,
            check_after: Any, obs: Any, m: Any, reached_t: Any, closest: Any, min_clear: Any, rows: Any, record: bool,
            steps: Any, out_f: Any, outside: Any, n_max: int) -> None:  # fmt: skip
    """Every flight (row i of each array), spread over the cores."""
    for i in prange(par.shape[0]):
        r = rows[i] if record else rows[0]
        ws = workspace(m[i], n_max)
        st, path, min_v, min_alt, out = _fly_one(par[i], wps[i], radii[i], leg_v[i], n_wp[i], s[i], dt[i], sub[i],
                                                 steps_max[i], check_after[i], obs[i], m[i], reached_t[i], closest[i],
                                                 min_clear[i], r, record, ws)  # fmt: skip
        steps[i] = st
        out_f[i, 0], out_f[i, 1], out_f[i, 2] = path, min_v, min_alt
        outside[i] = out
