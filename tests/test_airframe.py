import math
from pathlib import Path

import pytest

from apf_mav.core.airframe import gamma_from_pitch, pitch_from_gamma
from apf_mav.errors import InputError
from apf_mav.formats.airframes import airframe_to_toml, builtin_airframe, load_airframe


def test_aerosonde_table1_values():
    a = builtin_airframe()
    assert a.mass_kg == 13.5
    assert a.wing_area_m2 == 1.5
    assert a.cd0 == 0.043
    assert a.thrust_max_n == 200.0
    assert a.speed_min_mps == 12.0
    assert math.degrees(a.bank_max_rad) == pytest.approx(30.0)
    assert math.degrees(a.gamma_min_rad) == pytest.approx(-20.0)


def test_stall_speed_from_eq8():
    a = builtin_airframe()
    # eq. (8) by hand: sqrt(2 m g / (rho C_L S)) = sqrt(2*13.5*9.80665 / (1.211*1.5*1.5))
    assert a.stall_speed_mps == pytest.approx(9.8578, abs=1e-3)
    assert a.stall_speed_mps < a.speed_min_mps


def test_induced_drag_factor_from_aspect_ratio():
    a = builtin_airframe()
    ar = 2.9**2 / 1.5
    assert a.induced_drag_k == pytest.approx(1 / (math.pi * 0.8 * ar))


def test_drag_eq6_by_hand():
    a = builtin_airframe()
    v, n = 15.0, 1.2
    parasitic = 0.5 * 1.211 * v**2 * 1.5 * 0.043
    induced = 2 * a.induced_drag_k * n**2 * (13.5 * a.gravity_mps2) ** 2 / (1.211 * v**2 * 1.5)
    assert a.drag_n(v, n) == pytest.approx(parasitic + induced, rel=1e-12)


def test_toml_override_over_base(tmp_path: Path):
    f = tmp_path / "fast.toml"
    f.write_text('base = "aerosonde"\nmass_kg = 20.0\nbank_max_deg = 45\nbank_min_deg = -45\n')
    a = load_airframe(f)
    assert a.mass_kg == 20.0
    assert a.name == "fast"
    assert math.degrees(a.bank_max_rad) == pytest.approx(45.0)
    assert a.stall_speed_mps == pytest.approx(math.sqrt(2 * 20 * a.gravity_mps2 / (1.211 * 1.5 * 1.5)))
    assert a.cd0 == 0.043  # untouched


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('base = "aerosonde"\nmass_kg = -1.0\n', "mass_kg must be positive, got -1.0"),
        ('base = "aerosonde"\nmass_kg = "heavy"\n', "mass_kg must be a finite number"),
        ('base = "aerosonde"\nwingspan = 3\n', "unknown airframe field 'wingspan'"),
        ('base = "aerosonde"\nmass_kg = nan\n', "mass_kg must be a finite number"),
        ("mass_kg = 1.0\n", "missing airframe field"),
        ('base = "cessna"\n', "unknown built-in airframe 'cessna'"),
        ("mass_kg = [", "malformed TOML"),
    ],
)
def test_bad_airframe_files(tmp_path: Path, text: str, needle: str):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(InputError) as exc:
        load_airframe(f)
    assert needle in str(exc.value)
    assert "\n" not in str(exc.value)


def test_missing_airframe_file(tmp_path: Path):
    with pytest.raises(InputError, match="no such file"):
        load_airframe(tmp_path / "nope.toml")


def test_to_toml_round_trip(tmp_path: Path):
    from dataclasses import replace

    a = replace(builtin_airframe(), mass_kg=17.25, pitch_offset_rad=math.radians(2.5), induced_drag_k_override=0.05)
    f = tmp_path / "dumped.toml"
    f.write_text(airframe_to_toml(a))
    b = load_airframe(f)
    for key in ("mass_kg", "cd0", "thrust_max_n", "tau_bank_s", "induced_drag_k", "stall_speed_mps"):
        assert getattr(b, key) == getattr(a, key)
    assert b.bank_max_rad == pytest.approx(a.bank_max_rad, abs=1e-15)
    assert b.pitch_offset_rad == pytest.approx(a.pitch_offset_rad, abs=1e-15)


def test_stall_speed_can_be_given_instead_of_cl_max(tmp_path: Path):
    f = tmp_path / "mine.toml"
    f.write_text('base = "aerosonde"\nmass_kg = 4.0\nwing_area_m2 = 0.6\nstall_speed_mps = 11.0\n'
                 'speed_min_mps = 13.0\n')  # fmt: skip
    a = load_airframe(f)
    assert a.stall_speed_mps == pytest.approx(11.0)
    f.write_text('base = "aerosonde"\nstall_speed_mps = 11.0\ncl_max = 1.2\n')
    with pytest.raises(InputError, match="not both"):
        load_airframe(f)


def test_the_readme_airframe_example_loads(tmp_path: Path):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme.split("### Airframes", 1)[1].split("```toml", 1)[1].split("```", 1)[0]
    f = tmp_path / "my-plane.toml"
    f.write_text(block)
    a = load_airframe(f)
    assert a.name == "my-plane"
    assert a.stall_speed_mps == pytest.approx(11.0)
    assert math.degrees(a.pitch_offset_rad) == pytest.approx(3.0)


# ------------------------------------------------------------------ the lift curve and the pitch (issue 11)
def test_angle_of_attack_closed_form_for_the_arduplane_plane():
    af = builtin_airframe("arduplane-sitl-plane")
    for v, expect_deg in ((22.0, -3.43), (15.0, -2.02)):  # (m g / (q S) - CL0) / CL_alpha, by hand
        q_s = 0.5 * 1.225 * v * v * 0.45
        by_hand = (2.0 * 9.80665 / q_s - 0.56) / 6.9
        assert af.alpha_rad(v) == pytest.approx(by_hand, rel=1e-12)
        assert math.degrees(af.alpha_rad(v)) == pytest.approx(expect_deg, abs=0.01)
    assert af.alpha_rad(22.0, 2.0) > af.alpha_rad(22.0)  # a 60 deg turn needs more lift


def test_pitch_from_gamma_adds_alpha_clamps_and_inverts():
    af = builtin_airframe("arduplane-sitl-plane")
    g = math.radians(5.0)
    assert pitch_from_gamma(af, g, 22.0) == pytest.approx(g + af.alpha_rad(22.0))
    assert gamma_from_pitch(af, pitch_from_gamma(af, g, 22.0), 22.0) == pytest.approx(g)
    assert pitch_from_gamma(af, g, 7.0, 3.0) == af.pitch_limits_rad[1] == pytest.approx(math.radians(25.0))
    assert pitch_from_gamma(af, -0.5, 30.0) == af.pitch_limits_rad[0] == pytest.approx(math.radians(-20.0))
    assert pitch_from_gamma(af, g) == pytest.approx(g + math.radians(-3.4))  # no airspeed: the constant offset


def test_without_a_lift_curve_the_constant_offset_stays():
    af = builtin_airframe()  # the paper's Aerosonde: no cl0 / cl_alpha
    assert not af.lift_curve and af.speed_cruise_mps is None
    assert pitch_from_gamma(af, 0.1, 25.0) == pytest.approx(0.1 + af.pitch_offset_rad)
    assert gamma_from_pitch(af, 0.1, 25.0) == pytest.approx(0.1 - af.pitch_offset_rad)


def test_the_new_keys_round_trip_through_toml(tmp_path: Path):
    af = builtin_airframe("arduplane-sitl-plane")
    f = tmp_path / "a.toml"
    f.write_text(airframe_to_toml(af))
    back = load_airframe(f)
    assert back == af and back.speed_cruise_mps == 22.0 and back.cl0 == 0.56
    assert back.pitch_limits_rad == pytest.approx((math.radians(-20.0), math.radians(25.0)))


def test_the_px4_sih_airplane_profile_matches_sih_level_flight() -> None:
    """px4-sih-airplane against SIH's own level-flight trim (a port of sih.cpp and aero.hpp, checked against the
    SITL binary: throttle 0.605 predicted, 0.601-0.610 flown): thrust needed within 8 % from 8 to 13.7 m/s (the
    fit's error), the top level speed at full thrust within 0.3 m/s, and the stall at SIH's CL max."""
    af = builtin_airframe("px4-sih-airplane")
    for v, sih_thrust_n in ((8.0, 2.851), (10.0, 3.818), (12.0, 4.929), (13.73, 6.0)):
        assert af.drag_n(v, 1.0) == pytest.approx(sih_thrust_n, rel=0.08)
    top = next(v / 100 for v in range(1000, 2000) if af.drag_n(v / 100, 1.0) > af.thrust_max_n)
    assert abs(top - 13.73) < 0.3
    assert af.stall_speed_mps == pytest.approx(4.20, abs=0.05)
    assert af.speed_cruise_mps is not None and af.speed_cruise_mps < top  # FW_AIRSPD_TRIM (15) is out of reach
