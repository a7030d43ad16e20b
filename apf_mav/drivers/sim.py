"""The offline driver: the guidance core flying the plant's dynamics in one process.

Each control step (``Scenario.control_rate_hz``, 25 Hz by default, the bridge's rate)
reads the true state as the estimate, asks :class:`~apf_mav.core.guidance.Guidance` for a
command and holds it over ``plant_substeps`` RK4 steps of the plant. The run ends when
the last waypoint is reached or at ``duration_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sitl_plant.dynamics import Dynamics, PlantState

from ..core.airframe import Airframe
from ..core.frames import thrust_fraction, thrust_newtons
from ..core.guidance import Guidance
from ..core.types import GuidanceState, VehicleEstimate
from ..formats.files import write_json
from ..formats.scenario import Scenario
from ..formats.trajectory import Row, summarize, write_csv
from .engines import make_guidance


@dataclass(frozen=True)
class SimResult:
    scenario: Scenario
    rows: list[Row]
    summary: dict[str, Any]


_new = tuple.__new__  # the hot loops build their records without the NamedTuple constructors' Python frames


def estimate_of(dyn: Dynamics, t: float, s: PlantState) -> VehicleEstimate:
    """The true state ``s`` at ``t`` as the guidance's estimate: PlantState's first seven fields are the estimate's
    (tests/test_sim.py), its airspeed the equivalent one an autopilot reports, with the factor to the true one (1
    in the paper's constant density)."""
    if dyn.origin_alt_m is None:
        return _new(VehicleEstimate, (t, *s[:7], 1.0))
    root = math.sqrt(dyn.sigma(s[2]))
    return _new(VehicleEstimate, (t, *s[:4], s[4] * root, s[5], s[6], 1.0 / root))


def initial_plant_state(sc: Scenario, dyn: Dynamics) -> PlantState:
    s = sc.start
    af = dyn.airframe
    v = dyn.true_airspeed_mps(s.airspeed_mps, s.down_m)  # the start's speed is equivalent (as reported)
    thrust = s.thrust_n if s.thrust_n is not None else dyn.trim_thrust_n(v, s.gamma_rad, s.bank_rad, s.down_m)
    thrust = min(max(thrust, af.thrust_min_n), af.thrust_max_n)
    return PlantState(s.north_m, s.east_m, s.down_m, s.heading_rad, v, s.gamma_rad, s.bank_rad, thrust)


def fly(sc: Scenario, plant_airframe: Airframe | None = None, *,
        resume: tuple[int, PlantState, GuidanceState] | None = None,
        guidance: str | Guidance = "python") -> list[Row]:  # fmt: skip
    """Fly the scenario; the trajectory rows (see :data:`apf_mav.formats.trajectory.COLUMNS`).

    ``plant_airframe``: the aircraft as it really is, when the guidance's profile (``sc.airframe``) is wrong
    about it: its dynamics fly, and a thrust command is the throttle fraction of the profile's maximum thrust,
    which makes that fraction of the plant's (as over MAVLink). ``resume``: (control step, plant state, guidance
    state) to fly on from, instead of the start (the batch engine hands its last few flights on so); the rows from
    that step on. ``guidance``: the engine that flies (:mod:`apf_mav.drivers.engines`; python or compiled), or the
    guidance itself, made for ``sc``."""
    dyn = Dynamics(plant_airframe or sc.airframe, sc.wind_ned_mps, sc.origin_alt_m)
    core = (make_guidance(guidance, sc.airframe, sc.gains, sc.mission, sc.obstacles)[0] if isinstance(guidance, str)
            else guidance)  # fmt: skip
    k0, s, gs = resume if resume is not None else (0, initial_plant_state(sc, dyn), core.initial_state())
    profile_max, plant_max = sc.airframe.thrust_max_n, dyn.airframe.thrust_max_n
    dt = 1.0 / sc.control_rate_hz
    sub = sc.plant_substeps
    h = dt / sub
    n_wp = len(sc.mission)
    steps = int(math.floor(sc.duration_s * sc.control_rate_hz + 1e-9))
    rows: list[Row] = []
    append = rows.append
    cos = math.cos
    step = dyn.step
    intruders = sc.intruders
    new = _new
    for k in range(k0, steps + 1):
        t = k * dt
        traffic = [tr.moved_to(t) for tr in intruders] if intruders else ()  # scripted intruders, known exactly
        est = estimate_of(dyn, t, s)
        cmd, gs = core.step(gs, est, traffic)
        n, e, d, psi, _, gam, phi, thr = s
        v = est[5]  # the airspeed judged against the limits: equivalent
        append(new(Row, (t, n, e, -d, psi, v, gam, phi, thr, cos(gam) / cos(phi), cmd.gamma_rad, cmd.bank_rad,
                         cmd.thrust_n, gs.wp_index, cmd.heading_rad, cmd.speed_mps, cmd.load_factor)))  # fmt: skip
        if gs.wp_index >= n_wp:
            break
        thrust = (cmd.thrust_n if plant_airframe is None
                  else thrust_newtons(thrust_fraction(cmd.thrust_n, profile_max), plant_max))  # as over MAVLink
        for _ in range(sub):
            s = step(s, thrust, cmd.bank_rad, cmd.gamma_rad, h)
    return rows


def scenario_summary(sc: Scenario, rows: list[Row], extra: dict[str, Any], *,
                     judge_flown_limits: bool = True) -> dict[str, Any]:  # fmt: skip
    """The summary of a flight of ``sc`` (any driver), judged by the scenario's success criteria."""
    su = sc.success
    return summarize(
        rows,
        scenario_name=sc.name,
        airframe=sc.airframe,
        gains=sc.gains,
        mission=sc.mission,
        obstacles=sc.obstacles,
        intruders=sc.intruders,
        min_clearance_m=su.min_clearance_m,
        min_speed_mps=su.min_speed_mps if su.min_speed_mps is not None else sc.airframe.speed_min_mps,
        speed_check_after_s=su.speed_check_after_s,
        extra={
            "control_rate_hz": sc.control_rate_hz,
            "wind_ned_mps": list(sc.wind_ned_mps),
            "load_factor_model": "coordinated: n = cos(gamma) / cos(bank)",
            **extra,
        },
        judge_flown_limits=judge_flown_limits,
    )


def run(sc: Scenario, guidance: str = "python") -> SimResult:
    """Fly ``sc`` with the ``guidance`` engine (:mod:`apf_mav.drivers.engines`): its rows and summary (which names the
    engine that flew, and ``guidance_note``: why the Python one did where the compiled one was asked for)."""
    g, why = make_guidance(guidance, sc.airframe, sc.gains, sc.mission, sc.obstacles)
    rows = fly(sc, guidance=g)
    extra: dict[str, Any] = {"driver": "sim", "plant_substeps": sc.plant_substeps, "guidance": g.engine}
    if why is not None:
        extra["guidance_note"] = why
    return SimResult(sc, rows, scenario_summary(sc, rows, extra))


def write_outputs(result: SimResult, out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "trajectory.csv", result.rows)
    write_json(out_dir / "summary.json", result.summary)
