"""The MAVLink edge with real pymavlink encoding: commands out, records and telemetry in."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as ml

from apf_mav.core.frames import quaternion_to_euler
from apf_mav.core.types import Command
from apf_mav.drivers.observer import Telemetry
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.mavlink import messages as mm
from apf_mav.mavlink.dialect import ARDUPILOTMEGA
from apf_mav.mavlink.setpoints import attitude_target

AF = builtin_airframe()


def codec(srcsys: int = 1, srccomp: int = 1):  # a real MAVLink 2 encoder/decoder pair (pymavlink's own)
    enc = ml.MAVLink(None, srcSystem=srcsys, srcComponent=srccomp)
    enc.robust_parsing = True
    dec = ml.MAVLink(None)
    dec.robust_parsing = True
    return enc, dec


def roundtrip(msg, srcsys: int = 1, srccomp: int = 1):
    """The record the edge makes of ``msg`` packed and parsed by pymavlink."""
    enc, dec = codec(srcsys, srccomp)
    buf = msg.pack(enc)
    out = dec.parse_buffer(buf)
    assert out and len(out) == 1
    rec = mm.decode(out[0])
    assert rec is not None
    return rec


CMD = Command(thrust_n=100.0, bank_rad=math.radians(25.0), gamma_rad=math.radians(3.0), heading_rad=1.0,
              speed_mps=15.0, load_factor=1.1)  # fmt: skip


def test_ardupilot_attitude_target_mask_and_quaternion():
    mask, q, thrust = attitude_target(CMD, AF, "ardupilot", heading_rad=2.0)
    assert mask == 132  # roll and pitch from q, yaw left to ArduPlane (no rudder)
    assert thrust == pytest.approx(0.5)
    msg = roundtrip(ml.MAVLink_set_attitude_target_message(1000, 1, 1, mask, q, 0, 0, 0, thrust))
    roll, pitch, yaw = quaternion_to_euler(msg.q)
    assert math.degrees(roll) == pytest.approx(25.0, abs=1e-4)
    assert math.degrees(pitch) == pytest.approx(3.0, abs=1e-4)
    assert yaw == pytest.approx(0.0, abs=1e-6)
    assert msg.thrust == pytest.approx(0.5)


def test_px4_attitude_target_uses_attitude_and_heading():
    mask, q, _ = attitude_target(CMD, AF, "px4", heading_rad=2.0)
    assert mask == 7
    assert quaternion_to_euler(q)[2] == pytest.approx(2.0)


def test_pitch_offset_is_added():
    from dataclasses import replace

    af = replace(AF, pitch_offset_rad=math.radians(4.0))
    _, q, _ = attitude_target(CMD, af, "ardupilot", 0.0)
    assert math.degrees(quaternion_to_euler(q)[1]) == pytest.approx(7.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_commands_never_leave(bad):
    with pytest.raises(ValueError, match="non-finite"):
        attitude_target(CMD._replace(bank_rad=bad), AF, "ardupilot", 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        attitude_target(CMD._replace(thrust_n=bad), AF, "ardupilot", 0.0)


def test_telemetry_from_real_messages():
    tel = Telemetry()
    hb = roundtrip(ml.MAVLink_heartbeat_message(ml.MAV_TYPE_FIXED_WING, ml.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128, 15, 4, 3))  # fmt: skip
    tel.update(hb, 0.0)
    assert (tel.target_system, tel.autopilot, tel.mode, tel.armed) == (1, "ardupilot", "GUIDED", True)
    assert tel.estimate() is None
    tel.update(roundtrip(ml.MAVLink_attitude_message(2000, 0.3, 0.05, 1.2, 0, 0, 0)), 0.1)
    tel.update(roundtrip(ml.MAVLink_local_position_ned_message(2000, 10.0, -20.0, -30.0, 12.0, 5.0, -1.0)), 0.1)
    tel.update(roundtrip(ml.MAVLink_vfr_hud_message(14.0, 13.0, 70, 50, 1.0, 30.0)), 0.1)
    est = tel.estimate()
    assert est is not None
    assert (est.t_s, est.north_m, est.east_m, est.down_m) == pytest.approx((2.0, 10.0, -20.0, -30.0))
    assert est.heading_rad == pytest.approx(1.2)
    assert est.bank_rad == pytest.approx(0.3)
    assert est.airspeed_mps == pytest.approx(14.0)
    assert est.gamma_rad == pytest.approx(math.atan2(1.0, 13.0))


def test_telemetry_ignores_other_systems_and_ground_stations():
    tel = Telemetry()
    gcs = roundtrip(ml.MAVLink_heartbeat_message(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3), srcsys=255)
    tel.update(gcs, 0.0)
    assert tel.target_system is None
    tel.update(roundtrip(ml.MAVLink_heartbeat_message(1, 3, 1, 12, 4, 3)), 0.0)
    other = roundtrip(ml.MAVLink_local_position_ned_message(5, 1.0, 1.0, 1.0, 0, 0, 0), srcsys=7)
    tel.update(other, 0.1)
    assert tel.local is None
    assert tel.mode == "LOITER"


def test_signing_key_forms(tmp_path):
    import hashlib

    from apf_mav.errors import InputError
    from apf_mav.mavlink.signing import load_signing_key

    raw = bytes(range(32))  # not printable: raw key bytes
    (tmp_path / "raw.key").write_bytes(raw)
    (tmp_path / "hex.key").write_text(raw.hex() + "\n")
    (tmp_path / "pass.key").write_text("correct horse battery staple\n")
    assert load_signing_key(tmp_path / "raw.key") == raw
    assert load_signing_key(tmp_path / "hex.key") == raw
    assert load_signing_key(tmp_path / "pass.key") == hashlib.sha256(b"correct horse battery staple").digest()
    (tmp_path / "thirty-two.key").write_text("x" * 32)  # 32 printable characters: a passphrase
    assert load_signing_key(tmp_path / "thirty-two.key") == hashlib.sha256(b"x" * 32).digest()
    (tmp_path / "empty.key").write_text("  \n")
    with pytest.raises(InputError, match="empty"):
        load_signing_key(tmp_path / "empty.key")
    with pytest.raises(InputError, match="no such file"):
        load_signing_key(tmp_path / "missing.key")


# ------------------------------------------------------------------------------------ the codec and the records
OUTGOING = [
    mm.Heartbeat(mm.MAV_TYPE_ONBOARD_CONTROLLER, mm.MAV_AUTOPILOT_INVALID, 0, 0, mm.MAV_STATE_ACTIVE),
    mm.SetAttitudeTarget(123456, 1, 1, 132, (0.9, 0.1, 0.2, 0.3), 0.25),
    mm.Timesync(1, 40_000_000),
    mm.CommandLong(1, 1, mm.MAV_CMD_SET_MESSAGE_INTERVAL, (30.0, 40000.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    mm.SetMode(1, mm.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15),
    mm.MissionRequestList(1, 1),
    mm.MissionRequestInt(1, 1, 3),
    mm.MissionAck(1, 1, mm.MAV_MISSION_ACCEPTED),
    mm.MissionCount(1, 191, 2),
    mm.MissionItemInt(255, 190, 1, 6, 16, 0, 1, 0.0, 5.0, 0.0, 0.0, -353632610, 1491652300, 60.0),
]


@pytest.mark.parametrize("rec", OUTGOING, ids=lambda r: type(r).__name__)
def test_what_we_send_is_what_pymavlink_reads(rec) -> None:
    codec = ARDUPILOTMEGA.codec(7, 191)
    data = codec.pack(mm.encode(codec.mav, rec))
    dec = ml.MAVLink(None)  # pymavlink's own parser, not ours
    (msg,) = dec.parse_buffer(data)
    got = mm.decode(msg)
    want = rec._replace(sysid=7, compid=191)
    if isinstance(rec, mm.SetAttitudeTarget):
        want = want._replace(q=tuple(mm.f32(x) for x in rec.q), thrust=mm.f32(rec.thrust))
    assert got == want


def test_codec_sequence_numbers_and_the_system_id_follow_the_vehicle() -> None:
    codec = ARDUPILOTMEGA.codec(1, 191)
    dec = ml.MAVLink(None)
    seqs = []
    for i in range(300):
        if i == 150:
            codec.system = 42
        (msg,) = dec.parse_buffer(codec.pack(mm.encode(codec.mav, mm.Timesync(1, i))))
        seqs.append(msg.get_seq())
        assert msg.get_srcSystem() == (1 if i < 150 else 42)
    assert seqs == [i % 256 for i in range(300)]  # peers count link loss from the sequence


def test_signing_refuses_unsigned_forged_and_replayed_packets() -> None:
    key = bytes(range(32))
    ours = ARDUPILOTMEGA.codec(1, 191, signing_key=key)
    vehicle = ARDUPILOTMEGA.codec(1, 1, signing_key=key)
    stranger = ARDUPILOTMEGA.codec(1, 1)
    signed = vehicle.pack(mm.encode(vehicle.mav, OUTGOING[0]))
    unsigned = stranger.pack(mm.encode(stranger.mav, OUTGOING[0]))
    forged = signed[:-1] + bytes([signed[-1] ^ 1])

    def kinds(data: bytes) -> list[str]:
        ours.parser.reset()
        return [m.get_type() for m in ours.parser.parse_buffer(data) or []]

    assert kinds(signed) == ["HEARTBEAT"]
    assert kinds(signed) == ["BAD_DATA"]  # the same packet again: a replay
    assert kinds(unsigned) == ["BAD_DATA"] and kinds(forged) == ["BAD_DATA"]
    later = vehicle.pack(mm.encode(vehicle.mav, OUTGOING[0]))
    assert kinds(later) == ["HEARTBEAT"]  # the real sender is not locked out by the forgeries
    pym = ml.MAVLink(None)  # a pymavlink parser with the key accepts what we sign
    pym.signing.secret_key = key
    (msg,) = pym.parse_buffer(ours.pack(mm.encode(ours.mav, OUTGOING[2])))
    assert msg.get_type() == "TIMESYNC" and msg.get_signed()


# ------------------------------------------------------------------------------------ transports
def _read(tr, wall_s: float = 2.0):  # type: ignore[no-untyped-def]
    import select
    import time

    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        select.select([tr.fileno()], [], [], 0.05)
        got = tr.read(10)
        if got:
            return got
    raise AssertionError("nothing arrived")


def test_udpin_answers_only_the_peers_it_was_told_and_udpout_sends_to_its_address() -> None:
    from apf_mav.drivers.sitl import free_udp_port
    from apf_mav.mavlink.transport import open_transport

    port = free_udp_port()
    server = open_transport(f"udpin:127.0.0.1:{port}")
    client = open_transport(f"udpout:127.0.0.1:{port}")
    try:
        assert server.datagrams and client.datagrams
        server.send(b"nobody yet")  # no peer known: goes nowhere, no error
        client.send(b"\xfdhello")
        ((data, addr),) = _read(server)
        assert data == b"\xfdhello" and addr[0] == "127.0.0.1"
        server.answer(addr)
        server.send(b"back")
        assert _read(client)[0][0] == b"back"
    finally:
        server.close()
        client.close()


def test_tcp_carries_a_stream_both_ways() -> None:
    from apf_mav.drivers.sitl import free_udp_port
    from apf_mav.mavlink.transport import open_transport

    port = free_udp_port()
    server = open_transport(f"tcpin:127.0.0.1:{port}")
    client = open_transport(f"tcp:127.0.0.1:{port}")
    try:
        client.send(b"up")
        assert b"".join(d for d, _ in _read(server)) == b"up"
        server.send(b"down")
        assert b"".join(d for d, _ in _read(client)) == b"down"
    finally:
        client.close()
        server.close()


def test_a_serial_device_through_pyserial() -> None:
    import os

    pytest.importorskip("serial", reason="pyserial is a dependency of apf-mav")
    from apf_mav.mavlink.transport import open_transport

    master, slave = os.openpty()  # a pseudo-terminal stands in for the flight controller's UART
    tr = open_transport(f"{os.ttyname(slave)},57600")
    try:
        os.write(master, b"\xfe\x09telemetry")
        assert b"".join(d for d, _ in _read(tr)) == b"\xfe\x09telemetry"
        tr.send(b"command")
        assert os.read(master, 100) == b"command"
    finally:
        tr.close()
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize(("url", "needle"), [
    ("udpin:127.0.0.1", "expected HOST:PORT"), ("udpout:host:99999", "expected HOST:PORT"),
    ("carrier-pigeon", "unknown connection"), ("/dev/ttyUSB0,fast", "baud rate must be a number"),
    ("/nonexistent/tty,57600", "cannot open"),
])  # fmt: skip
def test_a_wrong_connection_is_one_line(url: str, needle: str) -> None:
    from apf_mav.errors import InputError
    from apf_mav.mavlink.transport import open_transport

    with pytest.raises(InputError, match=needle) as exc:
        open_transport(url)
    assert str(exc.value).startswith("--connect: ") and "\n" not in str(exc.value)
