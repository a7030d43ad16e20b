"""Airframe files: TOML in, :class:`~apf_mav.core.airframe.Airframe` out (and back, for the plant).

Angles are in degrees in files (keys ending ``_deg``), radians inside. A file may name
``base = "aerosonde"`` and override only what differs; without ``base`` it must give every
field. ``stall_speed_mps`` may replace ``cl_max`` (eq. (8) inverted). The built-in airframes
live in ``apf_mav/airframes/`` with a comment on the source of every value.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from ..core.airframe import Airframe
from ..errors import InputError
from .files import load_toml

# angles, typed in degrees (key_deg) in files
_ANGLE_FIELDS = ("gamma_min", "gamma_max", "bank_min", "bank_max", "pitch_offset", "pitch_min", "pitch_max")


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
        elif key in known and not (key.endswith("_rad") and key[:-4] in _ANGLE_FIELDS):
            values[key] = value
        else:
            raise InputError(where, f"unknown airframe field {key!r}")
    if base is not None:
        return replace(base, **values)
    optional = {f.name for f in fields(Airframe) if f.init and f.default is not MISSING}
    missing = sorted(known - set(values) - optional)
    if missing:
        raise InputError(where, f"missing airframe field {missing[0]!r}")
    return Airframe(**values)


BUILTIN_AIRFRAMES = ("aerosonde", "arduplane-sitl-plane", "px4-sih-airplane")


def builtin_airframe(name: str = "aerosonde") -> Airframe:
    """A built-in airframe by name (:data:`BUILTIN_AIRFRAMES`)."""
    if name not in BUILTIN_AIRFRAMES:
        raise InputError("airframe", f"unknown built-in airframe {name!r} (known: {', '.join(BUILTIN_AIRFRAMES)})")
    text = resources.files("apf_mav").joinpath(f"airframes/{name}.toml").read_text(encoding="utf-8")
    return airframe_from_mapping(tomllib.loads(text), f"built-in airframe {name!r}")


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


def airframe_to_toml(airframe: Airframe) -> str:
    """``airframe`` as an airframe TOML file (angles in degrees), which :func:`load_airframe` reads back."""
    lines = [f"name = {airframe.name!r}".replace("'", '"')]
    for f in fields(airframe):
        if not f.init or f.name == "name":
            continue
        value = getattr(airframe, f.name)
        if value is None:  # an optional value not given
            continue
        if f.name == "induced_drag_k_override":
            lines.append(f"induced_drag_k = {value!r}")
        elif f.name.endswith("_rad") and f.name[:-4] in _ANGLE_FIELDS:
            lines.append(f"{f.name[:-4]}_deg = {math.degrees(value)!r}")
        else:
            lines.append(f"{f.name} = {float(value)!r}")
    return "\n".join(lines) + "\n"

