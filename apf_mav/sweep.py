"""``apf-mav sweep SPEC.toml``: fly fields under a grid (or random samples) of settings; one Parquet row per flight.

A sweep spec::

    name = "attraction-vs-heading-loop"
    scenarios = ["paper-figure8"]      # built-in names or files (relative to the spec); and/or
    [generator]                        # the benchmark's seeded obstacle fields (apf_mav.fields)
    name = "random-fields"
    seed = 7
    count = 300
    [grid]                             # every combination; each value a list, or {from, to, steps}
    "gains.attraction_n_per_m" = [0.5, 1.0, 2.0]
    "gains.omega_psi_per_s" = {from = 0.4, to = 1.2, steps = 5}
    [random]                           # instead of [grid]: samples drawn uniformly in [lo, hi]
    samples = 50
    seed = 1
    "gains.swirl" = [0.0, 0.5]
    winds = [[0, 0, 0], [4, 0, 0]]     # NED m/s: a dimension of the grid (default still air)
    airframes = ["aerosonde"]          # built-in names or files: a dimension of the grid
    batch = 256                        # flights per task
    engine = "auto"                    # "batch", "scalar", "compiled" (numba), or "auto" (batch where it pays)

A setting is ``gains.NAME`` for a number of :class:`apf_mav.core.gains.Gains`, or ``airframe.NAME`` for a number of
:class:`apf_mav.core.airframe.Airframe`. Each setting (a point of the grid) flies every field. The flights go in
tasks of ``batch`` flights (many settings at once), in the batch engine where ``engine`` and
:func:`apf_mav.batch.batches` say so, else in the scalar one; ``"compiled"``: every flight the compiled engine flies
(:func:`apf_mav.batch.fly_groups`) in it (:mod:`apf_mav.batch.compiled`, the optional extra ``fast``), the rest
in the scalar one. The tasks run over this machine's cores, or on a Ray cluster (``--ray auto|local|ADDRESS``).
Each finished task is a Parquet file in ``OUT/parts/``. A sweep run again into the same folder flies only the tasks
without one (resume). At the end ``OUT/results.parquet`` holds every row: the setting's values, the field, and the
metrics (success by the scenario's criteria, waypoints reached, flight time, path, the least airspeed after the
check, altitude and clearance, the engine). ``OUT/success.png`` plots the success rate over the settings: a heatmap
for two varied settings, lines for one.

Nothing heavy is imported with this module: pyarrow, numpy, matplotlib and Ray only when a sweep runs.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import os
import random
import sys
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from .errors import InputError, LinkFailure

SPEC_KEYS = {"name", "scenarios", "generator", "grid", "random", "winds", "airframes", "batch", "engine"}
ENGINES = ("auto", "batch", "scalar", "compiled")  # apf_mav.batch.batches; "compiled": apf_mav.batch.compiled
METRICS = ("success", "waypoints_reached", "waypoints", "flight_time_s", "path_length_m", "min_speed_mps",
           "min_alt_m", "min_clearance_m", "engine")  # fmt: skip


@dataclass(frozen=True)
class Spec:
    name: str
    base_dir: Path
    scenarios: tuple[str, ...]
    generator: tuple[int, int] | None  # (seed, count) of apf_mav.fields.random_field
    names: tuple[str, ...]  # the varied settings, in column order
    settings: tuple[tuple[Any, ...], ...]  # each: the values of ``names``, then the wind, then the airframe
    batch: int
    digest: str
    mode: str = "grid"  # "grid" or "random": how the settings were drawn
    engine: str = "auto"  # one of ENGINES

    @property
    def n_fields(self) -> int:
        return len(self.scenarios) + (self.generator[1] if self.generator else 0)


def _number_fields(cls: type) -> set[str]:
    """The numbers a setting may vary: the dataclass's own (not derived) number fields, optional ones too."""
    return {f.name for f in fields(cls) if f.init and f.type in ("float", "int", "float | None", float, int)}


def _checked(name: str, value: float, where: str) -> None:
    """One value of setting ``name`` on the defaults, through the same checks as a scenario's: one line if wrong."""
    from .core.gains import gains_from_mapping
    from .formats.airframes import builtin_airframe

    kind, _, field = name.partition(".")
    if kind == "gains":
        gains_from_mapping({field: value}, f"{where}.{name}")
        return
    try:
        replace(builtin_airframe(), **{field: value})
    except (InputError, ValueError, TypeError, ZeroDivisionError) as exc:
        raise InputError(f"{where}.{name}", f"{value!r} is not a valid value: {exc}") from None


def _values(name: str, spec: Any) -> list[float]:
    if isinstance(spec, dict):
        if set(spec) != {"from", "to", "steps"}:
            raise InputError(f"grid.{name}", f"a range is {{from, to, steps}}, got {sorted(spec)}")
        lo, hi, steps = spec["from"], spec["to"], spec["steps"]
        if not isinstance(steps, int) or steps < 1 or not all(isinstance(x, (int, float)) for x in (lo, hi)):
            raise InputError(f"grid.{name}", f"needs numbers from, to and a whole steps >= 1, got {spec!r}")
        return [float(lo)] if steps == 1 else [lo + (hi - lo) * k / (steps - 1) for k in range(steps)]
    if not isinstance(spec, list) or not spec:
        raise InputError(f"grid.{name}", f"an empty range: give a list of values or {{from, to, steps}}, got {spec!r}")
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in spec):
        raise InputError(f"grid.{name}", f"values must be finite numbers, got {spec!r}")
    return [float(x) for x in spec]


def _check_name(name: str, where: str) -> None:
    from .core.airframe import Airframe
    from .core.gains import Gains

    kind, _, field = name.partition(".")
    known = {"gains": _number_fields(Gains), "airframe": _number_fields(Airframe)}
    if kind not in known or field not in known[kind]:
        raise InputError(f"{where}.{name}", "unknown setting: use gains.NAME or airframe.NAME, one of gains."
                         f"{', gains.'.join(sorted(known['gains']))}")  # fmt: skip


def load_spec(path: Path) -> Spec:
    """The sweep spec at ``path``; one :class:`InputError` line naming the field for anything wrong."""
    from .formats.files import load_toml

    data = load_toml(path)
    unknown = set(data) - SPEC_KEYS
    if unknown:
        raise InputError(str(path), f"unknown key(s) {sorted(unknown)}: a sweep has {sorted(SPEC_KEYS)}")
    scenarios = data.get("scenarios", [])
    if not isinstance(scenarios, list) or not all(isinstance(s, str) for s in scenarios):
        raise InputError("scenarios", f"a list of built-in names or files, got {scenarios!r}")
    gen = data.get("generator")
    generator = None
    if gen is not None:
        if not isinstance(gen, dict) or gen.get("name") != "random-fields" or set(gen) - {"name", "seed", "count"}:
            raise InputError("generator", f'expected {{name = "random-fields", seed, count}}, got {gen!r}')
        seed, count = gen.get("seed", 7), gen.get("count", 300)
        if not isinstance(seed, int) or not isinstance(count, int) or count < 1:
            raise InputError("generator", f"seed and count must be whole numbers, count >= 1, got {seed!r}, {count!r}")
        generator = (seed, count)
    if not scenarios and generator is None:
        raise InputError(str(path), "no fields: give scenarios = [...] or a [generator]")
    if "grid" in data and "random" in data:
        raise InputError(str(path), "give [grid] or [random], not both")
    names: list[str] = []
    points: list[tuple[float, ...]] = [()]
    if "grid" in data:
        grid = data["grid"]
        names = list(grid)
        for n in names:
            _check_name(n, "grid")
        axes = [_values(n, grid[n]) for n in names]
        for n, vs in zip(names, axes):
            for v in vs:
                _checked(n, v, "grid")
        points = list(itertools.product(*axes))
    elif "random" in data:
        rnd = dict(data["random"])
        samples, seed = rnd.pop("samples", None), rnd.pop("seed", 0)
        if not isinstance(samples, int) or samples < 1:
            raise InputError("random.samples", f"must be a whole number >= 1, got {samples!r}")
        names = list(rnd)
        for n in names:
            _check_name(n, "random")
            lo_hi = rnd[n]
            if not (isinstance(lo_hi, list) and len(lo_hi) == 2 and all(isinstance(x, (int, float)) for x in lo_hi)
                    and lo_hi[0] < lo_hi[1]):  # fmt: skip
                raise InputError(f"random.{n}", f"expected [lo, hi] with lo < hi, got {lo_hi!r}")
            for v in lo_hi:  # the checks are intervals: both ends valid, every draw is
                _checked(n, float(v), "random")
        rng = random.Random(seed)
        points = [tuple(rng.uniform(*rnd[n]) for n in names) for _ in range(samples)]
    winds = data.get("winds", [[0.0, 0.0, 0.0]])
    if not isinstance(winds, list) or not winds or not all(
            isinstance(w, list) and len(w) == 3 and all(isinstance(x, (int, float)) for x in w) for w in winds):
        raise InputError("winds", f"a list of [north, east, down] m/s, got {winds!r}")  # fmt: skip
    airframes = data.get("airframes", [""])
    if not isinstance(airframes, list) or not airframes or not all(isinstance(a, str) for a in airframes):
        raise InputError("airframes", f"a list of built-in names or files, got {airframes!r}")
    batch = data.get("batch", 256)
    if not isinstance(batch, int) or batch < 1:
        raise InputError("batch", f"must be a whole number >= 1, got {batch!r}")
    engine = data.get("engine", "auto")
    if engine not in ENGINES:
        raise InputError("engine", f"one of {', '.join(ENGINES)}, got {engine!r}")
    if engine == "compiled":
        from .batch.compiled import INSTALL, available

        if not available():
            raise InputError("engine", INSTALL)
    settings = tuple((*p, tuple(float(x) for x in w), a) for p in points for w in winds for a in airframes)
    h = hashlib.sha256(json.dumps([data, str(path.resolve().parent)], sort_keys=True, default=str).encode())
    for ref in (*scenarios, *airframes):  # a referenced file that changed is another sweep (resume must not mix)
        f = path.resolve().parent / ref
        if ref and f.is_file():
            h.update(f.read_bytes())
    digest = h.hexdigest()[:16]
    return Spec(str(data.get("name", path.stem)), path.resolve().parent, tuple(scenarios), generator, tuple(names),
                settings, batch, digest, "random" if "random" in data else "grid", engine)  # fmt: skip


def _apply(sc: Any, names: tuple[str, ...], values: tuple[Any, ...], base_dir: Path) -> Any:
    """Scenario ``sc`` under one setting: its airframe (if named), the varied values, the wind."""
    from .formats.airframes import BUILTIN_AIRFRAMES, builtin_airframe, load_airframe

    *vals, wind, airframe = values
    af = sc.airframe
    if airframe:
        af = builtin_airframe(airframe) if airframe in BUILTIN_AIRFRAMES else load_airframe(base_dir / airframe)
    from .core.gains import gains_from_mapping

    varied = {n.partition(".")[2]: v for n, v in zip(names, vals) if n.startswith("gains.")}
    g = gains_from_mapping(varied, "sweep", base=sc.gains) if varied else sc.gains  # a scenario's own checks
    for n, v in zip(names, vals):
        if n.startswith("airframe."):
            af = replace(af, **{n.partition(".")[2]: v})
    return replace(sc, airframe=af, gains=g, wind_ned_mps=tuple(wind))


def _fields(spec: Spec, first: int, last: int) -> list[Any]:
    from .fields import random_field
    from .formats.scenario import load_scenario

    out = []
    for i in range(first, last):
        if i < len(spec.scenarios):
            text = spec.scenarios[i]
            p = spec.base_dir / text
            out.append(load_scenario(p if p.suffix == ".toml" and p.exists() else text))
        else:
            assert spec.generator is not None
            out.append(random_field(spec.generator[0], i - len(spec.scenarios)))
    return out


def tasks(spec: Spec) -> list[tuple[int, int, int]]:
    """(task id, first flight, end flight) of every task, in order: ``batch`` consecutive flights of the list of
    every setting's every field (flight k is setting k // fields, field k % fields), so that one task of the batch
    engine flies many settings at once."""
    total = len(spec.settings) * spec.n_fields
    return [(k, a, min(a + spec.batch, total)) for k, a in enumerate(range(0, total, spec.batch))]


def run_task(spec: Spec, task: tuple[int, int, int]) -> dict[str, list[Any]]:
    """Fly one task: its columns (the setting, the field, :data:`METRICS`)."""
    from .batch import fly_groups
    from .drivers.sim import fly, scenario_summary

    _, a, b = task
    nf = spec.n_fields
    pairs = [(k // nf, k % nf) for k in range(a, b)]
    lo, hi = min(f for _, f in pairs), max(f for _, f in pairs) + 1
    base = _fields(spec, lo, hi)
    scs = [_apply(base[f - lo], spec.names, spec.settings[s], spec.base_dir) for s, f in pairs]
    rows: list[dict[str, Any]] = [{} for _ in scs]
    for fast, r, name in fly_groups(scs, spec.engine):  # what the batch engines fly; the rest one by one
        for j, i in enumerate(fast):
            sc, late, clear = scs[i], float(r.min_speed_after_check_mps[j]), float(r.min_clearance_m[j])
            flown = float(r.steps[j] - 1) * (1.0 / sc.control_rate_hz)  # the last row's time, as the summary's
            rows[i] = {"success": bool(r.success[j]), "waypoints_reached": int(r.waypoints_reached[j]),
                       "waypoints": len(sc.mission), "flight_time_s": flown,
                       "path_length_m": float(r.path_length_m[j]), "min_speed_mps": late if math.isfinite(late)
                       else math.nan, "min_alt_m": float(r.min_alt_m[j]),
                       "min_clearance_m": clear if math.isfinite(clear) else math.nan,
                       "engine": name}  # fmt: skip
    for i, sc in enumerate(scs):
        if rows[i]:
            continue
        su = scenario_summary(sc, fly(sc), {})
        clear = [o["min_clearance_m"] for o in su["obstacles"]]
        late = su["speed_mps"]["min_after_check"]
        rows[i] = {"success": su["success"], "waypoints_reached": su["waypoints_reached"],
                   "waypoints": len(sc.mission), "flight_time_s": su["flight_time_s"],
                   "path_length_m": su["path_length_m"], "min_speed_mps": math.nan if late is None else late,
                   "min_alt_m": su["min_alt_m"], "min_clearance_m": min(clear) if clear else math.nan,
                   "engine": "scalar"}  # fmt: skip
    cols: dict[str, list[Any]] = {"setting": [s for s, _ in pairs], "field": [f for _, f in pairs],
                                  "scenario": [sc.name for sc in scs]}  # fmt: skip
    for j, n in enumerate(spec.names):
        cols[n] = [spec.settings[s][j] for s, _ in pairs]
    for axis, name in enumerate(("wind_north_mps", "wind_east_mps", "wind_down_mps")):
        cols[name] = [spec.settings[s][-2][axis] for s, _ in pairs]
    cols["airframe"] = [spec.settings[s][-1] or sc.airframe.name for (s, _), sc in zip(pairs, scs)]
    for m in METRICS:
        cols[m] = [r[m] for r in rows]
    return cols


def _task_main(args: tuple[Spec, tuple[int, int, int]]) -> tuple[int, dict[str, list[Any]]]:
    return args[1][0], run_task(*args)


def _write_part(out: Path, k: int, cols: dict[str, list[Any]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = out / "parts" / f".part-{k:05d}.parquet.tmp"
    pq.write_table(pa.table(cols), tmp)
    os.replace(tmp, out / "parts" / f"part-{k:05d}.parquet")  # a part is there whole, or not at all


def run_sweep(spec: Spec, out: Path, *, jobs: int | None = None, ray: str | None = None,
              progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """Fly every task of ``spec`` not yet in ``out`` (locally, or on Ray), then join them: the report."""
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise InputError("sweep", "needs pyarrow for its Parquet results: pip install 'apf-mav[sweep]'") from None
    (out / "parts").mkdir(parents=True, exist_ok=True)
    meta = out / "sweep.json"
    if meta.exists() and json.loads(meta.read_text()).get("digest") != spec.digest:
        raise InputError(str(out), "holds the results of another sweep spec: give another --out (or empty it)")
    meta.write_text(json.dumps({"name": spec.name, "digest": spec.digest, "settings": len(spec.settings),
                                "fields": spec.n_fields}, indent=1))  # fmt: skip
    every = tasks(spec)
    todo = [t for t in every if not (out / "parts" / f"part-{t[0]:05d}.parquet").exists()]
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(every), initial=len(every) - len(todo), desc="sweep", unit="task", file=sys.stderr)
    done = 0
    for k, cols in (_on_ray(spec, todo, ray) if ray is not None else _local(spec, todo, jobs)):
        _write_part(out, k, cols)
        done += 1
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    import pyarrow as pa

    table = pa.concat_tables([pq.read_table(out / "parts" / f"part-{t[0]:05d}.parquet") for t in every])
    pq.write_table(table, out / "results.parquet")
    rates = success_rates(spec, table.to_pydict())
    report = {"name": spec.name, "flights": table.num_rows, "tasks": len(every), "tasks_flown": done,
              "settings": len(spec.settings), "fields": spec.n_fields, "varied": list(spec.names),
              "best": max(rates, key=lambda r: r["success_rate"]) if rates else None,
              "success_by_setting": rates}  # fmt: skip
    (out / "summary.json").write_text(json.dumps(report, indent=1))
    return report


def success_rates(spec: Spec, cols: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """Per setting: its values, flights, successes and their share."""
    by: dict[int, list[bool]] = {}
    for s, ok in zip(cols["setting"], cols["success"]):
        by.setdefault(s, []).append(bool(ok))
    out = []
    for s, oks in sorted(by.items()):
        *vals, wind, airframe = spec.settings[s]
        out.append({"setting": s, **dict(zip(spec.names, vals)), "wind_ned_mps": list(wind),
                    "airframe": airframe or None, "flights": len(oks), "successes": sum(oks),
                    "success_rate": sum(oks) / len(oks)})  # fmt: skip
    return out


def _local(spec: Spec, todo: list[tuple[int, int, int]], jobs: int | None) -> Any:
    n = jobs or os.cpu_count() or 1
    if n <= 1 or len(todo) <= 1:
        for t in todo:
            yield t[0], run_task(spec, t)
        return
    from multiprocessing import get_context

    if spec.engine == "compiled":  # compiled here once, before the processes would each compile it at once
        from .batch.compiled import warm

        warm()
    with get_context("spawn").Pool(min(n, len(todo))) as pool:
        yield from pool.imap_unordered(_task_main, [(spec, t) for t in todo])


def _on_ray(spec: Spec, todo: list[tuple[int, int, int]], address: str) -> Any:
    try:
        import ray
    except ImportError:
        raise InputError("--ray", "needs Ray: pip install 'apf-mav[ray]'") from None
    if address not in ("auto", "local"):  # Ray retries a cluster that is not there for minutes: ask it first
        import socket

        host, _, port = address.removeprefix("ray://").rpartition(":")
        try:
            socket.create_connection((host or "127.0.0.1", int(port)), timeout=3.0).close()
        except (OSError, ValueError) as exc:
            raise LinkFailure(f"--ray {address}: no Ray cluster answers ({exc})") from None
    try:
        quiet = {"log_to_driver": False, "logging_level": "ERROR"}
        if address == "local":  # on the loopback interface only
            ray.init(include_dashboard=False, _node_ip_address="127.0.0.1", **quiet)  # type: ignore[arg-type]
        else:
            ray.init(address=address, **quiet)  # type: ignore[arg-type]
    except Exception as exc:  # Ray raises ConnectionError, RuntimeError, ... for a cluster that does not answer
        raise LinkFailure(f"--ray {address}: no Ray cluster answers ({type(exc).__name__}: {exc})") from None
    try:
        remote = ray.remote(_task_main)
        pending = [remote.remote((spec, t)) for t in todo]
        while pending:  # results streamed back as each task finishes
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        ray.shutdown()


def plot_success(spec: Spec, report: dict[str, Any], out: Path) -> Path | None:
    """``OUT/success.png``: a heatmap over two varied settings, lines over one (a line per wind and airframe)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    rates = report["success_by_setting"]
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    if len(spec.names) == 2 and spec.mode == "random":  # samples: a scatter coloured by the rate
        sc = ax.scatter([r[spec.names[0]] for r in rates], [r[spec.names[1]] for r in rates],
                        c=[r["success_rate"] for r in rates], cmap="viridis", s=18)  # fmt: skip
        ax.set_xlabel(spec.names[0])
        ax.set_ylabel(spec.names[1])
        fig.colorbar(sc, ax=ax, label="success rate")
    elif len(spec.names) == 2:
        xs = sorted({r[spec.names[0]] for r in rates})
        ys = sorted({r[spec.names[1]] for r in rates})
        sums = [[0.0] * len(xs) for _ in ys]
        counts = [[0] * len(xs) for _ in ys]
        for r in rates:  # several winds or airframes: the cell is their mean
            i, j = ys.index(r[spec.names[1]]), xs.index(r[spec.names[0]])
            sums[i][j] += r["success_rate"]
            counts[i][j] += 1
        grid = [[sums[i][j] / counts[i][j] if counts[i][j] else math.nan for j in range(len(xs))]
                for i in range(len(ys))]  # fmt: skip
        known = [v for row in grid for v in row if not math.isnan(v)]
        lo, hi = min(known), max(known)
        im = ax.imshow(grid, origin="lower", aspect="auto", vmin=lo, vmax=hi if hi > lo else lo + 1e-3,
                       cmap="viridis", extent=(-0.5, len(xs) - 0.5, -0.5, len(ys) - 0.5))  # fmt: skip
        for i, row in enumerate(grid if len(xs) <= 10 and len(ys) <= 10 else []):  # each cell's rate written in it
            for j, v in enumerate(row):  # (up to 10 x 10: beyond, the figures overlap; the colour bar tells)
                if not math.isnan(v):
                    ax.text(j, i, f"{100 * v:.1f} %", ha="center", va="center", fontsize="small",
                            color="white" if v < (lo + hi) / 2 else "black")  # fmt: skip
        every_x, every_y = max(1, math.ceil(len(xs) / 10)), max(1, math.ceil(len(ys) / 10))  # at most 10 labels
        ax.set_xticks(range(0, len(xs), every_x), [f"{x:.3g}" for x in xs[::every_x]])
        ax.set_yticks(range(0, len(ys), every_y), [f"{y:.3g}" for y in ys[::every_y]])
        ax.set_xlabel(spec.names[0])
        ax.set_ylabel(spec.names[1])
        fig.colorbar(im, ax=ax, label="success rate")
    elif len(spec.names) == 1:
        lines: dict[str, list[tuple[float, float]]] = {}
        for r in rates:
            lines.setdefault(f"wind {r['wind_ned_mps']} {r['airframe'] or ''}", []).append(
                (r[spec.names[0]], r["success_rate"]))
        for label, pts in lines.items():
            pts.sort()
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=label)
        ax.set_xlabel(spec.names[0])
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize="small")
    else:
        ax.bar([r["setting"] for r in rates], [r["success_rate"] for r in rates])
        ax.set_xlabel("setting")
        ax.set_ylabel("success rate")
    ax.set_title(f"{spec.name}: {report['fields']} fields per setting")
    path = out / "success.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def add_sweep_parser(sub: Any) -> None:
    p = sub.add_parser("sweep", help="fly fields under a grid of settings: Parquet results, locally or on Ray",
                       description=(__doc__ or "").split("\n\n")[0])  # fmt: skip
    p.add_argument("spec", type=Path, metavar="SPEC", help="a sweep spec (TOML): fields, settings, winds, airframes")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default runs/sweep-NAME)")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="local processes (default: every core)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the tasks on Ray: auto (an existing cluster), local (start one here) or an address")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no report")


def cmd_sweep(args: argparse.Namespace) -> int:
    if args.jobs is not None and args.jobs < 1:
        raise InputError("--jobs", f"must be >= 1, got {args.jobs}")
    spec = load_spec(args.spec)
    out = args.out or Path("runs") / f"sweep-{spec.name}"
    report = run_sweep(spec, out, jobs=args.jobs, ray=args.ray, progress=not args.quiet)
    png = plot_success(spec, report, out)
    if not args.quiet:
        b = report["best"]
        print(f"{spec.name}: {report['flights']} flights ({report['settings']} settings x {report['fields']} fields), "
              f"{report['tasks_flown']} of {report['tasks']} tasks flown now")  # fmt: skip
        if b is not None:
            shown = ", ".join(f"{n} = {b[n]:.4g}" for n in spec.names) or "the one setting"
            print(f"  best: {shown}: {b['successes']}/{b['flights']} ({100 * b['success_rate']:.1f} %)")
        print(f"  wrote {out / 'results.parquet'}" + (f" and {png}" if png else ""))
    return 0
