"""The International Standard Atmosphere (ISA, as the US 1976 standard below 20 km): density from altitude, and
the factor from equivalent to true airspeed.

Autopilots report equivalent (or calibrated) airspeed, the speed that at sea-level density gives the dynamic
pressure flown: ArduPlane's VFR_HUD.airspeed is ``AP_Airspeed::get_airspeed()`` (``GCS_MAVLINK_Plane::
vfr_hud_airspeed``), which its SITL makes ``|v_air| / eas2tas`` (``SIM_Aircraft.cpp``, ``update_eas_airspeed``), and
PX4's is airspeed_validated's ``calibrated_airspeed_m_s`` (``streams/VFR_HUD.hpp``), which SIH makes the true
airspeed times ``sqrt(rho / 1.225)`` (``sih.cpp``, ``send_airspeed``). Both simulators take the density from the ISA
at the altitude above mean sea level (``AP_Baro::get_air_density_for_alt_amsl``; SIH's ``aero.hpp``,
``update_aero``). The guidance uses the equivalent airspeed for what the dynamic pressure decides (stall, the speed
limits, drag and thrust) and the true airspeed for what the motion decides (turn radius and rate, distance flown).

Pure functions, no I/O: a layer of the core.
"""

from __future__ import annotations

import math

SEA_LEVEL_DENSITY_KGPM3 = 1.225
SEA_LEVEL_TEMPERATURE_K = 288.15
LAPSE_RATE_K_PER_M = 0.0065  # troposphere, to 11 km geopotential
TROPOPAUSE_M = 11000.0
TROPOPAUSE_TEMPERATURE_K = SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_PER_M * TROPOPAUSE_M  # 216.65 K, to 20 km
STANDARD_GRAVITY = 9.80665
GAS_CONSTANT_AIR = 287.05287  # J / (kg K), the 1976 standard's R* / M0
EARTH_RADIUS_M = 6356766.0  # the 1976 standard's radius for geopotential altitude
CEILING_M = 20000.0  # the model's top (the isothermal layer's); above it the density is held
FLOOR_M = -1000.0
_EXP_TROPO = STANDARD_GRAVITY / (GAS_CONSTANT_AIR * LAPSE_RATE_K_PER_M) - 1.0  # 4.2559


def geopotential_m(alt_m: float) -> float:
    """Geopotential altitude of a geometric altitude above mean sea level."""
    return EARTH_RADIUS_M * alt_m / (EARTH_RADIUS_M + alt_m)


def density_ratio(alt_amsl_m: float) -> float:
    """sigma = rho / rho_0 of the ISA at ``alt_amsl_m`` (geometric, above mean sea level), held outside
    -1 km..20 km; 1 for a non-finite altitude (nothing known: sea level)."""
    if not math.isfinite(alt_amsl_m):
        return 1.0
    h = geopotential_m(min(max(alt_amsl_m, FLOOR_M), CEILING_M))
    if h <= TROPOPAUSE_M:
        return (1.0 - LAPSE_RATE_K_PER_M * h / SEA_LEVEL_TEMPERATURE_K) ** _EXP_TROPO
    top = (TROPOPAUSE_TEMPERATURE_K / SEA_LEVEL_TEMPERATURE_K) ** _EXP_TROPO
    return top * math.exp(-STANDARD_GRAVITY * (h - TROPOPAUSE_M) / (GAS_CONSTANT_AIR * TROPOPAUSE_TEMPERATURE_K))


def density_kgpm3(alt_amsl_m: float) -> float:
    """The ISA density at ``alt_amsl_m``."""
    return SEA_LEVEL_DENSITY_KGPM3 * density_ratio(alt_amsl_m)


def eas_to_tas(alt_amsl_m: float) -> float:
    """True over equivalent airspeed at ``alt_amsl_m``: 1 / sqrt(sigma) (1.034 at 684 m, 1.10 at 2 km)."""
    return 1.0 / math.sqrt(density_ratio(alt_amsl_m))
