"""The live bridge against the plant subprocess: pilot takeover, --resume, --mission vehicle."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from conftest_plant import free_udp_port, gcs_upload, mavutil_link, plant, pymavlink_mavutil

from apf_mav.core.geo import GeoOrigin
from apf_mav.core.mission import Mission
from apf_mav.drivers.bridge import Bridge
from apf_mav.drivers.session import EXIT_TAKEOVER, FlightSession, SessionConfig
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.formats.mission_files import read_plan, read_waypoints
from apf_mav.formats.resolve import MissionSpec

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "missions"
FAR = Mission(((2000.0, 0.0, -50.0), (2000.0, 2000.0, -50.0)))  # never reached in these tests
ml = pymavlink_mavutil().mavlink


def start_bridge(url: str, cfg: SessionConfig, tlog: Path) -> tuple[FlightSession, threading.Thread, list[Any]]:
    session = FlightSession(cfg)
    bridge = Bridge(url, [session], tlog_path=tlog, status=False)
    out: list[Any] = []
    th = threading.Thread(target=lambda: out.extend(bridge.run()), daemon=True)
    th.start()
    return session, th, out


def wait_until(cond, wall_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def set_mode(gcs: Any, number: int) -> None:
    gcs.mav.set_mode_send(1, ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)


def commands_after_mode(tlog: Path, mode: int) -> tuple[int, int]:
    """(commands before, commands after) the first logged heartbeat of the vehicle in ``mode``."""
    log = pymavlink_mavutil().mavlink_connection(str(tlog))
    before = after = 0
    seen = False
    while (m := log.recv_match(type=["HEARTBEAT", "SET_ATTITUDE_TARGET"])) is not None:
        if m.get_type() == "HEARTBEAT":
            seen = seen or (m.get_srcComponent() == 1 and m.custom_mode == mode)
        elif seen:
            after += 1
        else:
            before += 1
    return before, after


@pytest.mark.parametrize("resume", [False, True])
def test_pilot_takeover_stops_commands_at_once_and_resume_only_if_asked(tmp_path: Path, resume: bool) -> None:
    pb, pg = free_udp_port(), free_udp_port()
    gcs = mavutil_link(pg)
    args = ("--out", f"udpout:127.0.0.1:{pg}", "--start=0,0,60,0,15", "--start-mode", "GUIDED", "--speedup", "4")
    with plant(*args, port=pb):
        cfg = SessionConfig(airframe=builtin_airframe(), mission=MissionSpec.of(FAR), resume=resume, wait_s=10.0,
                            max_flight_s=25.0)  # fmt: skip
        bridge, th, out = start_bridge(f"udpin:127.0.0.1:{pb}", cfg, tmp_path / "s.tlog")
        assert gcs.wait_heartbeat(timeout=10) is not None
        wait_until(lambda: bridge.commands_sent > 25, 10.0, "the bridge to command")
        set_mode(gcs, 12)  # the pilot selects LOITER
        if not resume:
            th.join(timeout=10.0)
            assert out and out[0].exit_code == EXIT_TAKEOVER
            before, after = commands_after_mode(tmp_path / "s.tlog", 12)
            assert before > 25 and after == 0  # not one command once the vehicle said LOITER
            return
        wait_until(lambda: bridge.tel.mode == "LOITER", 5.0, "the bridge to see LOITER")
        n = bridge.commands_sent
        time.sleep(1.0)  # 4 s of vehicle time in LOITER: nothing sent
        assert bridge.commands_sent == n
        set_mode(gcs, 15)  # back to GUIDED: --resume continues
        wait_until(lambda: bridge.commands_sent > n + 20, 10.0, "the bridge to resume")
        th.join(timeout=20.0)
        assert out and out[0].reason.startswith("flight time limit")
        before, after = commands_after_mode(tmp_path / "s.tlog", 12)
        assert after > 20


def upload(gcs: Any, items: list[tuple]) -> None:  # type: ignore[type-arg]
    ack = gcs_upload(gcs, len(items), lambda seq: gcs.mav.mission_item_int_send(1, 1, *items[seq], 0))
    assert ack is not None and ack.type == ml.MAV_MISSION_ACCEPTED, "mission upload did not finish"


INT_FRAME = {0: 5, 3: 6}  # GLOBAL -> GLOBAL_INT, GLOBAL_RELATIVE_ALT -> its _INT twin, as MISSION_ITEM_INT carries them


def waypoints_file_items(path: Path) -> list[tuple]:  # type: ignore[type-arg]
    items = []
    for line in path.read_text().splitlines()[1:]:
        seq, cur, frame, cmd, p1, p2, p3, p4, lat, lon, alt, auto = line.split("\t")
        position = (round(float(lat) * 1e7), round(float(lon) * 1e7), float(alt))
        params = (float(p1), float(p2), float(p3), float(p4))
        items.append((int(seq), INT_FRAME.get(int(frame), int(frame)), int(cmd), 0, int(auto), *params, *position))
    return items


def test_mission_vehicle_gives_the_same_local_waypoints_as_the_files() -> None:
    pb, pg = free_udp_port(), free_udp_port()
    gcs = mavutil_link(pg)
    with plant("--out", f"udpout:127.0.0.1:{pg}", "--airborne", "60", "--speedup", "4", port=pb):
        assert gcs.wait_heartbeat(timeout=10) is not None
        upload(gcs, waypoints_file_items(FIXTURES / "figure8.waypoints"))
        cfg = SessionConfig(airframe=builtin_airframe(), mission=MissionSpec("vehicle", "vehicle"), wait_s=10.0)
        session = FlightSession(cfg)
        deadline = time.monotonic() + 20.0
        Bridge(f"udpin:127.0.0.1:{pb}", [session], status=False).run(
            until=lambda: session.guidance is not None or time.monotonic() > deadline)
    assert session.guidance is not None, session.result
    got = session.guidance.mission.waypoints_ned
    origin = GeoOrigin(-35.363261, 149.165230, 584.0)  # the plant's home = its EKF origin
    for reader, name in ((read_plan, "figure8.plan"), (read_waypoints, "figure8.waypoints")):
        want = reader(FIXTURES / name).to_mission(origin).waypoints_ned
        assert len(got) == len(want)
        for a, b in zip(got, want, strict=True):
            assert math.dist(a, b) < 0.02


def test_one_bridge_flies_two_vehicles_on_one_link(tmp_path: Path) -> None:
    """Two plant processes (system ids 1 and 2) send to one port; one loop, two sessions, each flies its own."""
    from apf_mav.formats.trajectory import read_csv

    port = free_udp_port()
    east, west = Mission(((0.0, 3000.0, -60.0),)), Mission(((0.0, -3000.0, -60.0),))
    common = ("--start=0,0,60,0,15", "--start-mode", "GUIDED", "--speedup", "4", "--duration", "30")
    with plant(*common, "--sysid", "1", "--truth", str(tmp_path / "1.csv"), port=port), \
            plant(*common, "--sysid", "2", "--truth", str(tmp_path / "2.csv"), port=port):  # fmt: skip
        sessions = [FlightSession(SessionConfig(airframe=builtin_airframe(), mission=MissionSpec.of(m), wait_s=10.0,
                                                target_system=n, max_flight_s=8.0))
                    for n, m in ((1, east), (2, west))]  # fmt: skip
        results = Bridge(f"udpin:127.0.0.1:{port}", sessions, tlog_path=tmp_path / "two.tlog", status=False).run()
    assert [r.reason for r in results] == ["flight time limit 8 s reached"] * 2
    assert all(r.commands_sent > 150 for r in results)
    for s, want_deg in zip(sessions, (90.0, -90.0)):  # each turned toward its own waypoint, not the other's
        t_last = s.history[-1][0]  # the last command (the plant loiters after it)
        row = min(read_csv(tmp_path / f"{s.cfg.target_system}.csv"), key=lambda r: abs(r.t_s - t_last))
        assert math.degrees(row.heading_rad) == pytest.approx(want_deg, abs=25.0)
    log = pymavlink_mavutil().mavlink_connection(str(tmp_path / "two.tlog"))
    targets = set()
    while (m := log.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        targets.add((m.get_srcSystem(), m.target_system))
    assert targets == {(1, 1), (2, 2)}  # each session speaks as its vehicle's companion, to its vehicle
