"""Replay throughput against pymavlink's mavlogdump.py on the same generated 200,000-message tlog, in one run.

    python tools/bench_replay.py [--messages N] [--keep DIR] [--repeat K]

The log is written into a temporary directory (never committed) by
``tests/fixtures/logs/make_fixtures.py:write_own_tlog``: what ``apf-mav fly`` records, the vehicle's
ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT and VFR_HUD at 25 Hz, slower housekeeping, and the
companion's SET_ATTITUDE_TARGET at 25 Hz; about 85 % of the messages are ones replay must decode, so
this is replay's hard case (a ground station's log of ArduPilot is mostly messages replay skips).

Measured, best of ``--repeat``, messages per second of wall time:

* ``replay (cli)``: ``apf-mav replay LOG --mission log`` as a subprocess, start to finish (interpreter,
  imports, both passes, every guidance step, replay.csv and summary.json written);
* ``replay (api)``: :func:`apf_mav.drivers.replay.replay` in this process (reading and stepping only);
* ``mavlogdump.py LOG`` as a subprocess, output to /dev/null: pymavlink decoding and printing every message;
* ``mavlogdump.py --types ...`` with the types replay decodes, for reference.

The ratio printed is replay (cli) / mavlogdump.py (both subprocesses); the target is at least 2.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests" / "fixtures" / "logs"))

REPLAY_TYPES = "HEARTBEAT,ATTITUDE,LOCAL_POSITION_NED,GLOBAL_POSITION_INT,VFR_HUD,SET_ATTITUDE_TARGET"


def _mavlogdump() -> list[str]:
    found = shutil.which("mavlogdump.py") or str(Path(sys.executable).parent / "mavlogdump.py")
    if not Path(found).exists():
        sys.exit("bench_replay: mavlogdump.py not found (it comes with pymavlink)")
    return [sys.executable, found]


def _timed(cmd: list[str], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=REPO)
        dt = time.perf_counter() - t0
        if p.returncode != 0:
            sys.exit(f"bench_replay: {' '.join(cmd[:3])} failed: {p.stderr.strip()[-400:]}")
        best = min(best, dt)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--messages", type=int, default=200_000, help="messages in the generated log (default 200000)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each reader; the best counts (default 3)")
    ap.add_argument("--keep", type=Path, default=None, metavar="DIR", help="write the log and outputs here")
    args = ap.parse_args()

    import make_fixtures

    from apf_mav.drivers.replay import ReplayOptions, replay

    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep if args.keep is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        log = work / "bench.tlog"
        t0 = time.perf_counter()
        n = make_fixtures.write_own_tlog(log, n_messages=args.messages)
        size_mb = log.stat().st_size / 1e6
        print(f"generated {log.name}: {n} messages, {size_mb:.1f} MB in {time.perf_counter() - t0:.1f} s")

        cli = [sys.executable, "-m", "apf_mav.cli", "replay"]
        t_cli = _timed([*cli, str(log), "--mission", "log", "--out", str(work / "replay"), "--quiet"], args.repeat)
        t_api = float("inf")
        summary = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            result = replay(ReplayOptions(log, mission="log", progress=False))
            t_api = min(t_api, time.perf_counter() - t0)
            summary = result.summary
        assert summary is not None
        t_dump = _timed([*_mavlogdump(), str(log)], args.repeat)
        t_typed = _timed([*_mavlogdump(), "--types", REPLAY_TYPES, str(log)], args.repeat)

    c = summary["commands"]
    print(f"replay: {summary['steps']} guidance steps; replayed = flown (float32) "
          f"{c['exact_float32']['matches']}/{c['exact_float32']['of']}")  # fmt: skip
    rows = [("replay (cli, subprocess)", t_cli), ("replay (api, in process)", t_api),
            ("mavlogdump.py (subprocess)", t_dump), ("mavlogdump.py --types (subprocess)", t_typed)]  # fmt: skip
    for name, t in rows:
        print(f"  {name:36s} {t:6.2f} s  {n / t:10,.0f} messages/s")
    ratio = t_dump / t_cli
    print(f"ratio replay (cli) / mavlogdump.py: {ratio:.2f}x  (api: {t_dump / t_api:.2f}x; "
          f"vs --types: {t_typed / t_cli:.2f}x)  target >= 2x: {'met' if ratio >= 2 else 'NOT met'}")  # fmt: skip
    return 0 if ratio >= 2 else 1


if __name__ == "__main__":
    sys.exit(main())
