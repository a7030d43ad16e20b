"""The command law, eqs. (16)-(24): from the force field to thrust, bank and flight-path commands.

Given the desired velocity U (NED, from eq. 16) and the vehicle estimate:

* gamma_c = atan2(-U_down, |U_horizontal|)                       eq. (17), climb positive
* psi_c = atan2(U_east, U_north); the error psi_c - psi wrapped    eq. (18)
* v_c = U . x_b, x_b the body x axis of eq. (20)'s first row       eqs. (19)-(21)
* T_rc = D(v, n_c) + omega_v m (v_c - v) + m g sin(gamma)          eq. (22)
* a = omega_gamma v (gamma_c - gamma) / g + cos(gamma)
  b = omega_psi v (psi_c - psi) / g cos(gamma)
  n_c = sqrt(a^2 + b^2), phi_c = atan(b / a)                       eqs. (23)-(24)

Decisions: v_c is held within [V_min + margin, V_max]; n_c is bounded by the load factor
the bank limit allows (1 / cos(phi_max)) before it enters the drag feed-forward of eq. (22)
(unbounded, it asks for far too much thrust); a <= 0 (a push-over beyond -1 g) is taken
as a small positive number so phi_c stays the bank of an upright aircraft. Every command
is saturated to the airframe's limits. Speed protection (``Gains.speed_protect_mps``, issue 7):
below V_min + that band (under the speed floor V_min + margin) the climb command is capped
in proportion to the speed left above V_min (level at V_min) and the bank limit shrinks to
half at V_min, which cuts the induced drag of eq. (6): height and turn rate are traded for
airspeed before the stall margin is used up. A computation that is not finite for any reason
falls back to wings level, level flight and trim thrust: no non-finite command leaves here.
"""

from __future__ import annotations

import math

from .airframe import Airframe
from .frames import wrap_pi
from .gains import Gains
from .types import Command, VehicleEstimate

_MIN_LAW_SPEED_MPS = 1.0
_MAX_LAW_SPEED_MPS = 1000.0


def clamp(x: float, lo: float, hi: float) -> float:
    """``x`` within [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


def command_law(
    af: Airframe,
    g: Gains,
    est: VehicleEstimate,
    u_ned: tuple[float, float, float],
    goal_ned: tuple[float, float, float] | None = None,
    speed_cmd_mps: float | None = None,
    turn_rate_rps: float = 0.0,
    hold_margin_m: float = 0.0,
    thrust_bias_n: float = 0.0,
) -> Command:
    """Eqs. (17)-(24) for desired velocity ``u_ned``; always finite and within the airframe's limits.

    With ``goal_ned`` given, the heading is held while the goal lies inside the turn
    circle on the side the aircraft would turn to: a max-bank turn cannot reach such a
    goal, and pursuing it is the classic orbit around a waypoint. Flying on moves the
    circle past the goal, after which the pursuit turn reaches it.

    ``speed_cmd_mps`` (an airframe with a cruise speed): v_c itself, instead of eq. (21)'s projection of
    U on the body axis, which would slow the aircraft in every turn. ``turn_rate_rps``: a turn rate
    fed forward (a fly-by arc, :mod:`apf_mav.core.flyby`): its lateral acceleration v * rate joins b of
    eq. (23), so a tracked arc needs no heading error.
    """
    try:
        cmd = _law(af, g, est, u_ned, goal_ned, speed_cmd_mps, turn_rate_rps, hold_margin_m, thrust_bias_n)
    except (ArithmeticError, ValueError):
        cmd = None
    isfinite = math.isfinite
    if cmd is None or not (isfinite(cmd[0]) and isfinite(cmd[1]) and isfinite(cmd[2]) and isfinite(cmd[3])
                           and isfinite(cmd[4]) and isfinite(cmd[5])):  # fmt: skip
        return safe_command(af, g, est)
    return cmd


def tas_factor(est: VehicleEstimate) -> float:
    """The estimate's true-over-equivalent airspeed factor, 1 where it is not a finite number in 0.5..5."""
    r = est.eas2tas
    return r if 0.5 <= r <= 5.0 else 1.0  # also catches NaN


def _speed(af: Airframe, est: VehicleEstimate) -> float:
    v = est.airspeed_mps
    if not v > _MIN_LAW_SPEED_MPS:  # also catches NaN
        return _MIN_LAW_SPEED_MPS
    return v if v < _MAX_LAW_SPEED_MPS else _MAX_LAW_SPEED_MPS


def _law(
    af: Airframe,
    g: Gains,
    est: VehicleEstimate,
    u_ned: tuple[float, float, float],
    goal_ned: tuple[float, float, float] | None,
    speed_cmd_mps: float | None = None,
    turn_rate_rps: float = 0.0,
    hold_margin_m: float = 0.0,
    thrust_bias_n: float = 0.0,
) -> Command:
    un, ue, ud = u_ned
    grav = af.gravity_mps2
    v = _speed(af, est)  # equivalent: the speed limits and the thrust (dynamic pressure)
    vt = v * tas_factor(est)  # true: the rates of eq. (23) and the turn circle (the motion)
    gam = est.gamma_rad
    psi = est.heading_rad
    u_h = math.hypot(un, ue)
    gamma_c = clamp(math.atan2(-ud, u_h), af.gamma_min_rad, af.gamma_max_rad)  # eq. (17)
    psi_c = math.atan2(ue, un) if u_h > 0.0 else psi  # eq. (18)
    e_psi = wrap_pi(psi_c - psi)
    if goal_ned is not None and e_psi != 0.0 and goal_inside_turn_circle(af, est, vt, e_psi, goal_ned,
                                                                               hold_margin_m):
        e_psi = 0.0
        psi_c = psi
    # eqs. (19)-(21): x_b = (cos th cos psi, cos th sin psi, -sin th), th = gamma for the point mass
    cth = math.cos(gam)
    if speed_cmd_mps is None:
        v_c = un * cth * math.cos(psi) + ue * cth * math.sin(psi) - ud * math.sin(gam)
    else:
        v_c = speed_cmd_mps
    v_c = clamp(v_c, af.speed_min_mps + g.speed_margin_mps, af.speed_max_mps)
    cg = math.cos(gam)
    a = g.omega_gamma_per_s * vt * (gamma_c - gam) / grav + cg  # eq. (23)
    b = g.omega_psi_per_s * vt * e_psi / grav * cg
    if turn_rate_rps:
        b += vt * turn_rate_rps / grav * cg
    n_c = min(math.hypot(a, b), af.load_factor_max)
    phi_c = math.atan2(b, a if a > 1e-3 else 1e-3)  # eq. (24), upright
    phi_c = clamp(phi_c, af.bank_min_rad, af.bank_max_rad)
    w = speed_protection(af, g, v)
    if w < 1.0:  # speed protection: within speed_protect_mps above V_min, climb and bank give way to airspeed
        gamma_c = min(gamma_c, af.gamma_max_rad * w)  # no climb at V_min: trade height for speed
        phi_c = clamp(phi_c, af.bank_min_rad * (0.5 + 0.5 * w), af.bank_max_rad * (0.5 + 0.5 * w))
        n_c = min(n_c, 1.0 / math.cos(phi_c) if abs(phi_c) > 1e-9 else n_c)
    return Command(thrust_cmd_n(af, g, v, v_c, n_c, gam, thrust_bias_n), phi_c, gamma_c, wrap_pi(psi_c), v_c, n_c)


def speed_protection(af: Airframe, g: Gains, v: float) -> float:
    """The speed protection's weight at airspeed ``v``: 1 above V_min + ``speed_protect_mps``, falling to 0 at V_min.

    Below 1 the climb limit is ``gamma_max`` times it and the bank limits ``(0.5 + 0.5 w)`` times theirs.
    """
    if g.speed_protect_mps <= 0.0:
        return 1.0
    w = (v - af.speed_min_mps) / g.speed_protect_mps
    return 1.0 if w >= 1.0 else w if w > 0.0 else 0.0


def thrust_cmd_n(af: Airframe, g: Gains, v: float, v_c: float, n_c: float, gam: float, bias_n: float = 0.0) -> float:
    """Eq. (22), saturated: T_rc = D(v, n_c) + omega_v m (v_c - v) + m g sin(gamma), plus ``bias_n`` (the speed
    loop's integral action: what the drag model gets wrong); within the speed protection's band (airspeed under
    V_min + ``speed_protect_mps``) blended toward full thrust, all of it at V_min."""
    thrust = af.drag_n(v, n_c) + g.omega_v_per_s * af.mass_kg * (v_c - v) + af.weight_n * math.sin(gam) + bias_n
    w = speed_protection(af, g, v)
    if w < 1.0:
        thrust += (af.thrust_max_n - thrust) * (1.0 - w) if thrust < af.thrust_max_n else 0.0
    return clamp(thrust, af.thrust_min_n, af.thrust_max_n)


def turn_radius_m(af: Airframe, speed_mps: float) -> float:
    """Radius of a level coordinated turn at the bank limit: v^2 / (g tan(phi_max))."""
    return speed_mps * speed_mps / (af.gravity_mps2 * math.tan(min(abs(af.bank_min_rad), af.bank_max_rad)))


def goal_inside_turn_circle(
    af: Airframe, est: VehicleEstimate, v: float, e_psi: float, goal: tuple[float, float, float],
    margin_m: float = 0.0,
) -> bool:
    """Whether ``goal`` lies inside the bank-limited turn circle on the side ``e_psi`` turns to (right if > 0),
    by more than ``margin_m``.

    A goal inside by less than the margin (the waypoint's acceptance radius) is reached by turning: the max-bank
    circle passes within the margin of it. Without the margin a goal on the circle's edge toggled the hold on and
    off every second, and the average of full bank and wings level orbited the waypoint at two turn radii for
    good (issue 14's encounter benchmark)."""
    r = turn_radius_m(af, v * math.cos(est.gamma_rad))
    dn = goal[0] - est.north_m
    de = goal[1] - est.east_m
    if dn * dn + de * de > 4.0 * r * r:
        return False
    side = 1.0 if e_psi > 0.0 else -1.0  # positive e_psi: turn right (clockwise seen from above)
    psi = est.heading_rad
    # centre of the turn circle: r to the right (or left) of the velocity
    cn = -side * r * math.sin(psi)
    ce = side * r * math.cos(psi)
    inner = r - margin_m
    return inner > 0.0 and (dn - cn) ** 2 + (de - ce) ** 2 < inner * inner


def safe_command(af: Airframe, g: Gains, est: VehicleEstimate) -> Command:
    """Wings level, level flight, thrust for level flight at the floor speed: the fallback command."""
    v = af.speed_min_mps + g.speed_margin_mps
    psi = est.heading_rad
    heading = wrap_pi(psi) if math.isfinite(psi) else 0.0
    thrust = clamp(af.drag_n(v, 1.0), af.thrust_min_n, af.thrust_max_n)
    return Command(thrust, 0.0, 0.0, heading, v, 1.0)
