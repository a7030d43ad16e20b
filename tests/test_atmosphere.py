"""The right airspeed (issue 16): equivalent airspeed for the limits and the drag, true airspeed for the motion.

The ISA against the 1976 standard's own table, the plant at altitude against closed-form trim and turns, the
guidance's use of each, and the loop over MAVLink at 2500 m: the plant thins the air, reports the equivalent
airspeed as ArduPilot SITL and PX4 SIH do, the bridge recovers the true one, and the flight is the offline one.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from importlib import resources
from pathlib import Path

import pytest

from apf_mav.core.atmosphere import density_kgpm3, density_ratio, eas_to_tas
from apf_mav.core.gains import Gains
from apf_mav.core.law import command_law, goal_inside_turn_circle, tas_factor, turn_radius_m
from apf_mav.core.types import VehicleEstimate
from apf_mav.drivers.observer import Telemetry
from apf_mav.drivers.sim import fly
from apf_mav.drivers.sitl import held_scenario
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.formats.scenario import load_scenario
from apf_mav.formats.trajectory import read_csv
from apf_mav.mavlink.messages import Attitude, GlobalPositionInt, GpsGlobalOrigin, LocalPositionNed, VfrHud
from sitl_plant.dynamics import Dynamics, PlantState

ROOT = Path(__file__).resolve().parent.parent

# U.S. Standard Atmosphere 1976, Table I (geometric altitude, m -> density, kg/m^3)
ISA_1976 = [(0.0, 1.2250), (1000.0, 1.1117), (2000.0, 1.0066), (3000.0, 0.90925), (5000.0, 0.73643),
            (8000.0, 0.52579), (11000.0, 0.36480), (15000.0, 0.19476), (20000.0, 0.088910)]  # fmt: skip


@pytest.mark.parametrize(("alt", "rho"), ISA_1976)
def test_isa_density_is_the_1976_standard(alt: float, rho: float) -> None:
    assert density_kgpm3(alt) == pytest.approx(rho, rel=2e-4)


def test_eas_to_tas_grows_with_altitude_and_is_one_where_nothing_is_known() -> None:
    ratios = [eas_to_tas(h) for h in range(0, 20001, 500)]
    assert ratios == sorted(ratios) and ratios[0] == 1.0
    assert eas_to_tas(2000.0) == pytest.approx(1.1032, abs=1e-4)
    assert eas_to_tas(float("nan")) == 1.0 and density_ratio(float("inf")) == 1.0
    assert density_ratio(-5000.0) == density_ratio(-1000.0) and density_ratio(40000.0) == density_ratio(20000.0)


def test_the_plant_at_altitude_trims_at_the_equivalent_airspeed_and_turns_at_the_true_one() -> None:
    """Closed form: drag is q S (CD0 + k CL^2) with q = rho0 EAS^2 / 2, so the trim thrust at altitude for true
    airspeed v is the sea-level one at v sqrt(sigma); the turn rate is g tan(phi) / v_true."""
    af = builtin_airframe("aerosonde")
    high = Dynamics(af, origin_alt_m=2500.0)
    sea = Dynamics(af)
    v, down = 20.0, -100.0
    sigma = density_ratio(2600.0)
    assert high.sigma(down) == pytest.approx(sigma, rel=1e-12)
    thr = high.trim_thrust_n(v, down_m=down)
    assert thr == pytest.approx(sea.trim_thrust_n(v * math.sqrt(sigma)), rel=1e-12)
    s = PlantState(0.0, 0.0, down, 0.0, v, 0.0, 0.0, thr)
    assert high.eas_mps(s) == pytest.approx(v * math.sqrt(sigma), rel=1e-12)
    assert high.true_airspeed_mps(high.eas_mps(s), down) == pytest.approx(v, rel=1e-14)  # the one conversion back
    assert sea.true_airspeed_mps(17.0, down) == 17.0 and sea.eas_mps(s) == v  # constant density: the same speed
    assert high.derivatives(s, thr, 0.0, 0.0)[4] == pytest.approx(0.0, abs=1e-9)  # steady: eq. (1) = 0
    bank = math.radians(25.0)
    turning = s._replace(bank_rad=bank, thrust_n=high.trim_thrust_n(v, 0.0, bank, down))
    d = high.derivatives(turning, turning.thrust_n, bank, 0.0)
    assert d[3] == pytest.approx(af.gravity_mps2 * math.tan(bank) / v, rel=1e-12)  # the true airspeed's rate
    assert d[4] == pytest.approx(0.0, abs=1e-9)
    assert math.hypot(d[0], d[1]) == pytest.approx(v, rel=1e-12)  # the path is flown at the true airspeed


def test_the_bridge_takes_the_true_airspeed_from_the_altitude_it_is_told() -> None:
    """VFR_HUD's airspeed is equivalent (ArduPilot, PX4): the estimate carries the ISA's factor at
    GLOBAL_POSITION_INT's altitude AMSL, or 1 with ``isa`` off (the paper's constant density)."""
    for isa, want in ((True, eas_to_tas(2100.0)), (False, 1.0)):
        tel = Telemetry(target_system=1, isa=isa)
        for rec in (Attitude(1.0, 0.1, 0.02, 0.5, 1, 1),
                    LocalPositionNed(1.0, 10.0, 20.0, -100.0, 15.0, 0.0, 0.0, 1, 1),
                    GlobalPositionInt(1.0, -35.0, 149.0, 2100.0, 15.0, 0.0, 0.0, 1, 1),
                    VfrHud(14.0, 15.0, 40, 1, 1)):  # fmt: skip
            tel.update(rec, 0.0)
        est = tel.estimate()
        assert est is not None
        assert est.airspeed_mps == 14.0
        assert est.eas2tas == pytest.approx(want, rel=1e-9)
        tel.update(GpsGlobalOrigin(-35.0, 149.0, 1950.0, 1, 1), 0.0)  # the origin's altitude goes with the fix
        est = tel.estimate()
        assert est is not None and est.eas2tas == pytest.approx(eas_to_tas(2050.0) if isa else 1.0, rel=1e-9)


def test_the_turn_circle_and_the_rates_are_the_true_airspeeds() -> None:
    af = builtin_airframe("aerosonde")
    g = Gains()
    r = eas_to_tas(3000.0)
    sea = VehicleEstimate(0.0, 0.0, 0.0, -100.0, 0.0, 20.0, 0.0, 0.0)
    high = sea._replace(eas2tas=r)
    # a goal due east of an aircraft heading north: inside the right-turn circle when nearer than two radii;
    # this one lies between the equivalent airspeed's circle and the true airspeed's
    r_eas, r_tas = turn_radius_m(af, 20.0), turn_radius_m(af, 20.0 * r)
    goal = (0.0, r_eas + r_tas, -100.0)
    assert not goal_inside_turn_circle(af, sea, 20.0, 1.0, goal)
    assert goal_inside_turn_circle(af, sea, 20.0 * r, 1.0, goal)
    toward = (0.0, 10.0, 0.0)  # U straight at it: the hold keeps the heading only where the turn cannot reach it
    assert command_law(af, g, sea, toward, goal).bank_rad > 0.1
    assert command_law(af, g, high, toward, goal).bank_rad == 0.0
    # eq. (23): the bank for a heading error grows with the true airspeed; the thrust is the equivalent one's
    u = (10.0, 3.0, 0.0)
    low_cmd = command_law(af, g, sea, u, None)
    high_cmd = command_law(af, g, high, u, None)
    assert abs(high_cmd.bank_rad) > abs(low_cmd.bank_rad)
    assert math.tan(high_cmd.bank_rad) == pytest.approx(math.tan(low_cmd.bank_rad) * r, rel=1e-9)
    assert high_cmd.thrust_n == pytest.approx(low_cmd.thrust_n, rel=0.05)


def test_a_factor_that_is_not_a_sane_number_counts_as_one() -> None:
    """tas_factor: NaN, zero, negative or absurd (an estimate from a broken edge) is sea level, never a NaN command."""
    af = builtin_airframe("aerosonde")
    est = VehicleEstimate(0.0, 0.0, 0.0, -100.0, 0.0, 20.0, 0.0, 0.0)
    ref = command_law(af, Gains(), est, (10.0, 3.0, -1.0), None)
    for bad in (float("nan"), float("inf"), 0.0, -1.2, 0.3, 7.0):
        assert tas_factor(est._replace(eas2tas=bad)) == 1.0
        assert command_law(af, Gains(), est._replace(eas2tas=bad), (10.0, 3.0, -1.0), None) == ref
    assert tas_factor(est._replace(eas2tas=1.2)) == 1.2


def _scenario_at(tmp_path: Path, name: str, alt: float) -> Path:
    """The built-in scenario ``name`` with ``[atmosphere] model = "isa"`` at ``alt`` m AMSL, as a file."""
    text = (resources.files("apf_mav") / "scenarios" / f"{name}.toml").read_text(encoding="utf-8")
    path = tmp_path / f"{name}-isa.toml"
    path.write_text(text + f'\n[atmosphere]\nmodel = "isa"\norigin_alt_m = {alt!r}\n', encoding="utf-8")
    return path


@pytest.mark.parametrize("name", ["paper-figure8", "arduplane-figure8"])
def test_high_altitude_flights_keep_the_bars_in_equivalent_airspeed(tmp_path: Path, name: str) -> None:
    """At 3000 m the true airspeed is 16 % above the equivalent: the limits hold in equivalent airspeed (what
    stalls), every waypoint within 5 m."""
    sc = load_scenario(_scenario_at(tmp_path, name, 3000.0))
    assert sc.origin_alt_m == 3000.0
    rows = fly(sc)
    v_min = sc.airframe.speed_min_mps
    assert min(r.speed_mps for r in rows if r.t_s >= 2.0) >= v_min
    assert rows[-1].wp_index == len(sc.mission)
    for wp in sc.mission.waypoints_ned:
        assert min(math.dist((r.north_m, r.east_m, -r.alt_m), wp) for r in rows) <= 5.0
    sea = fly(replace(sc, origin_alt_m=None))
    path = sum(math.dist(a[1:4], b[1:4]) for a, b in zip(rows, rows[1:]))
    path_sea = sum(math.dist(a[1:4], b[1:4]) for a, b in zip(sea, sea[1:]))
    assert rows[-1].t_s < sea[-1].t_s and path > 0.98 * path_sea  # the same air path, flown faster over ground


def test_an_isa_scenario_over_mavlink_is_the_offline_flight(tmp_path: Path) -> None:
    """``apf-mav sitl`` at 2500 m: the plant thins the air and reports equivalent airspeed, the bridge (ISA) takes
    the true airspeed from GLOBAL_POSITION_INT's altitude, and the flight is the offline one but for float32
    telemetry; its flight note says ISA (no ``-C``), and replay rebuilds every command bit for bit."""
    path = _scenario_at(tmp_path, "paper-figure8", 2500.0)
    out = tmp_path / "sitl"
    p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "sitl", str(path), "--lockstep", "--out", str(out),
                        "--quiet"], capture_output=True, text=True, timeout=180, cwd=ROOT)  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"], summary["failures"]
    sitl = {round(r[0], 3): r for r in read_csv(out / "trajectory.csv")}
    rows = fly(held_scenario(load_scenario(path)))  # the mission as the plant holds it, about its home at 2500 m
    worst = max(math.dist(r[1:4], sitl[round(r[0], 3)][1:4]) for r in rows if round(r[0], 3) in sitl)
    assert worst < 1e-3  # 3.0e-4 m measured: float32 telemetry, the ISA factor from float32 altitude too
    rp = subprocess.run([sys.executable, "-m", "apf_mav.cli", "replay", str(out / "flight.tlog"), "--out",
                         str(tmp_path / "replay")], capture_output=True, text=True, timeout=120, cwd=ROOT)  # fmt: skip
    assert rp.returncode == 0, rp.stderr
    c = json.loads((tmp_path / "replay" / "summary.json").read_text())["commands"]
    sent = c["own_set_attitude_target"]
    assert sent > 1000 and c["exact_float32"] == {"matches": sent, "of": sent}


def test_a_wrong_atmosphere_is_one_line(tmp_path: Path) -> None:
    path = _scenario_at(tmp_path, "paper-figure8", 2500.0)
    path.write_text(path.read_text().replace('model = "isa"', 'model = "thin"'))
    p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "sim", str(path), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)  # fmt: skip
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "atmosphere.model" in p.stderr
    q = subprocess.run([sys.executable, "-m", "sitl_plant.cli", "--atmosphere", "thin"], capture_output=True,
                       text=True, timeout=60, cwd=ROOT)  # fmt: skip
    assert q.returncode == 2 and "--atmosphere" in q.stderr
