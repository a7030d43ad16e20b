"""``apf-mav sitl --ardupilot``: the local loop against the real ArduPlane firmware, and the new flags.

Bad input (no such binary, not executable, one that exits at once or never speaks MAVLink, a flag
that does not apply) is checked with real subprocesses and stand-in executables: one line, exit 2
or 3, and no process left behind. The flights need an ArduPlane SITL build: set ``APF_ARDUPLANE``
to the ``arduplane`` binary (see ``../shared/reference/arduplane-sitl.md``); without it they are
skipped, saying so. The longer ones (the speed change, the angle-of-attack legs) are also ``slow``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from apf_mav.batch.compiled import available as compiled_available
from apf_mav.core.laps import lap
from apf_mav.drivers.ardupilot import ardupilot_command, raised, run_ardupilot
from apf_mav.drivers.sim import run as sim_run
from apf_mav.errors import LinkFailure
from apf_mav.formats.resolve import resolve_scenario

ARDUPLANE = os.environ.get("APF_ARDUPLANE")
needs_arduplane = pytest.mark.skipif(
    not ARDUPLANE or not Path(ARDUPLANE).is_file(),
    reason="APF_ARDUPLANE is not set to an ArduPlane SITL binary (build: ../shared/reference/arduplane-sitl.md)",
)
TOML = """
name = "short"
duration_s = 60.0
airframe = "arduplane-sitl-plane"
[start]
north_m = 0.0
east_m = 0.0
alt_m = 100.0
speed_mps = 22.0
[mission]
waypoints = [[300.0, 0.0, 100.0]]
"""


def cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "apf_mav.cli", *args], capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip


def one_line(p: subprocess.CompletedProcess[str], code: int, needle: str) -> None:
    lines = p.stderr.strip().splitlines()
    assert p.returncode == code, p.stderr
    assert "Traceback" not in p.stderr and needle in lines[-1], p.stderr
    assert len([ln for ln in lines if ln.startswith("apf-mav: error")]) == 1


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--ardupilot", "/nonexistent/arduplane"], "--ardupilot: no such file: '/nonexistent/arduplane'"),
        (["--ardupilot", "/tmp"], "--ardupilot: not a file"),
        (["--ardupilot", __file__], "--ardupilot: not executable"),
        (["--alt-offset", "50"], "--alt-offset: applies to --ardupilot only"),
        (["--ardupilot", sys.executable, "--loss", "0.1"], "--loss: is for the bundled plant; not with --ardupilot"),
        (["--ardupilot", sys.executable, "--alt-offset", "-5"], "--alt-offset: must be within 0..10000 m"),
        (["--ardupilot", sys.executable, "--alt-offset", "0", "--speedup", "1000"], "--speedup: must be within"),
        (["--ardupilot", sys.executable, "--autopilot", "px4"], "--autopilot: ArduPlane SITL speaks ardupilot"),
    ],
)
def test_bad_flags_one_line_exit_2(tmp_path: Path, extra: list[str], needle: str) -> None:
    one_line(cli("sitl", "arduplane-figure8", "--out", str(tmp_path / "o"), *extra), 2, needle)


def test_a_take_off_too_low_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "low.toml"
    f.write_text(TOML.replace("alt_m = 100.0", "alt_m = 5.0").replace(", 100.0]", ", 5.0]"))
    one_line(cli("sitl", str(f), "--ardupilot", sys.executable, "--alt-offset", "0", "--out", str(tmp_path / "o")),
             2, "the start altitude plus the offset is 5 m; ArduPlane needs at least 20 m")  # fmt: skip


def stand_in(tmp_path: Path, body: str) -> Path:
    """An executable that takes ArduPlane's arguments and does ``body`` (writing its PID first)."""
    exe = tmp_path / "arduplane"
    exe.write_text(f"#!/bin/sh\necho $$ > {tmp_path / 'pid'}\n{body}\n")
    exe.chmod(0o755)
    return exe


def test_a_binary_that_exits_at_start_is_exit_3_with_its_words(tmp_path: Path) -> None:
    exe = stand_in(tmp_path, 'echo "bind failed on port 5760 - Address already in use"; exit 1')
    p = cli("sitl", "arduplane-figure8", "--ardupilot", str(exe), "--out", str(tmp_path / "o"), "--quiet")
    one_line(p, 3, "ArduPlane exited with status 1 (ArduPlane: bind failed on port 5760 - Address already in use)")


def test_no_mavlink_is_exit_3_and_the_process_is_stopped(tmp_path: Path) -> None:
    exe = stand_in(tmp_path, "exec sleep 60")
    sc = resolve_scenario("arduplane-figure8")
    t0 = time.monotonic()
    with pytest.raises(LinkFailure, match="no vehicle heartbeat on .* within 1.5 s"):
        run_ardupilot(sc, tmp_path / "o", exe, status=False, wait_s=1.5)
    assert time.monotonic() - t0 < 15.0
    pid = int((tmp_path / "pid").read_text())
    deadline = time.monotonic() + 5.0
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(pid), "the stand-in ArduPlane was left running"


def test_the_command_line_keeps_every_port_on_loopback_or_off(tmp_path: Path) -> None:
    cmd = ardupilot_command(Path("/bin/arduplane"), 3, 14555, 5.0)
    assert cmd[cmd.index("-I") + 1] == "3" and cmd[cmd.index("--model") + 1] == "plane"
    assert cmd[cmd.index("--serial0") + 1] == "udpclient:127.0.0.1:14555"
    for n in (1, 2, 5, 6, 7, 8):
        assert cmd[cmd.index(f"--serial{n}") + 1] == "none"
    assert cmd[cmd.index("--home") + 1] == "-35.363261000,149.165230000,584,353"


def test_raised_moves_the_whole_scenario_up() -> None:
    sc = resolve_scenario("paper-figure8-hemisphere")
    up = raised(sc, 100.0)
    assert [d for _, _, d in up.mission.waypoints_ned] == [d - 100.0 for _, _, d in sc.mission.waypoints_ned]
    assert [o.down_m for o in up.obstacles] == [o.down_m - 100.0 for o in sc.obstacles]
    assert up.start.down_m == sc.start.down_m - 100.0 and up.start.north_m == sc.start.north_m


# ------------------------------------------------------------------------------ on the real firmware
def fly_arduplane(tmp_path: Path, sc):  # type: ignore[no-untyped-def]
    return run_ardupilot(sc, tmp_path / sc.name, ARDUPLANE, alt_offset_m=0.0, speedup=5.0, status=False)  # type: ignore[arg-type]


def check_laps(sc, rows, own_rows) -> None:  # type: ignore[no-untyped-def]
    ours, theirs = lap(own_rows, sc.mission, sc.airframe, 3, 7), lap(rows, sc.mission, sc.airframe, 3, 7)
    assert max(theirs.closest_m) < 5.0, theirs.closest_m  # every lap-2 waypoint within 5 m (3D)
    assert abs(theirs.time_s / ours.time_s - 1.0) <= 0.10, (theirs.time_s, ours.time_s)
    assert abs(theirs.path_m / ours.path_m - 1.0) <= 0.10, (theirs.path_m, ours.path_m)
    assert theirs.alt_below_lowest_wp_m < 10.0
    return theirs  # type: ignore[return-value]


@needs_arduplane
def test_figure8_on_arduplane_two_laps(tmp_path: Path) -> None:
    sc = resolve_scenario("arduplane-figure8")
    res = fly_arduplane(tmp_path, sc)
    s = res.summary
    assert s["success"], s["failures"]
    assert s["ardupilot_failsafes"] == [] and s["bridge_reason"] == "mission complete"
    check_laps(sc, res.rows, sim_run(sc).rows)
    out = tmp_path / sc.name
    for name in ("trajectory.csv", "summary.json", "flight.tlog", "ardupilot.log"):
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "summary.json").read_text())["takeoff_alt_m"] == 100.0


@needs_arduplane
@pytest.mark.slow
def test_figure8_on_arduplane_with_a_speed_change_to_18(tmp_path: Path) -> None:
    sc = resolve_scenario("arduplane-figure8")
    sc = dataclasses.replace(sc, mission=dataclasses.replace(
        sc.mission, speeds_mps=tuple(None if k < 4 else 18.0 for k in range(len(sc.mission)))))  # fmt: skip
    res = fly_arduplane(tmp_path, sc)
    assert res.summary["ardupilot_failsafes"] == []
    theirs = check_laps(sc, res.rows, sim_run(sc).rows)
    assert abs(theirs.mean_speed_mps - 18.0) < 0.5  # type: ignore[attr-defined]


@needs_arduplane
def test_the_cli_flies_arduplane_and_leaves_nothing_behind(tmp_path: Path) -> None:
    f = tmp_path / "short.toml"
    f.write_text(TOML)
    p = cli("sitl", str(f), "--ardupilot", ARDUPLANE, "--speedup", "5", "--out", str(tmp_path / "o"),  # type: ignore[arg-type]
            timeout=180.0)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    assert "short: SUCCESS" in p.stdout and "ArduPlane failsafes: none" in p.stdout
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["alt_offset_m"] == 100.0 and s["takeoff_alt_m"] == 200.0
    assert s["waypoints"][0]["alt_m"] == 200.0 and s["waypoints"][0]["closest_approach_m"] < 5.0
    work = (tmp_path / "o" / "ardupilot").resolve()
    assert processes_in(work) == [], "an ArduPlane process was left running"


def processes_in(folder: Path) -> list[int]:
    """PIDs of the processes whose working folder is ``folder`` (ArduPlane runs in OUT/ardupilot)."""
    pids = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if Path(os.readlink(proc / "cwd")) == folder:
                    pids.append(int(proc.name))
            except OSError:
                continue
    return pids


@needs_arduplane
def test_arduplane_takes_the_fence_and_serves_it_as_our_plant_does(tmp_path: Path) -> None:
    """Issue 13: the bridge (`fly --upload` path) puts a .plan's mission and geoFence on the real firmware and
    downloads them; ArduPlane keeps the zones as the plant does (frame 0, z and params 2-4 zero), and the
    obstacles the bridge flies are the .plan's, unbounded columns and a prism."""
    from apf_mav.drivers.ardupilot import free_instance
    from apf_mav.drivers.bridge import Bridge
    from apf_mav.drivers.replay.setup import ReplayOptions
    from apf_mav.drivers.replay.tlog import scan_tlog_setup
    from apf_mav.drivers.session import FlightSession, SessionConfig
    from apf_mav.drivers.sitl import free_udp_port, stop_process
    from apf_mav.formats.airframes import builtin_airframe
    from apf_mav.formats.obstacles import read_obstacles
    from apf_mav.formats.resolve import resolve_mission, resolve_obstacles

    plan = Path(__file__).parent / "fixtures" / "fences" / "figure8-fence.plan"
    cfg = SessionConfig(airframe=builtin_airframe("arduplane-sitl-plane"), mission=resolve_mission(str(plan)),
                        obstacles=resolve_obstacles(None, mission=str(plan)), upload=True, wait_s=60.0,
                        autopilot="ardupilot")  # fmt: skip
    session = FlightSession(cfg)
    port = free_udp_port()
    bridge = Bridge(f"udpin:127.0.0.1:{port}", [session], tlog_path=tmp_path / "fence.tlog", status=False)
    deadline = time.monotonic() + 90.0
    bridge.abort_if = lambda: "loaded" if session.setup.mission is not None else (
        "timeout" if time.monotonic() > deadline else None)  # fmt: skip
    bridge.open()
    work = tmp_path / "ardupilot"
    work.mkdir()
    proc = subprocess.Popen(ardupilot_command(Path(ARDUPLANE), free_instance(), port, 5.0), cwd=work,  # type: ignore[arg-type]
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    try:
        bridge.run()
    finally:
        bridge.close()
        stop_process(proc)
    assert session.setup.failure is None and session.setup.mission is not None, session.setup.failure
    home = session.setup._origin_home()[1]
    assert [o.shape for o in session.setup.obstacles] == ["prism", "cylinder", "cylinder"]
    expected = read_obstacles(plan, session.obs.origin, home)
    for got, want in zip(session.setup.obstacles, expected, strict=True):
        assert abs(got.north_m - want.north_m) < 1e-6 and abs(got.radius_m - want.radius_m) < 1e-6
    fences = scan_tlog_setup(ReplayOptions(tmp_path / "fence.tlog")).fences  # our upload, then ArduPlane's download
    assert len(fences) == 2
    fence = fences[-1][1]
    assert len(fence) == 6
    assert all(it.frame == 0 and it.z == 0.0 and it.params[1:] == (0.0, 0.0, 0.0) for it in fence[-6:])


@needs_arduplane
def test_mavsdk_set_of_a_read_only_parameter_on_arduplane_fails_fast(tmp_path: Path) -> None:
    """The firmware half of test_thirdparty's read-only PARAM_SET: ArduPlane denies BARO1_GND_PRESS (internal use
    only), answers PARAM_VALUE with the old value, and MAVSDK gives up at once, as it does with the plant."""
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python is a test extra")
    from mavsdk.plugins.param import Param, ParamError

    from apf_mav.drivers.ardupilot import free_instance
    from apf_mav.drivers.sitl import free_udp_port, stop_process

    port = free_udp_port()
    proc = subprocess.Popen(ardupilot_command(Path(ARDUPLANE), free_instance(), port, 1.0), cwd=tmp_path,  # type: ignore[arg-type]
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
        system = sdk.first_autopilot(30.0)
        assert system is not None
        param = Param(system)
        time.sleep(2.0)  # its parameters loaded
        before = param.get_param_float("BARO1_GND_PRESS")
        t0 = time.monotonic()
        with pytest.raises(ParamError) as exc:
            param.set_param_float("BARO1_GND_PRESS", before + 1000.0)
        assert "TIMEOUT" in str(exc.value) and time.monotonic() - t0 < 3.0
    finally:
        sdk.destroy()
        stop_process(proc)


@needs_arduplane
@pytest.mark.slow
def test_identify_on_an_arduplane_flight_gives_sim_planes_values_and_flies_the_next(tmp_path: Path) -> None:
    """Issue 16: the profile identified from one ArduPlane SITL flight (its own telemetry in our tlog) is within
    15 % of SIM_Plane.cpp's thrust and drag (thrust_scale m g / 0.7 = 28 N, c_drag_p 0.1, k = 1 / (pi 0.9 7.85)),
    and flies the next flight with every waypoint within 5 m."""
    from apf_mav.formats.airframes import load_airframe

    one = cli("sitl", "arduplane-figure8", "--ardupilot", ARDUPLANE, "--speedup", "4", "--out",  # type: ignore[arg-type]
              str(tmp_path / "one"), "--quiet", timeout=400)  # fmt: skip
    assert one.returncode == 0, one.stderr[-2000:]
    p = cli("identify", str(tmp_path / "one" / "flight.tlog"), "--base", "arduplane-sitl-plane", "--out",
            str(tmp_path / "identified.toml"))  # fmt: skip
    assert p.returncode == 0, p.stderr
    af = load_airframe(tmp_path / "identified.toml")
    assert af.thrust_max_n == pytest.approx(28.0, rel=0.15)
    assert af.cd0 == pytest.approx(0.1, rel=0.15)
    assert af.induced_drag_k == pytest.approx(0.045, rel=0.15)
    # ArduPlane's own DataFlash log of the same flight (its GUIDED part: XKF1, ATT, CTUN) tells the same
    bins = sorted((tmp_path / "one" / "ardupilot" / "logs").glob("*.BIN"))
    assert bins, "ArduPlane wrote no DataFlash log"
    q = cli("identify", str(bins[-1]), "--base", "arduplane-sitl-plane", "--out", str(tmp_path / "df.toml"))
    assert q.returncode == 0, q.stderr
    df = load_airframe(tmp_path / "df.toml")
    assert df.thrust_max_n == pytest.approx(28.0, rel=0.15)
    assert df.cd0 == pytest.approx(0.1, rel=0.15)
    assert df.induced_drag_k == pytest.approx(0.045, rel=0.15)
    two = cli("sitl", "arduplane-figure8", "--ardupilot", ARDUPLANE, "--speedup", "4", "--airframe",  # type: ignore[arg-type]
              str(tmp_path / "identified.toml"), "--out", str(tmp_path / "two"), "--quiet", timeout=400)  # fmt: skip
    assert two.returncode == 0, two.stderr[-2000:]
    s = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert all(w["closest_approach_m"] <= 5.0 for w in s["waypoints"])


@needs_arduplane
@pytest.mark.skipif(not compiled_available(), reason="the compiled guidance is an optional extra (apf-mav[fast])")
def test_figure8_on_arduplane_with_the_compiled_guidance(tmp_path: Path) -> None:
    """--guidance compiled on the real firmware (issue 12): ArduPlane's profile (cruise speed, fly-by turns) flown
    by the compiled step, the laps as the core's own sim flies them; the log's flight note says so and replay
    rebuilds every command bit for bit after float32 rounding with the compiled guidance it picks by itself."""
    sc = resolve_scenario("arduplane-figure8")
    res = run_ardupilot(sc, tmp_path / "f", ARDUPLANE, alt_offset_m=0.0, speedup=5.0, status=False,  # type: ignore[arg-type]
                        guidance="compiled")  # fmt: skip
    s = res.summary
    assert s["success"], s["failures"]
    assert s["ardupilot_failsafes"] == [] and s["bridge_reason"] == "mission complete"
    check_laps(sc, res.rows, sim_run(sc).rows)
    log = tmp_path / "f" / "flight.tlog"
    assert b" jit" in log.read_bytes()
    p = cli("replay", str(log), "--airframe", "arduplane-sitl-plane", "--out", str(tmp_path / "r"), "--no-progress",
            timeout=180.0)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    r = json.loads((tmp_path / "r" / "summary.json").read_text())
    c = r["commands"]
    assert r["guidance"] == "compiled" and c["own_set_attitude_target"] > 1000
    print("ArduPlane, compiled guidance, replayed:", c["exact_float32"], c["time_aligned"])
    assert c["exact_float32"]["matches"] == c["exact_float32"]["of"]
