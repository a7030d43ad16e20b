#!/usr/bin/env python3
"""Benchmark the live bridge: telemetry-in to command-out latency, and lockstep SITL speed.

    python tools/bench_bridge.py [--samples N]

1. Latency. A benchmark vehicle (real pymavlink packets on a UDP socket on 127.0.0.1) plays an
   ArduPlane in GUIDED: HEARTBEAT at 1 Hz, ATTITUDE + VFR_HUD + LOCAL_POSITION_NED at 25 Hz along a
   straight leg, GPS_GLOBAL_ORIGIN/HOME_POSITION when asked. ``apf-mav fly`` runs as a real
   subprocess against it; the latency of each step is the wall time from sending a
   LOCAL_POSITION_NED to receiving the SET_ATTITUDE_TARGET stamped with its time. The same vehicle
   against a bare pymavlink echo (parse, answer at once) measured in the same run is the floor;
   the bridge's own share is the difference. Target: p99 under 1 ms.
2. ``apf-mav sitl paper-figure8 --lockstep``, the whole command (start-up included), as simulated
   seconds per wall second. Target: at least 30x real time.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402

from apf_mav.drivers.sitl import free_udp_port  # noqa: E402

ECHO = r"""
import socket, sys
from pymavlink.dialects.v20 import ardupilotmega as M
port = int(sys.argv[1])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", port))
mav = M.MAVLink(None, 1, 191); mav.robust_parsing = True
q = (1.0, 0.0, 0.0, 0.0)
while True:
    data, peer = s.recvfrom(65536)
    for m in mav.parse_buffer(data) or []:
        if m.get_type() == "LOCAL_POSITION_NED":
            s.sendto(mav.set_attitude_target_encode(m.time_boot_ms, 1, 1, 132, q, 0, 0, 0, 0.5).pack(mav), peer)
"""


def percentile(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100.0 * (len(xs) - 1))))]


class Vehicle:
    """The benchmark's ArduPlane stand-in: sends to ``port``, answers requests, times the commands."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", port)
        self.mav = M.MAVLink(None, 1, 1)
        self.mav.robust_parsing = True

    def send(self, *msgs: object) -> None:
        self.sock.sendto(b"".join(m.pack(self.mav) for m in msgs), self.dest)  # type: ignore[attr-defined]

    def heartbeat(self) -> object:
        return self.mav.heartbeat_encode(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                         M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128, 15, M.MAV_STATE_ACTIVE)  # fmt: skip

    def answer_requests(self, msgs: list[object]) -> None:
        for m in msgs:
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_REQUEST_MESSAGE:  # type: ignore[attr-defined]
                if int(m.param1) == 49:  # type: ignore[attr-defined]
                    self.send(self.mav.gps_global_origin_encode(-353632610, 1491652300, 584000, 0))
                elif int(m.param1) == 242:  # type: ignore[attr-defined]
                    self.send(self.mav.home_position_encode(-353632610, 1491652300, 584000, 0, 0, 0,
                                                            (1, 0, 0, 0), 0, 0, 0, 0))  # fmt: skip

    def recv(self, timeout_s: float) -> list[object]:
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        if not r:
            return []
        data, _ = self.sock.recvfrom(65536)
        return list(self.mav.parse_buffer(data) or [])

    def run(self, samples: int, warmup: int = 50) -> list[float]:
        """Fly a straight leg at 25 Hz (vehicle time); latency of every stamped command."""
        lat: list[float] = []
        t_ms = 0
        next_hb = 0.0
        pending: dict[int, float] = {}
        step = 0
        deadline = time.monotonic() + 60.0 + samples * 0.05
        while len(lat) < samples + warmup and time.monotonic() < deadline:
            now = time.monotonic()
            if now >= next_hb:
                self.send(self.heartbeat())
                next_hb = now + 0.2
            t_ms = step * 40
            x = -200.0 + 15.0 * step * 0.04
            self.send(self.mav.attitude_encode(t_ms, 0.0, 0.0, 0.0, 0, 0, 0),
                      self.mav.vfr_hud_encode(15.0, 15.0, 0, 50, 50.0, 0.0))  # fmt: skip
            pending[t_ms] = time.perf_counter()
            self.send(self.mav.local_position_ned_encode(t_ms, x, 0.0, -50.0, 15.0, 0.0, 0.0))
            step += 1
            end = time.monotonic() + 0.01
            while time.monotonic() < end:
                msgs = self.recv(max(0.0, end - time.monotonic()))
                t_rx = time.perf_counter()
                self.answer_requests(msgs)
                for m in msgs:
                    if m.get_type() == "SET_ATTITUDE_TARGET" and m.time_boot_ms in pending:  # type: ignore[attr-defined]
                        lat.append(t_rx - pending.pop(m.time_boot_ms))  # type: ignore[attr-defined]
        return lat[warmup:]




def measure(cmd: list[str], port: int, samples: int) -> list[float]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.8)  # let it bind
        return Vehicle(port).run(samples)
    finally:
        proc.terminate()
        proc.wait(timeout=5)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2000)
    args = ap.parse_args()

    port = free_udp_port()
    floor = measure([sys.executable, "-c", ECHO, str(port)], port, args.samples)
    port = free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        bridge = measure([sys.executable, "-m", "apf_mav.cli", "fly", "--connect", f"udpin:127.0.0.1:{port}",
                          "--mission", "paper-figure8", "--tlog", str(Path(tmp) / "b.tlog"), "--quiet"],
                         port, args.samples)  # fmt: skip
    for name, xs in (("pymavlink echo (floor)", floor), ("apf-mav fly", bridge)):
        print(f"{name:24s} n={len(xs)} p50 {percentile(xs, 50) * 1e3:.3f} ms  p99 {percentile(xs, 99) * 1e3:.3f} ms"
              f"  mean {statistics.fmean(xs) * 1e3:.3f} ms")  # fmt: skip
    p50 = percentile(bridge, 50) - percentile(floor, 50)
    p99 = percentile(bridge, 99) - percentile(floor, 99)
    print(
        f"bridge's own share: p50 {p50 * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms; "
        f"p99 ratio bridge/floor = {percentile(bridge, 99) / percentile(floor, 99):.2f} (target p99 < 1 ms)"
    )

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "apf_mav.cli", "sitl", "paper-figure8", "--lockstep", "--out", tmp,
                        "--quiet"], check=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))  # fmt: skip
        wall = time.perf_counter() - t0
        flown = json.loads((Path(tmp) / "summary.json").read_text())["flight_time_s"]
    print(
        f"apf-mav sitl paper-figure8 --lockstep: {flown:.1f} s simulated in {wall:.2f} s wall "
        f"= {flown / wall:.0f}x real time (target >= 30x)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
