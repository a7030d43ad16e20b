"""MAVProxy, the router users put between the bridge and the autopilot: its stream resets, its fence check.

A real ``sitl-plant`` subprocess, MAVProxy as a subprocess, UDP on 127.0.0.1.
"""

from __future__ import annotations

import subprocess
import sys

from conftest_plant import free_udp_port, mavproxy_script, plant


def test_behind_mavproxy_the_command_rate_survives_its_stream_resets(tmp_path) -> None:
    """Issue 13: MAVProxy (a real process, default settings) sends REQUEST_DATA_STREAM(all, 4 Hz) every 15 s
    and the vehicle resets every stream to 4 Hz; the bridge behind it notices, asks again, and keeps >= 90 % of
    --rate. The plant runs at 1x: MAVProxy's timer is wall time. About 30 s."""
    from pymavlink import mavutil

    tool = mavproxy_script()
    master, out = free_udp_port(), free_udp_port()
    tlog = tmp_path / "bridge.tlog"
    with plant("--start=0,0,60,0,15", "--start-mode", "GUIDED", "--duration", "120", port=master):
        proxy = subprocess.Popen([sys.executable, str(tool), f"--master=udpin:127.0.0.1:{master}",
                                  f"--out=udp:127.0.0.1:{out}", "--non-interactive", "--daemon"],
                                 cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        try:
            p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "fly", "--connect", f"udpin:127.0.0.1:{out}",
                                "--mission", "paper-figure8", "--tlog", str(tlog), "--max-flight-s", "24"],
                               capture_output=True, text=True, timeout=60)  # fmt: skip
        finally:
            proxy.terminate()
            proxy.wait(timeout=10)
    assert "asking again" in p.stdout + p.stderr, p.stderr[-2000:]  # MAVProxy's reset came, and was seen
    m = mavutil.mavlink_connection(str(tlog))
    sent = []
    while (msg := m.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        sent.append(msg._timestamp)
    span = sent[-1] - sent[0]
    assert span > 20.0 and len(sent) >= 0.9 * 25.0 * span, (len(sent), span)
    last5 = [t for t in sent if t > sent[-1] - 5.0]
    assert len(last5) >= 0.9 * 25.0 * 5.0, len(last5)


def test_mavproxy_sees_no_fence_breach_on_connect(tmp_path) -> None:
    """Issue 13: SYS_STATUS lacked the geofence health bit that ArduPilot sets for a vehicle without a fence, and
    MAVProxy's fence module announced "fence breach" on connect."""
    tool = mavproxy_script()
    port = free_udp_port()
    with plant("--airborne", "50", "--speedup", "2", port=port):
        try:
            p = subprocess.run([sys.executable, str(tool), f"--master=udpin:127.0.0.1:{port}", "--non-interactive"],
                               cwd=tmp_path, capture_output=True, text=True, timeout=6)  # fmt: skip
            out = p.stdout
        except subprocess.TimeoutExpired as exc:  # MAVProxy runs until stopped: 6 s of its console
            out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
    assert "online system 1" in out, out[-2000:]
    assert "fence breach" not in out, out[-2000:]
