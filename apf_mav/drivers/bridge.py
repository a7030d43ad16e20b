"""The live driver's I/O loop: a link to the autopilot, the MAVLink edge, and flight sessions.

:class:`Bridge` owns everything with a clock or a socket: it waits on the link
(:mod:`apf_mav.mavlink.transport`), parses what arrives (:mod:`apf_mav.mavlink.dialect`),
decodes it into records (:mod:`apf_mav.mavlink.messages`), feeds them with the time to each
:class:`~apf_mav.drivers.session.FlightSession` (the state machine: engage, fly, take over, fail
safe, resume, exit), and carries out what the sessions return: records packed and sent with each
session's own identity, announcements and the status line printed. One bridge can drive several
sessions on one link (one per vehicle: each follows its own system id).

Every packet in and out goes to the tlog (``--tlog``). With a signing key everything sent is
signed (MAVLink 2) and unsigned or wrongly signed packets are refused and counted. Hardening:
once every session follows a vehicle, a datagram must begin with a MAVLink magic byte and carry
a followed system id; anything else is counted and dropped for the cost of two byte comparisons,
so that a flood of junk cannot starve the parser of the vehicle's telemetry; only the addresses
a followed vehicle's packets come from are answered; input is read in bounded batches (2000
datagrams or 10 ms), so a flood cannot stall the command stream.
"""

from __future__ import annotations

import select
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol, TextIO

from ..formats.tlog import TlogWriter
from ..mavlink.dialect import ARDUPILOTMEGA, Codec
from ..mavlink.messages import GlobalPositionInt, Timesync, decode, encode
from ..mavlink.transport import Address, Transport, open_transport
from .session import FlightSession, Received, Say, Send, SessionConfig, SessionResult, Status

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD


class Helper(Protocol):
    """A sans-I/O state machine stepped beside the sessions (:class:`~apf_mav.drivers.takeoff.ArduPlaneTakeoff`)."""

    done: bool
    failure: str | None

    def step(self, received: Sequence[Received], now: float) -> list[Any]: ...


class LinkQuality:
    """Packets lost on the way in, from the gaps in each sender's sequence numbers."""

    def __init__(self) -> None:
        self.received = 0
        self.lost = 0
        self._last: dict[tuple[int, int], int] = {}

    def count(self, msg: Any) -> None:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        last = self._last.get(key)
        if last is not None:
            self.lost += (seq - last - 1) % 256
        self._last[key] = seq
        self.received += 1

    @property
    def percent(self) -> float:
        total = self.received + self.lost
        return 100.0 * self.received / total if total else 100.0


class Bridge:
    """One link, one or more sessions. :meth:`run` blocks until every session has ended."""

    PUMP_MAX_DATAGRAMS = 2000
    PUMP_BUDGET_S = 0.01

    def __init__(self, url: str, sessions: Sequence[FlightSession], *, tlog_path: Path | None = None,
                 signing_key: bytes | None = None, out: TextIO = sys.stderr, status: bool = True) -> None:  # fmt: skip
        self.url = url
        self.sessions = list(sessions)
        self.tlog_path = tlog_path
        self.signing_key = signing_key
        self.out = out
        self.status = status
        self.transport: Transport | None = None
        self.tlog: TlogWriter | None = None
        self.codecs: list[Codec] = []
        self.rejected = 0  # datagrams and packets dropped as bad: not MAVLink, bad CRC or signature
        # other systems' traffic (a ground station's heartbeats through a router, another vehicle): normal, not bad;
        # a datagram from another system is not parsed, so it counts here whatever its CRC
        self.other = 0
        self.quality = LinkQuality()
        self.abort_if: Callable[[], str | None] | None = None  # polled: a reason ends every session (peer died)
        self.helpers: list[Helper] = []  # stepped beside the first session, sent as it (a take-off, ...)
        self.linger = False  # run on after every session has ended (a lockstep fleet's bridge process: until killed)
        self._live = bool(getattr(out, "isatty", lambda: False)())
        self._status_shown = False
        self._status_width = 0
        self._interrupted = False
        # the tlog's clock: wall time, but in lockstep the vehicle's (the plant's step markers), so that log tools
        # (mavsummarize.py, mavflightmodes.py) see the simulated flight's duration: origin + vehicle seconds
        self._lockstep = any(s.cfg.lockstep for s in self.sessions)
        self._fleet = any(s.cfg.fleet for s in self.sessions)
        self._tlog_origin: float | None = None
        self._vehicle_s = 0.0

    # ------------------------------------------------------------------ the link
    def open(self) -> None:
        """Open the link (a udpin port is bound at once) and the tlog."""
        self.transport = open_transport(self.url)
        for s in self.sessions:
            self.codecs.append(ARDUPILOTMEGA.codec(s.system_id, s.cfg.compid, signing_key=self.signing_key))
        if self.tlog_path is not None:
            self.tlog = TlogWriter(self.tlog_path)

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None
        if self.transport is not None:
            self.transport.close()
            self.transport = None

    def _targets(self) -> set[int] | None:
        """The system ids followed, or None while a session still waits for its vehicle."""
        targets = {s.tel.target_system for s in self.sessions}
        return None if None in targets else targets  # type: ignore[return-value]

    def _pump(self, timeout_s: float) -> list[Received]:
        """Wait up to ``timeout_s`` for traffic, then read what is pending (bounded), as (time, record)."""
        tr = self.transport
        assert tr is not None
        select.select([tr.fileno()], [], [], max(0.0, timeout_s))
        received: list[Received] = []
        budget_end = time.monotonic() + self.PUMP_BUDGET_S
        parser = self.codecs[0].parser
        targets = self._targets()
        screen = targets is not None and not self._fleet  # a fleet's sessions hear every system's positions
        for data, addr in tr.read(self.PUMP_MAX_DATAGRAMS):
            if tr.datagrams:
                if screen:
                    magic = data[0] if data else 0
                    sysid = (data[5] if magic == MAGIC_V2 and len(data) > 6
                             else data[3] if magic == MAGIC_V1 and len(data) > 4 else -1)  # fmt: skip
                    if sysid not in targets:
                        if sysid < 0:
                            self.rejected += 1
                        else:
                            self.other += 1
                        continue
                parser.reset()  # each datagram on its own: a cut packet cannot swallow the next one
            try:
                parsed = parser.parse_buffer(data) or []
            except Exception:  # pymavlink raises its own error types for some broken input
                self.rejected += 1
                parser.reset()
                continue
            self._take(parsed, addr, targets, received)
            if time.monotonic() > budget_end:
                break
        return received

    def _take(self, parsed: list[Any], addr: Address | None, targets: set[int] | None,
              received: list[Received]) -> None:  # fmt: skip
        good = False
        now = time.monotonic()
        for msg in parsed:
            if msg.get_type() == "BAD_DATA":
                self.rejected += 1
                continue
            if self.tlog is not None:
                self.tlog.write(bytes(msg.get_msgbuf()), self._tlog_time())
            followed = targets is None or msg.get_srcSystem() in targets
            if followed:
                self.quality.count(msg)
            else:
                self.other += 1
            good = good or followed
            rec = decode(msg)
            if rec is not None:
                received.append((now, rec))
                if self._lockstep and followed and type(rec) is Timesync and rec.tc1 == 0:
                    self._vehicle_s = rec.ts1 * 1e-9  # a step marker: the vehicle's time in ns
                    if self._tlog_origin is None:
                        self._tlog_origin = time.time() - self._vehicle_s
        if good and self.transport is not None:
            self.transport.answer(addr)

    def _shares(self, received: list[Received]) -> Callable[[FlightSession], list[Received]]:
        """What each session is given: with several sessions, its vehicle's records and (fleet) the others'
        positions, not every vehicle's telemetry (a fleet of 16 otherwise takes every record 16 times); a
        session still looking for its vehicle gets everything."""
        if len(self.sessions) == 1:
            return lambda s: received
        by_system: dict[int, list[Received]] = {}  # built for the first session that is not a fleet's
        gpi = GlobalPositionInt

        def share(s: FlightSession) -> list[Received]:
            target = s.tel.target_system
            if target is None:
                return received
            if not s.cfg.fleet:
                if not by_system:
                    for item in received:
                        by_system.setdefault(getattr(item[1], "sysid", 0), []).append(item)
                return by_system.get(target, [])
            return [item for item in received if item[1].sysid == target or type(item[1]) is gpi]  # type: ignore[attr-defined]

        return share

    def _send(self, index: int, rec: Any) -> None:
        codec = self.codecs[index]
        codec.system = self.sessions[index].system_id
        data = codec.pack(encode(codec.mav, rec))
        assert self.transport is not None
        self.transport.send(data)
        if self.tlog is not None:
            self.tlog.write(data, self._tlog_time())

    def _tlog_time(self) -> float | None:
        """A tlog record's Unix time: None (now) but in lockstep once the vehicle's clock is known."""
        return None if self._tlog_origin is None else self._tlog_origin + self._vehicle_s

    # ------------------------------------------------------------------ people
    def say(self, text: str) -> None:
        if self.status:
            if self._status_shown:  # end the live status line before an event line
                print(file=self.out)
                self._status_shown = False
            print(f"apf-mav: {text}", file=self.out, flush=True)

    def _show_status(self, parts: tuple[str, ...]) -> None:
        if not self.status:
            return
        link = f"link {self.quality.percent:.0f}% ({self.rejected} bad, {self.other} other)"
        line = "apf-mav: " + " | ".join((*parts, link))
        if self._live:  # a terminal: one status line, rewritten in place
            print("\r" + line.ljust(self._status_width), end="", file=self.out, flush=True)
            self._status_width = len(line)
            self._status_shown = True
        else:  # a pipe or a file: one line a second
            print(line, file=self.out, flush=True)

    def _do(self, index: int, actions: list[Any]) -> None:
        for act in actions:
            kind = type(act)
            if kind is Send:
                self._send(index, act.record)
            elif kind is Say:
                self.say(act.text if len(self.sessions) == 1 else f"[{self.sessions[index].system_id}] {act.text}")
            elif kind is Status:
                self._show_status(act.parts)

    # ------------------------------------------------------------------ the loop
    def run(self, until: Callable[[], bool] | None = None) -> list[SessionResult]:
        """Open the link (unless :meth:`open` was called), fly every session to its end (or until ``until()``
        is true); always closes the link."""
        if self.transport is None:
            self.open()
        try:
            now = time.monotonic()
            for i, s in enumerate(self.sessions):  # our first heartbeat before the first read: a router's log then
                self._do(i, s.step([], now))  # shows where this session began (replay starts it afresh there)
            while not (all(s.done for s in self.sessions) and not self.linger) and not (until is not None and until()):
                try:
                    self._cycle()
                except KeyboardInterrupt:
                    if self._interrupted:
                        raise
                    self._interrupted = True
                    now = time.monotonic()
                    for i, s in enumerate(self.sessions):
                        self._do(i, s.interrupt(now))
        finally:
            self.close()
        return [s.result for s in self.sessions if s.result is not None]

    def _cycle(self) -> None:
        if self.abort_if is not None and (reason := self.abort_if()) is not None:
            for i, s in enumerate(self.sessions):
                self._do(i, s.abort(reason))
            return
        active = [s for s in self.sessions if not s.done]
        received = self._pump(min((s.wait_hint_s for s in active), default=0.002 if self.linger else 0.02))
        now = time.monotonic()
        shares = self._shares(received)
        for i, s in enumerate(self.sessions):
            if not s.done or s.cfg.linger:  # a lingering session answers the step markers
                s.packets_rejected, s.packets_other = self.rejected, self.other
                self._do(i, s.step(shares(s), now))
        for h in self.helpers:
            if not h.done and h.failure is None:
                self._do(0, h.step(received, now))


def fly(url: str, cfg: SessionConfig, *, tlog_path: Path | None = None, signing_key: bytes | None = None,
        status: bool = True, out: TextIO = sys.stderr) -> SessionResult:  # fmt: skip
    """Fly one vehicle over the link at ``url`` (``apf-mav fly``)."""
    session = FlightSession(cfg)
    results = Bridge(url, [session], tlog_path=tlog_path, signing_key=signing_key, status=status, out=out).run()
    return results[0]

