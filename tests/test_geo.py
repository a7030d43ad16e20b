"""Geodetic <-> local NED, against published and independently computed values."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from apf_mav.core.geo import (
    GeoOrigin,
    alt_rel_from_down,
    deg_from_e7,
    down_from_alt_rel,
    e7_from_deg,
    geodetic_to_ned,
    m_from_mm,
    ned_to_geodetic,
    origin_from_mavlink,
)
from apf_mav.errors import InputError

HOME = GeoOrigin(-35.363261, 149.165230, 584.0)  # ArduPilot's SITL test field (CMAC)
HOME_SEA_LEVEL = GeoOrigin(HOME.lat_deg, HOME.lon_deg, 0.0)


def test_one_millidegree_at_the_test_field() -> None:
    # Geodesic lengths on WGS-84 (Vincenty, e.g. pymap3d.vincenty.vdist) from -35.363261, 149.165230:
    # 1e-3 deg of latitude north = 110.9472 m, 1e-3 deg of longitude east = 90.8829 m.
    n, e, d = geodetic_to_ned(HOME.lat_deg + 1e-3, HOME.lon_deg, 0.0, HOME_SEA_LEVEL)
    assert n == pytest.approx(110.9472, abs=1e-3) and e == 0.0 and d == 0.0
    n, e, d = geodetic_to_ned(HOME.lat_deg, HOME.lon_deg + 1e-3, 0.0, HOME_SEA_LEVEL)
    assert e == pytest.approx(90.8829, abs=1e-3) and n == 0.0
    # negative offsets go south and west
    n, e, _ = geodetic_to_ned(HOME.lat_deg - 1e-3, HOME.lon_deg - 1e-3, 584.0, HOME)
    assert n == pytest.approx(-110.957, abs=1e-3) and e == pytest.approx(-90.891, abs=1e-3)


@pytest.mark.parametrize(
    ("lat_deg", "m_per_deg_lat", "m_per_deg_lon"),
    [  # the WGS-84 table of degree lengths (e.g. Wikipedia, "Latitude": length of a degree)
        (0.0, 110_574.0, 111_320.0),
        (30.0, 110_852.0, 96_486.0),
        (45.0, 111_132.0, 78_847.0),
        (60.0, 111_412.0, 55_800.0),
    ],
)
def test_degree_lengths_match_the_published_table(lat_deg: float, m_per_deg_lat: float, m_per_deg_lon: float) -> None:
    origin = GeoOrigin(lat_deg, 10.0, 0.0)
    n, _, _ = geodetic_to_ned(lat_deg + 1e-4, 10.0, 0.0, origin)
    _, e, _ = geodetic_to_ned(lat_deg, 10.0 + 1e-4, 0.0, origin)
    assert n * 1e4 == pytest.approx(m_per_deg_lat, abs=1.0)
    assert e * 1e4 == pytest.approx(m_per_deg_lon, abs=1.0)


def test_altitude_sign_down_is_below_the_origin() -> None:
    assert geodetic_to_ned(HOME.lat_deg, HOME.lon_deg, 684.0, HOME) == (0.0, 0.0, -100.0)
    assert geodetic_to_ned(HOME.lat_deg, HOME.lon_deg, 574.0, HOME) == (0.0, 0.0, 10.0)
    assert ned_to_geodetic(0.0, 0.0, -50.0, HOME)[2] == 634.0


def test_down_is_the_altitude_difference_far_from_the_origin() -> None:
    # 5 km away at the origin's altitude is still down = 0 (no earth-curvature drop), as in the autopilots.
    lat, lon, alt = ned_to_geodetic(3000.0, 4000.0, 0.0, HOME)
    assert alt == HOME.alt_m
    assert geodetic_to_ned(lat, lon, HOME.alt_m, HOME)[2] == 0.0


def test_round_trip_within_a_millimetre_over_5_km() -> None:
    for bearing_deg in range(0, 360, 15):
        b = math.radians(bearing_deg)
        ned = (5000.0 * math.cos(b), 5000.0 * math.sin(b), -120.0)
        back = geodetic_to_ned(*ned_to_geodetic(*ned, HOME), HOME)
        assert math.dist(back, ned) < 1e-3


def test_distances_agree_with_the_wgs84_geodesic() -> None:
    vincenty = pytest.importorskip("pymap3d.vincenty")  # an independent WGS-84 implementation
    for bearing_deg in range(0, 360, 45):
        b = math.radians(bearing_deg)
        lat, lon, _ = ned_to_geodetic(5000.0 * math.cos(b), 5000.0 * math.sin(b), 0.0, HOME_SEA_LEVEL)
        dist, _ = vincenty.vdist(HOME.lat_deg, HOME.lon_deg, lat, lon)
        assert float(dist) == pytest.approx(5000.0, rel=2e-4)  # the flat-earth bound in the docstring
    for dn, de in ((1000.0, 0.0), (0.0, 1000.0), (-1000.0, 0.0), (0.0, -1000.0)):
        lat, lon, _ = ned_to_geodetic(dn, de, 0.0, HOME_SEA_LEVEL)
        dist, _ = vincenty.vdist(HOME.lat_deg, HOME.lon_deg, lat, lon)
        assert float(dist) == pytest.approx(1000.0, abs=1e-3)  # along a meridian or a parallel: exact


def test_across_the_antimeridian() -> None:
    origin = GeoOrigin(-16.5, 179.9995, 10.0)  # Fiji
    n, e, _ = geodetic_to_ned(-16.5, -179.9995, 10.0, origin)
    assert n == 0.0 and e == pytest.approx(106.7, abs=0.1)
    lat, lon, _ = ned_to_geodetic(0.0, e, 0.0, origin)
    assert lon == pytest.approx(-179.9995, abs=1e-9)


@given(
    lat0=st.floats(-85.0, 85.0),
    lon0=st.floats(-180.0, 180.0),
    alt0=st.floats(-400.0, 9000.0),
    north=st.floats(-5000.0, 5000.0),
    east=st.floats(-5000.0, 5000.0),
    down=st.floats(-3000.0, 500.0),
)
def test_round_trip_property(lat0: float, lon0: float, alt0: float, north: float, east: float, down: float) -> None:
    origin = GeoOrigin(lat0, lon0, alt0)
    lat, lon, alt = ned_to_geodetic(north, east, down, origin)
    assert -180.0 <= lon < 180.0
    back = geodetic_to_ned(lat, lon, alt, origin)
    assert math.dist(back, (north, east, down)) < 1e-3


def test_mavlink_integer_units() -> None:
    assert deg_from_e7(-353632610) == pytest.approx(-35.363261, abs=1e-12)
    assert e7_from_deg(149.165230) == 1491652300
    assert e7_from_deg(deg_from_e7(-353632611)) == -353632611
    assert m_from_mm(584090) == pytest.approx(584.09)
    assert origin_from_mavlink(-353632610, 1491652300, 584000) == HOME


@pytest.mark.parametrize(
    ("args", "field"),
    [
        ((math.nan, 149.0, 0.0), "origin.lat_deg"),
        ((-35.0, math.inf, 0.0), "origin.lon_deg"),
        ((-35.0, 149.0, math.nan), "origin.alt_m"),
        ((90.0, 0.0, 0.0), "origin.lat_deg"),
        ((0.0, 181.0, 0.0), "origin.lon_deg"),
    ],
)
def test_bad_origin_is_one_line(args: tuple[float, float, float], field: str) -> None:
    with pytest.raises(InputError, match=f"^{field}: ") as exc:
        GeoOrigin(*args)
    assert "\n" not in str(exc.value)


def test_altitude_above_home_from_down_about_another_origin() -> None:
    """A relative-altitude item's z: the origin 10 m above home, a point 30 m below the origin's level is
    20 m below home; and back."""
    origin, home = GeoOrigin(-35.36, 149.16, 594.0), GeoOrigin(-35.36, 149.16, 584.0)
    assert alt_rel_from_down(30.0, origin, home) == pytest.approx(-20.0)
    assert alt_rel_from_down(-50.0, origin, home) == pytest.approx(60.0)
    assert down_from_alt_rel(60.0, origin, home) == pytest.approx(-50.0)
    for down in (-123.4, 0.0, 7.5):
        assert down_from_alt_rel(alt_rel_from_down(down, origin, home), origin, home) == pytest.approx(down, abs=1e-9)
