#!/usr/bin/env python3
"""Benchmark: the offline loop and the guidance step, against a baseline measured in the same run.

    python tools/bench_sim.py [--repeat N]

Reports, best of N runs on one core:
* the offline closed loop of ``apf-mav sim paper-figure8`` (guidance + RK4 plant + row logging, no file
  output) as simulated seconds per wall second (target >= 1000x real time);
* one guidance step with 10 obstacles in range (target < 25 us), in two states: in the middle of a ring of them
  (every path of the safety layer meets a surface: it predicts all its escapes, the worst case), and with them
  in a half ring behind (the commanded path is clear: one prediction, the usual case near obstacles), and the
  second without the safety layer, for what it costs; and both as the bridge's compiled step (``--guidance
  compiled``, with numba: each step from the state the one before made, as the bridge steps, and from a state it
  has to pack);
* both also as ratios to a fixed pure-Python reference loop timed in the same run (the machines are
  shared and noisy; the ratio moves less than the absolute numbers).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_mav.core.field import Obstacle  # noqa: E402
from apf_mav.core.guidance import Guidance  # noqa: E402
from apf_mav.core.types import VehicleEstimate  # noqa: E402
from apf_mav.drivers.sim import fly  # noqa: E402
from apf_mav.formats.scenario import load_scenario  # noqa: E402


def best_of(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def baseline_loop() -> float:
    """A fixed scalar workload like the guidance's own (trig, sqrt, tuples): 100,000 iterations."""
    acc = 0.0
    x = 0.1
    for _ in range(100_000):
        x = math.sin(x) + math.sqrt(x * x + 1.0) * 0.5
        acc += x
    return acc


def ten_obstacles(influence_m: float) -> tuple[Obstacle, ...]:
    """Ten obstacles of radius 8 m on a ring of radius 8 m + 0.6 d0 about the origin: every surface within
    ``influence_m`` of the point the step is timed at (10 m up) for d0 from 8.5 m (the spheres' and domes' centres
    are 10 m above or below it); the benchmark prints how many are in range."""
    obs = []
    ring = 8.0 + 0.6 * influence_m
    for i in range(10):
        ang = 2 * math.pi * i / 10
        n, e = ring * math.cos(ang), ring * math.sin(ang)
        shape = ("sphere", "hemisphere", "cylinder")[i % 3]
        down = -20.0 if shape == "sphere" else 0.0
        obs.append(Obstacle(shape, n, e, down, 8.0, 40.0 if shape == "cylinder" else 0.0))
    return tuple(obs)


def half_ring_behind(influence_m: float) -> tuple[Obstacle, ...]:
    """The ten obstacles of :func:`ten_obstacles` on the half of the ring behind an aircraft at the origin heading
    north: every surface in range, the commanded path (north, away from them) clear of all."""
    obs = []
    ring = 8.0 + 0.6 * influence_m
    for i in range(10):
        ang = math.pi / 2 + math.pi * i / 9  # from abeam right, round behind, to abeam left
        shape = ("sphere", "hemisphere", "cylinder")[i % 3]
        down = -20.0 if shape == "sphere" else 0.0
        obs.append(Obstacle(shape, ring * math.cos(ang), ring * math.sin(ang), down, 8.0,
                            40.0 if shape == "cylinder" else 0.0))  # fmt: skip
    return tuple(obs)


def time_steps(g: Guidance, est: VehicleEstimate, repeat: int, n_steps: int = 20_000, chained: bool = False) -> float:
    """Seconds per :meth:`Guidance.step` at ``est``, best of ``repeat``: each from the initial state, or
    (``chained``) each from the state the step before made, as the bridge steps."""
    gs0 = g.initial_state()

    def steps() -> None:
        gs = gs0
        for _ in range(n_steps):
            gs1 = g.step(gs, est)[1]
            if chained:
                gs = gs1

    return best_of(steps, repeat) / n_steps


def compiled_guidance(g: Guidance) -> Guidance | None:
    """``g`` as the bridge's compiled guidance (``--guidance compiled``; None without numba)."""
    from apf_mav.batch.compiled import available

    if not available():
        return None
    from apf_mav.batch.compiled.guidance import CompiledGuidance

    return CompiledGuidance(g.airframe, g.gains, g.mission, g.obstacles)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

    base_s = best_of(baseline_loop, args.repeat)

    sc = load_scenario("paper-figure8")
    rows = fly(sc)
    sim_time = rows[-1][0]
    loop_s = best_of(lambda: fly(sc), args.repeat)
    rt_factor = sim_time / loop_s

    sc_h = load_scenario("paper-figure8-hemisphere")
    rows_h = fly(sc_h)
    loop_h = best_of(lambda: fly(sc_h), args.repeat)

    g = Guidance(sc.airframe, sc.gains, sc.mission, ten_obstacles(sc.gains.influence_m))
    # a point in range of every obstacle (all within influence distance of the origin)
    est = VehicleEstimate(0.0, 0.0, 0.0, -10.0, 0.3, 14.0, 0.02, 0.1)
    step_s = time_steps(g, est, args.repeat)
    in_range = sum(1 for ob in g.obstacles if ob.surface(0.0, 0.0, -10.0)[0] <= sc.gains.influence_m)
    behind = half_ring_behind(sc.gains.influence_m)
    north = VehicleEstimate(0.0, 0.0, 0.0, -10.0, 0.0, 14.0, 0.0, 0.0)
    g_clear = Guidance(sc.airframe, sc.gains, sc.mission, behind)
    assert g_clear.step(g_clear.initial_state(), north)[1].guard is None, "the half ring's commanded path conflicts"
    clear_s = time_steps(g_clear, north, args.repeat)
    g_off = Guidance(sc.airframe, replace(sc.gains, guard_horizon_s=0.0), sc.mission, behind)
    off_s = time_steps(g_off, north, args.repeat)

    comp = []
    for gg, e in ((g, est), (g_clear, north)):
        cg = compiled_guidance(gg)
        if cg is not None:
            assert cg.step(cg.initial_state(), e) == gg.step(gg.initial_state(), e), "the compiled step differs"
            comp.append((time_steps(cg, e, args.repeat), time_steps(cg, e, args.repeat, chained=True)))

    print(f"baseline loop (100k scalar iterations): {base_s * 1e3:.2f} ms")
    print(f"paper-figure8 offline loop: {sim_time:.1f} s simulated in {loop_s * 1e3:.1f} ms "
          f"= {rt_factor:.0f}x real time (target >= 1000x); {len(rows)} steps; "
          f"loop / baseline = {loop_s / base_s:.2f}")  # fmt: skip
    print(f"paper-figure8-hemisphere offline loop: {rows_h[-1][0]:.1f} s simulated in {loop_h * 1e3:.1f} ms "
          f"= {rows_h[-1][0] / loop_h:.0f}x real time; loop / baseline = {loop_h / base_s:.2f}")  # fmt: skip
    print(f"guidance step, 10 obstacles ({in_range} in range) all round, every path in conflict: {step_s * 1e6:.2f} us "
          f"(target < 25 us); step / baseline = {step_s / base_s:.2e}")  # fmt: skip
    print(f"guidance step, 10 obstacles in range behind, the commanded path clear: {clear_s * 1e6:.2f} us; step / "
          f"baseline = {clear_s / base_s:.2e}; without the safety layer {off_s * 1e6:.2f} us "
          f"({off_s / base_s:.2e})")  # fmt: skip
    if not comp:
        print("the bridge's step compiled (--guidance compiled): numba is not installed (pip install 'apf-mav[fast]')")
    else:
        (ring_s, ring_c), (half_s, half_c) = comp
        print(f"the bridge's step compiled (--guidance compiled; each from the state it made / from a state to pack): "
              f"ring {ring_c * 1e6:.2f} / {ring_s * 1e6:.2f} us (target < 25 us; {ring_c / base_s:.2e}), "
              f"half ring {half_c * 1e6:.2f} / {half_s * 1e6:.2f} us ({half_c / base_s:.2e}); python / compiled "
              f"ring {step_s / ring_c:.0f}x, half ring {clear_s / half_c:.0f}x")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
