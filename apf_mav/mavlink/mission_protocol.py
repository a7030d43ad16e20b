"""The MAVLink mission protocol, client side, without I/O: download and upload a mission or a fence.

Download: MISSION_REQUEST_LIST -> MISSION_COUNT, then MISSION_REQUEST_INT(seq) -> MISSION_ITEM_INT
for each item in order, then MISSION_ACK (https://mavlink.io/en/services/mission.html). Upload:
MISSION_COUNT, then the vehicle asks MISSION_REQUEST_INT(seq) for each item and answers MISSION_ACK.
Both take a ``mission_type`` (MISSION, or FENCE for geofence items). The caller feeds every record it
receives and the time to ``step`` and sends what it returns; requests are repeated (the list or the
count once a second, an item after 0.5 s) until the transfer is done or ``timeout_s`` has passed
(``failure`` says what stalled or what the vehicle refused).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from .messages import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_TYPE_MISSION,
    MissionAck,
    MissionCount,
    MissionItemInt,
    MissionRequestInt,
    MissionRequestList,
    Record,
)

LIST_RETRY_S = 1.0
ITEM_RETRY_S = 0.5
UPLOAD_RESTART_S = 2.5  # no request or answer for this long in an upload: start it again (a lost ACK, a lost item
# the vehicle gave up asking for); longer than the vehicle's own 1 s re-request


MISSION_RESULTS = {1: "ERROR", 2: "UNSUPPORTED_FRAME", 3: "UNSUPPORTED", 4: "NO_SPACE", 5: "INVALID",
                   6: "INVALID_PARAM1", 7: "INVALID_PARAM2", 8: "INVALID_PARAM3", 9: "INVALID_PARAM4",
                   10: "INVALID_PARAM5_X", 11: "INVALID_PARAM6_Y", 12: "INVALID_PARAM7", 13: "INVALID_SEQUENCE",
                   14: "DENIED", 15: "OPERATION_CANCELLED"}  # fmt: skip
TYPE_NAMES = {0: "mission", 1: "fence", 2: "rally points"}


class _Transfer:
    """What a download and an upload share: the peer, the mission type, the deadline, the failure."""

    def __init__(self, target: tuple[int, int], timeout_s: float, mission_type: int) -> None:
        self.target = target
        self.timeout_s = timeout_s
        self.mission_type = mission_type
        self.failure: str | None = None
        self._deadline: float | None = None

    @property
    def done(self) -> bool:
        raise NotImplementedError

    @property
    def what(self) -> str:
        return TYPE_NAMES.get(self.mission_type, f"mission type {self.mission_type}")

    def _going(self, now: float) -> bool:
        """False once done; the deadline starts at the first step."""
        if self._deadline is None:
            self._deadline = now + self.timeout_s
        return not self.done


class MissionDownload(_Transfer):
    """Download the mission (or, with ``mission_type``, the fence) of ``target`` (system, component); done when
    :attr:`items` is set."""

    def __init__(self, target: tuple[int, int], timeout_s: float, mission_type: int = MAV_MISSION_TYPE_MISSION) -> None:
        super().__init__(target, timeout_s, mission_type)
        self.count: int | None = None
        self.items: list[MissionItemInt] | None = None  # the whole mission, in seq order, once done
        self._got: dict[int, MissionItemInt] = {}
        self._last_ask = -math.inf
        self._asked_seq: int | None = None

    @property
    def done(self) -> bool:
        return self.items is not None or self.failure is not None

    def step(self, records: Iterable[Record], now: float) -> list[Record]:
        """Take what arrived; the requests to send now."""
        if not self._going(now):
            return []
        ts, mt, what = self.target[0], self.mission_type, self.what
        for rec in records:
            kind = type(rec)
            if kind is MissionCount and rec.sysid == ts and rec.mission_type == mt and self.count is None:
                self.count = rec.count
                self._last_ask = -math.inf
            elif (kind is MissionItemInt and rec.sysid == ts and rec.mission_type == mt and self.count is not None
                  and rec.seq < self.count):  # fmt: skip
                self._got[rec.seq] = rec
            elif kind is MissionAck and rec.sysid == ts and rec.mission_type == mt and rec.type != MAV_MISSION_ACCEPTED:
                self.failure = f"the vehicle refused the {what} download: MAV_MISSION_{_result(rec.type)}"
                return []
        if self.count is None:
            if now > self._deadline:
                self.failure = f"the vehicle did not answer MISSION_REQUEST_LIST ({what})"
                return []
            if now - self._last_ask > LIST_RETRY_S:
                self._last_ask = now
                return [MissionRequestList(*self.target, mt)]
            return []
        missing = next((i for i in range(self.count) if i not in self._got), None)
        if missing is None:
            self.items = [self._got[i] for i in range(self.count)]
            return [MissionAck(*self.target, MAV_MISSION_ACCEPTED, mt)] if self.count else []
        if missing != self._asked_seq or now - self._last_ask >= ITEM_RETRY_S:
            if now > self._deadline:
                self.failure = f"{what} download stalled at item {missing} of {self.count}"
                return []
            self._asked_seq, self._last_ask = missing, now
            return [MissionRequestInt(*self.target, missing, mt)]
        return []


def _result(code: int) -> str:
    return MISSION_RESULTS.get(code, str(code))


class MissionUpload(_Transfer):
    """Upload ``items`` (MISSION_ITEM_INT records, seq from 0, any target) to ``target`` as ``mission_type``;
    done when :attr:`accepted` is True (or :attr:`failure` is set)."""

    def __init__(self, target: tuple[int, int], items: list[MissionItemInt], timeout_s: float,
                 mission_type: int = MAV_MISSION_TYPE_MISSION) -> None:  # fmt: skip
        super().__init__(target, timeout_s, mission_type)
        self.items = [it._replace(target_system=target[0], target_component=target[1], seq=k, mission_type=mission_type)
                      for k, it in enumerate(items)]  # fmt: skip
        self.accepted = False
        self._last_count = -math.inf
        self._last_heard = -math.inf
        self._requested = False

    @property
    def done(self) -> bool:
        return self.accepted or self.failure is not None

    def step(self, records: Iterable[Record], now: float) -> list[Record]:
        """Take what arrived; the records to send now."""
        if not self._going(now):
            return []
        ts, mt, what = self.target[0], self.mission_type, self.what
        out: list[Record] = []
        for rec in records:
            kind = type(rec)
            if rec.sysid != ts or getattr(rec, "mission_type", None) != mt:
                continue
            if kind is MissionRequestInt and 0 <= rec.seq < len(self.items):
                self._requested = True
                self._last_heard = now
                out.append(self.items[rec.seq])
            elif kind is MissionAck:
                if rec.type == MAV_MISSION_ACCEPTED:
                    self.accepted = True
                else:
                    self.failure = f"the vehicle refused the {what} upload: MAV_MISSION_{_result(rec.type)}"
                return []
        if out:
            return out
        if now > self._deadline:
            self.failure = f"the vehicle did not accept the {what} upload within {self.timeout_s:g} s"
            return []
        if self._requested and now - self._last_heard >= UPLOAD_RESTART_S:
            self._requested = False  # the vehicle went quiet mid-upload, or its ACK was lost: from the count again
        if not self._requested and now - self._last_count >= LIST_RETRY_S:
            self._last_count = now
            return [MissionCount(*self.target, len(self.items), mt)]
        return []
