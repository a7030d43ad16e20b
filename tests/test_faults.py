"""Issue 6 end to end: the paper scenarios through `apf-mav sitl` with a lossy, late, dark, glitching or
signed link (real plant subprocess, real MAVLink over UDP on 127.0.0.1)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from conftest_plant import pymavlink_mavutil

from apf_mav.formats.trajectory import read_csv

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ["paper-figure8", "paper-figure8-hemisphere"]
# over a lossy, late link the hemisphere adds ~8 s and little the figure-eight does not cover: `pytest -m slow` flies it
REAL_TIME_SCENARIOS = ["paper-figure8", pytest.param("paper-figure8-hemisphere", marks=pytest.mark.slow)]


def sitl(tmp: Path, *args: str, timeout: float = 150.0) -> tuple[subprocess.CompletedProcess[str], dict]:
    p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "sitl", *args, "--out", str(tmp)], capture_output=True,
                       text=True, timeout=timeout, cwd=ROOT)  # fmt: skip
    summary = json.loads((tmp / "summary.json").read_text()) if (tmp / "summary.json").exists() else {}
    return p, summary


def bars(summary: dict, radius_m: float) -> None:
    assert summary["success"], summary["failures"]
    assert all(w["reached"] and w["closest_approach_m"] <= radius_m for w in summary["waypoints"])
    assert summary["within_limits"]
    assert summary["speed_mps"]["min_after_check"] >= 12.0
    assert all(o["min_clearance_m"] >= 5.0 for o in summary["obstacles"])


@pytest.mark.parametrize("name", REAL_TIME_SCENARIOS)
def test_20_percent_loss_each_way_and_50_ms_latency(tmp_path: Path, name: str) -> None:
    p, summary = sitl(tmp_path, name, "--loss", "0.2", "--latency-ms", "50")
    assert p.returncode == 0, p.stderr[-2000:]
    bars(summary, 10.0)  # the issue allows 10 m here; the closest approaches are reported in the note
    log = (tmp_path / "plant.log").read_text()
    assert "loss 0.2" in log and "latency 50" in log
    lost = [int(x.split()[0].rstrip(",")) for x in log.split("(lost ")[1:3]]
    assert all(n > 100 for n in lost)  # the plant really dropped datagrams both ways
    # replay rebuilds every command flown, the filter's predictions across lost steps included
    r = subprocess.run([sys.executable, "-m", "apf_mav.cli", "replay", str(tmp_path / "flight.tlog"), "--mission",
                        "log", "--out", str(tmp_path / "replay"), "--quiet"], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)  # fmt: skip
    assert r.returncode == 0, r.stderr
    exact = json.loads((tmp_path / "replay" / "summary.json").read_text())["commands"]["exact_float32"]
    assert exact["matches"] == exact["of"] == summary["commands_sent"]


def test_blackout_5_s_failsafe_then_resume(tmp_path: Path) -> None:
    p, summary = sitl(tmp_path, "paper-figure8", "--blackout", "20,5", "--resume")
    assert p.returncode == 0, p.stderr[-2000:]
    assert "failsafe: no position for" in p.stderr and "link back after the failsafe" in p.stderr
    bars(summary, 5.0)
    # in the bridge's log: no command in the dark, then LOITER seen, then GUIDED and commands again
    log = pymavlink_mavutil().mavlink_connection(str(tmp_path / "flight.tlog"))
    last_pos_t = None
    gap = 0.0
    modes: list[int] = []
    commands_after_loiter = 0
    while (m := log.recv_match(type=["LOCAL_POSITION_NED", "SET_ATTITUDE_TARGET", "HEARTBEAT"])) is not None:
        if m.get_type() == "LOCAL_POSITION_NED":
            if last_pos_t is not None:
                gap = max(gap, m.time_boot_ms / 1000.0 - last_pos_t)
            last_pos_t = m.time_boot_ms / 1000.0
        elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
            if not modes or modes[-1] != m.custom_mode:
                modes.append(m.custom_mode)
        elif m.get_type() == "SET_ATTITUDE_TARGET" and 12 in modes:
            commands_after_loiter += 1
    assert gap >= 4.5  # the blackout, seen as a hole in the telemetry
    assert modes[:1] == [15] and 12 in modes and modes[-1] in (15, 12)  # GUIDED, failsafe LOITER, GUIDED again
    assert commands_after_loiter > 100  # the mission went on after the link came back
    # the plant flew on its own meanwhile: no guidance command was applied in the dark
    truth = read_csv(tmp_path / "trajectory.csv")
    assert max(r[0] for r in truth) > 60.0


def test_a_50_m_gps_glitch_for_2_s_is_refused(tmp_path: Path) -> None:
    ref, ref_summary = sitl(tmp_path / "ref", "paper-figure8-hemisphere")
    p, summary = sitl(tmp_path / "glitch", "paper-figure8-hemisphere", "--gps-glitch", "15,50,0,2")
    assert ref.returncode == 0 and p.returncode == 0, p.stderr[-2000:]
    bars(summary, 5.0)
    assert summary["fixes_rejected"] >= 40  # 2 s of 25 Hz fixes, refused by the gate
    assert summary["estimator_resets"] == 0
    assert summary["limits"]["bank_cmd_rad"]["max"] <= math.radians(30.0) + 1e-9
    # the glitch did not yank the aircraft: its true path stays within a metre of the clean flight
    a = {round(r[0], 2): r for r in read_csv(tmp_path / "ref" / "trajectory.csv")}
    worst = max(math.dist(r[1:4], a[round(r[0], 2)][1:4]) for r in read_csv(tmp_path / "glitch" / "trajectory.csv")
                if round(r[0], 2) in a)  # fmt: skip
    assert worst < 1.0


def test_a_signed_link_flies_the_mission(tmp_path: Path) -> None:
    key = tmp_path / "key.txt"
    key.write_text("a passphrase only we know\n")
    p, summary = sitl(tmp_path / "o", "paper-figure8", "--signing-key", str(key))
    assert p.returncode == 0, p.stderr[-2000:]
    bars(summary, 5.0)
    # every packet the bridge sent is signed (MAVLink 2 incompat flag 0x01 and a 13-byte signature)
    raw = (tmp_path / "o" / "flight.tlog").read_bytes()
    log = pymavlink_mavutil().mavlink_connection(str(tmp_path / "o" / "flight.tlog"))
    n = 0
    while (m := log.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        header = m.get_header()
        assert header.incompat_flags & 1 and len(m.get_msgbuf()) == 10 + header.mlen + 2 + 13
        n += 1
    assert n > 1000
    import hashlib

    secret = hashlib.sha256(b"a passphrase only we know").digest()
    for blob in (secret, secret.hex().encode()):
        assert blob not in raw
        assert blob.decode("latin-1") not in p.stdout + p.stderr
