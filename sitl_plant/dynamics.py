"""The paper's point-mass model, eqs. (1)-(11), integrated with fixed-step RK4.

State (all SI, NED): ``north_m, east_m, down_m`` position about the local origin,
``heading_rad`` (psi, the direction of the air-relative velocity, from north toward
east), ``airspeed_mps`` (v), ``gamma_rad`` (flight-path angle relative to the air
mass, climb positive), ``bank_rad`` (phi) and ``thrust_n`` (T_r).

Modelling decisions (the paper leaves these open; the README's "Decisions where the paper is silent" lists them all):

* **Load factor.** Coordinated flight: ``n = cos(gamma) / cos(phi)``, the lift that
  holds a banked turn at flight-path angle gamma without sideslip. With it eq. (2)
  becomes ``dpsi/dt = g tan(phi) / v`` and a level turn has the textbook radius
  ``v^2 / (g tan phi)``. The same n enters the induced drag of eq. (6).
* **Command lags.** Eqs. (9)-(11) are three first-order lags toward the commanded
  thrust, bank and flight-path angle. Commands are saturated to the airframe's
  limits before they enter, so the lagged states stay within Table 1's limits.
* **Atmosphere.** The paper's constant density (Table 1's), or with an origin altitude (``origin_alt_m``, AMSL)
  the ISA's at the aircraft's altitude (:mod:`apf_mav.core.atmosphere`), the airframe's density taken as the
  sea-level one. ``airspeed_mps`` is then the true airspeed, and the airspeed an autopilot would report is
  :meth:`Dynamics.eas_mps` (equivalent: ``v sqrt(rho / rho_0)``), as ArduPilot SITL and PX4 SIH do.
* **Wind.** A constant NED wind vector adds to the air-relative velocity of eqs.
  (3)-(5); v is airspeed, the ground velocity differs from it by the wind.
* **Low speed.** Eq. (2) and the induced drag divide by v. Below ``MIN_MODEL_SPEED_MPS``
  the division uses that floor and the airspeed is never integrated below zero: the
  model means nothing there, but it stays finite.
* **Determinism.** Pure functions of (state, command, dt); no randomness, no clock.
  The same initial state and command series give the same trajectory bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from apf_mav.core.airframe import Airframe
from apf_mav.core.atmosphere import density_ratio

MIN_MODEL_SPEED_MPS = 1.0
_TWO_PI = 2.0 * math.pi


class PlantState(NamedTuple):
    """The true state of the point-mass aircraft (SI units, NED, radians)."""

    north_m: float
    east_m: float
    down_m: float
    heading_rad: float
    airspeed_mps: float
    gamma_rad: float
    bank_rad: float
    thrust_n: float

    @property
    def alt_m(self) -> float:
        return -self.down_m

    def load_factor(self) -> float:
        """Coordinated-flight load factor n = cos(gamma) / cos(phi)."""
        return math.cos(self.gamma_rad) / math.cos(self.bank_rad)


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class Dynamics:
    """Eqs. (1)-(11) for one airframe and one constant wind.

    ``step(state, thrust_cmd_n, bank_cmd_rad, gamma_cmd_rad, dt_s)`` advances one
    RK4 step with the commands held constant over it (zero-order hold).
    """

    def __init__(self, airframe: Airframe, wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 origin_alt_m: float | None = None) -> None:  # fmt: skip
        """``origin_alt_m``: the local origin's altitude AMSL for the ISA's density (None: constant density)."""
        self.airframe = airframe
        if origin_alt_m is not None and not math.isfinite(origin_alt_m):
            raise ValueError(f"origin altitude must be finite, got {origin_alt_m!r}")
        self.origin_alt_m = origin_alt_m
        self.wind_ned_mps = tuple(float(w) for w in wind_ned_mps)
        if len(self.wind_ned_mps) != 3 or not all(math.isfinite(w) for w in self.wind_ned_mps):
            raise ValueError(f"wind must be three finite numbers, got {wind_ned_mps!r}")

    def saturate(self, thrust_n: float, bank_rad: float, gamma_rad: float) -> tuple[float, float, float]:
        """Table 1 saturations applied to a command (non-finite values are refused)."""
        if not (math.isfinite(thrust_n) and math.isfinite(bank_rad) and math.isfinite(gamma_rad)):
            raise ValueError(f"non-finite command thrust={thrust_n!r} bank={bank_rad!r} gamma={gamma_rad!r}")
        a = self.airframe
        return (
            clamp(thrust_n, a.thrust_min_n, a.thrust_max_n),
            clamp(bank_rad, a.bank_min_rad, a.bank_max_rad),
            clamp(gamma_rad, a.gamma_min_rad, a.gamma_max_rad),
        )

    def derivatives(
        self, s: PlantState | tuple[float, ...], thrust_c: float, bank_c: float, gamma_c: float
    ) -> tuple[float, ...]:
        """Time derivative of the state for saturated commands, eqs. (1)-(5) and (9)-(11)."""
        a = self.airframe
        _, _, _, psi, v, gam, phi, thr = s
        g = a.gravity_mps2
        v_div = v if v > MIN_MODEL_SPEED_MPS else MIN_MODEL_SPEED_MPS
        cg = math.cos(gam)
        sg = math.sin(gam)
        cphi = math.cos(phi)
        n = cg / cphi  # coordinated-flight load factor
        rho = a.air_density_kgpm3 if self.origin_alt_m is None else a.air_density_kgpm3 * self.sigma(s[2])
        q_s = 0.5 * rho * v_div * v_div * a.wing_area_m2
        drag = q_s * a.cd0 + a.induced_drag_k * (n * a.weight_n) ** 2 / q_s  # eq. (6)
        wn, we, wd = self.wind_ned_mps
        vh = v * cg
        return (
            vh * math.cos(psi) + wn,  # eq. (3)
            vh * math.sin(psi) + we,  # eq. (4)
            -v * sg + wd,  # eq. (5), z up in the paper, down here
            g * n * math.sin(phi) / (v_div * cg),  # eq. (2)
            (thr - drag) / a.mass_kg - g * sg,  # eq. (1)
            (gamma_c - gam) / a.tau_gamma_s,  # eq. (11)
            (bank_c - phi) / a.tau_bank_s,  # eq. (10)
            (thrust_c - thr) / a.tau_thrust_s,  # eq. (9)
        )

    def step(
        self, s: PlantState, thrust_cmd_n: float, bank_cmd_rad: float, gamma_cmd_rad: float, dt_s: float
    ) -> PlantState:
        """One fixed RK4 step of length ``dt_s`` with the (saturated) commands held."""
        tc, bc, gc = self.saturate(thrust_cmd_n, bank_cmd_rad, gamma_cmd_rad)
        f = self.derivatives
        k1 = f(s, tc, bc, gc)
        h2 = 0.5 * dt_s
        k2 = f(tuple(x + h2 * d for x, d in zip(s, k1)), tc, bc, gc)
        k3 = f(tuple(x + h2 * d for x, d in zip(s, k2)), tc, bc, gc)
        k4 = f(tuple(x + dt_s * d for x, d in zip(s, k3)), tc, bc, gc)
        h6 = dt_s / 6.0
        new = [x + h6 * (d1 + 2.0 * d2 + 2.0 * d3 + d4) for x, d1, d2, d3, d4 in zip(s, k1, k2, k3, k4)]
        if new[4] < 0.0:
            new[4] = 0.0
        new[3] = (new[3] + math.pi) % _TWO_PI - math.pi  # heading kept in [-pi, pi), as MAVLink's yaw
        return PlantState(*new)

    def sigma(self, down_m: float) -> float:
        """The density over the airframe's at ``down_m`` (1: constant density)."""
        return 1.0 if self.origin_alt_m is None else density_ratio(self.origin_alt_m - down_m)

    def eas_mps(self, s: PlantState) -> float:
        """The equivalent airspeed of ``s``: what ArduPilot and PX4 report in VFR_HUD (the true one at constant
        density)."""
        return s.airspeed_mps if self.origin_alt_m is None else s.airspeed_mps * math.sqrt(self.sigma(s.down_m))

    def true_airspeed_mps(self, eas_mps: float, down_m: float) -> float:
        """The true airspeed of equivalent airspeed ``eas_mps`` at ``down_m`` (the inverse of :meth:`eas_mps`)."""
        return eas_mps if self.origin_alt_m is None else eas_mps / math.sqrt(self.sigma(down_m))

    def trim_thrust_n(self, airspeed_mps: float, gamma_rad: float = 0.0, bank_rad: float = 0.0,
                      down_m: float = 0.0) -> float:  # fmt: skip
        """Thrust for steady flight at true airspeed ``airspeed_mps`` and ``down_m``: drag (eq. 6) plus the weight
        component along the path (eq. 1 = 0)."""
        a = self.airframe
        n = math.cos(gamma_rad) / math.cos(bank_rad)
        eas = airspeed_mps * math.sqrt(self.sigma(down_m))
        return a.drag_n(eas, n) + a.weight_n * math.sin(gamma_rad)
