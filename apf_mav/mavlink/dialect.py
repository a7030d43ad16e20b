"""The MAVLink dialect: the one module of apf-mav and sitl-plant that imports pymavlink.

Everything else reaches MAVLink through the explicit :class:`Dialect` object defined here
(:data:`ARDUPILOTMEGA`, MAVLink 2, a superset of ``common``), never through environment
variables or ``mavutil``:

* :class:`Codec`: one sender's encoder (sequence numbers, MAVLink 2 signing) and its parsers,
  whose signature check runs in the MAVLink C library's order (:class:`Codec.new_parser`);
* :meth:`Dialect.layout`: a message's wire layout (field names, struct, CRC extra), for the
  fast log decoder (:mod:`apf_mav.mavlink.fastdecode`);
* :func:`open_dataflash`: pymavlink's DataFlash reader.

pymavlink itself is imported on first use (``Dialect.module``), so ``apf-mav --help`` and
``apf-mav sim`` never load it. The plant's telemetry builders encode through a codec's ``mav``
(pymavlink's generated ``<message>_encode`` functions) and read enum values from
``Dialect.module``; the guidance side never sees a pymavlink message: :mod:`apf_mav.mavlink.messages`
turns them into typed records.
"""

from __future__ import annotations

import hashlib
import importlib
import struct
import time
from collections.abc import Callable
from functools import cached_property
from pathlib import Path
from typing import Any, NamedTuple

SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z: MAVLink 2 signing timestamps count 10 us from here
SIGNING_MAX_AGE_10US = 6_000_000  # a new signed stream may start at most 60 s behind our signing clock
MAX_SIGNING_STREAMS = 64
IFLAG_SIGNED = 0x01


def signing_clock_10us() -> int:
    """Now as a MAVLink 2 signing timestamp: 10 us units since 2015-01-01 UTC."""
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)


class MessageLayout(NamedTuple):
    """How one message id sits on the wire (for decoding packets without pymavlink's message objects)."""

    msg_id: int
    name: str
    fieldnames: tuple[str, ...]  # wire order
    lengths: tuple[int, ...]  # array length per field (1 for scalars)
    unpacker: struct.Struct
    crc_extra: int
    has_char: bool  # character fields: left to pymavlink's own decoder


class Dialect:
    """One MAVLink 2 dialect of pymavlink's generated code, chosen by name, loaded on first use."""

    def __init__(self, name: str) -> None:
        self.name = name

    @cached_property
    def module(self) -> Any:
        """pymavlink's generated module (message classes, ``MAV_*`` enums)."""
        return importlib.import_module(f"pymavlink.dialects.v20.{self.name}")

    @cached_property
    def message_names(self) -> dict[int, str]:
        return {int(mid): cls.msgname for mid, cls in self.module.mavlink_map.items()}

    def layout(self, msg_id: int) -> MessageLayout | None:
        cls = self.module.mavlink_map.get(msg_id)
        if cls is None:
            return None
        return MessageLayout(msg_id, cls.msgname, tuple(cls.ordered_fieldnames), tuple(cls.lengths), cls.unpacker,
                             cls.crc_extra, any(t == "char" for t in cls.fieldtypes))  # fmt: skip

    @cached_property
    def crc16(self) -> Callable[[bytes], int]:
        """MAVLink's checksum (CRC-16/MCRF4XX) of ``bytes``: fastcrc's (a pymavlink dependency) or pymavlink's."""
        try:
            import fastcrc

            return fastcrc.crc16.mcrf4xx  # type: ignore[no-any-return]
        except ImportError:  # pragma: no cover
            x25 = self.module.x25crc
            return lambda data: x25(data).crc  # type: ignore[no-any-return]

    def codec(self, system: int = 1, component: int = 1, *, signing_key: bytes | None = None,
              link_id: int = 0) -> Codec:  # fmt: skip
        return Codec(self, system, component, signing_key=signing_key, link_id=link_id)

    @cached_property
    def _decoder(self) -> Any:
        mav = self.module.MAVLink(None)
        mav.robust_parsing = True
        return mav

    def decode_packet(self, packet: bytes) -> Any:
        """One whole packet decoded by pymavlink (None when it is damaged); no signature check."""
        try:
            return self._decoder.decode(bytearray(packet))
        except Exception:  # pymavlink raises MAVError and struct errors for a damaged packet
            return None


ARDUPILOTMEGA = Dialect("ardupilotmega")


class Codec:
    """Encoder and parsers for one MAVLink 2 sender (system, component).

    ``mav`` is pymavlink's encoder: ``codec.mav.heartbeat_encode(...)`` builds a message and
    :meth:`pack` turns it into bytes (signed with a key, sequence number advanced, as every
    autopilot does). :attr:`parser` (or another from :meth:`new_parser`, sharing the signing
    state) parses received bytes; with a key, unsigned and badly signed packets come out as
    ``BAD_DATA`` with reason ``"Invalid signature"``. The signature is checked before the
    stream's timestamp is recorded (the MAVLink C library's order; pymavlink 2.4 records it
    first, so one forged packet with a far-future timestamp would lock the real sender out),
    a replay (timestamp not above the stream's last) and a new stream starting more than 60 s
    behind the signing clock are refused, and at most 64 streams are kept.
    """

    def __init__(self, dialect: Dialect, system: int, component: int, *, signing_key: bytes | None = None,
                 link_id: int = 0) -> None:  # fmt: skip
        self.dialect = dialect
        self.mav = dialect.module.MAVLink(None, system, component)
        self.mav.robust_parsing = True
        self.signed = signing_key is not None
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("a MAVLink 2 signing secret is 32 bytes")
            sg = self.mav.signing
            sg.secret_key = bytes(signing_key)
            sg.sign_outgoing = True
            sg.link_id = link_id
            sg.timestamp = signing_clock_10us()
        self.parser = self.new_parser()

    @property
    def system(self) -> int:
        return int(self.mav.srcSystem)

    @system.setter
    def system(self, value: int) -> None:
        self.mav.srcSystem = value

    def new_parser(self) -> Any:
        """A parser for received bytes that shares this codec's signing state (replays across links refused)."""
        parser = _parser_class(self.dialect)(None, 0, 0)
        parser.robust_parsing = True
        parser.signing = self.mav.signing
        return parser

    def pack(self, msg: Any) -> bytes:
        """``msg`` as bytes: signed (the timestamp never goes back), sequence number advanced."""
        if self.signed:
            sg = self.mav.signing
            sg.timestamp = max(sg.timestamp, signing_clock_10us())
        buf: bytes = msg.pack(self.mav)
        # pack() alone leaves the sequence number alone (MAVLink.send() advances it): peers count
        # link loss from the sequence, so advance it here
        self.mav.seq = (self.mav.seq + 1) % 256
        self.mav.total_packets_sent += 1
        return buf

    def resign(self, data: bytes) -> bytes:
        """The signed packets of ``data`` signed afresh (a timestamp newer than anything sent so far)."""
        sg = self.mav.signing
        assert sg.secret_key is not None
        sg.timestamp = max(sg.timestamp, signing_clock_10us())
        out = bytearray()
        i, n = 0, len(data)
        while i + 10 <= n and data[i] == 0xFD and data[i + 2] & IFLAG_SIGNED:
            end = i + 12 + data[i + 1] + 13
            head = bytes(data[i : end - 13]) + struct.pack("<BQ", sg.link_id, sg.timestamp)[:7]
            sg.timestamp += 1
            out += head + hashlib.sha256(sg.secret_key + head).digest()[:6]
            i = end
        return bytes(out + data[i:])


_PARSERS: dict[str, type] = {}


def _parser_class(dialect: Dialect) -> type:
    cls = _PARSERS.get(dialect.name)
    if cls is None:
        module = dialect.module

        class Parser(module.MAVLink):  # type: ignore[misc, name-defined]
            """pymavlink's parser with the signature checked in the MAVLink C library's order (see :class:`Codec`)."""

            def reset(self) -> None:
                """Forget a partial packet: each UDP datagram is parsed on its own."""
                self.buf = bytearray()
                self.buf_index = 0
                self.expected_length = module.HEADER_LEN_V1 + 2
                self.have_prefix_error = False

            def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
                sg = self.signing
                assert sg.secret_key is not None
                if hashlib.sha256(sg.secret_key + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
                    return False
                tlow, thigh = struct.unpack("<IH", msgbuf[-12:-6])
                timestamp = tlow | (thigh << 32)
                stream = (msgbuf[-13], srcSystem, srcComponent)
                last = sg.stream_timestamps.get(stream)
                if last is not None:
                    if timestamp <= last:
                        return False
                elif (timestamp + SIGNING_MAX_AGE_10US < sg.timestamp
                      or len(sg.stream_timestamps) >= MAX_SIGNING_STREAMS):  # fmt: skip
                    return False
                sg.stream_timestamps[stream] = timestamp
                sg.timestamp = max(sg.timestamp, timestamp)
                return True

        cls = _PARSERS[dialect.name] = Parser
    return cls


def open_dataflash(path: str | Path) -> Any:
    """pymavlink's DataFlash reader (scaled fields: degrees, metres) over ``path``; it raises for a non-log."""
    from pymavlink import DFReader

    return DFReader.DFReader_binary(str(path), zero_time_base=True)
