"""One vehicle's bridge process of ``apf-mav sitl FLEET --bridges process`` (issue 14).

    python -m apf_mav.drivers.fleet_bridge FLEET.pickle VEHICLE PORT OUT_DIR

Flies vehicle VEHICLE of the fleet (written by :mod:`apf_mav.drivers.fleet_sitl`) on ``udpin:127.0.0.1:PORT``
with the session configuration the one-process layout gives it, writes ``OUT_DIR/flight.tlog`` and, once its
flight is over, ``OUT_DIR/bridge.json`` (exit code, reason, the commands' history); then goes on answering the
plant's step markers idle until it is stopped (SIGTERM), so the rest of the fleet flies on.
"""

from __future__ import annotations

import json
import pickle
import signal
import sys
from pathlib import Path
from types import FrameType

from .bridge import Bridge
from .fleet_sitl import session_config
from .session import FlightSession


def _stop(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(0)


def main(argv: list[str]) -> int:
    spec, name, port, out = argv
    fleet = pickle.loads(Path(spec).read_bytes())
    (vehicle,) = [v for v in fleet.vehicles if v.name == name]
    url = f"udpin:127.0.0.1:{int(port)}"
    session = FlightSession(session_config(fleet, vehicle, url))
    out_dir = Path(out)
    bridge = Bridge(url, [session], tlog_path=out_dir / "flight.tlog", status=False)
    bridge.linger = True
    written = False

    def report() -> bool:
        nonlocal written
        if session.result is not None and not written:
            r = session.result
            data = {"exit_code": r.exit_code, "reason": r.reason,
                    "history": [(t, wp, list(cmd)) for t, wp, cmd in session.history]}  # fmt: skip
            tmp = out_dir / "bridge.json.tmp"
            tmp.write_text(json.dumps(data), encoding="utf-8")
            tmp.replace(out_dir / "bridge.json")
            written = True
        return False

    signal.signal(signal.SIGTERM, _stop)
    bridge.run(until=report)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
