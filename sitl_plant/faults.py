"""Faults on the plant's wire and sensors: loss, latency, jitter, blackout, GPS glitch (pure, seeded).

No sockets and no clocks here: :class:`Wire` decides, for each datagram, whether it is lost and how
long (in simulated microseconds) it is delayed; :class:`DelayLine` holds datagrams or packets until
their simulated release time. ``sitl_plant.vehicle`` applies them.

Determinism. Every decision is a pure function of the seed and of where the datagram stands in
simulated time, never of a shared random stream whose consumption would depend on wall-clock
timing:

* outgoing: ``(seed, link index, step k, ordinal of the datagram on that link in step k)``; the
  lockstep marker has its own ordinal count, so repeats of it (wall-clock driven) do not shift
  the decisions for data;
* incoming: ``(seed, step k, a checksum of the datagram's content without MAVLink sequence
  numbers, checksums and signatures, how many identical ones came before in step k)``, so a
  controller's duplicate (a repeated reply) gets a fresh decision and a late duplicate does not
  shift anyone else's.

So a lockstep run with the same seed and the same controller loses and delays the same datagrams
and writes the same truth file, as long as the controller answers within the marker-repeat
interval (a repeat it did not need only costs a marker).
"""

from __future__ import annotations

import collections
import math
import zlib
from dataclasses import dataclass
from typing import Generic, TypeVar

from apf_mav.errors import InputError

T = TypeVar("T")
_M64 = (1 << 64) - 1
_OUT_LOSS, _OUT_DELAY, _IN_LOSS, _IN_DELAY, _MARK_LOSS = 1, 2, 3, 4, 5


def _mix(x: int) -> int:
    """splitmix64's finaliser: a bijection of 64-bit integers with good avalanche."""
    x = (x + 0x9E3779B97F4A7C15) & _M64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _M64
    return x ^ (x >> 31)


def uniform(seed: int, *keys: int) -> float:
    """A number in [0, 1) that depends only on ``seed`` and ``keys``."""
    h = _mix(seed & _M64)
    for k in keys:
        h = _mix(h ^ (k & _M64))
    return (h >> 11) / 9007199254740992.0  # 2**53


def datagram_key(data: bytes) -> int:
    """CRC-32 of a datagram's MAVLink packets without sequence numbers, flags, checksums and signatures.

    Those change between runs (a sender's sequence counter, its signing clock) while the content
    does not. Whatever does not frame as MAVLink is taken as it is.
    """
    parts: list[bytes] = []
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic == 0xFD and i + 10 <= n:
            end = i + 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
            if end > n:
                break
            parts.append(data[i : i + 2])  # magic, length (not incompat_flags: the signed bit)
            parts.append(data[i + 5 : i + 10 + data[i + 1]])  # system, component, id, payload (not seq)
        elif magic == 0xFE and i + 6 <= n:
            end = i + 8 + data[i + 1]
            if end > n:
                break
            parts.append(data[i : i + 2])
            parts.append(data[i + 3 : i + 6 + data[i + 1]])
        else:
            break
        i = end
    parts.append(data[i:])
    return zlib.crc32(b"".join(parts))


@dataclass(frozen=True, slots=True)
class GpsGlitch:
    """From ``start_s`` for ``duration_s`` (simulated) the reported position is off by (north, east) metres."""

    start_s: float
    north_m: float
    east_m: float
    duration_s: float

    def offset_m(self, t_us: int) -> tuple[float, float]:
        if self.start_s * 1e6 <= t_us < (self.start_s + self.duration_s) * 1e6:
            return self.north_m, self.east_m
        return 0.0, 0.0


@dataclass(frozen=True, slots=True)
class Blackout:
    """No datagram out or in from ``start_s`` for ``duration_s`` of simulated time."""

    start_s: float
    duration_s: float

    def active(self, t_us: int) -> bool:
        return self.start_s * 1e6 <= t_us < (self.start_s + self.duration_s) * 1e6


@dataclass(frozen=True, slots=True)
class FaultConfig:
    """The faults of one run (all times simulated). The default is a perfect wire and still air."""

    seed: int = 0
    loss: float = 0.0  # fraction of datagrams lost, each way
    latency_ms: float = 0.0
    jitter_ms: float = 0.0  # uniform in latency +- jitter
    gps_glitch: GpsGlitch | None = None
    blackout: Blackout | None = None
    wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not 0 <= self.seed < 2**63:
            raise InputError("--seed", f"must be an integer 0..2**63-1, got {self.seed!r}")
        if not (math.isfinite(self.loss) and 0.0 <= self.loss < 1.0):
            raise InputError("--loss", f"must be a fraction 0 <= P < 1, got {self.loss!r}")
        if not (math.isfinite(self.latency_ms) and 0.0 <= self.latency_ms <= 10_000.0):
            raise InputError("--latency-ms", f"must be 0..10000 ms, got {self.latency_ms!r}")
        if not (math.isfinite(self.jitter_ms) and 0.0 <= self.jitter_ms <= self.latency_ms):
            raise InputError("--jitter-ms", f"must be 0..--latency-ms ({self.latency_ms:g}), got {self.jitter_ms!r}")
        g = self.gps_glitch
        if g is not None and not (g.start_s >= 0 and g.duration_s > 0):
            raise InputError("--gps-glitch", f"needs T >= 0 and DURATION > 0, got {g.start_s:g} and {g.duration_s:g}")
        b = self.blackout
        if b is not None and not (b.start_s >= 0 and b.duration_s > 0):
            raise InputError("--blackout", f"needs T >= 0 and DURATION > 0, got {b.start_s:g} and {b.duration_s:g}")
        if len(self.wind_ned_mps) != 3 or not all(math.isfinite(w) and abs(w) <= 100 for w in self.wind_ned_mps):
            raise InputError("--wind", f"must be three numbers N,E,D within +-100 m/s, got {self.wind_ned_mps!r}")

    @property
    def wire(self) -> bool:
        """True when datagrams are lost, delayed or blacked out (the plant's fast path is off)."""
        return self.loss > 0 or self.latency_ms > 0 or self.blackout is not None

    def describe(self) -> str:
        parts = []
        if self.loss:
            parts.append(f"loss {self.loss:g}")
        if self.latency_ms:
            parts.append(f"latency {self.latency_ms:g}+-{self.jitter_ms:g} ms")
        if self.blackout:
            parts.append(f"blackout {self.blackout.start_s:g} s for {self.blackout.duration_s:g} s")
        if self.gps_glitch:
            g = self.gps_glitch
            parts.append(f"GPS glitch ({g.north_m:g}, {g.east_m:g}) m at {g.start_s:g} s for {g.duration_s:g} s")
        if any(self.wind_ned_mps):
            parts.append("wind NED ({:g}, {:g}, {:g}) m/s".format(*self.wind_ned_mps))
        if parts:
            parts.append(f"seed {self.seed}")
        return ", ".join(parts)


class Wire:
    """Loss and delay decisions (see the module docstring for what they depend on)."""

    def __init__(self, cfg: FaultConfig) -> None:
        self.cfg = cfg

    def _delay_us(self, u: float) -> int:
        c = self.cfg
        return max(0, round(1000.0 * (c.latency_ms + c.jitter_ms * (2.0 * u - 1.0))))

    def outgoing(self, link: int, k: int, ordinal: int, marker: bool = False) -> int | None:
        """Delay (us) of the ``ordinal``-th datagram of step ``k`` on ``link``, None when it is lost."""
        s = self.cfg.seed
        if self.cfg.loss and uniform(s, _MARK_LOSS if marker else _OUT_LOSS, link, k, ordinal) < self.cfg.loss:
            return None
        return 0 if marker else self._delay_us(uniform(s, _OUT_DELAY, link, k, ordinal))

    def incoming(self, k: int, key: int, occurrence: int) -> int | None:
        """Delay (us) of a datagram received in step ``k`` (see :func:`datagram_key`), None when it is lost."""
        s = self.cfg.seed
        if self.cfg.loss and uniform(s, _IN_LOSS, k, key, occurrence) < self.cfg.loss:
            return None
        return self._delay_us(uniform(s, _IN_DELAY, k, key, occurrence))


class DelayLine(Generic[T]):
    """A bounded FIFO released by simulated time; nothing overtakes (release = max(drawn, previous))."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._q: collections.deque[tuple[int, T]] = collections.deque()
        self._last_us = 0

    def __len__(self) -> int:
        return len(self._q)

    def push(self, release_us: int, item: T) -> bool:
        """Queue ``item`` until ``release_us``; False (not queued) when full."""
        if len(self._q) >= self.capacity:
            return False
        self._last_us = max(self._last_us, release_us)
        self._q.append((self._last_us, item))
        return True

    def pop_due(self, t_us: int) -> list[T]:
        out = []
        q = self._q
        while q and q[0][0] <= t_us:
            out.append(q.popleft()[1])
        return out


@dataclass
class WireCounters:
    """What the faults did, for the exit summary (the vehicle itself cannot know most of it)."""

    out_datagrams: int = 0
    out_lost: int = 0
    out_blackout: int = 0
    out_overflow: int = 0
    in_datagrams: int = 0
    in_lost: int = 0
    in_blackout: int = 0

    def describe(self) -> str:
        return (f"out {self.out_datagrams} datagrams (lost {self.out_lost}, blackout {self.out_blackout}, "
                f"overflow {self.out_overflow}), in {self.in_datagrams} (lost {self.in_lost}, "
                f"blackout {self.in_blackout})")  # fmt: skip
