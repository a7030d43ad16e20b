"""Replay's outputs: the rows (``replay.csv``), the comparison with the log, the summary, the figures."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from ...core.airframe import Airframe, gamma_from_pitch, pitch_from_gamma
from ...core.frames import alt_from_down, thrust_fraction, wrap_pi
from ...core.mission import Mission
from ...core.types import Command, GuidanceState, TrajectoryRow, VehicleEstimate
from ...formats.files import write_json
from .setup import GuidanceSetup, ReplayOptions, ReplayResult


class ReplayRow(NamedTuple):
    """One replayed step: the state, apf-mav's command (None without a mission), the log's command."""

    t_s: float
    north_m: float
    east_m: float
    alt_m: float
    heading_rad: float
    speed_mps: float
    gamma_rad: float
    bank_rad: float
    bank_cmd_rad: float | None
    gamma_cmd_rad: float | None
    thrust_cmd: float | None  # 0..1, as SET_ATTITUDE_TARGET carries it
    pitch_cmd_rad: float | None
    heading_cmd_rad: float | None
    speed_cmd_mps: float | None
    wp_index: int | None
    log_bank_cmd_rad: float | None
    log_pitch_cmd_rad: float | None
    log_thrust_cmd: float | None
    log_cmd_source: str  # SET_ATTITUDE_TARGET, ATTITUDE_TARGET, NAV_CONTROLLER_OUTPUT(+VFR_HUD), CTUN or ""
    mode: str


COLUMNS: tuple[str, ...] = ReplayRow._fields
LogCommand = tuple[float | None, float | None, float | None, str]  # roll, pitch, thrust 0..1, source
NO_LOG_COMMAND: LogCommand = (None, None, None, "")


class Diffs:
    """Differences between apf-mav's command and the log's, per axis."""

    def __init__(self) -> None:
        self.sq = {"bank_rad": 0.0, "pitch_rad": 0.0, "thrust": 0.0}
        self.mx = {"bank_rad": 0.0, "pitch_rad": 0.0, "thrust": 0.0}
        self.counts = {"bank_rad": 0, "pitch_rad": 0, "thrust": 0}

    def add(self, key: str, ours: float | None, theirs: float | None) -> None:
        if ours is None or theirs is None:
            return
        d = abs(wrap_pi(ours - theirs)) if key != "thrust" else abs(ours - theirs)
        self.counts[key] += 1
        self.sq[key] += d * d
        self.mx[key] = max(self.mx[key], d)

    def add_row(self, row: ReplayRow) -> None:
        self.add("bank_rad", row.bank_cmd_rad, row.log_bank_cmd_rad)
        self.add("pitch_rad", row.pitch_cmd_rad, row.log_pitch_cmd_rad)
        self.add("thrust", row.thrust_cmd, row.log_thrust_cmd)

    def report(self) -> dict[str, Any]:
        return {
            k: {"compared": self.counts[k], "max_abs_diff": self.mx[k] if self.counts[k] else None,
                "rms_diff": math.sqrt(self.sq[k] / self.counts[k]) if self.counts[k] else None}
            for k in self.sq
        }  # fmt: skip


def make_row(est: VehicleEstimate, cmd: Command | None, gs: GuidanceState | None, airframe: Airframe,
             log_cmd: LogCommand, mode: str) -> ReplayRow:  # fmt: skip
    """The row of one step (the command's pitch and thrust as they are sent: :mod:`apf_mav.mavlink.setpoints`)."""
    if cmd is None:
        ours: tuple[Any, ...] = (None,) * 7
    else:
        pitch = pitch_from_gamma(airframe, cmd.gamma_rad, est.airspeed_mps, cmd.load_factor)
        ours = (cmd.bank_rad, cmd.gamma_rad, thrust_fraction(cmd.thrust_n, airframe.thrust_max_n), pitch,
                cmd.heading_rad, cmd.speed_mps, gs.wp_index if gs is not None else None)  # fmt: skip
    return ReplayRow(est.t_s, est.north_m, est.east_m, alt_from_down(est.down_m), est.heading_rad, est.airspeed_mps,
                     est.gamma_rad, est.bank_rad, *ours, *log_cmd, mode)  # fmt: skip


def origin_report(origin: tuple[float, float, float] | None, source: str) -> dict[str, Any]:
    if origin is None:
        return {"source": source}
    return {"lat_deg": origin[0], "lon_deg": origin[1], "alt_m": origin[2], "source": source}


def summarize(opts: ReplayOptions, fmt: str, stats: Any, rows: list[ReplayRow], wall_s: float,
              modes: list[dict[str, Any]], gsetup: GuidanceSetup, diffs: Diffs) -> dict[str, Any]:  # fmt: skip
    """``summary.json`` of a replay (the engines add what is theirs: origin, autopilot, steps_from, commands)."""
    t0, t1 = rows[0].t_s, rows[-1].t_s
    span = None
    if stats.first_unix_s is not None and stats.last_unix_s is not None:
        span = stats.last_unix_s - stats.first_unix_s
    wp = [r.wp_index for r in rows if r.wp_index is not None]
    sources: dict[str, int] = {}
    for r in rows:
        s = r.log_cmd_source or "none"
        sources[s] = sources.get(s, 0) + 1
    commands = diffs.report()
    commands["log_command_sources"] = sources
    mission = gsetup.mission
    return {
        "log": str(opts.log),
        "format": fmt,
        "duration_s": t1 - t0,
        "log_time_span_s": span,
        "vehicle_time_s": {"first": t0, "last": t1},
        "modes_seen": modes,
        "message_counts": stats.message_counts(),
        "messages_total": stats.records,
        "messages_decoded": stats.decoded,
        "skipped": stats.skipped(),
        "replay_wall_s": wall_s,
        "messages_per_s": stats.records / wall_s if wall_s > 0 else None,
        "steps": len(rows),
        "mission": {
            "source": gsetup.mission_source,
            "waypoints": len(mission) if mission is not None else 0,
            "waypoints_ned": [list(w) for w in mission.waypoints_ned] if mission is not None else [],
            "acceptance_radius_m": mission.acceptance_radius_m if mission is not None else None,
            "waypoints_reached_in_replay": max(wp) if wp else None,
        },
        "obstacles": [{"name": o.name, "shape": o.shape} for o in gsetup.obstacles],
        "airframe": gsetup.airframe.name,
        "gains": gsetup.gains.to_dict(),
        "guidance": gsetup.guidance.engine if gsetup.guidance is not None else None,  # apf_mav.drivers.engines
        "commands": commands,
        "notes": list(gsetup.notes),
    }


def write_csv(path: Path, rows: Sequence[ReplayRow]) -> None:
    """``replay.csv``: :data:`COLUMNS`, floats in full precision, empty where there is no value."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")  # floats as repr (round-trip), None as empty
        w.writerow(COLUMNS)
        w.writerows(rows)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def write_outputs(result: ReplayResult, out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "replay.csv", result.rows)
    write_json(out_dir / "summary.json", result.summary)


def _num(v: float | None) -> float:
    return math.nan if v is None else float(v)


def trajectory_rows(result: ReplayResult) -> list[TrajectoryRow]:
    """The replay as :class:`~apf_mav.core.types.TrajectoryRow` (NaN where a value is missing), for the plots."""
    tmax = result.setup.airframe.thrust_max_n
    return [TrajectoryRow(r.t_s, r.north_m, r.east_m, r.alt_m, r.heading_rad, r.speed_mps, r.gamma_rad, r.bank_rad,
                          _num(r.log_thrust_cmd) * tmax, math.cos(r.gamma_rad) / math.cos(r.bank_rad),
                          _num(r.gamma_cmd_rad), _num(r.bank_cmd_rad), _num(r.thrust_cmd) * tmax,
                          -1 if r.wp_index is None else int(r.wp_index), _num(r.heading_cmd_rad),
                          _num(r.speed_cmd_mps), math.nan)
            for r in result.rows]  # fmt: skip


def plot(result: ReplayResult, out_dir: Path) -> list[Path]:
    """The paper's figures of the replay, the logged commands overlaid (the logged pitch as a flight-path angle)."""
    from ...plots import plot_trajectory

    af = result.setup.airframe
    rows = result.rows
    overlays = {
        "bank_cmd_rad": [(r.t_s, r.log_bank_cmd_rad) for r in rows if r.log_bank_cmd_rad is not None],
        "gamma_cmd_rad": [(r.t_s, gamma_from_pitch(af, r.log_pitch_cmd_rad, r.speed_mps)) for r in rows
                          if r.log_pitch_cmd_rad is not None],
        "thrust_cmd_n": [(r.t_s, r.log_thrust_cmd * af.thrust_max_n) for r in rows if r.log_thrust_cmd is not None],
    }  # fmt: skip
    mission = result.setup.mission
    if mission is None:  # the figures want waypoints: the replayed path's end points stand in
        mission = Mission(tuple((r.north_m, r.east_m, -r.alt_m) for r in (rows[0], rows[-1])), 1.0)
    return plot_trajectory(trajectory_rows(result), out_dir, airframe=af, mission=mission,
                           obstacles=result.setup.obstacles, title=f"replay of {Path(result.summary['log']).name}",
                           overlays=overlays)  # fmt: skip


def print_report(result: ReplayResult, out_dir: Path, flown: Any) -> None:
    """The lines ``apf-mav replay`` prints (stdout)."""
    s = result.summary
    sk = s["skipped"]
    damage = ""
    if sk["bytes_skipped"] or sk["crc_errors"] or sk["truncated_tail"]:
        damage = (f"; skipped {sk['bytes_skipped']} damaged bytes ({sk['resyncs']} resyncs), {sk['crc_errors']} bad "
                  f"CRCs{', truncated at the end' if sk['truncated_tail'] else ''}")  # fmt: skip
    print(f"{Path(s['log']).name}: {s['format']}, {s['messages_total']} messages, {s['duration_s']:.1f} s of flight, "
          f"modes {', '.join(dict.fromkeys(m['mode'] for m in s['modes_seen'])) or '-'}{damage}")  # fmt: skip
    print(f"  {s['steps']} steps from {s['steps_from']}; mission: {s['mission']['source']}")
    c = s["commands"]
    if "exact_float32" in c:
        e, a = c["exact_float32"], c["time_aligned"]
        g = c["across_gaps"]  # written with exact_float32 (tlog.py)
        print(f"  replayed = flown (float32): {e['matches']}/{e['of']} commands; time-aligned {a['matches']}/{a['of']}"
              f"; predicted across telemetry gaps {g['matches']}/{g['of']}")
    for key, label, scale, unit in (("bank_rad", "bank", 180 / math.pi, "deg"), ("pitch_rad", "pitch", 180 / math.pi,
                                    "deg"), ("thrust", "thrust", 1.0, "")):  # fmt: skip
        d = c[key]
        if d["compared"]:
            print(f"  {label} vs log: max |diff| {d['max_abs_diff'] * scale:.3g}{unit}, rms {d['rms_diff'] * scale:.3g}"
                  f"{unit} over {d['compared']} steps")  # fmt: skip
    for note in s["notes"]:
        print(f"  note: {note}")
    if flown is not None:
        fs = flown.summary
        print(f"  re-fly: {'SUCCESS' if fs['success'] else 'FAILED'} in {fs['flight_time_s']:.1f} s, "
              f"{fs['waypoints_reached']}/{len(fs['waypoints'])} waypoints (in {out_dir / 'refly'})")  # fmt: skip
    mps = s["messages_per_s"]
    print(f"  {mps:,.0f} messages/s ({s['replay_wall_s']:.2f} s); wrote {out_dir}")
