"""The ``apf-mav`` command line.

Exit status: 0 success, 1 mission failed, 2 bad input (one line on stderr, no traceback).
Heavy modules (matplotlib, filterpy/scipy, pymavlink) are imported only by the
subcommands that use them, so ``apf-mav --help`` starts fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from . import __version__
from .errors import InputError, LinkFailure
from .options import FAULT_FLAGS, add_guidance_options, one_aircraft_guidance, warn_feasibility


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="apf-mav",
        description="Artificial Potential Field guidance for fixed-wing UAVs (offline simulation and MAVLink).",
    )
    p.add_argument("--version", action="version", version=f"apf-mav {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser(
        "sim",
        help="fly a scenario offline (guidance + the paper's plant in one process)",
        description="Fly a scenario offline and write trajectory.csv and summary.json.",
    )
    sim.add_argument("scenario", metavar="SCENARIO", help="a built-in name (paper-figure8, paper-figure8-hemisphere, "
                     "arduplane-figure8, traffic-head-on, traffic-crossing; fleets: fleet-swap-4, fleet-figure8-3) or "
                     "a scenario or fleet TOML file")  # fmt: skip
    sim.add_argument("--out", type=Path, default=None, metavar="DIR",
                     help="output directory (default: runs/<scenario name>)")  # fmt: skip
    sim.add_argument("--airframe", default=None, metavar="FILE", help="airframe TOML file (or built-in name)")
    sim.add_argument("--plot", action="store_true", help="also write the paper's figures as PNG (needs matplotlib)")
    add_guidance_options(sim)
    sim.add_argument("--quiet", action="store_true", help="print nothing but errors")

    fly = sub.add_parser(
        "fly",
        help="fly a mission on a MAVLink autopilot (ArduPlane GUIDED, PX4 OFFBOARD)",
        description="Connect to an autopilot and fly the APF guidance through SET_ATTITUDE_TARGET with thrust.",
    )
    fly.add_argument(
        "--connect",
        required=True,
        metavar="URL",
        help="pymavlink connection: udpin:0.0.0.0:14550, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyUSB0,57600",
    )
    fly.add_argument(
        "--mission",
        required=True,
        metavar="FILE",
        help="QGC .plan, QGC WPL 110 .waypoints, a scenario TOML or built-in scenario name, or 'vehicle'",
    )
    fly.add_argument("--obstacles", default=None, metavar="FILE",
                     help="obstacles TOML, GeoJSON, a .plan's geoFence, or 'vehicle' (its fence); default: a .plan "
                     "mission's own geoFence, a scenario's obstacles")  # fmt: skip
    fly.add_argument("--upload", action="store_true",
                     help="put --mission and --obstacles on the vehicle (mission and fence) and fly what it holds")
    fly.add_argument("--airframe", default=None, metavar="FILE", help="airframe TOML file (default aerosonde)")
    fly.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default=None,
        help="autopilot conventions (default: from the vehicle's heartbeat)",
    )
    fly.add_argument("--engage", action="store_true", help="switch to GUIDED/OFFBOARD instead of waiting for the pilot")
    fly.add_argument("--resume", action="store_true", help="after a pilot takeover, resume when GUIDED returns")
    fly.add_argument("--rate", type=float, default=25.0, metavar="HZ", help="command rate (default 25)")
    fly.add_argument(
        "--on-exit",
        default="loiter",
        choices=("loiter", "rtl", "LOITER", "RTL"),
        help="mode to leave the vehicle in at the end, on Ctrl-C or on a failure (default loiter)",
    )
    fly.add_argument(
        "--tlog",
        type=Path,
        default=None,
        metavar="FILE",
        help="telemetry log of the session (default: apf-mav-YYYYmmdd-HHMMSS.tlog here)",
    )
    fly.add_argument("--sysid", type=int, default=None, help="our system id (default: the vehicle's)")
    fly.add_argument("--compid", type=int, default=191, help="our component id (default 191, onboard computer)")
    fly.add_argument("--wait-s", type=float, default=30.0, help="how long to wait for the vehicle and its position")
    fly.add_argument("--max-flight-s", type=float, default=None, help="give up (on-exit mode) after this long")
    fly.add_argument(
        "--telemetry-timeout",
        type=float,
        default=2.0,
        metavar="S",
        help="failsafe when the position is older than this (default 2 s)",
    )
    fly.add_argument(
        "--heartbeat-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="failsafe when the vehicle's heartbeat is older than this (default 5 s)",
    )
    fly.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: 32 raw bytes, 64 hex digits or a passphrase (SHA-256)",
    )
    fly.add_argument(
        "--target-system",
        default=None,
        metavar="N[,M...]",
        help="follow only this vehicle (default: the first vehicle heartbeat); several: fly each through the one "
        "link, each its [[vehicle]] of a fleet --mission",
    )
    fly.add_argument("--fleet", action="store_true",
                     help="every other system's GLOBAL_POSITION_INT on the link is traffic to keep clear of (ADS-B "
                     "always is); on with several --target-system")  # fmt: skip
    fly.add_argument("--separation", type=float, default=None, metavar="M",
                     help="the protected radius kept from other aircraft (default 15 m; a fleet's own)")  # fmt: skip
    fly.add_argument(
        "--atmosphere",
        choices=("isa", "constant"),
        default="isa",
        help="isa (default): VFR_HUD's airspeed is equivalent, as ArduPilot and PX4 report it, and the true airspeed "
        "comes from the ISA's density at the altitude; constant: it is the true airspeed (sitl-plant --atmosphere "
        "constant, the paper's density)",
    )
    fly.add_argument(
        "--no-estimator",
        dest="estimator",
        action="store_false",
        help="feed the guidance the raw telemetry instead of the Kalman filter's estimate",
    )
    add_guidance_options(fly)
    fly.add_argument("--quiet", action="store_true", help="no status lines")

    sitl = sub.add_parser(
        "sitl",
        help="fly a scenario through MAVLink against the bundled SITL plant or ArduPlane SITL (one command)",
        description="Start sitl-plant (or, with --ardupilot, the real ArduPlane firmware as SITL) on a free loopback "
        "port, fly the scenario with the live bridge, stop both, and write trajectory.csv, summary.json, flight.tlog "
        "(and the figures with --plot).",
    )
    sitl.add_argument("scenario", metavar="SCENARIO", help="a built-in name or a scenario TOML file")
    pace = sitl.add_mutually_exclusive_group()
    pace.add_argument(
        "--lockstep",
        action="store_true",
        help="simulated time advances as the bridge answers: fast and reproducible (the default)",
    )
    pace.add_argument("--speedup", type=float, default=None, metavar="N",
                      help="run unsynchronised, N x real time (--ardupilot: its --speedup, default 1)")  # fmt: skip
    sitl.add_argument(
        "--out", type=Path, default=None, metavar="DIR", help="output directory (default runs/<name>-sitl)"
    )
    real = sitl.add_argument_group("the real firmware")
    real.add_argument("--ardupilot", default=None, metavar="PATH",
                      help="fly ArduPlane SITL (the arduplane binary; --model plane) instead of sitl-plant: it takes "
                      "off in TAKEOFF mode, the bridge engages GUIDED above the take-off altitude")  # fmt: skip
    real.add_argument("--px4", default=None, metavar="PATH",
                      help="fly PX4 SITL with its SIH airplane (build/px4_sitl_default/bin/px4) instead of sitl-plant: "
                      "it takes off in AUTO.TAKEOFF, the bridge engages OFFBOARD during the climb")  # fmt: skip
    real.add_argument("--alt-offset", type=float, default=None, metavar="M",
                      help="with --ardupilot or --px4: fly the scenario this much higher (default 100 m; PX4 35 m)")
    sitl.add_argument("--airframe", default=None, metavar="FILE", help="airframe TOML file (or built-in name)")
    sitl.add_argument("--plant-airframe", default=None, metavar="FILE",
                      help="the aircraft the bundled plant flies, when the guidance's profile is wrong about it "
                      "(default: the profile)")  # fmt: skip
    sitl.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="the plant's wire conventions (default ardupilot)",
    )
    sitl.add_argument("--plot", action="store_true", help="also write the paper's figures as PNG (needs matplotlib)")
    sitl.add_argument("--bridges", choices=("one", "process"), default="one",
                      help="a fleet: one bridge process for every vehicle (default) or one per vehicle, as one "
                      "companion computer per aircraft flies it")  # fmt: skip
    sitl.add_argument("--resume", action="store_true", help="fly on after a link failsafe once the link is back")
    sitl.add_argument("--signing-key", default=None, metavar="FILE", help="sign the link at both ends (MAVLink 2)")
    add_guidance_options(sitl)
    faults = sitl.add_argument_group("fault injection (passed to sitl-plant; see sitl-plant --help)")
    faults.add_argument("--loss", default=None, metavar="P", help="drop this fraction of datagrams each way")
    faults.add_argument("--latency-ms", default=None, metavar="L", help="delay every datagram each way")
    faults.add_argument("--jitter-ms", default=None, metavar="J", help="+- this much on the latency")
    faults.add_argument("--gps-glitch", default=None, metavar="T,DN,DE,DURATION", help="a position jump")
    faults.add_argument("--blackout", default=None, metavar="T,DURATION", help="no datagram either way")
    faults.add_argument("--seed", default=None, metavar="N", help="the faults' random seed")
    sitl.add_argument("--quiet", action="store_true", help="print nothing but errors")

    ident = sub.add_parser(
        "identify",
        help="fit an airframe profile to a flight log (drag polar, full thrust, roll and flight-path lags)",
        description="Fit the point-mass model to the guided flight of a log and write an airframe TOML "
        "(the base profile with what the log tells) and a report of each value's standard error.",
    )
    ident.add_argument("log", type=Path, metavar="LOG", help="an apf-mav tlog (fly, sitl: our commands and the "
                       "vehicle's telemetry), a DataFlash .bin (GUIDED) or a PX4 ULog (OFFBOARD)")  # fmt: skip
    ident.add_argument("--out", type=Path, required=True, metavar="FILE", help="the airframe TOML to write")
    ident.add_argument("--base", default="aerosonde", metavar="NAME|FILE",
                       help="the profile the fit starts from: its mass, wing area, limits and thrust lag (default "
                       "aerosonde)")  # fmt: skip
    ident.add_argument("--quiet", action="store_true", help="print nothing but errors")

    from .drivers.replay.cli import add_replay_parser  # light: replay imports its heavy modules only when it runs

    add_replay_parser(sub)
    from .sweep import add_sweep_parser

    add_sweep_parser(sub)
    return p


def _print_summary(summary: dict, out_dir: Path) -> None:  # type: ignore[type-arg]
    verdict = "SUCCESS" if summary["success"] else "FAILED"
    print(f"{summary['scenario']}: {verdict} in {summary['flight_time_s']:.1f} s, "
          f"path {summary['path_length_m']:.0f} m, "
          f"{summary['waypoints_reached']}/{len(summary['waypoints'])} waypoints")  # fmt: skip
    for w in summary["waypoints"]:
        closest = w["closest_approach_m"]
        when = f"t={w['time_s']:.1f} s" if w["time_s"] is not None else "not reached"
        miss = f"{closest:.2f} m" if closest is not None else "-"
        print(
            f"  wp {w['index'] + 1} ({w['north_m']:.0f}, {w['east_m']:.0f}, {w['alt_m']:.0f}): {when}, closest {miss}"
        )
    for o in summary["obstacles"]:
        print(f"  {o['name']}: min clearance {o['min_clearance_m']:.2f} m at t={o['time_s']:.1f} s")
    for i in summary.get("intruders", []):
        print(f"  intruder {i['name']}: min separation {i['min_separation_m']:.2f} m at t={i['time_s']:.1f} s "
              f"(protected {i['protected_radius_m']:g} m)")  # fmt: skip
    sp = summary["speed_mps"]
    print(f"  speed {sp['min']:.2f}..{sp['max']:.2f} m/s, min altitude {summary['min_alt_m']:.2f} m")
    for f in summary["failures"]:
        print(f"  failure: {f}")
    print(f"  wrote {out_dir}")


def _cmd_sim(args: argparse.Namespace) -> int:
    from .drivers.engines import check_engine
    from .drivers.sim import run, write_outputs
    from .formats.fleet import is_fleet
    from .formats.resolve import resolve_scenario

    if is_fleet(args.scenario):
        from .cli_fleet import cmd_sim_fleet

        one_aircraft_guidance(args)
        return cmd_sim_fleet(args)

    sc = resolve_scenario(args.scenario, airframe=args.airframe, gains=args.gains,
                          acceptance_radius_m=args.acceptance_radius)
    out_dir = args.out if args.out is not None else Path("runs") / sc.name
    warn_feasibility(sc, args.quiet)
    result = run(sc, check_engine(args.guidance))
    if "guidance_note" in result.summary and not args.quiet:
        print(f"apf-mav: warning: {result.summary['guidance_note']}", file=sys.stderr)
    write_outputs(result, out_dir)
    if args.plot:
        from .plots import plot_trajectory

        plot_trajectory(result.rows, out_dir, airframe=sc.airframe, mission=sc.mission, obstacles=sc.obstacles,
                        title=sc.name, intruders=sc.intruders)  # fmt: skip
    if not args.quiet:
        _print_summary(result.summary, out_dir)
    return 0 if result.summary["success"] else 1








def _cmd_fly(args: argparse.Namespace) -> int:
    import time

    from .core.gains import Gains
    from .drivers.bridge import fly
    from .drivers.session import SessionConfig
    from .formats.airframes import builtin_airframe, load_airframe
    from .formats.resolve import resolve_mission, resolve_obstacles
    from .formats.scenario import load_gains

    timeouts = (("--telemetry-timeout", args.telemetry_timeout), ("--heartbeat-timeout", args.heartbeat_timeout),
                ("--wait-s", args.wait_s))  # fmt: skip
    for name, value in timeouts:
        if not (value > 0 and value < 3600):
            raise InputError(name, f"must be a positive number of seconds, got {value!r}")
    from .cli_fleet import fleet_configs, target_systems

    targets = target_systems(args.target_system)
    signing_key = None
    if args.signing_key is not None:
        from .mavlink.signing import load_signing_key

        signing_key = load_signing_key(args.signing_key)
    tlog = args.tlog if args.tlog is not None else Path(time.strftime("apf-mav-%Y%m%d-%H%M%S.tlog"))
    from .formats.fleet import is_fleet

    if is_fleet(args.mission) or len(targets) > 1:
        from .drivers.bridge import Bridge
        from .drivers.session import FlightSession

        one_aircraft_guidance(args)
        results = Bridge(args.connect, [FlightSession(c) for c in fleet_configs(args, targets)], tlog_path=tlog,
                         signing_key=signing_key, status=not args.quiet).run()  # fmt: skip
        return max(r.exit_code for r in results)
    mission = resolve_mission(args.mission, airframe=args.airframe, allow=("local", "geodetic", "vehicle"),
                              acceptance_radius_m=args.acceptance_radius)  # fmt: skip
    sc = mission.scenario  # a scenario brings its obstacles, gains (and airframe unless --airframe)
    airframe = sc.airframe if sc is not None else load_airframe(args.airframe) if args.airframe else builtin_airframe()
    gains = sc.gains if sc is not None else Gains()
    if args.gains is not None:
        gains = load_gains(args.gains, gains)
    cfg = SessionConfig(airframe=airframe, mission=mission, gains=gains,
                        obstacles=resolve_obstacles(args.obstacles, sc.obstacles if sc is not None else (),
                                                    allow_vehicle=True, mission=args.mission), upload=args.upload,
                        autopilot=args.autopilot, engage=args.engage, resume=args.resume, rate_hz=args.rate,
                        on_exit=args.on_exit, sysid=args.sysid, compid=args.compid, wait_s=args.wait_s,
                        max_flight_s=args.max_flight_s, estimator=args.estimator,
                        target_system=targets[0] if targets else None, telemetry_timeout_s=args.telemetry_timeout,
                        heartbeat_timeout_s=args.heartbeat_timeout, link_name=args.connect, fleet=args.fleet,
                        separation_m=15.0 if args.separation is None else args.separation,
                        atmosphere=args.atmosphere, guidance=args.guidance)  # fmt: skip
    return fly(args.connect, cfg, tlog_path=tlog, signing_key=signing_key, status=not args.quiet).exit_code








def _cmd_sitl(args: argparse.Namespace) -> int:
    from .drivers.sitl import run_sitl
    from .formats.airframes import load_airframe
    from .formats.fleet import fleet_of_one, is_fleet
    from .formats.resolve import resolve_scenario

    if is_fleet(args.scenario):
        from .cli_fleet import cmd_sitl_fleet, load_fleet_args

        one_aircraft_guidance(args)
        return cmd_sitl_fleet(args, load_fleet_args(args))
    sc = resolve_scenario(args.scenario, airframe=args.airframe, gains=args.gains,
                          acceptance_radius_m=args.acceptance_radius)
    if sc.intruders and args.ardupilot is None:  # scripted traffic: the fleet plant forwards it as ADS-B
        from .cli_fleet import cmd_sitl_fleet

        warn_feasibility(sc, args.quiet)
        one_aircraft_guidance(args)
        return cmd_sitl_fleet(args, fleet_of_one(sc))
    if args.bridges != "one":
        raise InputError("--bridges", "is for a fleet file")
    out_dir = args.out if args.out is not None else Path("runs") / f"{sc.name}-sitl"
    warn_feasibility(sc, args.quiet)
    if args.ardupilot is not None and args.px4 is not None:
        raise InputError("--px4", "one real firmware at a time: not with --ardupilot")
    if args.ardupilot is not None:
        return _cmd_sitl_ardupilot(args, sc, out_dir)
    if args.px4 is not None:
        return _cmd_sitl_px4(args, sc, out_dir)
    if args.alt_offset is not None:
        raise InputError("--alt-offset", "applies to --ardupilot only (the bundled plant starts in the air)")
    lockstep = args.speedup is None
    plant_args: list[str] = []
    for flag in FAULT_FLAGS:
        value = getattr(args, flag)
        if value is not None:
            plant_args.append(f"--{flag.replace('_', '-')}={value}")
    result = run_sitl(sc, out_dir, lockstep=lockstep, speedup=1.0 if lockstep else args.speedup,
                      autopilot=args.autopilot, status=not args.quiet, plant_args=tuple(plant_args),
                      plant_airframe=load_airframe(args.plant_airframe) if args.plant_airframe else None,
                      signing_key_file=args.signing_key, resume=args.resume, guidance=args.guidance)  # fmt: skip
    if args.plot:
        from .plots import plot_trajectory

        plot_trajectory(result.rows, out_dir, airframe=sc.airframe, mission=sc.mission, obstacles=sc.obstacles,
                        title=f"{sc.name} (SITL)")  # fmt: skip
    if not args.quiet:
        _print_summary(result.summary, out_dir)
    return 0 if result.summary["success"] else 1


def _cmd_sitl_ardupilot(args: argparse.Namespace, sc: Any, out_dir: Path) -> int:
    from .drivers.ardupilot import ALT_OFFSET_M, run_ardupilot

    for flag in ("lockstep", "resume", "signing_key", "plant_airframe", *FAULT_FLAGS):  # the bundled plant's own
        if getattr(args, flag) not in (None, False):
            raise InputError(f"--{flag.replace('_', '-')}", "is for the bundled plant; not with --ardupilot")
    if args.autopilot != "ardupilot":
        raise InputError("--autopilot", "ArduPlane SITL speaks ardupilot")
    result = run_ardupilot(sc, out_dir, args.ardupilot,
                           alt_offset_m=ALT_OFFSET_M if args.alt_offset is None else args.alt_offset,
                           speedup=1.0 if args.speedup is None else args.speedup, status=not args.quiet,
                           guidance=args.guidance)  # fmt: skip
    return _firmware_outputs(args, sc, out_dir, result, "ArduPlane", "ardupilot_failsafes")


def _firmware_outputs(args: argparse.Namespace, sc: Any, out_dir: Path, result: Any, who: str, key: str) -> int:
    """A real firmware's flight (ArduPlane, PX4): its figures (``--plot``), summary and failsafes; the exit status."""
    if args.plot:
        from .plots import plot_trajectory

        flown = result.scenario
        plot_trajectory(result.rows, out_dir, airframe=sc.airframe, mission=flown.mission, obstacles=flown.obstacles,
                        title=f"{sc.name} ({who} SITL)")  # fmt: skip
    if not args.quiet:
        _print_summary(result.summary, out_dir)
        alerts = result.summary[key]
        print(f"  {who} failsafes: {'; '.join(alerts) if alerts else 'none'}")
    return 0 if result.summary["success"] else 1


def _cmd_sitl_px4(args: argparse.Namespace, sc: Any, out_dir: Path) -> int:
    from .drivers.px4 import ALT_OFFSET_M, run_px4

    for flag in ("lockstep", "speedup", "resume", "signing_key", "plant_airframe", *FAULT_FLAGS):
        if getattr(args, flag) not in (None, False):
            raise InputError(f"--{flag.replace('_', '-')}", "is for the bundled plant; not with --px4 (SIH runs in "
                             "real time)")  # fmt: skip
    result = run_px4(sc, out_dir, args.px4, alt_offset_m=ALT_OFFSET_M if args.alt_offset is None else args.alt_offset,
                     status=not args.quiet, guidance=args.guidance)  # fmt: skip
    return _firmware_outputs(args, sc, out_dir, result, "PX4", "px4_failsafes")


def _cmd_identify(args: argparse.Namespace) -> int:
    from .formats.airframes import airframe_to_toml, load_airframe
    from .formats.files import write_json
    from .identify import identify

    if not args.log.is_file():
        raise InputError(str(args.log), "no such file")
    r = identify(args.log, load_airframe(args.base))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(airframe_to_toml(r.airframe), encoding="utf-8")
    report = args.out.with_suffix(".json")
    write_json(report, r.report())
    if not args.quiet:
        print(f"{args.log.name}: {r.duration_s:.0f} s of guided flight, {r.samples} samples")
        for key, f in r.fits.items():
            unit = f" {f.unit}" if f.unit else ""
            print(f"  {key} = {f.value:.4g}{unit} (+- {f.std_error:.2g}, {100 * f.relative_error:.2g} %)")
        for key, f in r.unapplied.items():
            print(f"  {key} = {f.value:.4g} {f.unit}: fitted, not applied (biased without the normal acceleration)")
        for key, why in r.refused.items():
            print(f"  {key}: not identified: {why}")
        print(f"  wrote {args.out} and {report}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "sim":
            return _cmd_sim(args)
        if args.command == "fly":
            return _cmd_fly(args)
        if args.command == "sitl":
            return _cmd_sitl(args)
        if args.command == "identify":
            return _cmd_identify(args)
        if args.command == "replay":
            from .drivers.replay.cli import cmd_replay

            return cmd_replay(args)
        if args.command == "sweep":
            from .sweep import cmd_sweep

            return cmd_sweep(args)
    except InputError as exc:
        print(f"apf-mav: error: {exc}", file=sys.stderr)
        return 2
    except LinkFailure as exc:
        print(f"apf-mav: error: {exc}", file=sys.stderr)
        return 3
    except RuntimeError as exc:  # e.g. matplotlib missing for --plot
        print(f"apf-mav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("apf-mav: interrupted", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
