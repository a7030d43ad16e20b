"""The plant's own autopilot: modes, GUIDED/OFFBOARD attitude handling, LOITER/RTL/AUTO (pure, no pymavlink).

Every call takes the simulated time ``t_s`` and the true :class:`PlantState`; nothing
here reads a clock or a socket, so the same calls give the same demands bit for bit.
The MAVLink edge (``vehicle.py``) turns messages into these calls and the queued
``events`` (STATUSTEXT lines) and ``reached`` (mission seq numbers) into messages.

What each mode flies (:meth:`Autopilot.update` returns a :class:`Demand`):

* MANUAL, STABILIZE, FBWA: sticks centred - wings level, flight-path angle 0, thrust
  holding the cruise speed.
* LOITER, CIRCLE: a circle of ``loiter_radius_m`` (clockwise seen from above) around the
  point where the mode was entered, at the altitude of entry; RTL: the same around home
  at ``rtl_alt_m``. TAKEOFF: climb out, then loiter where the climb ended.
* AUTO: fly to each mission waypoint in turn (NAV_WAYPOINT 16; NAV_LOITER_UNLIM 17
  circles; NAV_RETURN_TO_LAUNCH 20 switches to RTL; NAV_TAKEOFF 22 climbs; other items
  are skipped), a waypoint counts as reached within ``wp_radius_m`` horizontally; after
  the last item, loiter around it.
* GUIDED, ArduPlane flavour: SET_ATTITUDE_TARGET forces roll, pitch and thrust, each
  axis on its own for ``guided_timeout_s`` (3 s) after its last message; an axis that
  is not forced flies the loiter around the point where GUIDED was entered, as
  ArduPlane's ``ModeGuided::update`` does. Forced values are cleared on every mode
  change. Messages in any other mode are ignored.
* GUIDED, PX4 flavour (OFFBOARD): every valid setpoint in any mode refreshes the
  offboard proof of life (except one ignoring throttle); switching to OFFBOARD is
  refused unless setpoints have arrived at more than ``offboard_min_rate_hz`` for
  ``offboard_warmup_s``; a gap longer than ``offboard_loss_timeout_s`` (COM_OF_LOSS_T)
  in OFFBOARD is a failsafe to LOITER.

Commanded pitch is an attitude: ``gamma_cmd = gamma_from_pitch(airframe, pitch, v, n)`` (:mod:`apf_mav.core.airframe`:
the angle of attack at the speed and load factor flown, or the constant pitch offset);
thrust 0..1 is a fraction of ``airframe.thrust_max_n``.

On the ground (altitude 0, not yet flown) the aircraft sits still until it is armed
in a mode that flies (TAKEOFF, AUTO, GUIDED, LOITER, CIRCLE, RTL); then it takes off:
full thrust, wings level, rotate at ``airframe.speed_min_mps``, climb at half the
flight-path limit to ``takeoff_alt_m``, after which the mode's own behaviour starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from apf_mav.core.airframe import Airframe, gamma_from_pitch
from apf_mav.core.frames import quaternion_to_euler, wrap_pi

from .dynamics import Dynamics, PlantState, clamp
from .modes import FLAVOURS, Mode, mode_name

FLYING_MODES = frozenset({Mode.TAKEOFF, Mode.AUTO, Mode.GUIDED, Mode.LOITER, Mode.CIRCLE, Mode.RTL})
WINGS_LEVEL_MODES = frozenset({Mode.MANUAL, Mode.STABILIZE, Mode.FBWA})

# SET_ATTITUDE_TARGET type_mask bits (set = ignore)
MASK_ROLL_RATE = 1
MASK_PITCH_RATE = 2
MASK_YAW_RATE = 4
MASK_THROTTLE = 64
MASK_ATTITUDE = 128

NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_RETURN_TO_LAUNCH = 20
NAV_TAKEOFF = 22


@dataclass(frozen=True, slots=True)
class AutopilotConfig:
    """The built-in autopilot's settings (SI units; ArduPlane parameter names in comments)."""

    flavour: str = "ardupilot"
    cruise_speed_mps: float = 15.0  # AIRSPEED_CRUISE
    loiter_radius_m: float = 60.0  # WP_LOITER_RAD (positive: clockwise)
    rtl_alt_m: float = 100.0  # ALT_HOLD_RTL, above home
    takeoff_alt_m: float = 30.0  # TKOFF_ALT
    wp_radius_m: float = 20.0  # WP_RADIUS
    guided_timeout_s: float = 3.0  # ArduPlane's fixed per-axis GUIDED timeout
    offboard_loss_timeout_s: float = 1.0  # PX4 COM_OF_LOSS_T
    offboard_min_rate_hz: float = 2.0
    offboard_warmup_s: float = 0.5
    heading_gain_per_s: float = 0.6  # turn rate demanded per radian of course error
    loiter_lookahead: float = 0.5  # circle capture: course correction atan((d - R) / (lookahead R))
    altitude_gain_per_s: float = 0.4  # climb rate demanded per metre of altitude error
    max_climb_mps: float = 3.0
    speed_gain_per_s: float = 0.5  # acceleration demanded per m/s of speed error
    quaternion_tolerance: float = 1e-3  # | |q| - 1 | above this is refused

    def __post_init__(self) -> None:
        if self.flavour not in FLAVOURS:
            raise ValueError(f"flavour must be one of {FLAVOURS}, got {self.flavour!r}")
        for name in ("cruise_speed_mps", "loiter_radius_m", "takeoff_alt_m", "wp_radius_m", "guided_timeout_s",
                     "offboard_loss_timeout_s", "offboard_min_rate_hz"):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not math.isfinite(self.rtl_alt_m):
            raise ValueError(f"rtl_alt_m must be finite, got {self.rtl_alt_m!r}")


class Demand(NamedTuple):
    """What the autopilot applies over the next step, and the demands behind it."""

    thrust_n: float
    bank_rad: float
    gamma_rad: float
    heading_rad: float  # the course the lateral controller wants (or the current heading)
    speed_mps: float  # the airspeed the thrust controller holds
    load_factor: float  # cos(gamma) / cos(bank) of the applied commands


class NavTarget(NamedTuple):
    """One mission item in the local frame: altitude above home (up), metres."""

    seq: int
    command: int
    north_m: float
    east_m: float
    alt_m: float


class AttitudeResult(NamedTuple):
    status: str  # "applied", "ignored" (mode), "invalid" (NaN, non-unit quaternion)
    reason: str


def arduplane_axes(type_mask: int) -> tuple[bool, bool, bool, bool]:
    """(roll, pitch, yaw, throttle) that ArduPlane takes from a SET_ATTITUDE_TARGET with ``type_mask``.

    As ArduPlane's ``handle_set_attitude_target`` (ArduPlane/GCS_Mavlink.cpp) does it: the mask is
    inverted (1 = use); an axis is forced when the attitude is used (bit 128 clear) OR its own rate
    bit is clear. So with bit 128 clear (masks 0, 4, 7) all three angles are taken, yaw included
    (straight to the rudder); 132 (128 + yaw rate) takes roll and pitch only; 135 none.
    """
    inv = (type_mask ^ 0xFF) & 0xFF
    att = inv & 0b10000111
    return bool(att & 0b10000001), bool(att & 0b10000010), bool(att & 0b10000100), bool(inv & MASK_THROTTLE)


def ground_contact(s: PlantState) -> PlantState:
    """Keep the aircraft on or above the ground (down <= 0) with no descent while touching it."""
    if s.down_m > 0.0:
        return s._replace(down_m=0.0, gamma_rad=max(0.0, s.gamma_rad))
    return s


def ground_roll_step(airframe: Airframe, s: PlantState, thrust_cmd_n: float, dt_s: float) -> PlantState:
    """One step of the take-off run on wheels, below flying speed.

    The paper's model cannot start from rest: its induced drag assumes lift equal to
    weight, which at walking pace is many times the maximum thrust. On the ground the
    wheels carry the weight, so only the thrust lag (eq. 9) and parasitic drag act,
    along the heading (explicit Euler; the run lasts a few seconds).
    """
    a = airframe
    thrust = s.thrust_n + dt_s * (clamp(thrust_cmd_n, a.thrust_min_n, a.thrust_max_n) - s.thrust_n) / a.tau_thrust_s
    drag = 0.5 * a.air_density_kgpm3 * s.airspeed_mps**2 * a.wing_area_m2 * a.cd0
    v = max(0.0, s.airspeed_mps + dt_s * (thrust - drag) / a.mass_kg)
    step = 0.5 * (s.airspeed_mps + v) * dt_s
    north = s.north_m + step * math.cos(s.heading_rad)
    east = s.east_m + step * math.sin(s.heading_rad)
    return PlantState(north, east, 0.0, s.heading_rad, v, 0.0, 0.0, thrust)


class Autopilot:
    """Mode state machine and the controllers that fly when nothing commands the aircraft."""

    def __init__(self, airframe: Airframe, config: AutopilotConfig, state: PlantState, *, airborne: bool,
                 wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 origin_alt_m: float | None = None) -> None:  # fmt: skip
        """``origin_alt_m``: home's altitude AMSL for the ISA's density (None: the paper's constant density)."""
        self.airframe = airframe
        self.dynamics = Dynamics(airframe, wind_ned_mps, origin_alt_m)  # wind acts in flight, not on the take-off run
        self.config = config
        self.armed = airborne
        self.airborne = airborne
        self.mode = Mode.LOITER if airborne else Mode.MANUAL
        self.center = (state.north_m, state.east_m, max(state.alt_m, config.takeoff_alt_m))
        self.mission: list[NavTarget] = []
        self.current_seq = 0
        self.events: list[str] = []
        self.reached: list[int] = []
        self.mode_changes: list[Mode] = []  # failsafes and mission-driven switches, for the edge to report
        self._takeoff_started = False
        self._clear_forced()
        # PX4 offboard proof of life
        self._sp_last_t: float | None = None
        self._sp_stream_start_t = 0.0

    # ---- commands -------------------------------------------------------------------
    def arm(self) -> str | None:
        """Arm; returns None when done or the reason it is refused."""
        if not self.armed:
            self.armed = True
            self.events.append("Arming motors")
        return None

    def disarm(self, *, force: bool = False) -> str | None:
        """Disarm; refused in flight unless forced (MAV_CMD_COMPONENT_ARM_DISARM param2 = 21196)."""
        if self.airborne and not force:
            return "disarm refused: flying"
        if self.armed:
            self.armed = False
            self.events.append("Disarming motors")
        return None

    def set_mode(self, mode: Mode, state: PlantState, t_s: float) -> str | None:
        """Enter ``mode``; returns None when done or the reason it is refused."""
        cfg = self.config
        if mode == Mode.GUIDED and cfg.flavour == "px4" and self.mode != Mode.GUIDED and not self.offboard_ready(t_s):
            return "Switching to OFFBOARD rejected: no offboard setpoint stream"
        if mode == Mode.AUTO and not any(nav.seq > 0 for nav in self.mission):
            return "AUTO rejected: no mission"
        if mode != self.mode:
            self.mode = mode
            self._clear_forced()
        if mode in (Mode.LOITER, Mode.CIRCLE, Mode.GUIDED, Mode.TAKEOFF):
            self.center = (state.north_m, state.east_m, state.alt_m if self.airborne else cfg.takeoff_alt_m)
        elif mode == Mode.RTL:
            self.center = (0.0, 0.0, cfg.rtl_alt_m)
        if mode == Mode.AUTO and self.current_seq < 1:
            self.current_seq = 1
        return None

    def attitude_target(self, t_s: float, type_mask: int, q: tuple[float, float, float, float],
                        thrust: float) -> AttitudeResult:  # fmt: skip
        """A SET_ATTITUDE_TARGET: validate, refresh PX4 proof of life, force the axes in GUIDED."""
        if not (all(math.isfinite(c) for c in q) and math.isfinite(thrust)):
            return AttitudeResult("invalid", "SET_ATTITUDE_TARGET dropped: non-finite value")
        norm = math.sqrt(sum(c * c for c in q))
        uses_q = (type_mask & 0b10000111) != 0b10000111
        if uses_q and abs(norm - 1.0) > self.config.quaternion_tolerance:
            return AttitudeResult("invalid", f"SET_ATTITUDE_TARGET dropped: |q| = {norm:.4g}")
        roll, pitch, _ = quaternion_to_euler(q)
        thrust_n = clamp(thrust, 0.0, 1.0) * self.airframe.thrust_max_n
        if self.config.flavour == "px4":
            return self._offboard_setpoint(t_s, type_mask, roll, pitch, thrust_n)
        if self.mode != Mode.GUIDED:
            return AttitudeResult("ignored", "not in GUIDED")
        use_roll, use_pitch, _, use_thr = arduplane_axes(type_mask)
        if use_roll:
            self._roll = (roll, t_s)
        if use_pitch:
            self._pitch = (pitch, t_s)
        if use_thr:
            self._thrust = (thrust_n, t_s)
        self._forced_active = self._forced_active or use_roll or use_pitch or use_thr
        return AttitudeResult("applied", "")

    def _offboard_setpoint(self, t_s: float, type_mask: int, roll: float, pitch: float,
                           thrust_n: float) -> AttitudeResult:  # fmt: skip
        if not type_mask & MASK_THROTTLE:  # a setpoint without thrust is no proof of life
            gap = math.inf if self._sp_last_t is None else t_s - self._sp_last_t
            if gap > 1.0 / self.config.offboard_min_rate_hz:
                self._sp_stream_start_t = t_s
            self._sp_last_t = t_s
        if self.mode != Mode.GUIDED:
            return AttitudeResult("ignored", "not in OFFBOARD")
        if not type_mask & MASK_ATTITUDE:
            self._roll = (roll, t_s)
            self._pitch = (pitch, t_s)
        if not type_mask & MASK_THROTTLE:
            self._thrust = (thrust_n, t_s)
        return AttitudeResult("applied", "")

    def offboard_ready(self, t_s: float) -> bool:
        """PX4: setpoints have arrived faster than ``offboard_min_rate_hz`` for ``offboard_warmup_s``."""
        cfg = self.config
        if self._sp_last_t is None or t_s - self._sp_last_t > 1.0 / cfg.offboard_min_rate_hz:
            return False
        return t_s - self._sp_stream_start_t >= cfg.offboard_warmup_s

    def set_mission(self, targets: list[NavTarget]) -> None:
        """Replace the mission (seq 0 is home and never flown); AUTO restarts at item 1."""
        self.mission = sorted(targets, key=lambda nav: nav.seq)
        self.current_seq = 1 if len(self.mission) > 1 else 0

    def set_current(self, seq: int) -> bool:
        if 0 <= seq < len(self.mission):
            self.current_seq = max(seq, 1) if len(self.mission) > 1 else 0
            return True
        return False

    # ---- the controllers ---------------------------------------------------------------
    @property
    def idle_on_ground(self) -> bool:
        """True while the aircraft sits still on the ground (nothing to integrate)."""
        return not self.airborne and not (self.armed and self.mode in FLYING_MODES)

    def step_plant(self, s: PlantState, demand: Demand, dt_s: float) -> PlantState:
        """Advance the true state one step: still on the ground, the take-off run, or eqs. (1)-(11)."""
        if self.idle_on_ground:
            return s
        if not self.airborne and s.down_m >= 0.0 and s.airspeed_mps < self.airframe.speed_min_mps:
            return ground_roll_step(self.airframe, s, demand.thrust_n, dt_s)
        return ground_contact(self.dynamics.step(s, demand.thrust_n, demand.bank_rad, demand.gamma_rad, dt_s))

    def update(self, s: PlantState, t_s: float) -> Demand:
        """The commands to apply over the next step from state ``s`` at time ``t_s``."""
        cfg = self.config
        if not self.armed:
            return self._demand(0.0, 0.0, 0.0 if not self.airborne else -0.05, s.heading_rad, 0.0)
        if not self.airborne:
            if self.mode not in FLYING_MODES:
                return self._demand(0.0, 0.0, 0.0, s.heading_rad, 0.0)
            climb = self._takeoff(s)
            if climb is not None:
                return climb
        mode = self.mode
        if mode == Mode.GUIDED:
            return self._guided(s, t_s)
        if mode in WINGS_LEVEL_MODES:
            return self._level(s, s.heading_rad, s.alt_m if mode == Mode.FBWA else None)
        if mode == Mode.AUTO:
            return self._auto(s)
        cn, ce, alt = self.center
        return self._loiter(s, cn, ce, alt, cfg.cruise_speed_mps)

    def _demand(self, thrust_n: float, bank: float, gamma: float, heading: float, speed: float) -> Demand:
        thrust_n, bank, gamma = self.dynamics.saturate(thrust_n, bank, gamma)
        return Demand(thrust_n, bank, gamma, heading, speed, math.cos(gamma) / math.cos(bank))

    def _gamma_for(self, s: PlantState, alt_target_m: float | None) -> float:
        """Flight-path angle that closes the altitude error at a bounded climb rate (0 with no target)."""
        if alt_target_m is None:
            return 0.0
        cfg = self.config
        climb = clamp(cfg.altitude_gain_per_s * (alt_target_m - s.alt_m), -cfg.max_climb_mps, cfg.max_climb_mps)
        return math.asin(clamp(climb / max(s.airspeed_mps, 1.0), -0.99, 0.99))

    def _thrust_for(self, s: PlantState, speed_mps: float, gamma: float, bank: float) -> float:
        """Trim thrust at the target speed plus a proportional speed correction; the speed is equivalent airspeed,
        as an autopilot's airspeed target is (the ISA: the true one is faster by 1 / sqrt(sigma))."""
        dyn = self.dynamics
        trim = dyn.trim_thrust_n(dyn.true_airspeed_mps(speed_mps, s.down_m), gamma, bank, s.down_m)
        return trim + self.airframe.mass_kg * self.config.speed_gain_per_s * (speed_mps - dyn.eas_mps(s))

    def _bank_for_turn_rate(self, s: PlantState, rate_rps: float) -> float:
        """Coordinated-turn bank for a turn rate: tan(phi) = v omega / g."""
        return math.atan(max(s.airspeed_mps, 1.0) * rate_rps / self.airframe.gravity_mps2)

    def _level(self, s: PlantState, heading: float, alt: float | None) -> Demand:
        gamma = self._gamma_for(s, alt)
        v = self.config.cruise_speed_mps
        return self._demand(self._thrust_for(s, v, gamma, 0.0), 0.0, gamma, heading, v)

    def _loiter(self, s: PlantState, cn: float, ce: float, alt: float, speed: float) -> Demand:
        """Capture and hold a clockwise circle of ``loiter_radius_m`` around (cn, ce) at ``alt``."""
        cfg = self.config
        r = cfg.loiter_radius_m
        dn, de = s.north_m - cn, s.east_m - ce
        d = math.hypot(dn, de)
        theta = math.atan2(de, dn)
        course = wrap_pi(theta + math.pi / 2 + math.atan((d - r) / (cfg.loiter_lookahead * r)))
        error = wrap_pi(course - s.heading_rad)
        feedforward = max(s.airspeed_mps, 1.0) / r * clamp(1.0 - abs(d - r) / r, 0.0, 1.0)
        bank = self._bank_for_turn_rate(s, feedforward + cfg.heading_gain_per_s * error)
        bank = clamp(bank, self.airframe.bank_min_rad, self.airframe.bank_max_rad)
        gamma = self._gamma_for(s, alt)
        return self._demand(self._thrust_for(s, speed, gamma, bank), bank, gamma, course, speed)

    def _goto(self, s: PlantState, north: float, east: float, alt: float) -> Demand:
        cfg = self.config
        course = math.atan2(east - s.east_m, north - s.north_m)
        bank = self._bank_for_turn_rate(s, cfg.heading_gain_per_s * wrap_pi(course - s.heading_rad))
        bank = clamp(bank, self.airframe.bank_min_rad, self.airframe.bank_max_rad)
        gamma = self._gamma_for(s, alt)
        v = cfg.cruise_speed_mps
        return self._demand(self._thrust_for(s, v, gamma, bank), bank, gamma, course, v)

    def _takeoff(self, s: PlantState) -> Demand | None:
        """The take-off run and climb; None (and airborne) once at ``takeoff_alt_m``."""
        a, cfg = self.airframe, self.config
        if not self._takeoff_started:
            self._takeoff_started = True
            self.events.append("Takeoff started")
        if s.alt_m >= cfg.takeoff_alt_m:
            self.airborne = True
            self.events.append(f"Takeoff complete at {s.alt_m:.0f} m")
            if self.mode != Mode.RTL:
                self.center = (s.north_m, s.east_m, s.alt_m)
            return None
        if s.airspeed_mps < a.speed_min_mps and s.alt_m <= 0.0:  # the run: full thrust
            return self._demand(a.thrust_max_n, 0.0, 0.0, s.heading_rad, cfg.cruise_speed_mps)
        gamma = 0.5 * a.gamma_max_rad  # the climb, at cruise speed
        v = cfg.cruise_speed_mps
        return self._demand(self._thrust_for(s, v, gamma, 0.0), 0.0, gamma, s.heading_rad, v)

    def _guided(self, s: PlantState, t_s: float) -> Demand:
        cfg = self.config
        cn, ce, alt = self.center
        base = self._loiter(s, cn, ce, alt, cfg.cruise_speed_mps)
        if cfg.flavour == "px4":
            if self._sp_last_t is None or t_s - self._sp_last_t > cfg.offboard_loss_timeout_s:
                self.events.append("Failsafe: offboard lost, loitering")
                self.set_mode(Mode.LOITER, s, t_s)
                self.mode_changes.append(Mode.LOITER)
                return self.update(s, t_s)
            timeout = math.inf
        else:
            timeout = cfg.guided_timeout_s

        def fresh(axis: tuple[float, float] | None) -> float | None:
            return axis[0] if axis is not None and t_s - axis[1] < timeout else None

        roll, pitch, thrust = fresh(self._roll), fresh(self._pitch), fresh(self._thrust)
        if self._forced_active and roll is None and pitch is None and thrust is None:
            self._forced_active = False
            self.events.append(f"{mode_name(cfg.flavour, Mode.GUIDED)}: attitude timeout, loitering")
        bank = base.bank_rad if roll is None else roll
        gamma = base.gamma_rad if pitch is None else gamma_from_pitch(self.airframe, pitch, self.dynamics.eas_mps(s),
                                                                      s.load_factor())  # fmt: skip
        if thrust is None:
            thrust = (
                base.thrust_n if roll is None and pitch is None else self._thrust_for(s, base.speed_mps, gamma, bank)
            )
        return self._demand(thrust, bank, gamma, base.heading_rad, base.speed_mps)

    def _auto(self, s: PlantState) -> Demand:
        cfg = self.config
        if not self.mission:
            cn, ce, alt = self.center
            return self._loiter(s, cn, ce, alt, cfg.cruise_speed_mps)
        while True:
            nav = next((m for m in self.mission if m.seq == self.current_seq), None)
            if nav is None:  # past the end: circle the last item
                last = self.mission[-1]
                return self._loiter(s, last.north_m, last.east_m, last.alt_m, cfg.cruise_speed_mps)
            if nav.command == NAV_RETURN_TO_LAUNCH:
                self.reached.append(nav.seq)
                self.set_mode(Mode.RTL, s, 0.0)
                self.mode_changes.append(Mode.RTL)
                return self._loiter(s, 0.0, 0.0, cfg.rtl_alt_m, cfg.cruise_speed_mps)
            if nav.command == NAV_LOITER_UNLIM:
                return self._loiter(s, nav.north_m, nav.east_m, nav.alt_m, cfg.cruise_speed_mps)
            if nav.command == NAV_TAKEOFF:
                if s.alt_m < nav.alt_m - 1.0:
                    return self._level(s, s.heading_rad, nav.alt_m)
            elif nav.command == NAV_WAYPOINT:
                if math.hypot(nav.north_m - s.north_m, nav.east_m - s.east_m) > cfg.wp_radius_m:
                    return self._goto(s, nav.north_m, nav.east_m, nav.alt_m)
                self.events.append(f"Reached waypoint #{nav.seq}")
            self.reached.append(nav.seq)
            self.current_seq += 1  # past the last item: the mission is done (MISSION_CURRENT shows the last)

    def _clear_forced(self) -> None:
        self._roll: tuple[float, float] | None = None
        self._pitch: tuple[float, float] | None = None
        self._thrust: tuple[float, float] | None = None
        self._forced_active = False
