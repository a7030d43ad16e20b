"""PX4 ULogs (``.ulg``) through pyulog, PX4's own reader (``pip install 'apf-mav[ulog]'``): the topics asked for."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import InputError


def read_ulog(path: str | Path, topics: Sequence[str], needed: Sequence[str], what: str) -> dict[str, Any]:
    """The first instance of each of ``topics`` in the ULog at ``path``: topic -> {field: array}; one
    :class:`InputError` line for a missing pyulog, an unreadable file, or a missing topic of ``needed`` (``what``
    needs them: "identify", "replay")."""
    try:
        from pyulog import ULog
    except ImportError:
        raise InputError(str(path), "a PX4 ULog needs pyulog: pip install 'apf-mav[ulog]'") from None
    try:
        ulog = ULog(str(path), list(topics))
    except Exception as exc:  # pyulog raises its own kinds for a broken file
        raise InputError(str(path), f"not a readable ULog: {exc}") from None
    data = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    missing = [t for t in needed if t not in data]
    if missing:
        raise InputError(str(path), f"no {', '.join(missing)} in the ULog: {what} needs {', '.join(needed)}")
    return data


def newest(topics: dict[str, Any], topic: str, t_us: Any) -> tuple[Any, Any]:
    """For each time of ``t_us`` (µs), the index of ``topic``'s newest sample at or before it, and whether there is
    one (none before its first sample, nor for a topic the log lacks)."""
    import numpy as np

    if topic not in topics:
        return np.zeros(len(t_us), dtype=int), np.zeros(len(t_us), dtype=bool)
    idx = np.searchsorted(topics[topic]["timestamp"], t_us, side="right") - 1
    return np.clip(idx, 0, None), idx >= 0
