#!/usr/bin/env python3
"""Benchmark: guidance on seeded random obstacle fields (issue 7), the default against the paper's form.

    python tools/bench_fields.py [--fields 300] [--seed 7] [--jobs 2] [--set key=value ...] [--ablate]

Draws ``--fields`` fields from :func:`apf_mav.fields.random_field`, flies each with the
``apf-mav sim`` engine under every gain set and scores it with :func:`apf_mav.fields.score`.
Prints, side by side per gain set: the success rate on all fields and per geometry class of the
mix (issue 12: on-leg, beside-wp-tower, start-tower, wp-sphere, grazing-tower, plain); the
success rate on the *flyable* fields, those the feasibility check
(:func:`apf_mav.formats.scenario.check_scenario`) does not flag, and the contacts among them
(the target is zero); the failure classes (primary and any); and fields/s. ``--failures``
lists each failed field of the default with its geometry, flagged or flyable, and its classes.
The gain sets:

* ``default``: :class:`apf_mav.core.gains.Gains` (with any ``--set`` overrides);
* ``paper``: :func:`apf_mav.core.gains.paper_form`, plain paper APF: eq. (13) unbounded, eq. (14)
  radial, U = R / lambda, every apf-mav addition off;
* with ``--ablate``: the default with one fix switched off at a time, and the paper's radial
  repulsion with every other default fix on.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import fields as dc_fields
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_mav.core.gains import Gains, paper_form  # noqa: E402
from apf_mav.fields import FAILURE_CLASSES, GEOMETRIES, FieldScore, random_field, run_sets  # noqa: E402
from apf_mav.formats.scenario import check_scenario  # noqa: E402

# one fix off at a time: (label, overrides of the default)
ABLATIONS: tuple[tuple[str, dict[str, object]], ...] = (
    ("no GNRON", {"goal_repulsion_m": 0.0}),
    ("no rotation latch", {"rotation_latch": False}),
    ("no look-ahead", {"lookahead_s": 0.0}),
    ("no ground floor", {"ground_floor_m": 0.0}),
    ("no escape", {"escape_after_s": 0.0}),
    ("no speed protection", {"speed_protect_mps": 0.0}),
    ("no turn-circle hold", {"turn_circle_hold": False}),
    ("no speed cap", {"speed_from_attraction": False}),
    ("no attraction cap", {"attraction_cap_m": 0.0}),
    ("radial repulsion", {"repulsion": "paper"}),
    ("none of issue 7", {
        "goal_repulsion_m": 0.0, "rotation_latch": False, "lookahead_s": 0.0, "ground_floor_m": 0.0,
        "escape_after_s": 0.0, "speed_protect_mps": 0.0,
    }),
)  # fmt: skip


def _parse_set(items: list[str]) -> dict[str, object]:
    types = {f.name: f.type for f in dc_fields(Gains)}
    out: dict[str, object] = {}
    for item in items:
        key, _, text = item.partition("=")
        if key not in types:
            raise SystemExit(f"--set: unknown gain {key!r}")
        default = getattr(Gains(), key)
        if isinstance(default, bool):
            out[key] = text.lower() in ("1", "true", "yes", "on")
        elif isinstance(default, str):
            out[key] = text
        else:
            out[key] = float(text)
    return out


def report(results: dict[str, list[FieldScore]], flagged: set[int], elapsed_s: float) -> str:
    """The side-by-side table; ``flagged``: indices of the fields the feasibility check flags."""
    names = list(results)
    first = results[names[0]]
    n = len(first)
    width = max(12, *(len(x) for x in names)) + 2
    lines = [f"{'':32s}" + "".join(f"{x:>{width}s}" for x in names)]

    def row(label: str, values: list[str]) -> None:
        lines.append(f"{label:32s}" + "".join(f"{v:>{width}s}" for v in values))

    def successes(label: str, idx: list[int]) -> None:
        row(label, [f"{sum(results[x][i].success for i in idx)}/{len(idx)}" for x in names])

    ok = {x: sum(s.success for s in results[x]) for x in names}
    row("success", [f"{ok[x]}/{n} {100 * ok[x] / n:.1f}%" for x in names])
    for g in GEOMETRIES:
        idx = [i for i, s in enumerate(first) if s.geometry == g]
        if idx:
            successes(f"  {g} ({sum(i in flagged for i in idx)} flagged)", idx)
    flyable = [i for i in range(n) if i not in flagged]
    successes("flyable (not flagged)", flyable)
    row("contacts on flyable fields", [str(sum("contact" in results[x][i].failures for i in flyable)) for x in names])
    lines.append("failure classes (primary):")
    for cls in FAILURE_CLASSES:
        row(f"  {cls}", [str(sum(s.primary == cls for s in results[x])) for x in names])
    lines.append("failure classes (any):")
    for cls in FAILURE_CLASSES:
        row(f"  {cls}", [str(sum(cls in s.failures for s in results[x])) for x in names])
    if "paper" in ok and "default" in ok:
        ratio = ok["default"] / ok["paper"] if ok["paper"] else float("inf")
        lines.append(f"default / paper successes: {ratio:.1f}x")
    flights = n * len(names)
    lines.append(f"{flights} flights in {elapsed_s:.1f} s: {flights / elapsed_s:.1f} fields/s")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=int, default=300)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a default gain")
    ap.add_argument("--ablate", action="store_true", help="also fly the default with one fix off at a time")
    ap.add_argument("--failures", action="store_true", help="list the failed fields of the default")
    args = ap.parse_args()
    default = replace(Gains(), **_parse_set(args.set))  # type: ignore[arg-type]
    sets: dict[str, Gains] = {"default": default, "paper": paper_form()}
    if args.ablate:
        for label, over in ABLATIONS:
            sets[label] = replace(default, **over)  # type: ignore[arg-type]
    t0 = time.perf_counter()
    results = run_sets(args.seed, args.fields, sets, args.jobs)
    elapsed = time.perf_counter() - t0
    flagged = {i for i in range(args.fields) if check_scenario(random_field(args.seed, i))}
    print(f"seed {args.seed}, {args.fields} fields, {args.jobs} jobs; {len(flagged)} flagged by the feasibility check")
    print("paper = plain paper APF: eq. (13) unbounded, eq. (14) radial, U = R/lambda, no apf-mav addition")
    print(report(results, flagged, elapsed))
    if args.failures:
        print("failed fields (default):")
        for i, s in enumerate(results["default"]):
            if not s.success:
                status = "flagged" if i in flagged else "flyable"
                print(f"  {s.name} {s.geometry} {status}: {','.join(s.failures)} reached "
                      f"{s.waypoints_reached}/{s.waypoints} clearance {s.min_clearance_m:.1f} m "
                      f"min alt {s.min_alt_m:.1f} m")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
