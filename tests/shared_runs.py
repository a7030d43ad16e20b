"""Module fixtures built once per test run, whichever test process asks first (see :func:`shared_run`)."""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest


def shared_run(tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], None]) -> Path:
    """A folder ``build`` fills once per test run, for a module fixture whose tests only read it.

    With ``--dist worksteal`` the tests of one module may run in several processes, and a module fixture then runs
    in each of them: the fleet swap's two SITL runs ran twice in one measured run (6 s of CPU each time). The first
    process to ask builds the folder under the run's shared base temp directory, holding a lock; the others wait
    for it and read what it built. A build that fails leaves nothing for the others: they try again, and fail alike.
    """
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # the workers' common parent
    out = root / f"shared-{name}"
    with open(root / f"shared-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not (out / ".built").exists():
                shutil.rmtree(out, ignore_errors=True)
                out.mkdir(parents=True)
                build(out)
                (out / ".built").touch()
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return out
