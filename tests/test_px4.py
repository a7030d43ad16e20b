"""The real PX4 firmware as SITL with its SIH airplane (issue 16): found through APF_PX4, skipped without it.

Build one (about 4 minutes on 2 cores): ../shared/reference/px4-sitl.md; then
``APF_PX4=.../build/px4_sitl_default/bin/px4 pytest tests/test_px4.py``. SIH runs in real time: each flight takes
two to three minutes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from apf_mav.batch.compiled import available
from apf_mav.formats.airframes import airframe_to_toml, builtin_airframe

ROOT = Path(__file__).resolve().parent.parent
PX4 = os.environ.get("APF_PX4")
needs_px4 = pytest.mark.skipif(not PX4 or not Path(PX4).is_file(), reason="APF_PX4 is not set to a PX4 SITL "
                               "binary (build: ../shared/reference/px4-sitl.md)")  # fmt: skip


def apf(*args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "apf_mav.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)  # fmt: skip


def test_a_missing_px4_binary_is_one_line_exit_2(tmp_path: Path) -> None:
    p = apf("sitl", "px4-figure8", "--px4", str(tmp_path / "px4"), "--out", str(tmp_path / "o"), timeout=30)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [f"apf-mav: error: --px4: no such file: {str(tmp_path / 'px4')!r}"]
    fake = tmp_path / "bin" / "px4"
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\nexit 1\n")
    fake.chmod(0o755)
    p = apf("sitl", "px4-figure8", "--px4", str(fake), "--out", str(tmp_path / "o"), timeout=30)
    assert p.returncode == 2 and "no etc/ beside" in p.stderr  # not a PX4 build folder
    (fake.parent.parent / "etc").mkdir()
    p = apf("sitl", "px4-figure8", "--px4", str(fake), "--out", str(tmp_path / "o"), "--quiet", timeout=60)
    assert p.returncode == 3 and "PX4 exited with status 1" in p.stderr  # it starts and exits at once


@needs_px4
@pytest.mark.slow
def test_px4_flies_the_figure_eight_twice_on_a_profile_folded_at_cruise(tmp_path: Path) -> None:
    """The profile's drag folded into one coefficient at 12 m/s (k = 0): wrong at every other speed, as a
    hand-made profile is. The speed loop holds: <= 2 % of the time below FW_AIRSPD_MIN, lap 2 within 5 m."""
    folded = replace(builtin_airframe("px4-sih-airplane"), name="px4-sih-folded", cd0=0.309,
                     induced_drag_k_override=0.0)  # fmt: skip
    f = tmp_path / "folded.toml"
    f.write_text(airframe_to_toml(folded))
    p = apf("sitl", "px4-figure8", "--px4", str(PX4), "--airframe", str(f), "--out", str(tmp_path / "out"),
            "--quiet", timeout=420)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert p.returncode == 0, p.stderr[-2000:] + str(s["failures"])
    assert s["below_speed_min_pct"] <= 2.0
    assert all(w["closest_approach_m"] <= 5.0 for w in s["waypoints"][4:])
    assert 40.0 <= min(w["alt_m"] for w in s["waypoints"]) and max(w["alt_m"] for w in s["waypoints"]) <= 55.0
    # identify on PX4's own ULog of that flight: the polar within 15 % of SIH's (px4-sih-airplane's fit of its
    # flat-plate, linear and slipstream drag), the roll lag of the profile
    (ulg,) = (tmp_path / "out" / "px4" / "log").rglob("*.ulg")
    q = apf("identify", str(ulg), "--base", "px4-sih-airplane", "--out", str(tmp_path / "id.toml"), timeout=120)
    assert q.returncode == 0, q.stderr
    rep = json.loads((tmp_path / "id.json").read_text())
    fits = {k: v["value"] for k, v in rep["fits"].items()}
    assert fits["cd0"] == pytest.approx(0.282, rel=0.15)
    assert fits["tau_bank_s"] == pytest.approx(0.5, rel=0.15)
    assert "thrust_max_n" in fits or "base's 6 N kept" in rep["refused"]["thrust_max_n"]
    # replay reads PX4's ULog too: the same scenario, raised as flown, rebuilds the flight's commands
    r = apf("replay", str(ulg), "--mission", "px4-figure8", "--alt-offset", "35", "--airframe", str(f), "--out",
            str(tmp_path / "replay"), timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    rs = json.loads((tmp_path / "replay" / "summary.json").read_text())
    assert rs["format"] == "ulog" and rs["mission"]["waypoints_reached_in_replay"] == 8
    assert rs["commands"]["bank_rad"]["compared"] > 1000 and rs["commands"]["bank_rad"]["rms_diff"] < 0.12  # 0.071
    assert rs["commands"]["thrust"]["rms_diff"] < 0.06


@needs_px4
@pytest.mark.skipif(not available(), reason="the compiled guidance is an optional extra (apf-mav[fast])")
def test_px4_flies_the_figure_eight_with_the_compiled_guidance(tmp_path: Path) -> None:
    """--guidance compiled on PX4 (issue 12): the SIH airplane's profile (cruise speed, fly-by turns) flown by the
    compiled step in OFFBOARD, every lap-2 waypoint within 5 m; the log's flight note says so."""
    p = apf("sitl", "px4-figure8", "--px4", str(PX4), "--guidance", "compiled", "--out", str(tmp_path / "out"),
            "--quiet", timeout=420)  # fmt: skip
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert p.returncode == 0, p.stderr[-2000:] + str(s["failures"])
    assert all(w["closest_approach_m"] <= 5.0 for w in s["waypoints"][4:])
    assert b" jit" in (tmp_path / "out" / "flight.tlog").read_bytes()
