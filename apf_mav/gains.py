"""Guidance gains: every number the paper leaves to the designer, in one frozen dataclass.

Defaults are tuned on the built-in paper scenarios (see the closing notes of the
paper-core issue for the numbers); scenario files override any of them under
``[gains]``, angles in degrees where a key ends in ``_deg``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

from .errors import InputError


@dataclass(frozen=True, slots=True)
class Gains:
    """APF and command-law gains (SI units; forces in newtons of virtual force)."""

    # potential field, eqs. (12)-(15)
    attraction_n_per_m: float = 1.0  # K_a
    attraction_cap_m: float = 30.0  # attraction stops growing beyond this goal distance; 0 = the paper's unbounded form
    repulsion_n: float = 150.0  # K_rep: repulsion magnitude at the surface
    repulsion_decay_per_m: float = 0.05  # k_rep: exponential decay with surface distance
    influence_m: float = 40.0  # d0: no repulsion beyond this surface distance
    repulsion: Literal["swirl", "paper"] = "swirl"  # see apf_mav.field
    swirl: float = 1.0  # tangential / radial ratio of the "swirl" form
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

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_BOOLEAN = {"speed_from_attraction", "turn_circle_hold"}
_NON_NEGATIVE = {
    "attraction_cap_m",
    "repulsion_n",
    "repulsion_decay_per_m",
    "influence_m",
    "swirl",
    "velocity_tau_s",
    "speed_margin_mps",
}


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
        values[key] = value
    return Gains(**values)
