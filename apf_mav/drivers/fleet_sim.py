"""The offline fleet driver (issue 14): every vehicle of a fleet flown by its own guidance core in one process.

All vehicles step together at the fleet's control rate: at each step every vehicle's command is computed from
the true states at that moment (each vehicle sees the others as :class:`~apf_mav.core.traffic.Track` s --
position and ground velocity, no turn rate, which is what GLOBAL_POSITION_INT tells a bridge on a real link --
and the scripted intruders exactly), then every plant is advanced over the step. A vehicle whose mission is
complete leaves the airspace (as :mod:`apf_mav.formats.fleet_report` judges it); the run ends when every
mission is complete or at the duration. A fleet of one vehicle without intruders flies exactly ``apf-mav sim``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sitl_plant.dynamics import Dynamics, PlantState

from ..core.frames import velocity_ned
from ..core.guidance import Guidance
from ..core.traffic import Track
from ..core.types import GuidanceState
from ..formats.files import write_json
from ..formats.fleet import Fleet, FleetVehicle
from ..formats.fleet_report import fleet_summary
from ..formats.trajectory import Row, write_csv
from .sim import estimate_of, initial_plant_state, scenario_summary


@dataclass(frozen=True)
class FleetResult:
    fleet: Fleet
    rows: dict[str, list[Row]]  # by vehicle name
    summary: dict[str, Any]
    vehicle_summaries: dict[str, dict[str, Any]]


def vehicle_track(ident: str, t_s: float, s: PlantState, wind: tuple[float, float, float], radius_m: float) -> Track:
    """Another vehicle as the guidance sees it: its position and ground velocity at ``t_s``."""
    vn, ve, vd = velocity_ned(s.airspeed_mps, s.heading_rad, s.gamma_rad)
    return Track(ident, t_s, s.north_m, s.east_m, s.down_m, vn + wind[0], ve + wind[1], vd + wind[2], radius_m)


class _Flying:
    __slots__ = ("dyn", "guidance", "gs", "s", "pending", "rows", "n_wp", "name", "done")

    def __init__(self, v: FleetVehicle) -> None:
        sc = v.scenario
        self.name = v.name
        self.dyn = Dynamics(sc.airframe, sc.wind_ned_mps, sc.origin_alt_m)  # [atmosphere], as sim's
        self.guidance = Guidance(sc.airframe, sc.gains, sc.mission, sc.obstacles)
        self.gs: GuidanceState = self.guidance.initial_state()
        self.s = initial_plant_state(sc, self.dyn)
        self.pending = self.s  # the state at the end of this step, taken once every vehicle has its command
        self.rows: list[Row] = []
        self.n_wp = len(sc.mission)
        self.done = False


def fly_fleet(fleet: Fleet, *, see_traffic: bool = True) -> dict[str, list[Row]]:
    """Fly every vehicle of ``fleet``; the trajectory rows of each, by name. ``see_traffic=False`` flies every
    vehicle blind to the others and to the intruders (the benchmarks' baseline: what the encounter is without
    avoidance)."""
    flying = [_Flying(v) for v in fleet.vehicles]
    dt = 1.0 / fleet.control_rate_hz
    sub = fleet.vehicles[0].scenario.plant_substeps
    h = dt / sub
    wind = fleet.vehicles[0].scenario.wind_ned_mps
    radius = fleet.separation_m
    intruders = fleet.intruders
    steps = int(math.floor(fleet.duration_s * fleet.control_rate_hz + 1e-9))
    new = tuple.__new__
    cos = math.cos
    for k in range(steps + 1):
        t = k * dt
        active = [f for f in flying if not f.done]
        if not active:
            break
        scripted = [tr.moved_to(t) for tr in intruders] if see_traffic else []
        others = see_traffic and len(active) > 1
        tracks = [vehicle_track(f.name, t, f.s, wind, radius) for f in active] if others else []
        for i, f in enumerate(active):
            traffic = [tr for j, tr in enumerate(tracks) if j != i] + scripted
            est = estimate_of(f.dyn, t, f.s)
            cmd, f.gs = f.guidance.step(f.gs, est, traffic)
            n, e, d, psi, _, gam, phi, thr = f.s
            v = est[5]  # the airspeed judged against the limits: equivalent
            f.rows.append(new(Row, (t, n, e, -d, psi, v, gam, phi, thr, cos(gam) / cos(phi), cmd.gamma_rad,
                                    cmd.bank_rad, cmd.thrust_n, f.gs.wp_index, cmd.heading_rad, cmd.speed_mps,
                                    cmd.load_factor)))  # fmt: skip
            if f.gs.wp_index >= f.n_wp:
                f.done = True
                continue
            s = f.s
            for _ in range(sub):
                s = f.dyn.step(s, cmd.thrust_n, cmd.bank_rad, cmd.gamma_rad, h)
            f.pending = s
        for f in active:  # every command from the same moment: advance the plants only now
            if not f.done:
                f.s = f.pending
    return {f.name: f.rows for f in flying}


def summarize_fleet(fleet: Fleet, rows: dict[str, list[Row]], extra: dict[str, Any]) -> FleetResult:
    per = {v.name: scenario_summary(v.scenario, rows[v.name], {"system_id": v.system_id, **extra})
           for v in fleet.vehicles}  # fmt: skip
    summary = fleet_summary(fleet.name, per, rows, {v.name: v.system_id for v in fleet.vehicles}, fleet.separation_m,
                            fleet.intruders, extra)  # fmt: skip
    return FleetResult(fleet, rows, summary, per)


def run_fleet(fleet: Fleet, *, see_traffic: bool = True) -> FleetResult:
    return summarize_fleet(fleet, fly_fleet(fleet, see_traffic=see_traffic),
                           {"driver": "sim" if see_traffic else "sim, blind to traffic"})


def write_fleet_outputs(result: FleetResult, out_dir: Path) -> None:
    """``out_dir/summary.json`` (the fleet's) and ``out_dir/<vehicle>/trajectory.csv`` and ``summary.json``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, rows in result.rows.items():
        (out_dir / name).mkdir(exist_ok=True)
        write_csv(out_dir / name / "trajectory.csv", rows)
        write_json(out_dir / name / "summary.json", result.vehicle_summaries[name])
    write_json(out_dir / "summary.json", result.summary)
