"""The airframe: the paper's Table 1 and the values it leaves out.

One :class:`Airframe` is shared by the plant (``sitl_plant.dynamics``) and the
guidance (``apf_mav.core.law``), so both sides of the loop always use the same numbers.
The built-in ``aerosonde`` lives in ``apf_mav/airframes/aerosonde.toml`` with a
comment on the source of every value; a user's TOML file overrides any of them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from ..errors import InputError


@dataclass(frozen=True, slots=True)
class Airframe:
    """Aircraft parameters, SI units and radians.

    The derived values (``stall_speed_mps``, ``induced_drag_k``,
    ``load_factor_max``) are computed in ``__post_init__``, never typed in.
    """

    name: str
    mass_kg: float
    wing_area_m2: float
    cd0: float
    cl_max: float
    air_density_kgpm3: float
    gamma_min_rad: float
    gamma_max_rad: float
    bank_min_rad: float
    bank_max_rad: float
    speed_min_mps: float
    speed_max_mps: float
    thrust_min_n: float
    thrust_max_n: float
    wing_span_m: float
    oswald_efficiency: float
    tau_thrust_s: float
    tau_bank_s: float
    tau_gamma_s: float
    pitch_offset_rad: float = 0.0
    gravity_mps2: float = 9.80665
    induced_drag_k_override: float | None = None
    # derived, filled in by __post_init__
    induced_drag_k: float = field(init=False)
    stall_speed_mps: float = field(init=False)
    load_factor_max: float = field(init=False)
    weight_n: float = field(init=False)

    def __post_init__(self) -> None:
        _validate(self)
        aspect_ratio = self.wing_span_m**2 / self.wing_area_m2
        k = self.induced_drag_k_override
        if k is None:
            k = 1.0 / (math.pi * self.oswald_efficiency * aspect_ratio)
        set_ = object.__setattr__
        set_(self, "induced_drag_k", k)
        set_(self, "weight_n", self.mass_kg * self.gravity_mps2)
        # eq. (8): lift equals weight at C_L
        set_(
            self,
            "stall_speed_mps",
            math.sqrt(2.0 * self.weight_n / (self.air_density_kgpm3 * self.cl_max * self.wing_area_m2)),
        )
        # the load factor a coordinated level turn at the bank limit needs
        set_(self, "load_factor_max", 1.0 / math.cos(max(abs(self.bank_min_rad), abs(self.bank_max_rad))))

    def drag_n(self, speed_mps: float, load_factor: float) -> float:
        """Eq. (6): parasitic plus induced drag at airspeed ``speed_mps`` and load factor ``n``."""
        q_s = 0.5 * self.air_density_kgpm3 * speed_mps * speed_mps * self.wing_area_m2
        return q_s * self.cd0 + self.induced_drag_k * (load_factor * self.weight_n) ** 2 / q_s

    def to_dict(self) -> dict[str, Any]:
        """All values, derived ones included, for summaries (radians, SI)."""
        d = asdict(self)
        d.pop("induced_drag_k_override")
        return d


_POSITIVE = (
    "mass_kg",
    "wing_area_m2",
    "cl_max",
    "air_density_kgpm3",
    "speed_min_mps",
    "speed_max_mps",
    "thrust_max_n",
    "wing_span_m",
    "oswald_efficiency",
    "tau_thrust_s",
    "tau_bank_s",
    "tau_gamma_s",
    "gravity_mps2",
)


def _validate(a: Airframe) -> None:
    where = f"airframe {a.name!r}"
    for f in fields(a):
        if not f.init or f.name == "name":
            continue
        value = getattr(a, f.name)
        if value is None and f.name == "induced_drag_k_override":
            continue
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise InputError(where, f"{f.name} must be a finite number, got {value!r}")
    for name in _POSITIVE:
        if getattr(a, name) <= 0:
            raise InputError(where, f"{name} must be positive, got {getattr(a, name)!r}")
    if a.cd0 < 0:
        raise InputError(where, f"cd0 must not be negative, got {a.cd0!r}")
    if a.induced_drag_k_override is not None and a.induced_drag_k_override < 0:
        raise InputError(where, f"induced_drag_k must not be negative, got {a.induced_drag_k_override!r}")
    if a.thrust_min_n < 0 or a.thrust_min_n >= a.thrust_max_n:
        raise InputError(where, f"thrust_min_n must be in [0, thrust_max_n), got {a.thrust_min_n!r}")
    if a.speed_min_mps >= a.speed_max_mps:
        raise InputError(where, f"speed_min_mps must be below speed_max_mps, got {a.speed_min_mps!r}")
    half_pi = math.pi / 2
    if not -half_pi < a.gamma_min_rad < 0 < a.gamma_max_rad < half_pi:
        raise InputError(where, "gamma limits must satisfy -90 < gamma_min_deg < 0 < gamma_max_deg < 90")
    if not -half_pi < a.bank_min_rad < 0 < a.bank_max_rad < half_pi:
        raise InputError(where, "bank limits must satisfy -90 < bank_min_deg < 0 < bank_max_deg < 90")


def pitch_from_gamma(airframe: Airframe, gamma_rad: float) -> float:
    """The pitch attitude that flies flight-path angle ``gamma_rad``: gamma + the airframe's pitch offset.

    The one conversion between the point-mass model's flight-path angle and an autopilot's pitch,
    used by the bridge (SET_ATTITUDE_TARGET), replay and the plant (ATTITUDE, GUIDED pitch).
    """
    return gamma_rad + airframe.pitch_offset_rad


def gamma_from_pitch(airframe: Airframe, pitch_rad: float) -> float:
    """The flight-path angle a pitch attitude flies: the inverse of :func:`pitch_from_gamma`."""
    return pitch_rad - airframe.pitch_offset_rad
