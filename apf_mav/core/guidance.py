"""The pure guidance core: (guidance state, vehicle estimate) -> (command, guidance state).

No I/O, no clock, no randomness: the offline simulator, the live bridge and log
replay all call :meth:`Guidance.step` with an estimate and get the same command for
the same inputs. The guidance state carries what the core remembers between steps:
the active waypoint, the closest approach to it so far, and the desired velocity of
eq. (16) when that equation is integrated (``Gains.velocity_tau_s > 0``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .airframe import Airframe
from .capture import Capture, run_up_point
from .field import SIDE_DEADBAND, Obstacle, attraction, obstacle_params, repulsion_and_senses, surfaces_at
from .flyby import fly_by
from .frames import velocity_ned, wrap_pi
from .gains import Gains
from .guard import Guard
from .law import command_law, goal_inside_turn_circle, safe_command, tas_factor, turn_radius_m
from .mission import Mission
from .traffic import Track, TrafficConfig, traffic_repulsion
from .types import Command, GuidanceState, LegProgress, Vector, VehicleEstimate

NO_PROGRESS = LegProgress()


class Guidance:
    """One mission, obstacle set, airframe and gain set; :meth:`step` is a pure function."""

    engine = "python"  # which guidance flies (apf_mav.drivers.engines): the flight note and replay read it

    def __init__(
        self, airframe: Airframe, gains: Gains, mission: Mission, obstacles: tuple[Obstacle, ...] = (),
        traffic_cfg: TrafficConfig | None = None,
    ) -> None:  # fmt: skip
        self.airframe = airframe
        self.traffic_cfg = traffic_cfg or TrafficConfig()
        self.gains = gains
        self.mission = mission
        self.obstacles = tuple(obstacles)
        self._params = obstacle_params(self.obstacles)
        self._radii = tuple(mission.radius_m(i) for i in range(len(mission)))
        # an airframe with a cruise speed flies the mission at it, with fly-by turns (see _cruise_speed)
        self._cruise = airframe.speed_cruise_mps
        self._v_floor = airframe.speed_min_mps + gains.speed_margin_mps
        self._tan_bank = math.tan(min(abs(airframe.bank_min_rad), airframe.bank_max_rad))
        self._tan_descent = math.tan(abs(airframe.gamma_min_rad))
        # the radius a level turn at the bank limit has at the speed floor: the scale of every escape manoeuvre
        self.turn_radius_m = turn_radius_m(airframe, self._v_floor)
        self.capture = (Capture(self.obstacles, self.turn_radius_m, gains.capture_pass_radii, gains.capture_final_radii,
                                0.5 * gains.influence_m) if gains.capture_pass_radii > 0.0 else None)  # fmt: skip
        self.guard = Guard(airframe, gains, self._params) if gains.guard_horizon_s > 0.0 and self.obstacles else None

    def initial_state(self) -> GuidanceState:
        return GuidanceState(0, math.inf, None, None)

    def step(self, gs: GuidanceState, est: VehicleEstimate,
             traffic: Sequence[Track] = ()) -> tuple[Command, GuidanceState]:  # fmt: skip
        """Advance the waypoint sequencing and compute the command for the estimate ``est``; ``traffic``: the other
        aircraft known now (:mod:`apf_mav.core.traffic`), repelling from their closest approach.

        Always returns a finite command within the airframe's limits: a state so far out
        that the arithmetic overflows gets the safe command (wings level, level flight).
        """
        try:
            return self._step(gs, est, traffic)
        except ArithmeticError:
            return safe_command(self.airframe, self.gains, est), gs

    def _step(self, gs: GuidanceState, est: VehicleEstimate, traffic: Sequence[Track]) -> tuple[Command, GuidanceState]:
        wps = self.mission.waypoints_ned
        radii = self._radii
        idx, best, u_prev, t_prev, senses, progress, start, guard, approach, speed_i = gs  # unpacked once: the hot path
        pos = (est.north_m, est.east_m, est.down_m)
        isfinite = math.isfinite
        if not (isfinite(pos[0]) and isfinite(pos[1]) and isfinite(pos[2]) and isfinite(est.t_s)):
            return safe_command(self.airframe, self.gains, est), gs
        # waypoint sequencing: reached once inside the acceptance radius and no longer closing in, or nearer than
        # half a step's flight: a straight leg ends dead on its waypoint, and the step after the one nearest it can
        # find it just behind while the distance still shrank; its bearing is then straight back, its side a
        # rounding error (in still air the nearer of the two samples about it is within half a step)
        idx0 = idx
        half_step_m = 0.0
        if t_prev is not None and est.t_s > t_prev and isfinite(est.airspeed_mps):
            half_step_m = 0.5 * est.airspeed_mps * tas_factor(est) * (est.t_s - t_prev)
        while idx < len(wps):
            wp = wps[idx]
            dn, de, dd = pos[0] - wp[0], pos[1] - wp[1], pos[2] - wp[2]
            dist = math.sqrt(dn * dn + de * de + dd * dd)
            if dist <= radii[idx] and (dist > best or dist < half_step_m):
                idx += 1
                best = math.inf
                continue
            best = min(best, dist)
            break
        if idx >= len(wps):
            return safe_command(self.airframe, self.gains, est), GuidanceState(idx, best, u_prev, est.t_s, (), None,
                                                                                start)  # fmt: skip
        if idx != idx0:  # a new leg: rotation senses, progress, escapes and approaches start afresh
            senses, progress, approach = (), None, None
        g = self.gains
        goal = wps[idx]
        if self.capture is not None:
            approach = self.capture.update(pos, goal, radii[idx], best, dist, approach)
            if approach is not None and approach.stage == 1:
                goal = approach.run_up_ned
        if g.escape_after_s > 0.0:
            senses, progress = self._progress(est, goal, senses, progress or NO_PROGRESS)
            if progress.escape_wp_ned is not None:
                goal = progress.escape_wp_ned
        gn, ge, gd = goal
        att = attraction(g, pos[0], pos[1], pos[2], gn, ge, gd)  # eq. (13)
        hold = g.turn_circle_hold
        if g.descent_orbit > 0.0 and approach is None:
            att, orbit = self._descent_orbit(est, att, goal, radii[idx])
            hold = hold and not orbit
        turn_rate = 0.0
        if approach is not None and approach.stage == 2:  # the straight final: the attraction follows the line
            assert self.capture is not None
            dn_, de_ = self.capture.final_direction(pos, approach, goal)
            a_h = math.hypot(att[0], att[1])
            att = (a_h * dn_, a_h * de_, att[2])
            hold = False
        v_cmd = None
        if self._cruise is not None:
            if start is None:
                start = pos
            v_cmd = self._leg_speed(idx)
            fb = None
            if g.fly_by_turns and idx + 1 < len(wps) and goal is wps[idx] and approach is None:
                r_tas = tas_factor(est)  # the arc is flown in true airspeed; the leg speeds are equivalent
                v = (est.airspeed_mps if isfinite(est.airspeed_mps) else v_cmd) * r_tas
                radius = (v_cmd * r_tas) ** 2 / (self.airframe.gravity_mps2 * self._tan_bank * g.fly_by_turn_fraction)
                fb = fly_by(pos, v, wps[idx - 1] if idx else start, goal, wps[idx + 1], radius,
                            v * self.airframe.tau_bank_s)  # fmt: skip
            if fb is not None:  # the fly-by turn steers the attraction; its magnitude and climb stay
                a_h = math.hypot(att[0], att[1])
                att = (a_h * fb.dir_n, a_h * fb.dir_e, att[2])
                turn_rate = fb.turn_rate_rps
                hold = False
        pursuit = hold and turn_rate == 0.0
        if pursuit and g.pursuit_arc:
            turn_rate = self._arc_rate(est, goal, radii[idx])
        at_pos = None
        if self.obstacles:
            at_pos = surfaces_at(self._params, *pos)
            q, surfaces = pos, at_pos
            if g.lookahead_s > 0.0:
                q, surfaces = self._lookahead_point(est, pos, at_pos)
            rep, used = repulsion_and_senses(
                g, self.obstacles, q[0], q[1], q[2], gn, ge, est.heading_rad, gd,
                senses if g.rotation_latch else None, surfaces, min(math.dist(pos, goal), math.dist(q, goal)),
            )  # eq. (14)  # fmt: skip
            if g.rotation_latch:
                senses = _merge_senses(senses, used)
            in_range = rep[0] != 0.0 or rep[1] != 0.0
            if hold and in_range:  # a surface in range: the hold acts on the attraction alone
                att, hold = self._hold_attraction(est, att, goal), False
            r = (att[0] + rep[0], att[1] + rep[1], att[2] + rep[2])  # eq. (15)
            if turn_rate != 0.0 and in_range:
                # an arc's feed-forward (fly-by or pursuit) yields to the field: weighted by the attraction's share
                a_h, r_h = math.hypot(att[0], att[1]), math.hypot(rep[0], rep[1])
                turn_rate *= a_h / (a_h + r_h)
        else:
            r = att
        if traffic:  # other aircraft: eq. (14) at their closest approach, turning right (apf_mav.core.traffic)
            vel = velocity_ned(est.airspeed_mps * tas_factor(est), est.heading_rad, est.gamma_rad)
            tr = traffic_repulsion(g, pos, vel, est.heading_rad, traffic, est.t_s, self.traffic_cfg)
            if tr != (0.0, 0.0, 0.0):
                if hold:  # as for a surface: the hold acts on the attraction alone
                    r = _plus(self._hold_attraction(est, att, goal), (r[0] - att[0], r[1] - att[1], r[2] - att[2]))
                    hold = False
                r = _plus(r, tr)
        if v_cmd is not None:  # cruise: the field gives the direction, the mission the speed
            u_eq, v_cmd = self._cruise_velocity(est, r, att, v_cmd, goal, pursuit, radii[idx])
        else:
            scale = 1.0 / g.damping_n_s_per_m
            if g.speed_from_attraction and self.obstacles:
                r_mag = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
                a_mag = math.sqrt(att[0] * att[0] + att[1] * att[1] + att[2] * att[2])
                if r_mag > a_mag:
                    scale *= a_mag / r_mag
            u_eq = (r[0] * scale, r[1] * scale, r[2] * scale)
        if g.velocity_tau_s > 0.0 and u_prev is not None and t_prev is not None and est.t_s > t_prev:
            # eq. (16) solved exactly over the step with R held: U -> R / lambda with time constant m / lambda
            w = math.exp(-(est.t_s - t_prev) / g.velocity_tau_s)
            u = tuple(ue + (up - ue) * w for ue, up in zip(u_eq, u_prev))
        else:
            u = u_eq
        if g.ground_floor_m > 0.0:
            # the altitude floor: descend no faster than (alt - floor) / tau, climb below the floor
            max_down = (-pos[2] - g.ground_floor_m) / g.ground_tau_s
            if u[2] > max_down:
                u = (u[0], u[1], max_down)
        # still holding (nothing in range): the command law holds the heading, the speed of eq. (21) kept
        # the hold's margin, the acceptance radius, here only: on the attraction-alone hold beside surfaces and in
        # the pursuit arc it cost 2 of the 300 obstacle fields (issue 14's note)
        cmd = command_law(self.airframe, g, est, u, goal if hold else None, v_cmd, turn_rate,
                          radii[idx], speed_i)  # eqs. (17)-(24)
        if self.guard is not None and at_pos is not None:  # the last-resort layer (apf_mav.core.guard)
            cmd, guard = self.guard.apply(est, cmd, guard, [s[0] for s in at_pos])
        if g.speed_integral_per_s2 > 0.0:
            speed_i = self._speed_integral(speed_i, cmd, est, t_prev)
        return cmd, GuidanceState(idx, best, u, est.t_s, senses, progress, start, guard, approach, speed_i)

    def _descent_orbit(self, est: VehicleEstimate, att: Vector, goal: Vector, radius_m: float) -> tuple[Vector, bool]:
        """A waypoint so far below that even the steepest descent would pass over it (more than the acceptance radius
        above it, and below ``descent_orbit`` times tan |gamma_min| of the horizontal distance): the attraction's
        horizontal part turns to the tangent of the circle about the waypoint nearer the heading (right when dead
        ahead or astern), its vertical part kept. The aircraft circles down, drifting out where the circle is
        tighter than its turn, and turns in once the descent fits. Whether it orbits."""
        above = goal[2] - est.down_m
        if above <= radius_m:
            return att, False
        dn, de = goal[0] - est.north_m, goal[1] - est.east_m
        h = math.hypot(dn, de)
        if above <= h * self._tan_descent * self.gains.descent_orbit or h < 1e-6:
            return att, False
        psi = est.heading_rad
        # the sine of the heading's angle right of the bearing, times h: dead ahead, astern or no heading: right
        s = math.sin(psi) * dn - math.cos(psi) * de if math.isfinite(psi) else 0.0
        k = math.hypot(att[0], att[1]) / h * (1.0 if s > -SIDE_DEADBAND * h else -1.0)
        return (-k * de, k * dn, att[2]), True

    def _speed_integral(self, speed_i: float, cmd: Command, est: VehicleEstimate, t_prev: float | None) -> float:
        """The speed loop's integral action after a command: ``m * speed_integral_per_s2`` times the airspeed error
        (v_c - v) integrated over the step, none while the thrust is saturated in the error's direction
        (conditional integration) and at most ``speed_integral_max`` of the thrust range either way: the drag and
        thrust the profile gets wrong, learned in flight (issue 16: a hand-made profile is right near one speed)."""
        v = est.airspeed_mps
        if t_prev is None or not math.isfinite(v):
            return speed_i
        dt = est.t_s - t_prev
        if not 0.0 < dt <= 0.5:  # a gap: hold what was learned
            return speed_i
        af = self.airframe
        e = cmd.speed_mps - v
        if (e > 0.0 and cmd.thrust_n >= af.thrust_max_n) or (e < 0.0 and cmd.thrust_n <= af.thrust_min_n):
            return speed_i
        lim = self.gains.speed_integral_max * (af.thrust_max_n - af.thrust_min_n)
        x = speed_i + af.mass_kg * self.gains.speed_integral_per_s2 * e * dt
        return -lim if x < -lim else lim if x > lim else x

    def _hold_attraction(self, est: VehicleEstimate, att: Vector, goal: Vector) -> Vector:
        """The turn-circle hold, on the attraction alone: a goal inside the turn circle on the side the attraction
        turns to cannot be reached by turning now, so the attraction is taken along the heading (its magnitude
        and climb kept). The repulsion of eq. (15) is added afterwards: the hold never suppresses a turn away
        from a surface (issue 12: holding the whole command flew the aircraft wings-level into towers)."""
        psi = est.heading_rad
        if not math.isfinite(psi):
            return att
        e_att = wrap_pi(math.atan2(att[1], att[0]) - psi)
        v = (est.airspeed_mps if est.airspeed_mps > 1.0 else 1.0) * tas_factor(est)
        if e_att == 0.0 or not goal_inside_turn_circle(self.airframe, est, v, e_att, goal):
            return att
        a_h = math.hypot(att[0], att[1])
        return (a_h * math.cos(psi), a_h * math.sin(psi), att[2])

    def _arc_rate(self, est: VehicleEstimate, goal: Vector, radius_m: float) -> float:
        """The turn rate fed forward on a pursuit: what the heading loop lacks to fly the arc through the goal.

        The circle tangent to the velocity through a goal at horizontal distance d and bearing eta off the heading
        has the turn rate 2 v sin(eta) / d. The heading loop alone gives omega_psi * eta, which is less once the
        goal is near: the aircraft then passes it abeam, and a pass that misses by a little repeats every circuit
        (the orbit of issue 12). The difference is fed forward, as the fly-by arc's; none while the goal is inside
        the turn circle, where the hold flies straight on, nor within the acceptance radius (``radius_m``), where
        the goal is being passed and 1 / d would make the rate a function of float rounding."""
        psi, v = est.heading_rad, est.airspeed_mps
        if not (math.isfinite(psi) and math.isfinite(v)) or v <= 1.0:
            return 0.0
        v *= tas_factor(est)  # the arc: true airspeed
        dn, de = goal[0] - est.north_m, goal[1] - est.east_m
        d = math.hypot(dn, de)
        if d < radius_m or d < 1e-6:
            return 0.0
        eta = wrap_pi(math.atan2(de, dn) - psi)
        if eta == 0.0 or goal_inside_turn_circle(self.airframe, est, v, eta, goal):
            return 0.0
        need = 2.0 * v * math.cos(est.gamma_rad) * math.sin(eta) / d
        have = self.gains.omega_psi_per_s * eta
        return need - have if abs(need) > abs(have) else 0.0

    def _leg_speed(self, idx: int) -> float:
        return leg_speed(self.airframe, self.mission, idx, self._v_floor)

    def _cruise_velocity(self, est: VehicleEstimate, r: Vector, att: Vector, v_leg: float, goal: Vector,
                         pursuit: bool, radius_m: float) -> tuple[Vector, float]:  # fmt: skip
        """U for an airframe with a cruise speed: the field's direction, the leg's cruise speed, slower only where
        the geometry needs it.

        * an obstacle close ahead: by |R| / |F_att| (< 1 when the repulsion holds the aircraft back), down to
          V_min + margin;
        * a goal pursued straight (no fly-by arc) that a bank-limited turn cannot reach at this speed: the
          speed whose turn circle still reaches it (a goal at distance d and bearing e off the heading is
          inside the turn circle of radius R when d < 2 R sin|e|); not for a goal being passed within two
          acceptance radii, which counts as reached.
        """
        r_mag = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
        if r_mag < 1e-9:
            r, r_mag = att, math.sqrt(att[0] * att[0] + att[1] * att[1] + att[2] * att[2])
            if r_mag < 1e-9:
                return (0.0, 0.0, 0.0), v_leg
        v = v_leg
        floor = self._v_floor
        if self.obstacles:
            a_mag = math.sqrt(att[0] * att[0] + att[1] * att[1] + att[2] * att[2])
            if a_mag > 1e-9 and r_mag < a_mag:
                v = floor + (v - floor) * r_mag / a_mag
        if pursuit and math.isfinite(est.heading_rad):
            dn, de = goal[0] - est.north_m, goal[1] - est.east_m
            d = math.hypot(dn, de)
            s = abs(math.sin(wrap_pi(math.atan2(de, dn) - est.heading_rad)))
            if s > 0.05 and d > 2.0 * radius_m:  # the turn circle is the true airspeed's, the speed equivalent
                v_turn = math.sqrt(self.airframe.gravity_mps2 * self._tan_bank * d / (2.0 * s)) / tas_factor(est)
                v = min(v, v_turn)
        v = max(v, floor)
        k = v / r_mag
        return (r[0] * k, r[1] * k, r[2] * k), v

    def _lookahead_point(
        self, est: VehicleEstimate, pos: Vector, at_pos: list[tuple[float, float, float, float]]
    ) -> tuple[Vector, list[tuple[float, float, float, float]]]:
        """Where the repulsion is taken, and the obstacles' surfaces seen from there: the point
        ``lookahead_s`` ahead on the velocity, if nearer a surface.

        A fixed-wing aircraft cannot stop; it reacts to where it will be (the look-ahead of
        pursuit guidance). Beside or past an obstacle the current point is the nearer one.
        """
        v = est.airspeed_mps if math.isfinite(est.airspeed_mps) else 0.0
        v = min(max(v, 0.0), self.airframe.speed_max_mps)
        f = v * tas_factor(est) * self.gains.lookahead_s  # the distance flown: true airspeed
        ch = math.cos(est.gamma_rad) if math.isfinite(est.gamma_rad) else 1.0
        sg = math.sin(est.gamma_rad) if math.isfinite(est.gamma_rad) else 0.0
        psi = est.heading_rad if math.isfinite(est.heading_rad) else 0.0
        here = min([s[0] for s in at_pos])
        if here - f > self.gains.influence_m:  # nothing in reach from here or from the point ahead
            return pos, at_pos
        ahead = (pos[0] + f * ch * math.cos(psi), pos[1] + f * ch * math.sin(psi), pos[2] - f * sg)
        at_ahead = surfaces_at(self._params, *ahead)
        if min([s[0] for s in at_ahead]) < here:
            return ahead, at_ahead
        return pos, at_pos

    def _progress(
        self, est: VehicleEstimate, wp: Vector, senses: tuple[int, ...], p: LegProgress
    ) -> tuple[tuple[int, ...], LegProgress]:
        """Orbit and local-minimum detection, and the escape (see the module docs): the new senses and progress."""
        g = self.gains
        t = est.t_s
        pos = (est.north_m, est.east_m, est.down_m)
        r_turn = self.turn_radius_m
        if p.escape_wp_ned is not None and p.escape_t_s is not None:
            if math.dist(pos, p.escape_wp_ned) < 1.5 * r_turn or t - p.escape_t_s > g.escape_after_s:
                return senses, LegProgress(math.inf, t, None, None, p.escapes)  # escape over: back to the waypoint
            return senses, p
        dist = math.dist(pos, wp)
        if p.t_s is None or dist < p.best_m - g.escape_progress_m:
            return senses, LegProgress(min(dist, p.best_m) if p.t_s is not None else dist, t, None, None, p.escapes)
        if t - p.t_s <= g.escape_after_s:
            return senses, p
        # stuck: switch the rotation sense of every obstacle met on this leg, and near the goal fly a run-up
        senses = tuple(-s for s in senses)
        if dist < 3.0 * r_turn:
            return senses, LegProgress(math.inf, t, self._run_up_point(est, wp), t, p.escapes + 1)
        return senses, LegProgress(dist, t, None, None, p.escapes + 1)

    def _run_up_point(self, est: VehicleEstimate, wp: Vector) -> Vector:
        """The escape's virtual waypoint: 3 turn radii from ``wp`` on a clear line back to it (12 bearings)."""
        own = math.atan2(est.east_m - wp[1], est.north_m - wp[0])
        return run_up_point(self.obstacles, wp, own, 3.0 * self.turn_radius_m, 0.5 * self.gains.influence_m,
                            bearings=12)  # fmt: skip


def leg_speed(airframe: Airframe, mission: Mission, idx: int, v_floor: float) -> float:
    """The cruise airspeed of the leg to waypoint ``idx`` for an airframe with a cruise speed: the mission's
    (DO_CHANGE_SPEED), else the airframe's, within ``v_floor`` (V_min + the speed margin) and V_max."""
    v = mission.speed_mps(idx)
    v = airframe.speed_cruise_mps if v is None else v
    assert v is not None
    return min(max(v, v_floor), airframe.speed_max_mps)


def _merge_senses(latched: tuple[int, ...], used: tuple[int, ...]) -> tuple[int, ...]:
    if not latched:
        return used
    return tuple(a if a != 0 else b for a, b in zip(latched, used))


def _plus(a: Vector, b: Vector) -> Vector:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])
