"""Every scenario's numbers as arrays, one row per flight: what the batch engines (:mod:`.engine`, :mod:`.compiled`)
and the bridge's compiled guidance read of the airframe, the gains and the mission."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..core.guidance import leg_speed
from ..formats.scenario import Scenario


class Params:
    """Every scenario's numbers as arrays of shape (N,) (waypoints (N, W, 3))."""

    def __init__(self, scs: list[Scenario]) -> None:
        def arr(f: Any) -> Any:
            return np.array([float(f(sc)) for sc in scs])

        self.n = len(scs)
        w = max(len(sc.mission) for sc in scs)
        self.n_wp = np.array([len(sc.mission) for sc in scs])
        self.wps = np.zeros((self.n, w, 3))
        self.radii = np.ones((self.n, w))
        for i, sc in enumerate(scs):
            k = len(sc.mission)
            self.wps[i, :k] = np.array(sc.mission.waypoints_ned)
            self.radii[i, :k] = [sc.mission.radius_m(j) for j in range(k)]
        af = lambda name: arr(lambda sc: getattr(sc.airframe, name))  # noqa: E731
        gn = lambda name: arr(lambda sc: getattr(sc.gains, name))  # noqa: E731
        self.mass, self.weight, self.grav = af("mass_kg"), af("weight_n"), af("gravity_mps2")
        self.rho, self.area, self.cd0, self.k_ind = af("air_density_kgpm3"), af("wing_area_m2"), af("cd0"), \
            af("induced_drag_k")  # fmt: skip
        self.gmin, self.gmax, self.bmin, self.bmax = af("gamma_min_rad"), af("gamma_max_rad"), af("bank_min_rad"), \
            af("bank_max_rad")  # fmt: skip
        self.vmin, self.vmax, self.tmin, self.tmax = af("speed_min_mps"), af("speed_max_mps"), af("thrust_min_n"), \
            af("thrust_max_n")  # fmt: skip
        self.nmax = af("load_factor_max")
        self.tau_t, self.tau_b, self.tau_g = af("tau_thrust_s"), af("tau_bank_s"), af("tau_gamma_s")
        self.tan_bank = np.tan(np.minimum(np.abs(self.bmin), self.bmax))
        self.k_att, self.cap = gn("attraction_n_per_m"), gn("attraction_cap_m")
        self.damping = gn("damping_n_s_per_m")
        self.vtau = gn("velocity_tau_s")
        self.hold = np.array([sc.gains.turn_circle_hold for sc in scs])
        self.orbit = gn("descent_orbit")
        self.tan_desc = np.tan(np.abs(self.gmin))
        self.arc = np.array([sc.gains.pursuit_arc for sc in scs]) & self.hold
        self.om_v, self.om_g, self.om_p = gn("omega_v_per_s"), gn("omega_gamma_per_s"), gn("omega_psi_per_s")
        self.margin, self.protect = gn("speed_margin_mps"), gn("speed_protect_mps")
        self.floor, self.floor_tau = gn("ground_floor_m"), gn("ground_tau_s")
        self.ki, self.i_max = gn("speed_integral_per_s2"), gn("speed_integral_max")
        self.wind = np.array([sc.wind_ned_mps for sc in scs], dtype=float)
        self.v_floor = self.vmin + self.margin
        # the field (eq. 14, the swirl form) and the guidance around it
        self.influence, self.k_rep, self.k_rep_decay = gn("influence_m"), gn("repulsion_n"), gn("repulsion_decay_per_m")
        self.goal_rep, self.goal_rep_power, self.swirl = gn("goal_repulsion_m"), gn("goal_repulsion_power"), gn("swirl")
        flag = lambda name: np.array([bool(getattr(sc.gains, name)) for sc in scs])  # noqa: E731
        self.head_on, self.latch = flag("swirl_head_on"), flag("rotation_latch")
        self.sfa = flag("speed_from_attraction")
        self.lookahead = gn("lookahead_s")
        # the safety layer (core.guard.Guard)
        self.g_margin, self.g_dt, self.g_release = gn("guard_margin_m"), gn("guard_step_s"), gn("guard_release_m")
        self.g_wait = gn("guard_wait_s")
        self.g_n = np.array([float(max(1, math.ceil(sc.gains.guard_horizon_s / sc.gains.guard_step_s - 1e-9)))
                             for sc in scs])  # fmt: skip
        self.guard = gn("guard_horizon_s") > 0.0
        # an airframe with a cruise speed (the compiled guidance step): the leg speeds, the fly-by turns
        self.cruise = np.array([sc.airframe.speed_cruise_mps is not None for sc in scs])
        self.fly_by, self.fly_by_frac = flag("fly_by_turns"), gn("fly_by_turn_fraction")
        self.leg_v = np.zeros((self.n, w))
        for i, sc in enumerate(scs):
            if sc.airframe.speed_cruise_mps is not None:
                v_floor = sc.airframe.speed_min_mps + sc.gains.speed_margin_mps
                self.leg_v[i, : len(sc.mission)] = [leg_speed(sc.airframe, sc.mission, j, v_floor)
                                                    for j in range(len(sc.mission))]  # fmt: skip
