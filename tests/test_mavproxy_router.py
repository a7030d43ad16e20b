"""MAVProxy, the router users put between the bridge and the autopilot: its tlog of three sessions, replayed.

A real ``sitl-plant`` subprocess, MAVProxy as a subprocess, UDP on 127.0.0.1.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from conftest_plant import free_udp_port, mavproxy_script, plant


def test_a_router_tlog_of_three_bridge_sessions_replays_every_command(tmp_path) -> None:
    """Issue 13: MAVProxy as the router, logging everything; three `apf-mav fly --upload` sessions one after the
    other (a .plan with a fence, one without, the first again), each engaging GUIDED from LOITER. Replay of
    MAVProxy's tlog starts each session afresh with the mission and fence in force then: every command of
    every session rebuilt bit for bit (it was 745 of 3081), but for a command predicted across a telemetry gap from
    a fix still on its way to the bridge; the bridge's own logs, all of them."""
    import json

    tool = mavproxy_script()
    fixtures = Path(__file__).parent / "fixtures"
    plans = []
    for k, (src, reverse) in enumerate(((fixtures / "fences" / "figure8-fence.plan", False),
                                        (fixtures / "missions" / "figure8.plan", True))):  # fmt: skip
        data = json.loads(src.read_text())
        items = [it for it in data["mission"]["items"] if it["command"] != 22]  # engage at once: no NAV_TAKEOFF
        data["mission"]["items"] = items[::-1] if reverse else items
        plans.append(tmp_path / f"plan{k}.plan")
        plans[-1].write_text(json.dumps(data))
    plans.append(plans[0])
    master, out = free_udp_port(), free_udp_port()
    sent = []
    with plant("--airborne", "60", "--speedup", "4", "--duration", "600", port=master):
        proxy = subprocess.Popen([sys.executable, str(tool), f"--master=udpin:127.0.0.1:{master}",
                                  f"--out=udp:127.0.0.1:{out}", "--non-interactive", "--daemon",
                                  "--logfile", str(tmp_path / "router.tlog")],
                                 cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        try:
            for k, plan in enumerate(plans):
                time.sleep(4.0)  # a pause between sessions longer than replay's 3 s session gap
                p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "fly", "--connect", f"udpin:127.0.0.1:{out}",
                                    "--mission", str(plan), "--upload", "--engage", "--max-flight-s", "10",
                                    "--tlog", str(tmp_path / f"bridge{k}.tlog")],
                                   capture_output=True, text=True, timeout=90)  # fmt: skip
                assert "GUIDED: flying the mission" in p.stderr, p.stderr[-2000:]
                sent.append(int(p.stderr.split(" commands sent")[0].rsplit(" ", 1)[1]))
        finally:
            proxy.terminate()
            proxy.wait(timeout=10)
    r = subprocess.run([sys.executable, "-m", "apf_mav.cli", "replay", str(tmp_path / "router.tlog"), "--out",
                        str(tmp_path / "replay"), "--quiet"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "replay" / "summary.json").read_text())
    assert s["bridge_sessions"] == 3
    c = s["commands"]
    assert c["own_set_attitude_target"] == sum(sent), (sent, c)
    # every command is rebuilt bit for bit up to one the bridge predicted across a telemetry gap from an older fix
    # than the router logged (a newer one still on its way to the bridge: a loaded machine, 1 of 35 such
    # predictions); from there the session's guidance state differs, and so may its later commands
    assert c["exact_float32"]["of"] == sum(sent)
    firsts = c["first_differences"]
    assert all(f["across_gap"] for f in firsts) and len(firsts) <= 3, c
    if not firsts:
        assert c["exact_float32"]["matches"] == sum(sent), c
    flown = s["mission"]["uploads_flown"]
    assert [u["obstacles"] for u in flown] == [3, 0, 3], flown
    # the bridge's own log of each session knows what it had read: every command, across gaps too, bit for bit
    for k, n in enumerate(sent):
        args = ["replay", str(tmp_path / f"bridge{k}.tlog"), "--out", str(tmp_path / f"replay{k}"), "--quiet"]
        r = subprocess.run([sys.executable, "-m", "apf_mav.cli", *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        own = json.loads((tmp_path / f"replay{k}" / "summary.json").read_text())["commands"]
        assert own["exact_float32"] == {"matches": n, "of": n}, own
