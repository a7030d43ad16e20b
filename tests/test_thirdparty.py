"""Third-party MAVLink tools recognise the plant as an ArduPilot (or PX4) fixed-wing vehicle.

MAVSDK (the native 4.x binding from PyPI) connects as a ground station would, over real UDP on
127.0.0.1, to a real ``sitl-plant`` subprocess. pymavlink's ``mavlogdump.py`` reading the plant's
tlog is covered in test_plant_mavlink.py.
"""

from __future__ import annotations

import math
import time
from typing import Any

import pytest
from conftest_plant import free_udp_port, plant

from apf_mav.core.geo import GeoOrigin, geodetic_to_ned

mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python (pip install mavsdk) is a test extra")


def _first_position(sdk: Any, port: int) -> tuple[Any, Any, Any]:
    """MAVSDK connected to the plant on ``port``: (system, its Telemetry, the first known position)."""
    from mavsdk.plugins.telemetry import Telemetry

    assert sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
    system = sdk.first_autopilot(10.0)
    assert system is not None, "MAVSDK found no autopilot"
    tel = Telemetry(system)
    deadline = time.monotonic() + 10.0
    pos = tel.position()
    while not abs(pos.latitude_deg or math.nan) > 1.0 and time.monotonic() < deadline:  # NaN until known
        time.sleep(0.1)
        pos = tel.position()
    return system, tel, pos


@pytest.mark.parametrize(("flavour", "autopilot"), [("ardupilot", "ARDUPILOT"), ("px4", "PX4")])
def test_mavsdk_sees_a_fixed_wing_vehicle_of_the_right_autopilot(flavour: str, autopilot: str) -> None:
    port = free_udp_port()
    with plant("--autopilot", flavour, "--airborne", "80", "--speedup", "2", port=port):
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        try:
            system, tel, pos = _first_position(sdk, port)
            assert system.autopilot_type() == getattr(mavsdk.Autopilot, autopilot)
            assert system.vehicle_type() == mavsdk.Vehicle.FIXED_WING
            assert system.get_system_id() == 1
            assert pos.latitude_deg == pytest.approx(-35.363261, abs=0.01)  # the plant's home
            assert pos.relative_altitude_m == pytest.approx(80.0, abs=10.0)
            deadline = time.monotonic() + 10.0
            while not tel.armed() and time.monotonic() < deadline:  # from the next HEARTBEAT
                time.sleep(0.1)
            assert tel.armed()
            assert not math.isnan(pos.absolute_altitude_m)
        finally:
            sdk.destroy()


def test_mavsdk_goto_location_puts_the_plant_in_guided_on_its_way_to_the_point() -> None:
    """Issue 13: MAVSDK's goto_location (DO_REPOSITION) left the plant in GUIDED with no target; it now flies
    there and circles it, as ArduPlane does."""
    from mavsdk.plugins.action import Action, ActionResult

    port = free_udp_port()
    with plant("--airborne", "80", "--speedup", "10", port=port):
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        try:
            system, tel, pos = _first_position(sdk, port)
            lat, lon = pos.latitude_deg + 400.0 / 111_320.0, pos.longitude_deg  # 400 m north
            result = Action(system).goto_location(lat, lon, pos.absolute_altitude_m - 20.0, math.nan)
            assert result == ActionResult.SUCCESS, result
            time.sleep(7.0)  # 70 s of flight at the plant's 10x: there, and round its 60 m circle
            pos = tel.position()
            north, east, _ = geodetic_to_ned(pos.latitude_deg, pos.longitude_deg, 0.0, GeoOrigin(lat, lon, 0.0))
            assert 30.0 < math.hypot(north, east) < 90.0, (north, east)
        finally:
            sdk.destroy()


def test_mavsdk_set_of_a_read_only_parameter_fails_fast_as_on_arduplane() -> None:
    """Issue 13: a PARAM_SET of a read-only parameter got no answer and MAVSDK retried until its slow timeout.
    ArduPlane (GCS_Param.cpp) answers "Param write denied (NAME)" and PARAM_VALUE with the old value, and MAVSDK
    gives up at once (measured on ArduPlane SITL: ParamError TIMEOUT after 0.17 s; test_ardupilot.py repeats it
    on the real firmware). The plant now does the same."""
    from mavsdk.plugins.param import Param, ParamError

    port = free_udp_port()
    with plant("--airborne", "80", "--speedup", "2", port=port):
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        try:
            system, _, _ = _first_position(sdk, port)
            param = Param(system)
            before = param.get_param_float("AF_MASS_KG")
            t0 = time.monotonic()
            with pytest.raises(ParamError) as exc:
                param.set_param_float("AF_MASS_KG", before + 5.0)
            assert "TIMEOUT" in str(exc.value) and time.monotonic() - t0 < 3.0
            assert param.get_param_float("AF_MASS_KG") == before
        finally:
            sdk.destroy()
