"""The records the guidance core passes around: what it knows, what it commands, what it remembers.

All NED metres, radians, SI units (see :mod:`apf_mav`). Every driver speaks these: the
offline simulator, the live flight session, log replay and the plant's truth file.

* :class:`VehicleEstimate` -> :meth:`apf_mav.core.guidance.Guidance.step` -> :class:`Command`,
  with :class:`GuidanceState` carried from one step to the next;
* :class:`TrajectoryRow`: one control step of a flight (true state and the command), the row of
  ``trajectory.csv`` and of the plant's ``--truth`` file.
"""

from __future__ import annotations

import math
from typing import NamedTuple

Vector = tuple[float, float, float]


class VehicleEstimate(NamedTuple):
    """What the guidance knows of the aircraft at vehicle time ``t_s`` (NED metres, radians, m/s)."""

    t_s: float
    north_m: float
    east_m: float
    down_m: float
    heading_rad: float  # psi: MAVLink's yaw, from north toward east
    airspeed_mps: float  # equivalent airspeed, as autopilots report it (VFR_HUD): stall, limits, drag, thrust
    gamma_rad: float  # flight-path angle, climb positive
    bank_rad: float
    eas2tas: float = 1.0  # true over equivalent airspeed (apf_mav.core.atmosphere; law.tas_factor reads it)


class Command(NamedTuple):
    """A saturated guidance command and the intermediate values that produced it."""

    thrust_n: float  # T_rc
    bank_rad: float  # phi_c
    gamma_rad: float  # gamma_c (flight-path angle; the attitude sent is apf_mav.core.airframe.pitch_from_gamma)
    heading_rad: float  # psi_c
    speed_mps: float  # v_c
    load_factor: float  # n_c, bounded


class GuidanceState(NamedTuple):
    """What the guidance core remembers between steps (see :mod:`apf_mav.core.guidance`)."""

    wp_index: int  # the waypoint being flown to; == len(mission) once all are reached
    best_dist_m: float  # closest approach to the active waypoint so far
    desired_velocity_ned: Vector | None  # U of eq. (16), None before the first step
    t_last_s: float | None  # time of the previous step
    senses: tuple[int, ...] = ()  # swirl rotation sense latched per obstacle for this waypoint (0: none yet)
    progress: LegProgress | None = None  # orbit / local-minimum detection on this leg (Gains.escape_after_s)
    start_ned: Vector | None = None  # where the flight began: the first leg's start, for its fly-by turn
    guard: GuardState | None = None  # the safety layer's running escape (apf_mav.core.guard); None: the APF flies
    approach: Approach | None = None  # a final approach after a missed pass (apf_mav.core.capture); None: none
    speed_i_n: float = 0.0  # the speed loop's integral action, N (Gains.speed_integral_per_s2)


class Approach(NamedTuple):
    """A final approach to the active waypoint set up after a pass that did not capture it."""

    run_up_ned: Vector  # F: where the straight final starts
    stage: int  # 1: flying to F; 2: flying the final F -> waypoint
    passes: int  # passes that did not capture, this waypoint
    best_m: float  # closest approach to the waypoint in stage 2


class GuardState(NamedTuple):
    """The escape the safety layer is flying (:data:`apf_mav.core.guard.ESCAPES`)."""

    escape: int
    gamma_rad: float = 0.0  # the flight-path angle a bank escape holds: the APF's when it engaged
    bank_rad: float = 0.0  # the bank the level escape holds: the APF's when it engaged


class LegProgress(NamedTuple):
    """Progress toward the active waypoint, for the orbit escape (``Gains.escape_after_s > 0``)."""

    best_m: float = math.inf  # distance to the goal at the last progress mark
    t_s: float | None = None  # time of the last progress mark (None: not started)
    escape_wp_ned: Vector | None = None  # temporary virtual waypoint of an escape
    escape_t_s: float | None = None  # when the current escape started
    escapes: int = 0  # escapes so far for the active waypoint


class TrajectoryRow(NamedTuple):
    """One control step: the true state at ``t_s`` and the command computed from it (altitude up)."""

    t_s: float
    north_m: float
    east_m: float
    alt_m: float
    heading_rad: float
    speed_mps: float
    gamma_rad: float
    bank_rad: float
    thrust_n: float
    load_factor: float
    gamma_cmd_rad: float
    bank_cmd_rad: float
    thrust_cmd_n: float
    wp_index: int  # the waypoint being flown to (-1: no mission)
    heading_cmd_rad: float
    speed_cmd_mps: float
    load_factor_cmd: float


TRAJECTORY_COLUMNS: tuple[str, ...] = TrajectoryRow._fields
