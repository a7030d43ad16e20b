"""The plant as a MAVLink vehicle in real time (sped up): a pymavlink ground station over real UDP sockets."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest_plant import free_udp_port, mavutil_link, plant
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from apf_mav.core.frames import euler_to_quaternion as quaternion_from_euler
from apf_mav.core.geo import GeoOrigin, deg_from_e7, geodetic_to_ned
from sitl_plant.cli import main

G = 9.80665
SPEEDUP = 5


def pump(m: Any, wall_s: float, on_msg: Callable[[Any], bool | None] | None = None,
         every: Callable[[], None] | None = None, period_s: float = 0.0) -> None:  # fmt: skip
    """Receive for ``wall_s`` (or until ``on_msg`` returns True), calling ``every`` each ``period_s``."""
    end = time.monotonic() + wall_s
    next_call = time.monotonic()
    while time.monotonic() < end:
        if every is not None and time.monotonic() >= next_call:
            every()
            next_call += period_s
        msg = m.recv_match(blocking=True, timeout=0.002)
        if msg is not None and on_msg is not None and on_msg(msg):
            return


def wait_for(m: Any, kind: str, wall_s: float = 5.0, cond: Callable[[Any], bool] = lambda _: True) -> Any:
    found: list[Any] = []

    def check(msg: Any) -> bool:
        if msg.get_type() == kind and cond(msg):
            found.append(msg)
            return True
        return False

    pump(m, wall_s, check)
    assert found, f"no {kind} within {wall_s} s"
    return found[0]


def command(m: Any, cmd: int, *params: float) -> int:
    p = (list(params) + [0.0] * 7)[:7]
    m.mav.command_long_send(1, 1, cmd, 0, *p)
    return int(wait_for(m, "COMMAND_ACK", cond=lambda a: a.command == cmd).result)


def send_attitude(m: Any, roll_deg: float, pitch_deg: float, thrust: float, mask: int = 132) -> None:
    q = quaternion_from_euler(math.radians(roll_deg), math.radians(pitch_deg), 0.0)
    m.mav.set_attitude_target_send(0, 1, 1, mask, q, 0.0, 0.0, 0.0, thrust)


def test_coordinated_turn_in_guided_then_loiter_after_the_stream_stops() -> None:
    port = free_udp_port()
    with plant("--airborne", "100", "--speedup", str(SPEEDUP), port=port):
        m = mavutil_link(port)
        hb = m.wait_heartbeat(timeout=10)
        assert (hb.type, hb.autopilot) == (M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert mavutil.mode_string_v10(hb) == "LOITER" and m.flightmode == "LOITER"
        for mid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_VFR_HUD):
            assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 20_000) == M.MAV_RESULT_ACCEPTED
        assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED

        att: list[tuple[int, float, float]] = []  # (time_boot_ms, roll, yaw)
        pos: list[tuple[int, float, float, float, float, float]] = []
        throttle: list[tuple[int, int]] = []
        texts: list[tuple[int, str]] = []

        def record(msg: Any) -> None:
            kind = msg.get_type()
            if kind == "ATTITUDE":
                att.append((msg.time_boot_ms, msg.roll, msg.yaw))
            elif kind == "LOCAL_POSITION_NED":
                pos.append((msg.time_boot_ms, msg.x, msg.y, msg.vx, msg.vy, msg.vz))
            elif kind == "VFR_HUD" and att:
                throttle.append((att[-1][0], msg.throttle))
            elif kind == "STATUSTEXT" and att:
                texts.append((att[-1][0], msg.text))

        # the same stream in LOITER changes nothing: the loiter keeps banking right (clockwise)
        pump(m, 1.0 / SPEEDUP * 2, record, lambda: send_attitude(m, -25.0, 3.0, 0.5), 0.04 / SPEEDUP)
        assert min(r for _, r, _ in att) > math.radians(-2.0)
        assert m.flightmode == "LOITER"

        assert command(m, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15) == M.MAV_RESULT_ACCEPTED
        wait_for(m, "HEARTBEAT", cond=lambda h: h.custom_mode == 15)
        assert m.flightmode == "GUIDED"
        att.clear()
        pos.clear()
        pump(m, 6.0 / SPEEDUP, record, lambda: send_attitude(m, 25.0, 3.0, 0.5), 0.04 / SPEEDUP)
        t_last_cmd = att[-1][0]
        t0 = att[0][0]
        pump(m, 4.5 / SPEEDUP, record)

    # steady roll and the closed-form coordinated turn, 4..6 s after GUIDED
    window = [a for a in att if t0 + 4000 <= a[0] <= t_last_cmd]
    assert len(window) > 50
    for _, roll, _ in window:
        assert math.degrees(roll) == pytest.approx(25.0, abs=0.3)
    vel = {p[0]: p for p in pos}
    checked = 0
    for (ta, _, ya), (tb, roll, yb) in zip(window, window[10:]):
        mid = vel.get((ta + tb) // 2)
        if mid is None or tb - ta < 150:
            continue
        v = math.sqrt(mid[3] ** 2 + mid[4] ** 2 + mid[5] ** 2)
        rate = (math.atan2(math.sin(yb - ya), math.cos(yb - ya))) / ((tb - ta) / 1000)
        assert rate == pytest.approx(G * math.tan(roll) / v, rel=0.02)
        checked += 1
    assert checked > 10
    # radius from the position track (three points 0.3 s apart) against v_h^2 / (g tan phi) ... with v_h = v cos(gamma)
    track = [p for p in pos if t0 + 4000 <= p[0] <= t_last_cmd]
    radii = 0
    for i in range(0, len(track) - 30, 5):
        a, b, c = track[i], track[i + 15], track[i + 30]
        ab, bc, ca = (math.dist(a[1:3], b[1:3]), math.dist(b[1:3], c[1:3]), math.dist(c[1:3], a[1:3]))
        area2 = abs((b[1] - a[1]) * (c[2] - a[2]) - (b[2] - a[2]) * (c[1] - a[1]))
        r_track = ab * bc * ca / (2 * area2)
        vh = math.hypot(b[3], b[4])
        v = math.sqrt(vh * vh + b[5] ** 2)
        assert r_track == pytest.approx(vh * v / (G * math.tan(math.radians(25.0))), rel=0.03)
        radii += 1
    assert radii > 3
    # climbing at gamma = pitch = 3 deg (the point-mass pitch offset is zero)
    b = track[len(track) // 2]
    assert math.degrees(math.atan2(-b[5], math.hypot(b[3], b[4]))) == pytest.approx(3.0, abs=0.2)
    # the stream stopped: within 3.5 s every axis times out and the loiter takes over (thrust back to cruise)
    timeouts = [t for t, text in texts if "attitude timeout" in text]
    assert timeouts and 2900 <= timeouts[0] - t_last_cmd <= 3500
    assert [thr for t, thr in throttle if t > t_last_cmd + 3600][0] < 40
    assert [thr for t, thr in throttle if t_last_cmd - 1000 < t <= t_last_cmd][-1] == 50


def test_mission_upload_then_download_returns_the_same_items_and_auto_flies_it() -> None:
    port = free_udp_port()
    home = (-35.363261, 149.165230)
    items = [
        (0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, -353632610, 1491652300, 584.0),
        (1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 5, 0, 0,
         round((home[0] + 0.0015) * 1e7), round(home[1] * 1e7), 60.0),
        (2, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 0, 14, -1, 0, 0, 0, 0.0),
        (3, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
         round((home[0] + 0.0015) * 1e7), round((home[1] + 0.002) * 1e7), 70.5),
    ]  # fmt: skip
    with plant("--airborne", "60", "--speedup", "10", port=port):
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        m.mav.mission_count_send(1, 1, len(items), 0)
        sent = 0
        ack = None
        deadline = time.monotonic() + 10
        while ack is None and time.monotonic() < deadline:
            msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                               timeout=1)  # fmt: skip
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ACK":
                ack = msg
            else:
                assert msg.target_system == 255 and msg.target_component == 190
                m.mav.mission_item_int_send(1, 1, *items[msg.seq], 0)
                sent += 1
        assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED and sent == len(items)

        m.mav.mission_request_list_send(1, 1, 0)
        assert wait_for(m, "MISSION_COUNT").count == len(items)
        back = []
        for seq in range(len(items)):
            m.mav.mission_request_int_send(1, 1, seq, 0)
            it = wait_for(m, "MISSION_ITEM_INT", cond=lambda x, s=seq: x.seq == s)
            back.append((it.seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2, it.param3,
                         it.param4, it.x, it.y, it.z))  # fmt: skip
        m.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, 0)
        # item 0 is the plant's own home, as ArduPilot serves it (AP_Mission: frame 0, whatever was uploaded as seq 0)
        expected = [(0, M.MAV_FRAME_GLOBAL, *items[0][2:])] + items[1:]
        assert back == [tuple(float(v) if isinstance(v, float) else v for v in item) for item in expected]

        assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 10) == M.MAV_RESULT_ACCEPTED
        reached = wait_for(m, "MISSION_ITEM_REACHED", wall_s=6.0)
        assert reached.seq == 1
        assert wait_for(m, "MISSION_CURRENT", cond=lambda c: c.seq >= 2).total == 4


def test_bad_packets_are_dropped_counted_and_the_plant_flies_on() -> None:
    port = free_udp_port()
    with plant("--airborne", "80", "--speedup", str(SPEEDUP), port=port) as proc:
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 15) == M.MAV_RESULT_ACCEPTED
        m.write(b"\x00this is not mavlink\xff")
        good = m.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(m.mav)
        m.write(good[:-1] + bytes([good[-1] ^ 0x5A]))  # wrong CRC
        m.mav.command_long_send(7, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 11, 0, 0, 0, 0, 0)  # for system 7
        m.mav.set_attitude_target_send(0, 1, 1, 132, [math.nan, 0, 0, 0], 0, 0, 0, 0.5)
        m.mav.set_attitude_target_send(0, 1, 1, 132, [0.9, 0.1, 0.0, 0.0], 0, 0, 0, 0.5)
        m.mav.set_attitude_target_send(0, 1, 1, 132, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, math.inf)
        texts: list[str] = []

        def counted(msg: Any) -> bool:
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
            return (msg.get_type() == "SYS_STATUS" and msg.errors_count2 >= 1 and msg.errors_count3 >= 3
                    and msg.errors_count1 >= 2)  # fmt: skip

        pump(m, 3.0, counted)
        status = m.messages["SYS_STATUS"]
        assert status.errors_count2 == 1 and status.errors_count3 == 3 and status.errors_count1 >= 2
        assert status.errors_comm == status.errors_count1 + status.errors_count2 + status.errors_count3
        assert status.drop_rate_comm > 0
        assert any("dropped" in t.lower() and "SET_ATTITUDE_TARGET" in t for t in texts)
        assert any("system 7" in t for t in texts)
        # flies on, still GUIDED (the packet for system 7 asked for RTL), state finite and moving
        t1 = wait_for(m, "ATTITUDE").time_boot_ms
        att = wait_for(m, "ATTITUDE", cond=lambda a: a.time_boot_ms > t1 + 1000)
        assert all(math.isfinite(x) for x in (att.roll, att.pitch, att.yaw))
        assert wait_for(m, "HEARTBEAT").custom_mode == 15
        assert proc.poll() is None


def _socket_addresses(pid: int) -> list[str]:
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    addrs = []
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        if not os.path.exists(table):
            continue
        with open(table, encoding="ascii") as fh:
            for line in fh.readlines()[1:]:
                cols = line.split()
                if cols[9] in inodes:
                    addrs.append(cols[1].split(":")[0])
    return addrs


@pytest.mark.skipif(not os.path.exists("/proc/net/udp"), reason="needs Linux /proc")
def test_binds_on_loopback_unless_told_otherwise() -> None:
    port, other = free_udp_port(), free_udp_port()
    with plant("--airborne", "50", "--out", f"udpout:127.0.0.1:{other}", "--out", f"udpin:127.0.0.1:{free_udp_port()}",
               port=port) as proc:  # fmt: skip
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        addrs = _socket_addresses(proc.pid)
        assert len(addrs) == 3 and set(addrs) == {"0100007F"}  # 127.0.0.1, little-endian hex


def test_tlog_is_read_by_mavlogdump_and_mavutil(tmp_path: Path) -> None:
    tlog = tmp_path / "plant.tlog"
    port = free_udp_port()
    with plant("--airborne", "50", "--speedup", "10", "--duration", "3", "--tlog", str(tlog), port=port) as proc:
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        command(m, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        assert wait_for(m, "HOME_POSITION").latitude == -353632610
        command(m, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        assert wait_for(m, "GPS_GLOBAL_ORIGIN").altitude == 584000
        assert proc.wait(timeout=10) == 0
    dump = Path(sys.executable).with_name("mavlogdump.py")
    cmd = [sys.executable, str(dump), "--types", "HEARTBEAT,COMMAND_LONG", str(tlog)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env={**os.environ, "MAVLINK20": "1"})
    assert out.returncode == 0, out.stderr
    assert "HEARTBEAT {type : 1, autopilot : 3" in out.stdout
    assert "COMMAND_LONG {target_system : 1" in out.stdout  # packets in are recorded too
    log = mavutil.mavlink_connection(str(tlog))
    hb = log.recv_match(type="HEARTBEAT")
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and mavutil.mode_string_v10(hb) == "LOITER"
    assert hb._timestamp == pytest.approx(time.time(), abs=120)


def test_px4_flavour_is_recognised() -> None:
    port = free_udp_port()
    with plant("--airborne", "50", "--autopilot", "px4", "--speedup", str(SPEEDUP), port=port):
        m = mavutil_link(port)
        hb = m.wait_heartbeat(timeout=10)
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.custom_mode == (4 << 16) | (3 << 24)
        assert mavutil.mode_string_v10(hb) == "LOITER"
        m.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        assert wait_for(m, "COMMAND_ACK").result == M.MAV_RESULT_DENIED  # no setpoint stream yet


def _rates(m: Any, wall_s: float) -> dict[str, float]:
    """Messages per vehicle second over ``wall_s`` of wall time (the plant runs SPEEDUP x)."""
    counts: dict[str, int] = {}

    def count(msg: Any) -> None:
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1

    pump(m, wall_s, count)
    return {k: v / (wall_s * SPEEDUP) for k, v in counts.items()}


def test_request_data_stream_resets_its_group_as_ardupilot_does() -> None:
    """Issue 13: MAVProxy sends REQUEST_DATA_STREAM(all, 4 Hz) every 15 s and ArduPilot then resets every
    message of every stream group to 4 Hz; the plant did nothing. A group request touches only its group,
    start_stop 0 stops it, and SET_MESSAGE_INTERVAL still sets one message."""
    port = free_udp_port()
    with plant("--airborne", "50", "--speedup", str(SPEEDUP), port=port):
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 40_000) == 0
        assert _rates(m, 1.0)["GLOBAL_POSITION_INT"] == pytest.approx(25.0, rel=0.15)
        m.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_ALL, 4, 1)
        pump(m, 0.2)
        r = _rates(m, 1.0)
        for kind in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "VFR_HUD", "SYS_STATUS"):
            assert r[kind] == pytest.approx(4.0, rel=0.2), (kind, r)
        assert r["HEARTBEAT"] == pytest.approx(1.0, rel=0.35)  # no stream group: untouched
        m.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_POSITION, 0, 0)
        pump(m, 0.2)
        r = _rates(m, 1.0)
        assert "GLOBAL_POSITION_INT" not in r and "LOCAL_POSITION_NED" not in r
        assert r["ATTITUDE"] == pytest.approx(4.0, rel=0.2)


def test_do_reposition_flies_to_the_point_and_loiters_there_as_arduplane() -> None:
    """Issue 13: MAVSDK's goto_location (DO_REPOSITION) in GUIDED was refused, leaving no target. As ArduPlane:
    with the change-mode flag (or in GUIDED) the aircraft enters GUIDED and loiters about the point; without
    either it fails; a bad latitude is denied."""
    port = free_udp_port()
    with plant("--airborne", "80", "--speedup", "10", port=port):
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        home = wait_for(m, "GLOBAL_POSITION_INT")
        lat = home.lat + round(400.0 / 111_320.0 * 1e7)  # 400 m north of where the plant is
        m.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                               -1, 0, 0, 0, lat, home.lon, 60.0)  # fmt: skip
        assert wait_for(m, "COMMAND_ACK", cond=lambda a: a.command == M.MAV_CMD_DO_REPOSITION).result == (
            M.MAV_RESULT_FAILED)  # in LOITER, without the flag
        m.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                               -1, 0, 0, 0, 95 * 10**7, home.lon, 60.0)  # fmt: skip
        assert wait_for(m, "COMMAND_ACK", cond=lambda a: a.command == M.MAV_CMD_DO_REPOSITION).result == (
            M.MAV_RESULT_DENIED)  # latitude 95 deg
        m.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                               -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0, lat, home.lon, 60.0)  # fmt: skip
        assert wait_for(m, "COMMAND_ACK", cond=lambda a: a.command == M.MAV_CMD_DO_REPOSITION).result == 0
        assert mavutil.mode_string_v10(wait_for(m, "HEARTBEAT", cond=lambda h: h.custom_mode == 15)) == "GUIDED"
        pump(m, 6.0)  # 60 s of flight: there, and round the circle
        near = []
        pump(m, 3.0, lambda msg: near.append(msg) if msg.get_type() == "GLOBAL_POSITION_INT" else None)
        target = GeoOrigin(deg_from_e7(lat), deg_from_e7(home.lon), 0.0)
        dist = [math.hypot(*geodetic_to_ned(deg_from_e7(p.lat), deg_from_e7(p.lon), 0.0, target)[:2]) for p in near]
        assert near and max(dist) < 90.0 and min(dist) > 30.0, (min(dist), max(dist))  # on the 60 m circle
        assert abs(near[-1].relative_alt / 1000.0 - 60.0) < 8.0


def test_a_read_only_param_set_is_answered_as_ardupilot_does() -> None:
    """Issue 13: a PARAM_SET the plant will not take gets ArduPilot's warning and the unchanged PARAM_VALUE
    (GCS_Param.cpp, handle_param_set); an unknown name gets nothing, as there."""
    port = free_udp_port()
    with plant("--airborne", "50", "--speedup", str(SPEEDUP), port=port):
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        m.mav.param_set_send(1, 1, b"AIRSPEED_MIN", 3.0, M.MAV_PARAM_TYPE_REAL32)
        got: dict[str, Any] = {}

        def take(msg: Any) -> bool:
            if msg.get_type() == "PARAM_VALUE" and msg.param_id == "AIRSPEED_MIN":
                got["value"] = msg
            if msg.get_type() == "STATUSTEXT" and "AIRSPEED_MIN" in msg.text:
                got["text"] = msg
            return len(got) == 2

        pump(m, 3.0, take)
        assert got["text"].text == "Param write denied (AIRSPEED_MIN)"
        assert got["value"].param_value != 3.0 and got["value"].param_value > 5.0
        m.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
        seen: list[Any] = []
        pump(m, 0.5, lambda msg: seen.append(msg) if msg.get_type() == "PARAM_VALUE" else None)
        assert not seen


@pytest.mark.parametrize(
    "argv",
    [
        ["--airborne", "high"],
        ["--airborne", "-5"],
        ["--master", "tcp:127.0.0.1:5760"],
        ["--out", "udpout:127.0.0.1:99999"],
        ["--out", "udpout:no.such.host:14550"],
        ["--airframe", "/nonexistent/airframe.toml"],
        ["--home", "1,2"],
        ["--rate", "0"],
        ["--speedup", "0"],
        ["--cruise-speed", "50"],
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("sitl-plant: ") and err.count("\n") == 1 and "Traceback" not in err


def test_set_message_interval_as_arduplane_answers_it() -> None:
    """Issue 13: the intervals ArduPilot's GCS_MAVLINK::set_message_interval takes (-1 off, 0 default, other
    negatives denied), the messages the plant can send turned on (BATTERY_STATUS, WIND in the wind it flies),
    and one it cannot denied with ArduPilot SITL's words."""
    port = free_udp_port()
    with plant("--airborne", "80", "--speedup", "4", "--wind=3,-4,0", port=port):
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        for mid in (M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_WIND):
            assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 200_000) == M.MAV_RESULT_ACCEPTED
        wind = wait_for(m, "WIND")
        assert wind.speed == pytest.approx(5.0, abs=1e-3) and wind.direction == pytest.approx(
            math.degrees(math.atan2(4.0, -3.0)), abs=0.01)  # from the north-west: it blows 3 north, 4 west
        battery = wait_for(m, "BATTERY_STATUS")
        assert battery.voltages[0] == 12600 and battery.battery_remaining == -1
        assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_WIND, -5) == M.MAV_RESULT_DENIED
        assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_WIND, -1) == M.MAV_RESULT_ACCEPTED
        m.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_RC_CHANNELS, 100_000, 0, 0,
                                0, 0, 0)  # fmt: skip
        seen: list[Any] = []
        pump(m, 5.0, lambda x: seen.append(x) or (x.get_type() == "COMMAND_ACK" and x.command == 511))
        assert seen[-1].result == M.MAV_RESULT_DENIED
        texts = [x.text for x in seen if x.get_type() == "STATUSTEXT"]
        assert f"No ap_message for mavlink id ({M.MAVLINK_MSG_ID_RC_CHANNELS})" in texts, texts
