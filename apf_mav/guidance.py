"""The pure guidance core: (guidance state, vehicle estimate) -> (command, guidance state).

No I/O, no clock, no randomness: the offline simulator, the live bridge and log
replay all call :meth:`Guidance.step` with an estimate and get the same command for
the same inputs. The guidance state carries what the core remembers between steps:
the active waypoint, the closest approach to it so far, and the desired velocity of
eq. (16) when that equation is integrated (``Gains.velocity_tau_s > 0``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .airframe import Airframe
from .field import Obstacle, resultant
from .gains import Gains
from .law import Command, VehicleEstimate, command_law, safe_command
from .mission import Mission


class GuidanceState(NamedTuple):
    wp_index: int  # the waypoint being flown to; == len(mission) once all are reached
    best_dist_m: float  # closest approach to the active waypoint so far
    desired_velocity_ned: tuple[float, float, float] | None  # U of eq. (16), None before the first step
    t_last_s: float | None  # time of the previous step


class Guidance:
    """One mission, obstacle set, airframe and gain set; :meth:`step` is a pure function."""

    def __init__(
        self, airframe: Airframe, gains: Gains, mission: Mission, obstacles: tuple[Obstacle, ...] = ()
    ) -> None:
        self.airframe = airframe
        self.gains = gains
        self.mission = mission
        self.obstacles = tuple(obstacles)

    def initial_state(self) -> GuidanceState:
        return GuidanceState(0, math.inf, None, None)

    def step(self, gs: GuidanceState, est: VehicleEstimate) -> tuple[Command, GuidanceState]:
        """Advance the waypoint sequencing and compute the command for the estimate ``est``.

        Always returns a finite command within the airframe's limits: a state so far out
        that the arithmetic overflows gets the safe command (wings level, level flight).
        """
        try:
            return self._step(gs, est)
        except ArithmeticError:
            return safe_command(self.airframe, self.gains, est), gs

    def _step(self, gs: GuidanceState, est: VehicleEstimate) -> tuple[Command, GuidanceState]:
        wps = self.mission.waypoints_ned
        idx, best, u_prev, t_prev = gs
        pos = (est.north_m, est.east_m, est.down_m)
        if not all(math.isfinite(x) for x in pos):
            return safe_command(self.airframe, self.gains, est), gs
        # waypoint sequencing: reached once inside the acceptance radius and no longer closing in
        while idx < len(wps):
            wp = wps[idx]
            dn, de, dd = pos[0] - wp[0], pos[1] - wp[1], pos[2] - wp[2]
            dist = math.sqrt(dn * dn + de * de + dd * dd)
            if dist <= self.mission.acceptance_radius_m and dist > best:
                idx += 1
                best = math.inf
                continue
            best = min(best, dist)
            break
        if idx >= len(wps):
            return safe_command(self.airframe, self.gains, est), GuidanceState(idx, best, u_prev, est.t_s)
        g = self.gains
        r, att = resultant(g, self.obstacles, pos[0], pos[1], pos[2], wps[idx], est.heading_rad)  # eq. (15)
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
        cmd = command_law(self.airframe, g, est, u, wps[idx] if g.turn_circle_hold else None)  # eqs. (17)-(24)
        return cmd, GuidanceState(idx, best, u, est.t_s)
