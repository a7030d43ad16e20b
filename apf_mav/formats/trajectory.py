"""The trajectory table shared by ``apf-mav sim``, the plant's truth file and ``apf-mav sitl``:
its columns, CSV reading and writing, and the mission summary computed from it.

One row per control step: the true state at ``t_s`` and the command computed from it.
Units are in the column names; altitude is up, angles are radians.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from ..core.airframe import Airframe
from ..core.field import Obstacle
from ..core.frames import alt_from_down
from ..core.gains import Gains
from ..core.mission import Mission
from ..core.traffic import Track
from ..core.types import TRAJECTORY_COLUMNS, TrajectoryRow

COLUMNS = TRAJECTORY_COLUMNS
INDEX = {name: i for i, name in enumerate(COLUMNS)}

Row = TrajectoryRow
LIMIT_TOL = 1e-9  # how far outside the airframe's limits a flown value or a command may be and still be within


def write_csv(path: Path, rows: Iterable[Row]) -> None:
    """Write rows (:class:`~apf_mav.core.types.TrajectoryRow`) with a header; floats in full precision."""
    wp = INDEX["wp_index"]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        for row in rows:
            fh.write(",".join(str(int(x)) if i == wp else repr(float(x)) for i, x in enumerate(row)) + "\n")


def read_csv(path: Path) -> list[Row]:
    """Rows of a trajectory CSV (extra columns ignored)."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        where = [header.index(c) for c in COLUMNS]
        wp = INDEX["wp_index"]
        conv = [int if k == wp else float for k in range(len(COLUMNS))]
        return [TrajectoryRow(*(f(r[i]) for f, i in zip(conv, where))) for r in reader if r]


def summarize(
    rows: Sequence[Row],
    *,
    scenario_name: str,
    airframe: Airframe,
    gains: Gains,
    mission: Mission,
    obstacles: Sequence[Obstacle],
    min_clearance_m: float,
    min_speed_mps: float,
    speed_check_after_s: float,
    extra: dict[str, Any] | None = None,
    judge_flown_limits: bool = True,
    intruders: Sequence[Track] = (),
) -> dict[str, Any]:
    """The mission summary: waypoints, clearances, limits, speed range and the verdict.

    ``judge_flown_limits=False`` (a real autopilot flew: its roll may overshoot our command by a degree)
    judges only the commands against the limits; the flown ranges are reported all the same."""
    if not rows:
        raise ValueError("no trajectory rows to summarize")
    t = [r.t_s for r in rows]
    n = [r.north_m for r in rows]
    e = [r.east_m for r in rows]
    alt = [r.alt_m for r in rows]
    wpi = [int(r.wp_index) for r in rows]
    failures: list[str] = []

    waypoints = []
    for i, (wn, we, wd) in enumerate(mission.waypoints_ned):
        active = [k for k, w in enumerate(wpi) if w == i]
        reached_at = next((k for k, w in enumerate(wpi) if w > i), None)
        dists = [math.dist((n[k], e[k], alt[k]), (wn, we, alt_from_down(wd))) for k in active]
        closest = min(dists) if dists else math.inf
        entry = {
            "index": i,
            "north_m": wn,
            "east_m": we,
            "alt_m": alt_from_down(wd),
            "reached": reached_at is not None,
            "time_s": t[reached_at] if reached_at is not None else None,
            "closest_approach_m": closest if math.isfinite(closest) else None,
        }
        waypoints.append(entry)
        if reached_at is None:
            failures.append(f"waypoint {i} not reached (closest {closest:.1f} m)")

    obstacle_report = []
    for ob in obstacles:
        clear = [ob.surface(n[k], e[k], -alt[k])[0] for k in range(len(rows))]
        k_min = min(range(len(clear)), key=clear.__getitem__)
        obstacle_report.append(
            {"name": ob.name, "shape": ob.shape, "min_clearance_m": clear[k_min], "time_s": t[k_min]}
        )
        if clear[k_min] < min_clearance_m:
            failures.append(f"clearance to {ob.name or ob.shape} {clear[k_min]:.2f} m < {min_clearance_m} m")

    intruder_report = []
    for tr in intruders:  # separation in 3D from each scripted intruder, against its protected radius
        sep = [math.dist((n[k], e[k], -alt[k]), tr.at(t[k])) for k in range(len(rows))]
        k_min = min(range(len(sep)), key=sep.__getitem__)
        q = tr.at(t[k_min])
        intruder_report.append({"name": tr.ident, "min_separation_m": sep[k_min], "time_s": t[k_min],
                                "own_ned": [n[k_min], e[k_min], -alt[k_min]], "intruder_ned": list(q),
                                "protected_radius_m": tr.radius_m})  # fmt: skip
        if sep[k_min] < tr.radius_m:
            failures.append(f"separation from {tr.ident} {sep[k_min]:.2f} m < {tr.radius_m:g} m")

    path = sum(math.dist((n[k], e[k], alt[k]), (n[k + 1], e[k + 1], alt[k + 1])) for k in range(len(rows) - 1))
    speeds = [r.speed_mps for r in rows]
    late = [r.speed_mps for r in rows if r.t_s >= speed_check_after_s]
    min_late = min(late) if late else None
    if min_late is not None and min_late < min_speed_mps:
        failures.append(f"speed {min_late:.2f} m/s < {min_speed_mps} m/s after {speed_check_after_s} s")

    tol = LIMIT_TOL
    limits = {
        "bank_rad": _range(rows, "bank_rad"),
        "gamma_rad": _range(rows, "gamma_rad"),
        "thrust_n": _range(rows, "thrust_n"),
        "bank_cmd_rad": _range(rows, "bank_cmd_rad"),
        "gamma_cmd_rad": _range(rows, "gamma_cmd_rad"),
        "thrust_cmd_n": _range(rows, "thrust_cmd_n"),
    }
    bounds = {
        "bank": (airframe.bank_min_rad, airframe.bank_max_rad),
        "gamma": (airframe.gamma_min_rad, airframe.gamma_max_rad),
        "thrust": (airframe.thrust_min_n, airframe.thrust_max_n),
    }
    within = True
    for key, (lo, hi) in limits.items():
        if not judge_flown_limits and "_cmd_" not in key:
            continue
        blo, bhi = bounds[key.split("_")[0]]
        if lo < blo - tol or hi > bhi + tol:
            within = False
            failures.append(f"{key} range [{lo:.4g}, {hi:.4g}] outside [{blo:.4g}, {bhi:.4g}]")
    min_alt = min(alt)
    if min_alt < -1e-6:
        failures.append(f"below ground: altitude {min_alt:.2f} m")

    summary: dict[str, Any] = {
        "scenario": scenario_name,
        "success": not failures,
        "failures": failures,
        "flight_time_s": t[-1] - t[0],
        "path_length_m": path,
        "speed_mps": {"min": min(speeds), "max": max(speeds), "min_after_check": min_late},
        "min_speed_required_mps": min_speed_mps,
        "speed_check_after_s": speed_check_after_s,
        "min_alt_m": min_alt,
        "waypoints_reached": sum(1 for w in waypoints if w["reached"]),
        "waypoints": waypoints,
        "acceptance_radius_m": mission.acceptance_radius_m,
        "obstacles": obstacle_report,
        "intruders": intruder_report,
        "min_clearance_required_m": min_clearance_m,
        "limits": {k: {"min": lo, "max": hi} for k, (lo, hi) in limits.items()},
        "within_limits": within,
        "limits_judged": "commands and flown state" if judge_flown_limits else "commands",
        "airframe": airframe.to_dict(),
        "gains": gains.to_dict(),
        "steps": len(rows),
    }
    if extra:
        summary.update(extra)
    return summary


def _range(rows: Sequence[Row], column: str) -> tuple[float, float]:
    values = [getattr(r, column) for r in rows]
    return min(values), max(values)
