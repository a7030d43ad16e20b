"""--guidance compiled (issue 12): the bridge's guidance step compiled, on the command line as people use it: sim,
the local SITL loop (real plant subprocess, real UDP) and replay of the log it wrote. With numba installed
(``pip install -e '.[test,fast]'``) these fly; without it (as CI installs the project) the option is one line
naming the install. Fleets are refused in one line either way."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from apf_mav.batch.compiled import available

REPO = Path(__file__).resolve().parents[1]
NUMBA = available()
needs_numba = pytest.mark.skipif(not NUMBA, reason="the compiled guidance is an optional extra (apf-mav[fast])")


def apf(*args: str, timeout: float = 180.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "apf_mav.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)  # fmt: skip


def one_line_error(p: subprocess.CompletedProcess[str], *fragments: str) -> None:
    assert p.returncode == 2, p.stdout + p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


@pytest.mark.skipif(NUMBA, reason="numba is installed: the compiled guidance flies (the tests below)")
def test_without_numba_the_option_says_how_to_install_it(tmp_path: Path) -> None:
    one_line_error(apf("sim", "paper-figure8", "--guidance", "compiled", "--out", str(tmp_path), "--quiet"),
                   "--guidance", "pip install 'apf-mav[fast]'")  # fmt: skip
    one_line_error(apf("sitl", "paper-figure8", "--guidance", "compiled", "--out", str(tmp_path), "--quiet"),
                   "--guidance", "numba")  # fmt: skip


def test_a_fleet_is_refused_the_compiled_guidance(tmp_path: Path) -> None:
    one_line_error(apf("sim", "fleet-figure8-3", "--guidance", "compiled", "--out", str(tmp_path), "--quiet"),
                   "--guidance", "one aircraft")  # fmt: skip


@needs_numba
def test_sim_flies_the_compiled_guidance_as_the_python_one(tmp_path: Path) -> None:
    """The paper's hemisphere flight: the same verdict, waypoints and clearance within a millimetre (the two differ
    in the last bits of some commands); the capture mode, which it does not fly, is flown by the core, with a
    warning."""
    out = {}
    for engine in ("python", "compiled"):
        p = apf("sim", "paper-figure8-hemisphere", "--guidance", engine, "--out", str(tmp_path / engine), "--quiet")
        assert p.returncode == 0, p.stderr
        out[engine] = json.loads((tmp_path / engine / "summary.json").read_text())
    a, b = out["python"], out["compiled"]
    assert (a["guidance"], b["guidance"]) == ("python", "compiled")
    assert a["success"] and b["success"] and a["waypoints_reached"] == b["waypoints_reached"] == 4
    assert abs(a["obstacles"][0]["min_clearance_m"] - b["obstacles"][0]["min_clearance_m"]) < 1e-3
    assert abs(a["path_length_m"] - b["path_length_m"]) < 1e-3
    gains = tmp_path / "capture.toml"
    gains.write_text("[gains]\ncapture_pass_radii = 3.0\n")
    p = apf("sim", "paper-figure8", "--guidance", "compiled", "--gains", str(gains), "--out", str(tmp_path / "cap"))
    assert p.returncode == 0, p.stderr
    said = "warning: --guidance compiled: the compiled guidance does not fly gains.capture_pass_radii > 0"
    assert said in p.stderr
    assert json.loads((tmp_path / "cap" / "summary.json").read_text())["guidance"] == "python"


@needs_numba
def test_the_sitl_loop_flies_it_and_replay_takes_it_up_from_the_flight_note(tmp_path: Path) -> None:
    """`apf-mav sitl --guidance compiled` (the plant a subprocess, the bridge over UDP, lockstep): the mission flown;
    its log's flight note ends in " jit", and replay steps the compiled guidance by itself: every command bit for
    bit after float32 rounding. Replayed with --guidance python, every command within 1e-6 (the two differ in
    their last bits, here below float32's rounding: the count is printed)."""
    p = apf("sitl", "paper-figure8-hemisphere", "--lockstep", "--guidance", "compiled", "--out", str(tmp_path / "f"),
            "--quiet")  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr
    s = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert s["success"] and s["waypoints_reached"] == 4
    log = tmp_path / "f" / "flight.tlog"
    assert b" jit" in log.read_bytes()
    p = apf("replay", str(log), "--out", str(tmp_path / "r"), "--no-progress")
    assert p.returncode == 0, p.stdout + p.stderr
    r = json.loads((tmp_path / "r" / "summary.json").read_text())
    c = r["commands"]
    sent = c["own_set_attitude_target"]
    assert r["guidance"] == "compiled" and sent > 1000
    assert c["exact_float32"] == {"matches": sent, "of": sent}
    p = apf("replay", str(log), "--guidance", "python", "--out", str(tmp_path / "rp"), "--no-progress")
    assert p.returncode == 0, p.stdout + p.stderr
    rp = json.loads((tmp_path / "rp" / "summary.json").read_text())
    assert rp["guidance"] == "python"
    assert rp["commands"]["bank_rad"]["max_abs_diff"] < 1e-6 and rp["commands"]["thrust"]["max_abs_diff"] < 1e-6
    print("exact float32 with the python guidance:", rp["commands"]["exact_float32"])


PRISM = """
name = "prism-beside"
duration_s = 30.0
[start]
north_m = 0.0
east_m = 0.0
alt_m = 30.0
heading_deg = 0.0
speed_mps = 14.0
[mission]
waypoints = [[200.0, 0.0, 30.0]]
[[obstacles]]
shape = "prism"
vertices = [[80.0, 30.0], [120.0, 30.0], [120.0, 60.0], [80.0, 60.0]]
height_m = 60.0
"""


@needs_numba
def test_the_bridge_says_when_the_python_guidance_flies_instead(tmp_path: Path) -> None:
    """A prism, which the compiled step does not fly: the SITL loop flies the Python guidance, says so in one warning
    line, and its flight note has no " jit" (replay then steps the core)."""
    f = tmp_path / "prism.toml"
    f.write_text(PRISM)
    p = apf("sitl", str(f), "--lockstep", "--guidance", "compiled", "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stdout + p.stderr
    said = [ln for ln in (p.stdout + p.stderr).splitlines() if "--guidance compiled" in ln]
    assert len(said) == 1 and "does not fly a prism obstacle" in said[0] and "the Python guidance flies" in said[0]
    log = (tmp_path / "o" / "flight.tlog").read_bytes()
    assert b"apf-mav: 1 wp, 1 obst" in log and b" jit" not in log
