"""``apf-mav identify LOG --out airframe.toml``: an airframe profile fitted to a flight (issue 16, first part).

From apf-mav's own tlog (``fly``, ``sitl``: the vehicle's telemetry and the SET_ATTITUDE_TARGETs we sent), an
ArduPilot DataFlash log (its GUIDED flight: XKF1, ATT, CTUN's airspeed, demanded attitude and throttle), or a
PX4 ULog (pyulog; its OFFBOARD flight: vehicle_local_position, vehicle_attitude, airspeed_validated's calibrated
airspeed, actuator_motors, vehicle_attitude_setpoint) it builds a time series of the guided flight and fits, by
linear least squares (numpy), what the point-mass model (eqs. 1-11) says about it:

* **drag polar and full thrust**: along the path m dv/dt = T - D - m g sin(gamma) (eq. 1), with T = T_max u (u:
  the throttle fraction commanded, passed through the profile's thrust lag, eq. 9) and D = q S (CD0 + k CL^2),
  CL = n W / (q S) (eq. 6). With m dv/dt + m g sin(gamma) = T_max u - CD0 q S - k (n W)^2 / (q S) the unknowns
  T_max, CD0 and k are linear. Mass and wing area are the base profile's (the kinematics cannot tell mass).
  Where the joint fit is not physical or less sure than 25 % (too little throttle spread: a flight near one
  speed), full thrust is the base's and the polar is fitted under it, and the report says so.
* **roll time constant** (eq. 10): dphi/dt = (phi_c - phi) / tau_bank;
* **flight-path time constant** (eq. 11): dgamma/dt = (gamma_c - gamma) / tau_gamma, gamma_c the commanded pitch
  less the base profile's angle of attack;
* **the lift line** CL = CL0 + CL_alpha alpha, alpha = (pitch - gamma) / cos(bank) (in a banked turn the angle
  of attack shows in pitch as alpha cos(bank)), where the log's pitch is not the flight path plus a constant (a
  point-mass plant's pitch is: then it is refused). It is reported, not put in the profile: the load factor from
  the bank alone misses pull-ups (the telemetry has no normal acceleration), and on ArduPlane SITL the line came
  out at CL0 0.27, CL_alpha 1.9 /rad against SIM_Plane's 0.56 and 6.9.

Each value comes with its standard error (from the residuals and (X^T X)^-1) and the fit's residual rms. What
the log cannot tell is refused with the reason: too short, no throttle variation, too narrow a speed range, no
roll commands. Airspeed is the log's VFR_HUD (equivalent airspeed on ArduPilot and PX4), positions and velocities
LOCAL_POSITION_NED; derivatives are central differences of the telemetry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .core.airframe import Airframe, gamma_from_pitch
from .core.frames import flight_path_angle, quaternion_to_euler
from .errors import InputError
from .formats.tlog import index_tlog, iter_index, log_format
from .mavlink.messages import MAV_COMP_ID_ONBOARD_COMPUTER, Attitude, LocalPositionNed, SetAttitudeTarget, VfrHud
from .mavlink.modes import mode_name

MIN_DURATION_S = 20.0
MIN_THROTTLE_STD = 0.02  # of the fraction: below it full thrust and drag cannot be told apart
MIN_SPEED_RANGE_MPS = 1.0  # CD0 and k need some spread of q (speed) or CL (load factor)
MIN_ROLL_STD_RAD = math.radians(3.0)
MAX_RELATIVE_ERROR = 0.25  # a joint fit of full thrust and drag less sure than this is not taken


@dataclass
class Sample:
    t: float
    v: float  # airspeed
    gamma: float
    phi: float
    theta: float
    u: float  # the thrust fraction commanded, lagged
    phi_c: float
    pitch_c: float


@dataclass
class Fit:
    name: str
    value: float
    std_error: float
    unit: str

    @property
    def relative_error(self) -> float:
        return abs(self.std_error / self.value) if self.value else math.inf


@dataclass
class Identified:
    airframe: Airframe
    fits: dict[str, Fit] = field(default_factory=dict)
    unapplied: dict[str, Fit] = field(default_factory=dict)  # fitted, but not trusted enough to go in the profile
    refused: dict[str, str] = field(default_factory=dict)
    residual_rms: dict[str, float] = field(default_factory=dict)
    samples: int = 0
    duration_s: float = 0.0

    def report(self) -> dict[str, Any]:
        def values(fits: dict[str, Fit]) -> dict[str, dict[str, Any]]:
            return {k: {"value": f.value, "std_error": f.std_error, "unit": f.unit} for k, f in fits.items()}

        return {"airframe": self.airframe.to_dict(), "samples": self.samples, "duration_s": self.duration_s,
                "fits": values(self.fits), "not_applied": values(self.unapplied), "residual_rms": self.residual_rms,
                "refused": self.refused}  # fmt: skip


def _lagged(u: float | None, target: float, dt: float, tau: float) -> float:
    """Eq. (9) over ``dt`` with the profile's thrust lag ``tau``: the thrust fraction after a step toward ``target``
    (``u`` None: the first sample, taken as settled)."""
    if u is None:
        return target
    return u + (target - u) * (1.0 - math.exp(-dt / tau)) if dt > 0 else u


def series(log: Path, base: Airframe, compid: int = MAV_COMP_ID_ONBOARD_COMPUTER) -> list[Sample]:
    """The guided flight of an own tlog: one sample per LOCAL_POSITION_NED from the first command to the last,
    with the newest ATTITUDE, VFR_HUD and command at it."""
    ids = (LocalPositionNed.MSG_ID, Attitude.MSG_ID, VfrHud.MSG_ID, SetAttitudeTarget.MSG_ID)
    att = hud = None
    cmd: tuple[float, float, float, float] | None = None  # time, roll, pitch, thrust
    u = 0.0
    out: list[Sample] = []
    sysid = None
    tau = base.tau_thrust_s
    for _, rec in iter_index(index_tlog(log, ids), ids):
        kind = type(rec)
        if kind is SetAttitudeTarget:
            if rec.compid == compid:
                roll, pitch, _ = quaternion_to_euler(rec.q)
                cmd = (rec.time_boot_ms / 1000.0, roll, pitch, rec.thrust)
                sysid = rec.target_system
            continue
        if rec.compid != 1 or (sysid is not None and rec.sysid != sysid):
            continue
        if kind is Attitude:
            att = rec
        elif kind is VfrHud:
            hud = rec
        elif att is not None and hud is not None and cmd is not None:
            gamma = flight_path_angle(rec.vn_mps, rec.ve_mps, rec.vd_mps)
            u = _lagged(u if out else None, cmd[3], rec.t_s - out[-1].t if out else 0.0, tau)
            out.append(Sample(rec.t_s, hud.airspeed_mps, gamma, att.roll_rad, att.pitch_rad, u, cmd[1], cmd[2]))
    return out


DF_TYPES = ("XKF1", "NKF1", "ATT", "CTUN", "MODE")


def series_dataflash(log: Path, base: Airframe, rate_hz: float = 25.0) -> list[Sample]:
    """The GUIDED flight of an ArduPilot DataFlash log: one sample per ``1 / rate_hz`` of the EKF's velocity (XKF1,
    NKF1 on older logs, core 0), with the newest attitude (ATT) and CTUN at it: the airspeed (As, equivalent), the
    attitude demanded (NavRoll, NavPitch: in GUIDED the SET_ATTITUDE_TARGET flown) and the throttle out (ThO, older
    ThrOut; through the profile's thrust lag)."""
    from .formats.dataflash import ctun_throttle, read_dataflash

    att = ctun = None
    guided = False
    u = 0.0
    out: list[Sample] = []
    tau = base.tau_thrust_s
    for m in read_dataflash(log, DF_TYPES):
        kind = m.get_type()
        if kind == "MODE":
            guided = mode_name("ardupilot", m.ModeNum) == "GUIDED"
        elif kind == "ATT":
            att = m
        elif kind == "CTUN":
            ctun = m
        elif getattr(m, "C", 0) == 0 and guided and att is not None and ctun is not None:
            t = m.TimeUS * 1e-6
            if out and t - out[-1].t < 1.0 / rate_hz - 5e-4:
                continue
            thr = ctun_throttle(ctun)
            speed = getattr(ctun, "As", None)
            if thr is None or speed is None:
                continue
            u = _lagged(u if out else None, thr, t - out[-1].t if out else 0.0, tau)
            gamma = flight_path_angle(m.VN, m.VE, m.VD)
            out.append(Sample(t, float(speed), gamma, math.radians(att.Roll), math.radians(att.Pitch), u,
                              math.radians(ctun.NavRoll), math.radians(ctun.NavPitch)))  # fmt: skip
    return out


ULOG_MAGIC = b"ULog"
PX4_NAV_OFFBOARD = 14  # vehicle_status.nav_state NAVIGATION_STATE_OFFBOARD
ULOG_TOPICS = ("vehicle_local_position", "vehicle_attitude", "airspeed_validated", "actuator_motors",
               "vehicle_attitude_setpoint", "vehicle_status")  # fmt: skip


def series_ulog(log: Path, base: Airframe, rate_hz: float = 25.0) -> list[Sample]:
    """The OFFBOARD flight of a PX4 ULog (pyulog): one sample per ``1 / rate_hz`` of vehicle_local_position, with
    the newest attitude, calibrated airspeed (airspeed_validated), motor output (actuator_motors, through the
    profile's thrust lag) and attitude setpoint (vehicle_attitude_setpoint) at it."""

    from .formats.ulog import newest, read_ulog

    topics = read_ulog(log, ULOG_TOPICS, ULOG_TOPICS, "identify")

    pos = topics["vehicle_local_position"]
    t_all = pos["timestamp"]
    keep = [0]
    for i in range(1, len(t_all)):
        if t_all[i] - t_all[keep[-1]] >= 1e6 / rate_hz - 500:
            keep.append(i)
    t_us = t_all[keep]
    st, st_ok = newest(topics, "vehicle_status", t_us)
    offboard = st_ok & (topics["vehicle_status"]["nav_state"][st] == PX4_NAV_OFFBOARD)
    out: list[Sample] = []
    a_i, _ = newest(topics, "vehicle_attitude", t_us)
    s_i, _ = newest(topics, "vehicle_attitude_setpoint", t_us)
    v_i, _ = newest(topics, "airspeed_validated", t_us)
    m_i, _ = newest(topics, "actuator_motors", t_us)
    att, sp = topics["vehicle_attitude"], topics["vehicle_attitude_setpoint"]
    u = 0.0
    tau = base.tau_thrust_s
    for k, i in enumerate(keep):
        if not offboard[k]:
            continue
        q = tuple(float(att[f"q[{j}]"][a_i[k]]) for j in range(4))
        qd = tuple(float(sp[f"q_d[{j}]"][s_i[k]]) for j in range(4))
        roll, pitch, _ = quaternion_to_euler(q)  # type: ignore[arg-type]
        roll_c, pitch_c, _ = quaternion_to_euler(qd)  # type: ignore[arg-type]
        motor = float(topics["actuator_motors"]["control[0]"][m_i[k]])
        t = float(t_us[k]) * 1e-6
        u = _lagged(u if out else None, motor, t - out[-1].t if out else 0.0, tau)
        vn, ve, vd = (float(pos[key][i]) for key in ("vx", "vy", "vz"))
        out.append(Sample(t, float(topics["airspeed_validated"]["calibrated_airspeed_m_s"][v_i[k]]),
                          flight_path_angle(vn, ve, vd), roll, pitch, u, roll_c, pitch_c))  # fmt: skip
    return out


def _lstsq(x: Any, y: Any) -> tuple[Any, Any, float]:
    import numpy as np

    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    resid = y - x @ coef
    dof = max(1, len(y) - x.shape[1])
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.pinv(x.T @ x)
    return coef, np.sqrt(np.diag(cov)), math.sqrt(s2)


def identify(log: Path, base: Airframe, *, compid: int = MAV_COMP_ID_ONBOARD_COMPUTER,
             settle_s: float = 5.0) -> Identified:  # fmt: skip
    """Fit a profile to the guided flight in ``log`` over ``base`` (see the module docs)."""
    import numpy as np

    try:
        with open(log, "rb") as fh:
            ulog = fh.read(4) == ULOG_MAGIC
    except OSError:
        raise InputError(str(log), "no such file") from None
    if ulog:
        s = series_ulog(log, base)
    elif log_format(log) == "dataflash":
        s = series_dataflash(log, base)
    else:
        s = series(log, base, compid)
    if len(s) < 10:
        raise InputError(str(log), "no guided flight: identify needs OFFBOARD in a PX4 ULog, GUIDED with XKF1, ATT "
                         "and CTUN in a DataFlash log, or in a tlog our SET_ATTITUDE_TARGETs and the vehicle's "
                         "LOCAL_POSITION_NED, ATTITUDE and VFR_HUD (apf-mav fly, sitl)")  # fmt: skip
    s = [x for x in s if x.t >= s[0].t + settle_s]
    duration = s[-1].t - s[0].t if s else 0.0
    if duration < MIN_DURATION_S:
        raise InputError(str(log), f"{duration:.0f} s of guided flight after the first {settle_s:g} s: identify "
                         f"needs at least {MIN_DURATION_S:g} s")  # fmt: skip
    t = np.array([x.t for x in s])
    v = np.array([x.v for x in s])
    gam = np.array([x.gamma for x in s])
    phi = np.array([x.phi for x in s])
    theta = np.array([x.theta for x in s])
    u = np.array([x.u for x in s])
    phi_c = np.array([x.phi_c for x in s])
    pitch_c = np.array([x.pitch_c for x in s])
    mid = slice(1, -1)
    dt2 = t[2:] - t[:-2]
    ok = dt2 > 1e-6
    dv = (v[2:] - v[:-2])[ok] / dt2[ok]
    vm, gm, pm, um = v[mid][ok], gam[mid][ok], phi[mid][ok], u[mid][ok]
    out = Identified(base, samples=int(ok.sum()), duration_s=duration)
    af = base
    m, w, g = base.mass_kg, base.weight_n, base.gravity_mps2
    qs = 0.5 * base.air_density_kgpm3 * vm * vm * base.wing_area_m2
    n = np.cos(gm) / np.cos(pm)
    # drag polar and full thrust (eqs. 1, 6, 9)
    if float(np.std(um)) < MIN_THROTTLE_STD:
        out.refused["drag"] = (f"the throttle hardly varied (std {float(np.std(um)):.3f}): full thrust and drag "
                               "cannot be told apart")  # fmt: skip
    elif float(np.ptp(vm)) < MIN_SPEED_RANGE_MPS and float(np.ptp(n)) < 0.05:
        out.refused["drag"] = f"speeds within {float(np.ptp(vm)):.2f} m/s and level: CD0 and k cannot be told apart"
    else:
        y = m * dv + m * g * np.sin(gm)
        induced = -((n * w) ** 2) / qs
        coef, se, rms = _lstsq(np.column_stack([um, -qs, induced]), y)
        if all(c > 0.0 for c in coef) and all(e < MAX_RELATIVE_ERROR * c for c, e in zip(coef, se)):
            out.fits["thrust_max_n"] = Fit("thrust_max_n", float(coef[0]), float(se[0]), "N")
            t_max = float(coef[0])
            cd0, k, se_cd0, se_k = float(coef[1]), float(coef[2]), float(se[1]), float(se[2])
        else:  # the throttle's spread cannot separate full thrust from drag: the base's full thrust, the polar fitted
            t_max = base.thrust_max_n
            out.refused["thrust_max_n"] = (f"the throttle's spread ({float(np.std(um)):.3f}) cannot tell full thrust "
                                           f"from drag: the base's {t_max:g} N kept, the polar fitted under it")
            c2, se2, rms = _lstsq(np.column_stack([-qs, induced]), y - t_max * um)
            cd0, k, se_cd0, se_k = float(c2[0]), float(c2[1]), float(se2[0]), float(se2[1])
        if cd0 <= 0.0 or k < 0.0:
            out.refused["drag"] = (f"the fit is not a drag polar (CD0 {cd0:.3g}, k {k:.3g}): too little of the polar "
                                   "flown")  # fmt: skip
        else:
            out.fits["cd0"] = Fit("cd0", cd0, se_cd0, "")
            out.fits["induced_drag_k"] = Fit("induced_drag_k", k, se_k, "")
            out.residual_rms["drag_n"] = rms
            af = replace(af, thrust_max_n=t_max, cd0=cd0, induced_drag_k_override=k)
    # the lags (eqs. 10, 11), over each step with the command in force over it (the one sent after the step's
    # telemetry, which the next sample carries): x_{k+1} - x_k = (1 - exp(-dt / tau)) (x_c - x_k), exact for a
    # held command; the commanded flight path is the commanded pitch less the base's angle of attack
    step = float(np.median(np.diff(t)))
    n_all = np.cos(gam) / np.cos(phi)
    gam_c = np.array([gamma_from_pitch(base, float(p), float(vv), float(nn)) for p, vv, nn in zip(pitch_c, v, n_all)])
    for key, x, x_c, spread, what, rms_key in (
        ("tau_bank_s", phi, phi_c, MIN_ROLL_STD_RAD, "no roll commands to speak of: the roll lag", "roll_rad"),
        ("tau_gamma_s", gam, gam_c, math.radians(0.5), "no climb or descent commanded: the flight-path lag",
         "gamma_rad"),
    ):  # fmt: skip
        if float(np.std(x_c)) < spread:
            out.refused[key] = f"{what} cannot be told"
            continue
        coef, se, rms = _lstsq((x_c[1:] - x[:-1])[:, None], x[1:] - x[:-1])
        a = float(coef[0])
        if not 0.0 < a < 1.0:
            out.refused[key] = f"the response does not follow the command as a lag (gain {a:.3f} per step)"
            continue
        tau = -step / math.log(1.0 - a)
        out.fits[key] = Fit(key, tau, abs(tau * float(se[0]) / ((1.0 - a) * -math.log(1.0 - a))), "s")
        out.residual_rms[rms_key] = rms
        af = replace(af, **{key: tau})
    # the lift line
    alpha = (theta[mid][ok] - gm) / np.cos(pm)  # in a banked turn the angle of attack shows in pitch as alpha cos(phi)
    if float(np.std(alpha)) < math.radians(0.1):
        offset = math.degrees(float(np.mean(alpha)))
        out.refused["lift_curve"] = (f"the pitch is the flight path plus a constant ({offset:.2f} deg): a point-mass "
                                     "plant; no lift curve in the log")  # fmt: skip
    else:
        cl = n * w / qs
        coef, se, rms = _lstsq(np.column_stack([np.ones_like(alpha), alpha]), cl)
        # reported, not applied: n from the bank alone misses pull-ups (the telemetry has no normal acceleration),
        # and on ArduPlane SITL this gave CL0 0.27, CL_alpha 1.9 /rad against SIM_Plane's 0.56 and 6.9
        out.unapplied["cl0"] = Fit("cl0", float(coef[0]), float(se[0]), "")
        out.unapplied["cl_alpha_per_rad"] = Fit("cl_alpha_per_rad", float(coef[1]), float(se[1]), "/rad")
        out.residual_rms["cl"] = rms
    out.airframe = replace(af, name=f"{base.name}-identified")
    return out
