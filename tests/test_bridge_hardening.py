"""The bridge under hostile traffic: fuzzed datagrams and a packet flood at its port (real UDP)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from typing import Any

import pytest
from conftest_plant import free_udp_port, plant, pymavlink_mavutil
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apf_mav.core.mission import Mission
from apf_mav.drivers.bridge import Bridge
from apf_mav.drivers.session import FlightSession, SessionConfig
from apf_mav.formats.airframes import builtin_airframe
from apf_mav.formats.resolve import MissionSpec

FAR = Mission(((3000.0, 0.0, -60.0), (3000.0, 3000.0, -60.0)))
ml = pymavlink_mavutil().mavlink


FLOODER = """
import random, socket, sys, time
from pymavlink.dialects.v20 import ardupilotmega as ml
rnd = random.Random(1)
junk = [bytes(rnd.getrandbits(8) for _ in range(rnd.randint(8, 120))) for _ in range(64)]
for sysid in (2, 7):
    mav = ml.MAVLink(None, srcSystem=sysid, srcComponent=1)
    junk.append(mav.heartbeat_encode(1, 3, 129, 12, 4).pack(mav))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
dest = ("127.0.0.1", {port})
sent, t0 = 0, time.perf_counter()
while time.perf_counter() - t0 < {seconds}:
    for _ in range(100):
        s.sendto(junk[sent % len(junk)], dest)
        sent += 1
    delay = t0 + sent / {pps} - time.perf_counter()
    if delay > 0:
        time.sleep(delay)
print(sent)
"""


def valid_packets() -> list[bytes]:
    """Real packets a stranger might send: other systems' heartbeats and positions, commands to us."""
    out = []
    for sysid in (2, 7, 255):
        mav = ml.MAVLink(None, srcSystem=sysid, srcComponent=1)
        out.append(mav.heartbeat_encode(1, 3, 129, 12, 4).pack(mav))  # a vehicle in LOITER: not ours
        out.append(mav.local_position_ned_encode(1000, 500.0, 500.0, -10.0, 0, 0, 0).pack(mav))
        out.append(mav.command_long_encode(1, 191, 176, 0, 1, 12, 0, 0, 0, 0, 0).pack(mav))
    return out


VALID = valid_packets()


def forged_packets() -> list[bytes]:
    """Packets claiming to be OUR vehicle (system 1): sent only mutated, so none is valid."""
    mav = ml.MAVLink(None, srcSystem=1, srcComponent=1)
    return [
        mav.heartbeat_encode(1, 3, 129, 12, 4).pack(mav),  # LOITER
        mav.local_position_ned_encode(1000, 500.0, 500.0, -10.0, 0, 0, 0).pack(mav),
        mav.attitude_encode(1000, 1.0, 0.5, 2.0, 0, 0, 0).pack(mav),
    ]


FORGED = forged_packets()


def flip(packet: bytes, index: int, bit: int) -> bytes:
    i = index % len(packet)
    return packet[:i] + bytes([packet[i] ^ (1 << bit)]) + packet[i + 1 :]


@pytest.fixture(scope="module")
def flying_bridge(tmp_path_factory):
    """A bridge commanding the plant (real subprocess, real time x2) for the whole module."""
    tmp = tmp_path_factory.mktemp("hardening")
    port = free_udp_port()
    with plant("--start=0,0,60,0,15", "--start-mode", "GUIDED", "--speedup", "2", "--duration", "400", port=port):
        cfg = SessionConfig(airframe=builtin_airframe(), mission=MissionSpec.of(FAR), wait_s=10.0, max_flight_s=300.0)
        session = FlightSession(cfg)
        bridge = Bridge(f"udpin:127.0.0.1:{port}", [session], tlog_path=tmp / "b.tlog", status=False)
        out: list[Any] = []
        th = threading.Thread(target=lambda: out.extend(bridge.run()), daemon=True)
        th.start()
        end = time.monotonic() + 10
        while session.commands_sent < 20 and time.monotonic() < end:
            time.sleep(0.01)
        assert session.commands_sent >= 20, "the bridge never started commanding"
        yield session, bridge, port, th, out


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.one_of(
        st.binary(min_size=0, max_size=300),
        st.builds(flip, st.sampled_from(VALID + FORGED), st.integers(0, 400), st.integers(0, 7)),
        st.tuples(st.sampled_from(VALID + FORGED), st.integers(1, 40)).map(lambda t: t[0][: -t[1]]),
        st.sampled_from(VALID),  # valid, but from strangers
    )
)
def test_fuzzed_datagrams_change_nothing(flying_bridge, datagram: bytes) -> None:
    bridge, _, port, th, _ = flying_bridge
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.sendto(datagram, ("127.0.0.1", port))
    finally:
        sock.close()
    assert th.is_alive(), "the bridge died"
    assert bridge.tel.target_system == 1
    assert bridge.tel.mode == "GUIDED"  # neither a stranger's LOITER heartbeat nor a broken forged one counts
    att = bridge.tel.attitude
    assert att is not None and abs(att.roll_rad) < 0.6  # the forged 1 rad roll never landed


def test_fuzzing_left_the_bridge_flying(flying_bridge) -> None:
    """After the fuzzing (and a few broken packets of its own: with ``--dist worksteal`` this test may run in another
    process than the fuzzing, on a fixture of its own)."""
    bridge, link, port, th, _ = flying_bridge
    n = bridge.commands_sent
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for k in range(3):  # not MAVLink at all; and our own system's packets with a payload bit flipped
            sock.sendto(b"\x00not mavlink" + bytes([k]), ("127.0.0.1", port))
            sock.sendto(flip(FORGED[k], 12, 3), ("127.0.0.1", port))
    finally:
        sock.close()
    time.sleep(0.5)
    assert th.is_alive() and bridge.commands_sent > n + 5
    assert link.rejected > 0  # the garbage was seen, counted and dropped
    est = bridge.obs.estimate()
    assert est is not None and abs(est.north_m) < 1000.0  # nobody moved our aircraft to 500, 500


def test_other_systems_traffic_is_other_not_bad(flying_bridge) -> None:
    """Issue 13: a ground station's heartbeats (system 255) through a router were "38 packets dropped": normal
    traffic of other systems is counted apart, and the status line and the summary say so."""
    _, link, port, th, _ = flying_bridge
    gcs = ml.MAVLink(None, srcSystem=255, srcComponent=190)
    other_vehicle = ml.MAVLink(None, srcSystem=2, srcComponent=1)
    packets = [gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs) for _ in range(38)]
    packets += [other_vehicle.heartbeat_encode(1, 3, 129, 12, 4).pack(other_vehicle) for _ in range(5)]
    bad0, other0 = link.rejected, link.other
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for data in packets:
            sock.sendto(data, ("127.0.0.1", port))
            time.sleep(0.002)
    finally:
        sock.close()
    end = time.monotonic() + 5.0
    while link.other < other0 + len(packets) and time.monotonic() < end:
        time.sleep(0.02)
    assert th.is_alive()
    assert (link.rejected - bad0, link.other - other0) == (0, 43)
    session = link.sessions[0]  # the I/O loop hands its counts to the session on its next turn
    end = time.monotonic() + 2.0
    while session.packets_other != link.other and time.monotonic() < end:
        time.sleep(0.01)
    assert (session.packets_rejected, session.packets_other) == (link.rejected, link.other)


def test_a_flood_does_not_stall_the_command_stream(flying_bridge) -> None:
    bridge, _, port, th, _ = flying_bridge
    rate_pps = int(os.environ.get("APF_FLOOD_PPS", "20000"))
    seconds = 3.0

    def vehicle_rate(window_s: float) -> tuple[float, float]:
        """Commands per vehicle second and per wall second over a window."""
        n0, t0, w0 = bridge.commands_sent, bridge.history[-1][0], time.monotonic()
        time.sleep(window_s)
        n1, t1, w1 = bridge.commands_sent, bridge.history[-1][0], time.monotonic()
        return (n1 - n0) / (t1 - t0), (n1 - n0) / (w1 - w0)

    quiet_vehicle, quiet_wall = vehicle_rate(1.5)
    # the flood comes from another process, as it would (a thread here would only fight the bridge for the GIL)
    code = FLOODER.format(port=port, pps=rate_pps, seconds=seconds + 0.6)
    flooder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(0.3)
        flood_vehicle, flood_wall = vehicle_rate(seconds)
        out, _ = flooder.communicate(timeout=10)
    finally:
        if flooder.poll() is None:
            flooder.kill()
    sent = [int(out.strip() or 0)]
    achieved = sent[0] / (seconds + 0.6)
    print(f"flood {achieved:.0f} datagrams/s: commands {flood_vehicle:.1f}/vehicle-s (quiet {quiet_vehicle:.1f}), "
          f"{flood_wall:.1f}/wall-s (quiet {quiet_wall:.1f})")  # fmt: skip
    assert th.is_alive()
    assert achieved > 0.5 * rate_pps, "the test could not flood hard enough to mean anything"
    assert flood_vehicle == pytest.approx(25.0, rel=0.10)  # the target rate, per vehicle second
    assert flood_wall >= 0.9 * quiet_wall


def test_a_stations_4_hz_stream_request_is_noticed_and_undone(flying_bridge) -> None:
    """Issue 13: behind MAVProxy (REQUEST_DATA_STREAM(all, 4 Hz) every 15 s; ArduPilot and the plant then reset
    every stream to 4 Hz) the bridge flew on at 4 positions a second. It measures the position rate, asks for
    its streams again, says so once, and the command rate comes back to >= 90 % of --rate."""
    session, link, _, th, _ = flying_bridge
    plant_addr = link.transport.peers[0]  # where the plant's datagrams come from
    gcs = ml.MAVLink(None, srcSystem=255, srcComponent=190)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.sendto(gcs.request_data_stream_encode(1, 1, 0, 4, 1).pack(gcs), plant_addr)  # MAV_DATA_STREAM_ALL
    finally:
        sock.close()
    asked = session.streams.requests
    end = time.monotonic() + 8.0
    while session.streams.requests == asked and time.monotonic() < end:
        time.sleep(0.05)
    assert session.streams.requests == asked + 1, "the fall to 4 Hz was not noticed"
    time.sleep(3.0)  # > a window of vehicle time at the plant's 2x
    assert th.is_alive()
    hz = session.streams.measured_hz
    assert hz is not None and hz >= 0.9 * session.cfg.rate_hz, hz
    newest = session.history[-1][0]
    recent = [vt for vt, _, _ in session.history if vt > newest - 1.0]
    assert len(recent) >= 0.9 * session.cfg.rate_hz, len(recent)
