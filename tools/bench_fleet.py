#!/usr/bin/env python3
"""Benchmark: a lockstep SITL fleet (issue 14): N aircraft in one ``sitl-plant --vehicles N`` run.

    python tools/bench_fleet.py [--vehicles 16] [--bridges one|process] [--out DIR]

The fleet is a ring: N aircraft evenly spaced on a 500 m circle at one altitude and speed, each flying to the
point opposite (all through the centre at once; the traffic field makes it a roundabout). It is flown with
``apf-mav sitl`` (the fleet plant, every vehicle uploaded, engaged and flown by its own session, lockstep), and
the baseline, measured in the same run, is one aircraft of the same ring flown alone the same way. Printed: the
simulated time over the wall time (the issue's bar: >= 5x real time for 16 on 2 cores), vehicle-steps/s in all
and per vehicle, and the fleet's per-vehicle rate as a ratio of the lone aircraft's; the run's verdict and its
minimum separation.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_mav.core.gains import Gains  # noqa: E402
from apf_mav.core.mission import Mission  # noqa: E402
from apf_mav.drivers.fleet_sitl import run_fleet_sitl  # noqa: E402
from apf_mav.formats.airframes import builtin_airframe  # noqa: E402
from apf_mav.formats.fleet import Fleet, FleetVehicle  # noqa: E402
from apf_mav.formats.scenario import Scenario, StartState  # noqa: E402


def ring(n: int, radius_m: float = 500.0, alt_m: float = 50.0, speed_mps: float = 15.0) -> Fleet:
    """N aircraft on a circle, each to the point opposite."""
    af = builtin_airframe("aerosonde")
    vehicles = []
    for k in range(n):
        a = 2.0 * math.pi * k / n
        n0, e0 = radius_m * math.cos(a), radius_m * math.sin(a)
        sc = Scenario(name=f"v{k + 1}", airframe=af, gains=Gains(), mission=Mission(((-n0, -e0, -alt_m),), 5.0),
                      obstacles=(), start=StartState(n0, e0, -alt_m, (a + math.pi) % (2.0 * math.pi), speed_mps),
                      duration_s=200.0)  # fmt: skip
        vehicles.append(FleetVehicle(k + 1, sc))
    return Fleet(f"ring-{n}", f"{n} aircraft swapping across a {2 * radius_m:g} m circle", tuple(vehicles))


def timed(fleet: Fleet, out: Path, bridges: str) -> tuple[float, float, dict]:  # type: ignore[type-arg]
    t0 = time.perf_counter()
    result = run_fleet_sitl(fleet, out, bridges=bridges, status=False)
    wall = time.perf_counter() - t0
    simulated = max(rows[-1].t_s for rows in result.rows.values())
    return wall, simulated, result.summary


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", type=int, default=16)
    ap.add_argument("--bridges", choices=("one", "process"), default="one")
    ap.add_argument("--out", type=Path, default=None, help="keep the runs here (default: a temporary folder)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        fleet = ring(args.vehicles)
        alone = Fleet("alone", "", fleet.vehicles[:1])
        w1, s1, _ = timed(alone, out / "alone", args.bridges)
        wn, sn, summary = timed(fleet, out / "fleet", args.bridges)
    rate_hz = fleet.control_rate_hz
    per1 = s1 * rate_hz / w1
    pern = sn * rate_hz / wn
    print(f"{args.vehicles} vehicles, bridges {args.bridges}, {rate_hz:g} Hz lockstep (wall time includes start-up, "
          f"set-up and upload)")  # fmt: skip
    print(f"  alone: {s1:.1f} s simulated in {w1:.1f} s wall: {s1 / w1:.1f}x real time, {per1:.0f} steps/s")
    print(f"  fleet: {sn:.1f} s simulated in {wn:.1f} s wall: {sn / wn:.1f}x real time, "
          f"{pern * args.vehicles:.0f} vehicle-steps/s, {pern:.0f} steps/s per vehicle "
          f"({pern / per1:.2f} of the lone aircraft's)")  # fmt: skip
    verdict = "SUCCESS" if summary["success"] else f"FAILED: {summary['failures'][:3]}"
    print(f"  {verdict}; min separation {summary['min_separation_m']:.1f} m (protected "
          f"{summary['protected_radius_m']:g} m)")  # fmt: skip
    return 0 if summary["success"] and sn / wn >= 5.0 else 1


if __name__ == "__main__":
    sys.exit(main())
