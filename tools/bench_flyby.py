#!/usr/bin/env python3
"""Benchmark: fly-by turns at cruise speed, against the shortest path the airframe can fly.

    python tools/bench_flyby.py [--ardupilot PATH [--speedup N] [--aoa]] [--out DIR]

Flies the built-in ``arduplane-figure8`` (the paper's figure-eight x3, two laps at 100-120 m, the
``arduplane-sitl-plane`` airframe at 22 m/s) and its DO_CHANGE_SPEED variant (18 m/s from waypoint
4 on, the whole second lap) on the bundled plant (``apf-mav sim``) and, with ``--ardupilot``, on the
real ArduPlane SITL (``apf-mav sitl --ardupilot``, altitude offset 0). For each flight and lap:

* lap 1 = the closed loop wp 0 -> wp 4 (same point), lap 2 = wp 3 -> wp 7 (same point), from the
  moment the first is passed to the moment the last is;
* its path length and time against the lower bound: the shortest closed path through the lap's
  waypoints with curvature at most g tan(bank_max) / v^2 at the lap's slowest leg speed
  (:func:`apf_mav.core.dubins.lap_lower_bound`), and that length / the fastest leg speed;
* the closest approach to each waypoint of the lap, its mean airspeed (legs only: the first
  second after a speed change is skipped), and the least altitude against the lowest waypoint.

``--aoa`` (with ``--ardupilot``) also flies level legs at 15, 22 and 28 m/s twice, with the
angle-of-attack pitch (the airframe's ``cl0``/``cl_alpha_per_rad``) and with the constant
``pitch_offset_deg`` alone, and reports for each the mean error of the pitch its model gives for
the flown state (pitch = gamma + alpha(v, n)) against ArduPlane's own ATTITUDE pitch, on wings-level
samples at steady speed.

Ratios, not seconds: the numbers compare a flight with a bound computed in the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_mav.core.airframe import Airframe, pitch_from_gamma  # noqa: E402
from apf_mav.core.frames import flight_path_angle  # noqa: E402
from apf_mav.core.laps import Lap, lap  # noqa: E402
from apf_mav.drivers.sitl import in_force  # noqa: E402
from apf_mav.formats.resolve import resolve_scenario  # noqa: E402
from apf_mav.formats.scenario import Scenario, scenario_from_mapping  # noqa: E402
from apf_mav.formats.trajectory import Row  # noqa: E402

LAPS = ((0, 4), (3, 7))  # closed loops: (first waypoint, last waypoint), the same point


def speed_change_variant(sc: Scenario, from_wp: int = 4, speed_mps: float = 18.0) -> Scenario:
    speeds = tuple(None if k < from_wp else speed_mps for k in range(len(sc.mission)))
    return dataclasses.replace(sc, name=f"{sc.name}-{speed_mps:g}mps",
                               mission=dataclasses.replace(sc.mission, speeds_mps=speeds))  # fmt: skip


def report(label: str, sc: Scenario, rows: list[Row]) -> list[Lap]:
    out = []
    for a, b in LAPS:
        m = lap(rows, sc.mission, sc.airframe, a, b)
        out.append(m)
        miss = ", ".join(f"{c:.1f}" for c in m.closest_m)
        print(f"{label:34s} wp {a}->{b}  {m.cruise_mps:4.0f} m/s  path {m.path_m:7.1f} m = {m.path_ratio:.3f} x bound "
              f"{m.bound_m:.1f}  time {m.time_s:6.2f} s = {m.time_ratio:.3f} x  mean {m.mean_speed_mps:.2f} m/s  "
              f"closest [{miss}] m  below lowest wp {m.alt_below_lowest_wp_m:.1f} m")  # fmt: skip
    return out


def own_plant(sc: Scenario) -> list[Row]:
    from apf_mav.drivers.sim import run

    return run(sc).rows


def ardupilot(sc: Scenario, binary: str, speedup: float, out: Path) -> tuple[list[Row], dict[str, Any]]:
    from apf_mav.drivers.ardupilot import run_ardupilot

    res = run_ardupilot(sc, out, binary, alt_offset_m=0.0, speedup=speedup, status=False)
    return res.rows, res.summary


# ----------------------------------------------------------------------------- angle of attack
LEVEL_SPEEDS = (15.0, 22.0, 28.0)


def level_legs_scenario(af: Airframe) -> Scenario:
    """Three 1.2 km level legs at 100 m, one per speed, joined by 400 m cross legs."""
    wps = [[400.0, 0.0], [1600.0, 0.0], [1600.0, 400.0], [400.0, 400.0], [400.0, 800.0], [1600.0, 800.0]]
    data = {
        "name": "level-speeds", "duration_s": 400.0, "airframe": "arduplane-sitl-plane",
        "start": {"north_m": 0.0, "east_m": 0.0, "alt_m": 100.0, "heading_deg": 0.0, "speed_mps": 22.0},
        "mission": {"waypoints": [[n, e, 100.0] for n, e in wps], "acceptance_radius_m": 10.0,
                    "change_speed": [{"from_waypoint": 1, "speed_mps": LEVEL_SPEEDS[0]},
                                     {"from_waypoint": 3, "speed_mps": LEVEL_SPEEDS[1]},
                                     {"from_waypoint": 5, "speed_mps": LEVEL_SPEEDS[2]}]},
        "success": {"min_speed_mps": 10.0},
    }  # fmt: skip
    return dataclasses.replace(scenario_from_mapping(data, "level-speeds"), airframe=af)


def pitch_samples(tlog: Path, sysid: int = 1) -> list[tuple[float, float, float, float, float]]:
    """(vehicle time, airspeed, roll, flight-path angle, pitch) at each ATTITUDE of the vehicle."""
    from apf_mav.formats.tlog import index_tlog, iter_index
    from apf_mav.mavlink.messages import Attitude, LocalPositionNed, VfrHud

    ids = (Attitude.MSG_ID, VfrHud.MSG_ID, LocalPositionNed.MSG_ID)
    out = []
    v = gamma = math.nan
    for _, rec in iter_index(index_tlog(tlog, ids), ids):
        if rec.sysid != sysid or rec.compid != 1:
            continue
        kind = type(rec)
        if kind is VfrHud:
            v = rec.airspeed_mps
        elif kind is LocalPositionNed:
            gamma = flight_path_angle(rec.vn_mps, rec.ve_mps, rec.vd_mps)
        else:
            out.append((rec.t_s, v, rec.roll_rad, gamma, rec.pitch_rad))
    return out


def aoa(binary: str, speedup: float, out: Path) -> None:
    from apf_mav.formats.airframes import builtin_airframe

    full = builtin_airframe("arduplane-sitl-plane")
    offset_only = dataclasses.replace(full, cl0=None, cl_alpha_per_rad=None)
    offset_deg = math.degrees(full.pitch_offset_rad)
    print(f"angle-of-attack pitch on ArduPlane (level legs; constant offset {offset_deg:.2f} deg)")
    for label, af in (("angle of attack", full), ("constant offset", offset_only)):
        sc = level_legs_scenario(af)
        where = out / label.replace(" ", "-")
        rows, summary = ardupilot(sc, binary, speedup, where)
        samples = pitch_samples(where / "flight.tlog")
        legs = in_force([smp[0] for smp in samples], [(r.t_s, r.wp_index) for r in rows])  # the waypoint flown to
        parts = []
        for leg, speed in zip((1, 3, 5), LEVEL_SPEEDS):
            errs = []
            for i, (_, wp) in legs:
                _, v, roll, gamma, pitch = samples[i]
                if wp != leg or abs(roll) > math.radians(2.0) or abs(v - speed) > 0.5:
                    continue
                n = math.cos(gamma) / math.cos(roll)
                errs.append(pitch_from_gamma(af, gamma, v, n) - pitch)
            mean = sum(errs) / len(errs) if errs else math.nan
            parts.append(f"{speed:.0f} m/s {math.degrees(mean):+.2f} deg (n={len(errs)})")
        print(f"  {label:16s} model pitch - ArduPlane pitch: " + ", ".join(parts)
              + f"; waypoints {summary['waypoints_reached']}/{len(summary['waypoints'])}")  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ardupilot", default=None, metavar="PATH", help="also fly ArduPlane SITL (the arduplane binary)")
    ap.add_argument("--speedup", type=float, default=5.0, help="ArduPlane SITL speed-up (default 5)")
    ap.add_argument("--aoa", action="store_true", help="with --ardupilot: the angle-of-attack pitch experiment")
    ap.add_argument("--out", type=Path, default=None, help="where ArduPlane runs write (default: a temporary folder)")
    args = ap.parse_args()
    base = resolve_scenario("arduplane-figure8")
    variants = (base, speed_change_variant(base))
    out = args.out or Path(tempfile.mkdtemp(prefix="bench-flyby-"))
    results: dict[str, list[Lap]] = {}
    for sc in variants:
        results[f"own {sc.name}"] = report(f"own plant {sc.name}", sc, own_plant(sc))
    if args.ardupilot:
        for sc in variants:
            rows, summary = ardupilot(sc, args.ardupilot, args.speedup, out / sc.name)
            results[f"ap {sc.name}"] = report(f"ArduPlane {sc.name}", sc, rows)
            own = results[f"own {sc.name}"]
            ap_laps = results[f"ap {sc.name}"]
            print(f"{'':34s} lap 2 ArduPlane / own plant: time {ap_laps[1].time_s / own[1].time_s:.3f}, "
                  f"path {ap_laps[1].path_m / own[1].path_m:.3f}; failsafes: "
                  f"{summary['ardupilot_failsafes'] or 'none'}; bridge: {summary['bridge_reason']}")  # fmt: skip
        if args.aoa:
            aoa(args.ardupilot, args.speedup, out)
    print(f"(ArduPlane outputs in {out})" if args.ardupilot else "")
    return 0


if __name__ == "__main__":
    sys.exit(main())
