"""Helpers shared by the plant's end-to-end tests: start ``sitl-plant`` as a real subprocess, bounded in time.

Imported by ``tests/test_plant_*.py`` (pytest puts ``tests/`` on ``sys.path``); not a conftest.
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from apf_mav.drivers.sitl import free_udp_port  # one helper for a free loopback port

ROOT = Path(__file__).resolve().parent.parent

__all__ = ["free_udp_port", "gcs_upload", "mavutil_link", "plant", "plant_env", "pymavlink_mavutil"]


def plant_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@contextlib.contextmanager
def plant(*args: str, port: int, quiet: bool = True) -> Iterator[subprocess.Popen[bytes]]:
    """``python -m sitl_plant.cli --master udpout:127.0.0.1:PORT [--quiet] ARGS``, killed on exit."""
    cmd = [sys.executable, "-m", "sitl_plant.cli", "--master", f"udpout:127.0.0.1:{port}", *(["--quiet"] * quiet),
           *args]  # fmt: skip
    proc = subprocess.Popen(cmd, env=plant_env(), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def pymavlink_mavutil():  # type: ignore[no-untyped-def]
    """pymavlink's mavutil (MAVLink 2, ardupilotmega): the tests' third-party ground station and log reader."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    mavutil.set_dialect("ardupilotmega")
    return mavutil


def mavutil_link(port: int):  # type: ignore[no-untyped-def]
    """A pymavlink ``udpin:127.0.0.1:PORT`` connection as a ground station (255/190), MAVLink 2."""
    return pymavlink_mavutil().mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)


def answer_until_exit(ctl: Any, proc: subprocess.Popen[bytes], wall_s: float = 10.0) -> int:
    """Keep answering repeated lockstep markers (a lost last reply) until the plant exits; its exit status."""
    end = time.monotonic() + wall_s
    while proc.poll() is None and time.monotonic() < end:
        with contextlib.suppress(TimeoutError):
            ctl.next_step(timeout_s=0.05)
    return proc.wait(timeout=5)


def summary_counts(stderr: str) -> dict[str, int]:
    """The numbers of the plant's exit summary line: ``{"out": 1234, "out lost": 12, "bad signature": 0, ...}``."""
    line = next(x for x in stderr.splitlines() if " steps, " in x)
    counts = {"steps": int(line.split("sitl-plant: ")[1].split(" steps")[0])}
    for section in ("out", "in"):
        m = re.search(rf"\b{section} (\d+) datagrams? \(lost (\d+), blackout (\d+)", line) or re.search(
            rf"\b{section} (\d+) \(lost (\d+), blackout (\d+)", line)  # fmt: skip
        if m:
            counts[section], counts[f"{section} lost"], counts[f"{section} blackout"] = map(int, m.groups())
    for name in ("received", "bad data", "wrong target", "invalid setpoint", "stale lockstep", "bad signature",
                 "overload"):  # fmt: skip
        m = re.search(rf"{name} (\d+)", line)
        if m:
            counts[name] = int(m.group(1))
    return counts


def gcs_upload(link: Any, count: int, send_item: Callable[[int], None], mission_type: int = 0,
               texts: list[str] | None = None, wall_s: float = 10.0) -> Any:  # fmt: skip
    """A ground station's side of a mission (or fence) upload over pymavlink ``link``: MISSION_COUNT, each
    request answered with ``send_item(seq)``; the vehicle's MISSION_ACK (None if none came), its STATUSTEXTs on
    the way into ``texts``."""
    link.mav.mission_count_send(1, 1, count, mission_type)
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        msg = link.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "STATUSTEXT"],
                              blocking=True, timeout=1)  # fmt: skip
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            if texts is not None:
                texts.append(msg.text)
        elif getattr(msg, "mission_type", 0) != mission_type:
            continue
        elif msg.get_type() == "MISSION_ACK":
            return msg
        else:
            send_item(msg.seq)
    return None


def mavproxy_script() -> Path:
    """MAVProxy's script beside this Python, or the test is skipped saying why."""
    tool = Path(sys.executable).parent / "mavproxy.py"
    if not tool.exists():
        pytest.skip(f"MAVProxy is not installed beside {sys.executable} (pip install MAVProxy: a test extra)")
    return tool
