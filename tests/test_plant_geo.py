"""The plant's flat-earth NED <-> geodetic pair against known values."""

from __future__ import annotations

import math

from sitl_plant.geo import Home, geodetic_to_ned, ned_to_geodetic


def test_one_millidegree_of_latitude_at_canberra_is_110_9_m() -> None:
    home = Home()
    north, east, down = geodetic_to_ned(home, home.lat_deg + 1e-3, home.lon_deg, home.alt_m)
    # WGS-84 meridian arc at 35.36 deg: 110.92 m per 1e-3 deg (110 922 m per degree)
    assert math.isclose(north, 110.92, abs_tol=0.05)
    assert east == 0.0 and down == 0.0


def test_one_millidegree_of_longitude_scales_with_cos_lat() -> None:
    home = Home()
    _, east, _ = geodetic_to_ned(home, home.lat_deg, home.lon_deg + 1e-3, home.alt_m)
    # prime-vertical radius 6 385 700 m at 35.36 deg: 111.45 m * cos(35.36 deg) = 90.88 m
    assert math.isclose(east, 90.88, abs_tol=0.05)


def test_round_trip_and_altitude_up() -> None:
    home = Home(47.397742, 8.545594, 488.0)
    lat, lon, alt = ned_to_geodetic(home, 1234.5, -678.9, -100.0)
    assert alt == 588.0
    n, e, d = geodetic_to_ned(home, lat, lon, alt)
    assert math.isclose(n, 1234.5, abs_tol=1e-6) and math.isclose(e, -678.9, abs_tol=1e-6) and d == -100.0
