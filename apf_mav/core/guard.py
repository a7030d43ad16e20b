"""The last-resort safety layer under the APF: predict the commanded path, escape when it meets a surface.

A potential field steers by the forces at the aircraft's position; a fixed-wing aircraft cannot stop, and
whether it can still turn away depends on where its turn circle goes. Under the APF sits a guard in the
style of fixed-wing collision avoidance (predict, then pick the best manoeuvre):

* **Prediction.** A command (bank, flight-path angle) held for ``Gains.guard_horizon_s`` (3 s) is flown in
  closed form: each first-order lag of the plant (eqs. 10-11, time constants ``tau_bank_s``, ``tau_gamma_s``)
  as its equivalent delay (the current bank held for tau, then the commanded one: the same heading change
  once the lag has settled), the heading turning at g tan(phi) / v, at the airspeed averaged over the horizon
  (eq. 1's acceleration at the start: a descent at idle gains speed; worked out in equivalent airspeed, flown
  in true airspeed), in still air. The path is sampled every
  ``Gains.guard_step_s`` (0.25 s). Against RK4 of the plant over 3 s (``tests/test_guard.py``) it stays within
  ``guard_margin_m`` (4 m: 3.9 m measured, a full descent at idle; 2.5 m a bank reversal in a climb).
* **Conflict.** A sample nearer a surface than ``guard_margin_m + v * guard_step_s / 2`` is a conflict: the
  surface distance is 1-Lipschitz, so a path whose samples all keep that threshold keeps the margin between
  them too. The same bound skips the work: a sample cannot be closer than the distance from the previous
  evaluated one minus the path length flown, so an obstacle far away costs one comparison and one near costs a
  few evaluations (sphere tracing on the sample grid). The ground is left to the altitude floor
  (``Gains.ground_floor_m``): its rate-limited descent is not a constant command.
* **Escapes.** When the APF's command conflicts within the horizon, the guard predicts the escapes: full bank
  right, full bank left (the APF's flight-path angle kept, and held while the escape runs: an escape whose
  climb changed with the APF's every step would not be the path predicted), full climb and full descent
  (wings level; the descent only when it stays above the floor; a bank escape's descent within the floor's),
  and level flight at the APF's bank (the gentlest: a dive toward a low waypoint held for 3 s meets the
  ground's domes, levelling off is enough, and a full climb there ruins the approach). Last, the climbing turns,
  full bank right or left at the full climb: a climb flies the same turn rate at v cos(gamma) horizontally, a
  circle 6 % tighter at 20 deg, and it may top the obstacle. They are offered only when nothing above is clear over
  the horizon (``LAST_RESORT``): they save starts a turn radius in front of a tower (seed-7 fields 88, 112, 136),
  and where a gentler escape will do, a full climb only takes the aircraft off its approach.
  Each bank limit is the command law's at this airspeed (its speed protection included); the climb is the one
  the speed protection still allows at the horizon's end (a full-thrust climb bleeds speed, and a climb
  planned at today's speed was the one that flew into towers). They are ranked over twice the horizon (an
  escape clear for 3 s that leads into a trap loses to one clear for 6 s): the best is the one whose first
  conflict comes latest; among those clear over all of it, the one that departs least from the APF's command
  (level, then a bank, then a climb or descent); among the others, the one with the most clearance; then the
  first in that order: deterministic.
  An escape no better than the APF's own command is not taken; the running escape is left only for one whose
  conflict comes ``STICK`` samples later (flipping each step between paths that all conflict flies none), but
  never for one clear over the horizon when it is not.
* **Release.** The running escape is kept while the APF's command conflicts, or is clear by less than
  ``guard_release_m`` more than the threshold (hysteresis: no chattering between the two). A running escape
  that comes into conflict itself is chosen afresh among all, the APF's command included.

Nothing here overrides the repulsion while the APF is safe: the guard only acts on a predicted contact.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .airframe import Airframe
from .field import Params, surface_distance
from .frames import wrap_pi
from .gains import Gains
from .law import clamp, speed_protection, tas_factor, thrust_cmd_n
from .types import Command, GuardState, VehicleEstimate

ESCAPES = ("command", "right", "left", "climb", "descend", "level", "right-climb", "left-climb")
"""Index 0 is the APF's own command; a :class:`GuardState` names the running escape by its index."""
LAST_RESORT = 6  # the climbing turns, offered only when no gentler escape is clear over the horizon
STICK = 2  # samples of conflict time by which another escape must beat the running one
_DEVIATION = (0, 2, 2, 3, 3, 1, 4, 4)  # how far each escape departs from the APF's command: the gentlest clear one wins


class Prediction(NamedTuple):
    """A candidate's predicted path over the horizon."""

    conflict_k: int  # the first sample in conflict (1..n); n + 1: none within the horizon
    clearance_m: float  # the smallest surface distance evaluated along the path (inf: nothing in reach)


class Guard:
    """The safety layer for one airframe, gain set and obstacle set (:func:`apply` is pure)."""

    def __init__(self, airframe: Airframe, gains: Gains, params: Params) -> None:
        self.af = airframe
        self.g = gains
        self.params = params
        self.dt = gains.guard_step_s
        self.n = max(1, math.ceil(gains.guard_horizon_s / gains.guard_step_s - 1e-9))
        self.v_floor = airframe.speed_min_mps + gains.speed_margin_mps
        self._memo: tuple[VehicleEstimate, _Origin] | None = None  # the last estimate's origin (see _origin)

    def threshold_m(self, v: float) -> float:
        """The sample clearance below which a path is in conflict, at airspeed ``v``."""
        return self.g.guard_margin_m + 0.5 * v * self.dt

    def reach_m(self, v: float) -> float:
        """A surface farther than this from the aircraft cannot conflict within the horizon at airspeed ``v``."""
        return self.threshold_m(v) + self.n * v * self.dt

    def speed(self, est: VehicleEstimate) -> float:
        v = est.airspeed_mps
        return min(max(v, 1.0), self.af.speed_max_mps) if math.isfinite(v) else self.v_floor

    def mean_speed(self, v: float, v_c: float, bank: float, gamma: float) -> float:
        """The airspeed averaged over the horizon, v + a T / 2, for a command whose thrust eq. (22) recomputes each
        step toward ``v_c``: a = omega_v (v_c - v) while the thrust that needs is within the engine's range, else
        eq. (1)'s acceleration at the saturated thrust (a descent at idle gains speed: 7 m of path in 3 s at -20 deg,
        measured against the plant, had the speed been held); within [1 m/s, V_max]."""
        af = self.af
        drag = af.drag_n(v, math.cos(gamma) / math.cos(bank))
        weight = af.weight_n * math.sin(gamma)
        want = drag + self.g.omega_v_per_s * af.mass_kg * (v_c - v) + weight
        thrust = min(max(want, af.thrust_min_n), af.thrust_max_n)
        a = (thrust - drag - weight) / af.mass_kg
        v_bar = v + 0.5 * a * min(self.n * self.dt, 1.0 / self.g.omega_v_per_s if thrust == want else math.inf)
        return min(max(v_bar, 1.0), af.speed_max_mps)

    def flown_speed(self, est: VehicleEstimate, v: float, bank: float, gamma: float, v_c: float | None) -> float:
        """The true airspeed a held (``bank``, ``gamma``) is predicted at: :meth:`mean_speed` toward the speed command
        ``v_c`` (None: ``v`` held), equivalent airspeed made true."""
        if v_c is not None:
            v = self.mean_speed(v, v_c, bank, gamma)
        return v * tas_factor(est)

    def predict(self, est: VehicleEstimate, v: float, bank: float, gamma: float, f0: list[float],
                v_c: float | None = None, n: int | None = None) -> Prediction:  # fmt: skip
        """The path of (``bank``, ``gamma``) held over the horizon (``n`` samples; None: the horizon's) at the
        speed command ``v_c`` (None: the speed held), against the obstacles whose current surface distances are
        ``f0``."""
        dt = self.dt
        n = self.n if n is None else n
        v = self.flown_speed(est, v, bank, gamma, v_c)
        step = v * dt
        thr = self.threshold_m(v)
        path = _Path(self.af, est, v, bank, gamma, self._origin(est))
        at = path.at
        cache: list[tuple[float, float, float] | None] = [None] * (n + 1)
        conflict = n + 1
        clear = math.inf
        params = self.params
        for j, f in enumerate(f0):
            k = int((f - thr) / step) + 1 if f > thr else 1  # f_k >= f - k * step: every earlier sample is clear
            while k < conflict and k <= n:
                p = cache[k]
                if p is None:
                    p = cache[k] = at(k * dt)
                f = surface_distance(params[j], p[0], p[1], p[2])
                if f < clear:
                    clear = f
                if f < thr:
                    conflict = k
                    break
                k += int((f - thr) / step) + 1
        return Prediction(conflict, clear)

    def _origin(self, est: VehicleEstimate) -> _Origin:
        """:func:`_origin` of ``est``, worked out once for the several paths predicted from it (a one-entry memo: the
        estimate it holds cannot be another one of the same identity)."""
        memo = self._memo
        if memo is not None and memo[0] is est:
            return memo[1]
        o = _origin(self.af, est)
        self._memo = (est, o)
        return o

    def can_wait(self, est: VehicleEstimate, v: float, cmd: Command) -> bool:
        """Whether, after flying ``cmd`` for ``guard_wait_s`` more, some escape would still be clear: then the
        APF keeps control (the guard acts at the last moment, not at the first sight of a conflict)."""
        wait = self.g.guard_wait_s
        if wait <= 0.0:
            return False
        v_bar = self.flown_speed(est, v, cmd.bank_rad, cmd.gamma_rad, cmd.speed_mps)
        later = _Path(self.af, est, v_bar, cmd.bank_rad, cmd.gamma_rad).state(wait)
        f0 = [surface_distance(p, later.north_m, later.east_m, later.down_m) for p in self.params]
        return self.has_escape(later, f0, cmd)

    def apply(self, est: VehicleEstimate, cmd: Command, state: GuardState | None,
              f0: list[float]) -> tuple[Command, GuardState | None]:  # fmt: skip
        """The command to fly: the APF's ``cmd`` or an escape, and the guard's new state (None: no escape)."""
        v = self.speed(est)
        vt = v * tas_factor(est)
        if not f0 or min(f0) >= self.reach_m(vt):
            return cmd, None
        own = self.predict(est, v, cmd.bank_rad, cmd.gamma_rad, f0, cmd.speed_mps)
        clear = own.conflict_k > self.n
        if clear and (state is None or own.clearance_m >= self.threshold_m(vt) + self.g.guard_release_m):
            return cmd, None
        held = None
        if state is not None:  # a bank escape holds the flight-path angle it engaged with, within today's limits
            held = self._escapes(est, v, cmd, state.gamma_rad, state.bank_rad)[state.escape]
        if held is not None:
            p = self.predict(est, v, held[0], held[1], f0, self._speed_cmd(cmd))
            if p.conflict_k > self.n:  # the running escape is still clear: keep it
                return self._command(est, v, cmd, held), state
        if state is None and self.can_wait(est, v, cmd):
            return cmd, None
        cands = self._escapes(est, v, cmd)
        if held is not None and state is not None:
            cands[state.escape] = held
        long = 2 * self.n
        own = self.predict(est, v, cmd.bank_rad, cmd.gamma_rad, f0, cmd.speed_mps, long)
        best_key, best = (own.conflict_k, -math.inf, own.clearance_m), 0
        for i in range(1, len(cands)):
            if i == LAST_RESORT and best_key[0] > self.n:  # something gentler is clear over the horizon
                break
            c = cands[i]
            if c is None:
                continue
            p = self.predict(est, v, c[0], c[1], f0, self._speed_cmd(cmd), long)
            # the running escape is left only for one whose conflict comes STICK samples later: when every
            # path conflicts, flipping between them each step flies none of them
            k = p.conflict_k
            if state is not None and i == state.escape:  # but never above a path clear over the horizon
                k = min(k + STICK, self.n) if k <= self.n else k + STICK
            # clear over the whole long horizon: the least change to the APF's command (the gentlest escape)
            key = (k, -_DEVIATION[i], 0.0) if p.conflict_k > long else (k, -math.inf, p.clearance_m)
            if key > best_key:
                best_key, best = key, i
        if best == 0 or best_key[0] <= self.n and self.n < own.conflict_k:
            return cmd, None
        c = cands[best]
        assert c is not None
        return self._command(est, v, cmd, c), GuardState(best, c[1], c[0])

    def best_passing_m(self, est: VehicleEstimate, dt_s: float = 0.05) -> float:
        """How near the surfaces the best escape from ``est`` (level flight straight on, or any escape) comes over the
        horizon: its closest approach, sampled every ``dt_s``, the largest among them (negative: into a surface). The
        pre-flight check's measure of how bad a start with no clear escape is."""
        v = self.speed(est)
        cmd = Command(0.0, 0.0, 0.0, 0.0, v, 1.0)
        n = max(1, math.ceil(self.n * self.dt / dt_s - 1e-9))
        best = -math.inf
        for c in self._escapes(est, v, cmd):
            if c is None:
                continue
            path = _Path(self.af, est, self.flown_speed(est, v, *c, self._speed_cmd(cmd)), *c)
            closest = min(surface_distance(p, *path.at(k * dt_s)) for k in range(n + 1) for p in self.params)
            best = max(best, closest)
        return best

    def has_escape(self, est: VehicleEstimate, f0: list[float], cmd: Command | None = None) -> bool:
        """Whether some escape (or ``cmd``, by default level flight straight on) is clear over the horizon: the
        feasibility check's definition of a state the guard can save."""
        v = self.speed(est)
        cmd = cmd or Command(0.0, 0.0, 0.0, 0.0, v, 1.0)
        for c in self._escapes(est, v, cmd):
            p = self.predict(est, v, c[0], c[1], f0, self._speed_cmd(cmd)) if c is not None else None
            if p is not None and p.conflict_k > self.n:
                return True
        return False

    def _escapes(self, est: VehicleEstimate, v: float, cmd: Command, gamma: float | None = None,
                 bank: float | None = None) -> list[tuple[float, float] | None]:  # fmt: skip
        """(bank, flight-path angle) of each of :data:`ESCAPES` at this airspeed (None: not offered); the bank
        escapes fly ``gamma`` (None: the APF's), within the climb limit and the altitude floor's descent; the
        level escape the bank ``bank`` (None: the APF's)."""
        af, g = self.af, self.g
        w = speed_protection(af, g, v)
        lim = 0.5 + 0.5 * w if w < 1.0 else 1.0
        climb = af.gamma_max_rad * w
        # the climb the speed protection still allows at the end of the horizon: a climb at full thrust bleeds speed
        v_end = 2.0 * self.mean_speed(v, self._speed_cmd(cmd), 0.0, climb) - v
        climb = af.gamma_max_rad * min(w, speed_protection(af, g, v_end))
        gam = cmd.gamma_rad if gamma is None else min(gamma, climb)
        vt = v * tas_factor(est)
        if g.ground_floor_m > 0.0:
            sink = max(-est.down_m - g.ground_floor_m, 0.0) / g.ground_tau_s
            gam = max(gam, -math.asin(min(sink / vt, 1.0)))
        descend: tuple[float, float] | None = (0.0, af.gamma_min_rad)
        alt_end = -est.down_m + vt * self.n * self.dt * math.sin(af.gamma_min_rad)
        if alt_end < max(g.ground_floor_m, 0.0) + g.guard_margin_m:
            descend = None
        level = (clamp(cmd.bank_rad if bank is None else bank, af.bank_min_rad * lim, af.bank_max_rad * lim), 0.0)
        right, left = af.bank_max_rad * lim, af.bank_min_rad * lim
        return [(cmd.bank_rad, cmd.gamma_rad), (right, gam), (left, gam), (0.0, climb), descend, level,
                (right, climb), (left, climb)]  # fmt: skip

    def _speed_cmd(self, cmd: Command) -> float:
        """An escape's speed command: the APF's, never under the speed floor."""
        return max(cmd.speed_mps, self.v_floor)

    def _command(self, est: VehicleEstimate, v: float, cmd: Command, c: tuple[float, float]) -> Command:
        bank, gamma = c
        v_c = self._speed_cmd(cmd)
        n_c = min(math.cos(gamma) / math.cos(bank), self.af.load_factor_max)
        gam = est.gamma_rad if math.isfinite(est.gamma_rad) else 0.0
        psi = est.heading_rad if math.isfinite(est.heading_rad) else 0.0
        vt = v * tas_factor(est)
        heading = psi + self.af.gravity_mps2 * math.tan(bank) / vt * self.n * self.dt  # where the escape heads
        return Command(thrust_cmd_n(self.af, self.g, v, v_c, n_c, gam), bank, gamma, wrap_pi(heading), v_c, n_c)


_Origin = tuple[float, float, float, float, float, float, float, float, float, float, float, tuple[float, ...]]


def _origin(af: Airframe, est: VehicleEstimate) -> _Origin:
    """What every path from ``est`` shares: position (NED), heading, bank and flight-path angle (0 where not finite),
    g tan(bank), cos and sin of the flight-path angle, time, the true-airspeed factor and the pieces' split times."""
    psi0 = est.heading_rad if math.isfinite(est.heading_rad) else 0.0
    phi0 = est.bank_rad if math.isfinite(est.bank_rad) else 0.0
    gam0 = est.gamma_rad if math.isfinite(est.gamma_rad) else 0.0
    ends = tuple(sorted({af.tau_bank_s, af.tau_gamma_s, math.inf}))
    return (est.north_m, est.east_m, est.down_m, psi0, phi0, gam0, af.gravity_mps2 * math.tan(phi0), math.cos(gam0),
            math.sin(gam0), est.t_s, tas_factor(est), ends)  # fmt: skip


class _Path:
    """The closed-form path of one held command from one estimate (see the module docs).

    Each lag is its equivalent delay: the current bank (flight-path angle) held for tau_bank (tau_gamma), then the
    commanded one. The path is a chain of up to three constant-turn, constant-climb pieces split at those times.
    """

    __slots__ = ("pieces", "pn", "pe", "pd", "psi0", "phi0", "gam0", "bank", "gamma", "t0", "v", "tb", "tg", "r")

    def __init__(self, af: Airframe, est: VehicleEstimate, v: float, bank: float, gamma: float,
                 origin: _Origin | None = None) -> None:  # fmt: skip
        """``v``: the true airspeed flown; ``origin``: :func:`_origin` of ``est``, if worked out already."""
        self.pn, self.pe, self.pd, self.psi0, self.phi0, self.gam0, g_tan0, cos0, sin0, self.t0, self.r, ends = (
            origin or _origin(af, est))  # fmt: skip
        self.tb, self.tg = tb, tg = af.tau_bank_s, af.tau_gamma_s
        self.bank, self.gamma, self.v = bank, gamma, v
        w0, w1 = g_tan0 / v, af.gravity_mps2 * math.tan(bank) / v
        c0, c1 = (v * cos0, v * sin0), (v * math.cos(gamma), v * math.sin(gamma))
        # pieces: (start time, north, east, up, heading at the start, turn rate, horizontal speed, climb rate, and the
        # heading's sine and cosine)
        pieces = []
        t, n, e, u, psi = 0.0, 0.0, 0.0, 0.0, self.psi0
        for end in ends:
            w = w0 if t < tb else w1
            vh, vz = c0 if t < tg else c1
            s, c = math.sin(psi), math.cos(psi)
            pieces.append((t, n, e, u, psi, w, vh, vz, s, c))
            if end == math.inf:
                break
            dn, de = _arc(psi, w, vh, end - t, s, c)
            n, e, u, psi, t = n + dn, e + de, u + vz * (end - t), psi + w * (end - t), end
        self.pieces = pieces

    def _piece(self, t: float) -> tuple[float, float, float, float, float, float, float, float, float, float]:
        pieces = self.pieces
        k = len(pieces) - 1
        while k > 0 and pieces[k][0] > t:
            k -= 1
        return pieces[k]

    def at(self, t: float) -> tuple[float, float, float]:
        """The position (NED) ``t`` s ahead."""
        t0, n, e, u, psi, w, vh, vz, s, c = self._piece(t)
        dn, de = _arc(psi, w, vh, t - t0, s, c)
        return self.pn + n + dn, self.pe + e + de, self.pd - u - vz * (t - t0)

    def state(self, t: float) -> VehicleEstimate:
        """The estimate ``t`` s ahead: the position of :meth:`at`, the heading, and the lags' exact bank and gamma."""
        n, e, d = self.at(t)
        t0, _, _, _, psi, w, _, _, _, _ = self._piece(t)
        psi += w * (t - t0)
        bank = self.bank + (self.phi0 - self.bank) * math.exp(-t / self.tb)
        gamma = self.gamma + (self.gam0 - self.gamma) * math.exp(-t / self.tg)
        return VehicleEstimate(self.t0 + t, n, e, d, wrap_pi(psi), self.v / self.r, gamma, bank, self.r)


def _arc(psi: float, w: float, vh: float, t: float, sin_psi: float, cos_psi: float) -> tuple[float, float]:
    """Displacement (north, east) after ``t`` s at horizontal speed ``vh`` from heading ``psi`` (its sine and cosine
    given) turning at ``w``."""
    if -1e-6 < w < 1e-6:
        return vh * t * cos_psi, vh * t * sin_psi
    r = vh / w
    return r * (math.sin(psi + w * t) - sin_psi), r * (cos_psi - math.cos(psi + w * t))
