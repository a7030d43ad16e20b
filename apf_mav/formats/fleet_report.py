"""The fleet summary (issue 14): each vehicle's own summary, and the separation over every pair and every intruder.

Separation is the 3D distance between two aircraft at the same moment (rows of the same vehicle time, to the
millisecond), judged against the fleet's protected radius (an intruder: its own radius, or the fleet's if larger).
A vehicle counts from its first row to its last: once its mission is complete it leaves the airspace (it would
land or loiter elsewhere), so a pair is judged while both fly their missions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from ..core.traffic import Track
from .trajectory import Row


def _by_ms(rows: Sequence[Row]) -> dict[int, Row]:
    return {round(r.t_s * 1000.0): r for r in rows}


def _ned(r: Row) -> tuple[float, float, float]:
    return (r.north_m, r.east_m, -r.alt_m)


def pair_separation(a: Sequence[Row], b: Sequence[Row]) -> tuple[float, Row, Row] | None:
    """The smallest 3D distance between two vehicles at common times, and the rows where it is (None: no overlap)."""
    rb = _by_ms(b)
    best: tuple[float, Row, Row] | None = None
    for r in a:
        q = rb.get(round(r.t_s * 1000.0))
        if q is None:
            continue
        d = math.dist(_ned(r), _ned(q))
        if best is None or d < best[0]:
            best = (d, r, q)
    return best


def intruder_separation(rows: Sequence[Row], tr: Track) -> tuple[float, Row, tuple[float, float, float]]:
    best = min(((math.dist(_ned(r), tr.at(r.t_s)), k) for k, r in enumerate(rows)), key=lambda x: x[0])
    r = rows[best[1]]
    return best[0], r, tr.at(r.t_s)


def _where(r: Row) -> list[float]:
    return [r.north_m, r.east_m, r.alt_m]


def fleet_summary(name: str, per_vehicle: Mapping[str, dict[str, Any]], rows: Mapping[str, Sequence[Row]],
                  system_ids: Mapping[str, int], separation_m: float, intruders: Sequence[Track],
                  extra: dict[str, Any] | None = None) -> dict[str, Any]:  # fmt: skip
    """The whole fleet's summary: success when every vehicle succeeded and no pair or intruder came closer than
    its protected radius."""
    failures: list[str] = [f"{v}: {f}" for v, s in per_vehicle.items() for f in s["failures"]]
    pairs = []
    names = list(rows)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            found = pair_separation(rows[a], rows[b])
            if found is None:
                continue
            d, ra, rb = found
            pairs.append({"a": a, "b": b, "min_separation_m": d, "time_s": ra.t_s, "a_at": _where(ra),
                          "b_at": _where(rb), "protected_radius_m": separation_m})  # fmt: skip
            if d < separation_m:
                failures.append(f"separation {a}-{b} {d:.2f} m < {separation_m:g} m at t={ra.t_s:.1f} s")
    traffic = []
    for tr in intruders:
        radius = max(tr.radius_m, separation_m)
        for v in names:
            if not rows[v]:
                continue
            d, r, q = intruder_separation(rows[v], tr)
            traffic.append({"vehicle": v, "intruder": tr.ident, "min_separation_m": d, "time_s": r.t_s,
                            "vehicle_at": _where(r), "intruder_at": [q[0], q[1], -q[2]],
                            "protected_radius_m": radius})  # fmt: skip
            if d < radius:
                failures.append(f"separation {v}-{tr.ident} {d:.2f} m < {radius:g} m at t={r.t_s:.1f} s")
    every = [p["min_separation_m"] for p in pairs] + [t["min_separation_m"] for t in traffic]
    closest = min(pairs + traffic, key=lambda p: p["min_separation_m"]) if every else None
    summary: dict[str, Any] = {
        "fleet": name,
        "success": not failures,
        "failures": failures,
        "vehicles": [{"name": v, "system_id": system_ids[v], "success": s["success"],
                      "waypoints_reached": s["waypoints_reached"], "waypoints": len(s["waypoints"]),
                      "flight_time_s": s["flight_time_s"]} for v, s in per_vehicle.items()],  # fmt: skip
        "protected_radius_m": separation_m,
        "min_separation_m": min(every) if every else None,
        "closest": closest,
        "pairs": pairs,
        "intruders": traffic,
    }
    if extra:
        summary.update(extra)
    return summary


def print_fleet_summary(summary: dict[str, Any], out_dir: Any) -> None:
    """The lines ``apf-mav sim`` / ``sitl`` print for a fleet."""
    verdict = "SUCCESS" if summary["success"] else "FAILED"
    sep = summary["min_separation_m"]
    print(f"{summary['fleet']}: {verdict}, {len(summary['vehicles'])} vehicles, min separation "
          f"{'-' if sep is None else f'{sep:.2f} m'} (protected {summary['protected_radius_m']:g} m)")  # fmt: skip
    for v in summary["vehicles"]:
        print(f"  {v['name']} (system {v['system_id']}): {'ok' if v['success'] else 'FAILED'}, "
              f"{v['waypoints_reached']}/{v['waypoints']} waypoints in {v['flight_time_s']:.1f} s")  # fmt: skip
    for p in summary["pairs"]:
        print(f"  {p['a']}-{p['b']}: {p['min_separation_m']:.2f} m at t={p['time_s']:.1f} s")
    for t in summary["intruders"]:
        print(f"  {t['vehicle']}-{t['intruder']}: {t['min_separation_m']:.2f} m at t={t['time_s']:.1f} s")
    for f in summary["failures"]:
        print(f"  failure: {f}")
    print(f"  wrote {out_dir}")
