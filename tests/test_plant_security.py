"""The plant against hostile input: MAVLink 2 signing, fuzzed datagrams, a flood, bad flags (real subprocess, UDP)."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest_plant import free_udp_port, mavutil_link, plant, plant_env, summary_counts
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from apf_mav.core.frames import euler_to_quaternion
from sitl_plant.cli import main

KEY = bytes(range(7, 39))  # 32 bytes
SIGNING_EPOCH = 1420070400
GUIDED = 15


def signer(key: bytes, link_id: int = 0, age_s: float = 0.0, system: int = 255, component: int = 190) -> M.MAVLink:
    mav = M.MAVLink(None, system, component)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = int((time.time() - SIGNING_EPOCH - age_s) * 100_000)
    return mav


def attitude(mav: M.MAVLink, roll_rad: float, thrust: float = 0.5) -> bytes:
    q = euler_to_quaternion(roll_rad, 0.0, 0.0)
    return bytes(mav.set_attitude_target_encode(0, 1, 1, 132, q, 0, 0, 0, thrust).pack(mav))


def signed(msg: Any) -> bool:
    """Whether a packet came signed (``get_signed()`` is only true where the receiver holds the key)."""
    return bool(msg.get_header().incompat_flags & M.MAVLINK_IFLAG_SIGNED)


def collect(m: Any, wall_s: float, out: dict[str, list[Any]]) -> None:
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        msg = m.recv_match(blocking=True, timeout=0.01)
        if msg is not None:
            out.setdefault(msg.get_type(), []).append(msg)


def test_signing_refuses_unsigned_and_wrongly_signed_and_obeys_the_key(tmp_path: Path) -> None:
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    tlog, truth = tmp_path / "plant.tlog", tmp_path / "truth.csv"
    port = free_udp_port()
    args = ("--airborne", "80", "--start-mode", "GUIDED", "--speedup", "5", "--signing-key", str(key_file),
            "--tlog", str(tlog), "--truth", str(truth), "--duration", "25")  # fmt: skip
    with plant(*args, port=port, quiet=False) as proc:
        m = mavutil_link(port)  # a ground station without the key: it can watch
        hb = m.wait_heartbeat(timeout=10)
        assert signed(hb) and hb.custom_mode == GUIDED
        unsigned = M.MAVLink(None, 255, 190)
        wrong = signer(bytes(32 - i for i in range(32)))
        for i in range(1000):  # paced: 100 datagrams per 20 ms
            m.write(attitude(unsigned, -0.5, 1.0))
            m.write(attitude(wrong, -0.5, 1.0))
            if i % 50 == 49:
                time.sleep(0.02)
        seen: dict[str, list[Any]] = {}
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not any(s.errors_comm >= 2000 for s in seen.get("SYS_STATUS", [])):
            collect(m, 0.1, seen)
        status = seen["SYS_STATUS"][-1]
        assert status.errors_comm == 2000 and status.errors_count1 == 0  # all refused, none taken for garbage
        assert min(a.roll for a in seen["ATTITUDE"]) > -0.05  # level, then the GUIDED loiter (clockwise); never -0.5
        assert max(h.throttle for h in seen["VFR_HUD"]) < 50
        assert any("signed" in t.text for t in seen.get("STATUSTEXT", []))

        good = signer(KEY)
        captured = attitude(good, -0.5, 1.0)
        m.write(captured)
        seen.clear()
        end = time.monotonic() + 1.2
        while time.monotonic() < end:  # 6 s of simulated time, 20 Hz
            m.write(attitude(good, -0.5, 1.0))
            collect(m, 0.01, seen)
        assert seen["ATTITUDE"][-1].roll == pytest.approx(-0.5, abs=0.01)  # obeyed
        assert seen["VFR_HUD"][-1].throttle > 90

        # a replay is refused; a new stream may start at most 60 s behind the plant's signing clock
        before = seen["SYS_STATUS"][-1].errors_comm
        m.write(captured)
        old, recent = signer(KEY, link_id=7, age_s=61.0), signer(KEY, link_id=8, age_s=30.0)
        for mav in (old, recent):
            request = mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                              0, 0, 0, 0, 0, 0)  # fmt: skip
            m.write(bytes(request.pack(mav)))
        seen.clear()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not any(s.errors_comm >= before + 2 for s in seen.get("SYS_STATUS", [])):
            collect(m, 0.1, seen)
        assert seen["SYS_STATUS"][-1].errors_comm == before + 2
        assert len(seen.get("AUTOPILOT_VERSION", [])) == 1  # only the recent stream was answered
        assert len([a for a in seen.get("COMMAND_ACK", []) if a.command == M.MAV_CMD_REQUEST_MESSAGE]) == 1
        assert all(signed(msg) for kind in seen.values() for msg in kind)  # everything it sends is signed
        proc.terminate()
        proc.wait(timeout=10)
        assert proc.stdout is not None and proc.stderr is not None
        output = proc.stdout.read() + proc.stderr.read()
    assert b"bad signature 2002" in output
    for blob in (tlog.read_bytes(), truth.read_bytes(), output):
        for secret in (KEY, KEY.hex().encode(), KEY.hex().upper().encode()):
            assert secret not in blob


# ---- fuzz ----------------------------------------------------------------------------------------
class Fuzzed:
    """A plant in GUIDED (no setpoint: its loiter banks right) and a socket that is its master endpoint."""

    def __init__(self, proc: subprocess.Popen[bytes], sock: socket.socket) -> None:
        self.proc, self.sock = proc, sock
        self.plant_addr: tuple[str, int] | None = None
        self.mav = M.MAVLink(None, 255, 190)
        self.mav.robust_parsing = True
        self.rolls: list[float] = []
        self.modes: list[tuple[int, int]] = []
        self.status: Any = None
        self.sent: list[bytes] = []

    def send(self, data: bytes) -> None:
        assert self.plant_addr is not None
        self.sent.append(data)
        self.sock.sendto(data, self.plant_addr)

    def explain(self) -> str:
        recent = "\n".join(d.hex() for d in self.sent[-8:])
        return f"rolls {[r for r in self.rolls if r <= -0.1][:5]}, modes {set(self.modes)}, last sent:\n{recent}"

    def pump(self, wall_s: float) -> None:
        end = time.monotonic() + wall_s
        while True:
            self.sock.settimeout(max(0.0005, end - time.monotonic()))
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                data = b""
            if data:
                self.plant_addr = addr
                for msg in self.mav.parse_buffer(data) or []:
                    if msg.get_type() == "ATTITUDE":
                        self.rolls.append(msg.roll)
                    elif msg.get_type() == "HEARTBEAT":
                        self.modes.append((msg.custom_mode, msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED))
                    elif msg.get_type() == "SYS_STATUS":
                        self.status = msg
            if time.monotonic() >= end:
                return


@pytest.fixture(scope="module")
def fuzzed() -> Iterator[Fuzzed]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    with plant("--airborne", "80", "--start-mode", "GUIDED", "--speedup", "4", "--duration", "120", port=port) as proc:
        f = Fuzzed(proc, sock)
        deadline = time.monotonic() + 10
        while f.plant_addr is None and time.monotonic() < deadline:
            f.pump(0.05)
        assert f.plant_addr is not None
        yield f
    sock.close()


_mav = M.MAVLink(None, 255, 190)
VALID = [  # each would change the vehicle if it arrived intact
    attitude(_mav, -0.6, 1.0),
    bytes(_mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 11, 0, 0, 0, 0, 0).pack(_mav)),  # RTL
    bytes(_mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0).pack(_mav)),
    bytes(_mav.set_mode_encode(1, 1, 12).pack(_mav)),  # LOITER
    bytes(
        _mav.set_attitude_target_encode(0, 1, 1, 132, euler_to_quaternion(-0.6, 0, 0), 0, 0, 0, 1.0).pack(
            _mav, force_mavlink1=True
        )
    ),  # MAVLink 1  # fmt: skip
]


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    base = bytearray(draw(st.sampled_from(VALID)))
    how = draw(st.sampled_from(["flip", "truncate", "crc", "length", "splice"]))
    if how == "flip":  # CRC-16 catches every error of up to 3 bits
        for _ in range(draw(st.integers(1, 3))):
            i = draw(st.integers(0, len(base) - 1))
            base[i] ^= 1 << draw(st.integers(0, 7))
        return bytes(base)
    if how == "truncate":
        return bytes(base[: draw(st.integers(0, len(base) - 1))])
    if how == "crc":
        base[-1] ^= draw(st.integers(1, 255))
        return bytes(base)
    if how == "length":
        wrong = draw(st.integers(0, 255).filter(lambda n: n != base[1]))
        base[1] = wrong
        return bytes(base)
    junk = draw(st.binary(min_size=1, max_size=40))
    cut = draw(st.integers(1, len(base) - 1))
    return bytes(base[:cut]) + junk  # a packet cut short and something else after it


def decodes(data: bytes) -> bool:
    """Whether a fresh pymavlink parser finds any intact packet in ``data`` (then it is not a fuzz case)."""
    parser = M.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    try:
        return any(msg.get_type() != "BAD_DATA" for msg in parser.parse_buffer(data) or [])
    except Exception:
        return False


# mutations can come back intact (a splice that restores the cut byte, one bit flipped twice): those are
# valid packets, which the plant rightly obeys, so they are filtered out by the reference parser
datagrams = (
    st.lists(st.one_of(st.binary(max_size=300), mutated()), min_size=1, max_size=6)
    .map(b"".join)
    .filter(lambda d: not decodes(d))
)


@settings(max_examples=200, deadline=None, database=None)
@given(data=datagrams)
def test_fuzzed_datagrams_change_nothing(fuzzed: Fuzzed, data: bytes) -> None:
    fuzzed.send(data)
    fuzzed.pump(0.002)
    assert fuzzed.proc.poll() is None
    assert all(r > -0.1 for r in fuzzed.rolls), fuzzed.explain()  # no -0.6 rad setpoint applied
    assert all(mode == (GUIDED, M.MAV_MODE_FLAG_SAFETY_ARMED) for mode in fuzzed.modes), fuzzed.explain()


def test_after_the_fuzz_it_still_obeys_and_has_counted(fuzzed: Fuzzed) -> None:
    """After the fuzzing, and 150 packets with a broken CRC of its own: with ``--dist worksteal`` this test may run in
    another process than the fuzzing, on a fresh plant that saw none (it then failed with 0 errors counted)."""
    assert fuzzed.plant_addr is not None
    for k in range(150):
        broken = bytearray(VALID[k % len(VALID)])
        broken[-1] ^= 0x55
        fuzzed.send(bytes(broken))
    fuzzed.pump(0.6)  # a SYS_STATUS (1 Hz simulated) after the fuzz
    assert fuzzed.proc.poll() is None and fuzzed.status is not None and fuzzed.status.errors_count1 > 100
    fuzzed.send(VALID[3])  # an intact SET_MODE LOITER is obeyed at once
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and (not fuzzed.modes or fuzzed.modes[-1][0] != 12):
        fuzzed.pump(0.05)
    assert fuzzed.modes[-1][0] == 12


# ---- flood ---------------------------------------------------------------------------------------
FLOODER = r"""
import random, socket, sys, time
from pymavlink.dialects.v20 import ardupilotmega as M
port, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
rng = random.Random(1)
mav = M.MAVLink(None, 200, 1)
valid = [mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav), mav.radio_status_encode(1, 2, 3, 4, 5, 6, 7).pack(mav),
         mav.set_attitude_target_encode(0, 7, 1, 132, [1, 0, 0, 0], 0, 0, 0, 1.0).pack(mav),
         mav.command_long_encode(9, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)]
garbage = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 120))) for _ in range(64)] + [b"\xfd" * 5000]
pool = valid * 16 + garbage
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
t0 = time.monotonic(); sent = 0
while True:
    now = time.monotonic() - t0
    if now >= seconds:
        break
    while sent < now * rate:
        try:
            s.sendto(pool[sent % len(pool)], ("127.0.0.1", port))
        except OSError:
            pass
        sent += 1
    time.sleep(0.0005)
print(sent, time.monotonic() - t0)
"""


def sim_rate(samples: list[tuple[float, int]]) -> float:
    (w0, t0), (w1, t1) = samples[0], samples[-1]
    return (t1 - t0) / 1000 / (w1 - w0)


def test_a_flood_does_not_stall_the_physics() -> None:
    port = free_udp_port()
    with plant("--airborne", "100", "--speedup", "2", "--duration", "60", port=port, quiet=False) as proc:
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        interval = M.MAV_CMD_SET_MESSAGE_INTERVAL
        m.mav.command_long_send(1, 1, interval, 0, M.MAVLINK_MSG_ID_ATTITUDE, 20_000, 0, 0, 0, 0, 0)
        plant_port = next(iter(m.clients))[1]

        def measure(wall_s: float) -> list[tuple[float, int]]:
            """(wall, time_boot_ms) of every ATTITUDE for wall_s, after dropping what was queued before."""
            while m.recv_match(blocking=False) is not None:
                pass
            out: list[tuple[float, int]] = []
            end = time.monotonic() + wall_s
            while time.monotonic() < end:
                msg = m.recv_match(type="ATTITUDE", blocking=True, timeout=0.05)
                if msg is not None:
                    out.append((time.monotonic(), msg.time_boot_ms))
            return out

        quiet = measure(1.0)
        flooder = subprocess.Popen([sys.executable, "-c", FLOODER, str(plant_port), "20000", "2.2"], env=plant_env(),
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
        try:
            time.sleep(0.2)  # the flood is on
            m.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, GUIDED, 0, 0, 0, 0, 0)  # from the master peer
            flood = measure(1.8)
            out, _ = flooder.communicate(timeout=10)
        finally:
            if flooder.poll() is None:
                flooder.kill()
                flooder.wait(timeout=5)
        sent, seconds = out.split()
        offered = int(sent) / float(seconds)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
        proc.terminate()
        proc.wait(timeout=10)
        assert proc.stderr is not None
        counts = summary_counts(proc.stderr.read().decode())
    rate_quiet, rate_flood = sim_rate(quiet), sim_rate(flood)
    print(f"flood {offered:.0f} datagrams/s: simulated/wall {rate_flood:.3f} (quiet {rate_quiet:.3f}, target 2); "
          f"plant dropped {counts['overload']} over budget, {counts['bad data']} bad, {counts['wrong target']} "
          f"not ours")  # fmt: skip
    assert offered > 18_000
    assert rate_flood == pytest.approx(2.0, rel=0.10) and rate_quiet == pytest.approx(2.0, rel=0.10)
    assert counts["overload"] > 10_000 and counts["wrong target"] > 100 and counts["bad data"] > 100
    assert hb is not None and hb.custom_mode == GUIDED  # the command from the master endpoint got through the flood


# ---- bad input -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv",
    [
        ["--seed", "x"],
        ["--seed", "-1"],
        ["--loss", "1"],
        ["--loss", "lots"],
        ["--latency-ms", "-5"],
        ["--latency-ms", "inf"],
        ["--latency-ms", "10", "--jitter-ms", "20"],
        ["--jitter-ms", "-1"],
        ["--gps-glitch", "30,50,0"],
        ["--gps-glitch", "30,north,0,2"],
        ["--gps-glitch", "30,50,0,0"],
        ["--wind", "1,2"],
        ["--wind", "1,2,nan"],
        ["--wind", "1,2,500"],
        ["--blackout", "5"],
        ["--blackout", "5,-1"],
        ["--signing-key", "/nonexistent/key"],
        ["--signing-key", os.devnull],
        ["--lockstep-resend-ms", "0"],
        ["--lockstep-resend-ms", "soon"],
    ],
)
def test_bad_fault_and_signing_flags_are_one_line_and_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]):
    assert main(["--master", f"udpout:127.0.0.1:{free_udp_port()}", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sitl-plant: ") and err.count("\n") == 1 and "Traceback" not in err
    assert argv[0] in err


def test_broadcast_target_is_obeyed_and_other_components_are_not() -> None:
    port = free_udp_port()
    with plant("--airborne", "80", "--speedup", "5", port=port):
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        m.mav.command_long_send(1, 50, M.MAV_CMD_DO_SET_MODE, 0, 1, 11, 0, 0, 0, 0, 0)  # RTL for component 50
        m.mav.command_long_send(0, 0, M.MAV_CMD_DO_SET_MODE, 0, 1, GUIDED, 0, 0, 0, 0, 0)  # broadcast: GUIDED
        seen: dict[str, list[Any]] = {}
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not any(h.custom_mode == GUIDED for h in seen.get("HEARTBEAT", [])):
            collect(m, 0.05, seen)
        q = euler_to_quaternion(-0.4, 0.0, 0.0)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # SET_ATTITUDE_TARGET to system 0 (broadcast), as ArduPilot and PX4 take it
            m.mav.set_attitude_target_send(0, 0, 0, 132, q, 0, 0, 0, 0.5)
            collect(m, 0.02, seen)
        modes = {h.custom_mode for h in seen["HEARTBEAT"]}
        assert GUIDED in modes and 11 not in modes
        assert seen["ATTITUDE"][-1].roll == pytest.approx(-0.4, abs=0.01)
        assert any("component 50" in t.text for t in seen.get("STATUSTEXT", []))
        assert math.isfinite(seen["ATTITUDE"][-1].pitch)


def test_a_huge_mission_count_is_refused_without_holding_state() -> None:
    port = free_udp_port()
    with plant("--airborne", "80", "--speedup", "5", port=port):
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        m.mav.mission_count_send(1, 1, 60_000, 0)
        ack = m.recv_match(type="MISSION_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.type == M.MAV_MISSION_NO_SPACE
        assert m.recv_match(type="MISSION_REQUEST_INT", blocking=True, timeout=0.3) is None


def test_a_sigterm_while_datagrams_are_parsed_ends_the_plant_cleanly(tmp_path: Path) -> None:
    """SIGTERM is the plant's stop (``apf-mav sitl`` sends it at the end of every flight). Landing while pymavlink
    parses a datagram, it was swallowed by the parser's ``except Exception`` (kept for pymavlink's errors on
    malformed input): the plant flew on, was killed 5 s later and lost its truth file's last buffer. Every trial
    stops within 2 s, with status 0, its exit summary and a complete truth file (no row cut short)."""
    mav = M.MAVLink(None, 255, 190)
    burst = b"".join(bytes(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)) for _ in range(60))  # 60 packets a datagram
    for trial in range(4):
        port = free_udp_port()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", port))
        sock.settimeout(10.0)
        truth = tmp_path / f"truth-{trial}.csv"
        with plant("--truth", str(truth), port=port, quiet=False) as proc:
            _, addr = sock.recvfrom(65535)  # the plant's first telemetry: where it listens
            sock.setblocking(False)
            end = time.monotonic() + 0.3 + 0.1 * trial
            while time.monotonic() < end:
                sock.sendto(burst, addr)
                time.sleep(0.0005)
            proc.terminate()
            stop = time.monotonic() + 2.0
            while proc.poll() is None and time.monotonic() < stop:
                sock.sendto(burst, addr)  # the flood goes on while it stops
                time.sleep(0.0005)
            assert proc.poll() == 0, f"trial {trial}: the plant did not stop on SIGTERM within 2 s"
            assert proc.stderr is not None
            assert b" steps, " in proc.stderr.read()
        sock.close()
        lines = truth.read_text().split("\n")  # closed, not killed: whole rows, each as wide as the header
        assert lines[-1] == "" and len(lines) >= 3
        assert {line.count(",") for line in lines[:-1]} == {lines[0].count(",")}
