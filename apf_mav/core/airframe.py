"""The airframe: the paper's Table 1 and the values it leaves out.

One :class:`Airframe` is shared by the plant (``sitl_plant.dynamics``) and the
guidance (``apf_mav.core.law``), so both sides of the loop always use the same numbers.
The built-in ``aerosonde`` lives in ``apf_mav/airframes/aerosonde.toml`` with a
comment on the source of every value; a user's TOML file overrides any of them.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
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

    def to_toml(self) -> str:
        """This airframe as an airframe TOML file (angles in degrees), which :func:`load_airframe` reads back."""
        lines = [f"name = {self.name!r}".replace("'", '"')]
        for f in fields(self):
            if not f.init or f.name == "name":
                continue
            value = getattr(self, f.name)
            if f.name == "induced_drag_k_override":
                if value is not None:
                    lines.append(f"induced_drag_k = {value!r}")
            elif f.name.endswith("_rad"):
                lines.append(f"{f.name[:-4]}_deg = {math.degrees(value)!r}")
            else:
                lines.append(f"{f.name} = {float(value)!r}")
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, Any]:
        """All values, derived ones included, for summaries (radians, SI)."""
        d = asdict(self)
        d.pop("induced_drag_k_override")
        return d


_ANGLE_FIELDS = ("gamma_min", "gamma_max", "bank_min", "bank_max", "pitch_offset")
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


def airframe_from_mapping(data: dict[str, Any], where: str, base: Airframe | None = None) -> Airframe:
    """Build an airframe from TOML-style keys (angles in ``*_deg``), over ``base`` if given."""
    known = {f.name for f in fields(Airframe) if f.init}
    values: dict[str, Any] = {}
    data = dict(data)
    if "stall_speed_mps" in data:  # people know their stall speed better than their C_L max: invert eq. (8)
        if "cl_max" in data:
            raise InputError(where, "give cl_max or stall_speed_mps, not both")
        vs = data.pop("stall_speed_mps")
        if not isinstance(vs, (int, float)) or isinstance(vs, bool) or not math.isfinite(vs) or vs <= 0:
            raise InputError(where, f"stall_speed_mps must be a positive number, got {vs!r}")
        ref = base or builtin_airframe()
        mass = data.get("mass_kg", ref.mass_kg)
        area = data.get("wing_area_m2", ref.wing_area_m2)
        rho = data.get("air_density_kgpm3", ref.air_density_kgpm3)
        g = data.get("gravity_mps2", ref.gravity_mps2)
        try:
            data["cl_max"] = 2.0 * mass * g / (rho * area * vs * vs)
        except TypeError:
            raise InputError(where, "mass_kg, wing_area_m2 and air_density_kgpm3 must be numbers") from None
    for key, value in data.items():
        if key == "base":
            continue
        if key.endswith("_deg") and key[:-4] in _ANGLE_FIELDS:
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise InputError(where, f"{key} must be a number, got {value!r}")
            values[key[:-4] + "_rad"] = math.radians(value)
        elif key == "induced_drag_k":
            values["induced_drag_k_override"] = value
        elif key in known and not key.endswith("_rad"):
            values[key] = value
        else:
            raise InputError(where, f"unknown airframe field {key!r}")
    if base is not None:
        return replace(base, **values)
    missing = sorted(known - set(values) - {"pitch_offset_rad", "gravity_mps2", "induced_drag_k_override"})
    if missing:
        raise InputError(where, f"missing airframe field {missing[0]!r}")
    return Airframe(**values)


BUILTIN_AIRFRAMES = ("aerosonde",)


def builtin_airframe(name: str = "aerosonde") -> Airframe:
    """A built-in airframe by name (``aerosonde``)."""
    if name not in BUILTIN_AIRFRAMES:
        raise InputError("airframe", f"unknown built-in airframe {name!r} (known: {', '.join(BUILTIN_AIRFRAMES)})")
    text = resources.files("apf_mav").joinpath(f"airframes/{name}.toml").read_text(encoding="utf-8")
    return airframe_from_mapping(tomllib.loads(text), f"built-in airframe {name!r}")


def load_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file, turning every failure into one :class:`InputError` line."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(str(path), "no such file") from None
    except IsADirectoryError:
        raise InputError(str(path), "is a directory, not a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(path), f"malformed TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(str(path), f"cannot read: {exc}") from None


def load_airframe(spec: str | Path) -> Airframe:
    """An airframe from a built-in name or a TOML file.

    A file may name ``base = "aerosonde"`` and override only what differs; without
    ``base`` it must give every field.
    """
    text = str(spec)
    if text in BUILTIN_AIRFRAMES:
        return builtin_airframe(text)
    path = Path(text)
    data = load_toml(path)
    base_name = data.get("base")
    base = builtin_airframe(base_name) if isinstance(base_name, str) else None
    if base_name is not None and base is None:
        raise InputError(str(path), f"base must be a built-in airframe name, got {base_name!r}")
    data.setdefault("name", path.stem)
    return airframe_from_mapping(data, str(path), base)
