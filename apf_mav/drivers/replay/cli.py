"""``apf-mav replay``: its options, the run, and the re-fly (a closed-loop flight from the logged start)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from ...errors import InputError
from ...formats.resolve import check_acceptance_radius
from ...formats.tlog import log_format
from ...mavlink.messages import MAV_COMP_ID_ONBOARD_COMPUTER
from ...options import add_guidance_options
from . import replay
from .outputs import plot, print_report, write_outputs
from .setup import ReplayOptions, ReplayResult


def add_replay_parser(subparsers: Any) -> None:
    """``apf-mav replay``: add the subcommand to an argparse sub-parser set (``cmd_replay`` runs it)."""
    p = subparsers.add_parser(
        "replay",
        help="replay a flight log (.tlog, DataFlash .bin) through the guidance core, open loop",
        description="Rebuild the vehicle state from a flight log, run the guidance over it and write "
        "replay.csv (state, apf-mav's command, the log's command) and summary.json.",
    )
    p.add_argument("log", type=Path, metavar="LOG",
                   help="a MAVLink telemetry log (.tlog), an ArduPilot DataFlash .bin or a PX4 ULog .ulg")
    p.add_argument("--mission", default=None, metavar="FILE|log",
                   help="'log' (the mission in the log), a .plan / .waypoints file, a scenario TOML or built-in "
                   "scenario name (default: the log's mission if it has one)")  # fmt: skip
    p.add_argument("--obstacles", default=None, metavar="FILE",
                   help="obstacles TOML, GeoJSON, a .plan's geoFence, or 'log' (the log's fence; the default with the "
                   "log's mission)")  # fmt: skip
    p.add_argument("--airframe", default=None, metavar="FILE", help="airframe TOML file (default aerosonde)")
    add_guidance_options(p, replay=True)  # --gains FILE (a 'what if'), --acceptance-radius M, --guidance
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output directory (default runs/replay-LOG)")
    p.add_argument("--plot", action="store_true", help="also write the paper's figures with the logged commands")
    p.add_argument("--refly", action="store_true",
                   help="also fly the mission again, closed loop, from the logged start state (DIR/refly)")  # fmt: skip
    p.add_argument("--refly-duration", type=float, default=None, metavar="S",
                   help="re-fly time limit (default twice the logged time, at least 60 s)")  # fmt: skip
    p.add_argument("--steps", choices=("auto", "commands", "positions"), default="auto",
                   help="step at our logged SET_ATTITUDE_TARGETs (commands) or on position messages; "
                   "auto: commands when the log has ours")  # fmt: skip
    p.add_argument(
        "--no-estimator",
        dest="estimator",
        action="store_false",
        help="feed the guidance the raw telemetry, not the Kalman filter's estimate (as flown with it)",
    )
    p.add_argument("--rate", type=float, default=25.0, metavar="HZ",
                   help="most steps per vehicle second on position messages (default 25, the bridge's)")  # fmt: skip
    p.add_argument("--compid", type=int, default=MAV_COMP_ID_ONBOARD_COMPUTER,
                   help="our component id in the log (default 191)")  # fmt: skip
    p.add_argument("--vehicle", type=int, default=None, metavar="N",
                   help="replay vehicle N of a fleet's log (default: each vehicle our bridge commanded, into "
                   "DIR/vehicle-N, when there are several)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--alt-offset", type=float, default=0.0, metavar="M",
                   help="raise a scenario --mission by M metres, as apf-mav sitl --ardupilot/--px4 flew it (35)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


def cmd_replay(args: argparse.Namespace) -> int:
    """Run ``apf-mav replay``: exit 0; a log or option that is wrong raises InputError (one line, exit 2)."""
    if args.refly_duration is not None and not (math.isfinite(args.refly_duration) and args.refly_duration > 0):
        raise InputError("--refly-duration", f"must be a positive number of seconds, got {args.refly_duration!r}")
    check_acceptance_radius(args.acceptance_radius)
    if args.vehicle is not None and not 1 <= args.vehicle <= 255:
        raise InputError("--vehicle", f"must be a system id 1..255, got {args.vehicle}")
    opts = ReplayOptions(log=args.log, mission=args.mission, obstacles=args.obstacles, airframe=args.airframe,
                         gains=args.gains, acceptance_radius_m=args.acceptance_radius, compid=args.compid,
                         rate_hz=args.rate, steps=args.steps, estimator=args.estimator,
                         progress=False if args.no_progress or args.quiet else None, vehicle=args.vehicle,
                         alt_offset_m=args.alt_offset, guidance=args.guidance)  # fmt: skip
    out_dir = args.out if args.out is not None else Path("runs") / f"replay-{args.log.stem}"
    if args.vehicle is None and log_format(args.log) == "tlog":
        from .tlog import own_systems

        fleet = own_systems(args.log, args.compid)
        if len(fleet) > 1:  # one bridge flew several vehicles: each replayed with the traffic it heard
            for k in fleet:
                sub = argparse.Namespace(**{**vars(args), "vehicle": k, "out": out_dir / f"vehicle-{k}"})
                cmd_replay(sub)
            return 0
    result = replay(opts)
    write_outputs(result, out_dir)
    if args.plot:
        plot(result, out_dir)
    flown = None
    if args.refly:
        flown = refly(result, out_dir / "refly", args.refly_duration)
        if args.plot:
            from ...plots import plot_trajectory

            sc = flown.scenario
            plot_trajectory(flown.rows, out_dir / "refly", airframe=sc.airframe, mission=sc.mission,
                            obstacles=sc.obstacles, title=sc.name)  # fmt: skip
    if not args.quiet:
        print_report(result, out_dir, flown)
    return 0


def refly(result: ReplayResult, out_dir: Path, duration_s: float | None = None) -> Any:
    """Fly the logged mission again, closed loop, from the first replayed state, into ``out_dir``.

    The flight is ``apf-mav sitl --lockstep``: the bundled plant as a subprocess, started level at
    the logged position, heading and speed, flown over MAVLink by the live bridge with the guidance
    replay used (so ``--gains`` / ``--obstacles`` give the "what if"). Writes what ``apf-mav sitl``
    writes; returns an :class:`apf_mav.drivers.sim.SimResult` of the flight.
    """
    from ...formats.scenario import Scenario, StartState
    from ..sim import SimResult
    from ..sitl import run_sitl

    g = result.setup.guidance
    if g is None:
        raise InputError("--refly", "needs a mission: give --mission FILE (or a log with its mission)")
    s = result.start
    assert s is not None
    af = result.setup.airframe
    speed = min(max(s.airspeed_mps, af.speed_min_mps), af.speed_max_mps)
    start = StartState(s.north_m, s.east_m, s.down_m, s.heading_rad, speed)  # the plant starts level
    logged = result.summary["duration_s"]
    duration = duration_s if duration_s is not None else max(60.0, 2.0 * logged)
    sc = Scenario(name=f"refly-{Path(result.summary['log']).stem}", airframe=af, gains=g.gains, mission=g.mission,
                  obstacles=g.obstacles, start=start, duration_s=duration, control_rate_hz=25.0)  # fmt: skip
    flown = run_sitl(sc, out_dir, lockstep=True, status=False)
    return SimResult(sc, flown.rows, flown.summary)


