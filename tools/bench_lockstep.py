"""Lockstep speed: closed-loop steps per second against a bare pymavlink UDP ping-pong (the ceiling).

Both are measured in the same run, each between two processes on 127.0.0.1:

* **ceiling**: process A packs a TIMESYNC and sends it; process B parses it with pymavlink
  and answers with a packed SET_ATTITUDE_TARGET; A parses that and sends the next one.
* **lockstep**: ``sitl-plant --lockstep --airborne 100`` (no tlog, no truth file) against
  ``sitl_plant.lockstep.LockstepClient`` with a trivial controller (arm, GUIDED, then a
  constant 20 deg bank, 2 deg pitch, 40 % thrust every step).

Usage: ``PYTHONPATH=. python tools/bench_lockstep.py [--steps N] [--plant-args "--loss 0.2 --latency-ms 50"]``;
prints both rates and their ratio (the issue's target is at least 0.5). ``--plant-args`` adds flags to the plant
(faults; with ``--signing-key FILE`` the controller signs with the same key) and also times the plant without them.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import shlex
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def pong_server(port: int) -> None:
    """Process B of the ceiling: answer every TIMESYNC with a SET_ATTITUDE_TARGET, until 'quit'."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, 1, 1)
    mav.robust_parsing = True
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    q = [1.0, 0.0, 0.0, 0.0]
    while True:
        data, addr = sock.recvfrom(65535)
        if data == b"quit":
            return
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "TIMESYNC":
                out = mav.set_attitude_target_encode(msg.ts1 // 1_000_000, 255, 190, 132, q, 0, 0, 0, 0.4)
                sock.sendto(out.pack(mav), addr)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ceiling(steps: int) -> float:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    port = _free_port()
    server = subprocess.Popen([sys.executable, __file__, "--pong-server", str(port)], cwd=ROOT)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    mav = mavlink.MAVLink(None, 255, 190)
    mav.robust_parsing = True
    try:
        # wait until the server answers
        deadline = time.monotonic() + 10
        while True:
            sock.sendto(mav.timesync_encode(0, 0).pack(mav), ("127.0.0.1", port))
            if select.select([sock], [], [], 0.2)[0]:
                sock.recvfrom(65535)
                break
            if time.monotonic() > deadline:
                raise RuntimeError("pong server did not start")
        t0 = time.perf_counter()
        for k in range(steps):
            sock.sendto(mav.timesync_encode(0, k * 20_000_000).pack(mav), ("127.0.0.1", port))
            while True:
                data, _ = sock.recvfrom(65535)
                if any(m.get_type() == "SET_ATTITUDE_TARGET" for m in mav.parse_buffer(data) or []):
                    break
        rate = steps / (time.perf_counter() - t0)
        sock.sendto(b"quit", ("127.0.0.1", port))
        server.wait(timeout=10)
        return rate
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
        sock.close()


def lockstep(steps: int, extra: list[str] | None = None) -> float:
    from sitl_plant.lockstep import LockstepClient

    extra = extra or []
    key = None
    if "--signing-key" in extra:
        from apf_mav.mavlink.signing import load_signing_key

        key = load_signing_key(extra[extra.index("--signing-key") + 1])
    with LockstepClient(0, signing_key=key) as ctl:
        env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        cmd = [sys.executable, "-m", "sitl_plant.cli", "--lockstep", "--airborne", "100", "--quiet", "--master",
               f"udpout:127.0.0.1:{ctl.port}", *extra]  # fmt: skip
        plant = subprocess.Popen(cmd, cwd=ROOT, env=env)
        try:
            warmup = 50
            roll, pitch = math.radians(20.0), math.radians(2.0)
            t0 = 0.0
            for k in range(warmup + steps):
                if k == warmup:
                    t0 = time.perf_counter()
                step = ctl.next_step(timeout_s=10.0)
                if k == 0:
                    ctl.arm()
                    ctl.set_mode(15)
                ctl.reply_attitude(step, roll, pitch, 0.4)
            return steps / (time.perf_counter() - t0)
        finally:
            plant.terminate()
            try:
                plant.wait(timeout=5)
            except subprocess.TimeoutExpired:
                plant.kill()
                plant.wait()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5000, help="steps (round trips) to time, each (default 5000)")
    p.add_argument("--plant-args", default="", help='more sitl-plant flags, e.g. "--loss 0.2 --latency-ms 50"')
    p.add_argument("--pong-server", type=int, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.pong_server is not None:
        pong_server(args.pong_server)
        return 0
    ping = ceiling(args.steps)
    loop = lockstep(args.steps)
    print(f"bare pymavlink UDP ping-pong (ceiling): {ping:8.0f} round trips/s")
    print(f"sitl-plant lockstep, trivial controller: {loop:8.0f} steps/s ({loop * 0.02:.0f}x real time at 50 Hz)")
    print(f"ratio: {loop / ping:.2f} (target >= 0.50)")
    if args.plant_args:
        extra = shlex.split(args.plant_args)
        faulty = lockstep(args.steps, extra)
        print(f"sitl-plant lockstep with {args.plant_args}: {faulty:8.0f} steps/s ({faulty * 0.02:.1f}x real time at "
              f"50 Hz, {loop / faulty:.1f}x slower)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
