"""ArduPilot DataFlash logs (``.bin``): pymavlink's DFReader through the edge, only the types asked for."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..mavlink.dialect import open_dataflash
from .tlog import ReadStats


def read_dataflash(
    path: str | Path,
    types: Iterable[str],
    stats: ReadStats | None = None,
    progress: Callable[[int], None] | None = None,
) -> Iterator[Any]:
    """Yield the DataFlash messages of ``types`` in log order (pymavlink DFReader, scaled fields).

    Damage is DFReader's to skip; whatever it cannot read ends the log there (counted as truncated).
    """
    path = Path(path)
    st = stats if stats is not None else ReadStats(str(path))
    try:
        st.bytes_total = path.stat().st_size
    except OSError:
        raise InputError(str(path), "no such file") from None
    try:
        reader = open_dataflash(path)
    except Exception as exc:  # DFReader raises many kinds for a file that is not DataFlash
        raise InputError(str(path), f"not a readable DataFlash log ({type(exc).__name__}: {exc})") from None
    wanted = list(types)
    counts = st.counts_by_name
    k = 0
    while True:
        try:
            msg = reader.recv_msg()
        except Exception:  # a damaged block DFReader cannot step over
            st.truncated = True
            break
        if msg is None:
            break
        kind = msg.get_type()
        counts[kind] = counts.get(kind, 0) + 1
        st.records += 1
        k += 1
        if progress is not None and k % 4096 == 0:
            progress(int(getattr(reader, "offset", 0)))
        if kind in wanted:
            st.decoded += 1
            yield msg
    remaining = getattr(reader, "remaining", 0)
    if isinstance(remaining, int) and remaining > 0:
        st.bytes_skipped += remaining
    if progress is not None:
        progress(st.bytes_total)
    if st.records == 0:
        raise InputError(str(path), "not a DataFlash log: no message could be read")


def ctun_throttle(ctun: Any) -> float | None:
    """CTUN's throttle out as a fraction 0..1 (``ThO``; ``ThrOut`` in older logs), None where the log has neither."""
    thr = getattr(ctun, "ThO", getattr(ctun, "ThrOut", None))
    return thr / 100.0 if thr is not None else None
