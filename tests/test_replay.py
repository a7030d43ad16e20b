"""apf-mav replay: real logs in (our sitl's, an ArduPlane-like ground station's, ArduPilot's DataFlash), real
subprocesses, exit codes, one-line errors; damaged logs give a result, never a traceback."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "tests" / "fixtures" / "logs"
SHARED = REPO.parent / "shared" / "fixtures"
ARDUPILOT_TLOG = FIXTURES / "ardupilot-auto.tlog"
DATAFLASH_BIN = Path(__file__).resolve().parent / "fixtures" / "logs" / "arduplane-3.8-ground.BIN"

sys.path.insert(0, str(FIXTURES))
import make_fixtures  # noqa: E402
from shared_runs import shared_run  # noqa: E402

from apf_mav.drivers.observer import CommandClock  # noqa: E402
from apf_mav.drivers.replay import COLUMNS, ReplayOptions, read_csv, replay  # noqa: E402


def run_replay(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """``apf-mav replay ARGS`` as a subprocess."""
    cmd = [sys.executable, "-m", "apf_mav.cli", "replay"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO)


def assert_one_line_error(p: subprocess.CompletedProcess[str], *fragments: str) -> None:
    assert p.returncode == 2, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


def records(buf: bytes) -> list[bytes]:
    """The records of a clean tlog (8-byte time + packet), for editing logs in tests."""
    out, p = [], 0
    while p < len(buf):
        plen = 12 + buf[p + 9] + (13 if buf[p + 10] & 1 else 0) if buf[p + 8] == 0xFD else 8 + buf[p + 9]
        out.append(buf[p : p + 8 + plen])
        p += 8 + plen
    return out


def msg_id(rec: bytes) -> int:
    return rec[15] | (rec[16] << 8) | (rec[17] << 16) if rec[8] == 0xFD else rec[13]


@pytest.fixture(scope="module")
def sitl_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """flight.tlog of a real ``apf-mav sitl paper-figure8 --lockstep`` (plant subprocess + bridge over UDP)."""
    if '"sitl"' not in (REPO / "apf_mav" / "cli.py").read_text(encoding="utf-8"):
        pytest.skip("apf-mav sitl is not in apf_mav/cli.py yet")
    def build(out: Path) -> None:
        p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "sitl", "paper-figure8", "--lockstep", "--out",
                            str(out), "--quiet"], capture_output=True, text=True, timeout=180, cwd=REPO)  # fmt: skip
        assert p.returncode == 0, p.stdout + p.stderr

    return shared_run(tmp_path_factory, "replay-sitl", build) / "flight.tlog"


@pytest.fixture(scope="module")
def own_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A bridge-style log with the mission downloaded from the vehicle (geodetic, GLOBAL_POSITION_INT)."""
    path = tmp_path_factory.mktemp("own") / "own.tlog"
    make_fixtures.write_own_tlog(path, duration_s=20.0)
    return path


# ------------------------------------------------------------------------------------------ our own logs


def test_replay_of_sitl_log_reproduces_its_commands_exactly(sitl_log: Path, tmp_path: Path) -> None:
    """Issue 13: `apf-mav sitl` puts the scenario's mission on the plant and flies what comes back, so its log
    holds the mission flown: `--mission log` (the default) replays it, every command bit for bit."""
    p = run_replay(str(sitl_log), "--mission", "log", "--out", str(tmp_path))
    assert p.returncode == 0, p.stdout + p.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    c = s["commands"]
    sent = c["own_set_attitude_target"]
    assert sent > 1000
    assert s["steps"] == sent
    assert c["exact_float32"] == {"matches": sent, "of": sent}  # q and thrust bit for bit after float32 rounding
    assert c["time_aligned"] == {"matches": sent, "of": sent}
    assert c["bank_rad"]["max_abs_diff"] < 1e-6 and c["thrust"]["max_abs_diff"] < 1e-6
    assert s["mission"]["waypoints_reached_in_replay"] == 4  # the waypoint sequencing evolved as in flight
    assert [m["mode"] for m in s["modes_seen"]][:1] == ["GUIDED"]
    rows = read_csv(tmp_path / "replay.csv")
    assert list(rows[0]) == list(COLUMNS)
    for r in rows[:50]:
        assert float(r["bank_cmd_rad"]) == pytest.approx(float(r["log_bank_cmd_rad"]), abs=1e-6)
        assert float(r["thrust_cmd"]) == pytest.approx(float(r["log_thrust_cmd"]), abs=1e-6)


def test_replay_with_other_gains_answers_what_if(sitl_log: Path, tmp_path: Path) -> None:
    gains = tmp_path / "gains.toml"
    gains.write_text("[gains]\nomega_psi_per_s = 0.3\n", encoding="utf-8")
    p = run_replay(str(sitl_log), "--mission", "paper-figure8", "--gains", str(gains), "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["gains"]["omega_psi_per_s"] == 0.3
    assert s["commands"]["exact_float32"]["matches"] < s["steps"] // 2
    assert s["commands"]["bank_rad"]["max_abs_diff"] > 0.01


def test_replay_of_own_log_with_mission_from_log(own_log: Path, tmp_path: Path) -> None:
    r = replay(ReplayOptions(own_log, mission="log", progress=False))
    c = r.summary["commands"]
    assert r.summary["mission"]["source"].startswith("log")
    assert r.summary["origin"]["source"] == "GPS_GLOBAL_ORIGIN"
    assert c["exact_float32"]["matches"] == c["exact_float32"]["of"] == c["own_set_attitude_target"] > 400
    assert r.summary["steps_from"].startswith("logged SET_ATTITUDE_TARGET")


def test_fast_decoder_gives_the_records_of_pymavlinks_messages(own_log: Path) -> None:
    from pymavlink.dialects.v20 import ardupilotmega

    from apf_mav.mavlink.fastdecode import FastDecoder
    from apf_mav.mavlink.messages import DECODED_IDS, decode

    mav = ardupilotmega.MAVLink(None)
    ids = set(DECODED_IDS) | {1, 2, 24}  # and some it has no record for
    dec = FastDecoder(ids)
    seen = set()
    for path in (own_log, ARDUPILOT_TLOG):
        for rec in records(path.read_bytes()):
            pkt = rec[8:]
            if msg_id(rec) not in ids:
                continue
            ref = mav.decode(bytearray(pkt))
            got = dec.decode(pkt)
            assert got == decode(ref), ref.get_type()  # the same record, field for field, sender included
            if got is not None:
                seen.add(ref.get_type())
    assert {"ATTITUDE", "GLOBAL_POSITION_INT", "SET_ATTITUDE_TARGET", "MISSION_ITEM_INT", "VFR_HUD", "HEARTBEAT",
            "GPS_GLOBAL_ORIGIN", "HOME_POSITION", "MISSION_COUNT"} <= seen  # fmt: skip
    bad = bytearray(records(own_log.read_bytes())[5][8:])
    bad[12] ^= 0xFF
    assert dec.decode(bytes(bad)) is None  # a bad CRC is refused


def test_command_clock_is_the_bridge_rule() -> None:
    from apf_mav.core.types import VehicleEstimate

    clock = CommandClock(25.0)
    est = lambda t: VehicleEstimate(t, 0, 0, 0, 0, 13, 0, 0)  # noqa: E731
    assert clock.due(est(1.0))
    clock.fired(est(1.0))
    assert not clock.due(est(1.0))  # the same position again
    assert not clock.due(est(1.02))  # within the period
    assert clock.due(est(1.04))  # a period later (1 ms slack)
    assert clock.due(est(1.0395))
    assert not clock.due(None)


# ------------------------------------------------------------------------------------------ other programs' logs


def test_replay_of_ardupilot_ground_station_tlog(tmp_path: Path) -> None:
    p = run_replay(str(ARDUPILOT_TLOG), "--out", str(tmp_path), "--plot")
    assert p.returncode == 0, p.stdout + p.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["format"] == "tlog" and s["autopilot"] == "ardupilot"
    assert [m["mode"] for m in s["modes_seen"]] == ["FBWA", "AUTO"]
    assert s["mission"]["source"].startswith("log") and s["mission"]["waypoints"] == 8
    assert s["message_counts"]["RAW_IMU"] > 0 and s["messages_total"] == sum(s["message_counts"].values())
    assert s["steps_from"].startswith("position messages (GLOBAL_POSITION_INT)")
    assert s["commands"]["own_set_attitude_target"] == 0
    assert s["commands"]["log_command_sources"] == {"NAV_CONTROLLER_OUTPUT+VFR_HUD": s["steps"]}
    # the log's demands came from the same guidance flying the same mission: the open-loop replay agrees closely
    assert s["commands"]["bank_rad"]["rms_diff"] < math.radians(10)
    assert s["commands"]["pitch_rad"]["rms_diff"] < math.radians(2)
    assert 20.0 < s["duration_s"] < 25.0
    rows = read_csv(tmp_path / "replay.csv")
    assert len(rows) == s["steps"] and all(r["log_bank_cmd_rad"] != "" for r in rows)
    for png in ("bank.png", "gamma.png", "thrust.png", "trajectory_3d.png", "plan_view.png"):
        assert (tmp_path / png).stat().st_size > 1000
    assert "messages/s" in p.stdout


@pytest.mark.skipif(not DATAFLASH_BIN.exists(), reason=f"public DataFlash log not at {DATAFLASH_BIN}")
def test_replay_of_public_arduplane_dataflash_log(tmp_path: Path) -> None:
    p = run_replay(str(DATAFLASH_BIN), "--mission", "log", "--out", str(tmp_path))
    assert p.returncode == 0, p.stdout + p.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["format"] == "dataflash"
    assert s["message_counts"]["POS"] == 23 and s["message_counts"]["PARM"] == 809
    assert s["origin"]["source"] == "ORGN (EKF origin)"
    assert s["mission"]["waypoints"] >= 5
    assert 15 <= s["steps"] <= 23  # one per POS once ATT and a speed have come (the POS rate is below 25 Hz)
    assert s["commands"]["log_command_sources"] == {"CTUN": s["steps"]}
    assert [m["mode"] for m in s["modes_seen"]] == ["MANUAL"]
    rows = read_csv(tmp_path / "replay.csv")
    r = rows[0]
    assert abs(float(r["bank_rad"]) - math.radians(-7.18)) < 0.02  # ATT.Roll of the log
    assert float(r["log_bank_cmd_rad"]) == pytest.approx(math.radians(-0.44), abs=1e-4)  # CTUN.NavRoll
    assert r["bank_cmd_rad"] != ""
    assert any("GPS ground speed" in n for n in s["notes"])  # a ground log: no airspeed


@pytest.mark.skipif(not DATAFLASH_BIN.exists(), reason=f"public DataFlash log not at {DATAFLASH_BIN}")
def test_truncated_dataflash_log_gives_what_it_has(tmp_path: Path) -> None:
    cut = tmp_path / "cut.bin"
    data = DATAFLASH_BIN.read_bytes()
    cut.write_bytes(data[: len(data) * 3 // 4])
    p = run_replay(str(cut), "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert 0 < s["steps"] <= 23


# ------------------------------------------------------------------------------------------ damaged logs


def test_truncated_tlog_is_replayed_up_to_the_cut(tmp_path: Path) -> None:
    data = ARDUPILOT_TLOG.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) // 2 + 7])  # mid-record
    p = run_replay(str(cut), "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["skipped"]["truncated_tail"] is True
    assert 0 < s["skipped"]["bytes_skipped"] < 300
    assert 40 < s["steps"] < 60
    assert "truncated" in p.stdout


def test_corrupted_bytes_in_the_middle_are_skipped_and_counted(tmp_path: Path) -> None:
    data = bytearray(ARDUPILOT_TLOG.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 300] = bytes((i * 37 + 0xFD) % 256 for i in range(300))  # garbage, magic bytes included
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(bytes(data))
    clean = replay(ReplayOptions(ARDUPILOT_TLOG, progress=False)).summary
    p = run_replay(str(bad), "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    sk = s["skipped"]
    assert sk["resyncs"] >= 1 and 300 <= sk["bytes_skipped"] < 600
    assert clean["messages_total"] - 15 < s["messages_total"] < clean["messages_total"]
    assert clean["steps"] - 3 <= s["steps"] <= clean["steps"]
    assert "damaged bytes" in p.stdout


def test_empty_file_is_one_error_line(tmp_path: Path) -> None:
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    assert_one_line_error(run_replay(str(empty), "--out", str(tmp_path / "o")), "empty file")


def test_missing_file_is_one_error_line(tmp_path: Path) -> None:
    assert_one_line_error(run_replay(str(tmp_path / "nope.tlog"), "--out", str(tmp_path / "o")), "no such file")


def test_a_file_that_is_not_a_log_is_one_error_line(tmp_path: Path) -> None:
    text = tmp_path / "notes.tlog"
    text.write_text("these are my flight notes, not a log\n" * 100, encoding="utf-8")
    assert_one_line_error(run_replay(str(text), "--out", str(tmp_path / "o")), "not a MAVLink telemetry log")
    png = tmp_path / "picture.bin"
    png.write_bytes(bytes(range(256)) * 40)
    assert_one_line_error(run_replay(str(png), "--out", str(tmp_path / "o")), "not a MAVLink telemetry log")


def test_log_without_position_messages_is_one_error_line(tmp_path: Path) -> None:
    kept = [r for r in records(ARDUPILOT_TLOG.read_bytes()) if msg_id(r) not in (32, 33)]
    nopos = tmp_path / "nopos.tlog"
    nopos.write_bytes(b"".join(kept))
    assert_one_line_error(run_replay(str(nopos), "--out", str(tmp_path / "o")), "no position messages")


def test_bad_options_are_one_error_line(tmp_path: Path) -> None:
    assert_one_line_error(run_replay(str(ARDUPILOT_TLOG), "--rate", "0", "--out", str(tmp_path)), "--rate")
    nomission = tmp_path / "nomission.tlog"
    nomission.write_bytes(b"".join(r for r in records(ARDUPILOT_TLOG.read_bytes()) if msg_id(r) not in (44, 73)))
    assert_one_line_error(run_replay(str(nomission), "--mission", "log", "--out", str(tmp_path)), "--mission log")
    assert_one_line_error(run_replay(str(ARDUPILOT_TLOG), "--mission", str(tmp_path / "x.plan"), "--out",
                                     str(tmp_path)), "no such file")  # fmt: skip


def test_log_without_mission_still_gives_state_and_log_commands(tmp_path: Path) -> None:
    nomission = tmp_path / "nomission.tlog"
    nomission.write_bytes(b"".join(r for r in records(ARDUPILOT_TLOG.read_bytes()) if msg_id(r) not in (44, 73)))
    p = run_replay(str(nomission), "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    rows = read_csv(tmp_path / "o" / "replay.csv")
    assert rows and rows[0]["bank_cmd_rad"] == "" and rows[0]["log_bank_cmd_rad"] != ""
    assert "no mission" in p.stdout


# ------------------------------------------------------------------------------------------ re-fly, start-up


def test_refly_flies_the_logged_mission_closed_loop(tmp_path: Path) -> None:
    p = run_replay(str(ARDUPILOT_TLOG), "--refly", "--refly-duration", "150", "--out", str(tmp_path))
    assert p.returncode == 0, p.stdout + p.stderr
    s = json.loads((tmp_path / "refly" / "summary.json").read_text())
    assert s["driver"] == "sitl-lockstep"  # the plant subprocess over MAVLink
    assert s["waypoints_reached"] >= 4
    first = read_csv(tmp_path / "replay.csv")[0]
    start = (tmp_path / "refly" / "trajectory.csv").read_text().splitlines()[1].split(",")
    assert float(start[1]) == pytest.approx(float(first["north_m"]))
    assert float(start[3]) == pytest.approx(float(first["alt_m"]))


def test_importing_replay_is_light() -> None:
    code = ("import sys; import apf_mav.drivers.replay; print(' '.join(m for m in ('pymavlink', 'numpy', 'matplotlib', "
            "'tqdm', 'filterpy', 'scipy') if m in sys.modules))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30, cwd=REPO)
    assert out.returncode == 0 and out.stdout.strip() == ""


def test_fixture_script_rewrites_the_committed_fixture(tmp_path: Path) -> None:
    copy = tmp_path / "a.tlog"
    make_fixtures.write_ardupilot_tlog(copy)
    assert copy.read_bytes() == ARDUPILOT_TLOG.read_bytes()
    # small: ~220 KB, of which a real ArduPlane DataFlash log (trimmed to what replay reads) is 86 KB
    assert sum(f.stat().st_size for f in FIXTURES.iterdir() if f.is_file()) < 250_000
    shutil.rmtree(tmp_path)


def test_a_real_arduplane_log_with_a_reuploaded_mission_is_rebuilt(tmp_path: Path) -> None:
    """Issue 13: ArduPlane logs its mission as logging starts and at every upload (CMD). This real SITL log
    (record_arduplane_bin.py) has home alone twice, then 13 items, flown in AUTO; `--mission log` took the first
    and refused it ("no waypoints"). Now each upload is in force from when it came: nothing is computed under
    home alone, the 12 waypoints from the re-upload on, and the track is ArduPlane's own."""
    log = FIXTURES / "arduplane-reupload.BIN"
    p = run_replay(str(log), "--mission", "log", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    m = s["mission"]
    assert m["source"] == "log (13 items)" and m["waypoints"] == 12
    square = [(250.0, 0.0), (250.0, 250.0), (0.0, 250.0), (0.0, 0.0)] * 3
    for (n, e, d), (qn, qe) in zip(m["waypoints_ned"], square, strict=True):
        assert abs(n - qn) < 2.0 and abs(e - qe) < 2.0 and abs(-d - 80.0) < 0.5  # (uploaded at 111.32 km/deg)
    flown = m["uploads_flown"]
    assert [u["mission_items"] for u in flown[:2]] == [1, 1] and all("no waypoints" in u["note"] for u in flown[:2])
    assert flown[2]["waypoints"] == 12 and 35.0 < flown[2]["log_time_s"] < 36.0
    assert sum("is not flown" in n for n in s["notes"]) == 2
    rows = read_csv(tmp_path / "replay.csv")
    before = [r for r in rows if float(r["t_s"]) < flown[2]["log_time_s"]]
    after = [r for r in rows if float(r["t_s"]) >= flown[2]["log_time_s"]]
    assert before and all(r["bank_cmd_rad"] == "" for r in before)  # under home alone: no guidance
    assert len(after) > 300 and all(r["bank_cmd_rad"] != "" for r in after)
    auto = [r for r in after if r["mode"] == "AUTO"]  # (uploaded in TAKEOFF, then AUTO selected)
    assert len(auto) > 0.9 * len(after)
    closest = min(math.dist((float(r["north_m"]), float(r["east_m"])), square[0]) for r in auto)
    assert closest < 40.0, closest  # ArduPlane's AUTO track: to the first corner (rounded) in its 16 s


def test_replay_of_a_fly_log_rebuilds_every_command_the_first_after_engaging_included(tmp_path: Path) -> None:
    """Issue 13: on `fly` logs the first command after engaging differed (1280 of 1281): it was a prediction
    across the wait for GUIDED to a sub-millisecond instant the command could not carry. `fly --upload` of a
    .plan with a fence, from LOITER: every command rebuilt from the log alone (mission, fence, positions)."""
    sys.path.insert(0, str(REPO / "tests"))
    from conftest_plant import free_udp_port, plant

    port = free_udp_port()
    tlog = tmp_path / "fly.tlog"
    plan = REPO / "tests" / "fixtures" / "fences" / "figure8-fence.plan"
    with plant("--airborne", "60", "--speedup", "5", "--duration", "200", port=port):
        p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "fly", "--connect", f"udpin:127.0.0.1:{port}",
                            "--mission", str(plan), "--upload", "--engage", "--max-flight-s", "12", "--tlog",
                            str(tlog)], capture_output=True, text=True, timeout=90, cwd=REPO)  # fmt: skip
    assert "GUIDED: flying the mission" in p.stderr, p.stderr[-2000:]
    sent = int(p.stderr.split(" commands sent")[0].rsplit(" ", 1)[1])
    r = replay(ReplayOptions(tlog, progress=False))
    c = r.summary["commands"]
    assert c["exact_float32"] == {"matches": sent, "of": sent} and c["time_aligned"]["matches"] == sent
    assert r.summary["mission"]["source"] == "log (7 items)" and len(r.setup.obstacles) == 3  # home + the .plan's 6
    first = r.rows[0]
    assert first[COLUMNS.index("mode")] == "GUIDED"


def test_ctun_throttle_is_the_fraction_of_thro_or_throut() -> None:
    """The one reading of CTUN's throttle out: the percent ArduPilot logs (ThrOut in this 3.8 log) as 0..1."""
    from apf_mav.formats.dataflash import ctun_throttle, read_dataflash

    ctuns = list(read_dataflash(FIXTURES / "arduplane-3.8-ground.BIN", ("CTUN",)))
    assert ctuns
    for m in ctuns:
        assert ctun_throttle(m) == pytest.approx(m.ThrOut / 100.0)

    class NoThrottle:
        NavRoll = 0.0

    assert ctun_throttle(NoThrottle()) is None

