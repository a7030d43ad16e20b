"""The plant's steps in time: the simulated clock, the faults on the wire, lockstep and real-time pacing.

Owns :class:`Sim` (step k, ``t_k = k * dt``, and the plant's state at it), :class:`WireFaults`
(every datagram in and out passes here: blackout, loss and latency are applied per datagram, as
:mod:`sitl_plant.faults` decides), :class:`Lockstep` (the step marker, waiting for the reply, the
adaptive marker repeat) and :class:`Pacer` (real time x ``--speedup``). The controller's side of the
handshake is :mod:`sitl_plant.lockstep`.

Lockstep (``--lockstep``)
    Simulated time advances only as the controller on the master endpoint answers.
    For each step k at ``t_k = k * dt``:

    1. the plant sends the telemetry due at ``t_k`` (``time_boot_ms = t_k`` in ms) and
       then the step marker ``TIMESYNC(tc1=0, ts1=t_k in ns)``, all in one datagram;
    2. it handles everything that arrives, in order, until the reply for step k comes
       from the master endpoint: ``SET_ATTITUDE_TARGET`` with ``time_boot_ms == t_k``
       (ms), or, when the controller has nothing to command, ``TIMESYNC`` with
       ``tc1 != 0`` and ``ts1`` equal to the marker's. Commands (arm, mode, mission ...)
       sent before the reply act at step k; anything after it waits for step k + 1;
    3. it applies the reply, integrates exactly one step and goes on with k + 1.

    A SET_ATTITUDE_TARGET that does not echo ``t_k``, and a TIMESYNC reply with another
    ``ts1``, are stale: counted, never applied. Without a reply for 0.5 s (wall; adaptive
    with ``--loss``, or ``--lockstep-resend-ms``) the plant repeats the marker (with a
    HEARTBEAT at most every 0.5 s), so a controller may start late. The
    trajectory is a function of the commands and their steps only: two runs with the
    same controller give identical truth files.

Faults (``sitl_plant.faults``; all in simulated time, seeded, reproducible in lockstep)
    Loss, latency and jitter each way, a blackout, a GPS glitch and a constant wind. In
    lockstep the marker and the reply are the clock: loss applies to them (the plant
    repeats the marker after ``--lockstep-resend-ms`` of wall silence), latency does not;
    telemetry reaches the controller ``latency`` late and what it sends acts ``latency``
    late. During a blackout the plant flies on its own at ``--speedup`` times real time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .autopilot import Demand
from .dynamics import PlantState
from .faults import DelayLine, FaultConfig, Wire, WireCounters, datagram_key
from .transport import Drop, Link, Outbox

LOCKSTEP_RESEND_S = 0.5  # repeat the marker after this much wall silence; with --loss, adaptively:
LOSSY_RESEND_FIRST_S = 0.02  # until a reply time is known
LOSSY_RESEND_MARGIN_S = 0.002  # 1.5 x the smoothed reply time plus this; x1.5 after a step that needed a repeat
HEARTBEAT_RESEND_S = 0.5  # repeats carry a HEARTBEAT at most this often
MAX_DELAYED = 4096  # datagrams (out, per endpoint) or packets (in) held back by --latency-ms


@dataclass
class Sim:
    """The simulation at step k: ``t_us = k * dt_us``, the plant's state at it and the demand it flies.

    One instance, advanced by the vehicle (:meth:`advance` keeps the times in step) and read by the
    telemetry and the handlers.
    """

    dt_us: int
    state: PlantState
    demand: Demand
    k: int = 0
    t_us: int = 0
    t_ms: int = field(init=False)  # t_us // 1000, as time_boot_ms
    t_s: float = field(init=False)
    dt_s: float = field(init=False)

    def __post_init__(self) -> None:
        self.dt_s = self.dt_us / 1e6
        self._times()

    def advance(self) -> None:
        self.k += 1
        self.t_us = self.k * self.dt_us
        self._times()

    def _times(self) -> None:
        self.t_ms = self.t_us // 1000
        self.t_s = self.t_us / 1e6


class WireFaults:
    """The plant's side of the wire: every datagram out and in, through the faults when there are any.

    Without faults (``wire`` None) a step's packets go to every endpoint as one datagram. With them,
    each datagram is blacked out, lost or delayed by a decision of :class:`sitl_plant.faults.Wire`
    that depends on where it stands in simulated time (endpoint, step, ordinal in the step; the
    marker has its own ordinals), never on a shared random stream.
    """

    def __init__(self, faults: FaultConfig, links: list[Link], outbox: Outbox, sim: Sim,
                 counters: WireCounters) -> None:  # fmt: skip
        self.links = links
        self.outbox = outbox
        self.sim = sim
        self.counters = counters
        self.blackout = faults.blackout
        self.wire = Wire(faults) if faults.wire else None
        self.signed = outbox.codec.signed
        n = len(links)
        self.out_delay: list[DelayLine[bytes]] | None = None
        self.in_delay: DelayLine[tuple[Any, bool]] | None = None
        if faults.latency_ms > 0:
            self.out_delay = [DelayLine(MAX_DELAYED) for _ in range(n)]
            self.in_delay = DelayLine(MAX_DELAYED)
        self._out_ordinal = [0] * n
        self._marker_ordinal = [0] * n
        self._in_seen: dict[int, int] = {}

    def blackout_now(self) -> bool:
        b = self.blackout
        return b is not None and b.active(self.sim.t_us)

    def begin_step(self, act: Callable[[Any], None]) -> None:
        """Fresh fault ordinals; release what the latency held back, out (sent) and in (``act`` on it)."""
        if self.wire is None:
            return
        n = len(self.links)
        self._out_ordinal = [0] * n
        self._marker_ordinal = [0] * n
        self._in_seen.clear()
        if self.out_delay is not None:
            blackout = self.blackout_now()
            for link, line in zip(self.links, self.out_delay):
                for data in line.pop_due(self.sim.t_us):
                    if blackout:
                        self.counters.out_blackout += 1
                    else:
                        link.send(self._resign(data) if self.signed else data)
        self.release_in(act)

    def _resign(self, data: bytes) -> bytes:
        """Sign a held-back datagram's packets afresh as it leaves.

        In lockstep the marker overtakes the telemetry that --latency-ms holds back; signed when packed,
        that telemetry would arrive with older timestamps than the marker before it, and a receiver that
        checks signatures would refuse it as a replay. The signature is made on the wire instead.
        """
        return self.outbox.codec.resign(data)

    # ---- in ------------------------------------------------------------------------------------
    def incoming(self, data: bytes) -> int | None:
        """One datagram off the socket: its delay in us (0 without latency), None when it is gone."""
        wire = self.wire
        if wire is None:
            return 0
        wc = self.counters
        wc.in_datagrams += 1
        if self.blackout_now():
            wc.in_blackout += 1
            return None
        if wire.cfg.loss or wire.cfg.latency_ms:
            key = datagram_key(data)
            occurrence = self._in_seen.get(key, 0)
            self._in_seen[key] = occurrence + 1
            drawn = wire.incoming(self.sim.k, key, occurrence)
            if drawn is None:
                wc.in_lost += 1
            return drawn
        return 0

    def hold(self, msg: Any, end: bool, delay_us: int) -> bool:
        """Hold a received packet back by its datagram's latency; False when the line is full."""
        assert self.in_delay is not None
        return self.in_delay.push(self.sim.t_us + delay_us, (msg, end))

    def release_in(self, act: Callable[[Any], None]) -> None:
        """Handle the packets whose --latency-ms has run out (lost if that falls in a blackout)."""
        if self.in_delay is None:
            return
        blackout = self.blackout_now()
        for msg, end in self.in_delay.pop_due(self.sim.t_us):
            if blackout:
                self.counters.in_blackout += end
                continue
            act(msg)
            if end:
                self.flush()

    # ---- out -----------------------------------------------------------------------------------
    def flush(self, marker: bytes | None = None) -> None:
        """Send what is queued as one datagram per endpoint (and the lockstep marker, packed, last)."""
        queued = self.outbox.queued
        if not queued and marker is None:
            return
        data = b"".join(queued)
        queued.clear()
        if self.wire is None:
            payload = data + marker if marker is not None else data
            for link in self.links:
                link.send(payload)
            return
        for i, link in enumerate(self.links):
            if marker is None:
                self._emit(i, link, data, marker=False)
            elif self.out_delay is not None:  # latency holds the data back; the marker is the clock
                if data:
                    self._emit(i, link, data, marker=False)
                self._emit(i, link, marker, marker=True)
            else:
                self._emit(i, link, data + marker, marker=True)

    def _emit(self, i: int, link: Link, data: bytes, marker: bool) -> None:
        """One datagram through the faults: blackout, loss, latency."""
        wc = self.counters
        wc.out_datagrams += 1
        ordinals = self._marker_ordinal if marker else self._out_ordinal
        ordinal = ordinals[i]
        ordinals[i] = ordinal + 1
        if self.blackout_now():
            wc.out_blackout += 1
            return
        assert self.wire is not None
        delay_us = self.wire.outgoing(i, self.sim.k, ordinal, marker)
        if delay_us is None:
            wc.out_lost += 1
            return
        line = None if marker or self.out_delay is None else self.out_delay[i]
        if line is None or (delay_us == 0 and not len(line)):
            link.send(data)
        elif not line.push(self.sim.t_us + delay_us, data):
            wc.out_overflow += 1


class Lockstep:
    """The plant's side of the lockstep handshake: the marker, waiting for the reply, repeating the marker.

    Marker repeat: fixed (``resend_s``, or 0.5 s), or with --loss adaptive: 1.5 x the smoothed wall time
    from a marker to its reply + 2 ms, measured on steps without a repeat (Karn), and 1.5 times longer
    after each step that needed one (so it also finds a slow controller). The interval stays constant
    within a step: losses are random, not congestion. A repeat never changes the trajectory (see faults.py).
    """

    def __init__(self, sim: Sim, wire: WireFaults, heartbeat: Callable[[], Any], drop: Drop, *,
                 resend_s: float | None, loss: float) -> None:  # fmt: skip
        self.sim = sim
        self.wire = wire
        self.outbox = wire.outbox
        self.heartbeat = heartbeat
        self.drop = drop
        self._resend_fixed = resend_s is not None or loss == 0
        default_resend_s = LOCKSTEP_RESEND_S if loss == 0 else LOSSY_RESEND_FIRST_S
        self._resend_s = resend_s or default_resend_s
        self.reply_wall_s: float | None = None  # the smoothed wall time from a marker to its reply (with --loss)
        self.marker_repeats = 0
        self._next_heartbeat_resend = 0.0
        self.replied = False

    def marker(self) -> Any:
        return self.outbox.mav.timesync_encode(0, self.sim.t_us * 1000)

    def admit(self, link: Link, msg: Any, kind: str) -> bool:
        """The handshake on a packet's arrival: True unless it is a lockstep reply (or a stale one)."""
        if kind == "SET_ATTITUDE_TARGET":
            if msg.time_boot_ms != self.sim.t_ms:
                self.drop("stale_lockstep", "Dropped stale lockstep reply")
                return False
            if link.master:
                self.replied = True
        elif kind == "TIMESYNC" and msg.tc1 != 0:
            if link.master:
                if msg.ts1 == self.sim.t_us * 1000:
                    self.replied = True
                else:
                    self.drop("stale_lockstep", "Dropped stale lockstep reply")
            return False
        return True

    def wait_for_reply(self, drain: Callable[[bool], None], poll: Callable[[float], None]) -> None:
        """Handle input (``drain(True)`` stops right after the reply) until the step's reply; repeat the marker."""
        self.replied = False
        sent = time.monotonic()
        repeated = False
        interval = self._resend_s
        deadline = sent + interval
        while True:
            drain(True)
            if self.replied:
                if not self._resend_fixed:
                    self._adapt_resend(None if repeated else time.monotonic() - sent)
                return
            now = time.monotonic()
            if now >= deadline:  # the marker or the reply was lost, or nobody is there yet: repeat the marker
                self.repeat_marker(now)
                repeated = True
                deadline = now + interval
            poll(deadline - now)

    @property
    def resend_s(self) -> float:
        """The wall time after which an unanswered marker is repeated (this step's)."""
        return self._resend_s

    def repeat_marker(self, now: float) -> None:
        """Send the step's marker again (with a HEARTBEAT at most every ``HEARTBEAT_RESEND_S``, so a ground station
        can find the vehicle), in a fresh input window so a flood cannot starve the reply for good."""
        marker = b""
        if now >= self._next_heartbeat_resend:
            marker = self.outbox.pack(self.heartbeat())
            self._next_heartbeat_resend = now + HEARTBEAT_RESEND_S
        # packed after the heartbeat it follows: signing timestamps must rise in the order sent
        marker += self.outbox.pack(self.marker())
        for link in self.wire.links:
            link.new_window()
        self.wire.flush(marker=marker)
        self.marker_repeats += 1

    def _adapt_resend(self, reply_s: float | None) -> None:
        """With --loss: the marker repeat interval of the next step (``reply_s`` None: this step needed a repeat)."""
        if reply_s is None:
            self._resend_s = min(LOCKSTEP_RESEND_S, 1.5 * self._resend_s)
            return
        avg = self.reply_wall_s
        self.reply_wall_s = avg = reply_s if avg is None else 0.875 * avg + 0.125 * reply_s
        self._resend_s = min(LOCKSTEP_RESEND_S, 1.5 * avg + LOSSY_RESEND_MARGIN_S)


class Pacer:
    """Real time x ``--speedup``: step k is due ``k * dt / speedup`` of wall time after the last restart."""

    def __init__(self, sim: Sim, speedup: float) -> None:
        self.sim = sim
        self.speedup = speedup
        self._wall0 = 0.0
        self._k0 = 0

    def restart(self) -> None:
        self._wall0 = time.monotonic()
        self._k0 = self.sim.k

    def pace(self, poll: Callable[[float], None]) -> None:
        """Wait (handling input with ``poll``) until the wall time of step k."""
        target = self._wall0 + (self.sim.k - self._k0) * self.sim.dt_s / self.speedup
        while True:
            now = time.monotonic()
            if now >= target:
                break
            poll(target - now)
        if now - target > 1.0:  # fell far behind (suspended?): carry on from now
            self._wall0 += now - target
