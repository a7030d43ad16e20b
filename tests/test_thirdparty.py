"""Third-party MAVLink tools recognise the plant as an ArduPilot (or PX4) fixed-wing vehicle.

MAVSDK (the native 4.x binding from PyPI) connects as a ground station would, over real UDP on
127.0.0.1, to a real ``sitl-plant`` subprocess. pymavlink's ``mavlogdump.py`` reading the plant's
tlog is covered in test_plant_mavlink.py.
"""

from __future__ import annotations

import math
import time

import pytest
from conftest_plant import free_udp_port, plant

mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python (pip install mavsdk) is a test extra")


@pytest.mark.parametrize(("flavour", "autopilot"), [("ardupilot", "ARDUPILOT"), ("px4", "PX4")])
def test_mavsdk_sees_a_fixed_wing_vehicle_of_the_right_autopilot(flavour: str, autopilot: str) -> None:
    from mavsdk.plugins.telemetry import Telemetry

    port = free_udp_port()
    with plant("--autopilot", flavour, "--airborne", "80", "--speedup", "2", port=port):
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        try:
            assert sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
            system = sdk.first_autopilot(10.0)
            assert system is not None, "MAVSDK found no autopilot"
            assert system.autopilot_type() == getattr(mavsdk.Autopilot, autopilot)
            assert system.vehicle_type() == mavsdk.Vehicle.FIXED_WING
            assert system.get_system_id() == 1
            tel = Telemetry(system)
            deadline = time.monotonic() + 10.0
            pos = tel.position()
            while not abs(pos.latitude_deg or math.nan) > 1.0 and time.monotonic() < deadline:  # NaN until known
                time.sleep(0.1)
                pos = tel.position()
            assert pos.latitude_deg == pytest.approx(-35.363261, abs=0.01)  # the plant's home
            assert pos.relative_altitude_m == pytest.approx(80.0, abs=10.0)
            while not tel.armed() and time.monotonic() < deadline + 3.0:  # from the next HEARTBEAT
                time.sleep(0.1)
            assert tel.armed()
            assert not math.isnan(pos.absolute_altitude_m)
        finally:
            sdk.destroy()
