"""The batch engine (issue 15, first part): many independent ``apf-mav sim`` flights advanced together as numpy arrays.

:func:`fly_batch` flies N scenarios at once, one array element per flight: the plant's eqs. (1)-(11) in RK4, the
waypoint sequencing, the attraction of eq. (13) (capped), the command law of eqs. (17)-(24) with the turn-circle
hold, the pursuit arc, the altitude floor, the speed protection, the speed loop's integral and eq. (16)'s
velocity filter: the scalar core
(:class:`apf_mav.core.guidance.Guidance` flown by :func:`apf_mav.drivers.sim.fly`), written again over arrays and
checked against it (``tests/test_batch.py``: every step of every flight within 1e-6 m). Each flight has its own
airframe, gains, mission (padded to the longest), start, wind and duration; a flight stops, as ``sim`` does, at
the step its last waypoint is reached.

What it does not fly yet it refuses with :class:`BatchUnsupported`, naming the scenario and the setting, rather
than fly something else: obstacles and intruders (the repulsion, the safety layer, the traffic field), an airframe
with a cruise speed (fly-by turns, leg speeds), the escape and capture modes and the ISA atmosphere. Those fly in
the scalar engine.

numpy only, imported with this module (``apf-mav sim`` and the bridge do not import it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.field import SIDE_DEADBAND
from ..errors import InputError
from ..formats.scenario import Scenario
from ..formats.trajectory import LIMIT_TOL
from .field import Obstacles, dist3, lookahead, repulsion, surfaces, unsupported_guidance
from .guard import apply as guard_apply
from .params import Params as _Params
from .tail import TAIL, hand_on

TWO_PI = 2.0 * math.pi
MIN_MODEL_SPEED_MPS = 1.0  # sitl_plant.dynamics


class BatchUnsupported(InputError):
    """A scenario uses a feature the batch engine does not fly (one line: the scenario and the setting)."""


def unsupported(sc: Scenario, compiled: bool = False) -> str | None:
    """Why ``sc`` cannot fly in the batch engine (``compiled``: the compiled engine, which also flies an airframe
    with a cruise speed), or None."""
    why = unsupported_guidance(sc.airframe, sc.gains, sc.obstacles)
    if why is None and sc.intruders:
        why = "intruders"
    if why is None and not compiled and sc.airframe.speed_cruise_mps is not None:
        why = "an airframe with a cruise speed (fly-by turns, leg speeds)"
    if why is None and sc.origin_alt_m is not None:
        why = "[atmosphere] model = \"isa\""
    return why


def refuse_unsupported(scenarios: list[Scenario], engine: str, compiled: bool = False) -> None:
    """One line for no scenarios, or for the first that ``engine`` (its name) does not fly (:func:`unsupported`)."""
    if not scenarios:
        raise InputError("batch", "no scenarios to fly")
    for sc in scenarios:
        why = unsupported(sc, compiled)
        if why is not None:
            raise BatchUnsupported(f"scenario {sc.name}", f"{engine} does not fly {why} (apf-mav sim does)")


@dataclass
class BatchResult:
    """Per flight (index i of the scenarios): the steps flown, the waypoints reached, when each was reached and
    its closest approach, the path flown, the airspeed and altitude extremes; ``rows`` (with ``record``): the
    trajectory rows of :data:`apf_mav.formats.trajectory.COLUMNS`, one (steps, 17) array per flight."""

    steps: Any  # int array (N,): rows flown
    waypoints_reached: Any
    reached_t_s: Any  # (N, W): NaN where not reached
    closest_m: Any  # (N, W)
    path_length_m: Any
    min_speed_after_check_mps: Any
    min_alt_m: Any
    success: Any  # bool (N,): the summary's verdict (trajectory.summarize: no obstacles, no intruders)
    within_limits: Any
    min_clearance_m: Any  # (N,): the smallest surface distance flown (inf without obstacles)
    rows: list[Any] | None = None


def take_rows(obj: Any, rows: Any) -> Any:
    """A copy of ``obj`` (the arrays of N flights, one row each) with the flights ``rows`` alone."""
    out = object.__new__(type(obj))
    n = obj.n
    for name, x in vars(obj).items():
        setattr(out, name, x[rows] if isinstance(x, np.ndarray) and x.ndim and x.shape[0] == n else x)
    out.n = len(rows)
    return out


def _wrap(a: Any) -> Any:
    return np.remainder(a + math.pi, TWO_PI) - math.pi


def _drag(p: _Params, v: Any, n: Any) -> Any:
    """Eq. (6) at airspeed ``v`` and load factor ``n`` (Airframe.drag_n)."""
    q_s = 0.5 * p.rho * v * v * p.area
    return q_s * p.cd0 + p.k_ind * (n * p.weight) ** 2 / q_s


def _protection(p: _Params, v: Any) -> Any:
    w = np.where(p.protect > 0.0, (v - p.vmin) / np.where(p.protect > 0.0, p.protect, 1.0), 1.0)
    return np.where(w >= 1.0, 1.0, np.where(w > 0.0, w, 0.0))


def _inside_turn_circle(p: _Params, n: Any, e: Any, psi: Any, gam: Any, v: Any, e_psi: Any, gn: Any, ge: Any,
                        margin: Any) -> Any:  # fmt: skip
    """law.goal_inside_turn_circle over arrays."""
    vh = v * np.cos(gam)
    r = vh * vh / (p.grav * p.tan_bank)
    dn, de = gn - n, ge - e
    near = dn * dn + de * de <= 4.0 * r * r
    side = np.where(e_psi > 0.0, 1.0, -1.0)
    cn, ce = -side * r * np.sin(psi), side * r * np.cos(psi)
    inner = r - margin
    return near & (inner > 0.0) & ((dn - cn) ** 2 + (de - ce) ** 2 < inner * inner)


def _derivatives(p: _Params, s: Any, tc: Any, bc: Any, gc: Any) -> Any:
    """sitl_plant.dynamics.Dynamics.derivatives over arrays: s is (8, N)."""
    _, _, _, psi, v, gam, phi, thr = s
    v_div = np.where(v > MIN_MODEL_SPEED_MPS, v, MIN_MODEL_SPEED_MPS)
    cg, sg, cphi = np.cos(gam), np.sin(gam), np.cos(phi)
    n = cg / cphi  # coordinated flight
    drag = _drag(p, v_div, n)  # eq. (6)
    vh = v * cg
    return np.array([
        vh * np.cos(psi) + p.wind[:, 0], vh * np.sin(psi) + p.wind[:, 1], -v * sg + p.wind[:, 2],
        p.grav * n * np.sin(phi) / (v_div * cg), (thr - drag) / p.mass - p.grav * sg,
        (gc - gam) / p.tau_g, (bc - phi) / p.tau_b, (tc - thr) / p.tau_t,
    ])  # fmt: skip


def _rk4(p: _Params, s: Any, thrust: Any, bank: Any, gamma: Any, h: Any) -> Any:
    tc = np.clip(thrust, p.tmin, p.tmax)
    bc = np.clip(bank, p.bmin, p.bmax)
    gc = np.clip(gamma, p.gmin, p.gmax)
    k1 = _derivatives(p, s, tc, bc, gc)
    h2 = 0.5 * h
    k2 = _derivatives(p, s + h2 * k1, tc, bc, gc)
    k3 = _derivatives(p, s + h2 * k2, tc, bc, gc)
    k4 = _derivatives(p, s + h * k3, tc, bc, gc)
    new = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    new[4] = np.where(new[4] < 0.0, 0.0, new[4])
    new[3] = np.remainder(new[3] + math.pi, TWO_PI) - math.pi
    return new


def fly_batch_jobs(scenarios: list[Scenario], jobs: int = 2, tail: int = TAIL) -> BatchResult:
    """:func:`fly_batch` over ``jobs`` processes (a contiguous share of the scenarios each), the results joined in
    the scenarios' order; ``tail`` as :func:`fly_batch`'s."""
    if jobs <= 1 or len(scenarios) < 2 * jobs:
        return fly_batch(scenarios, tail=tail)
    from functools import partial
    from multiprocessing import get_context

    cut = [len(scenarios) * k // jobs for k in range(jobs + 1)]
    with get_context("spawn").Pool(jobs) as pool:
        parts = pool.map(partial(fly_batch, tail=tail), [scenarios[a:b] for a, b in zip(cut, cut[1:])])
    w = max(r.reached_t_s.shape[1] for r in parts)

    def pad(x: Any, fill: float) -> Any:  # as fly_batch pads: NaN (never reached), inf (never approached)
        return np.pad(x, ((0, 0), (0, w - x.shape[1])), constant_values=fill)

    return BatchResult(np.concatenate([r.steps for r in parts]), np.concatenate([r.waypoints_reached for r in parts]),
                       np.concatenate([pad(r.reached_t_s, np.nan) for r in parts]),
                       np.concatenate([pad(r.closest_m, math.inf) for r in parts]),
                       np.concatenate([r.path_length_m for r in parts]),
                       np.concatenate([r.min_speed_after_check_mps for r in parts]),
                       np.concatenate([r.min_alt_m for r in parts]), np.concatenate([r.success for r in parts]),
                       np.concatenate([r.within_limits for r in parts]),
                       np.concatenate([r.min_clearance_m for r in parts]))  # fmt: skip


RESULTS = ("steps", "reached_t", "closest", "path", "min_v", "min_alt", "outside", "min_clear")


def fly_batch(scenarios: list[Scenario], *, record: bool = False, lanes: int | None = None,
              tail: int = 0) -> BatchResult:  # fmt: skip
    """Fly every scenario, ``lanes`` at a time (None: all at once; see the module docs); :class:`BatchUnsupported`
    for one the engine does not fly. The control rates and plant sub-steps may differ; each flight keeps its own
    duration. A flight that ends gives its lane to the next scenario (the arrays stay full of flights that fly),
    and once none is left the lanes of the flights that ended are dropped. ``tail``: once no scenario is queued and
    at most this many still fly, the scalar core flies them on (:mod:`.tail`; 0: never)."""
    from sitl_plant.dynamics import Dynamics

    from ..drivers.sim import initial_plant_state

    refuse_unsupported(scenarios, "the batch engine")
    p_all, ob_all = _Params(scenarios), Obstacles([sc.obstacles for sc in scenarios])
    N, W, M = p_all.n, p_all.wps.shape[1], ob_all.m
    lanes = N if lanes is None else max(1, min(int(lanes), N))
    # every flight's state at its start (one row each); the lanes fly some of them at a time
    init = {
        "s": np.array([list(initial_plant_state(sc, Dynamics(sc.airframe, sc.wind_ned_mps))) for sc in scenarios]),
        "gid": np.arange(N), "k": np.zeros(N, dtype=int),
        "dt": np.array([1.0 / sc.control_rate_hz for sc in scenarios]),
        "sub": np.array([sc.plant_substeps for sc in scenarios]),
        "steps_max": np.array([int(math.floor(sc.duration_s * sc.control_rate_hz + 1e-9)) for sc in scenarios]),
        "idx": np.zeros(N, dtype=int), "best": np.full(N, math.inf), "speed_i": np.zeros(N),
        "u_prev": np.zeros((N, 3)), "have_u": np.zeros(N, dtype=bool),
        "t_prev": np.full(N, np.nan),  # NaN: the first step
        "active": np.ones(N, dtype=bool), "steps": np.zeros(N, dtype=int),
        "reached_t": np.full((N, W), np.nan), "closest": np.full((N, W), math.inf), "path": np.zeros(N),
        "min_v": np.full(N, math.inf), "min_alt": np.full(N, math.inf), "outside": np.zeros(N, dtype=bool),
        "check_after": np.array([sc.success.speed_check_after_s for sc in scenarios]),
        "senses": np.zeros((N, M), dtype=int),  # the swirl's rotation sense latched per obstacle (0: none yet)
        "esc": np.zeros(N, dtype=int), "esc_gam": np.zeros(N), "esc_bank": np.zeros(N),  # the guard's escape
        "min_clear": np.full((N, M), math.inf),
    }  # fmt: skip
    final = {key: init[key].copy() for key in RESULTS}
    rows: list[list[Any]] = [[] for _ in range(N)] if record else []
    queue = lanes  # the next flight to load
    st = {key: x[:lanes].copy() for key, x in init.items()}
    p, ob = take_rows(p_all, st["gid"]), ob_all.take(st["gid"])
    while True:
        if queue >= N and int(st["active"].sum()) <= tail:  # the last few: the scalar core is faster
            ended = ~st["active"]
            for key in RESULTS:
                final[key][st["gid"][ended]] = st[key][ended]
            hand_on(scenarios, st, p, ob_all, final, rows if record else None)
            break
        # flights that ended hand in their results; their lanes take the next flights, or are dropped at the end
        free = int((~st["active"]).sum())
        enough = max(1, lanes // 16) if queue < N else len(st["active"]) // 4
        if free and (free == len(st["active"]) or free >= enough):
            ended = ~st["active"]
            for key in RESULTS:
                final[key][st["gid"][ended]] = st[key][ended]
            keep = np.nonzero(st["active"])[0]
            new = np.arange(queue, min(N, queue + free))
            queue += new.size
            st = {key: np.concatenate([x[keep], init[key][new]]) for key, x in st.items()}
            if not st["gid"].size:
                break
            p, ob = take_rows(p_all, st["gid"]), ob_all.take(st["gid"])
        gid, k, dt, sub, steps_max = st["gid"], st["k"], st["dt"], st["sub"], st["steps_max"]
        idx, best, speed_i, have_u, t_prev = st["idx"], st["best"], st["speed_i"], st["have_u"], st["t_prev"]
        active, steps, reached_t, closest, path = st["active"], st["steps"], st["reached_t"], st["closest"], st["path"]
        min_v, min_alt, outside, check_after = st["min_v"], st["min_alt"], st["outside"], st["check_after"]
        senses, min_clear = st["senses"], st["min_clear"]
        g_state = (st["esc"], st["esc_gam"], st["esc_bank"])
        s, u_prev = st["s"].T, st["u_prev"].T
        rng = np.arange(len(gid))
        v_safe = p.vmin + p.margin  # law.safe_command's speed and thrust
        safe_thrust = np.clip(_drag(p, v_safe, 1.0), p.tmin, p.tmax)
        t = k * dt
        n, e, d, psi, v, gam, phi, thr = s
        # waypoint sequencing: reached once inside the acceptance radius and no longer closing in, or nearer than
        # half a step's flight (core.guidance)
        idx0 = idx
        with np.errstate(invalid="ignore"):
            half_step_m = np.where(~np.isnan(t_prev) & (t > t_prev), 0.5 * v * (t - t_prev), 0.0)
        for _ in range(W + 1):  # at most W advances: the last pass always breaks
            live = active & (idx < p.n_wp)
            j = np.minimum(idx, W - 1)
            wp = p.wps[rng, j]
            dist = np.sqrt((n - wp[:, 0]) ** 2 + (e - wp[:, 1]) ** 2 + (d - wp[:, 2]) ** 2)
            hit = live & (dist <= p.radii[rng, j]) & ((dist > best) | (dist < half_step_m))
            if not hit.any():
                best = np.where(live, np.minimum(best, dist), best)
                break
            reached_t[rng[hit], j[hit]] = t[hit]
            idx = np.where(hit, idx + 1, idx)
            best = np.where(hit, math.inf, best)
        done = active & (idx >= p.n_wp)
        senses = np.where((idx != idx0)[:, None], 0, senses)  # a new leg: the rotation senses start afresh
        j = np.minimum(idx, W - 1)
        goal = p.wps[rng, j]
        flying = active & ~done  # the closest approach to the waypoint this row flies to, as the summary counts it
        d_goal = np.sqrt((n - goal[:, 0]) ** 2 + (e - goal[:, 1]) ** 2 + (d - goal[:, 2]) ** 2)
        closest[rng[flying], j[flying]] = np.minimum(closest[rng[flying], j[flying]], d_goal[flying])
        radius = p.radii[rng, j]
        gn, ge, gd = goal[:, 0], goal[:, 1], goal[:, 2]
        # eq. (13), capped
        an, ae, ad = gn - n, ge - e, gd - d
        dist = np.sqrt(an * an + ae * ae + ad * ad)
        k_att = np.where((p.cap > 0.0) & (dist > p.cap), p.k_att * (p.cap / np.where(dist > 0, dist, 1.0)), p.k_att)
        att_n, att_e, att_d = k_att * an, k_att * ae, k_att * ad
        scale = 1.0 / p.damping
        dh = np.hypot(an, ae)
        # a waypoint below the descent cone: the attraction's horizontal part on the tangent (Guidance._descent_orbit)
        above = gd - d
        orbit = (p.orbit > 0.0) & (above > radius) & ~(above <= dh * p.tan_desc * p.orbit) & ~(dh < 1e-6)
        if orbit.any():
            side = np.sin(psi) * an - np.cos(psi) * ae
            k_t = np.hypot(att_n, att_e) / np.where(orbit, dh, 1.0) * np.where(side > -SIDE_DEADBAND * dh, 1.0, -1.0)
            att_n, att_e = np.where(orbit, -k_t * ae, att_n), np.where(orbit, k_t * an, att_e)
        hold = p.hold & ~orbit
        # the pursuit arc (Guidance._arc_rate)
        eta = _wrap(np.arctan2(ae, an) - psi)
        arc_ok = p.arc & ~orbit & (v > 1.0) & (dh >= radius) & (dh >= 1e-6) & (eta != 0.0)
        arc_ok &= ~_inside_turn_circle(p, n, e, psi, gam, v, eta, gn, ge, 0.0)
        need = 2.0 * v * np.cos(gam) * np.sin(eta) / np.where(dh > 0, dh, 1.0)
        have = p.om_p * eta
        turn_rate = np.where(arc_ok & (np.abs(need) > np.abs(have)), need - have, 0.0)
        r_n, r_e, r_d = att_n, att_e, att_d
        if ob.m:  # eqs. (14)-(15), and what the guidance does around them (Guidance._step)
            sf = surfaces(ob, n, e, d)
            min_clear = np.where(active[:, None], np.minimum(min_clear, sf[0]), min_clear)
            q, sq = lookahead(p, ob, (n, e, d), sf, v, gam, psi, p.vmax)
            d_goal = np.minimum(dist3((n, e, d), (gn, ge, gd)), dist3(q, (gn, ge, gd)))
            (rep_n, rep_e, rep_d), used = repulsion(p, sq, q, (gn, ge, gd), psi, senses, d_goal)
            senses = np.where(p.latch[:, None] & (senses == 0), used, senses)
            in_range = ob.any & ((rep_n != 0.0) | (rep_e != 0.0))
            # a surface in range: the hold acts on the attraction alone (Guidance._hold_attraction)
            e_att = _wrap(np.arctan2(att_e, att_n) - psi)
            turn = hold & in_range & (e_att != 0.0)
            turn &= _inside_turn_circle(p, n, e, psi, gam, np.where(v > 1.0, v, 1.0), e_att, gn, ge, 0.0)
            a_h = np.hypot(att_n, att_e)
            att_n, att_e = np.where(turn, a_h * np.cos(psi), att_n), np.where(turn, a_h * np.sin(psi), att_e)
            hold = hold & ~in_range
            r_n, r_e, r_d = (np.where(ob.any, a + b, a) for a, b in ((att_n, rep_n), (att_e, rep_e), (att_d, rep_d)))
            # an arc's feed-forward yields to the field, weighted by the attraction's share
            a_h, r_h = np.hypot(att_n, att_e), np.hypot(rep_n, rep_e)
            turn_rate = np.where((turn_rate != 0.0) & in_range, turn_rate * (a_h / (a_h + r_h)), turn_rate)
            # the speed cap: |U| no more than |F_att| / lambda
            r_mag = np.sqrt(r_n * r_n + r_e * r_e + r_d * r_d)
            a_mag = np.sqrt(att_n * att_n + att_e * att_e + att_d * att_d)
            cap = p.sfa & ob.any & (r_mag > a_mag)
            scale = np.where(cap, scale * (a_mag / np.where(cap, r_mag, 1.0)), scale)
        un, ue, ud = r_n * scale, r_e * scale, r_d * scale
        # eq. (16) solved exactly over the step with R held (velocity_tau_s > 0): U -> R / lambda
        filt = (p.vtau > 0.0) & have_u & ~np.isnan(t_prev) & (t > t_prev)
        if filt.any():
            wf = np.exp(-(t - np.where(filt, t_prev, t)) / np.where(p.vtau > 0.0, p.vtau, 1.0))
            un = np.where(filt, un + (u_prev[0] - un) * wf, un)
            ue = np.where(filt, ue + (u_prev[1] - ue) * wf, ue)
            ud = np.where(filt, ud + (u_prev[2] - ud) * wf, ud)
        # the altitude floor
        max_down = (-d - p.floor) / p.floor_tau
        ud = np.where((p.floor > 0.0) & (ud > max_down), max_down, ud)
        keep = active & ~done  # the U the next step filters from (GuidanceState.desired_velocity_ned)
        u_prev = np.where(keep, np.array([un, ue, ud]), u_prev)
        have_u = have_u | keep
        # the command law, eqs. (17)-(24) (law._law)
        vl = np.where(v > 1.0, np.where(v < 1000.0, v, 1000.0), 1.0)
        u_h = np.hypot(un, ue)
        gamma_c = np.clip(np.arctan2(-ud, u_h), p.gmin, p.gmax)
        psi_c = np.where(u_h > 0.0, np.arctan2(ue, un), psi)
        e_psi = _wrap(psi_c - psi)
        held = hold & (e_psi != 0.0) & _inside_turn_circle(p, n, e, psi, gam, vl, e_psi, gn, ge, radius)
        e_psi = np.where(held, 0.0, e_psi)
        psi_c = np.where(held, psi, psi_c)
        cth = np.cos(gam)
        v_c = un * cth * np.cos(psi) + ue * cth * np.sin(psi) - ud * np.sin(gam)
        v_c = np.clip(v_c, p.vmin + p.margin, p.vmax)
        a = p.om_g * vl * (gamma_c - gam) / p.grav + cth
        b = p.om_p * vl * e_psi / p.grav * cth + vl * turn_rate / p.grav * cth
        n_c = np.minimum(np.hypot(a, b), p.nmax)
        phi_c = np.clip(np.arctan2(b, np.where(a > 1e-3, a, 1e-3)), p.bmin, p.bmax)
        w = _protection(p, vl)
        prot = w < 1.0
        gamma_c = np.where(prot, np.minimum(gamma_c, p.gmax * w), gamma_c)
        lim = 0.5 + 0.5 * w
        phi_c = np.where(prot, np.clip(phi_c, p.bmin * lim, p.bmax * lim), phi_c)
        inv = np.where(np.abs(phi_c) > 1e-9, 1.0 / np.cos(phi_c), n_c)
        n_c = np.where(prot, np.minimum(n_c, inv), n_c)
        thrust = _drag(p, vl, n_c) + p.om_v * p.mass * (v_c - vl) + p.weight * np.sin(gam) + speed_i
        thrust = np.where(prot & (thrust < p.tmax), thrust + (p.tmax - thrust) * (1.0 - w), thrust)
        thrust = np.clip(thrust, p.tmin, p.tmax)
        heading_c = _wrap(psi_c)
        if ob.m:  # the last-resort layer (core.guard)
            on = active & ~done & p.guard & ob.any
            if on.any():
                cmd = {"thrust": thrust, "bank": phi_c, "gamma": gamma_c, "heading": heading_c, "speed": v_c,
                       "load": n_c}  # fmt: skip
                cmd, g_state = guard_apply(p, ob, (n, e, d, psi, v, gam, phi), cmd, g_state, sf[0], on)
                thrust, phi_c, gamma_c = cmd["thrust"], cmd["bank"], cmd["gamma"]
                heading_c, v_c, n_c = cmd["heading"], cmd["speed"], cmd["load"]
        # a finished flight's last row carries the safe command (law.safe_command), as in sim
        thrust = np.where(done, safe_thrust, thrust)
        phi_c = np.where(done, 0.0, phi_c)
        gamma_c = np.where(done, 0.0, gamma_c)
        heading_c = np.where(done, _wrap(psi), heading_c)
        v_c = np.where(done, v_safe, v_c)
        n_c = np.where(done, 1.0, n_c)
        # the speed loop's integral (Guidance._speed_integral)
        step_dt = t - t_prev
        err = v_c - v
        integ = ~np.isnan(t_prev) & (step_dt > 0.0) & (step_dt <= 0.5) & (p.ki > 0.0) & ~done
        integ &= ~(((err > 0.0) & (thrust >= p.tmax)) | ((err < 0.0) & (thrust <= p.tmin)))
        i_lim = p.i_max * (p.tmax - p.tmin)
        speed_i = np.where(integ, np.clip(speed_i + p.mass * p.ki * err * np.where(integ, step_dt, 0.0), -i_lim,
                                          i_lim), speed_i)  # fmt: skip
        # this step's row, and the summary's running values
        alt = -d
        min_alt = np.where(active, np.minimum(min_alt, alt), min_alt)
        min_v = np.where(active & (t >= check_after), np.minimum(min_v, v), min_v)
        tol = LIMIT_TOL  # trajectory.summarize's: the flown state and the commands within the airframe's limits
        out = ((phi < p.bmin - tol) | (phi > p.bmax + tol) | (phi_c < p.bmin - tol) | (phi_c > p.bmax + tol)
               | (gam < p.gmin - tol) | (gam > p.gmax + tol) | (gamma_c < p.gmin - tol) | (gamma_c > p.gmax + tol)
               | (thr < p.tmin - tol) | (thr > p.tmax + tol) | (thrust < p.tmin - tol) | (thrust > p.tmax + tol))
        outside |= active & out
        if record:
            load = np.cos(gam) / np.cos(phi)
            for i in rng[active]:
                rows[gid[i]].append((t[i], n[i], e[i], alt[i], psi[i], v[i], gam[i], phi[i], thr[i], load[i],
                                     gamma_c[i], phi_c[i], thrust[i], idx[i], heading_c[i], v_c[i], n_c[i]))
        steps = np.where(active, steps + 1, steps)
        t_prev = np.where(active, t, t_prev)
        active = active & ~done & (k < steps_max)
        # the plant, the commands held over the step (flights that ended are frozen)
        if active.any():
            before = s[:3].copy()
            for m in range(int(sub.max())):
                go = active & (m < sub)
                h = np.where(go, dt / sub, 0.0)
                s = np.where(go, _rk4(p, s, thrust, phi_c, gamma_c, h), s)
            path = path + np.where(active, np.sqrt(((s[:3] - before) ** 2).sum(axis=0)), 0.0)
        st.update(k=k + 1, idx=idx, best=best, speed_i=speed_i, have_u=have_u, t_prev=t_prev, active=active,
                  steps=steps, path=path, min_v=min_v, min_alt=min_alt, outside=outside, senses=senses,
                  min_clear=min_clear, esc=g_state[0], esc_gam=g_state[1], esc_bank=g_state[2], s=s.T,
                  u_prev=u_prev.T)  # fmt: skip
    return result(scenarios, p_all.n_wp, *(final[key] for key in RESULTS),
                  [np.array(r) for r in rows] if record else None)  # fmt: skip


def result(scenarios: list[Scenario], n_wp: Any, steps: Any, reached_t: Any, closest: Any, path: Any, min_v: Any,
           min_alt: Any, outside: Any, min_clear: Any, rows: list[Any] | None) -> BatchResult:  # fmt: skip
    """The flights' running values (in :data:`RESULTS`' order; ``min_clear`` (N, M): each obstacle's smallest surface
    distance) judged as ``trajectory.summarize`` judges a flight (no intruders): the :class:`BatchResult`."""
    reached = (~np.isnan(reached_t)).sum(axis=1)
    min_speed = np.array([sc.success.min_speed_mps if sc.success.min_speed_mps is not None else
                          sc.airframe.speed_min_mps for sc in scenarios])  # fmt: skip
    clearance = min_clear.min(axis=1) if min_clear.shape[1] else np.full(len(scenarios), math.inf)
    need = np.array([sc.success.min_clearance_m for sc in scenarios])
    success = (reached == n_wp) & ~(min_v < min_speed) & (min_alt >= -1e-6) & ~outside & ~(clearance < need)
    return BatchResult(steps, reached, reached_t, closest, path, min_v, min_alt, success, ~outside, clearance, rows)
