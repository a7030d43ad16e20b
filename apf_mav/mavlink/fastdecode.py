"""Whole MAVLink packets straight to typed records, at the speed of ``struct`` (for long logs).

:class:`FastDecoder` checks a packet's CRC (with the message's CRC extra) and unpacks its
payload with the message's own ``struct`` layout from the dialect (:meth:`Dialect.layout`),
exactly the bytes and the unpacking pymavlink uses, then builds the record with the same
decoder :func:`apf_mav.mavlink.messages.decode` applies to pymavlink's messages. Messages with
character fields are left to pymavlink's decoder. ``tests/test_replay.py`` checks that the
records equal pymavlink's on real logs.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Iterable
from typing import Any

from .dialect import ARDUPILOTMEGA, Dialect
from .messages import DECODERS, Record, decode

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD


class FastDecoder:
    """Decodes packets of the chosen ids (those :mod:`~apf_mav.mavlink.messages` has records for) into records.

    ``decode(packet)`` returns the record, or None when the CRC is wrong or the id is not one it decodes.
    """

    def __init__(self, ids: Iterable[int], dialect: Dialect = ARDUPILOTMEGA) -> None:
        self._dialect = dialect
        self._crc = dialect.crc16
        self._specs: dict[int, tuple[Any, ...]] = {}
        self.slow_ids: set[int] = set()
        for mid in ids:
            lay = dialect.layout(mid)
            if lay is None or lay.name not in DECODERS:
                continue
            if lay.has_char:
                self.slow_ids.add(mid)
                continue
            wire = namedtuple(lay.name.title().replace("_", ""), lay.fieldnames)  # type: ignore[misc]  # noqa: PYI024
            has_arrays = any(n != 1 for n in lay.lengths)
            self._specs[mid] = (wire._make, DECODERS[lay.name][1], lay.unpacker, lay.unpacker.size,
                                bytes([lay.crc_extra]), has_arrays, lay.lengths)  # fmt: skip

    def decode(self, pkt: bytes) -> Record | None:
        """``pkt``: one whole packet (magic to checksum, signature included)."""
        if pkt[0] == MAGIC_V2:
            hlen = 10
            mid = pkt[7] | (pkt[8] << 8) | (pkt[9] << 16)
            sig = 13 if pkt[2] & 1 else 0
            sysid, compid = pkt[5], pkt[6]
        else:
            hlen = 6
            mid = pkt[5]
            sig = 0
            sysid, compid = pkt[3], pkt[4]
        spec = self._specs.get(mid)
        if spec is None:
            if mid in self.slow_ids:
                msg = self._dialect.decode_packet(pkt)
                return decode(msg) if msg is not None else None
            return None
        make, conv, unpacker, size, crc_extra, has_arrays, lengths = spec
        end = len(pkt) - 2 - sig
        if self._crc(pkt[1:end] + crc_extra) != pkt[end] | (pkt[end + 1] << 8):
            return None
        payload = pkt[hlen:end]
        n = len(payload)
        if n < size:
            payload = payload + bytes(size - n)  # MAVLink 2 drops trailing zero bytes
        elif n > size:
            payload = payload[:size]
        t = unpacker.unpack(payload)
        if has_arrays:
            vals: list[Any] = []
            k = 0
            for ln in lengths:
                vals.append(t[k] if ln == 1 else list(t[k : k + ln]))
                k += ln
            t = vals
        return conv(make(t), sysid, compid)
