"""ArduPlane's own take-off, asked for from the companion: a state machine without I/O.

``apf-mav sitl --ardupilot`` starts the real firmware on the ground; before the flight session
can engage GUIDED the aircraft must be in the air. The steps are the ones that work on ArduPlane
SITL (``../shared/reference/arduplane-sitl.md``): wait for a 3D GPS fix and the EKF's position
solution (GPS_RAW_INT, EKF_STATUS_REPORT, requested at 2 Hz), set ``ARMING_CHECK 0`` (simulation
only: the pre-arm checks want RC calibration and more) and ``TKOFF_ALT``, arm, select TAKEOFF (13).
ArduPlane then climbs to TKOFF_ALT and circles there; the session, holding the mission's take-off
altitude (:attr:`apf_mav.core.mission.Mission.takeoff_down_m`), engages GUIDED once above it.

Every request repeats once a second until the vehicle shows it done (PARAM_VALUE echoes the value,
the heartbeat shows armed, then TAKEOFF); a stage not done within ``wait_s`` is a :attr:`failure`.
:meth:`step` takes (receive time, record) pairs and the local time, like the session, and returns
:class:`~apf_mav.drivers.session_types.Send` and :class:`~apf_mav.drivers.session_types.Say` actions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..mavlink.messages import (
    EKF_NAVIGATING,
    GPS_FIX_TYPE_3D_FIX,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_COMP_ID_AUTOPILOT1,
    MAV_RESULT_ACCEPTED,
    CommandAck,
    EkfStatusReport,
    GpsRawInt,
    ParamSet,
    ParamValue,
    command_long,
)
from ..mavlink.modes import mode_number, mode_requests
from .observer import Telemetry
from .session_types import Action, Received, Say, Send

RETRY_S = 1.0
STATUS_INTERVAL_US = 500_000  # GPS_RAW_INT and EKF_STATUS_REPORT at 2 Hz
PX4_TAKEOFF_MODE = mode_number("px4", "TAKEOFF")  # AUTO.TAKEOFF, as PX4's heartbeat shows it


class ArduPlaneTakeoff:
    """Arm and take off in TAKEOFF mode to ``altitude_m`` above home; :attr:`done` once TAKEOFF is shown."""

    STAGES = ("waiting for GPS and EKF", "setting parameters", "arming", "selecting TAKEOFF")
    WHO = "ArduPlane"
    PLAN = "a 3D GPS fix and the EKF, then arming and TAKEOFF"

    def __init__(self, altitude_m: float, *, wait_s: float = 120.0,
                 params: dict[str, float] | None = None) -> None:  # fmt: skip
        if not (math.isfinite(altitude_m) and altitude_m > 0):
            raise ValueError(f"take-off altitude must be positive, got {altitude_m!r}")
        self.altitude_m = altitude_m
        self.wait_s = wait_s
        self.params = {**self.own_params(altitude_m), **(params or {})}
        self.stage = 0
        self.done = False
        self.failure: str | None = None
        self.refusals: list[str] = []  # COMMAND_ACKs that were not ACCEPTED
        self._tel = Telemetry()  # the vehicle followed, armed, its mode: the session's own heartbeat rules
        self._fix = 0
        self._ekf = 0
        self._params_left = dict(self.params)
        self._next = -math.inf
        self._deadline: float | None = None
        self._out: list[Action] = []

    def own_params(self, altitude_m: float) -> dict[str, float]:
        """The parameters this autopilot's take-off sets: ArduPlane's arming checks off (simulation) and TKOFF_ALT."""
        return {"ARMING_CHECK": 0.0, "TKOFF_ALT": float(altitude_m)}

    @property
    def stage_name(self) -> str:
        return "done" if self.done else self.STAGES[self.stage]

    def step(self, received: Sequence[Received], now: float) -> list[Action]:
        out = self._out = []
        if self.done or self.failure is not None:
            return out
        for rx, rec in received:
            self._tel.update(rec, rx)
            self._take(rec)
        if self._tel.target_system is None:
            return out
        if self._deadline is None:
            self._deadline = now + self.wait_s
            self._say(f"take-off: waiting for {self.PLAN} to {self.altitude_m:.0f} m")
        stage = self.stage
        self._advance()
        if self.done:
            self._say(f"take-off: TAKEOFF selected; {self.WHO} climbs to {self.altitude_m:.0f} m")
            return out
        if self.stage != stage:
            self._next = -math.inf  # the next stage's request goes at once
            self._deadline = now + self.wait_s
        if now > self._deadline:
            why = f" (refused: {'; '.join(self.refusals[-2:])})" if self.refusals else ""
            self.failure = f"take-off: {self.stage_name} not done within {self.wait_s:g} s{why}"
            self._say(f"error: {self.failure}")
            return out
        if now >= self._next:
            self._next = now + RETRY_S
            self._request()
        return out

    # ------------------------------------------------------------------
    def _say(self, text: str) -> None:
        self._out.append(Say(text))

    def _send(self, rec: object) -> None:
        self._out.append(Send(rec))

    def _take(self, rec: object) -> None:
        kind = type(rec)
        if getattr(rec, "sysid", None) != self._tel.target_system:
            return
        if kind is GpsRawInt:
            self._fix = rec.fix_type  # type: ignore[attr-defined]
        elif kind is EkfStatusReport:
            self._ekf = rec.flags  # type: ignore[attr-defined]
        elif kind is ParamValue:
            name, value = rec.param_id, rec.param_value  # type: ignore[attr-defined]
            want = self._params_left.get(name)
            if want is not None and abs(value - want) <= 1e-3 * max(1.0, abs(want)):
                del self._params_left[name]
        elif kind is CommandAck and rec.result != MAV_RESULT_ACCEPTED:  # type: ignore[attr-defined]
            text = f"command {rec.command} result {rec.result}"  # type: ignore[attr-defined]
            if text not in self.refusals:
                self.refusals.append(text)

    def _advance(self) -> None:
        if self.stage == 0 and self._fix >= GPS_FIX_TYPE_3D_FIX and self._ekf & EKF_NAVIGATING == EKF_NAVIGATING:
            self.stage = 1
        if self.stage == 1 and not self._params_left:
            self.stage = 2
        if self.stage == 2 and self._tel.armed:
            self.stage = 3
        if self.stage == 3 and self._tel.custom_mode == mode_number("ardupilot", "TAKEOFF"):
            self.done = True

    def _request(self) -> None:
        target = (self._tel.target_system or 1, MAV_COMP_ID_AUTOPILOT1)
        if self.stage == 0:
            for kind in (GpsRawInt, EkfStatusReport):
                self._send(command_long(target, MAV_CMD_SET_MESSAGE_INTERVAL, kind.MSG_ID, STATUS_INTERVAL_US))
        elif self.stage == 1:
            for name, value in self._params_left.items():
                self._send(ParamSet(target[0], target[1], name, value))
        elif self.stage == 2:
            self._send(command_long(target, MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
        else:
            for rec in mode_requests("ardupilot", target, "TAKEOFF"):
                self._send(rec)


class Px4Takeoff(ArduPlaneTakeoff):
    """PX4's take-off (AUTO.TAKEOFF) to ``altitude_m`` above home: wait for a 3D GPS fix and home, send
    MAV_CMD_NAV_TAKEOFF to that altitude (PX4 then shows AUTO.TAKEOFF), arm; :attr:`done` once armed.

    Facts (``../shared/reference/px4-sitl.md``, PX4 main 752ecd3 with its SIH airplane): no RC or parameter change
    is needed to arm; in AUTO.TAKEOFF the airplane leaves the runway in ~1.5 s and climbs; when the take-off hands
    over to PX4's altitude controller at the take-off altitude, throttle drops to 0 and the SIH airplane dives
    (upstream issue 27344). So the take-off altitude is set above the mission and the session engages OFFBOARD
    during the climb, below it (:attr:`apf_mav.core.mission.Mission.takeoff_down_m`). PX4 reports no
    EKF_STATUS_REPORT: the GPS fix and home stand for the estimator's readiness.
    """

    STAGES = ("waiting for GPS and home", "setting parameters", "commanding NAV_TAKEOFF", "arming")
    WHO = "PX4"
    PLAN = "a 3D GPS fix and home, then NAV_TAKEOFF and arming"

    def own_params(self, altitude_m: float) -> dict[str, float]:
        return {}  # PX4 arms as it is; NAV_TAKEOFF carries the altitude

    def _advance(self) -> None:
        if self.stage == 0 and self._fix >= GPS_FIX_TYPE_3D_FIX and self._tel.home is not None:
            self.stage = 1
        if self.stage == 1 and not self._params_left:
            self.stage = 2
        if self.stage == 2 and self._tel.custom_mode == PX4_TAKEOFF_MODE:
            self.stage = 3
        if self.stage == 3 and self._tel.armed:
            self.done = True

    def _request(self) -> None:
        target = (self._tel.target_system or 1, MAV_COMP_ID_AUTOPILOT1)
        if self.stage == 0:
            self._send(command_long(target, MAV_CMD_SET_MESSAGE_INTERVAL, GpsRawInt.MSG_ID, STATUS_INTERVAL_US))
        elif self.stage == 1:
            for name, value in self._params_left.items():
                self._send(ParamSet(target[0], target[1], name, value))
        elif self.stage == 2:  # the altitude AMSL; PX4 goes to AUTO.TAKEOFF. (The mode alone, or this command
            # with a NaN altitude and MIS_TAKEOFF_ALT set, then arming, rolled the SIH airplane down the runway at
            # 6.6 m/s, throttle ~50 %, for minutes without lifting off; with the altitude it climbs at once.)
            assert self._tel.home is not None
            nan = math.nan
            amsl = self._tel.home[2] + self.altitude_m
            self._send(command_long(target, MAV_CMD_NAV_TAKEOFF, -1.0, 0.0, 0.0, nan, nan, nan, amsl))
        else:
            self._send(command_long(target, MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
