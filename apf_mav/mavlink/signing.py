"""MAVLink 2 signing keys: the file people keep them in.

The secret itself is used by :class:`apf_mav.mavlink.dialect.Codec`; it never appears in
messages, logs or output.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from ..errors import InputError
from ..formats.files import read_bytes


def load_signing_key(path: str | Path, what: str = "--signing-key") -> bytes:
    """A MAVLink 2 signing secret (32 bytes) from a file.

    The file holds the 32 raw bytes (binary: not all printable), or 64 hex digits, or a passphrase
    (any other text, stripped), which is hashed with SHA-256 to 32 bytes as MAVProxy's
    ``signing setup`` and QGroundControl do.
    """
    p = Path(path)
    raw = read_bytes(p, what=what, empty_ok=True)
    printable = all(32 <= b < 127 or b in (9, 10, 13) for b in raw)
    if len(raw) == 32 and not printable:  # random key bytes; a 32-character text is a passphrase
        return raw
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise InputError(what, f"{p}: not 32 raw bytes, hex or a text passphrase") from None
    if not text:
        raise InputError(what, f"{p} is empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()
