"""The controller side of the plant's lockstep handshake, for the bridge, the tests and the benchmark.

The plant (``sitl-plant --lockstep --master udpout:127.0.0.1:PORT``) sends, for each step
k, the telemetry of simulated time ``t_k`` and then the marker ``TIMESYNC(tc1=0,
ts1=t_k ns)`` in one datagram. The controller answers each marker exactly once, with

* ``SET_ATTITUDE_TARGET`` whose ``time_boot_ms`` is ``t_k`` in ms (:meth:`reply_attitude`), or
* ``TIMESYNC(tc1 != 0, ts1 = the marker's ts1)`` when it has nothing to command (:meth:`reply_idle`).

Anything else it sends before the reply (arm, mode, mission ...) acts at step k; after
it, at step k + 1. The plant repeats the marker when no reply came for 0.5 s (adaptively,
a few ms, with ``--loss``; ``--lockstep-resend-ms``); this helper answers a repeated marker by sending its
last reply again itself, so the caller sees every step once. With ``signing_key`` (the
plant's ``--signing-key``) everything it sends is signed, a repeated reply with a fresh
timestamp (the plant refuses replays). See ``sitl_plant/README.md``.

Usage::

    with LockstepClient(port) as ctl:
        while True:
            step = ctl.next_step(timeout_s=5.0)
            att = ctl.latest.get("ATTITUDE")
            ctl.reply_attitude(step, roll_rad=0.3, pitch_rad=0.05, thrust=0.5)
"""

from __future__ import annotations

import math
import select
import socket
import time
from typing import Any, NamedTuple

from apf_mav.core.frames import euler_to_quaternion
from apf_mav.mavlink.dialect import ARDUPILOTMEGA
from apf_mav.mavlink.messages import SetAttitudeTarget, Timesync, command_long, encode

M = ARDUPILOTMEGA.module
ROLL_PITCH_THRUST_MASK = 132  # ArduPlane: roll and pitch from q, yaw left to the autopilot, thrust used


class Step(NamedTuple):
    """One lockstep step as the controller sees it."""

    t_us: int  # simulated time of the plant's state
    ts1_ns: int  # the marker's ts1 (t_us * 1000), echoed by reply_idle
    messages: list[Any]  # every message received since the previous step, marker last


class LockstepClient:
    """A UDP socket on 127.0.0.1 that the plant sends to; it answers whoever sent the markers."""

    def __init__(self, port: int = 0, host: str = "127.0.0.1", *, source_system: int = 255,
                 source_component: int = 190, target_system: int = 1, target_component: int = 1,
                 signing_key: bytes | None = None, signing_link_id: int = 0) -> None:  # fmt: skip
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((host, port))
        self.port: int = self.sock.getsockname()[1]
        self.codec = ARDUPILOTMEGA.codec(source_system, source_component, signing_key=signing_key,
                                         link_id=signing_link_id)  # fmt: skip
        self.mav = self.codec.mav  # pymavlink's encoder; it also parses what the plant sends
        self.signed = self.codec.signed
        self.target = (target_system, target_component)
        self.peer: tuple[str, int] | None = None
        self.latest: dict[str, Any] = {}
        self.last_t_us: int | None = None
        self._pending: list[Any] = []
        self._last_reply: Any = None  # the message, packed afresh when repeated

    def __enter__(self) -> LockstepClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.sock.close()

    def fileno(self) -> int:
        return self.sock.fileno()

    # ---- receiving -----------------------------------------------------------------------
    def next_step(self, timeout_s: float = 5.0) -> Step:
        """Block until the plant's next step marker; TimeoutError after ``timeout_s`` wall seconds."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no lockstep marker within {timeout_s} s")
            ready, _, _ = select.select([self.sock], [], [], remaining)
            if not ready:
                continue
            data, addr = self.sock.recvfrom(65535)
            self.peer = addr
            step = None
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    continue
                self.latest[msg.get_type()] = msg
                self._pending.append(msg)
                if msg.get_type() == "TIMESYNC" and msg.tc1 == 0 and msg.get_srcSystem() == self.target[0]:
                    t_us = msg.ts1 // 1000
                    if self.last_t_us is not None and t_us <= self.last_t_us:
                        if t_us == self.last_t_us and self._last_reply is not None:
                            self.send(self._last_reply)  # the plant missed our reply: repeat it
                        continue
                    step = Step(t_us, msg.ts1, self._pending)
            if step is not None:
                self._pending = []
                self.last_t_us = step.t_us
                self._last_reply = None
                return step

    # ---- sending -------------------------------------------------------------------------
    def _raw_send(self, data: bytes) -> None:
        if self.peer is None:
            raise RuntimeError("the plant has not sent anything yet")
        self.sock.sendto(data, self.peer)

    def send(self, msg: Any) -> None:
        """Send any message to the plant (commands before the reply act at this step)."""
        self._raw_send(self.codec.pack(msg))

    def reply_attitude(self, step: Step, roll_rad: float, pitch_rad: float, thrust: float, yaw_rad: float = 0.0,
                       type_mask: int = ROLL_PITCH_THRUST_MASK) -> None:  # fmt: skip
        """Answer ``step`` with a SET_ATTITUDE_TARGET (echoing its time) and let the plant advance."""
        if not all(math.isfinite(x) for x in (roll_rad, pitch_rad, yaw_rad, thrust)):
            raise ValueError("refusing to send a non-finite attitude target")
        q = euler_to_quaternion(roll_rad, pitch_rad, yaw_rad)
        self._reply(encode(self.mav, SetAttitudeTarget(step.t_us // 1000, *self.target, type_mask, q, thrust)))

    def reply_idle(self, step: Step) -> None:
        """Answer ``step`` with nothing to command (TIMESYNC echoing the marker)."""
        self._reply(encode(self.mav, Timesync(max(1, step.ts1_ns), step.ts1_ns)))

    def _reply(self, msg: Any) -> None:
        self._last_reply = msg
        self.send(msg)

    def command_long(self, command: int, *params: float) -> None:
        self.send(encode(self.mav, command_long(self.target, command, *params)))

    def arm(self) -> None:
        self.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def set_mode(self, custom_mode: int, sub_mode: int = 0) -> None:
        """MAV_CMD_DO_SET_MODE: ArduPlane's mode number, or PX4's main (and sub) mode."""
        self.command_long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, sub_mode)
