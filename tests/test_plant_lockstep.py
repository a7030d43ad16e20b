"""Lockstep end to end: a real plant subprocess driven by the controller-side helper over UDP."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest_plant import free_udp_port, plant

from apf_mav.formats.trajectory import COLUMNS, INDEX, read_csv
from sitl_plant.lockstep import LockstepClient, Step

Controller = Callable[[LockstepClient, Step, int], None]
GUIDED, LOITER = 15, 12


AIRBORNE = ("--airborne", "80")


def fly(tmp_path: Path, name: str, controller: Controller, *extra: str, duration_s: float = 20.0,
        observe: Callable[[Step], None] | None = None, start: tuple[str, ...] = AIRBORNE) -> Path:  # fmt: skip
    """Run the plant in lockstep for ``duration_s`` with ``controller(client, step, k)`` answering every step."""
    truth = tmp_path / f"{name}.csv"
    port = free_udp_port()
    with LockstepClient(port) as ctl, plant("--lockstep", *start, "--duration", str(duration_s),
                                              "--truth", str(truth), *extra, port=port) as proc:  # fmt: skip
        for k in range(round(duration_s * 50)):
            step = ctl.next_step(timeout_s=10.0)
            assert step.t_us == k * 20_000
            if observe is not None:
                observe(step)
            controller(ctl, step, k)
        assert proc.wait(timeout=10) == 0, proc.stderr.read().decode() if proc.stderr else ""
    return truth


def guided_sweep(ctl: LockstepClient, step: Step, k: int) -> None:
    if k == 0:
        ctl.arm()
    if k == 10:
        ctl.set_mode(GUIDED)
    t = step.t_us / 1e6
    if 10 <= k < 600:
        ctl.reply_attitude(step, math.radians(20.0 * math.sin(t / 3.0)), math.radians(2.0), 0.3 + 0.1 * math.cos(t))
    else:
        ctl.reply_idle(step)


def test_two_runs_give_identical_truth_files(tmp_path: Path) -> None:
    a = fly(tmp_path, "a", guided_sweep)
    b = fly(tmp_path, "b", guided_sweep)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_text().splitlines()[0] == ",".join(COLUMNS)
    rows = read_csv(a)
    assert len(rows) == 1000 and rows[0][0] == 0.0 and rows[-1][0] == pytest.approx(19.98)
    # the reply to step k is the command over [t_k, t_k+1): row k shows it (through float32 fields)
    for k in (11, 300, 599):
        t = k * 0.02
        assert rows[k][INDEX["bank_cmd_rad"]] == pytest.approx(math.radians(20.0 * math.sin(t / 3.0)), abs=1e-6)
        assert rows[k][INDEX["gamma_cmd_rad"]] == pytest.approx(math.radians(2.0), abs=1e-6)
        assert rows[k][INDEX["thrust_cmd_n"]] == pytest.approx(200 * (0.3 + 0.1 * math.cos(t)), abs=1e-4)
    # 3 s after the last setpoint (step 599) every axis is back with the loiter around the GUIDED entry point
    assert rows[599 + 151][INDEX["thrust_cmd_n"]] != pytest.approx(200 * (0.3 + 0.1 * math.cos(599 * 0.02)), abs=1e-3)
    assert all(r[INDEX["wp_index"]] == -1 for r in rows)


def test_the_stream_outside_guided_changes_nothing(tmp_path: Path) -> None:
    def streams_in_loiter(ctl: LockstepClient, step: Step, k: int) -> None:
        ctl.reply_attitude(step, math.radians(-25.0), math.radians(3.0), 0.5)

    def idle(ctl: LockstepClient, step: Step, k: int) -> None:
        ctl.reply_idle(step)

    a = fly(tmp_path, "stream", streams_in_loiter, duration_s=6.0)
    b = fly(tmp_path, "idle", idle, duration_s=6.0)
    assert a.read_bytes() == b.read_bytes()


def test_stale_replies_are_counted_and_ignored(tmp_path: Path) -> None:
    seen: dict[str, int] = {}

    def stale_then_idle(ctl: LockstepClient, step: Step, k: int) -> None:
        if k == 1:
            ctl.set_mode(GUIDED)
        if 2 <= k < 5:  # echoes the previous step: stale, must not act
            ctl.send(ctl.mav.set_attitude_target_encode(step.t_us // 1000 - 20, 1, 1, 132, [1.0, 0, 0, 0.0], 0, 0, 0,
                                                        1.0))  # fmt: skip
        ctl.reply_idle(step)

    def observe(step: Step) -> None:
        for m in step.messages:
            if m.get_type() == "SYS_STATUS":
                seen["stale"] = m.errors_count4
                seen["comm"] = m.errors_comm

    truth = fly(tmp_path, "stale", stale_then_idle, duration_s=2.2, observe=observe)
    assert seen["stale"] == 3 and seen["comm"] == 3
    rows = read_csv(truth)
    assert all(r[INDEX["thrust_cmd_n"]] < 150.0 for r in rows)


def test_px4_offboard_needs_a_stream_and_fails_safe(tmp_path: Path) -> None:
    acks: list[tuple[int, int]] = []
    modes: list[int] = []
    texts: list[tuple[int, str]] = []

    def controller(ctl: LockstepClient, step: Step, k: int) -> None:
        if k == 5:
            ctl.set_mode(6)  # OFFBOARD before any setpoint: refused
        if k == 60:
            ctl.set_mode(6)  # after 1 s of setpoints: accepted
        if k < 100:
            ctl.reply_attitude(step, math.radians(15.0), 0.0, 0.4, type_mask=7)
        else:
            ctl.reply_idle(step)  # stream stops at t = 2 s

    def observe(step: Step) -> None:
        for m in step.messages:
            if m.get_type() == "COMMAND_ACK":
                acks.append((m.command, m.result))
            elif m.get_type() == "HEARTBEAT":
                modes.append(m.custom_mode)
            elif m.get_type() == "STATUSTEXT":
                texts.append((step.t_us, m.text))

    fly(tmp_path, "px4", controller, "--autopilot", "px4", duration_s=4.0, observe=observe)
    assert acks == [(176, 2), (176, 0)]  # DENIED, then ACCEPTED
    assert 6 << 16 in modes and modes[-1] == (4 << 16) | (3 << 24)  # OFFBOARD, then AUTO.LOITER
    failsafe = [t for t, text in texts if text.startswith("Failsafe")]
    assert failsafe and 3_000_000 <= failsafe[0] <= 3_100_000  # COM_OF_LOSS_T = 1 s after the last setpoint


def test_ground_start_sits_until_armed_in_takeoff_then_climbs(tmp_path: Path) -> None:
    def controller(ctl: LockstepClient, step: Step, k: int) -> None:
        if k == 50:
            ctl.arm()
        if k == 100:
            ctl.set_mode(13)  # TAKEOFF
        ctl.reply_idle(step)

    rows = read_csv(fly(tmp_path, "ground", controller, duration_s=30.0, start=()))
    assert all(r[INDEX["speed_mps"]] == 0.0 and r[INDEX["alt_m"]] == 0.0 for r in rows[:101])
    assert rows[-1][INDEX["alt_m"]] == pytest.approx(30.0, abs=2.0)
    assert rows[-1][INDEX["speed_mps"]] == pytest.approx(15.0, abs=1.0)
