"""``apf-mav identify`` (issue 16): a profile fitted to an own flight recovers the plant it flew, and flies the next."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from apf_mav.formats.airframes import airframe_to_toml, builtin_airframe, load_airframe

ROOT = Path(__file__).resolve().parent.parent
AF = builtin_airframe("aerosonde")
# the aircraft as it really is: heavier drag, half the thrust, a slower roll and flight path than the profile's
PLANT = replace(AF, name="aerosonde-real", cd0=AF.cd0 * 1.5, induced_drag_k_override=AF.induced_drag_k * 1.5,
                thrust_max_n=100.0, tau_bank_s=0.7, tau_gamma_s=0.6)  # fmt: skip
SHORT = """
name = "short"
duration_s = 60.0
[start]
north_m = 0.0
east_m = 0.0
alt_m = 50.0
heading_deg = 0.0
speed_mps = 15.0
[mission]
waypoints = [[150.0, 0.0, 50.0]]
"""


def apf(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "apf_mav.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)  # fmt: skip


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("identify")
    (out / "plant.toml").write_text(airframe_to_toml(PLANT))
    p = apf("sitl", "paper-figure8", "--plant-airframe", str(out / "plant.toml"), "--out", str(out / "fly1"),
            "--quiet")  # fmt: skip
    assert p.returncode == 0, p.stderr
    return out


def test_identify_recovers_the_plant_from_its_own_tlog(flown: Path) -> None:
    p = apf("identify", str(flown / "fly1" / "flight.tlog"), "--out", str(flown / "identified.toml"))
    assert p.returncode == 0, p.stderr
    af = load_airframe(flown / "identified.toml")
    for got, want in ((af.thrust_max_n, 100.0), (af.cd0, PLANT.cd0), (af.induced_drag_k, PLANT.induced_drag_k),
                      (af.tau_bank_s, 0.7), (af.tau_gamma_s, 0.6)):  # fmt: skip
        assert got == pytest.approx(want, rel=0.05)
    assert af.mass_kg == AF.mass_kg and af.speed_min_mps == AF.speed_min_mps  # the base's: not in the kinematics
    report = json.loads((flown / "identified.json").read_text())
    assert all(f["std_error"] < 0.05 * abs(f["value"]) for f in report["fits"].values())
    assert "point-mass plant" in report["refused"]["lift_curve"]  # the log cannot tell it, and says so
    assert "lift_curve: not identified" in p.stdout


def test_the_identified_profile_flies_the_next_flight(flown: Path) -> None:
    p = apf("sitl", "paper-figure8", "--airframe", str(flown / "identified.toml"), "--plant-airframe",
            str(flown / "plant.toml"), "--out", str(flown / "fly2"), "--quiet")  # fmt: skip
    assert p.returncode == 0, p.stderr
    s = json.loads((flown / "fly2" / "summary.json").read_text())
    assert all(w["closest_approach_m"] <= 5.0 for w in s["waypoints"])
    assert s["speed_mps"]["min_after_check"] >= AF.speed_min_mps


def test_what_a_log_cannot_tell_is_refused_in_one_line(tmp_path: Path) -> None:
    gcs_log = ROOT / "tests" / "fixtures" / "logs" / "ardupilot-auto.tlog"  # a ground station's: none of our commands
    p = apf("identify", str(gcs_log), "--out", str(tmp_path / "a.toml"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "no guided flight" in p.stderr
    f = tmp_path / "short.toml"
    f.write_text(SHORT)
    assert apf("sitl", str(f), "--out", str(tmp_path / "short"), "--quiet").returncode == 0
    p = apf("identify", str(tmp_path / "short" / "flight.tlog"), "--out", str(tmp_path / "b.toml"))
    assert p.returncode == 2 and "identify needs at least 20 s" in p.stderr
    p = apf("identify", str(tmp_path / "nothing.tlog"), "--out", str(tmp_path / "c.toml"))
    assert p.returncode == 2 and "no such file" in p.stderr


def test_a_dataflash_or_ulog_without_a_guided_flight_is_one_line(tmp_path: Path) -> None:
    """A real ArduPlane DataFlash log of an AUTO flight (no GUIDED), and a file that only starts like a ULog."""
    bin_log = ROOT / "tests" / "fixtures" / "logs" / "arduplane-reupload.BIN"
    p = apf("identify", str(bin_log), "--out", str(tmp_path / "a.toml"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "no guided flight" in p.stderr and "GUIDED with XKF1, ATT and CTUN" in p.stderr
    bad = tmp_path / "broken.ulg"
    bad.write_bytes(b"ULog\x01\x12\x35" + bytes(200))
    for cmd in (("identify", str(bad), "--out", str(tmp_path / "b.toml")), ("replay", str(bad), "--out",
                                                                              str(tmp_path / "r"))):  # fmt: skip
        p = apf(*cmd)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert "ULog" in p.stderr and "Traceback" not in p.stderr
