"""The command line as a person meets it: real subprocesses, exit codes, one-line errors."""

import subprocess
import sys
from pathlib import Path

import pytest

GOOD = """
name = "tiny"
duration_s = 60.0
[start]
north_m = 0.0
east_m = 0.0
alt_m = 10.0
heading_deg = 0.0
speed_mps = 13.0
[mission]
waypoints = [[100.0, 0.0, 10.0]]
"""


def run(*args: str, cwd: Path | None = None, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "apf_mav.cli", *args], capture_output=True, text=True, timeout=timeout, cwd=cwd
    )


def test_help_is_fast_and_lists_sim():
    p = run("--help")
    assert p.returncode == 0
    assert "sim" in p.stdout


def test_help_does_not_import_heavy_modules():
    code = "import sys; from apf_mav import cli; print(' '.join(sorted(sys.modules)))"
    mods = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30).stdout.split()
    for heavy in ("scipy", "filterpy", "matplotlib", "pymavlink", "numpy"):
        assert heavy not in mods


def test_sim_runs_and_prints_a_summary(tmp_path: Path):
    f = tmp_path / "tiny.toml"
    f.write_text(GOOD)
    p = run("sim", str(f), "--out", str(tmp_path / "out"))
    assert p.returncode == 0, p.stderr
    assert "tiny: SUCCESS" in p.stdout
    assert (tmp_path / "out" / "trajectory.csv").exists()
    assert (tmp_path / "out" / "summary.json").exists()


def test_sim_plot_writes_the_paper_figures(tmp_path: Path):
    pytest.importorskip("matplotlib")
    p = run("sim", "paper-figure8-hemisphere", "--out", str(tmp_path), "--plot", "--quiet", timeout=120)
    assert p.returncode == 0, p.stderr
    for name in ("trajectory_3d", "plan_view", "thrust", "bank", "gamma", "speed", "heading"):
        png = tmp_path / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert png.stat().st_size > 10_000


def test_failed_mission_exits_1(tmp_path: Path):
    f = tmp_path / "short.toml"
    f.write_text(GOOD.replace("duration_s = 60.0", "duration_s = 2.0"))
    p = run("sim", str(f), "--out", str(tmp_path / "o"))
    assert p.returncode == 1
    assert "FAILED" in p.stdout
    assert "waypoint 0 not reached" in p.stdout


SPHERE0 = '[[obstacles]]\nshape = "sphere"\nnorth_m = 50.0\neast_m = 0.0\nalt_m = 10.0\nradius_m = 0.0\n'
NEG_MASS = 'airframe = { base = "aerosonde", mass_kg = -2.0 }\n'

BAD = [
    ("unknown scenario", None, "unknown scenario 'paper-figure9'"),
    ("malformed", "duration_s = [\n", "malformed TOML"),
    ("negative mass", NEG_MASS + GOOD, "mass_kg must be positive, got -2.0"),
    ("zero radius", GOOD + SPHERE0, "obstacles[0].radius_m: must be positive, got 0.0"),
    ("empty waypoints", GOOD.replace("waypoints = [[100.0, 0.0, 10.0]]", "waypoints = []"),
     "mission.waypoints: the waypoint list is empty"),
    ("bad waypoint", GOOD.replace("[[100.0, 0.0, 10.0]]", "[[100.0, 0.0]]"), "mission.waypoints[0]"),
    ("unknown gain", GOOD + "[gains]\nk_att = 3.0\n", "unknown gain 'k_att'"),
    # d0 = 0 divides eq. (14)'s continuous form by zero: every step fell back to wings level, silently
    ("zero influence", GOOD + "[gains]\ninfluence_m = 0.0\n", "influence_m must be positive, got 0.0"),
    ("zero traffic influence", GOOD + "[gains]\ntraffic_influence_m = 0.0\n",
     "traffic_influence_m must be positive, got 0.0"),
    ("zero decay", GOOD + "[gains]\nrepulsion_decay_per_m = 0.0\n", "repulsion_decay_per_m must be positive, got 0.0"),
    ("negative descent orbit", GOOD + "[gains]\ndescent_orbit = -0.5\n",
     "descent_orbit must not be negative, got -0.5"),
    ("bad shape", GOOD + '[[obstacles]]\nshape = "cube"\nnorth_m = 1.0\neast_m = 0.0\nradius_m = 2.0\n',
     "obstacles[0].shape: must be one of sphere, hemisphere, cylinder, prism, keep-in, got 'cube'"),
    ("prism of two", GOOD + '[[obstacles]]\nshape = "prism"\nvertices = [[0.0, 0.0], [5.0, 5.0]]\n',
     "obstacles[0].vertices: a polygon needs at least 3 vertices, got 2"),
    ("prism vertex", GOOD + '[[obstacles]]\nshape = "prism"\nvertices = [[0.0, 0.0], [5.0], [5.0, 0.0]]\n',
     "obstacles[0].vertices[1]: must be [north_m, east_m], got [5.0]"),
    ("prism radius", GOOD + '[[obstacles]]\nshape = "prism"\nvertices = [[0, 0], [0, 9], [9, 0]]\nradius_m = 3.0\n',
     "obstacles[0].radius_m: does not apply to a prism of vertices"),
    ("keep-in height", GOOD + '[[obstacles]]\nshape = "keep-in"\nnorth_m = 0.0\neast_m = 0.0\nradius_m = 300.0\n'
     'height_m = 50.0\n', "obstacles[0].height_m: a keep-in boundary is unbounded vertically"),
    ("sphere vertices", GOOD + '[[obstacles]]\nshape = "sphere"\nnorth_m = 1.0\neast_m = 0.0\nalt_m = 5.0\n'
     'radius_m = 2.0\nvertices = [[0, 0], [0, 9], [9, 0]]\n', "obstacles[0].vertices: a sphere has no vertices"),
    ("sphere inf", GOOD + '[[obstacles]]\nshape = "sphere"\nnorth_m = 1.0\neast_m = 0.0\nalt_m = 5.0\n'
     'radius_m = inf\n', "obstacles[0].radius_m: must be a finite number, got inf"),
    ("negative duration", GOOD.replace("duration_s = 60.0", "duration_s = -5.0"), "duration_s: must be positive"),
    ("string number", GOOD.replace("speed_mps = 13.0", 'speed_mps = "fast"'),
     "start.speed_mps: must be a finite number"),
]  # fmt: skip


@pytest.mark.parametrize(("label", "text", "needle"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_one_line_exit_2(tmp_path: Path, label: str, text: str | None, needle: str):
    if text is None:
        p = run("sim", "paper-figure9")
    else:
        f = tmp_path / "bad.toml"
        f.write_text(text)
        p = run("sim", str(f), "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert "Traceback" not in p.stderr
    assert needle in lines[0]


def test_airframe_override_flag(tmp_path: Path):
    af = tmp_path / "heavy.toml"
    af.write_text('base = "aerosonde"\nmass_kg = 16.0\n')
    out = tmp_path / "o"
    p = run("sim", "paper-figure8", "--airframe", str(af), "--out", str(out), "--quiet")
    import json

    assert json.loads((out / "summary.json").read_text())["airframe"]["mass_kg"] == 16.0
    assert p.returncode in (0, 1)
    p = run("sim", "paper-figure8", "--airframe", str(tmp_path / "missing.toml"))
    assert p.returncode == 2 and "no such file" in p.stderr


def test_unflyable_mission_is_warned_before_flight(tmp_path: Path):
    # a waypoint in a pocket of three towers 10 m from it: no straight final of a turn diameter clears them
    f = tmp_path / "pocket.toml"
    towers = "".join(f'[[obstacles]]\nshape = "cylinder"\nnorth_m = {n}\neast_m = {e}\nradius_m = 14.0\n'
                     f'height_m = 60.0\n' for n, e in ((124.0, 0.0), (100.0, 24.0), (100.0, -24.0)))  # fmt: skip
    f.write_text(GOOD.replace("[[100.0, 0.0, 10.0]]", "[[100.0, 0.0, 10.0], [0.0, 200.0, 10.0]]") + towers)
    p = run("sim", str(f), "--out", str(tmp_path / "o"))
    assert "apf-mav: warning: waypoint 0" in p.stderr and "no straight final" in p.stderr, p.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--telemetry-timeout", "-1"], "--telemetry-timeout: must be a positive number"),
        (["--signing-key", "/nonexistent/key"], "--signing-key: no such file"),
        (["--target-system", "300"], "--target-system: must be system ids 1..255"),
        (["--rate", "0"], "--rate: must be within"),
        (["--obstacles", "/nonexistent/fence.plan"], "/nonexistent/fence.plan: no such file"),
        (["--obstacles", "fence.kml"], "unknown obstacle file type: expected .toml, .geojson, .json or .plan"),
    ],
)
def test_fly_bad_flags_one_line_exit_2(tmp_path: Path, args: list[str], needle: str):
    p = run("fly", "--connect", "udpin:127.0.0.1:9", "--mission", "paper-figure8", "--tlog", str(tmp_path / "t"), *args)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and needle in p.stderr


def test_fly_without_a_vehicle_says_so_and_exits_3(tmp_path: Path):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p = run("fly", "--connect", f"udpin:127.0.0.1:{port}", "--mission", "paper-figure8", "--wait-s", "1",
            "--tlog", str(tmp_path / "t.tlog"))  # fmt: skip
    assert p.returncode == 3
    assert "no vehicle heartbeat" in p.stderr and "Traceback" not in p.stderr


# ------------------------------------------------------------------ issue 11: the new keys and flags
PLANE = 'airframe = {{ base = "arduplane-sitl-plane", {} }}\n'
CHANGE = GOOD.replace("{", "{{").replace("}", "}}").replace("[mission]\n", "[mission]\nchange_speed = [{{{}}}]\n")
NEW_KEYS = [
    ("cruise out of range", PLANE.format("speed_cruise_mps = 40.0") + GOOD, "speed_cruise_mps must be within"),
    ("half a lift curve", 'airframe = { base = "aerosonde", cl0 = 0.3 }\n' + GOOD,
     "give both cl0 and cl_alpha_per_rad"),
    ("negative lift slope", PLANE.format("cl_alpha_per_rad = -1.0") + GOOD, "cl_alpha_per_rad must be positive"),
    ("pitch limit sign", PLANE.format("pitch_min_deg = 5.0") + GOOD, "pitch_min_deg < 0 < pitch_max_deg"),
    ("pitch limit text", PLANE.format('pitch_max_deg = "high"') + GOOD, "pitch_max_deg must be a number"),
    ("change_speed key", CHANGE.format("from_waypoint = 0, speed = 15.0"),
     "mission.change_speed[0]: unknown field 'speed'"),
    ("change_speed index", CHANGE.format("from_waypoint = 3, speed_mps = 15.0"),
     "mission.change_speed[0].from_waypoint: must be a waypoint index 0..0, got 3"),
    ("change_speed range", CHANGE.format("from_waypoint = 0, speed_mps = 99.0"),
     "mission.change_speed[0].speed_mps: must be within the airframe's speed_min..speed_max"),
]  # fmt: skip


@pytest.mark.parametrize(("label", "text", "needle"), NEW_KEYS, ids=[b[0] for b in NEW_KEYS])
def test_new_keys_bad_input_one_line_exit_2(tmp_path: Path, label: str, text: str, needle: str):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    p = run("sim", str(f), "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and needle in p.stderr, p.stderr


def test_upload_of_what_is_on_the_vehicle_and_obstacles_vehicle_off_a_vehicle_are_refused(tmp_path: Path):
    p = run("fly", "--connect", "udpin:127.0.0.1:9", "--mission", "vehicle", "--upload", "--tlog", str(tmp_path / "t"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "--upload: puts --mission FILE and --obstacles FILE on the vehicle; 'vehicle' is there already" in p.stderr
    p = run("replay", str(Path(__file__).parent / "fixtures" / "logs" / "ardupilot-auto.tlog"), "--obstacles",
            "vehicle", "--out", str(tmp_path / "o"))  # fmt: skip
    assert p.returncode == 2 and "--obstacles: 'vehicle' is not an obstacle source here" in p.stderr, p.stderr
    p = run("replay", str(Path(__file__).parent / "fixtures" / "logs" / "ardupilot-auto.tlog"), "--obstacles",
            "log", "--out", str(tmp_path / "o"))  # fmt: skip
    assert p.returncode == 2 and "--obstacles log: " in p.stderr and "holds no complete fence" in p.stderr, p.stderr


COMMANDS = {
    "sim": ["sim", "paper-figure8"],
    "sitl": ["sitl", "paper-figure8"],
    "fly": ["fly", "--connect", "udpin:127.0.0.1:9", "--mission", "paper-figure8"],
    "replay": ["replay", str(Path(__file__).parent / "fixtures" / "logs" / "ardupilot-auto.tlog")],
}


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize(
    ("flag", "needle"),
    [
        (["--gains", "/nonexistent/gains.toml"], "--gains: /nonexistent/gains.toml: no such file"),
        (["--gains", "UNKNOWN"], "unknown gain 'k_att'"),
        (["--acceptance-radius", "-1"], "--acceptance-radius: must be a positive number of metres, got -1.0"),
        (["--acceptance-radius", "nan"], "--acceptance-radius: must be a positive number of metres, got nan"),
    ],
    ids=["gains-missing", "gains-unknown", "radius-negative", "radius-nan"],
)
def test_gains_and_radius_flags_everywhere_one_line_exit_2(tmp_path: Path, command: str, flag: list[str], needle: str):
    if flag[1] == "UNKNOWN":
        g = tmp_path / "g.toml"
        g.write_text("[gains]\nk_att = 1.0\n")
        flag = ["--gains", str(g)]
    out = ["--tlog", str(tmp_path / "t.tlog")] if command == "fly" else ["--out", str(tmp_path / "o")]
    p = run(*COMMANDS[command], *flag, *out)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert needle in p.stderr and ("--gains" in p.stderr or "--acceptance-radius" in p.stderr)


def test_gains_and_radius_take_effect(tmp_path: Path):
    import json

    g = tmp_path / "g.toml"
    g.write_text("[gains]\nomega_psi_per_s = 0.3\n")
    p = run("sim", "paper-figure8", "--gains", str(g), "--acceptance-radius", "9", "--out", str(tmp_path / "o"),
            "--quiet")  # fmt: skip
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert p.returncode in (0, 1) and s["gains"]["omega_psi_per_s"] == 0.3 and s["acceptance_radius_m"] == 9.0


@pytest.mark.parametrize("speedup", ["0", "-2", "nan", "1000"])
def test_sitl_speedup_out_of_range_is_refused(tmp_path: Path, speedup: str):
    """Issue 13: ``--speedup 0`` used to fly at 1x (0 was read as "not given"); every value outside 0.1..100 is a
    one-line error before anything starts."""
    p = run("sitl", "paper-figure8", "--speedup", speedup, "--out", str(tmp_path / "o"), "--quiet")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "--speedup: must be within 0.1..100" in p.stderr
    assert not (tmp_path / "o" / "summary.json").exists()


def test_the_3d_view_is_at_one_scale_or_says_its_vertical_exaggeration():
    from apf_mav.plots import box_aspect

    # 200 m of plan, 20 m of height: drawn at one scale it is a sheet; x2 and it says so
    assert box_aspect([0.0, 200.0], [0.0, 100.0], [10.0, 30.0]) == ((200.0, 100.0, 40.0), 2.0)
    # 200 m by 200 m with 60 m of height: one scale
    assert box_aspect([0.0, 200.0], [-100.0, 100.0], [0.0, 60.0]) == ((200.0, 200.0, 60.0), 1.0)
    # a level flight (no height range at all) stays drawable
    box, k = box_aspect([0.0, 500.0], [0.0, 10.0], [30.0, 30.0])
    assert k == 100.0 and box == (500.0, 10.0, 100.0)


def test_the_readme_explains_every_output_column():
    """Issue 13: the README's column tables name every column of trajectory.csv and replay.csv, and no other."""
    import re

    from apf_mav.core.types import TRAJECTORY_COLUMNS
    from apf_mav.drivers.replay import COLUMNS

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("### Output columns", 1)[1].split("\n## ", 1)[0]
    traj, rep = section.split("`replay.csv`", 1)
    for table, columns in ((traj, TRAJECTORY_COLUMNS), (rep, COLUMNS)):
        rows = [row.split("|")[1] for row in table.splitlines() if row.startswith("| `")]
        named = {c for cell in rows for c in re.findall(r"`(\w+)`", cell)}
        assert named == set(columns), (sorted(named ^ set(columns)))
