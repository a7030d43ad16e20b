#!/usr/bin/env python3
"""Benchmark: seeded random encounters of two and three aircraft (issue 14), flown with and without avoidance.

    python tools/bench_encounters.py [--encounters 200] [--seed 14] [--jobs 2] [--failures]

Draws ``--encounters`` encounters from :func:`encounters.encounter` (crossing angles 0-180 deg, speeds 12-25 m/s,
altitude offsets 0-20 m, a quarter with one aircraft that does not cooperate), flies each twice with the
``apf-mav sim`` fleet engine: blind (no vehicle sees the others: how many are real conflicts) and with the traffic
field. Prints the success rate (every mission complete, no pair or intruder closer than 15 m in 3D), the losses of
separation and the incomplete missions of each, per kind of encounter, and encounters/s. The issue's bar:
>= 99 % success with avoidance.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from encounters import EncounterScore, run_encounters  # noqa: E402


def _kind(s: EncounterScore) -> str:
    return f"{s.aircraft} aircraft" + (", one not cooperating" if s.noncooperative else "")


def report(blind: list[EncounterScore], seeing: list[EncounterScore]) -> str:
    lines = [f"{'':34}{'blind':>16}{'avoiding':>16}"]

    def rate(xs: list[EncounterScore]) -> str:
        ok = sum(s.success for s in xs)
        return f"{ok}/{len(xs)} {100.0 * ok / max(1, len(xs)):.1f}%"

    lines.append(f"{'success':34}{rate(blind):>16}{rate(seeing):>16}")
    for kind in sorted({_kind(s) for s in seeing}):
        b = [s for s in blind if _kind(s) == kind]
        a = [s for s in seeing if _kind(s) == kind]
        lines.append(f"{'  ' + kind:34}{rate(b):>16}{rate(a):>16}")
    for label, test in (("loss of separation", lambda s: any("separation" in f for f in s.failures)),
                        ("mission not complete", lambda s: not s.completed)):  # fmt: skip
        lines.append(f"{label:34}{sum(map(test, blind)):>16}{sum(map(test, seeing)):>16}")
    closest = min(s.min_separation_m for s in seeing)
    lines.append(f"{'closest pair, avoiding':34}{'':>16}{closest:>14.2f} m")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--encounters", type=int, default=200)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--failures", action="store_true", help="list each encounter that failed with avoidance")
    args = ap.parse_args()
    t0 = time.perf_counter()
    blind = run_encounters(args.seed, args.encounters, args.jobs, see_traffic=False)
    t1 = time.perf_counter()
    seeing = run_encounters(args.seed, args.encounters, args.jobs)
    t2 = time.perf_counter()
    print(f"seed {args.seed}, {args.encounters} encounters, {args.jobs} jobs")
    print(report(blind, seeing))
    print(f"{args.encounters} encounters in {t2 - t1:.1f} s avoiding ({args.encounters / (t2 - t1):.1f}/s), "
          f"{t1 - t0:.1f} s blind")  # fmt: skip
    if args.failures:
        for s in seeing:
            if not s.success:
                print(f"  encounter {s.index} ({_kind(s)}): {'; '.join(s.failures)}")
    ok = sum(s.success for s in seeing)
    return 0 if ok >= 0.99 * len(seeing) else 1


if __name__ == "__main__":
    sys.exit(main())
