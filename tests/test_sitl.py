"""`apf-mav sitl` end to end: real subprocesses, real MAVLink over UDP on 127.0.0.1."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from shared_runs import shared_run

from apf_mav.drivers.sim import fly
from apf_mav.drivers.sitl import held_scenario
from apf_mav.formats.scenario import load_scenario
from apf_mav.formats.trajectory import read_csv

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ["paper-figure8", "paper-figure8-hemisphere"]
# in real time the hemisphere adds ~14 s and little the figure-eight does not cover: `pytest -m slow` flies it
REAL_TIME_SCENARIOS = ["paper-figure8", pytest.param("paper-figure8-hemisphere", marks=pytest.mark.slow)]


def apf(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "apf_mav.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)  # fmt: skip


def check_bars(summary: dict, radius_m: float) -> None:
    assert summary["success"], summary["failures"]
    for w in summary["waypoints"]:
        assert w["reached"] and w["closest_approach_m"] <= radius_m, w
    times = [w["time_s"] for w in summary["waypoints"]]
    assert times == sorted(times)
    assert summary["within_limits"]
    assert summary["speed_mps"]["min_after_check"] >= 12.0
    for o in summary["obstacles"]:
        assert o["min_clearance_m"] >= 5.0


@pytest.fixture(scope="module", params=SCENARIOS)
def lockstep_and_sim(request, tmp_path_factory):
    def build(out: Path) -> None:
        p = apf("sitl", request.param, "--lockstep", "--out", str(out / "sitl"), "--quiet")
        assert p.returncode == 0, p.stderr + (out / "sitl" / "plant.log").read_text()
        q = apf("sim", request.param, "--out", str(out / "sim"), "--quiet")
        assert q.returncode == 0, q.stderr

    return request.param, shared_run(tmp_path_factory, f"lockstep-{request.param}", build)


def test_lockstep_meets_the_paper_bars(lockstep_and_sim):
    _, out = lockstep_and_sim
    summary = json.loads((out / "sitl" / "summary.json").read_text())
    check_bars(summary, 5.0)
    assert summary["driver"] == "sitl-lockstep"
    assert (out / "sitl" / "flight.tlog").stat().st_size > 10_000


def test_lockstep_matches_sim_to_float32_rounding(lockstep_and_sim):
    """The same core on both sides: the SITL flight is the offline one of the mission and obstacles as the
    vehicle holds them (uploaded as degE7 and float32, issue 13) but for float32 telemetry: 1.8e-5 m, and
    1.3e-4 m on the hemisphere since issue 14's turn-circle margin (the rounding amplified by the flight's
    saturated turns, doubling at three moments between 35 and 40 s, never a different decision). Against the
    scenario as written the difference is the upload's centimetre, amplified where the flight decides at a
    boundary: in `sim`, the hemisphere moved 5 mm north moves the flight by up to 0.28 m at 55 s (with issue 12's
    75 N / 25 m repulsion; 0.13 m for 1 cm with the earlier 150 N / 40 m)."""
    name, out = lockstep_and_sim
    sitl = {round(r[0], 3): r for r in read_csv(out / "sitl" / "trajectory.csv")}

    def worst(rows) -> float:
        assert abs(len(sitl) - len(rows)) <= 2
        return max(math.dist(r[1:4], sitl[round(r[0], 3)][1:4]) for r in rows if round(r[0], 3) in sitl)

    assert worst(fly(held_scenario(load_scenario(name)))) < 2.5e-4
    assert worst(read_csv(out / "sim" / "trajectory.csv")) < 0.5


def _log_tool(name: str, tlog: Path) -> str:
    """pymavlink's own log tool ``name`` (installed beside this Python) on ``tlog``: its output."""
    tool = Path(sys.executable).parent / name
    assert tool.exists(), f"pymavlink's {name} is not installed beside {sys.executable}"
    p = subprocess.run([sys.executable, str(tool), str(tlog)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_log_tools_see_the_simulated_duration_of_a_lockstep_tlog(lockstep_and_sim):
    """Issue 13: lockstep runs ~30x real time, and with wall-clock stamps mavsummarize.py called a 54.7 s flight
    2 s. The tlog now carries the vehicle's time (the plant's step markers)."""
    _, out = lockstep_and_sim
    flown = json.loads((out / "sitl" / "summary.json").read_text())["flight_time_s"]
    text = _log_tool("mavsummarize.py", out / "sitl" / "flight.tlog")
    line = next(x for x in text.splitlines() if x.startswith("Total time (mm:ss):"))
    minutes, seconds = (int(v) for v in line.rsplit(" ", 1)[1].split(":"))
    # mavsummarize prints round(t / 60) and round(t % 60): the t of that pair within half a minute of the minutes
    total = next(60 * k + seconds for k in range(minutes + 1) if abs(60 * k + seconds - 60 * minutes) <= 30)
    assert abs(total - flown) <= 1.0, text
    text = _log_tool("mavflighttime.py", out / "sitl" / "flight.tlog")
    line = next(x for x in text.splitlines() if x.startswith("Total time in air:"))
    minutes, seconds = (int(v) for v in line.rsplit(" ", 1)[1].split(":"))
    assert abs(60 * minutes + seconds - flown) <= 1.5, text  # it truncates to whole seconds


def test_the_tlog_reads_back_with_our_commands(lockstep_and_sim):
    from conftest_plant import pymavlink_mavutil

    _, out = lockstep_and_sim
    mlog = pymavlink_mavutil().mavlink_connection(str(out / "sitl" / "flight.tlog"))
    n_cmd = n_pos = 0
    while (m := mlog.recv_match(type=["SET_ATTITUDE_TARGET", "LOCAL_POSITION_NED"])) is not None:
        if m.get_type() == "SET_ATTITUDE_TARGET":
            n_cmd += 1
            assert m.type_mask == 132 and m.get_srcComponent() == 191
            assert math.isclose(sum(x * x for x in m.q), 1.0, rel_tol=1e-5)
        else:
            n_pos += 1
    summary = json.loads((out / "sitl" / "summary.json").read_text())
    assert n_cmd == summary["commands_sent"] > 1000
    assert n_pos >= n_cmd


@pytest.mark.parametrize("name", REAL_TIME_SCENARIOS)
def test_unsynchronised_at_speedup_5(name, tmp_path):
    p = apf("sitl", name, "--speedup", "5", "--out", str(tmp_path), "--quiet", timeout=90)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert p.returncode == 0, summary["failures"]
    check_bars(summary, 5.0)
    assert summary["driver"] == "sitl-speedup-5"


def test_bad_scenario_is_one_line(tmp_path):
    p = apf("sitl", "no-such-scenario")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    tilted = tmp_path / "tilted.toml"
    text = (ROOT / "apf_mav" / "scenarios" / "paper-figure8.toml").read_text()
    tilted.write_text(text.replace("speed_mps = 13.0", "speed_mps = 13.0\nbank_deg = 10.0"))
    p = apf("sitl", str(tilted), "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "starts level" in p.stderr


def test_the_scenario_wind_reaches_the_plant(tmp_path):
    windy = tmp_path / "windy.toml"
    windy.write_text(
        (ROOT / "apf_mav" / "scenarios" / "paper-figure8.toml").read_text() + "\n[wind]\nnorth_mps = 3.0\n"
    )
    p = apf("sitl", str(windy), "--out", str(tmp_path / "sitl"), "--quiet")
    assert p.returncode == 0, p.stderr
    assert "wind" in (tmp_path / "sitl" / "plant.log").read_text()
    assert apf("sim", str(windy), "--out", str(tmp_path / "windy"), "--quiet").returncode == 0
    assert apf("sim", "paper-figure8", "--out", str(tmp_path / "calm"), "--quiet").returncode == 0
    sitl_rows = {round(r[0], 3): r for r in read_csv(tmp_path / "sitl" / "trajectory.csv")}

    def worst(name: str) -> float:
        rows = read_csv(tmp_path / name / "trajectory.csv")
        return max(math.dist(r[1:4], sitl_rows[round(r[0], 3)][1:4]) for r in rows if round(r[0], 3) in sitl_rows)

    # the SITL flight follows the windy offline flight (the bridge sees the ground-relative flight-path
    # angle, the offline loop the air-relative one: a few metres) and not the calm one
    assert worst("windy") < 5.0
    assert worst("calm") > 4 * worst("windy")
