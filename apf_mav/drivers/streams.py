"""Keeping the telemetry rate the bridge asked for: measured, and asked for again when it falls.

The bridge asks for its telemetry with MAV_CMD_SET_MESSAGE_INTERVAL at ``--rate``. Others on the link can
change that behind its back: MAVProxy sends REQUEST_DATA_STREAM(all, 4 Hz) every 15 s by default, and
ArduPilot then resets every message of every stream group to 4 Hz (GCS_Param.cpp,
``handle_request_data_stream``). The bridge flew on at 4 positions a second, its commands at the
position rate, while the status line still said ``link 100%``.

:class:`StreamWatch` counts the position messages of the followed vehicle over the last ``WINDOW_S``
seconds of the vehicle's own clock (their ``time_boot_ms``: right in lockstep and at any speed-up). When
a full window holds under ``LOW_SHARE`` of the rate asked for, it asks for every stream again, at most
once a window and ``MAX_TRIES`` times in a row (a link that cannot carry the rate is not asked forever),
and the session says so the first time. The measured rate is in the status line.
Pure: records in, a decision out.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

WINDOW_S = 2.0  # vehicle seconds of position messages measured
LOW_SHARE = 0.7  # under this share of the rate asked for, the streams are asked for again
MAX_TRIES = 3  # requests in a row without the rate coming back, after which it stops asking (a slow radio)


class StreamWatch:
    """The measured position rate of one vehicle, and when to ask for the streams again."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self._times: deque[float] = deque()
        self._asked_vt: float | None = None  # vehicle time of the last request made here
        self.requests = 0  # requests made here (the first one of set-up not counted)
        self.tries = 0  # requests in a row that the rate has not come back from

    @property
    def measured_hz(self) -> float | None:
        """Position messages per vehicle second over the window; None before a full window."""
        t = self._times
        if len(t) < 2 or t[-1] - t[0] < 0.9 * WINDOW_S:
            return None
        return (len(t) - 1) / (t[-1] - t[0])

    def update(self, received: Sequence[tuple[float, Any]], position_type: type, sysid: int | None) -> bool:
        """Take a step's records; True when the streams should be asked for again now."""
        t = self._times
        for _, rec in received:
            if type(rec) is position_type and (sysid is None or rec.sysid == sysid):
                if t and rec.t_s < t[-1]:  # the vehicle rebooted or the log jumped back: measure afresh
                    t.clear()
                t.append(rec.t_s)
        if not t:
            return False
        while t[-1] - t[0] > WINDOW_S:
            t.popleft()
        hz = self.measured_hz
        if hz is None:
            return False
        if hz >= LOW_SHARE * self.rate_hz:
            self.tries = 0
            return False
        if self.tries >= MAX_TRIES or (self._asked_vt is not None and t[-1] - self._asked_vt < WINDOW_S):
            return False
        self.tries += 1
        self._asked_vt = t[-1]
        self.requests += 1
        return True
