"""MAVLink telemetry logs (``.tlog``): reading them fast and damaged, writing them.

A tlog is a sequence of records, each an 8-byte big-endian microsecond Unix time and one raw
MAVLink 1 or 2 packet (what MAVProxy, QGroundControl, pymavlink and ``apf-mav fly`` write).

Reading
    :func:`index_tlog` frames the records itself: it reads the message id from the packet
    header and keeps only the ids asked for, so a log is read at the speed of its framing, not
    of pymavlink's full decode; :func:`iter_index` decodes the kept packets into the edge's
    typed records (:class:`apf_mav.mavlink.fastdecode.FastDecoder`: the same ``struct``
    unpacking of the same bytes and the same CRC check as pymavlink).

Damage
    A record is accepted when its packet starts with a MAVLink magic byte, its length fits
    the file, its time is within a day of the previous good record, and the record after it
    looks like a record too (or the file ends there). Otherwise the reader moves on one byte
    at a time until records line up again; the bytes passed over are counted
    (``bytes_skipped``, ``resyncs``). A decoded packet with a bad CRC is dropped and counted
    (``crc_errors``); a packet cut short by the end of the file is counted as ``truncated``.
    Packets that are skipped by id are framed and counted but not checksummed.

:func:`log_format` tells a tlog from a DataFlash log (:mod:`apf_mav.formats.dataflash`) by its first bytes.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from ..errors import InputError
from .files import read_bytes

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
DATAFLASH_HEAD = b"\xa3\x95"
_MAX_STEP_US = 86_400 * 1_000_000  # a record more than a day away from the last good one is not a record
_MIN_UNIX_US = 946_684_800 * 1_000_000  # 2000-01-01: the first record's time must look like a date
_MAX_UNIX_US = 4_102_444_800 * 1_000_000  # 2100-01-01



@dataclass
class ReadStats:
    """What a log reader saw: records by message id, and what it had to skip."""

    path: str
    bytes_total: int = 0
    records: int = 0
    decoded: int = 0
    counts_by_id: dict[int, int] = field(default_factory=dict)
    counts_by_name: dict[str, int] = field(default_factory=dict)  # DataFlash: by type name
    bytes_skipped: int = 0
    resyncs: int = 0
    crc_errors: int = 0
    truncated: bool = False
    first_unix_s: float | None = None
    last_unix_s: float | None = None

    def message_counts(self) -> dict[str, int]:
        """Counts by message name (tlog ids resolved with the ardupilotmega dialect)."""
        if self.counts_by_name:
            return dict(sorted(self.counts_by_name.items()))
        from ..mavlink.dialect import ARDUPILOTMEGA

        names = ARDUPILOTMEGA.message_names
        out: dict[str, int] = {}
        for mid, n in self.counts_by_id.items():
            name = names.get(mid, f"UNKNOWN_{mid}")
            out[name] = out.get(name, 0) + n
        return dict(sorted(out.items()))

    def skipped(self) -> dict[str, Any]:
        return {"bytes_skipped": self.bytes_skipped, "resyncs": self.resyncs, "crc_errors": self.crc_errors,
                "truncated_tail": self.truncated}  # fmt: skip


def _packet_len(buf: bytes, p: int) -> int:
    """Length of the packet at ``buf[p]`` (after the 8-byte time), or 0 if it is no packet start."""
    magic = buf[p]
    if magic == MAGIC_V2:
        flags = buf[p + 2]
        if flags & ~1:
            return 0
        return 12 + buf[p + 1] + (13 if flags & 1 else 0)
    if magic == MAGIC_V1:
        return 8 + buf[p + 1]
    return 0


@dataclass
class TlogIndex:
    """Where the records of some message ids are in a tlog's bytes (parallel lists, in log order)."""

    buf: bytes
    us: list[int]  # record time, Unix microseconds
    start: list[int]  # packet start (after the time)
    end: list[int]  # packet end
    mid: list[int]  # message id


def index_tlog(
    path: str | Path,
    ids: Iterable[int],
    stats: ReadStats | None = None,
    progress: Callable[[int], None] | None = None,
    progress_every: int = 8192,
) -> TlogIndex:
    """Frame every record of a tlog (counted in ``stats``) and index those of the ids in ``ids``.

    Raises :class:`InputError` for a file that is missing, empty or holds no tlog record.
    """
    path = Path(path)
    buf = read_bytes(path)
    st = stats if stats is not None else ReadStats(str(path))
    st.bytes_total = len(buf)
    wanted = set(ids)
    idx = TlogIndex(buf, [], [], [], [])
    i_us, i_start, i_end, i_mid = idx.us.append, idx.start.append, idx.end.append, idx.mid.append
    counts = st.counts_by_id
    n = len(buf)
    from_bytes = int.from_bytes
    p = 0
    last_us: int | None = None
    first_us: int | None = None
    next_progress = progress_every
    records = 0
    known: tuple[int, int] | None = None  # (us, plen) of the record at p, when the look-ahead already framed it
    while p + 9 <= n:
        # --- is there a record at p?
        if known is not None:
            us, plen = known
            ok = True
        else:
            us = from_bytes(buf[p : p + 8], "big")
            plen = _packet_len(buf, p + 8) if p + 10 <= n else 0
            ok = plen > 0 and (
                (last_us is None and _MIN_UNIX_US <= us <= _MAX_UNIX_US)
                or (last_us is not None and abs(us - last_us) <= _MAX_STEP_US)
            )
        known = None
        end = p + 8 + plen
        if ok and end > n:
            if _resync(buf, p + 1, last_us) < 0:  # a packet cut by the end of the file
                st.truncated = True
                st.bytes_skipped += n - p
                break
            ok = False
        if ok and end + 10 <= n:  # the next record must line up too (catches a damaged length byte)
            nus = from_bytes(buf[end : end + 8], "big")
            nplen = _packet_len(buf, end + 8)
            if nplen > 0 and abs(nus - us) <= _MAX_STEP_US:
                known = (nus, nplen)
            else:
                ok = False
        if not ok:
            q = _resync(buf, p + 1, last_us)
            st.resyncs += 1
            if q < 0:
                st.bytes_skipped += n - p
                if last_us is not None and n - p < 280:
                    st.truncated = True
                break
            st.bytes_skipped += q - p
            p = q
            continue
        # --- a record
        last_us = us
        records += 1
        if first_us is None:
            first_us = us
        s8 = p + 8
        mid = buf[s8 + 7] | (buf[s8 + 8] << 8) | (buf[s8 + 9] << 16) if buf[s8] == MAGIC_V2 else buf[s8 + 5]
        counts[mid] = counts.get(mid, 0) + 1
        if mid in wanted:
            i_us(us)
            i_start(s8)
            i_end(end)
            i_mid(mid)
        p = end
        if progress is not None and records >= next_progress:
            next_progress += progress_every
            progress(p)
    st.records += records
    if first_us is not None:
        st.first_unix_s = first_us * 1e-6
    if last_us is not None:
        st.last_unix_s = last_us * 1e-6
    if progress is not None:
        progress(n)
    if records == 0:
        raise InputError(str(path), f"not a MAVLink telemetry log: no tlog record in its {n} bytes")
    return idx


def iter_index(
    idx: TlogIndex,
    ids: Iterable[int],
    stats: ReadStats | None = None,
    progress: Callable[[int], None] | None = None,
    progress_every: int = 4096,
) -> Iterator[tuple[float, Any]]:
    """Yield ``(unix_time_s, record)`` for the indexed packets of ``ids`` (:mod:`apf_mav.mavlink.messages`
    records); bad CRCs are counted and dropped.

    ``progress(byte_offset)`` is called every ``progress_every`` records.
    """
    from ..mavlink.fastdecode import FastDecoder

    wanted = set(ids)
    decode = FastDecoder(wanted).decode
    buf = idx.buf
    k = 0
    for us, a, b, mid in zip(idx.us, idx.start, idx.end, idx.mid):
        if progress is not None:
            k += 1
            if k % progress_every == 0:
                progress(b)
        if mid not in wanted:
            continue
        msg = decode(buf[a:b])
        if msg is None:
            if stats is not None:
                stats.crc_errors += 1
            continue
        if stats is not None:
            stats.decoded += 1
        yield us * 1e-6, msg


def _resync(buf: bytes, start: int, last_us: int | None) -> int:
    """The next offset >= ``start`` where two records line up (or one that ends the file); -1 if none."""
    n = len(buf)
    from_bytes = int.from_bytes
    p = start
    while True:
        # candidates: a magic byte 8 bytes on
        i2 = buf.find(b"\xfd", p + 8)
        i1 = buf.find(b"\xfe", p + 8)
        cands = [i for i in (i1, i2) if i >= 0]
        if not cands:
            return -1
        m = min(cands)
        q = m - 8
        p = q + 1
        if m + 2 >= n:
            return -1
        us = from_bytes(buf[q : q + 8], "big")
        if last_us is not None and abs(us - last_us) > _MAX_STEP_US:
            continue
        if last_us is None and not _MIN_UNIX_US <= us <= _MAX_UNIX_US:
            continue
        plen = _packet_len(buf, m)
        end = m + plen
        if plen == 0 or end > n:
            continue
        if end == n:
            return q
        if end + 10 > n:
            continue
        nus = from_bytes(buf[end : end + 8], "big")
        if _packet_len(buf, end + 8) > 0 and abs(nus - us) <= _MAX_STEP_US:
            return q


def log_format(path: str | Path) -> str:
    """``"tlog"``, ``"dataflash"`` or ``"ulog"`` (PX4), from the file's first bytes (not its name)."""
    path = Path(path)
    head = read_bytes(path, limit=16)
    if head.startswith(DATAFLASH_HEAD):
        return "dataflash"
    if head.startswith(b"ULog"):
        return "ulog"
    if head.startswith(b"FMT,") or head.startswith(b"FMT, "):
        raise InputError(str(path), "a DataFlash text log (.log): convert it to .bin, or replay the .bin")
    return "tlog"




class TlogWriter:
    """A telemetry log being written: each record an 8-byte big-endian microsecond Unix time, then the packet."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self._fh: BinaryIO = open(path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise InputError(str(path), f"cannot write: {exc.strerror}") from None

    def write(self, packet: bytes, t_unix_s: float | None = None) -> None:
        usec = int((time.time() if t_unix_s is None else t_unix_s) * 1e6)
        self._fh.write(struct.pack(">Q", usec) + packet)

    def close(self) -> None:
        self._fh.close()
