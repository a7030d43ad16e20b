"""The bridge's side of the plant's lockstep handshake (``sitl-plant --lockstep``; see ``sitl_plant/lockstep.py``).

The plant ends each step k's telemetry with the marker TIMESYNC(tc1=0, ts1=t_k ns) and waits for
the answer: the SET_ATTITUDE_TARGET computed from that step's telemetry (its time_boot_ms is t_k),
or TIMESYNC(tc1 != 0, ts1 echoed) when there is nothing to command. Each marker is answered
exactly once; a repeated marker (the plant did not see the answer) gets the same answer again.

During set-up the plant's clock is held still (the first command then acts at t = 0), unless
set-up cannot finish at a frozen clock: telemetry delayed by the plant's ``--latency-ms`` is
released only as simulated time passes. So when markers come but no heartbeat (for 0.3 s), or
set-up has waited 3 s for something (a delayed answer to a request), each marker is answered idle
and time moves on step by step until the set-up is done -- at most at real time (one new step per
``SETUP_STEP_S`` of wall time): a mission upload over a lossy link waits on the plant's re-requests,
which are timed in wall seconds, and simulated time must not run out meanwhile.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..mavlink.messages import Record, Timesync

SETUP_FROZEN_NO_HEARTBEAT_S = 0.3
SETUP_FROZEN_MAX_S = 3.0
SETUP_STEP_S = 0.04  # 25 steps a second: real time at the plant's 25 Hz
Received = tuple[float, Record]


class LockstepReplies:
    """Which marker to answer, and the answer to repeat."""

    def __init__(self) -> None:
        self.ts1: int | None = None  # the newest marker answered (or being answered)
        self.answer: Record | None = None
        self._setup_started: float | None = None
        self._last_idle = -float("inf")
        self._pending: int | None = None  # a marker held back by the set-up pace, answered when it allows

    def answered(self, rec: Record) -> Record:
        """``rec`` is the answer to the current marker (sent again if the marker is repeated)."""
        self.answer = rec
        return rec

    def marker(self, received: Sequence[Received], sysid: int | None) -> tuple[int | None, Record | None]:
        """(ts1 of a new marker of ``sysid`` to answer, None), or (None, the answer to send again), or (None, None)."""
        markers = [rec for _, rec in received if type(rec) is Timesync and rec.tc1 == 0 and rec.sysid == sysid]
        if not markers:
            return None, None
        ts1 = markers[-1].ts1
        if ts1 == self.ts1:
            return None, self.answer
        self.ts1 = ts1
        return ts1, None

    def during_setup(self, received: Sequence[Received], now: float, heartbeat_seen: bool) -> list[Record]:
        """The idle answers to send while setting up (none while the clock may stay frozen)."""
        if self._setup_started is None:
            self._setup_started = now
        waited = now - self._setup_started
        if not ((not heartbeat_seen and waited > SETUP_FROZEN_NO_HEARTBEAT_S) or waited > SETUP_FROZEN_MAX_S):
            return []
        out = []
        for _, rec in received:
            if type(rec) is not Timesync or rec.tc1 != 0:
                continue
            if rec.ts1 == self.ts1:
                assert self.answer is not None
                out.append(self.answer)  # a repeated marker: our answer was lost
            else:
                self._pending = rec.ts1
        if self._pending is not None and now - self._last_idle >= SETUP_STEP_S:  # the set-up runs at real time at most
            self._last_idle = now
            self.ts1, self._pending = self._pending, None
            self.answer = Timesync(1, self.ts1)
            out.append(self.answer)
        return out
