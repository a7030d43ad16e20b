"""``apf-mav sweep`` (issue 15): Parquet rows per flight and setting, resume, Ray, and bad specs in one line."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from apf_mav.drivers.sim import fly, scenario_summary
from apf_mav.formats.scenario import load_scenario
from apf_mav.sweep import _apply, load_spec

pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow (pip install 'apf-mav[sweep]') is a test extra")
ROOT = Path(__file__).resolve().parent.parent

GRID = """name = "grid"
scenarios = ["paper-figure8", "paper-figure8-hemisphere"]
batch = 2
winds = [[0, 0, 0], [3, -2, 0]]
[grid]
"gains.attraction_n_per_m" = [0.5, 1.0, 2.0]
"gains.omega_psi_per_s" = {from = 0.4, to = 1.2, steps = 3}
"""


def sweep(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "apf_mav.cli", "sweep", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)  # fmt: skip


def rows_of(path: Path) -> list[tuple]:
    """The rows, in setting and field order, NaN as None (so that equal rows compare equal)."""
    t = pq.read_table(path).to_pydict()
    rows = [tuple(None if isinstance(x, float) and math.isnan(x) else x for x in r) for r in zip(*t.values())]
    return sorted(rows, key=lambda r: (r[0], r[1]))


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("sweep")
    (d / "grid.toml").write_text(GRID)
    p = sweep(str(d / "grid.toml"), "--out", str(d / "out"), "--jobs", "2", "--quiet")
    assert p.returncode == 0, p.stderr
    return d, d / "out"


def test_a_grid_sweep_has_a_row_per_flight_and_setting_that_sim_agrees_with(grid) -> None:
    d, out = grid
    t = pq.read_table(out / "results.parquet").to_pydict()
    assert len(t["setting"]) == 3 * 3 * 2 * 2  # 9 gain pairs x 2 winds, 2 fields each
    assert set(t["engine"]) == {"scalar"}  # "auto": one flight of each kind a task, the batch engine would not pay
    spec = load_spec(d / "grid.toml")
    for k in (0, 5, 17, 30):  # rows of both engines, against sim flown here
        s, f = t["setting"][k], t["field"][k]
        sc = _apply(load_scenario(spec.scenarios[f]), spec.names, spec.settings[s], spec.base_dir)
        assert t["gains.attraction_n_per_m"][k] == sc.gains.attraction_n_per_m and t["wind_north_mps"][k] == \
            sc.wind_ned_mps[0]  # fmt: skip
        su = scenario_summary(sc, fly(sc), {})
        assert t["success"][k] == su["success"] and t["waypoints_reached"][k] == su["waypoints_reached"]
        assert t["path_length_m"][k] == pytest.approx(su["path_length_m"], abs=1e-6)
        assert t["flight_time_s"][k] == pytest.approx(su["flight_time_s"], abs=1e-9)
        clear = [o["min_clearance_m"] for o in su["obstacles"]]
        assert (math.isnan(t["min_clearance_m"][k]) and not clear) or t["min_clearance_m"][k] == min(clear)
    report = json.loads((out / "summary.json").read_text())
    assert report["flights"] == 36 and len(report["success_by_setting"]) == 18
    assert report["best"]["success_rate"] == max(r["success_rate"] for r in report["success_by_setting"])
    assert (out / "success.png").stat().st_size > 5000  # the heatmap over the two gains


def test_a_resumed_sweep_flies_only_the_missing_tasks(grid, tmp_path: Path) -> None:
    d, out = grid
    before = rows_of(out / "results.parquet")
    parts = sorted((out / "parts").glob("part-*.parquet"))
    assert len(parts) == 18  # 18 settings x 1 task of 2 fields
    for p in parts[3:5]:
        p.unlink()
    p = sweep(str(d / "grid.toml"), "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    assert json.loads((out / "summary.json").read_text())["tasks_flown"] == 2
    assert rows_of(out / "results.parquet") == before
    other = d / "other.toml"
    other.write_text(GRID.replace('"grid"', '"other"'))
    q = sweep(str(other), "--out", str(out), "--quiet")
    assert q.returncode == 2 and "another sweep spec" in q.stderr and len(q.stderr.strip().splitlines()) == 1


BOTH = """name = "both"
scenarios = ["paper-figure8", "paper-figure8-hemisphere", "arduplane-figure8"]
engine = "batch"
[grid]
"gains.influence_m" = [25.0, 40.0]
"""


def test_engine_batch_flies_what_the_batch_engine_flies_and_the_rest_as_sim(tmp_path: Path) -> None:
    """The figure-eight and the hemisphere in the batch engine (apart: the obstacle-free flights would pay the
    field's cost), the airframe with a cruise speed in the scalar one; every row as sim's. (``engine =
    "compiled"``: ``tests/test_compiled.py``, in its one process that compiles the kernels.)"""
    engine = "batch"
    (tmp_path / "both.toml").write_text(BOTH)
    p = sweep(str(tmp_path / "both.toml"), "--out", str(tmp_path / "out"), "--quiet")
    assert p.returncode == 0, p.stderr
    t = pq.read_table(tmp_path / "out" / "results.parquet").to_pydict()
    assert t["engine"] == [engine, engine, "scalar"] * 2
    spec = load_spec(tmp_path / "both.toml")
    for k in range(6):
        sc = _apply(load_scenario(spec.scenarios[t["field"][k]]), spec.names, spec.settings[t["setting"][k]],
                    spec.base_dir)  # fmt: skip
        su = scenario_summary(sc, fly(sc), {})
        assert t["success"][k] == su["success"] and t["waypoints_reached"][k] == su["waypoints_reached"]
        assert t["path_length_m"][k] == pytest.approx(su["path_length_m"], abs=1e-6)
        clear = [o["min_clearance_m"] for o in su["obstacles"]]
        assert (math.isnan(t["min_clearance_m"][k]) and not clear) or t["min_clearance_m"][k] == pytest.approx(
            min(clear), abs=1e-6)  # fmt: skip


@pytest.mark.parametrize(("text", "needle"), [
    ('scenarios = ["paper-figure8"]\nengine = "gpu"\n', "engine: one of auto, batch, scalar, compiled, got 'gpu'"),
    ('scenarios = ["paper-figure8"]\n[grid]\n"gains.attraction" = [1.0]\n', "grid.gains.attraction: unknown setting"),
    ('scenarios = ["paper-figure8"]\n[grid]\n"gains.swirl" = []\n', "grid.gains.swirl: an empty range"),
    ('scenarios = ["paper-figure8"]\n[grid]\n"gains.swirl" = {from = 0, to = 1, steps = 0}\n', "grid.gains.swirl"),
    ('scenarios = ["paper-figure8"]\n[random]\nsamples = 5\n"gains.swirl" = [1.0, 0.5]\n', "lo < hi"),
    ('[grid]\n"gains.swirl" = [0.1]\n', "no fields"),
    ('scenarios = ["paper-figure8"]\nspeed = 3\n', "unknown key(s) ['speed']"),
    ('scenarios = ["paper-figure8"]\nwinds = [[1, 2]]\n', "winds"),
    ('scenarios = ["paper-figure8"]\n[grid]\n"gains.damping_n_s_per_m" = [0.0, 1.0]\n', "must be positive, got 0.0"),
    ('scenarios = ["paper-figure8"]\n[grid]\n"airframe.weight_n" = [30.0]\n', "airframe.weight_n: unknown setting"),
])  # fmt: skip
def test_a_wrong_spec_is_one_line_naming_the_field(tmp_path: Path, text: str, needle: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    p = sweep(str(f), "--out", str(tmp_path / "o"), "--quiet", timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and needle in p.stderr, p.stderr


RAY = """name = "ray"
scenarios = ["paper-figure8"]
batch = 100
[random]
samples = 1000
seed = 3
"gains.attraction_n_per_m" = [0.5, 2.0]
"gains.omega_psi_per_s" = [0.4, 1.2]
"""


def test_without_ray_the_ray_option_says_how_to_install_it(tmp_path: Path) -> None:
    try:
        import ray  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("Ray is installed here")
    f = tmp_path / "s.toml"
    f.write_text(RAY.replace("samples = 1000", "samples = 2"))
    p = sweep(str(f), "--out", str(tmp_path / "o"), "--ray", "auto", "--quiet", timeout=60)
    assert p.returncode == 2 and "pip install 'apf-mav[ray]'" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_a_ray_address_that_does_not_answer_is_one_line(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="Ray is an optional extra (pip install 'apf-mav[ray]')")
    f = tmp_path / "s.toml"
    f.write_text(RAY.replace("samples = 1000", "samples = 2"))
    p = sweep(str(f), "--out", str(tmp_path / "o"), "--ray", "127.0.0.1:1", "--quiet", timeout=120)
    assert p.returncode == 3 and "no Ray cluster answers" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_a_sweep_on_a_local_ray_cluster_gives_the_local_rows(tmp_path: Path) -> None:
    """1000 flights (random gains on the figure-eight, 10 tasks) on a Ray cluster started and stopped here, and
    the same sweep on this machine's processes: the same Parquet rows."""
    pytest.importorskip("ray", reason="Ray is an optional extra (pip install 'apf-mav[ray]')")
    if not os.environ.get("APF_RAY_CLUSTER"):
        pytest.skip("a local Ray cluster listens on every interface (Ray 2.61's gRPC servers bind *:port), and "
                    "tests listen on loopback only: APF_RAY_CLUSTER=1 runs it")  # fmt: skip
    f = tmp_path / "s.toml"
    f.write_text(RAY)
    p = sweep(str(f), "--out", str(tmp_path / "ray"), "--ray", "local", "--quiet", timeout=400)
    if p.returncode != 0 and "no Ray cluster answers" in p.stderr:
        pytest.skip(f"Ray cannot start a local cluster here: {p.stderr.strip()}")
    assert p.returncode == 0, p.stderr[-2000:]
    q = sweep(str(f), "--out", str(tmp_path / "local"), "--jobs", "2", "--quiet", timeout=400)
    assert q.returncode == 0, q.stderr
    ray_rows = rows_of(tmp_path / "ray" / "results.parquet")
    assert len(ray_rows) == 1000 and ray_rows == rows_of(tmp_path / "local" / "results.parquet")


def test_the_compiled_engine_without_numba_says_how_to_install_it(tmp_path: Path, monkeypatch) -> None:
    """As on a machine without the extra: the spec is refused in one line naming the field and the install, and so
    is a direct call of the engine."""
    import apf_mav.batch.compiled as compiled
    from apf_mav.errors import InputError

    monkeypatch.setattr(compiled, "njit", None)
    f = tmp_path / "c.toml"
    f.write_text('scenarios = ["paper-figure8"]\nengine = "compiled"\n')
    with pytest.raises(InputError, match=r"engine.*pip install 'apf-mav\[fast\]'"):
        load_spec(f)
    with pytest.raises(InputError, match="numba"):
        compiled.fly_compiled([load_scenario("paper-figure8")])
