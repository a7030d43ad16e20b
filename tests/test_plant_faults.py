"""Fault injection end to end, in lockstep: loss, latency, GPS glitch, wind and blackout on a real plant subprocess."""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest_plant import answer_until_exit, free_udp_port, plant, summary_counts

from apf_mav.core.geo import GeoOrigin, geodetic_to_ned
from apf_mav.formats.trajectory import INDEX, read_csv
from sitl_plant.faults import DelayLine, FaultConfig, Wire, datagram_key
from sitl_plant.lockstep import LockstepClient, Step

GUIDED = 15
HOME = GeoOrigin(-35.363261, 149.165230, 584.0)
Controller = Callable[[LockstepClient, Step, int], None]


class Flight:
    def __init__(self, truth: Path, wall_s: float, stderr: str, steps: list[Step], walls: list[float]) -> None:
        self.truth, self.wall_s, self.stderr, self.steps, self.walls = truth, wall_s, stderr, steps, walls

    def rows(self) -> list[list[float]]:
        return read_csv(self.truth)

    def messages(self, kind: str) -> list[Any]:
        return [m for s in self.steps for m in s.messages if m.get_type() == kind]


def fly(tmp_path: Path, name: str, controller: Controller, *extra: str, steps: int, duration_s: float | None = None,
        start: tuple[str, ...] = ("--airborne", "80")) -> Flight:  # fmt: skip
    """``steps`` lockstep steps of ``controller``; the plant's truth file, wall time, stderr and every step seen."""
    truth = tmp_path / f"{name}.csv"
    port = free_udp_port()
    seen: list[Step] = []
    walls: list[float] = []
    duration = str(duration_s if duration_s is not None else steps / 50)
    with LockstepClient(port) as ctl, plant("--lockstep", *start, "--duration", duration, "--truth", str(truth),
                                              *extra, port=port, quiet=False) as proc:  # fmt: skip
        t0 = time.monotonic()
        for k in range(steps):
            step = ctl.next_step(timeout_s=10.0)
            seen.append(step)
            walls.append(time.monotonic())
            controller(ctl, step, k)
        assert answer_until_exit(ctl, proc) == 0
        wall = time.monotonic() - t0
        assert proc.stderr is not None
        err = proc.stderr.read().decode()
    return Flight(truth, wall, err, seen, walls)


def altitude_hold(ctl: LockstepClient, step: Step, k: int) -> None:
    """Closed loop on whatever telemetry got through: GUIDED (asked again until the heartbeat says so), 88 m."""
    hb = ctl.latest.get("HEARTBEAT")
    if hb is None or hb.custom_mode != GUIDED:
        if k % 5 == 0:
            ctl.set_mode(GUIDED)
        ctl.reply_idle(step)
        return
    pos = ctl.latest.get("GLOBAL_POSITION_INT")
    alt = pos.relative_alt / 1000 if pos is not None else 80.0
    ctl.reply_attitude(step, 0.3, max(-0.2, min(0.2, 0.03 * (88.0 - alt))), 0.5)


LOSSY = ("--loss", "0.2", "--latency-ms", "50", "--jitter-ms", "10")


def test_lossy_late_lockstep_flies_a_closed_loop_and_the_seed_reproduces_it(tmp_path: Path) -> None:
    clean = fly(tmp_path, "clean", altitude_hold, steps=250)
    a = fly(tmp_path, "a", altitude_hold, *LOSSY, "--seed", "7", steps=250)
    b = fly(tmp_path, "b", altitude_hold, *LOSSY, "--seed", "7", steps=250)
    c = fly(tmp_path, "c", altitude_hold, *LOSSY, "--seed", "8", steps=100)
    print(f"lockstep 250 steps: clean {clean.wall_s:.2f} s, loss 0.2 + 50+-10 ms {a.wall_s:.2f} s "
          f"({a.wall_s / clean.wall_s:.1f}x slower)")  # fmt: skip
    assert a.truth.read_bytes() == b.truth.read_bytes()
    assert a.rows()[:100] != c.rows()  # another seed, other losses
    rows = a.rows()
    assert len(rows) == 250 and [s.t_us for s in a.steps] == [k * 20_000 for k in range(250)]  # time advanced
    assert rows[-1][INDEX["alt_m"]] == pytest.approx(88.0, abs=3.0)  # the loop closed through the faults
    assert rows[-1][INDEX["bank_cmd_rad"]] == pytest.approx(0.3, abs=1e-6)
    counts = summary_counts(a.stderr)
    assert counts["steps"] == 250
    for way in ("out", "in"):
        assert 0.12 < counts[f"{way} lost"] / counts[way] < 0.28, counts
    assert "wire:" not in clean.stderr  # no faults, no fault path
    assert a.wall_s < 15.0


def test_latency_delays_telemetry_and_commands_by_whole_steps(tmp_path: Path) -> None:
    def bank_from_step_20(ctl: LockstepClient, step: Step, k: int) -> None:
        if k == 2:
            ctl.set_mode(GUIDED)
        if k >= 20:
            ctl.reply_attitude(step, 0.25, 0.0, 0.5)
        else:
            ctl.reply_idle(step)

    f = fly(tmp_path, "late", bank_from_step_20, "--latency-ms", "50", steps=60)
    # telemetry of t is seen at the first step at or after t + 50 ms: 60 ms later at 50 Hz
    for step in f.steps[5:]:
        att = [m for m in step.messages if m.get_type() == "ATTITUDE"]
        for m in att:
            assert m.time_boot_ms == step.t_us // 1000 - 60
    assert any(m.get_type() == "ATTITUDE" for s in f.steps[5:] for m in s.messages)
    rows = f.rows()
    # the command of step 20 acts at step 23; GUIDED (sent at step 2) took effect at step 5
    assert rows[22][INDEX["bank_cmd_rad"]] != pytest.approx(0.25, abs=1e-6)
    assert rows[23][INDEX["bank_cmd_rad"]] == pytest.approx(0.25, abs=1e-6)
    modes = [(s.t_us, m.custom_mode) for s in f.steps for m in s.messages if m.get_type() == "HEARTBEAT"]
    assert min(t for t, mode in modes if mode == GUIDED) == 8 * 20_000  # entered at step 5, seen 3 steps later


def test_gps_glitch_moves_the_reported_position_not_the_truth(tmp_path: Path) -> None:
    def idle(ctl: LockstepClient, step: Step, k: int) -> None:
        ctl.reply_idle(step)

    f = fly(tmp_path, "glitch", idle, "--gps-glitch", "1,50,-20,2", steps=200)
    rows = f.rows()
    truth = {round(r[0] * 1000): r for r in rows}

    def offset(t_ms: int, north: float, east: float) -> tuple[float, float]:
        r = truth[t_ms]
        return north - r[INDEX["north_m"]], east - r[INDEX["east_m"]]

    checked = {"LOCAL_POSITION_NED": 0, "GLOBAL_POSITION_INT": 0, "GPS_RAW_INT": 0}
    for m in f.messages("LOCAL_POSITION_NED"):
        inside = 1000 <= m.time_boot_ms < 3000
        dn, de = offset(m.time_boot_ms, m.x, m.y)
        assert (dn, de) == (pytest.approx(50.0 if inside else 0.0, abs=1e-3), pytest.approx(-20.0 if inside else 0.0,
                                                                                              abs=1e-3))  # fmt: skip
        checked["LOCAL_POSITION_NED"] += inside
    for m in f.messages("GLOBAL_POSITION_INT") + f.messages("GPS_RAW_INT"):
        t_ms = m.time_boot_ms if m.get_type() == "GLOBAL_POSITION_INT" else m.time_usec // 1000
        inside = 1000 <= t_ms < 3000
        north, east, _ = geodetic_to_ned(m.lat / 1e7, m.lon / 1e7, HOME.alt_m, HOME)
        dn, de = offset(t_ms, north, east)
        assert math.hypot(dn - (50.0 if inside else 0.0), de - (-20.0 if inside else 0.0)) < 0.05
        checked[m.get_type()] += inside
    assert checked["LOCAL_POSITION_NED"] >= 19 and checked["GLOBAL_POSITION_INT"] >= 19 and checked["GPS_RAW_INT"] >= 3
    # the truth flies on smoothly through the glitch (the loiter does not chase the false fix)
    steps = [math.dist(a[1:3], b[1:3]) for a, b in zip(rows, rows[1:])]
    assert max(steps) < 0.5


def test_wind_shifts_ground_velocity_and_drifts_the_truth(tmp_path: Path) -> None:
    def straight(ctl: LockstepClient, step: Step, k: int) -> None:
        ctl.reply_attitude(step, 0.0, 0.02, 0.3)  # GUIDED from the start: every axis forced, no position feedback

    start = ("--start", "0,0,100,0,15", "--start-mode", "GUIDED")
    still = ("--atmosphere", "constant")  # the wind's sink would change the ISA's density, and so the airspeed reported
    calm = fly(tmp_path, "calm", straight, *still, steps=150, start=start)
    windy = fly(tmp_path, "windy", straight, *still, "--wind", "3,-2,0.5", steps=150, start=start)
    for rc, rw in zip(calm.rows(), windy.rows()):
        t = rc[0]
        assert rw[INDEX["north_m"]] - rc[INDEX["north_m"]] == pytest.approx(3.0 * t, abs=1e-6)
        assert rw[INDEX["east_m"]] - rc[INDEX["east_m"]] == pytest.approx(-2.0 * t, abs=1e-6)
        assert rw[INDEX["alt_m"]] - rc[INDEX["alt_m"]] == pytest.approx(-0.5 * t, abs=1e-6)
        assert rw[INDEX["speed_mps"]] == rc[INDEX["speed_mps"]]  # airspeed: the same flight through the air
    hud_c, hud_w = calm.messages("VFR_HUD"), windy.messages("VFR_HUD")
    pos_c, pos_w = calm.messages("LOCAL_POSITION_NED"), windy.messages("LOCAL_POSITION_NED")
    assert len(hud_c) == len(hud_w) > 5 and len(pos_c) == len(pos_w) > 20
    for c, w in zip(hud_c, hud_w):
        assert w.airspeed == c.airspeed
        assert w.groundspeed == pytest.approx(math.hypot(c.groundspeed * 1.0 + 3.0, 2.0), abs=0.05)  # heading north
    for c, w in zip(pos_c, pos_w):
        assert (w.vx - c.vx, w.vy - c.vy, w.vz - c.vz) == (pytest.approx(3.0, abs=1e-5), pytest.approx(-2.0, abs=1e-5),
                                                           pytest.approx(0.5, abs=1e-5))  # fmt: skip


def test_lockstep_blackout_flies_on_alone_at_the_speedup_pace(tmp_path: Path) -> None:
    def bank(ctl: LockstepClient, step: Step, k: int) -> None:
        if k == 1:
            ctl.set_mode(GUIDED)
        ctl.reply_attitude(step, -0.3, 0.0, 0.5)

    f = fly(tmp_path, "blackout", bank, "--blackout", "1,4", "--speedup", "20", steps=100, duration_s=6.0)
    ts = [s.t_us for s in f.steps]
    assert ts[:50] == [k * 20_000 for k in range(50)]
    assert ts[50] == 5_000_000  # nothing from 1 s to 5 s, then the plant is back at 5 s
    assert [m for m in f.steps[50].messages if m.get_type() == "ATTITUDE"][0].time_boot_ms == 5000
    rows = f.rows()
    assert len(rows) == 100 + 200  # it flew the 200 blackout steps on its own
    bank_cmd = [r[INDEX["bank_cmd_rad"]] for r in rows]
    assert all(b == pytest.approx(-0.3, abs=1e-6) for b in bank_cmd[2:50])
    # GUIDED's 3 s timeout (last setpoint at 0.98 s) hands the aircraft to the loiter inside the blackout
    assert bank_cmd[int(3.96 * 50)] == pytest.approx(-0.3, abs=1e-6) and bank_cmd[int(4.1 * 50)] > 0.0
    assert f.walls[50] - f.walls[49] == pytest.approx(4.0 / 20, abs=0.1)  # simulated time / --speedup of wall time
    counts = summary_counts(f.stderr)
    assert counts["out blackout"] >= 40 and counts["out lost"] == 0  # the telemetry of 4 s (10 Hz at most)


def test_fault_decisions_are_pure_and_the_delay_line_keeps_order() -> None:
    cfg = FaultConfig(seed=3, loss=0.3, latency_ms=40.0, jitter_ms=30.0)
    w1, w2 = Wire(cfg), Wire(FaultConfig(seed=3, loss=0.3, latency_ms=40.0, jitter_ms=30.0))
    draws = [w1.outgoing(0, k, n) for k in range(200) for n in range(3)]
    assert draws == [w2.outgoing(0, k, n) for k in range(200) for n in range(3)]
    assert 0.2 < sum(d is None for d in draws) / len(draws) < 0.4
    delays = [d for d in draws if d is not None]
    assert min(delays) >= 10_000 and max(delays) <= 70_000
    # the incoming key ignores sequence numbers, checksums and signatures
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, 255, 190)
    msg = mav.heartbeat_encode(6, 8, 0, 0, 0)
    first = msg.pack(mav)
    mav.seq = 77
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = b"k" * 32, True, 12345
    again = msg.pack(mav)
    assert first != again and datagram_key(first) == datagram_key(again)
    assert datagram_key(first) != datagram_key(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav))
    line: DelayLine[int] = DelayLine(3)
    for i, release in enumerate((50, 10, 30)):
        assert line.push(release, i)
    assert not line.push(0, 99)  # bounded
    assert line.pop_due(49) == [] and line.pop_due(50) == [0, 1, 2]  # nothing overtakes


def test_real_time_blackout_silences_both_ways(tmp_path: Path) -> None:
    """At --speedup 5 a 2 s blackout is 0.4 s of silence; a command sent into it is lost, one after it obeyed."""
    from conftest_plant import mavutil_link
    from pymavlink.dialects.v20 import ardupilotmega as M

    port = free_udp_port()
    with plant("--airborne", "80", "--speedup", "5", "--blackout", "2,2", "--duration", "30", port=port) as proc:
        m = mavutil_link(port)
        m.wait_heartbeat(timeout=10)
        arrivals: list[tuple[float, int]] = []
        sent_in_blackout = False
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and (not arrivals or arrivals[-1][1] < 5000):
            msg = m.recv_match(type="ATTITUDE", blocking=True, timeout=0.05)
            if msg is not None:
                arrivals.append((time.monotonic(), msg.time_boot_ms))
            elif arrivals and arrivals[-1][1] >= 1900 and not sent_in_blackout:
                m.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 11, 0, 0, 0, 0, 0)  # RTL, into the silence
                sent_in_blackout = True
        gaps = [(b[0] - a[0], a[1], b[1]) for a, b in zip(arrivals, arrivals[1:])]
        wall_gap, before, after = max(gaps)
        assert sent_in_blackout and before < 2000 <= 4000 <= after and wall_gap == pytest.approx(0.4, abs=0.1)
        assert all(m.custom_mode != 11 for m in [m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)] if m)
        m.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 11, 0, 0, 0, 0, 0)
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert proc.poll() is None


def test_signed_lossy_late_lockstep_keeps_signing_timestamps_rising(tmp_path: Path) -> None:
    """The marker overtakes held-back telemetry and repeats interleave with heartbeats: a checking receiver
    (the client holds the key, so its parser refuses replays) must still get every marker and the telemetry."""
    key_file = tmp_path / "key"
    key_file.write_text("correct horse battery staple")
    from apf_mav.mavlink.signing import load_signing_key

    key = load_signing_key(key_file)
    port = free_udp_port()
    args = ("--lockstep", "--airborne", "80", "--duration", "4", "--signing-key", str(key_file), "--loss", "0.2",
            "--latency-ms", "50", "--jitter-ms", "10", "--lockstep-resend-ms", "1")  # fmt: skip
    with LockstepClient(port, signing_key=key) as ctl, plant(*args, port=port, quiet=False) as proc:
        attitudes = 0
        for k in range(200):
            step = ctl.next_step(timeout_s=10.0)
            assert step.t_us == k * 20_000
            attitudes += sum(m.get_type() == "ATTITUDE" for m in step.messages)
            if k % 5 == 0:
                ctl.set_mode(GUIDED)
            ctl.reply_attitude(step, 0.2, 0.0, 0.5)
        assert answer_until_exit(ctl, proc) == 0
        assert proc.stderr is not None
        err = proc.stderr.read().decode()
    assert ctl.mav.signing.badsig_count == 0 and ctl.mav.signing.goodsig_count > 200
    assert 0.6 * 0.8 * 40 < attitudes <= 40  # 10 Hz for 4 s, a fifth lost on the way
    assert summary_counts(err)["bad signature"] == 0
    assert int(re.search(r"(\d+) marker repeats", err).group(1)) > 20  # type: ignore[union-attr]
