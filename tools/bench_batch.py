#!/usr/bin/env python3
"""Benchmark: the batch engine (issue 15) against the scalar loop, measured in the same run.

    python tools/bench_batch.py [--vehicles 10000] [--jobs 2] [--scalar 40]

Flies ``--vehicles`` copies of the paper's figure-eight (``apf-mav sim paper-figure8``), each started up to 5 m
elsewhere (seeded) so that no two flights are the same, in :func:`apf_mav.batch.fly_batch` over ``--jobs``
processes; and ``--scalar`` of them one by one in :func:`apf_mav.drivers.sim.fly` (the scalar core) on one core,
as the baseline. Reports vehicle-steps per second of each and their ratio (the machines are shared and noisy: the
ratio moves less than the absolute numbers), and checks that the batch flights the baseline flew end where the
scalar ones do.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from apf_mav.batch import fly_batch_jobs  # noqa: E402
from apf_mav.drivers.sim import fly  # noqa: E402
from apf_mav.formats.scenario import load_scenario  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=10_000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--scalar", type=int, default=40, help="flights of the scalar baseline")
    args = ap.parse_args()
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
