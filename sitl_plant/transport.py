"""The plant's transport: UDP endpoints, their sockets and input budgets, packing and signing, the tlog.

Owns :class:`Endpoint` and :func:`parse_endpoint`, :class:`Link` (one socket, its parser from the
codec, the peer it answers, its per-step input budget), :class:`Outbox` (every packet the plant
sends is packed here, signed and recorded in the tlog), :class:`Inbox` (each datagram parsed on its
own into packets waiting to be handled) and the drop :class:`Counters`. MAVLink comes from the edge,
:mod:`apf_mav.mavlink.dialect`; what the faults do to datagrams is :mod:`sitl_plant.stepping`'s.

Endpoints
    ``udpout:HOST:PORT`` (also ``udp:HOST:PORT`` and bare ``HOST:PORT``, MAVProxy's
    ``--out`` sense) sends to HOST:PORT from an ephemeral port on 127.0.0.1 (on 0.0.0.0
    if HOST is not a loopback address, or ``--bind``) and accepts whatever comes back.
    ``udpin:HOST:PORT`` binds HOST:PORT and answers whoever sent last. Every packet goes
    to every endpoint; the packets of one step leave as one datagram per endpoint.

Signing (``--signing-key``)
    Everything sent is signed; everything received unsigned or wrongly signed is dropped
    (counted). The signature is checked before the timestamp bookkeeping, a new stream's
    first timestamp may be at most 60 s behind the plant's signing clock, and a stream's
    timestamps must increase (no replays). One codec, so one signing state, serves every
    endpoint's parser: a packet replayed onto another endpoint is refused too.

Hardening
    Work per step is bounded: at most ``READS_PER_STEP`` datagrams read per endpoint,
    ``PEER_DATAGRAMS_PER_STEP`` parsed from the endpoint's peer and ``OTHER_DATAGRAMS_PER_STEP``
    from anyone else; the rest are dropped and counted. Every queue is bounded.
"""

from __future__ import annotations

import collections
import ipaddress
import select
import socket
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import IO, Any, NamedTuple

from apf_mav.errors import InputError
from apf_mav.mavlink.dialect import ARDUPILOTMEGA, Codec

M = ARDUPILOTMEGA.module
MAX_DATAGRAM_BYTES = 4096  # larger datagrams are not parsed (one MAVLink 2 packet is at most 280 bytes)
READS_PER_STEP = 2048  # datagrams read per endpoint per step; more wait in (or overflow) the socket buffer
PEER_DATAGRAMS_PER_STEP = 256  # datagrams parsed per step from an endpoint's peer ...
OTHER_DATAGRAMS_PER_STEP = 32  # ... and from any other address; the rest are dropped, counted
MAX_INBOX = 4096  # packets waiting to be handled


# ---- endpoints ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Endpoint:
    """One UDP endpoint: ``udpout`` sends to (host, port); ``udpin`` binds it and answers the last sender."""

    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(url: str, where: str) -> Endpoint:
    """``udpout:HOST:PORT``, ``udp:HOST:PORT`` (= udpout), ``udpin:HOST:PORT`` or ``HOST:PORT``."""
    parts = url.split(":")
    if len(parts) == 2:
        parts = ["udpout", *parts]
    if len(parts) != 3 or parts[0] not in ("udpout", "udp", "udpin"):
        raise InputError(where, f"expected udpout:HOST:PORT or udpin:HOST:PORT, got {url!r}")
    kind, host, port_text = parts
    host = "127.0.0.1" if host == "localhost" else host
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise InputError(where, f"host must be an IPv4 address or localhost, got {host!r} in {url!r}") from None
    if not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise InputError(where, f"port must be 1..65535, got {port_text!r} in {url!r}")
    return Endpoint("udpout" if kind == "udp" else kind, host, int(port_text))


class Link:
    """A UDP socket, its own MAVLink parser, the peer it sends to and its per-step input budget.

    ``parser`` comes from the codec (:meth:`Codec.new_parser`), so every link shares its signing state.
    """

    def __init__(self, endpoint: Endpoint, bind_host: str | None, parser: Any, *, master: bool) -> None:
        self.endpoint = endpoint
        self.master = master
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.peer: tuple[str, int] | None
        try:
            if endpoint.kind == "udpin":
                self.sock.bind((endpoint.host, endpoint.port))
                self.peer = None
            else:
                if bind_host is None:
                    bind_host = "127.0.0.1" if ipaddress.ip_address(endpoint.host).is_loopback else "0.0.0.0"
                self.sock.bind((bind_host, 0))
                self.peer = (endpoint.host, endpoint.port)
        except OSError as exc:
            self.sock.close()
            raise InputError(str(endpoint), f"cannot bind: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self.parser = parser
        self.reads = 0  # this step's datagrams read, parsed from the peer, parsed from others
        self.parsed_peer = 0
        self.parsed_other = 0

    def new_window(self) -> None:
        """A fresh input budget (each step, and each lockstep marker repeat)."""
        self.reads = self.parsed_peer = self.parsed_other = 0

    def over_budget(self, addr: tuple[str, int]) -> bool:
        """Count a datagram from ``addr`` against this step's budget; True when it is one too many."""
        if addr == self.peer:
            self.parsed_peer += 1
            return self.parsed_peer > PEER_DATAGRAMS_PER_STEP
        self.parsed_other += 1
        return self.parsed_other > OTHER_DATAGRAMS_PER_STEP

    def send(self, data: bytes) -> None:
        if self.peer is not None:
            try:
                self.sock.sendto(data, self.peer)
            except OSError:
                pass  # nobody listening (yet): UDP carries on

    def close(self) -> None:
        self.sock.close()


def read_datagrams(links: list[Link], timeout_s: float) -> Iterator[tuple[Link, bytes, tuple[str, int]]]:
    """Wait up to ``timeout_s`` for datagrams; yield those waiting, within each link's per-step read budget."""
    socks = [link.sock for link in links if link.reads < READS_PER_STEP]
    if not socks:  # every endpoint has used its budget: the rest waits in the socket buffers
        time.sleep(max(0.0, timeout_s))
        return
    ready, _, _ = select.select(socks, [], [], max(0.0, timeout_s))
    for link in links:
        if link.sock not in ready:
            continue
        while link.reads < READS_PER_STEP:
            try:
                data, addr = link.sock.recvfrom(65535)
            except OSError:  # BlockingIOError (nothing left), InterruptedError, ICMP errors
                break
            link.reads += 1
            yield link, data, addr


# ---- counters ------------------------------------------------------------------------------
@dataclass
class Counters:
    """Packets received and dropped, by kind (SYS_STATUS reports them; see :class:`sitl_plant.telemetry.Drops`)."""

    received: int = 0
    bad_data: int = 0
    wrong_target: int = 0
    invalid_setpoint: int = 0
    stale_lockstep: int = 0
    bad_signature: int = 0
    overload: int = 0

    @property
    def dropped(self) -> int:
        return (self.bad_data + self.wrong_target + self.invalid_setpoint + self.stale_lockstep + self.bad_signature
                + self.overload)  # fmt: skip

    def describe(self) -> str:
        return (f"received {self.received} packets; dropped: bad data {self.bad_data}, wrong target "
                f"{self.wrong_target}, invalid setpoint {self.invalid_setpoint}, stale lockstep {self.stale_lockstep}, "
                f"bad signature {self.bad_signature}, overload {self.overload}")  # fmt: skip


Drop = Callable[[str, str], None]  # count a drop of a kind (a Counters field) and say so: (kind, text)
Handler = Callable[[Any], None]  # what the vehicle does with one received message


# ---- out -------------------------------------------------------------------------------------
class Outbox:
    """Every packet the plant sends is packed here (signed, sequence number advanced, recorded in the tlog).

    :meth:`send` queues a packet in :attr:`queued`, the packets of the next datagram (which
    :meth:`sitl_plant.stepping.WireFaults.flush` sends and empties).
    """

    def __init__(self, codec: Codec, tlog: IO[bytes] | None) -> None:
        self.codec = codec
        self.mav = codec.mav  # pymavlink's encoder: self.mav.heartbeat_encode(...)
        self.tlog = tlog
        self.queued: list[bytes] = []

    def pack(self, msg: Any) -> bytes:
        """Pack (and sign) one packet, advance the sequence number, record it in the tlog."""
        buf = self.codec.pack(msg)
        if self.tlog is not None:
            self.tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + buf)
        return buf

    def send(self, msg: Any) -> None:
        self.queued.append(self.pack(msg))

    def record(self, msg: Any, kind: str) -> None:
        """A received packet into the tlog (a signing key never goes into the log)."""
        if self.tlog is not None and kind != "SETUP_SIGNING":
            self.tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))


# ---- in --------------------------------------------------------------------------------------
class Received(NamedTuple):
    """A received packet waiting to be handled."""

    link: Link
    msg: Any
    end: bool  # the last packet of its datagram (replies to one datagram leave as one)
    delay_us: int  # --latency-ms drawn for its datagram


class Inbox:
    """Received packets waiting to be handled, in order: each datagram parsed on its own, at most ``MAX_INBOX``."""

    def __init__(self, counters: Counters, drop: Drop) -> None:
        self.counters = counters
        self.drop = drop
        self.queue: collections.deque[Received] = collections.deque()

    def arrive(self, link: Link, data: bytes, addr: tuple[str, int], delay_us: int) -> None:
        """One datagram that the faults let through: the input budget, then parsing, then the queue."""
        self.queue.extend(self.take(link, data, addr, delay_us))

    def take(self, link: Link, data: bytes, addr: tuple[str, int], delay_us: int) -> list[Received]:
        """One datagram's valid packets, within the input budget (drops counted here), not queued."""
        if link.over_budget(addr) or len(data) > MAX_DATAGRAM_BYTES:
            self.counters.received += 1
            self.drop("overload", "Dropped datagrams over the input budget")
            return []
        return self._parse(link, data, addr, delay_us)

    def _parse(self, link: Link, data: bytes, addr: tuple[str, int], delay_us: int) -> list[Received]:
        parser = link.parser
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input even when robust
            msgs = []
            parser.reset()
            self.counters.received += 1
            self.drop("bad_data", "Dropped undecodable MAVLink data")
        if parser.buf_len() > 0:  # a packet cut short: UDP does not continue it in the next datagram
            parser.reset()
            self.counters.received += 1
            self.drop("bad_data", "Dropped bad MAVLink data or CRC")
        valid: list[Received] = []
        for msg in msgs:
            self.counters.received += 1
            if msg.get_type() == "BAD_DATA":
                if getattr(msg, "reason", "") == "Invalid signature":
                    self.drop("bad_signature", "Dropped unsigned or badly signed packet")
                else:
                    self.drop("bad_data", "Dropped bad MAVLink data or CRC")
                continue
            if len(self.queue) + len(valid) >= MAX_INBOX:
                self.drop("overload", "Dropped datagrams over the input budget")
                continue
            valid.append(Received(link, msg, False, delay_us))
        if valid:
            valid[-1] = valid[-1]._replace(end=True)
            if link.endpoint.kind == "udpin":
                link.peer = addr  # answer the last sender of something valid (garbage cannot steal the link)
        return valid
