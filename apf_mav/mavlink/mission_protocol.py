"""The MAVLink mission protocol, client side, without I/O: download the vehicle's mission.

MISSION_REQUEST_LIST -> MISSION_COUNT, then MISSION_REQUEST_INT(seq) -> MISSION_ITEM_INT for
each item in order, then MISSION_ACK (https://mavlink.io/en/services/mission.html). The caller
feeds every record it receives and the time to :meth:`MissionDownload.step` and sends what it
returns; requests are repeated (the list once a second, an item after 0.5 s) until the whole
mission is in or ``timeout_s`` has passed (:attr:`MissionDownload.failure` says what stalled).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from .messages import (
    MAV_MISSION_ACCEPTED,
    MissionAck,
    MissionCount,
    MissionItemInt,
    MissionRequestInt,
    MissionRequestList,
    Record,
)

LIST_RETRY_S = 1.0
ITEM_RETRY_S = 0.5


class MissionDownload:
    """Download the mission of ``target`` (system, component); done when :attr:`items` is set."""

    def __init__(self, target: tuple[int, int], timeout_s: float) -> None:
        self.target = target
        self.timeout_s = timeout_s
        self.count: int | None = None
        self.items: list[MissionItemInt] | None = None  # the whole mission, in seq order, once done
        self.failure: str | None = None
        self._got: dict[int, MissionItemInt] = {}
        self._deadline: float | None = None
        self._last_ask = -math.inf
        self._asked_seq: int | None = None

    @property
    def done(self) -> bool:
        return self.items is not None or self.failure is not None

    def step(self, records: Iterable[Record], now: float) -> list[Record]:
        """Take what arrived; the requests to send now."""
        if self.done:
            return []
        if self._deadline is None:
            self._deadline = now + self.timeout_s
        ts = self.target[0]
        for rec in records:
            kind = type(rec)
            if kind is MissionCount and rec.sysid == ts and self.count is None:
                self.count = rec.count
                self._last_ask = -math.inf
            elif kind is MissionItemInt and rec.sysid == ts and self.count is not None and rec.seq < self.count:
                self._got[rec.seq] = rec
        if self.count is None:
            if now > self._deadline:
                self.failure = "the vehicle did not answer MISSION_REQUEST_LIST"
                return []
            if now - self._last_ask > LIST_RETRY_S:
                self._last_ask = now
                return [MissionRequestList(*self.target)]
            return []
        missing = next((i for i in range(self.count) if i not in self._got), None)
        if missing is None:
            self.items = [self._got[i] for i in range(self.count)]
            return [MissionAck(*self.target, MAV_MISSION_ACCEPTED)]
        if missing != self._asked_seq or now - self._last_ask >= ITEM_RETRY_S:
            if now > self._deadline:
                self.failure = f"mission download stalled at item {missing} of {self.count}"
                return []
            self._asked_seq, self._last_ask = missing, now
            return [MissionRequestInt(*self.target, missing)]
        return []
