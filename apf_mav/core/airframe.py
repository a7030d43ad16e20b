"""The airframe model: the paper's Table 1 and the values it leaves out.

One :class:`Airframe` is shared by the plant (``sitl_plant.dynamics``) and the guidance
(``apf_mav.core.law``), so both sides of the loop always use the same numbers. Airframe files (the
built-ins in ``apf_mav/airframes/``, with the source of every value, and users' TOML files) are
read by :mod:`apf_mav.formats.airframes`.

Optional values, None when not given:

* ``speed_cruise_mps``: the aircraft's cruise airspeed. With it the guidance flies a mission as a
  real aircraft does (:mod:`apf_mav.core.law`): the cruise speed on the legs, slower only where a turn
  or an obstacle needs it, and fly-by turns (:mod:`apf_mav.core.guidance`). Without it (the paper's
  Aerosonde) the speed comes from the potential field, as in the paper.
* ``cl0``, ``cl_alpha_per_rad``: the lift curve. With both, the pitch an autopilot is given for a
  flight-path angle adds the angle of attack at the speed and load factor flown
  (:func:`pitch_from_gamma`); without them, the constant ``pitch_offset_rad``.
* ``pitch_min_rad``, ``pitch_max_rad``: the pitch attitude limits (ArduPlane's PTCH_LIM_MIN/MAX_DEG);
  by default the flight-path limits shifted by the pitch offset.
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
    speed_cruise_mps: float | None = None
    cl0: float | None = None
    cl_alpha_per_rad: float | None = None
    pitch_min_rad: float | None = None
    pitch_max_rad: float | None = None
    # derived, filled in by __post_init__
    induced_drag_k: float = field(init=False)
    stall_speed_mps: float = field(init=False)
    load_factor_max: float = field(init=False)
    weight_n: float = field(init=False)
    pitch_limits_rad: tuple[float, float] = field(init=False)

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
        lo = self.pitch_min_rad if self.pitch_min_rad is not None else self.gamma_min_rad + self.pitch_offset_rad
        hi = self.pitch_max_rad if self.pitch_max_rad is not None else self.gamma_max_rad + self.pitch_offset_rad
        set_(self, "pitch_limits_rad", (lo, hi))

    @property
    def lift_curve(self) -> bool:
        """True when the angle of attack is modelled (``cl0`` and ``cl_alpha_per_rad`` given)."""
        return self.cl_alpha_per_rad is not None and self.cl0 is not None

    def alpha_rad(self, speed_mps: float, load_factor: float = 1.0) -> float:
        """The angle of attack that lifts ``load_factor`` times the weight at ``speed_mps``:
        (n m g / (q S) - CL0) / CL_alpha, q = rho v^2 / 2 (the pitch offset without a lift curve)."""
        if self.cl_alpha_per_rad is None or self.cl0 is None:
            return self.pitch_offset_rad
        v = speed_mps if speed_mps > 1.0 else 1.0
        q_s = 0.5 * self.air_density_kgpm3 * v * v * self.wing_area_m2
        return (load_factor * self.weight_n / q_s - self.cl0) / self.cl_alpha_per_rad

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
        if value is None and f.default is None:  # an optional value not given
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
    v = a.speed_cruise_mps
    if v is not None and not a.speed_min_mps <= v <= a.speed_max_mps:
        raise InputError(where, f"speed_cruise_mps must be within speed_min_mps..speed_max_mps "
                         f"({a.speed_min_mps:g}..{a.speed_max_mps:g}), got {v!r}")  # fmt: skip
    if (a.cl0 is None) != (a.cl_alpha_per_rad is None):
        raise InputError(where, "give both cl0 and cl_alpha_per_rad (the lift curve), or neither")
    if a.cl_alpha_per_rad is not None and a.cl_alpha_per_rad <= 0:
        raise InputError(where, f"cl_alpha_per_rad must be positive, got {a.cl_alpha_per_rad!r}")
    lo = a.pitch_min_rad if a.pitch_min_rad is not None else -0.5
    hi = a.pitch_max_rad if a.pitch_max_rad is not None else 0.5
    if not -half_pi < lo < 0 < hi < half_pi:
        raise InputError(where, "pitch limits must satisfy -90 < pitch_min_deg < 0 < pitch_max_deg < 90")


def pitch_from_gamma(airframe: Airframe, gamma_rad: float, speed_mps: float | None = None,
                     load_factor: float = 1.0) -> float:  # fmt: skip
    """The pitch attitude that flies flight-path angle ``gamma_rad``: gamma + the angle of attack.

    With a lift curve and the airspeed, the angle of attack at that speed and load factor
    (:meth:`Airframe.alpha_rad`), clamped to the pitch limits; otherwise the constant pitch offset.
    The one conversion between the point-mass model's flight-path angle and an autopilot's pitch,
    used by the bridge (SET_ATTITUDE_TARGET), replay and the plant (ATTITUDE, GUIDED pitch).
    """
    if speed_mps is None or not airframe.lift_curve:
        return gamma_rad + airframe.pitch_offset_rad
    lo, hi = airframe.pitch_limits_rad
    pitch = gamma_rad + airframe.alpha_rad(speed_mps, load_factor)
    return lo if pitch < lo else hi if pitch > hi else pitch


def gamma_from_pitch(airframe: Airframe, pitch_rad: float, speed_mps: float | None = None,
                     load_factor: float = 1.0) -> float:  # fmt: skip
    """The flight-path angle a pitch attitude flies: the inverse of :func:`pitch_from_gamma` (before its clamp)."""
    if speed_mps is None or not airframe.lift_curve:
        return pitch_rad - airframe.pitch_offset_rad
    return pitch_rad - airframe.alpha_rad(speed_mps, load_factor)
