"""Reading people's files: one reader, one error style.

Every failure is one :class:`~apf_mav.errors.InputError` line that names the file (or the
option it came from, ``what``) and what is wrong: ``FILE: no such file``, ``FILE: is a
directory, not a file``, ``FILE: cannot read: <reason>``, ``FILE: empty file``, ``FILE: not
UTF-8 text ...``, ``FILE: malformed TOML: ...``, ``FILE: malformed JSON: ... at line L column C``.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..errors import InputError


def _where(path: Path, what: str | None) -> tuple[str, str]:
    """(where, suffix): the error names ``what`` and adds the path, or names the path itself."""
    return (what, f": {path}") if what else (str(path), "")


@contextmanager
def _reading(path: Path, what: str | None) -> Iterator[None]:
    """Turn the OS's errors while reading ``path`` into one line."""
    where, tail = _where(path, what)
    try:
        yield
    except FileNotFoundError:
        raise InputError(where, f"no such file{tail}") from None
    except IsADirectoryError:
        raise InputError(where, f"is a directory, not a file{tail}") from None
    except OSError as exc:
        raise InputError(where, f"cannot read{tail}: {exc.strerror}") from None


def read_bytes(path: str | Path, *, what: str | None = None, empty_ok: bool = False, limit: int | None = None) -> bytes:
    """The file's bytes (the first ``limit`` of them); ``what`` (an option, ``--signing-key``) names it in errors."""
    p = Path(path)
    with _reading(p, what):
        if limit is None:
            data = p.read_bytes()
        else:
            with open(p, "rb") as fh:
                data = fh.read(limit)
    if not data and not empty_ok:
        where, tail = _where(p, what)
        raise InputError(where, f"empty file{tail}")
    return data


def read_text(path: str | Path, *, what: str | None = None) -> str:
    """The file as UTF-8 text (an empty file is empty text)."""
    p = Path(path)
    data = read_bytes(p, what=what, empty_ok=True)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        where, tail = _where(p, what)
        raise InputError(where, f"not UTF-8 text{tail}: {exc.reason} at byte {exc.start}") from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as a dict."""
    p = Path(path)
    try:
        return tomllib.loads(read_text(p))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(p), f"malformed TOML: {exc}") from None


def load_json(path: str | Path) -> Any:
    """A JSON file's value."""
    p = Path(path)
    text = read_text(p)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(str(p), f"malformed JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None


def write_json(path: Path, value: Any) -> None:
    """``value`` as indented JSON (a summary), ending with a newline."""
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(value, fh, indent=2)
        fh.write("\n")
