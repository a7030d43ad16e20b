"""Third-party MAVLink tools recognise the plant as an ArduPilot (or PX4) fixed-wing vehicle.

MAVSDK (the native 4.x binding from PyPI) connects as a ground station would, over real UDP on
127.0.0.1, to a real ``sitl-plant`` subprocess. pymavlink's ``mavlogdump.py`` reading the plant's
tlog is covered in test_plant_mavlink.py.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path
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


def _mavproxy() -> Path:
    """MAVProxy's script beside this Python, or the test is skipped saying why."""
    tool = Path(sys.executable).parent / "mavproxy.py"
    if not tool.exists():
        pytest.skip(f"MAVProxy is not installed beside {sys.executable} (pip install MAVProxy: a test extra)")
    return tool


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


def test_behind_mavproxy_the_command_rate_survives_its_stream_resets(tmp_path) -> None:
    """Issue 13: MAVProxy (a real process, default settings) sends REQUEST_DATA_STREAM(all, 4 Hz) every 15 s
    and the vehicle resets every stream to 4 Hz; the bridge behind it notices, asks again, and keeps >= 90 % of
    --rate. The plant runs at 1x: MAVProxy's timer is wall time. About 30 s."""
    from pymavlink import mavutil

    tool = _mavproxy()
    master, out = free_udp_port(), free_udp_port()
    tlog = tmp_path / "bridge.tlog"
    with plant("--start=0,0,60,0,15", "--start-mode", "GUIDED", "--duration", "120", port=master):
        proxy = subprocess.Popen([sys.executable, str(tool), f"--master=udpin:127.0.0.1:{master}",
                                  f"--out=udp:127.0.0.1:{out}", "--non-interactive", "--daemon"],
                                 cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        try:
            p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "fly", "--connect", f"udpin:127.0.0.1:{out}",
                                "--mission", "paper-figure8", "--tlog", str(tlog), "--max-flight-s", "24"],
                               capture_output=True, text=True, timeout=60)  # fmt: skip
        finally:
            proxy.terminate()
            proxy.wait(timeout=10)
    assert "asking again" in p.stdout + p.stderr, p.stderr[-2000:]  # MAVProxy's reset came, and was seen
    m = mavutil.mavlink_connection(str(tlog))
    sent = []
    while (msg := m.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        sent.append(msg._timestamp)
    span = sent[-1] - sent[0]
    assert span > 20.0 and len(sent) >= 0.9 * 25.0 * span, (len(sent), span)
    last5 = [t for t in sent if t > sent[-1] - 5.0]
    assert len(last5) >= 0.9 * 25.0 * 5.0, len(last5)


def test_mavproxy_sees_no_fence_breach_on_connect(tmp_path) -> None:
    """Issue 13: SYS_STATUS lacked the geofence health bit that ArduPilot sets for a vehicle without a fence, and
    MAVProxy's fence module announced "fence breach" on connect."""
    tool = _mavproxy()
    port = free_udp_port()
    with plant("--airborne", "50", "--speedup", "2", port=port):
        try:
            p = subprocess.run([sys.executable, str(tool), f"--master=udpin:127.0.0.1:{port}", "--non-interactive"],
                               cwd=tmp_path, capture_output=True, text=True, timeout=6)  # fmt: skip
            out = p.stdout
        except subprocess.TimeoutExpired as exc:  # MAVProxy runs until stopped: 6 s of its console
            out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
    assert "online system 1" in out, out[-2000:]
    assert "fence breach" not in out, out[-2000:]


def test_a_router_tlog_of_three_bridge_sessions_replays_every_command(tmp_path) -> None:
    """Issue 13: MAVProxy as the router, logging everything; three `apf-mav fly --upload` sessions one after the
    other (a .plan with a fence, one without, the first again), each engaging GUIDED from LOITER. Replay of
    MAVProxy's tlog starts each session afresh with the mission and fence in force then: every command of
    every session rebuilt bit for bit (it was 745 of 3081)."""
    import json

    tool = _mavproxy()
    fixtures = Path(__file__).parent / "fixtures"
    plans = []
    for k, (src, reverse) in enumerate(((fixtures / "fences" / "figure8-fence.plan", False),
                                        (fixtures / "missions" / "figure8.plan", True))):  # fmt: skip
        data = json.loads(src.read_text())
        items = [it for it in data["mission"]["items"] if it["command"] != 22]  # engage at once: no NAV_TAKEOFF
        data["mission"]["items"] = items[::-1] if reverse else items
        plans.append(tmp_path / f"plan{k}.plan")
        plans[-1].write_text(json.dumps(data))
    plans.append(plans[0])
    master, out = free_udp_port(), free_udp_port()
    sent = []
    with plant("--airborne", "60", "--speedup", "4", "--duration", "600", port=master):
        proxy = subprocess.Popen([sys.executable, str(tool), f"--master=udpin:127.0.0.1:{master}",
                                  f"--out=udp:127.0.0.1:{out}", "--non-interactive", "--daemon",
                                  "--logfile", str(tmp_path / "router.tlog")],
                                 cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        try:
            for k, plan in enumerate(plans):
                time.sleep(4.0)  # a pause between sessions longer than replay's 3 s session gap
                p = subprocess.run([sys.executable, "-m", "apf_mav.cli", "fly", "--connect", f"udpin:127.0.0.1:{out}",
                                    "--mission", str(plan), "--upload", "--engage", "--max-flight-s", "10",
                                    "--tlog", str(tmp_path / f"bridge{k}.tlog")],
                                   capture_output=True, text=True, timeout=90)  # fmt: skip
                assert "GUIDED: flying the mission" in p.stderr, p.stderr[-2000:]
                sent.append(int(p.stderr.split(" commands sent")[0].rsplit(" ", 1)[1]))
        finally:
            proxy.terminate()
            proxy.wait(timeout=10)
    r = subprocess.run([sys.executable, "-m", "apf_mav.cli", "replay", str(tmp_path / "router.tlog"), "--out",
                        str(tmp_path / "replay"), "--quiet"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "replay" / "summary.json").read_text())
    assert s["bridge_sessions"] == 3
    c = s["commands"]
    assert c["own_set_attitude_target"] == sum(sent), (sent, c)
    assert c["exact_float32"] == {"matches": sum(sent), "of": sum(sent)}, (sent, c)
    flown = s["mission"]["uploads_flown"]
    assert [u["obstacles"] for u in flown] == [3, 0, 3], flown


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
