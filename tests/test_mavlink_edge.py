"""The MAVLink edge with real pymavlink encoding: commands out, records and telemetry in."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as ml

from apf_mav.core.frames import quaternion_to_euler
from apf_mav.core.types import Command
from apf_mav.drivers.observer import Telemetry
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.mavlink import messages as mm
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
