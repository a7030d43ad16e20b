"""Commands and modes: COMMAND_LONG / COMMAND_INT, SET_MODE, SET_ATTITUDE_TARGET and TIMESYNC requests.

Owns :class:`Commands`: arming and disarming (in flight only with param2 = 21196, as ArduPlane),
mode changes (ArduPlane's numbers, or PX4's main and sub mode), message intervals and requests
(through :class:`sitl_plant.telemetry.Telemetry`), return to launch, mission start and current item,
every COMMAND_ACK (SET_MODE is acked with command 11), and GUIDED attitude targets handed to the
autopilot (ArduPlane's ``type_mask`` rules live in :mod:`sitl_plant.autopilot`). Others are UNSUPPORTED.
"""

from __future__ import annotations

import math
from typing import Any

from apf_mav.core.frames import alt_from_down
from apf_mav.core.geo import deg_from_e7, geodetic_to_ned

from .autopilot import Autopilot
from .modes import ARDUPILOT, PX4, Mode, decode_custom_mode, decode_px4
from .stepping import Sim
from .telemetry import Telemetry
from .transport import Drop, Handler, M, Outbox

FORCE_DISARM_MAGIC = 21196


# the frames DO_REPOSITION's altitude may come in: above mean sea level, or above home
REPOSITION_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                               M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})  # fmt: skip


class Commands:
    """The command handlers; every result is acked to the sender (COMMAND_ACK with its system and component)."""

    def __init__(self, outbox: Outbox, sim: Sim, ap: Autopilot, telemetry: Telemetry, drop: Drop, *,
                 flavour: str) -> None:  # fmt: skip
        self.outbox = outbox
        self.mav = outbox.mav
        self.sim = sim
        self.ap = ap
        self.telemetry = telemetry
        self.drop = drop
        self.flavour = flavour

    def handlers(self) -> dict[str, Handler]:
        return {
            "SET_ATTITUDE_TARGET": self._on_set_attitude_target,
            "TIMESYNC": self._on_timesync,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
        }

    def _on_request_data_stream(self, msg: Any) -> None:  # no answer, as ArduPilot
        self.telemetry.request_data_stream(msg.req_stream_id, msg.req_message_rate, msg.start_stop)

    def _on_set_attitude_target(self, msg: Any) -> None:
        res = self.ap.attitude_target(self.sim.t_s, msg.type_mask, tuple(msg.q), msg.thrust)
        if res.status == "invalid":
            self.drop("invalid_setpoint", res.reason)

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:  # a request: answer with our (simulated) clock (answers are the lockstep handshake)
            self.outbox.send(self.mav.timesync_encode(max(1, self.sim.t_us * 1000), msg.ts1))

    def _on_command_long(self, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, msg.command, params)

    def _on_command_int(self, msg: Any) -> None:
        if msg.command == M.MAV_CMD_DO_REPOSITION:
            return self._ack(msg, msg.command, self._reposition(msg))
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg, msg.command, params)

    def _reposition(self, msg: Any) -> int:
        """MAV_CMD_DO_REPOSITION as ArduPlane takes it (GCS_MAVLink_Plane.cpp,
        handle_command_int_do_reposition): a bad location is denied; in GUIDED, or with the change-mode flag,
        the aircraft enters GUIDED and loiters about the point (MAVSDK's goto_location); else it fails."""
        lat, lon = deg_from_e7(msg.x), deg_from_e7(msg.y)
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or msg.frame not in REPOSITION_FRAMES or not (
                math.isfinite(msg.z)):  # fmt: skip
            return M.MAV_RESULT_DENIED
        home = self.telemetry.home
        relative = msg.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        north, east, down = geodetic_to_ned(lat, lon, msg.z + home.alt_m if relative else msg.z, home)
        alt = alt_from_down(down)  # the plant's altitudes are above home
        if not (int(msg.param2) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE or self.ap.mode == Mode.GUIDED):
            return M.MAV_RESULT_FAILED
        if self.ap.mode != Mode.GUIDED and self._change_mode(Mode.GUIDED) != M.MAV_RESULT_ACCEPTED:
            return M.MAV_RESULT_DENIED
        self.ap.center = (north, east, alt)
        return M.MAV_RESULT_ACCEPTED

    def _ack(self, msg: Any, command: int, result: int) -> None:
        self.outbox.send(self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                                     msg.get_srcComponent()))  # fmt: skip

    def _command(self, msg: Any, command: int, p: tuple[float, ...]) -> None:
        accepted, denied = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            reason = self.ap.arm() if p[0] == 1 else self.ap.disarm(force=round(p[1]) == FORCE_DISARM_MAGIC)
            self._ack(msg, command, accepted if reason is None else denied)
            if reason:
                self.outbox.statustext(reason, M.MAV_SEVERITY_WARNING)
            self._after_command()
        elif command == M.MAV_CMD_DO_SET_MODE:
            if self.flavour == PX4:
                mode = decode_px4(round(p[1]), round(p[2]))
            else:
                mode = decode_custom_mode(ARDUPILOT, round(p[1]))
            self._ack(msg, command, self._change_mode(mode))
        elif command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(msg, command, self.telemetry.set_interval(round(p[0]), p[1]))
        elif command in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                         M.MAV_CMD_GET_HOME_POSITION):  # fmt: skip
            mid = {M.MAV_CMD_REQUEST_MESSAGE: round(p[0]),
                   M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                   M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION}[command]  # fmt: skip
            builder = self.telemetry.builders.get(mid)
            self._ack(msg, command, accepted if builder else denied)
            if builder:
                self.outbox.send(builder())
        elif command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._ack(msg, command, self._change_mode(Mode.RTL))
        elif command == M.MAV_CMD_MISSION_START:
            result = self._change_mode(Mode.AUTO)
            if result == accepted and p[0] >= 1:
                self.ap.set_current(round(p[0]))
            self._ack(msg, command, result)
        elif command == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            ok = self.ap.set_current(round(p[0]))
            self._ack(msg, command, accepted if ok else denied)
            self.telemetry.send_mission_current()
        else:
            self._ack(msg, command, M.MAV_RESULT_UNSUPPORTED)

    def _after_command(self) -> None:
        for text in self.ap.events:
            self.outbox.statustext(text)
        self.ap.events.clear()
        self.outbox.send(self.telemetry.build_heartbeat())

    def _change_mode(self, mode: Mode | None) -> int:
        if mode is None:
            return M.MAV_RESULT_FAILED
        reason = self.ap.set_mode(mode, self.sim.state, self.sim.t_s)
        if reason is not None:
            self.outbox.statustext(reason, M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED
        self._after_command()
        return M.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, msg: Any) -> None:
        mode = decode_custom_mode(self.flavour, msg.custom_mode)
        self._ack(msg, M.MAVLINK_MSG_ID_SET_MODE, self._change_mode(mode))
