"""Guidance gains: every number the paper leaves to the designer, in one frozen dataclass.

Defaults are tuned on the built-in paper scenarios (see the closing notes of the
paper-core issue for the numbers); scenario files override any of them under
``[gains]``, angles in degrees where a key ends in ``_deg``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

from ..errors import InputError


@dataclass(frozen=True, slots=True)
class Gains:
    """APF and command-law gains (SI units; forces in newtons of virtual force)."""

    # potential field, eqs. (12)-(15)
    attraction_n_per_m: float = 1.0  # K_a
    attraction_cap_m: float = 30.0  # attraction stops growing beyond this goal distance; 0 = the paper's unbounded form
    # K_rep and d0 from the gain sweep over the 300 benchmark fields (issue 12's note): 75 N within 25 m
    repulsion_n: float = 75.0  # K_rep: repulsion magnitude at the surface
    repulsion_decay_per_m: float = 0.05  # k_rep: exponential decay with surface distance
    influence_m: float = 25.0  # d0: no repulsion beyond this surface distance
    repulsion: Literal["swirl", "paper"] = "swirl"  # see apf_mav.core.field
    swirl: float = 0.2  # tangential / radial ratio of the "swirl" form
    # eq. (16): R - lambda V = m dV/dt
    damping_n_s_per_m: float = 2.0  # lambda; |U| = |R| / lambda at equilibrium
    velocity_tau_s: float = 0.0  # m / lambda of eq. (16); 0 uses the equilibrium U = R / lambda directly
    speed_from_attraction: bool = True  # |U| capped at |F_att| / lambda: repulsion steers, it does not speed up
    turn_circle_hold: bool = True  # hold heading while the goal is inside the turn circle (no orbiting)
    # eqs. (22)-(24)
    omega_v_per_s: float = 1.0  # speed loop bandwidth
    omega_gamma_per_s: float = 1.0  # flight-path loop bandwidth
    omega_psi_per_s: float = 0.8  # heading loop bandwidth
    speed_margin_mps: float = 1.0  # the speed command never goes below V_min + this margin
    # issue 7: guidance that does not get stuck (each switchable; apf_mav.core.guidance documents them)
    goal_repulsion_m: float = 60.0  # GNRON: repulsion times min(1, d_goal / this)^power; 0 = off
    goal_repulsion_power: float = 2.0  # n of Ge & Cui's rho_goal^n
    rotation_latch: bool = True  # swirl sense chosen once per encounter, shared by a cluster of obstacles
    ground_floor_m: float = 3.0  # altitude floor: descent limited to (alt - floor) / ground_tau_s; 0 = off
    ground_tau_s: float = 2.0  # time constant of the approach to the floor
    escape_after_s: float = 0.0  # no progress toward the goal for this long: escape (measured no gain); 0 = off
    escape_progress_m: float = 5.0  # what counts as progress: a new closest approach by this much
    swirl_head_on: bool = True  # the swirl scaled by how squarely the heading points into the obstacle
    lookahead_s: float = 2.0  # repulsion taken where the aircraft will be in this time if nearer a surface; 0 = off
    speed_protect_mps: float = 0.5  # band above V_min where climb and bank give way to airspeed; 0 = off
    # issue 11: an airframe with a cruise speed flies its mission at it (apf_mav.core.guidance)
    fly_by_turns: bool = True  # turn through a waypoint toward the next one (apf_mav.core.flyby)
    fly_by_turn_fraction: float = 0.8  # the fly-by arc's turn rate, a fraction of the bank limit's (room to correct)
    # issue 12: the last-resort safety layer under the APF (apf_mav.core.guard)
    guard_horizon_s: float = 3.0  # how far ahead a held command is predicted; 0 = no guard
    guard_step_s: float = 0.25  # the prediction's sample spacing
    guard_margin_m: float = 4.0  # a predicted path keeps this (plus half a sample's flight): the model's error
    guard_release_m: float = 2.0  # an escape ends once the APF's path is clear by this much more
    # other aircraft (apf_mav.core.traffic): K_rep and d0 at the closest approach; the decay is k_rep's
    traffic_repulsion_n: float = 150.0
    traffic_influence_m: float = 40.0
    capture_pass_radii: float = 0.0  # a missed pass within this many acceptance radii: a final (4: worse); 0 = off
    capture_final_radii: float = 3.0  # the final's length, in turn radii at the speed floor
    guard_wait_s: float = 0.25  # the APF keeps control while an escape would still be clear after this much more
    pursuit_arc: bool = True  # a pursuit turn flies the arc through the goal (apf_mav.core.guidance._arc_rate)
    # issue 16: a speed loop that holds when the airframe's profile is wrong (apf_mav.core.guidance._speed_integral)
    speed_integral_per_s2: float = 0.1  # thrust += m * this * the integral of (v_c - v); 0 = off (eq. 22 alone)
    speed_integral_max: float = 0.5  # the integral's thrust, at most this share of the thrust range (anti-windup)
    # a waypoint steeper below than this share of the steepest descent: orbit it descending (Guidance._descent_orbit)
    descent_orbit: float = 0.8  # 0 = off

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_BOOLEAN = {"speed_from_attraction", "turn_circle_hold", "rotation_latch", "swirl_head_on", "fly_by_turns",
            "pursuit_arc"}
# not here, so positive: influence_m, traffic_influence_m and repulsion_decay_per_m (with d0 = 0 or k_rep = 0,
# eq. (14)'s continuous form divides by 1 - exp(-k_rep d0) = 0)
_NON_NEGATIVE = {
    "attraction_cap_m",
    "descent_orbit",
    "repulsion_n",
    "traffic_repulsion_n",
    "swirl",
    "velocity_tau_s",
    "speed_margin_mps",
    "goal_repulsion_m",
    "ground_floor_m",
    "escape_after_s",
    "speed_protect_mps",
    "lookahead_s",
    "guard_horizon_s",
    "guard_margin_m",
    "guard_release_m",
    "guard_wait_s",
    "capture_pass_radii",
    "speed_integral_per_s2",
}


_FRACTIONS = {"fly_by_turn_fraction", "speed_integral_max"}
# the guard's sample spacing: under 0.02 s a prediction costs more than a step's budget; over 1 s the aircraft flies
# 13-25 m between samples, and the conflict threshold (margin + half a sample's flight) swallows the field
_RANGES = {"guard_step_s": (0.02, 1.0)}


def gains_from_mapping(data: dict[str, Any], where: str, base: Gains | None = None) -> Gains:
    """Gains from a ``[gains]`` table; unknown keys and bad values are one-line errors."""
    base = base or Gains()
    values = base.to_dict()
    known = {f.name for f in fields(Gains)}
    for key, value in data.items():
        if key not in known:
            raise InputError(where, f"unknown gain {key!r}")
        if key in _BOOLEAN:
            if not isinstance(value, bool):
                raise InputError(where, f"{key} must be true or false, got {value!r}")
        elif key == "repulsion":
            if value not in ("swirl", "paper"):
                raise InputError(where, f"repulsion must be 'swirl' or 'paper', got {value!r}")
        elif not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise InputError(where, f"{key} must be a finite number, got {value!r}")
        elif key in _NON_NEGATIVE and value < 0:
            raise InputError(where, f"{key} must not be negative, got {value!r}")
        elif key not in _NON_NEGATIVE and value <= 0:
            raise InputError(where, f"{key} must be positive, got {value!r}")
        elif key in _FRACTIONS and value > 1:
            raise InputError(where, f"{key} must be within (0, 1], got {value!r}")
        elif key in _RANGES and not _RANGES[key][0] <= value <= _RANGES[key][1]:
            lo, hi = _RANGES[key]
            raise InputError(where, f"{key} must be within [{lo}, {hi}], got {value!r}")
        values[key] = value
    return Gains(**values)


def paper_form() -> Gains:
    """Plain paper APF: eq. (13) unbounded, eq. (14) radial from the centre, U = R / lambda, no additions.

    Every addition of apf-mav that can be switched off is off: the attraction cap, the
    swirl (``repulsion="paper"``), the speed cap from the attraction and the turn-circle
    hold. What stays is what any flyable implementation needs: the command law's
    saturations, the speed floor V_min + margin and the safe fallback (:mod:`apf_mav.core.law`).
    """
    return Gains(
        attraction_cap_m=0.0,
        repulsion="paper",
        speed_from_attraction=False,
        turn_circle_hold=False,
        goal_repulsion_m=0.0,
        rotation_latch=False,
        ground_floor_m=0.0,
        escape_after_s=0.0,
        speed_protect_mps=0.0,
        lookahead_s=0.0,
        guard_horizon_s=0.0,
        capture_pass_radii=0.0,
        pursuit_arc=False,
        speed_integral_per_s2=0.0,
        descent_orbit=0.0,
    )
