#!/usr/bin/env python3
"""Benchmark: the batch engine (issue 15) against the scalar loop, measured in the same run.

    python tools/bench_batch.py [--vehicles 10000] [--jobs 2] [--scalar 40]
    python tools/bench_batch.py --fields 300 [--seed 7] [--jobs 2] [--check]

The paper scenario: flies ``--vehicles`` copies of the paper's figure-eight (``apf-mav sim paper-figure8``), each
started up to 5 m elsewhere (seeded) so that no two flights are the same, in :func:`apf_mav.batch.fly_batch` over
``--jobs`` processes; and ``--scalar`` of them one by one in :func:`apf_mav.drivers.sim.fly` (the scalar core) on
one core, as the baseline. Reports vehicle-steps per second of each and their ratio (the machines are shared and
noisy: the ratio moves less than the absolute numbers), and checks that the batch flights the baseline flew end
where the scalar ones do.

``--fields``: the obstacle-field benchmark (:func:`apf_mav.fields.random_field`, as ``tools/bench_fields.py``
draws it): every field flown by the scalar loop and by the batch engine, each over ``--jobs`` processes; the wall
times, their ratio, the batch engine's steps and longest flight; the
verdicts compared field by field. ``--check`` then compares every step of every flight (the rows of both engines,
within 1e-6), the shares flown as in the timed run (the last ``TAIL`` flights of each by the scalar core), in the
worker processes. With numba installed (``pip install 'apf-mav[fast]'``) both benchmarks also fly the compiled engine
(:mod:`apf_mav.batch.compiled`), and ``--check`` checks it too.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from apf_mav.batch import TAIL, BatchResult, fly_batch, fly_batch_jobs  # noqa: E402
from apf_mav.drivers.sim import fly, scenario_summary  # noqa: E402
from apf_mav.fields import random_field  # noqa: E402
from apf_mav.formats.scenario import Scenario, load_scenario  # noqa: E402


def _scalar(sc: Scenario) -> tuple[int, bool, float]:
    rows = fly(sc)
    su = scenario_summary(sc, rows, {})
    return len(rows), su["success"], min([o["min_clearance_m"] for o in su["obstacles"]] + [math.inf])


def _check(scs: list[Scenario], compiled: bool = False) -> list[float]:
    """The largest difference (any column) between an engine's rows and the scalar core's, per flight; inf: not the
    same steps. The share flies as in the timed run: in one batch, its last ``TAIL`` flights handed on to the scalar
    core; ``compiled``: in the compiled engine."""
    if compiled:
        from apf_mav.batch.compiled import fly_compiled

        res = fly_compiled(scs, record=True)
    else:
        res = fly_batch(scs, record=True, tail=TAIL)
    out = []
    for sc, rows in zip(scs, res.rows or []):
        ref = np.array(fly(sc))
        out.append(float(np.max(np.abs(rows - ref))) if rows.shape == ref.shape else math.inf)
    return out


def _same(ref: list[tuple[int, bool, float]], res: BatchResult) -> int:
    """How many flights of ``res`` have the scalar loop's steps, verdict and clearance (``ref``: :func:`_scalar`'s)."""
    return sum(n == b_n and ok == bool(b_ok) and (clear == b_clear or abs(clear - b_clear) < 1e-6)
               for (n, ok, clear), b_n, b_ok, b_clear in zip(ref, res.steps, res.success, res.min_clearance_m))


def _compiled(scs: list[Scenario]) -> tuple[float, float, BatchResult] | None:
    """The compiled engine on ``scs`` (None without numba): the first call's seconds on two of them (loading the
    kernels, or compiling them on a machine's first run), then the wall seconds of all, and the result."""
    from apf_mav.batch.compiled import available, fly_compiled

    if not available():
        print("compiled engine: not installed (pip install 'apf-mav[fast]')")
        return None
    t0 = time.perf_counter()
    fly_compiled(scs[:2])
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = fly_compiled(scs)
    return first, time.perf_counter() - t0, res


def fields(args: argparse.Namespace) -> int:
    from multiprocessing import get_context

    scs = [random_field(args.seed, i) for i in range(args.fields)]
    with get_context("spawn").Pool(args.jobs) as pool:
        t0 = time.perf_counter()
        ref = pool.map(_scalar, scs, chunksize=4)
        scalar_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = fly_batch_jobs(scs, args.jobs)
    batch_s = time.perf_counter() - t0
    steps = int(res.steps.sum())
    same = _same(ref, res)
    print(f"{args.fields} fields (seed {args.seed}), {steps} vehicle-steps, the longest flight {int(res.steps.max())}")
    print(f"scalar loop ({args.jobs} processes): {scalar_s:.2f} s, {sum(r[1] for r in ref)} succeed")
    print(f"batch engine ({args.jobs} processes): {batch_s:.2f} s (target <= 3 s), {int(res.success.sum())} succeed; "
          f"the last {TAIL} flights of each share in the scalar core")  # fmt: skip
    print(f"scalar / batch wall = {scalar_s / batch_s:.2f}; {same} of {args.fields} fields with the same steps, "
          f"verdict and clearance")  # fmt: skip
    comp = _compiled(scs)
    if comp is not None:
        first, comp_s, cres = comp
        c_same = _same(ref, cres)
        print(f"compiled engine (threads on the cores): {comp_s:.2f} s (target <= 3 s), {int(cres.success.sum())} "
              f"succeed; its first call {first:.2f} s (loading the kernels); scalar / compiled wall = "
              f"{scalar_s / comp_s:.1f}; {c_same} of {args.fields} fields with the same steps, verdict and "
              f"clearance")  # fmt: skip
        same = min(same, c_same)
    if args.check:
        cut = [len(scs) * k // args.jobs for k in range(args.jobs + 1)]  # the timed run's shares
        bad = []
        for compiled in (False, True) if comp is not None else (False,):
            with get_context("spawn").Pool(args.jobs) as pool:
                devs = [x for part in pool.map(partial(_check, compiled=compiled),
                                               [scs[a:b] for a, b in zip(cut, cut[1:])]) for x in part]  # fmt: skip
            worse = [scs[i].name for i, x in enumerate(devs) if not x <= 1e-6]
            print(f"{'compiled, ' if compiled else ''}every step of every flight: the largest difference "
                  f"{max(devs):.3g}; {len(worse)} of {len(scs)} flights beyond 1e-6"
                  f"{': ' + ', '.join(worse) if worse else ''}")  # fmt: skip
            bad += worse
        return 1 if bad else 0
    return 0 if same == args.fields else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=10_000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--scalar", type=int, default=40, help="flights of the scalar baseline")
    ap.add_argument("--fields", type=int, default=0, help="the obstacle-field benchmark instead, of this many fields")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--check", action="store_true", help="with --fields: compare every step of every flight")
    args = ap.parse_args()
    if args.fields:
        return fields(args)
    base = load_scenario("paper-figure8")
    rng = np.random.default_rng(15)
    scs = [replace(base, start=replace(base.start, north_m=base.start.north_m + float(dn), east_m=base.start.east_m
                                       + float(de))) for dn, de in rng.uniform(-5, 5, (args.vehicles, 2))]  # fmt: skip
    t0 = time.perf_counter()
    scalar_steps = [len(fly(sc)) for sc in scs[: args.scalar]]
    scalar_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = fly_batch_jobs(scs, args.jobs)
    batch_s = time.perf_counter() - t0
    assert list(res.steps[: args.scalar]) == scalar_steps, "the batch flights end elsewhere than the scalar ones"
    scalar_rate = sum(scalar_steps) / scalar_s
    batch_rate = int(res.steps.sum()) / batch_s
    print(f"scalar loop (one core): {args.scalar} flights, {sum(scalar_steps)} vehicle-steps in {scalar_s:.2f} s = "
          f"{scalar_rate:,.0f} vehicle-steps/s")  # fmt: skip
    print(f"batch engine ({args.jobs} processes): {args.vehicles} flights, {int(res.steps.sum())} vehicle-steps in "
          f"{batch_s:.2f} s = {batch_rate:,.0f} vehicle-steps/s (target >= 1,000,000); "
          f"{int((res.waypoints_reached == 4).sum())} of {args.vehicles} reached every waypoint")  # fmt: skip
    print(f"batch / scalar = {batch_rate / scalar_rate:.1f}")
    comp = _compiled(scs)
    if comp is not None:
        first, comp_s, cres = comp
        assert list(cres.steps[: args.scalar]) == scalar_steps, "the compiled flights end elsewhere than scalar ones"
        rate = int(cres.steps.sum()) / comp_s
        print(f"compiled engine (threads on the cores): {int(cres.steps.sum())} vehicle-steps in {comp_s:.2f} s = "
              f"{rate:,.0f} vehicle-steps/s (its first call {first:.2f} s); compiled / scalar = "
              f"{rate / scalar_rate:.1f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
