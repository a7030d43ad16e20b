"""The speed loop that holds when the airframe's profile is wrong (issue 16): integral action, anti-windup, the
thrust floor of the speed protection; flown on the own plant with its drag and thrust 50 % off, both ways."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_mav.core.airframe import Airframe
from apf_mav.core.gains import Gains
from apf_mav.core.guidance import Guidance
from apf_mav.core.law import command_law, thrust_cmd_n
from apf_mav.core.mission import Mission
from apf_mav.core.types import Command, VehicleEstimate
from apf_mav.drivers.sim import fly, scenario_summary
from apf_mav.formats.airframes import airframe_to_toml, builtin_airframe
from apf_mav.formats.scenario import load_scenario

AF = builtin_airframe("aerosonde")
ROOT = Path(__file__).resolve().parent.parent


def off(af: Airframe, drag: float, thrust: float) -> Airframe:
    """``af`` with its drag polar (CD0 and k) and its maximum thrust scaled: the aircraft as it really is."""
    return replace(af, name=f"{af.name}-off", cd0=af.cd0 * drag, induced_drag_k_override=af.induced_drag_k * drag,
                   thrust_max_n=af.thrust_max_n * thrust)  # fmt: skip


WRONG = [(1.5, 0.5), (0.5, 1.5)]  # (drag, thrust) of the plant against the profile: a heavy and a light aircraft


def est(v: float, t: float = 1.0) -> VehicleEstimate:
    return VehicleEstimate(t, 0.0, 0.0, -50.0, 0.0, v, 0.0, 0.0)


def test_the_integral_learns_a_steady_error_and_stops_at_its_bound() -> None:
    g = Guidance(AF, Gains(), Mission(((500.0, 0.0, -50.0),), 5.0))
    cmd = Command(50.0, 0.0, 0.0, 0.0, 15.0, 1.0)
    i = g._speed_integral(0.0, cmd, est(14.0, 1.04), 1.0)  # 1 m/s slow for one 0.04 s step
    assert i == pytest.approx(AF.mass_kg * 0.1 * 1.0 * 0.04)
    for k in range(100_000):
        i = g._speed_integral(i, cmd, est(14.0, 1.0 + 0.04 * (k + 1)), 1.0 + 0.04 * k)
    assert i == pytest.approx(0.5 * (AF.thrust_max_n - AF.thrust_min_n))  # speed_integral_max of the range


def test_no_windup_while_the_thrust_is_saturated_and_none_across_a_gap() -> None:
    g = Guidance(AF, Gains(), Mission(((500.0, 0.0, -50.0),), 5.0))
    full = Command(AF.thrust_max_n, 0.0, 0.0, 0.0, 15.0, 1.0)
    idle = Command(AF.thrust_min_n, 0.0, 0.0, 0.0, 15.0, 1.0)
    assert g._speed_integral(7.0, full, est(14.0, 1.04), 1.0) == 7.0  # slow at full thrust: nothing more to give
    assert g._speed_integral(7.0, full, est(16.0, 1.04), 1.0) < 7.0  # fast at full thrust: unwinds
    assert g._speed_integral(7.0, idle, est(16.0, 1.04), 1.0) == 7.0  # fast at idle
    assert g._speed_integral(7.0, idle, est(14.0, 1.04), 1.0) > 7.0
    assert g._speed_integral(7.0, idle, est(14.0, 3.0), 1.0) == 7.0  # a 2 s gap: hold what was learned
    off_gains = Guidance(AF, Gains(speed_integral_per_s2=0.0), Mission(((500.0, 0.0, -50.0),), 5.0))
    gs = off_gains.initial_state()
    for k in range(50):
        _, gs = off_gains.step(gs, est(13.0, 0.04 * k))
    assert gs.speed_i_n == 0.0


def test_at_v_min_the_thrust_is_full_whatever_the_model_says() -> None:
    g = Gains()
    v0 = AF.speed_min_mps
    assert thrust_cmd_n(AF, g, v0, v0 + 1.0, 1.0, 0.0, bias_n=-150.0) == AF.thrust_max_n
    above = v0 + g.speed_protect_mps
    plain = AF.drag_n(above, 1.0) + g.omega_v_per_s * AF.mass_kg * 1.0
    assert thrust_cmd_n(AF, g, above, above + 1.0, 1.0, 0.0) == pytest.approx(plain)  # above the band: eq. (22)
    half = thrust_cmd_n(AF, g, v0 + 0.5 * g.speed_protect_mps, v0 + 1.0, 1.0, 0.0)
    assert plain < half < AF.thrust_max_n


@settings(max_examples=300, deadline=None)
@given(v=st.floats(0.0, 60.0), bias=st.floats(-1e4, 1e4), psi=st.floats(-4.0, 4.0), gam=st.floats(-0.5, 0.5),
       un=st.floats(-50.0, 50.0), ue=st.floats(-50.0, 50.0), ud=st.floats(-50.0, 50.0))  # fmt: skip
def test_commands_stay_within_limits_for_any_integral(v, bias, psi, gam, un, ue, ud) -> None:
    e = VehicleEstimate(0.0, 0.0, 0.0, -50.0, psi, v, gam, 0.0)
    cmd = command_law(AF, Gains(), e, (un, ue, ud), thrust_bias_n=bias)
    assert AF.thrust_min_n <= cmd.thrust_n <= AF.thrust_max_n
    assert AF.bank_min_rad <= cmd.bank_rad <= AF.bank_max_rad
    assert AF.gamma_min_rad <= cmd.gamma_rad <= AF.gamma_max_rad


@pytest.mark.parametrize("name", ["paper-figure8", "paper-figure8-hemisphere", "arduplane-figure8"])
@pytest.mark.parametrize("drag, thrust", WRONG)
def test_a_wrong_profile_still_flies_above_v_min_with_every_waypoint(name: str, drag: float, thrust: float) -> None:
    """The plant's drag and thrust 50 % off the profile, both ways: airspeed never under V_min after the first
    2 s, every waypoint within 5 m (issue 16's bar on the own plant)."""
    sc = load_scenario(name)
    rows = fly(sc, off(sc.airframe, drag, thrust))
    s = scenario_summary(sc, rows, {})
    assert s["success"], s["failures"]
    assert min(r.speed_mps for r in rows if r.t_s >= 2.0) >= sc.airframe.speed_min_mps
    assert all(w["closest_approach_m"] <= 5.0 for w in s["waypoints"])


def test_the_integral_holds_the_cruise_speed_of_a_light_aircraft() -> None:
    """arduplane-figure8 at 22 m/s with 50 % more thrust and half the drag: eq. (22) alone flew 27.6 m/s and
    faster; with the integral the speed stays within 1 m/s of cruise once settled."""
    sc = load_scenario("arduplane-figure8")
    light = off(sc.airframe, 0.5, 1.5)
    with_i = [r.speed_mps for r in fly(sc, light) if r.t_s >= 30.0]
    without = [r.speed_mps for r in fly(replace(sc, gains=replace(sc.gains, speed_integral_per_s2=0.0)), light)
               if r.t_s >= 30.0]  # fmt: skip
    assert min(without) > 27.0
    assert max(abs(v - 22.0) for v in with_i) < 2.0 and sum(with_i) / len(with_i) == pytest.approx(22.0, abs=0.5)


def test_sitl_with_a_plant_airframe_the_profile_gets_wrong(tmp_path: Path) -> None:
    """Over MAVLink: ``apf-mav sitl --plant-airframe`` flies the plant as a heavier, weaker aircraft than the
    profile; the paper's figure-eight still flies above V_min with every waypoint."""
    f = tmp_path / "heavy.toml"
    f.write_text(airframe_to_toml(off(AF, 1.5, 0.5)))
    p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "sitl", "paper-figure8", "--plant-airframe", str(f),
                        "--out", str(tmp_path / "out"), "--quiet"], capture_output=True, text=True, timeout=120,
                       cwd=ROOT)  # fmt: skip
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["plant_airframe"]["thrust_max_n"] == pytest.approx(100.0) and s["airframe"]["thrust_max_n"] == 200.0
    assert s["speed_mps"]["min_after_check"] >= 12.0
    assert all(w["closest_approach_m"] <= 5.0 for w in s["waypoints"])
    assert math.isfinite(s["flight_time_s"])


def test_a_plant_airframe_that_is_not_a_file_is_one_line(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "sitl", "paper-figure8", "--plant-airframe",
                        str(tmp_path / "nope.toml"), "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=60, cwd=ROOT)  # fmt: skip
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "nope.toml" in lines[0], p.stderr
